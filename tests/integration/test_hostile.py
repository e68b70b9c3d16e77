"""Hostile traffic over real processes (the clients of tests/integration/hostile.py).

A burst of forged Ticks never wedges the monitor of an open swarm: the run
goes on, every tick is logged once and the run's result is the world's (and
the simulator's). A world that signs its Ticks leaves a monitor with its
key logging exactly the world's run, every forged Tick refused. An insider
whose States the checks refuse makes no tick wait for a deadline, and is
quarantined by name.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from zswarm.core.state import initial_world
from zswarm.params import Params
from zswarm.security import attest
from zswarm.sim import engine

from .conftest import ROOT, Procs, Swarm, param_args, read_jsonl, zswarm_cmd
from .test_malformed import assert_is_the_simulators_run
from .test_secure import secure_router

pytestmark = pytest.mark.integration

RUN = {"n_agents": 5, "k": 3, "arena": 8.0, "seed": 5, "steps": 400}


def hostile(procs: Procs, name: str, attack: str, sw: Swarm, *flags: str) -> None:
    """Start a hostile client against the swarm, and wait for its ready line."""
    p = sw.params
    argv = [sys.executable, str(ROOT / "tests" / "integration" / "hostile.py"), attack, "--connect",
            sw.endpoint, "--swarm", sw.swarm, "--n", str(p["n_agents"]), "--arena", str(p["arena"]),
            "--steps", str(p["steps"]), *flags]  # fmt: skip
    proc = procs.start(name, argv, stdout=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().startswith(b"ready"), procs.log(name)


def reference() -> tuple[Params, engine.EngineResult]:
    params = Params.from_dict(RUN)
    ref = engine.run(initial_world(params), params, params.steps, record=True)
    return params, ref


def events(sw: Swarm, kind: str) -> list[dict[str, Any]]:
    return [r for r in sw.records() if r.get("event") == kind]


def test_a_burst_of_forged_ticks_never_wedges_an_open_swarm(make_swarm, procs: Procs) -> None:  # type: ignore[no-untyped-def]
    params, ref = reference()
    sw = make_swarm(RUN)
    sw.start(world_args=["--pace", "100"], monitor_args=["--positions"])
    sw.wait_tick(50, 30)
    # 240 forged ticks, two past each real one: for about 1.2 s every tick has a forged twin.
    hostile(procs, "forger", "ticks", sw, "--count", "240")
    summary = sw.wait_end(timeout=60)
    assert procs.wait("forger", 10) == 0
    # The world's own result is the simulator's: nothing it did was disturbed.
    assert (summary["covered"], summary["engaged"], summary["late_ticks"]) == (ref.covered, ref.engaged, 0)
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(params.steps)), "a tick was lost or logged twice"
    end = events(sw, "end")[0]
    assert (end["xi"], end["theta"]) == (summary["xi"], summary["theta"]), "the log ends on a forged chain"
    conflicts = events(sw, "tick_conflict")
    assert conflicts and end["untrusted"].get("conflict", 0) >= len(conflicts), end
    # A forged tick logged (the monitor cannot tell it from the real one: it
    # put every agent in the corner) has the world's own as its rival; every
    # other tick logged is the world's, and after the burst all of them are.
    assert ref.trace is not None
    forged = [r["t"] for r in tk if not np.array(r["x"]).any()]
    assert forged and all(np.abs(np.array(r["x"]) - ref.trace.x[r["t"]]).max() <= 1e-9
                          for r in tk if r["t"] not in forged)  # fmt: skip
    walls = {r["t"]: r["wall"] for r in tk}
    last = max(forged)
    assert walls[last + 1] - walls[last] < 1.0, "the run did not resume within a second of the burst"
    for name in ("world", "monitor", *[f"agent{i}" for i in range(params.n_agents)]):
        assert "Traceback" not in procs.log(name), procs.log(name)


def test_a_monitor_with_the_worlds_key_logs_the_worlds_run_and_refuses_every_forged_tick(
    make_swarm, procs: Procs, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    params, ref = reference()
    private, public = attest.new_key_pair()
    sign, verify = tmp_path / "world-sign.key", tmp_path / "world-sign.pub"
    sign.write_bytes(private)
    verify.write_bytes(public)
    sw = make_swarm(RUN)
    sw.start(world_args=["--pace", "100", "--sign-key", str(sign)],
             monitor_args=["--positions", "--world-key", str(verify)])  # fmt: skip
    sw.wait_tick(50, 30)
    hostile(procs, "forger", "ticks", sw, "--count", "240")
    summary = sw.wait_end(timeout=60)
    assert procs.wait("forger", 10) == 0
    assert_is_the_simulators_run(sw, ref, summary, params)  # every tick logged is the world's
    end = events(sw, "end")[0]
    assert end["untrusted"] == {"signature": 240}, end
    assert not events(sw, "tick_conflict")


INSIDER_RUN = {"n_agents": 6, "k": 5, "arena": 4.0, "seed": 1, "steps": 300, "policy": "nonevasive"}


def test_an_insider_whose_states_are_refused_never_makes_a_secure_swarm_wait(
    procs: Procs, swarm: str, tmp_path: Path
) -> None:
    """Through the hub and with every process's credentials, the last agent
    is an insider whose every State fails the checks: nobody waits for it
    (no tick waits for a deadline), and the hub names it in a quarantine event."""
    params = Params.from_dict(INSIDER_RUN)
    insider = params.n_agents - 1
    files, endpoint = secure_router(procs, tmp_path, swarm, params.n_agents)
    cfg = files.configs
    common = ["--swarm", swarm, "--connect", endpoint, *param_args(INSIDER_RUN)]
    log, summary = tmp_path / "monitor.jsonl", tmp_path / "summary.json"
    monitor = ["--zenoh-config", str(cfg["monitor"]), "--world-key", str(files.verify_key), "--log", str(log)]
    procs.start("monitor", zswarm_cmd("monitor", *monitor, "--quiet", *common))
    hub = procs.start("hub", zswarm_cmd("hub", "--zenoh-config", str(cfg["hub"]), *common), stdout=True)
    assert hub.stdout is not None and hub.stdout.readline().startswith(b"ready"), procs.log("hub")
    procs.start("world", zswarm_cmd("world", "--zenoh-config", str(cfg["world"]), "--sign-key",
                                    str(files.sign_key), "--wait-monitor", "--start-timeout", "30",
                                    "--summary", str(summary), *common))  # fmt: skip
    for i in range(insider):
        procs.start(f"agent{i}", zswarm_cmd("agent", "--id", str(i), "--zenoh-config", str(cfg[f"agent{i}"]),
                                            "--world-key", str(files.verify_key), "--hub", "--stats-period",
                                            "0.1", *common))  # fmt: skip
    script = [sys.executable, str(ROOT / "tests" / "integration" / "hostile.py"), "refuse", "--connect",
              endpoint, "--zenoh-config", str(cfg[f"agent{insider}"]), "--swarm", swarm, "--n",
              str(params.n_agents), "--arena", str(params.arena), "--id", str(insider),
              "--params", json.dumps(params.to_dict())]  # fmt: skip
    proc = procs.start("insider", script, stdout=True)
    assert proc.stdout is not None and proc.stdout.readline().startswith(b"ready"), procs.log("insider")
    assert procs.wait("world", 120) == 0, procs.log("world")
    procs.wait("monitor", 5)
    records = read_jsonl(log)
    end = next(r for r in records if r.get("event") == "end")
    done = json.loads(summary.read_text())
    # Every State of the insider refused by the hub; not one tick waited for
    # a deadline, at the hub, at an agent or at the world.
    dropped = end["dropped"]
    assert dropped["hub"].get("sighting", 0) >= 1 and dropped["hub"].get("quarantined", 0) >= 1, dropped
    assert "partial" not in dropped.get("hub", {}) and "partial" not in dropped.get("agents", {}), dropped
    assert done["late_ticks"] == 0 and done["ticks"] == params.steps
    named = [r for r in records if r.get("event") == "quarantine"]
    assert named and named[0]["subject"] == f"agent/{insider}" and named[0]["source"] == "hub", named
    for name in ("world", "hub", "monitor", *[f"agent{i}" for i in range(insider)]):
        assert "Traceback" not in procs.log(name), procs.log(name)
