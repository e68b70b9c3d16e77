"""Parity under faults over real processes: `zswarm up` in lockstep with a fault
plan that kills agents and restarts one gives the simulator's trajectory with
the same plan, tick for tick and bit for bit (docs/faults.md, "Faults between
ticks")."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from zswarm.core.membership import Membership
from zswarm.core.state import initial_world
from zswarm.faults import plan as plans
from zswarm.params import Params
from zswarm.sim import engine
from zswarm.sim.runner import SimFaults, run_one

from .conftest import Procs, free_port, read_jsonl, ticks, zswarm_cmd

pytestmark = pytest.mark.integration

PACE = 50.0  # ticks a second: the plan's seconds are ticks of 1 / PACE, in up and in the simulator
# Two agents killed at tick 40, one of them started again 0.8 s (40 ticks) later.
PLAN = """
seed = 4
[[fault]]
at_tick = 40
action = "kill"
target = "agents:1"
[[fault]]
at_tick = 40
action = "kill"
target = "agents:4"
restart_after_s = 0.8
"""
RUN = ["--agents", "6", "--k", "3", "--memory", "20", "--arena", "4", "--policy", "evasive",
       "--ticks", "150", "--seed", "5"]  # fmt: skip


def test_a_lockstep_run_with_kills_and_a_restart_equals_the_simulator(
    procs: Procs, tmp_path: Path, swarm: str
) -> None:
    plan_path = tmp_path / "plan.toml"
    plan_path.write_text(PLAN)
    run_dir = tmp_path / "run"
    up = procs.start("up", zswarm_cmd(
        "up", *RUN, "--pace", str(PACE), "--faults", str(plan_path), "--positions", "--quiet",
        "--run-dir", str(run_dir), "--swarm", swarm, "--listen", f"tcp/127.0.0.1:{free_port()}",
    ), stdout=True)  # fmt: skip
    out, _ = up.communicate(timeout=90)
    assert up.returncode == 0, out.decode() + procs.log("up")

    # the simulator, with the parameters the run wrote and the same plan
    params = Params.from_toml(run_dir / "params.toml")
    faults = SimFaults.of_plan(plans.load(plan_path), params, tick_s=1.0 / PACE)
    members = faults.members
    assert members.outages == ((1, 40, None), (4, 40, 80))
    ref = engine.run_members(initial_world(params), params, params.steps, members, record=True)
    assert ref.trace is not None and ref.covered > 0 and ref.engaged > 0, "too quiet to test parity"
    assert ref.trace.tracking[39, 4], "agent 4 leaves tracking: its return with the initial memory shows"
    late = engine.run_members(
        initial_world(params), params, params.steps, Membership.of(6, [(1, 40, None), (4, 40, 81)])
    )
    assert late.world.agents.x.tobytes() != ref.world.agents.x.tobytes(), "a return one tick late shows"

    records = read_jsonl(run_dir / "monitor.jsonl")
    tk = ticks(records)
    assert [r["t"] for r in tk] == list(range(params.steps)), "every tick logged once"
    for r in tk:
        t = r["t"]
        ids = np.flatnonzero(members.alive(t)).tolist()
        assert r["ids"] == ids, f"tick {t}: roster {r['ids']}, the plan's {ids}"
        assert r["late"] == [], f"tick {t} closed without a command of {r['late']}"
        x = np.array(r["x"], dtype=np.float64).reshape(-1, 2)
        assert x.tobytes() == ref.trace.x[t][ids].tobytes(), f"tick {t}: positions differ"

    summary = json.loads((run_dir / "summary.json").read_text())
    sim = run_one(params, faults=faults)
    assert (
        (summary["covered"], summary["engaged"]) == (ref.covered, ref.engaged) == (sim.covered, sim.engaged)
    )
    assert (summary["xi"], summary["theta"]) == (sim.xi, sim.theta)
    end = records[-1]
    assert end["event"] == "end" and (end["xi"], end["theta"]) == (sim.xi, sim.theta)

    # the timeline: the kills at tick 40, the restart before tick 80, no hold that timed out
    events = [r for r in records if r.get("event") not in (None, "start", "end")]
    kills = [e for e in events if e["event"] == "fault_kill"]
    assert sorted(e["subject"] for e in kills) == ["agent/1", "agent/4"] and {e["t"] for e in kills} == {39}
    restart = [e for e in events if e["event"] == "process_restart" and e["subject"] == "agent/4"]
    assert len(restart) == 1 and restart[0]["t"] < 80
    assert not [e for e in events if e["event"] == "hold_timeout"]
    world_log = (run_dir / "world.log").read_text()
    assert "tick 40: holding for the fault plan's membership: agent(s) 1,4 to leave" in world_log
    assert json.loads((run_dir / "membership.json").read_text())["outages"] == members.to_list(), (
        "up's is the simulator's"
    )
