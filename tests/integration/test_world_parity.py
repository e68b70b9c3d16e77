"""Parity across a world restart over real processes: a lockstep run whose
world is killed with SIGKILL mid-run and started again from its checkpoint
equals the simulator with the same parameters and seed, tick for tick and
bit for bit (positions, coverage per target, engaged count, Xi and Theta),
wherever the world's `world_resume` event says it does; where it says the
run may stop matching, every tick before that one still matches and a tick
that differs is one an agent or the hub decided without some states
(docs/runtime.md, "World restart")."""

from __future__ import annotations

import re
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from zswarm.core.state import initial_world
from zswarm.core.step import Tally, step
from zswarm.params import Params

from .conftest import Procs, Swarm, free_port, read_jsonl, ticks, wait_for, zswarm_cmd

pytestmark = pytest.mark.integration

PARAMS: dict[str, Any] = {
    "n_agents": 6, "k": 3, "memory": 20, "arena": 4.0, "policy": "evasive", "seed": 5, "steps": 200,
}  # fmt: skip
PACE = 50.0  # ticks a second
KILL_AT = 90  # the world is killed once the monitor logged this tick


@dataclass(frozen=True)
class Reference:
    """The simulator's run, tick by tick: the record the monitor must log."""

    x: list[bytes]  # positions after step t, as float64 bytes
    coverage: list[list[int]]
    engaged: list[int]
    xi: list[float]
    theta: list[float]


def reference(p: Params) -> Reference:
    world, tally = initial_world(p), Tally()
    out = Reference([], [], [], [], [])
    for _ in range(p.steps):
        world, facts = step(world, p)
        tally.add(facts)
        out.x.append(world.agents.x.tobytes())
        out.coverage.append([int(c) for c in facts.covered])
        out.engaged.append(facts.engaged)
        out.xi.append(tally.xi(p.n_targets))
        out.theta.append(tally.theta(p.n_agents))
    assert tally.covered > 0 and tally.engaged > 0, "too quiet to test parity"
    return out


def differs(r: dict[str, Any], ref: Reference) -> str:
    """How tick r["t"]'s record differs from the simulator's, or ""."""
    t = r["t"]
    x = np.array(r["x"], dtype=np.float64).reshape(-1, 2)
    said = {
        "positions": x.tobytes() != ref.x[t],
        "coverage": r["coverage"] != ref.coverage[t],
        "engaged": r["engaged"] != ref.engaged[t],
        "xi": r["xi"] != ref.xi[t],
        "theta": r["theta"] != ref.theta[t],
    }
    return ", ".join(name for name, bad in said.items() if bad)


def partial_ticks(sw: Swarm) -> set[int]:
    """The ticks some agent or the hub said it decided or bundled without some states."""
    text = "".join(sw.procs.log(name) for name in sw.procs.procs)
    return {int(t) for t in re.findall(r"(?:decided tick|bundle of tick) (\d+)[^\n]*without", text)}


def run_with_a_world_kill(
    sw: Swarm, deadline: float, hub: bool, down: float = 0.0
) -> tuple[dict[str, Any], list[dict[str, Any]], int]:
    """The run, its world killed at KILL_AT and started again with the same
    command line `down` seconds later; (the world_resume event, every tick
    record, the last tick logged when the world was started again: under
    load the monitor logs KILL_AT a few ticks after the world ran it)."""
    path = sw.procs.dir / "world.ckpt"
    world_args = ["--pace", str(PACE), "--deadline", str(deadline), "--checkpoint", str(path)]
    sw.start(world_args=world_args, monitor_args=["--positions"], hub=hub)
    wait_for(lambda: sw.last_t() >= KILL_AT, 40, f"tick {KILL_AT}")
    command: list[str] = sw.procs.procs["world"].args  # type: ignore[assignment]
    sw.procs.kill("world", signal.SIGKILL)
    sw.procs.wait("world", 5)
    time.sleep(down)
    logged = sw.last_t()
    sw.procs.start("world", command)
    summary = sw.wait_end(timeout=60)
    records = sw.records()
    tk = [r for r in records if "t" in r and "event" not in r]
    steps = int(PARAMS["steps"])
    assert [r["t"] for r in tk] == list(range(steps)), "every tick logged exactly once"
    assert summary["ticks"] == steps
    (resume,) = [r for r in records if r.get("event") == "world_resume"]
    end = records[-1]
    assert end["event"] == "end" and (end["xi"], end["theta"]) == (tk[-1]["xi"], tk[-1]["theta"])
    return resume, tk, logged


