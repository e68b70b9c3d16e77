"""User/password auth and per-agent access control (`zswarm acl`) on a real router.

The wire promises that agent i writes only under ``zswarm/<swarm>/agent/<i>/``;
with the router config of `zswarm acl` the router enforces it. These
tests prove the rules let the real processes run a swarm, and that a session
logged in as agent 1 cannot write agent 2's keys.
"""

from __future__ import annotations

import json
import queue
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from zswarm import testing, wire
from zswarm.core.state import initial_world
from zswarm.params import Params
from zswarm.security import acl
from zswarm.sim import engine

from .conftest import Procs, free_port, param_args, read_jsonl, ticks, wait_for, zenoh_conf, zswarm_cmd

pytestmark = pytest.mark.integration

RUN: dict[str, Any] = {
    "n_agents": 3, "k": 2, "arena": 8.0, "memory": 20, "policy": "evasive", "seed": 5, "steps": 80,
}  # fmt: skip


def start_router(procs: Procs, swarm: str, config: Path) -> str:
    """A router with the given config on a free port; its endpoint once it listens."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = procs.start(
        "router",
        zswarm_cmd("router", "--zenoh-config", str(config), "--listen", endpoint, "--swarm", swarm),
        stdout=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().decode()
    assert line.startswith("ready"), f"router did not start: {line!r} {procs.log('router')}"
    return endpoint


def client_conf(endpoint: str, user: str | None, password: str | None) -> zenoh.Config:
    conf = zenoh_conf("client", [endpoint])
    if user is not None:
        conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    return conf


@contextmanager
def session_as(endpoint: str, user: str, password: str) -> Iterator[zenoh.Session]:
    s = zenoh.open(client_conf(endpoint, user, password))
    try:
        yield s
    finally:
        s.close()


@pytest.fixture
def cfg(tmp_path: Path, swarm: str) -> dict[str, Path]:
    """The configs as `zswarm acl` writes them."""
    out = tmp_path / "acl"
    argv = zswarm_cmd("acl", "--swarm", swarm, "--agents", str(RUN["n_agents"]), "--out", str(out))
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    names = ["router", "users", "world", "hub", "monitor", *[f"agent{i}" for i in range(RUN["n_agents"])]]
    return {n: out / ("users.txt" if n == "users" else f"{n}.json5") for n in names}


@pytest.mark.parametrize(
    "hub", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["direct", "hub"]
)  # through the hub: the slow set's
def test_the_rules_let_world_monitor_and_agents_run_a_lockstep_swarm(
    procs: Procs, swarm: str, cfg: dict[str, Path], tmp_path: Path, hub: bool
) -> None:
    params = Params.from_dict(RUN)
    ref = engine.run(initial_world(params), params, params.steps, record=True)
    assert ref.trace is not None
    endpoint = start_router(procs, swarm, cfg["router"])
    common = ["--swarm", swarm, "--connect", endpoint, *param_args(RUN)]
    log, summary = tmp_path / "monitor.jsonl", tmp_path / "summary.json"
    procs.start("monitor", zswarm_cmd("monitor", "--zenoh-config", str(cfg["monitor"]), "--log", str(log),
                                      "--quiet", "--positions", *common))  # fmt: skip
    procs.start("world", zswarm_cmd("world", "--zenoh-config", str(cfg["world"]), "--wait-monitor",
                                    "--start-timeout", "30", "--summary", str(summary), *common))  # fmt: skip
    via = []
    if hub:
        proc = procs.start("hub", zswarm_cmd("hub", "--zenoh-config", str(cfg["hub"]), *common), stdout=True)
        assert proc.stdout is not None and proc.stdout.readline().startswith(b"ready"), procs.log("hub")
        via = ["--hub"]
    for i in range(params.n_agents):
        procs.start(f"agent{i}", zswarm_cmd("agent", "--id", str(i), "--zenoh-config", str(cfg[f"agent{i}"]),
                                            *via, *common))  # fmt: skip
    code = procs.wait("world", 30)
    assert code == 0, procs.log("world")
    procs.wait("monitor", 5)
    result = json.loads(summary.read_text())
    assert result["ticks"] == params.steps and result["late_ticks"] == 0, result
    tk = ticks(read_jsonl(log))
    assert [r["t"] for r in tk] == list(range(params.steps)), "the monitor got every Tick"
    # Every agent got its Obs (it is in each roster and never late: the world
    # got its Cmd) and the others' states: the run is the simulator's.
    for r in tk:
        assert r["ids"] == list(range(params.n_agents)) and r["late"] == [], r
        assert np.abs(np.array(r["x"]) - ref.trace.x[r["t"]]).max() <= 1e-9, f"tick {r['t']} differs"
        assert "dropped" not in r, r
    assert (result["covered"], result["engaged"]) == (ref.covered, ref.engaged)
    # Agents waited for no missing state (they would wait 0.5 s per tick).
    assert float(np.median([r["duration_ms"] for r in tk])) < 250
    for name in ("router", "world", "monitor", "agent0"):
        assert "Traceback" not in procs.log(name), procs.log(name)
    # Through the hub, the rules must let its bundles reach the agents: each
    # says so when the hub's token comes (before its first tick, or later
    # when it switches from reading directly).
    names = [f"agent{i}" for i in range(params.n_agents)]
    if hub:
        said = [procs.log(n) for n in names]
        assert all("reading the hub's bundles" in text for text in said), said
    else:
        said = [procs.log(n) for n in names]
        assert not any("hub's bundles" in text or "no hub" in text for text in said), said


def state(i: int, t: int) -> bytes:
    return testing.state(i, t, (1.0, 2.0), a_r=2.0, s=False, own=testing.EMPTY, offer=testing.EMPTY).encode()


def cmd(i: int, t: int) -> bytes:
    return testing.cmd(i, t, (0.05, 0.0), s=False).encode()


def obs(i: int, t: int) -> bytes:
    return testing.obs(i, t, x=(3.0, 3.0), targets=(), roster=(0, 1, 2), joined=False, lockstep=True,
                       wait=0.5).encode()  # fmt: skip


def test_an_agent_cannot_write_another_agents_keys_and_a_wrong_password_is_refused(
    procs: Procs, swarm: str, cfg: dict[str, Path]
) -> None:
    endpoint = start_router(procs, swarm, cfg["router"])
    pw = acl.read_users(cfg["users"])
    keys = wire.Keys(swarm)
    got: queue.SimpleQueue[tuple[str, str, bytes]] = queue.SimpleQueue()

    def data(reader: str) -> Callable[[zenoh.Sample], None]:
        return lambda s: got.put((reader, str(s.key_expr), s.payload.to_bytes()))

    def token(s: zenoh.Sample) -> None:
        got.put(("world", str(s.key_expr), b"+" if s.kind == zenoh.SampleKind.PUT else b"-"))

    block = zenoh.CongestionControl.BLOCK
    remote = zenoh.Locality.REMOTE  # every sample below passed the router
    with (
        session_as(endpoint, "agent0", pw["agent0"]) as a0,
        session_as(endpoint, "agent1", pw["agent1"]) as a1,
        session_as(endpoint, "agent2", pw["agent2"]) as a2,
        session_as(endpoint, "world", pw["world"]) as world,
        session_as(endpoint, "monitor", pw["monitor"]) as monitor,
    ):
        held: list[object] = [a0.liveliness().declare_token(keys.agent_alive(0))]

        def token_known() -> bool:  # so the world's subscriber gets agent 0's token from its history
            return any(r.ok is not None for r in monitor.liveliness().get(keys.agent_alive(0), timeout=1.0))

        wait_for(token_known, 10, "agent 0's token at the router")
        held += [
            a0.declare_subscriber(keys.all_states, data("agent0"), allowed_origin=remote),
            world.declare_subscriber(keys.all_cmds, data("world"), allowed_origin=remote),
            world.liveliness().declare_subscriber(keys.all_agent_alive, token, history=True),
            world.liveliness().declare_subscriber(keys.router_alive, token, history=True),
            monitor.declare_subscriber(keys.tick, data("monitor"), allowed_origin=remote),
            a2.declare_subscriber(keys.obs(2), data("agent2"), allowed_origin=remote),
            a1.declare_subscriber(keys.obs(1), data("agent1"), allowed_origin=remote),
            a1.declare_subscriber(keys.obs(2), data("agent1"), allowed_origin=remote),  # not its own: refused
        ]
        time.sleep(0.5)  # let the declarations reach the writers
        # Agent 1 speaks for agent 2 (state, command, token) and for the world (an Obs, a Tick) ...
        forged_puts = [  # (who would hear it, key, payload)
            ("agent0", keys.state(2), state(2, 7)),
            ("world", keys.cmd(2), cmd(2, 7)),
            ("agent2", keys.obs(2), obs(2, 7)),
            ("monitor", keys.tick, b"forged tick"),
        ]
        for _, key, raw in forged_puts:
            a1.put(key, raw, congestion_control=block)
        held.append(a1.liveliness().declare_token(keys.agent_alive(2)))
        forged = {*forged_puts, ("world", keys.agent_alive(2), b"+")}
        # ... then for itself. Agent 2 and the world write their own keys, so
        # what is missing below was refused by the router, not unheard; and
        # agent 1 does not read agent 2's observation.
        own = a1.liveliness().declare_token(keys.agent_alive(1))
        writes = [(a1, keys.state(1), state(1, 8)), (a1, keys.cmd(1), cmd(1, 8)),
                  (a2, keys.state(2), state(2, 8)), (a2, keys.cmd(2), cmd(2, 8)),
                  (world, keys.obs(1), obs(1, 8)), (world, keys.obs(2), obs(2, 8)),
                  (world, keys.tick, b"world tick")]  # fmt: skip
        for writer, key, raw in writes:
            writer.put(key, raw, congestion_control=block)
        expected = {
            ("world", keys.router_alive, b"+"),  # the world holds the run while the router is gone
            ("world", keys.agent_alive(0), b"+"),
            ("world", keys.agent_alive(1), b"+"),
            ("agent0", keys.state(1), state(1, 8)),
            ("world", keys.cmd(1), cmd(1, 8)),
            ("agent0", keys.state(2), state(2, 8)),
            ("world", keys.cmd(2), cmd(2, 8)),
            ("agent1", keys.obs(1), obs(1, 8)),
            ("agent2", keys.obs(2), obs(2, 8)),
            ("monitor", keys.tick, b"world tick"),
        }
        seen: list[tuple[str, str, bytes]] = []

        def collect(until: Callable[[], bool], seconds: float) -> None:
            end = time.monotonic() + seconds
            while not until() and time.monotonic() < end:
                with suppress(queue.Empty):
                    seen.append(got.get(timeout=0.05))

        collect(lambda: expected <= set(seen), 10)
        assert expected <= set(seen), f"allowed messages missing: {expected - set(seen)}"
        own.undeclare()  # its departure passes too, or the world would never see it leave
        collect(lambda: False, 1.0)  # a little longer: a forged message would be here by now
        assert ("world", keys.agent_alive(1), b"-") in seen
        assert not forged & set(seen), f"forged messages passed: {forged & set(seen)}"
        assert ("agent1", keys.obs(2), obs(2, 8)) not in seen, "agent 1 read agent 2's observation"

        # `zswarm doctor` with the monitor's credentials reads every process's
        # Info; agent 1 cannot answer for agent 2.
        def answer(key: str, text: bytes) -> Callable[[zenoh.Query], None]:
            return lambda q: q.reply(key, text)  # on its own key, as every process answers

        answers = ((a1, "agent/1", b"agent1"), (a1, "agent/2", b"forged"), (world, "world", b"world"))
        for who, source, text in answers:
            held.append(who.declare_queryable(keys.info(source), answer(keys.info(source), text)))

        def answered() -> set[bytes]:
            replies = monitor.get(keys.all_info, timeout=2.0)
            return {r.ok.payload.to_bytes() for r in replies if r.ok is not None}

        wait_for(lambda: {b"agent1", b"world"} <= answered(), 10, "the queryables at the router")
        infos = {r.ok.payload.to_bytes() for r in monitor.get(keys.all_info, timeout=2.0) if r.ok is not None}
        assert {b"agent1", b"world"} <= infos and b"forged" not in infos, infos
        # ... and lists the swarm's tokens: agent 0's, not the one agent 1 forged.
        tokens = {str(r.ok.key_expr) for r in monitor.liveliness().get(keys.all_alive, timeout=2.0)
                  if r.ok is not None}  # fmt: skip
        assert keys.agent_alive(0) in tokens and keys.agent_alive(2) not in tokens, tokens
        del held

    # Credentials: a wrong password, another agent's password, an unknown
    # user and none at all are refused at once.
    for user, password in (("agent1", pw["agent1"] + "x"), ("agent1", pw["agent2"]), ("agent9", pw["agent1"]),
                           (None, None)):  # fmt: skip
        began = time.monotonic()
        with pytest.raises(zenoh.ZError):
            zenoh.open(client_conf(endpoint, user, password)).close()
        assert time.monotonic() - began < 5
