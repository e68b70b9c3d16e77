"""Runs of any strategy by the reference driver (docs/strategy.md, "Your own strategy").

This module owns a whole run of `zswarm.core.drive`: the steps, with the
agents a fault plan has in the arena, the sums behind Xi and Theta, and a
trace in the engine's form. `zswarm.sim.runner.run_one` calls it for every
strategy but the paper's, which the numba engine runs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from zswarm.core import drive, strategy
from zswarm.core.membership import Membership
from zswarm.params import Params
from zswarm.sim.engine import Trace

# Steps between two progress reports: the driver is slow, a report is cheap.
PROGRESS_EVERY = 100


@dataclass(frozen=True)
class ReferenceRun:
    covered: int  # sum over t, m of cov(m, t)
    engaged: int  # sum over t, i of S_i[t]
    wall_s: float
    trace: Trace | None


def run(
    params: Params,
    progress: Callable[[int, int], None] | None = None,
    members: Membership | None = None,
    record: bool = False,
) -> ReferenceRun:
    """params.steps steps of the strategy `params.strategy` from the initial
    state; with `members`, the agents absent and returning as it says (a
    returning agent starts again from the initial memory and state)."""
    rule = strategy.load(params.strategy)
    world = drive.initial(params, rule)
    n, steps = params.n_agents, params.steps
    xs = np.zeros((steps if record else 0, n, 2))
    ss = np.zeros((steps if record else 0, n), dtype=np.bool_)
    ys = np.zeros((steps if record else 0, params.n_targets, 2))
    covered = engaged = 0
    start = time.perf_counter()
    for t in range(steps):
        alive = joined = None
        if members is not None:
            alive = members.alive(t)
            joined = alive & ~members.alive(t - 1) if t > 0 else None
        world, facts = drive.step(world, rule, params, alive, joined)
        covered += int(facts.covered.sum())
        engaged += facts.engaged
        if record:
            xs[t], ys[t] = world.x, world.targets.y
            ss[t] = [r.tracking for r in world.rows]
        if progress is not None and ((t + 1) % PROGRESS_EVERY == 0 or t + 1 == steps):
            progress(t + 1, steps)
    wall = time.perf_counter() - start
    trace = Trace(x=xs, tracking=ss, y=ys, neighbours=None) if record else None
    return ReferenceRun(covered, engaged, wall, trace)
