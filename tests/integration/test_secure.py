"""Security over real processes: TLS, credentials and access control as
`zswarm up --secure` sets them up, plausibility checks on an open swarm, and
the world's attestation against a lying insider.

Each refusal is shown where it happens: a client without credentials (or
without its certificate) cannot open a session; agent 1's put on agent 2's
keys never leaves the router; a forged State on an open swarm is counted by
every agent and changes nothing; and a liar with valid credentials, who
lures an access-controlled swarm into a far corner, is ignored once agents
check the world's signatures.
"""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from zswarm import wire
from zswarm.params import Params
from zswarm.security import certs

from .conftest import ROOT, Procs, free_port, param_args, read_jsonl, ticks, wait_for, zenoh_conf, zswarm_cmd
from .test_malformed import assert_is_the_simulators_run, started

pytestmark = pytest.mark.integration


def tls_conf(endpoint: str, config: Path | None = None, drop_certificate: bool = False) -> zenoh.Config:
    """A test client of a TLS router, with a process's config (or none at all)."""
    conf = zenoh.Config.from_file(str(config)) if config is not None else zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    if drop_certificate:
        conf.insert_json5("transport/link/tls/connect_certificate", "null")
        conf.insert_json5("transport/link/tls/connect_private_key", "null")
    return conf


def secure_router(procs: Procs, tmp: Path, swarm: str, n: int) -> tuple[certs.SecureFiles, str]:
    """The files of `zswarm up --secure` for this swarm, and a router on tls/ using them."""
    files = certs.make_secure_dir(tmp / "secure", swarm, n)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    proc = procs.start("router", zswarm_cmd("router", "--zenoh-config", str(files.configs["router"]),
                                            "--listen", endpoint, "--swarm", swarm), stdout=True)  # fmt: skip
    assert proc.stdout is not None
    line = proc.stdout.readline().decode()
    assert line.startswith("ready"), f"router did not start: {line!r} {procs.log('router')}"
    return files, endpoint


def stop(procs: Procs, name: str) -> None:
    procs.kill(name, signal.SIGTERM)
    procs.wait(name, 5)


def test_a_secure_router_refuses_strangers_and_an_agent_writing_anothers_keys(
    procs: Procs, swarm: str, tmp_path: Path
) -> None:
    files, endpoint = secure_router(procs, tmp_path, swarm, 3)
    for name in ("ca.key", "agent1.key", "world-sign.key", "users.txt", "agent1.json5"):
        assert (files.folder / name).stat().st_mode & 0o077 == 0, f"{name} is readable by others"
    # No credentials at all, and a password without its certificate: refused at once.
    for conf in (tls_conf(endpoint), tls_conf(endpoint, files.configs["agent1"], drop_certificate=True)):
        began = time.monotonic()
        with pytest.raises(zenoh.ZError):
            zenoh.open(conf).close()
        assert time.monotonic() - began < 5
    keys = wire.Keys(swarm)
    got: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
    none = (0.0, 0.0, wire.NONE_STAMP)
    with (
        zenoh.open(tls_conf(endpoint, files.configs["agent0"])) as a0,
        zenoh.open(tls_conf(endpoint, files.configs["agent1"])) as a1,
    ):

        def heard(sample: zenoh.Sample) -> None:
            got.put((str(sample.key_expr), sample.payload.to_bytes()))

        sub = a0.declare_subscriber(keys.all_states, heard, allowed_origin=zenoh.Locality.REMOTE)
        time.sleep(0.5)  # the declaration reaches agent 1 through the router
        forged = wire.State(7, 2, (1.0, 1.0), 2.0, False, none, none).encode()
        own = wire.State(7, 1, (1.0, 1.0), 2.0, False, none, none).encode()
        a1.put(keys.state(2), forged, congestion_control=zenoh.CongestionControl.BLOCK)
        a1.put(keys.state(1), own, congestion_control=zenoh.CongestionControl.BLOCK)
        seen = [got.get(timeout=10)]
        time.sleep(0.5)  # a forged put would be here by now
        while not got.empty():
            seen.append(got.get())
        sub.undeclare()
    assert seen == [(keys.state(1), own)], "agent 1's put on agent 2's key passed the router"


