"""A resilience point over real processes: `zswarm up` in lockstep with a
fraction of its agents killed at once between two ticks, read back from the
monitor's log, equals the simulator with the same parameters, seed and plan."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from zswarm.params import Params
from zswarm.repro import resilience_processes as procs
from zswarm.repro.resilience import Condition

pytestmark = pytest.mark.integration


# slow: the default run keeps kills and restarts against the simulator (test_fault_parity.py)
@pytest.mark.slow
def test_real_process_points_equal_the_simulator_with_and_without_faults(tmp_path: Path) -> None:
    small = Params(n_agents=5, k=2, steps=100, arena=8.0, seed=3)
    kill, none = Condition("lost", 0.4, 20, 20), Condition("lost", 0.0, 20, 20)
    rows, agreement = procs.process_points(small, [none, kill], seeds=1, spread_seeds=3, out=tmp_path)
    clean, row = rows
    assert clean["equal"], clean["why"]
    assert (clean["applied_at"], clean["fewer_at"], clean["alive_end"]) == (None, None, 5)
    seed = procs.point_seed(small.seed, 0)
    run_dir = tmp_path / f"lost-0.4-seed{seed}"
    recs = [json.loads(line) for line in (run_dir / "monitor.jsonl").read_text().splitlines()]
    end = recs[-1]
    assert end["event"] == "end" and (end["logged"], end["missing"], end["late_ticks"]) == (100, 0, 0)
    assert (row["xi_processes"], row["theta_processes"]) == (end["xi"], end["theta"])
    # two of five agents, drawn as the simulator draws them, killed between ticks 19 and 20: the record
    # of tick 19 fires the kill, and tick 20 is the first with fewer agents alive
    (fault,) = [r for r in recs if r.get("event") == "fault_kill"]
    members = kill.members(small.replace(seed=seed))
    assert members.outages and all(s == 20 for _, s, _ in members.outages)
    assert fault["detail"]["group"] == ",".join(str(i) for i, *_ in members.outages)
    assert (row["applied_at"], row["fewer_at"], row["alive_end"]) == (19, 20, 3)
    assert not [r for r in recs if r.get("event") == "hold_timeout"]
    covered, engaged = procs.simulate(small.replace(seed=seed), members)
    assert (row["xi_sim"], row["theta_sim"]) == (covered / 100, engaged / 500)
    assert row["equal"], row["why"]
    assert (row["xi_processes"], row["theta_processes"]) == (covered / 100, engaged / 500)
    assert [(a["x"], a["runs"], a["sim_runs"]) for a in agreement] == [(0.0, 1, 3), (0.4, 1, 3)]
