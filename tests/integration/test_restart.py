"""The world, the monitor and the router killed mid-run: the run goes on to
its end, and the monitor's log holds every tick exactly once."""

from __future__ import annotations

import signal
import subprocess
import time
from typing import Any

import numpy as np
import pytest

from zswarm.core.state import initial_world
from zswarm.net import checkpoint
from zswarm.net.world_logic import DEFAULT_DEADLINE, STATES_WAIT_LOCKSTEP
from zswarm.params import Params
from zswarm.sim import engine

from .conftest import Procs, Swarm, free_port, wait_for, zswarm_cmd

pytestmark = pytest.mark.integration

SMALL = {"n_agents": 5, "k": 3, "arena": 8.0, "seed": 5}


def events(sw: Swarm, kind: str) -> list[dict[str, Any]]:
    return [r for r in sw.records() if r.get("event") == kind]


def start_router(procs: Procs, name: str, endpoint: str, swarm: str) -> subprocess.Popen[bytes]:
    proc = procs.start(name, zswarm_cmd("router", "--listen", endpoint, "--swarm", swarm), stdout=True)
    assert proc.stdout is not None
    line = proc.stdout.readline().decode()
    assert line.startswith("ready"), f"router did not start: {line!r} {procs.log(name)}"
    return proc


def test_a_world_killed_and_restarted_resumes_from_its_checkpoint(make_swarm) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm({**SMALL, "steps": 600})
    path = sw.procs.dir / "world.ckpt"
    world_args = ["--pace", "100", "--checkpoint", str(path)]
    sw.start(world_args=world_args, monitor_args=["--positions"])
    wait_for(lambda: sw.last_t() >= 200, 30, "tick 200")
    command: list[str] = sw.procs.procs["world"].args  # type: ignore[assignment]
    sw.procs.kill("world", signal.SIGKILL)
    sw.procs.wait("world", 5)
    killed_at = sw.last_t()
    sw.procs.start("world", command)  # the same command line
    summary = sw.wait_end(timeout=60)
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(600)), "every tick exactly once"
    assert summary["ticks"] == 600
    assert all(r["alive"] == 5 for r in tk)
    (resume,) = events(sw, "world_resume")
    assert killed_at - 1 <= resume["detail"]["from_tick"] <= killed_at + 2, (killed_at, resume)
    # Exact: everyone stops waiting while the world's token is gone, so the
    # resumed world is blind at most a lease, well within the wait for states.
    detail = resume["detail"]
    wait = STATES_WAIT_LOCKSTEP * DEFAULT_DEADLINE
    assert detail["exact"] and detail["wait_s"] == pytest.approx(wait), resume
    params = Params.from_dict(sw.params)
    ref = engine.run(initial_world(params), params, params.steps, record=True)
    assert ref.trace is not None
    for r in tk:
        assert np.array_equal(np.array(r["x"]), ref.trace.x[r["t"]]), f"tick {r['t']} differs from zswarm sim"
    assert (summary["covered"], summary["engaged"]) == (ref.covered, ref.engaged)
    final = checkpoint.load(path, Params.from_dict(sw.params), sw.swarm)
    assert final is not None and final.t == 600, "the file holds the finished run: a restart starts anew"


def test_a_monitor_killed_and_restarted_fills_its_gap_from_the_worlds_history(make_swarm) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm({**SMALL, "steps": 500})
    sw.start(world_args=["--pace", "100"])
    wait_for(lambda: sw.last_t() >= 150, 30, "tick 150")
    command: list[str] = sw.procs.procs["monitor"].args  # type: ignore[assignment]
    sw.procs.kill("monitor", signal.SIGKILL)
    sw.procs.wait("monitor", 5)
    logged = sw.last_t()
    time.sleep(1.0)  # the world runs on without a monitor: about 100 ticks it must give again
    sw.procs.start("monitor", command)  # the same command line, the same log
    summary = sw.wait_end(timeout=60)
    assert summary["ticks"] == 500
    tk = sw.ticks()
    said = [r for r in sw.records() if r.get("event") in ("monitor_resume", "gap", "untrusted_tick", "end")]
    why = f"{said}\nmonitor: {sw.procs.log('monitor')[-2000:]}"
    assert [r["t"] for r in tk] == list(range(500)), f"every tick exactly once, in order: {why}"
    assert all(r["alive"] == 5 for r in tk)
    (resume,) = events(sw, "monitor_resume")
    assert resume["detail"]["from_tick"] == logged + 1
    gaps = events(sw, "gap")
    assert gaps and all(g["detail"]["filled"] is True for g in gaps), gaps
    filled = {t for g in gaps for t in range(g["detail"]["from"], g["detail"]["to"] + 1)}
    assert filled == {r["t"] for r in tk if r.get("filled")}, "the gap events name the ticks filled"
    assert len(filled) >= 50, "the world ran on while the monitor was gone"
    (end,) = events(sw, "end")
    assert end["missing"] == 0 and end["gaps"] == [], end


@pytest.mark.slow  # the slow set's; the default run keeps test_faults' router killed under supervision
def test_a_router_restarted_on_the_same_port_readmits_every_agent(procs: Procs, swarm: str) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(procs, "router", endpoint, swarm)
    sw = Swarm(procs, swarm, endpoint, {**SMALL, "steps": 500})
    sw.start(world_args=["--pace", "100"])
    wait_for(lambda: sw.last_t() >= 150, 30, "tick 150")
    router.send_signal(signal.SIGKILL)
    router.wait(5)
    cut_at = sw.last_t()
    time.sleep(1.0)
    assert sw.last_t() <= cut_at + 1, "the world holds the run while the router is gone"
    start_router(procs, "router-restarted", endpoint, swarm)
    summary = sw.wait_end(timeout=60)
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(500)), "every tick exactly once"
    assert summary["ticks"] == 500
    assert all(r["alive"] == 5 for r in tk[-100:]), "every agent admitted again"
    assert events(sw, "readmit"), "the readmission is in the timeline"
