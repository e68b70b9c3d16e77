"""Chaos parity over real processes: random fault plans (tools/chaos.py) over
every kind of process and action, each run under `zswarm up` and held to
`zswarm sim --faults PLAN`: bit for bit, or an Event that says from which
tick it may differ; every tick logged once; nothing left behind
(docs/faults.md, "Chaos parity"). The long run is `tools/chaos.py --plans 200`."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import chaos

pytestmark = pytest.mark.integration

SEED = 19  # the stream of the plans run here: all kinds of process and action, a [chaos] table
PLANS = 10
TICKS = 120
# Smaller than the long run's (tools/chaos.py RUN), to keep ten runs within
# a few minutes: start-up is most of a run's time.
SMALL = {"n_agents": 5, "k": 3, "arena": 10.0, "seed": 5}


# Beside it in the default run: test_fault_parity's planned faults and the harness's own check below.
@pytest.mark.slow
def test_ten_random_fault_plans_are_the_simulators_runs_or_say_where_they_depart(tmp_path: Path) -> None:
    network = chaos.namespaces_possible()
    plans = [chaos.random_plan(SEED, i, TICKS, SMALL["n_agents"], chaos.PACE, network) for i in range(PLANS)]
    targets = {f["target"].split(":")[0] for p in plans for f in tomllib.loads(p).get("fault", [])}
    actions = {f["action"] for p in plans for f in tomllib.loads(p).get("fault", [])}
    assert {"hub", "world", "monitor", "router", "agents"} <= targets, targets
    assert {"kill", "stop", "freeze", "restart"} <= actions, actions
    failures = []
    for i, plan in enumerate(plans):
        o = chaos.run_plan(i, plan, tmp_path / f"plan{i}", run=SMALL, ticks=TICKS)
        if not o.ok:
            failures.append(
                f"plan {i} ({chaos.summary_of(plan)}): {o.verdict}, first tick differing"
                f" {o.first_diff}, departures {o.departures}, lost {o.lost}, twice {o.duplicated},"
                f" left {o.leftovers} {o.error}\n{plan}"
            )
    assert not failures, "\n\n".join(failures)


def test_a_silent_divergence_is_caught(tmp_path: Path) -> None:
    """The harness itself: a run held to another run's plan (an agent killed
    in the simulator only) differs from the tick of that kill, and no Event
    says so: silent."""
    plan = '[[fault]]\nat_tick = 40\naction = "kill"\ntarget = "agents:2"\n'
    o = chaos.run_plan(
        0,
        plan,
        tmp_path / "p",
        run=SMALL,
        ticks=80,
        compare_to='[[fault]]\nat_tick = 50\naction = "kill"\ntarget = "agents:2"\n',
    )
    assert o.verdict == "silent" and o.first_diff == 40 and o.lost == 0 and not o.leftovers, o


def test_the_results_hold_no_path_of_this_machine(tmp_path: Path) -> None:
    work = tmp_path / "runs"
    out = f"run directory {work}/hub-kill\nlog: {work}/hub-kill/monitor.jsonl"
    record = {"rows": [{"out": out, "rc": 0}]}
    argv = ["tools/chaos.py", "--table", "--keep", str(work)]
    assert chaos.without_dir(record, work) == {
        "rows": [{"out": "run directory DIR/hub-kill\nlog: DIR/hub-kill/monitor.jsonl", "rc": 0}]
    }
    assert chaos.without_dir(argv, work) == ["tools/chaos.py", "--table", "--keep", "DIR"]