def test_forged_states_on_an_open_swarm_are_counted_and_change_nothing(make_swarm, swarm) -> None:  # type: ignore[no-untyped-def]
    params, ref, sw = started(make_swarm, hub=False)
    keys = wire.Keys(swarm)
    t = sw.last_t()
    corner = (params.radius, params.radius)
    with zenoh.open(zenoh_conf("client", [sw.endpoint])) as s:
        # Agent 2 in the far corner with a fresh sighting there, for the next ticks: too far to have moved.
        for u in range(t + 1, t + 4):
            fake = wire.State(u, 2, corner, params.a_r_min, True, (*corner, u), (*corner, u)).encode()
            s.put(keys.state(2), fake, congestion_control=zenoh.CongestionControl.BLOCK)

    def counted() -> dict[str, Any] | None:
        tk = sw.ticks()
        agents = tk[-1].get("dropped", {}).get("agents", {}) if tk else {}
        return agents if agents.get("pose") == 3 * (params.n_agents - 1) and agents.get("id") == 3 else None

    # Every other agent: it could not have moved there (pose); agent 2: not its own State (id).
    dropped = wait_for(counted, 10, "every agent to refuse the forged states")
    summary = sw.wait_end(timeout=30)
    assert set(dropped) == {"pose", "id"}, dropped
    assert_is_the_simulators_run(sw, ref, summary, params)


LURE = (3.8, 0.2)  # a far corner of the arena
LIAR_RUN = {"n_agents": 6, "k": 5, "arena": 4.0, "seed": 1, "steps": 300, "policy": "nonevasive"}


Run = tuple[list[dict[str, Any]], dict[str, Any]]


def run_with_liar(procs: Procs, files: certs.SecureFiles, endpoint: str, swarm: str, tag: str, check: bool,
                  mute: bool = False, hub: bool = False, no_proof: bool = False) -> Run:  # fmt: skip
    """A swarm whose last agent is the liar (or, `mute`, says nothing; or,
    `no_proof`, lies without any signature); the honest agents check
    attestations if `check`, and read the hub's bundles (with its own
    credentials) if `hub`."""
    params = Params.from_dict(LIAR_RUN)
    liar = params.n_agents - 1
    common = ["--swarm", swarm, "--connect", endpoint, *param_args(LIAR_RUN)]
    log, summary = procs.dir / f"{tag}.jsonl", procs.dir / f"{tag}.json"
    cfg = files.configs
    monitor = ["--zenoh-config", str(cfg["monitor"]), "--log", str(log), "--quiet", "--positions"]
    procs.start(f"{tag}-monitor", zswarm_cmd("monitor", *monitor, *common))
    world = ["--zenoh-config", str(cfg["world"]), "--sign-key", str(files.sign_key), "--wait-monitor"]
    world += ["--start-timeout", "30", "--summary", str(summary)]
    procs.start(f"{tag}-world", zswarm_cmd("world", *world, *common))
    if hub:
        proc = procs.start(f"{tag}-hub", zswarm_cmd("hub", "--zenoh-config", str(cfg["hub"]), *common),
                           stdout=True)  # fmt: skip
        assert proc.stdout is not None
        assert proc.stdout.readline().startswith(b"ready"), procs.log(f"{tag}-hub")
    for i in range(liar):
        # stats every 0.1 s: a run may end within the default 1 s, before any reached the monitor
        agent = ["--id", str(i), "--zenoh-config", str(cfg[f"agent{i}"]), "--stats-period", "0.1"]
        agent += ["--world-key", str(files.verify_key)] if check else []
        agent += ["--hub"] if hub else []
        procs.start(f"{tag}-agent{i}", zswarm_cmd("agent", *agent, *common))
    script = [sys.executable, str(ROOT / "tests" / "integration" / "liar.py")]
    script += ["--zenoh-config", str(cfg[f"agent{liar}"]), "--connect", endpoint, "--swarm", swarm]
    script += ["--id", str(liar), "--n", str(params.n_agents), "--arena", str(params.arena)]
    script += ["--lure", *map(str, LURE), "--a-r", str(params.a_r_min)]
    script += ["--params", json.dumps(params.to_dict())]
    procs.start(f"{tag}-liar", script + ["--mute"] * mute + ["--no-proof"] * no_proof)
    assert procs.wait(f"{tag}-world", 120) == 0, procs.log(f"{tag}-world")
    procs.wait(f"{tag}-monitor", 5)
    stop(procs, f"{tag}-liar")
    for i in range(liar):
        if hub:
            assert "reading the hub's bundles" in procs.log(f"{tag}-agent{i}"), procs.log(f"{tag}-agent{i}")
        stop(procs, f"{tag}-agent{i}")
        assert "Traceback" not in procs.log(f"{tag}-agent{i}")
    if hub:
        stop(procs, f"{tag}-hub")
        assert "Traceback" not in procs.log(f"{tag}-hub")
    return ticks(read_jsonl(log)), json.loads(summary.read_text())


