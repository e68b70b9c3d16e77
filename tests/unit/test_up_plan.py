"""`zswarm up`'s flags as a launch plan (`from_flags.up_plan`), each flag family,
the runner's order and policies, the agents' memory check, and `--dry-run`."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from zswarm import cli
from zswarm.dash import command as dash_command
from zswarm.launch import capacity, node, up
from zswarm.launch.from_flags import Setting, up_plan
from zswarm.launch.netns import Namespaces
from zswarm.launch.plan import Plan
from zswarm.launch.start import Launch, Options
from zswarm.net.world_logic import DEFAULT_DEADLINE
from zswarm.params import ParamError, Params
from zswarm.record import command as record_command

ROOT = Path(__file__).resolve().parents[2]
PARAMS = Params(n_agents=3, k=2)
ENDPOINT = "tcp/127.0.0.1:7000"


def up_args(*flags: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    up.configure(parser)
    return parser.parse_args(list(flags))


def plan_of(tmp_path: Path, *flags: str, **setting: object) -> Plan:
    return up_plan(up_args(*flags), PARAMS, Setting(tmp_path, router_port=7000, **setting))  # type: ignore[arg-type]


def parsed(plan: Plan, name: str) -> argparse.Namespace:
    """The process's command line as its own command parses it."""
    proc = plan.find(name)
    assert proc is not None, name
    configure: Callable[[argparse.ArgumentParser], None] = {
        "dash": dash_command.configure, "record": record_command.configure,
    }.get(proc.kind) or node.configure_of(proc.kind)  # fmt: skip
    parser = argparse.ArgumentParser()
    configure(parser)
    argv = plan.argv(proc)
    assert argv[0] == proc.kind
    return parser.parse_args([*argv[1:], "--exit-with-parent"])


def names(plan: Plan) -> list[str]:
    return [p.name for p in plan.processes]


def test_by_default_a_router_monitor_hub_world_and_agents_all_reach_the_router(tmp_path: Path) -> None:
    plan = plan_of(tmp_path)
    assert names(plan) == ["router", "monitor", "hub", "world", "agent0", "agent1", "agent2"]
    assert {p.host for p in plan.processes} == {"localhost"} and plan.mode == "routed"
    router = parsed(plan, "router")
    assert (router.listen, router.swarm, router.lease_ms) == ([ENDPOINT], "default", 1000)
    for name in names(plan)[1:]:
        args = parsed(plan, name)
        assert (args.connect, args.mode, args.config) == ([ENDPOINT], "client", str(tmp_path / "params.toml"))
        assert args.zenoh_config is None and not args.scouting
    monitor, world = parsed(plan, "monitor"), parsed(plan, "world")
    assert (monitor.log, monitor.sched, monitor.quiet, monitor.positions) == (
        str(tmp_path / "monitor.jsonl"), "batch", False, False)  # fmt: skip
    assert (world.lockstep, world.rate, world.deadline, world.pace, world.wait_monitor) == (
        True, None, DEFAULT_DEADLINE, None, True)  # fmt: skip
    assert (world.summary, world.checkpoint, world.start_timeout, world.membership) == (
        str(tmp_path / "summary.json"), str(tmp_path / "world.checkpoint"), 120.0, None)  # fmt: skip
    for i in range(3):
        agent = parsed(plan, f"agent{i}")
        assert (agent.id, agent.hub, agent.sched) == (i, True, "batch")
    assert plan.files == () and plan.namespaces is None and plan.secure_dir is None


def test_the_clock_flags_reach_the_world(tmp_path: Path) -> None:
    world = parsed(plan_of(tmp_path, "--rate", "10", "--start-timeout", "7"), "world")
    assert (world.rate, world.lockstep, world.start_timeout) == (10.0, False, 7.0)
    world = parsed(plan_of(tmp_path, "--lockstep", "--deadline", "0.5", "--pace", "20"), "world")
    assert (world.lockstep, world.deadline, world.pace) == (True, 0.5, 20.0)
    world = parsed(plan_of(tmp_path, "--rate", "10", "--pace", "20"), "world")
    assert (world.rate, world.pace) == (10.0, None)  # the pace caps lockstep only