@pytest.mark.parametrize(
    "hub", [pytest.param(False, marks=pytest.mark.slow), True], ids=["direct", "hub"]
)  # direct: the slow set's
def test_a_world_down_for_less_than_the_agents_wait_resumes_the_simulators_run(make_swarm, hub: bool) -> None:  # type: ignore[no-untyped-def]
    """With a deadline long enough that nobody's wait for a tick's states
    ends while the world is down, the resumed run is the simulator's, all
    of it, and the world says so."""
    sw: Swarm = make_swarm(PARAMS)
    ref = reference(Params.from_dict(PARAMS))
    resume, tk, _ = run_with_a_world_kill(sw, deadline=10.0, hub=hub)
    detail = resume["detail"]
    assert detail["exact"] is True and "may_differ_from" not in detail, resume
    assert 0.0 < detail["down_s"] < detail["wait_s"] == pytest.approx(0.4 * 10.0), resume
    bad = [(r["t"], why) for r in tk if (why := differs(r, ref))]
    assert not bad, f"ticks that differ from the simulator: {bad[:5]} (resumed {detail})"
    assert all(r["late"] == [] for r in tk)
    assert not partial_ticks(sw)


def test_a_world_down_for_longer_says_from_which_tick_the_run_may_differ(make_swarm) -> None:  # type: ignore[no-untyped-def]
    """With the default deadline, a world started again 1 s after its kill
    (as `zswarm up` restarts one after 0.5 s or more) was down for longer
    than the 0.4 s the hub and agents wait for a tick's states: the world
    says the run may differ from its checkpoint's tick on, and why. Before that tick it is the
    simulator's; at or after it, a tick differs only if someone decided
    without some states there (which the kill must have landed in the middle
    of the tick's Obs for)."""
    sw: Swarm = make_swarm(PARAMS)
    ref = reference(Params.from_dict(PARAMS))
    resume, tk, logged = run_with_a_world_kill(sw, deadline=1.0, hub=False, down=1.0)
    detail = resume["detail"]
    start = detail["from_tick"]
    assert detail["exact"] is False and detail["may_differ_from"] == start, resume
    assert detail["down_s"] > 1.0 and detail["wait_s"] == pytest.approx(0.4), resume
    why = detail["why"]
    assert f"down {detail['down_s']:.2f} s" in why and f"decided tick {start}" in why, resume
    assert KILL_AT <= start <= max(logged, KILL_AT) + 3, (logged, resume)  # near where it was killed
    bad = [r["t"] for r in tk if differs(r, ref)]
    assert not [t for t in bad if t < start], f"ticks before {start} differ: {bad[:5]}"
    if bad:
        partial = partial_ticks(sw)
        assert partial and min(partial) == start <= bad[0], (bad[:5], sorted(partial))


UP_PLAN = """
[[fault]]
at_tick = 90
action = "kill"
target = "world"
restart_after_s = 0.5
"""


# slow: the default run keeps a world killed and restarted by hand (above)
@pytest.mark.slow
def test_under_up_a_planned_world_kill_and_restart_keeps_the_simulators_run(
    procs: Procs, tmp_path: Path, swarm: str
) -> None:
    """`zswarm up` kills the world with its fault plan and starts it again
    0.5 s later with the run directory's checkpoint; with a deadline whose
    0.4 (2 s) outlasts that, the run is the simulator's and the world says so."""
    plan = tmp_path / "plan.toml"
    plan.write_text(UP_PLAN)
    run_dir = tmp_path / "run"
    up = procs.start("up", zswarm_cmd(
        "up", "--agents", "6", "--k", "3", "--memory", "20", "--arena", "4", "--policy", "evasive",
        "--ticks", "200", "--seed", "5", "--pace", str(PACE), "--deadline", "5", "--faults", str(plan),
        "--positions", "--quiet", "--no-report", "--run-dir", str(run_dir), "--swarm", swarm,
        "--listen", f"tcp/127.0.0.1:{free_port()}",
    ), stdout=True)  # fmt: skip
    out, _ = up.communicate(timeout=90)
    assert up.returncode == 0, out.decode() + procs.log("up")
    params = Params.from_toml(run_dir / "params.toml")
    assert {k: params.to_dict()[k] for k in PARAMS} == PARAMS, "up ran the parameters compared with"
    ref = reference(params)
    records = read_jsonl(run_dir / "monitor.jsonl")
    tk = ticks(records)
    assert [r["t"] for r in tk] == list(range(params.steps)), "every tick logged exactly once"
    kinds = {(r["event"], r.get("subject")) for r in records if "event" in r}
    assert {("fault_kill", "world"), ("process_restart", "world")} <= kinds, kinds
    (resume,) = [r for r in records if r.get("event") == "world_resume"]
    assert resume["detail"]["exact"] is True and resume["detail"]["down_s"] > 0.5, resume
    bad = [(r["t"], why) for r in tk if (why := differs(r, ref))]
    assert not bad, f"ticks that differ from the simulator: {bad[:5]} (resumed {resume['detail']})"