def honest(tk: list[dict[str, Any]], liar: int) -> np.ndarray:
    """The honest agents' poses, tick by tick."""
    return np.array(
        [np.array(r["x"]).reshape(-1, 2)[[q for q, i in enumerate(r["ids"]) if i != liar]] for r in tk]
    )


@pytest.mark.slow  # beside it in the default run: test_hostile's insiders
def test_a_lying_insider_lures_an_access_controlled_swarm_but_not_one_that_checks_attestations(
    procs: Procs, swarm: str, tmp_path: Path
) -> None:
    params = Params.from_dict(LIAR_RUN)
    liar, n_honest, steps = params.n_agents - 1, params.n_agents - 1, params.steps
    files, endpoint = secure_router(procs, tmp_path, swarm, params.n_agents)
    lured_tk, lured = run_with_liar(procs, files, endpoint, swarm, "lured", check=False)
    safe_tk, safe = run_with_liar(procs, files, endpoint, swarm, "safe", check=True)
    mute_tk, mute = run_with_liar(procs, files, endpoint, swarm, "mute", check=True, mute=True)
    # The honest agents' share of ticks spent tracking (the liar reports S every tick it lies).
    lies = {"lured": steps, "safe": steps, "mute": 0}
    runs = {"lured": lured, "safe": safe, "mute": mute}
    theta = {k: (r["engaged"] - lies[k]) / (n_honest * steps) for k, r in runs.items()}
    print(json.dumps({"xi": {k: r["xi"] for k, r in runs.items()}, "theta_honest": theta}))
    # Access control alone: every honest agent tracks the lie, nearly every tick.
    assert theta["lured"] > 0.9, theta
    # Checking attestations: every lie refused and counted, and the honest
    # agents do exactly what they do beside an agent that says nothing.
    # The monitor's counters come from the agents' stats (every 0.1 s here),
    # so at the last tick they are a lower bound of what was refused.
    refused = safe_tk[-1].get("dropped", {}).get("agents", {})
    assert set(refused) == {"attest"} and refused["attest"] > 0, refused
    assert np.abs(honest(safe_tk, liar) - honest(mute_tk, liar)).max() <= 1e-9
    assert (safe["covered"], safe["xi"]) == (mute["covered"], mute["xi"])
    assert theta["safe"] == theta["mute"] < theta["lured"]
    assert np.abs(honest(lured_tk, liar) - honest(mute_tk, liar)).max() > 0.5, "the lie changed nothing"
    assert 0 == safe["late_ticks"] == lured["late_ticks"] == mute["late_ticks"]