def test_run_flags_shape_the_hub_the_monitor_and_the_agents(tmp_path: Path) -> None:
    plan = plan_of(tmp_path, "--no-hub", "--sched", "normal", "--positions", "--quiet")
    assert "hub" not in names(plan)
    monitor = parsed(plan, "monitor")
    assert (monitor.sched, monitor.positions, monitor.quiet) == ("normal", True, True)
    assert all((a.hub, a.sched) == (False, "normal") for a in (parsed(plan, f"agent{i}") for i in range(3)))


def test_the_dashboard_and_the_recorder_start_before_the_world(tmp_path: Path) -> None:
    plan = plan_of(tmp_path, "--dash", "--record", "rec.mcap", dash_port=8123)
    assert names(plan)[:5] == ["router", "monitor", "dash", "record", "hub"]
    dash = parsed(plan, "dash")
    assert (dash.port, dash.controls, dash.run_dir, dash.connect) == (8123, False, str(tmp_path), [ENDPOINT])
    dash_command.check_args(dash)
    record = parsed(plan, "record")
    assert (record.out, record.overwrite, record.sched) == (str(Path("rec.mcap").resolve()), True, "batch")
    plan = plan_of(tmp_path, "--dash", "--dash-port", "9000", "--dash-controls", dash_port=8123)
    dash = parsed(plan, "dash")
    assert (dash.port, dash.controls) == (9000, True)


def test_secure_gives_every_process_its_credentials_on_tls(tmp_path: Path) -> None:
    plan = plan_of(tmp_path, "--secure")
    folder = tmp_path / "secure"
    assert (plan.secure_dir, plan.secure_fresh) == (folder, True)
    assert plan.router_endpoint() == "tls/127.0.0.1:7000"
    assert parsed(plan, "router").listen == ["tls/127.0.0.1:7000"]
    for name in ("router", "monitor", "hub", "world", "agent0", "agent2"):
        assert parsed(plan, name).zenoh_config == str(folder / f"{name}.json5"), name
    assert parsed(plan, "world").sign_key == str(folder / "world-sign.key")
    assert parsed(plan, "agent1").world_key == str(folder / "world-sign.pub")
    plan = plan_of(tmp_path, "--secure", "--dash", "--record", "r.mcap", dash_port=1)
    # The dashboard and the recorder log in as read-only users of their own.
    for name in ("dash", "record"):
        assert parsed(plan, name).zenoh_config == str(folder / f"{name}.json5"), name
    assert parsed(plan, "monitor").world_key == str(folder / "world-sign.pub")  # it logs only signed ticks


def test_zenoh_flags_reach_every_process(tmp_path: Path) -> None:
    plan = plan_of(tmp_path, "--swarm", "lab", "--lease-ms", "3000", "--listen", "tcp/0.0.0.0:7447")
    assert parsed(plan, "router").listen == ["tcp/0.0.0.0:7447"]
    for name in names(plan):
        args = parsed(plan, name)
        assert (args.swarm, args.lease_ms) == ("lab", 3000)
        if name != "router":
            assert args.connect == ["tcp/0.0.0.0:7447"]  # as given
    plan = plan_of(tmp_path, "--connect", "tcp/10.1.2.3:7447")
    assert "router" not in names(plan) and plan.router_endpoint() == "tcp/10.1.2.3:7447"
    assert all(parsed(plan, n).connect == ["tcp/10.1.2.3:7447"] for n in names(plan))


