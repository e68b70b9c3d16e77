"""Launch files: the schema, its refusals, each process's command line, and `--plan` on a node."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from zswarm.launch import node, plan
from zswarm.launch.plan import LaunchError
from zswarm.net import agent_node, world_node

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "deploy" / "launch").glob("*.toml"))
PLANS = [p for p in EXAMPLES if p.name != "six-robots.toml"]

BASE = """
swarm = "lab"
mode = "{mode}"
[params]
n_agents = 3
k = 2
[[host]]
name = "laptop"
address = "10.0.0.1"
[[host]]
name = "r0"
address = "10.0.0.10"
[[host]]
name = "r1"
address = "10.0.0.11"
[[host]]
name = "r2"
address = "10.0.0.12"
{router}
[[process]]
kind = "world"
host = "laptop"
flags = ["--rate", "10"]
[[agents]]
ids = "0-2"
host = "r{{id}}"
{extra}
"""
ROUTER = '[router]\nhost = "laptop"\nlisten = ["tcp/0.0.0.0:7447"]\n'


def write(tmp_path: Path, mode: str = "routed", router: str = ROUTER, extra: str = "",
          top: str = "secure = false\n") -> Path:  # fmt: skip
    """A plan of four hosts: open (secure = false) unless `top` says otherwise."""
    path = tmp_path / "plan.toml"
    path.write_text(top + BASE.format(mode=mode, router=router, extra=extra))
    return path


def test_a_plan_reaching_other_machines_is_secure_unless_it_says_secure_false(tmp_path: Path) -> None:
    p = plan.load(write(tmp_path, router=SECURE_ROUTER, top=""))  # four hosts, nothing said
    assert p.secure_dir == (tmp_path / "plan.secure").resolve() and p.router_endpoint() == "tls/10.0.0.1:7447"
    assert p.warning is None
    with pytest.raises(LaunchError, match=r"listens on tls/ endpoints \(secure by default"):
        plan.load(write(tmp_path, top=""))  # its router on tcp/0.0.0.0
    with pytest.raises(LaunchError, match="secure unless it says secure = false, and a secure plan needs"):
        plan.load(write(tmp_path, mode="peer", router="", top=""))
    said = plan.load(write(tmp_path))  # secure = false: open, and said at every start
    assert said.secure_dir is None and "open swarm (it has 4 hosts" in (said.warning or "")
    one = ROOT / "deploy" / "launch" / "one-machine.toml"  # one host on loopback: as easy as ever
    assert plan.load(one).secure_dir is None and plan.load(one).warning is None
    wide = tmp_path / "wide.toml"  # one host, but its router listens on every interface
    wide.write_text(one.read_text().replace("[router]\n", '[router]\nlisten = ["tls/0.0.0.0:7447"]\n', 1))
    assert plan.load(wide).secure_dir is not None


def test_the_deploy_examples_are_good_plans() -> None:
    assert {p.name for p in PLANS} == {
        "one-machine.toml",
        "one-machine-secure.toml",
        "robots-routed.toml",
        "robots-peer.toml",
        "turtlebots.toml",
    }
    for path in PLANS:
        p = plan.load(path)
        node.check_flags(p)
        ids = sorted(x.agent_id or 0 for x in p.processes if x.kind == "agent")
        assert ids == list(range(p.params.n_agents))
    assert plan.load(ROOT / "deploy/launch/robots-routed.toml").params.n_agents == 6  # from six-robots.toml


def test_routed_clients_reach_the_router_at_its_hosts_address(tmp_path: Path) -> None:
    p = plan.load(write(tmp_path))
    router, world = p.find("router"), p.find("world")
    assert router is not None and world is not None
    assert p.argv(router) == [
        "router",
        "--swarm",
        "lab",
        "--lease-ms",
        "1000",
        "--listen",
        "tcp/0.0.0.0:7447",
    ]
    argv = p.argv(world)
    assert argv[:9] == ["world", "--swarm", "lab", "--lease-ms", "1000", "--mode", "client", "--connect",
                        "tcp/10.0.0.1:7447"]  # fmt: skip
    assert argv[-2:] == ["--rate", "10"] and "--listen" not in argv
    assert [x.host for x in p.processes if x.kind == "agent"] == ["r0", "r1", "r2"]


def test_peers_listen_on_their_own_endpoint_and_dial_every_other(tmp_path: Path) -> None:
    p = plan.load(write(tmp_path, "peer", router="", extra="[peer]\nport = 9000\n"))
    own = {x.name: x.listen for x in p.processes}
    assert own == {"world": ("tcp/10.0.0.1:9000",), "agent0": ("tcp/10.0.0.10:9003",),
                   "agent1": ("tcp/10.0.0.11:9004",), "agent2": ("tcp/10.0.0.12:9005",)}  # fmt: skip
    for proc in p.processes:
        argv = p.argv(proc)
        dialled = {argv[i + 1] for i, a in enumerate(argv) if a == "--connect"}
        assert dialled == {e for n, (e,) in own.items() if n != proc.name}
        assert (
            argv[argv.index("--mode") + 1] == "peer" and argv[argv.index("--listen") + 1] == own[proc.name][0]
        )


def test_a_peer_plan_with_a_router_dials_it_too_and_multicast_names_its_interface(tmp_path: Path) -> None:
    p = plan.load(write(tmp_path, "peer"))
    world = p.find("world")
    assert world is not None and "tcp/10.0.0.1:7447" in p.argv(world)
    path = write(tmp_path, "peer", router="", extra='[peer]\nscouting = "multicast"\ninterface = "wlan0"\n')
    p = plan.load(path)
    argv = p.argv(p.processes[0])
    assert "--connect" not in argv and argv[argv.index("--scouting-interface") + 1] == "wlan0"


def test_a_node_takes_its_flags_from_the_plan_and_the_command_line_wins(tmp_path: Path) -> None:
    path = write(tmp_path)
    parser = argparse.ArgumentParser()
    agent_node.configure(parser)
    args = node.with_plan(
        parser.parse_args(["--plan", str(path), "--id", "2"]), "agent", agent_node.configure
    )
    assert (args.swarm, args.mode, args.connect, args.n_agents, args.k) == (
        "lab", "client", ["tcp/10.0.0.1:7447"], 3, 2)  # fmt: skip
    args = parser.parse_args(["--plan", str(path), "--id", "1", "--connect", "tcp/10.9.9.9:7447"])
    assert node.with_plan(args, "agent", agent_node.configure).connect == ["tcp/10.9.9.9:7447"]
    parser = argparse.ArgumentParser()
    world_node.configure(parser)
    args = node.with_plan(parser.parse_args(["--plan", str(path)]), "world", world_node.configure)
    assert args.rate == 10.0 and args.swarm == "lab"
    parser = argparse.ArgumentParser()
    agent_node.configure(parser)
    with pytest.raises(LaunchError, match="has no agent 7"):
        node.with_plan(parser.parse_args(["--plan", str(path), "--id", "7"]), "agent", agent_node.configure)


SECURE_ROUTER = '[router]\nhost = "laptop"\n'


def test_a_secure_plan_gives_every_process_its_credentials_on_tls(tmp_path: Path) -> None:
    p = plan.load(write(tmp_path, router=SECURE_ROUTER, top='secure = true\nsecure_dir = "keys"\n'))
    folder = (tmp_path / "keys").resolve()
    assert p.secure_dir == folder and p.router_endpoint() == "tls/10.0.0.1:7447"

    def flag(argv: list[str], name: str) -> str:
        return argv[argv.index(name) + 1]

    router, world = p.find("router"), p.find("world")
    assert router is not None and world is not None
    assert flag(p.argv(router), "--listen") == "tls/10.0.0.1:7447"
    assert flag(p.argv(router), "--zenoh-config") == str(folder / "router.json5")
    argv = p.argv(world)
    assert flag(argv, "--connect") == "tls/10.0.0.1:7447"
    assert (flag(argv, "--zenoh-config"), flag(argv, "--sign-key")) == (
        str(folder / "world.json5"), str(folder / "world-sign.key"))  # fmt: skip
    for i in range(3):
        agent = p.find(f"agent{i}")
        assert agent is not None
        argv = p.argv(agent)
        assert flag(argv, "--zenoh-config") == str(folder / f"agent{i}.json5")
        assert flag(argv, "--world-key") == str(folder / "world-sign.pub") and "--sign-key" not in argv
    node.check_flags(p)  # every command takes them
    # Without secure_dir: a folder named after the plan, next to it.
    assert plan.load(write(tmp_path, router=SECURE_ROUTER, top="secure = true\n")).secure_dir == (
        tmp_path / "plan.secure").resolve()  # fmt: skip
    assert plan.load(write(tmp_path)).secure_dir is None


@pytest.mark.parametrize(
    ("mode", "router", "top", "named"),
    [
        ("peer", "", "secure = true\n", 'field secure: needs mode = "routed"'),
        ("routed", ROUTER, "secure = true\n", "[router], field listen: a secure plan's router listens on"),
        ("routed", SECURE_ROUTER, 'secure = false\nsecure_dir = "keys"\n', "field secure_dir: only a plan"),
        ("routed", SECURE_ROUTER, 'secure = "yes"\n', "field secure: must be true or false"),
    ],
)
def test_a_bad_secure_plan_is_refused(tmp_path: Path, mode: str, router: str, top: str, named: str) -> None:
    with pytest.raises(LaunchError) as err:
        plan.load(write(tmp_path, mode, router=router, top=top))
    assert named in str(err.value)


def test_a_secure_plan_sets_the_credentials_itself(tmp_path: Path) -> None:
    path = write(tmp_path, router=SECURE_ROUTER, top="secure = true\n")
    path.write_text(path.read_text().replace('flags = ["--rate", "10"]', 'flags = ["--sign-key", "k"]'))
    with pytest.raises(LaunchError, match="field flags: --sign-key is set by secure = true"):
        plan.load(path)


def test_up_makes_a_secure_plans_files_on_the_routers_host_and_a_robot_needs_them(tmp_path: Path) -> None:
    from zswarm.launch import start

    p = plan.load(write(tmp_path, router=SECURE_ROUTER, top="secure = true\n"))
    robot = [x for x in p.processes if x.host == "r1"]
    with pytest.raises(LaunchError, match=r"agent1\.json5 is missing for agent1; copy the folder"):
        start.secure_files(p, "r1", robot)  # a robot never makes its own: the router's host does
    assert p.secure_dir is not None and not p.secure_dir.exists()
    said = start.secure_files(p, "laptop", p.on_host("laptop"))
    assert said is not None and "made" in said and str(p.secure_dir) in said
    for name in ("ca.pem", "router.json5", "world.json5", "world-sign.key", "agent2.json5", "agent2.key"):
        assert (p.secure_dir / name).exists(), name
    assert (p.secure_dir / "agent2.key").stat().st_mode & 0o077 == 0
    assert "made" not in (start.secure_files(p, "r1", robot) or "")  # found, kept as they are


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (('mode = "routed"', 'mode = "mesh"'), "field mode: must be one of routed, peer"),
        ((ROUTER, ""), "[router]: missing; a routed plan needs one"),
        (
            ('host = "r{id}"', 'host = "robot{id}"'),
            "[[agents]] number 1, field host: no [[host]] is named 'robot0'",
        ),
        (('ids = "0-2"', 'ids = "0-1"'), "agent 2 has no host"),
        (('ids = "0-2"', 'ids = "0-3"'), "[[agents]] number 1, field ids: agent 3 does not exist"),
        (('ids = "0-2"', "ids = 2"), "[[agents]] number 1, field ids: a range"),
        (('kind = "world"', 'kind = "agent"'), "[[process]] number 1, field kind: must be one of world"),
        (
            ('flags = ["--rate", "10"]', 'flags = ["--rate", "fast"]'),
            "[[process]] number 1, field flags: zswarm world refuses them: argument --rate",
        ),
        (('flags = ["--rate", "10"]', 'flags = ["--swarm", "x"]'), "--swarm is set by the plan itself"),
        (('flags = ["--rate", "10"]', 'flags = "--rate 10"'), "field flags: must be a list of strings"),
        (
            ('address = "10.0.0.11"', 'address = "10.0.0.10"\nport = 1'),
            "[[host]] number 3: unknown field 'port'",
        ),
        (("n_agents = 3", "n_agents = 3\nspeed = 2"), "field params: unknown key(s)"),
        (('swarm = "lab"', 'swarm = "a/b"'), "field swarm"),
        (('swarm = "lab"', 'swarm = "lab"\nroles = 1'), "unknown top-level field 'roles'"),
        (('listen = ["tcp/0.0.0.0:7447"]', 'listen = ["tcp/0.0.0.0"]'), "[router], field listen"),
        (
            ('kind = "world"\nhost = "laptop"', 'kind = "world"\nhost = "laptop"\nlisten = "tcp/1.2.3.4:5"'),
            "[[process]] number 1, field listen: only peers listen",
        ),
    ],
)
def test_a_bad_plan_is_refused_naming_the_entry_and_field(
    tmp_path: Path, edit: tuple[str, str], named: str
) -> None:
    text = "secure = false\n" + BASE.format(mode="routed", router=ROUTER, extra="")
    assert edit[0] in text
    path = tmp_path / "plan.toml"
    path.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(LaunchError) as err:
        node.check_flags(plan.load(path))
    assert named in str(err.value)


def test_peer_plans_refuse_what_only_peers_or_multicast_take(tmp_path: Path) -> None:
    with pytest.raises(LaunchError, match=r"\[peer\]: only a plan with mode = \"peer\""):
        plan.load(write(tmp_path, extra="[peer]\nport = 9000\n"))
    with pytest.raises(LaunchError, match="field interface: must be the network interface"):
        plan.load(write(tmp_path, "peer", extra='[peer]\nscouting = "multicast"\n'))
    text = "secure = false\n" + BASE.format(mode="peer", router="", extra="[peer]\nport = 9000\n").replace(
        'host = "r{id}"', 'host = "laptop"'
    )
    path = tmp_path / "same.toml"
    path.write_text(
        text.replace('flags = ["--rate", "10"]', 'flags = ["--rate", "10"]\nlisten = "tcp/10.0.0.1:9003"')
    )
    with pytest.raises(LaunchError, match="both listen on port 9003 of host laptop"):
        plan.load(path)


def test_up_with_only_a_plan_passes_the_flag_check_and_a_flag_the_plan_gives_does_not() -> None:
    from zswarm.launch import up
    from zswarm.launch.start import check_up_flags

    parser = argparse.ArgumentParser()
    up.configure(parser)
    check_up_flags(parser.parse_args(["--plan", "lab.toml", "--host", "laptop", "--quiet"]), up.configure)
    for flag, named in ((["--report"], "--report/--no-report"), (["--no-report"], "--report/--no-report"),
                        (["--agents", "7"], "--n-agents/--agents")):  # fmt: skip
        with pytest.raises(LaunchError, match=f"^{named} does not go with --plan"):
            check_up_flags(parser.parse_args(["--plan", "lab.toml", *flag]), up.configure)