@pytest.mark.slow  # beside it in the default run: up --secure's own tests here
def test_a_launch_file_with_secure_true_runs_a_swarm_on_tls_with_every_processs_credentials(
    swarm: str, tmp_path: Path
) -> None:
    plan = tmp_path / "plan.toml"
    plan.write_text(f"""
swarm = "{swarm}"
secure = true
[params]
n_agents = 3
k = 2
arena = 8.0
seed = 5
steps = 40
[[host]]
name = "here"
address = "127.0.0.1"
[router]
host = "here"
port = {free_port()}
[[process]]
kind = "world"
host = "here"
flags = ["--lockstep", "--wait-monitor", "--start-timeout", "30"]
[[process]]
kind = "monitor"
host = "here"
[[agents]]
ids = "0-2"
host = "here"
""")
    run_dir = tmp_path / "run"
    argv = zswarm_cmd("up", "--plan", str(plan), "--run-dir", str(run_dir), "--quiet")
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    folder = tmp_path / "plan.secure"
    assert f"secure: made TLS certificates, passwords and access control in {folder}" in done.stdout
    assert json.loads((run_dir / "summary.json").read_text())["ticks"] == 40
    # Every process logged in with its own files, on tls/; the world signs and the agents check.
    table = {p["name"]: p["args"] for p in json.loads((run_dir / "processes.json").read_text())}
    assert set(table) == {"router", "world", "monitor", "agent0", "agent1", "agent2"}
    for name, args in table.items():
        assert args[args.index("--zenoh-config") + 1] == str(folder / f"{name}.json5"), args
        endpoint = args[args.index("--listen" if name == "router" else "--connect") + 1]
        assert endpoint.startswith("tls/127.0.0.1:"), args
    assert "--sign-key" in table["world"] and all("--world-key" in table[f"agent{i}"] for i in range(3))
    # The same files again: a second run reuses them (robots hold copies).
    again = subprocess.run([*argv[:-3], "--run-dir", str(tmp_path / "again"), "--quiet"], capture_output=True,
                           text=True, timeout=120, cwd=tmp_path)  # fmt: skip
    assert again.returncode == 0 and "secure: TLS" in again.stdout, again.stdout + again.stderr


# slow: the default run keeps the lying insider without a hub (above)
@pytest.mark.slow
def test_through_the_hub_a_secure_swarm_still_refuses_the_lying_insider(
    procs: Procs, swarm: str, tmp_path: Path
) -> None:
    """The hub, under access control, carries each State's attestation in its
    bundles: agents reading only bundles refuse the liar's offers and do what
    they do beside an insider who says nothing, and what they do directly."""
    params = Params.from_dict(LIAR_RUN)
    liar = params.n_agents - 1
    files, endpoint = secure_router(procs, tmp_path, swarm, params.n_agents)
    safe_tk, safe = run_with_liar(procs, files, endpoint, swarm, "hub-safe", check=True, hub=True)
    mute_tk, mute = run_with_liar(procs, files, endpoint, swarm, "hub-mute", check=True, mute=True, hub=True)
    direct_tk, direct = run_with_liar(procs, files, endpoint, swarm, "direct-safe", check=True)
    # A lie with no signature at all: no row of a tick's bundle is attested,
    # so the bundle carries no attestation columns (this crashed every honest agent).
    bare_tk, bare = run_with_liar(procs, files, endpoint, swarm, "hub-bare", check=True, hub=True,
                                  no_proof=True)  # fmt: skip
    for tk in (safe_tk, bare_tk):
        refused = tk[-1].get("dropped", {}).get("agents", {})
        assert set(refused) == {"attest"} and refused["attest"] > 0, refused
    assert np.abs(honest(safe_tk, liar) - honest(mute_tk, liar)).max() <= 1e-9
    assert np.abs(honest(bare_tk, liar) - honest(mute_tk, liar)).max() <= 1e-9
    assert np.abs(honest(safe_tk, liar) - honest(direct_tk, liar)).max() <= 1e-9
    assert (safe["covered"], safe["xi"]) == (mute["covered"], mute["xi"]) == (direct["covered"], direct["xi"])
    assert (bare["covered"], bare["xi"]) == (mute["covered"], mute["xi"])
    assert 0 == safe["late_ticks"] == mute["late_ticks"] == bare["late_ticks"]


@dataclass
class SecureUp:
    code: int
    text: str  # up's stdout
    log: str  # its stderr
    run_dir: Path
    rec: Path