def test_agents_in_namespaces_reach_the_router_over_their_own_link(tmp_path: Path) -> None:
    spaces = Namespaces("ab12cd", (0, 2), first_block=1)
    plan = plan_of(tmp_path, namespaces=spaces)
    assert plan.namespaces == spaces
    # block 1 of 10.213.0.0/16 is 10.213.0.4/30: the host end .5, the agent .6
    assert parsed(plan, "router").listen == [ENDPOINT, "tcp/10.213.0.5:7000", "tcp/10.213.0.9:7000"]
    a0, a1, a2 = (plan.find(f"agent{i}") for i in range(3))
    assert a0 is not None and a1 is not None and a2 is not None
    assert (a0.prefix, a2.prefix, a1.prefix) == (("ip", "netns", "exec", "zs-ab12cd-0"),
                                                 ("ip", "netns", "exec", "zs-ab12cd-2"), ())  # fmt: skip
    assert parsed(plan, "agent0").connect == ["tcp/10.213.0.5:7000"]
    assert parsed(plan, "agent2").connect == ["tcp/10.213.0.9:7000"]
    assert parsed(plan, "agent1").connect == [ENDPOINT]
    secure = plan_of(tmp_path, "--secure", namespaces=spaces)
    assert parsed(secure, "agent2").connect == ["tls/10.213.0.9:7000"]


def test_a_lockstep_fault_plan_gives_the_world_its_membership(tmp_path: Path) -> None:
    plan = plan_of(tmp_path, membership=((1, 5, None), (2, 3, 9)))
    path = tmp_path / "membership.json"
    assert plan.files == ((path, "[[1, 5, null], [2, 3, 9]]\n"),)
    assert parsed(plan, "world").membership == str(path)


def test_the_runner_starts_in_order_with_each_kinds_restart_policy(tmp_path: Path) -> None:
    plan = plan_of(tmp_path, "--record", "r.mcap")
    plan.processes.reverse()  # the runner's order is its own, not the list's
    options = Options(tmp_path, restart="on-failure", restart_agents="never")
    launch = Launch(plan, "localhost", options)
    order = ["router", "monitor", "record", "hub", "world", "agent0", "agent1", "agent2"]
    assert [p.name for p in launch.mine] == order
    policies = [options.policy(p.kind) for p in launch.mine]
    again = "on-failure"
    assert policies == [again, again, "never", again, again, "never", "never", "never"]
    (_, argv), *_ = launch.commands()
    assert argv[:4] == [argv[0], "-P", "-m", "zswarm.cli"] and argv[4] == "router"
    assert argv[-1] == "--exit-with-parent"


def test_the_agents_are_checked_against_the_bound_and_the_memory(tmp_path: Path) -> None:
    capacity.check_agents(capacity.MAX_AGENTS, None, "--agents 1000")
    capacity.check_agents(10, 10 * capacity.AGENT_MIB, "--agents 10")
    with pytest.raises(ParamError, match=r"^--agents 1001: more than 1000 agent processes on one machine"):
        capacity.check_agents(1001, 1e9, "--agents 1001")
    with pytest.raises(ParamError) as err:
        capacity.check_agents(100, 2000.0, "--agents 100")
    said = "100 agent processes need about 3100 MiB (31 MiB each) and this machine has 2000 MiB available"
    assert said in str(err.value)
    assert "--skip-agent-check" in str(err.value)
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24680000 kB\nMemAvailable:    2048000 kB\n")
    assert capacity.available_mib(meminfo) == 2000.0
    meminfo.write_text("MemTotal:       24680000 kB\n")
    assert capacity.available_mib(meminfo) is None
    assert capacity.available_mib(tmp_path / "none") is None


@pytest.fixture
def nothing_starts(monkeypatch: pytest.MonkeyPatch) -> None:
    """A dry run that starts a process or a session fails at once."""
    import subprocess

    import zenoh

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a process or a Zenoh session was started")

    monkeypatch.setattr(zenoh, "open", refuse)
    monkeypatch.setattr(subprocess, "Popen", refuse)