@pytest.fixture(scope="module")
def secure_up(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureUp]:
    """One `zswarm up --secure --dash --record` of 40 ticks, for the two tests
    after it: the hub, the dashboard and the recorder each get their own
    credentials from it (the hub gets the same ones without the other two:
    what `up` gives a process does not depend on which others run)."""
    d = tmp_path_factory.mktemp("secure_up")
    procs = Procs(d)
    try:
        run_dir, rec = d / "run", d / "run.mcap"
        argv = ["--n-agents", "3", "--k", "2", "--arena", "8", "--ticks", "40", "--run-dir", str(run_dir)]
        swarm = "t" + uuid.uuid4().hex[:10]
        up = procs.start("up", zswarm_cmd("up", "--secure", "--dash", "--record", str(rec), *argv, "--quiet",
                                          "--swarm", swarm), stdout=True)  # fmt: skip
        out, _ = up.communicate(timeout=120)
        yield SecureUp(up.returncode, out.decode(), procs.log("up"), run_dir, rec)
    finally:
        procs.stop_all()


def test_up_secure_starts_the_hub_with_its_own_credentials(secure_up: SecureUp) -> None:
    run_dir, text = secure_up.run_dir, secure_up.text
    assert secure_up.code == 0, text + secure_up.log
    assert "started hub, world, monitor and 3 agents" in text, text
    table = {p["name"]: p["args"] for p in json.loads((run_dir / "processes.json").read_text())}
    hub = table["hub"]
    assert hub[hub.index("--zenoh-config") + 1] == str(run_dir / "secure" / "hub.json5"), hub
    assert all("--hub" in table[f"agent{i}"] and "--world-key" in table[f"agent{i}"] for i in range(3))
    assert json.loads((run_dir / "summary.json").read_text())["ticks"] == 40
    said = [(run_dir / f"agent{i}.log").read_text() for i in range(3)]
    assert all("reading the hub's bundles" in text for text in said), said


def test_doctor_with_the_monitors_credentials_lists_a_secure_swarms_processes(
    procs: Procs, swarm: str, tmp_path: Path
) -> None:
    files, endpoint = secure_router(procs, tmp_path, swarm, 2)
    keys = wire.Keys(swarm)
    with (
        zenoh.open(tls_conf(endpoint, files.configs["agent0"])) as a0,
        zenoh.open(tls_conf(endpoint, files.configs["world"])) as world,
        zenoh.open(tls_conf(endpoint, files.configs["monitor"])) as monitor,
    ):
        held = [a0.liveliness().declare_token(keys.agent_alive(0)),
                world.liveliness().declare_token(keys.world_alive)]  # fmt: skip

        def tokens() -> set[str]:  # as the doctor, with the monitor's credentials, will see them
            replies = monitor.liveliness().get(keys.all_alive, timeout=1.0)
            return {str(r.ok.key_expr) for r in replies if r.ok is not None}

        wait_for(lambda: {keys.agent_alive(0), keys.world_alive} <= tokens(), 10, "both tokens at the router")
        done = subprocess.run(
            zswarm_cmd("doctor", "--zenoh-config", str(files.configs["monitor"]), "--connect", endpoint,
                       "--swarm", swarm, "--agents", "2", "--listen-time", "0.5"),
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        del held
    alive = [line for line in done.stdout.splitlines() if "alive" in line]
    listed = [line for line in alive if f"OK   alive: on swarm {swarm!r}:" in line]
    assert listed and "world" in listed[0] and "agents 0 (1)" in listed[0], done.stdout + done.stderr
    assert any("agents 1 of 2 are not alive" in line for line in alive), done.stdout


def test_up_secure_with_the_dashboard_and_the_recorder_gives_each_a_read_only_user(
    secure_up: SecureUp,
) -> None:
    from zswarm.record.reader import Recording

    run_dir, rec, text = secure_up.run_dir, secure_up.rec, secure_up.text
    assert secure_up.code == 0, text + secure_up.log
    assert "dashboard http://127.0.0.1:" in text and f"recording into {rec}" in text, text
    table = {p["name"]: p["args"] for p in json.loads((run_dir / "processes.json").read_text())}
    for name in ("dash", "record"):
        args = table[name]
        assert args[args.index("--zenoh-config") + 1] == str(run_dir / "secure" / f"{name}.json5"), args
    ticks_seen = {wire.tick_number(raw) for key, raw, _ in Recording(rec).payloads() if key.endswith("/tick")}
    assert ticks_seen == set(range(40)), sorted(ticks_seen)