def dry(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as stop:
        raise SystemExit(cli.main(["up", "--dry-run", *argv]))
    out = capsys.readouterr()
    return int(stop.value.code or 0), out.out, out.err


def test_dry_run_prints_every_process_and_writes_nothing(
    tmp_path: Path, nothing_starts: None, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = tmp_path / "run"
    code, out, _ = dry(capsys, "--agents", "4", "--listen", "tls/127.0.0.1:7000", "--run-dir", str(run_dir),
                       "--secure", "--dash", "--dash-port", "8000")  # fmt: skip
    assert code == 0
    lines = out.splitlines()
    assert "secure: would make TLS certificates" in out and "nothing was started or written" in out
    shown = [line for line in lines if line.startswith("localhost ")]
    order = ["router", "monitor", "dash", "hub", "world", "agent0", "agent1", "agent2", "agent3"]
    assert [line.split()[1] for line in shown] == [f"{name}:" for name in order]
    assert all(" -P -m zswarm.cli " in line and line.endswith(" --exit-with-parent") for line in shown)
    assert f"--connect tls/127.0.0.1:7000 --config {run_dir / 'params.toml'}" in shown[1]
    assert not run_dir.exists() and not list(tmp_path.iterdir())


def test_dry_run_json_is_one_document_of_the_processes(
    tmp_path: Path, nothing_starts: None, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = tmp_path / "run"
    code, out, _ = dry(capsys, "--json", "--agents", "3", "--run-dir", str(run_dir), "--no-hub")
    assert code == 0
    doc = json.loads(out)
    assert (doc["plan"], doc["host"], doc["run_dir"], doc["mode"]) == ("zswarm up", "localhost", str(run_dir),
                                                                       "routed")  # fmt: skip
    procs = doc["processes"]
    assert [p["name"] for p in procs] == ["router", "monitor", "world", "agent0", "agent1", "agent2"]
    assert [p["restart"] for p in procs] == ["on-failure"] * 3 + ["never"] * 3
    router = procs[0]["argv"]
    endpoint = router[router.index("--listen") + 1]
    assert endpoint == doc["router"] and endpoint.startswith("tcp/127.0.0.1:")
    assert all(p["argv"][p["argv"].index("--connect") + 1] == endpoint for p in procs[1:])
    assert not run_dir.exists()


def test_dry_run_of_a_launch_file_makes_no_secure_files(
    tmp_path: Path, nothing_starts: None, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "lab.toml"
    path.write_text((ROOT / "deploy/launch/one-machine-secure.toml").read_text())
    run_dir = tmp_path / "run"
    code, out, _ = dry(capsys, "--plan", str(path), "--run-dir", str(run_dir), "--quiet")
    assert code == 0, out
    folder = tmp_path / "demo.secure"
    assert f"secure: would make TLS certificates, passwords and access control in {folder}" in out
    shown = [line.split()[1] for line in out.splitlines() if line.startswith("here ")]
    assert shown == ["router:", "monitor:", "hub:", "world:", *(f"agent{i}:" for i in range(6))], out
    assert f"--zenoh-config {folder / 'agent5.json5'}" in out and "--connect tls/127.0.0.1:7447" in out
    assert [p.name for p in tmp_path.iterdir()] == ["lab.toml"]


def test_up_refuses_too_many_agents_before_anything(
    tmp_path: Path, nothing_starts: None, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = tmp_path / "run"
    code, _, err = dry(capsys, "--agents", "5000", "--run-dir", str(run_dir))
    assert code == 2 and "--agents 5000: more than 1000 agent processes on one machine" in err
    monkeypatch.setattr(capacity, "available_mib", lambda: 100.0)
    code, _, err = dry(capsys, "--agents", "10", "--run-dir", str(run_dir))
    assert code == 2 and "10 agent processes need about 310 MiB" in err and "has 100 MiB available" in err
    code, out, _ = dry(capsys, "--agents", "10", "--run-dir", str(run_dir), "--skip-agent-check")
    assert code == 0 and "agent9:" in out
    assert not run_dir.exists()


def test_json_goes_with_dry_run_only(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        cli.main(["up", "--json"])
    assert stop.value.code == 2 and "--json goes with --dry-run" in capsys.readouterr().err


def test_dry_run_of_one_host_of_a_launch_file(
    tmp_path: Path, nothing_starts: None, capsys: pytest.CaptureFixture[str]
) -> None:
    example = ROOT / "deploy/launch/robots-routed.toml"  # secure by default: a robot needs its files
    plan = tmp_path / "open.toml"
    text = example.read_text().replace("tls/0.0.0.0", "tcp/0.0.0.0")
    params = f'secure = false\nparams = "{example.parent}/six-robots.toml"'
    plan.write_text(text.replace('params = "six-robots.toml"', params))
    run_dir = tmp_path / "r"
    code, out, _ = dry(capsys, "--json", "--plan", str(plan), "--host", "robot3", "--run-dir", str(run_dir))
    assert code == 0
    doc = json.loads(out)
    (agent,) = doc["processes"]
    assert (doc["host"], agent["name"], agent["host"]) == ("robot3", "agent3", "robot3")
    assert agent["restart"] == "never"
    argv = agent["argv"]
    assert argv[argv.index("--connect") + 1] == doc["router"] and argv[argv.index("--id") + 1] == "3"
    assert not run_dir.exists()


def test_children_run_the_zswarm_this_process_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    from zswarm.launch import supervise

    root = str(Path(supervise.__file__).resolve().parents[2])
    monkeypatch.setattr(sys, "path", ["/somewhere/else", *sys.path[1:]])
    env = supervise.child_env({"PYTHONPATH": "/x", "ZENOH_RUNTIME": ""})
    assert env == {"PYTHONPATH": "/x"}  # -P drops nothing this process needs; an empty runtime goes
    # `python -m zswarm.cli` in a checkout: its zswarm came from the folder -P leaves out
    monkeypatch.setattr(sys, "path", [root, *sys.path[1:]])
    assert supervise.child_env({"PYTHONPATH": "/x"})["PYTHONPATH"] == f"{root}{os.pathsep}/x"
    assert supervise.child_env({"PYTHONPATH": root})["PYTHONPATH"] == root
    assert supervise.entry() == [sys.executable, "-P", "-m", "zswarm.cli"]


def test_up_is_secure_beyond_loopback_unless_it_says_insecure(
    tmp_path: Path, nothing_starts: None, capsys: pytest.CaptureFixture[str]
) -> None:
    run = ["--agents", "3", "--k", "2", "--run-dir", str(tmp_path / "r"), "--json"]
    # Listening on every interface: --secure is on, on tls/.
    code, out, _ = dry(capsys, *run, "--listen", "tcp/0.0.0.0:7000")
    doc = json.loads(out)
    assert code == 0 and doc["router"] == "tls/0.0.0.0:7000"
    assert any("beyond this machine, so --secure is on" in n for n in doc["notes"]), doc["notes"]
    world = next(p["argv"] for p in doc["processes"] if p["name"] == "world")
    assert "--sign-key" in world and "--zenoh-config" in world
    # --insecure: open, and said at every start (here, in the dry run's notes).
    code, out, _ = dry(capsys, *run, "--listen", "tcp/0.0.0.0:7000", "--insecure")
    doc = json.loads(out)
    assert code == 0 and doc["router"] == "tcp/0.0.0.0:7000"
    assert any(n.startswith("warning: an open swarm on tcp/0.0.0.0:7000") for n in doc["notes"]), doc["notes"]
    # A router elsewhere cannot be made secure from here: refused unless --insecure.
    code, _, err = dry(capsys, *run, "--connect", "tcp/10.1.2.3:7447")
    assert code != 0 and "--connect tcp/10.1.2.3:7447: a router beyond this machine" in err
    # On loopback nothing changes: as easy as ever.
    code, out, _ = dry(capsys, *run)
    doc = json.loads(out)
    assert code == 0 and doc["router"].startswith("tcp/127.0.0.1:") and not doc["notes"]
