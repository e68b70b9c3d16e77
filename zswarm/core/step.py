"""The reference step of the whole world, with agents absent or not, and the tally of a run.

The step itself is `zswarm.core.phases.step` (the phases of docs/strategy.md
in their one order); this module steps the agents present only, applies a
membership, and sums the facts behind Xi and Theta. The fast engine
(`zswarm.sim.engine`) must reproduce it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from zswarm.core import phases
from zswarm.core.membership import Membership
from zswarm.core.phases import StepFacts
from zswarm.core.state import World, rejoined
from zswarm.params import Params


def step(world: World, params: Params, alive: NDArray[np.bool_] | None = None) -> tuple[World, StepFacts]:
    """Step t of the whole world; with `alive`, of the agents in the arena only.

    An absent agent (docs/faults.md, "Faults in the simulator and the
    resilience experiment") is not seen by the targets, is no neighbour, is
    not counted as engaged and does not move; its row is left as it was.
    The agents present are stepped as a swarm of their own (their ids keep
    their random streams and tie-breaks), as the runtime's roster is.
    """
    if alive is None or alive.all():
        return phases.step(world, params)
    rows = np.flatnonzero(alive)
    sub, facts = phases.step(World(world.t, world.agents.take(rows), world.targets), params)
    full = world.agents.copy()
    for name in full.__dataclass_fields__:
        getattr(full, name)[rows] = getattr(sub.agents, name)
    return World(sub.t, full, sub.targets), facts


def step_members(world: World, params: Params, members: Membership) -> tuple[World, StepFacts]:
    """Step t with the agents `members` has in the arena at t; one that
    returns at t first gets the initial memory, at its position."""
    t = world.t
    alive = members.alive(t)
    if t > 0:
        world = replace(world, agents=rejoined(world.agents, alive & ~members.alive(t - 1), params))
    return step(world, params, alive)


@dataclass
class Tally:
    """Running sums behind Xi and Theta."""

    steps: int = 0
    covered: int = 0  # sum over t and m of cov(m, t)
    engaged: int = 0  # sum over t and i of S_i[t]

    def add(self, facts: StepFacts) -> None:
        self.steps += 1
        self.covered += int(facts.covered.sum())
        self.engaged += facts.engaged

    def xi(self, n_targets: int) -> float:
        """Tracking performance Xi = sum cov / (T J)."""
        return self.covered / (self.steps * n_targets) if self.steps else 0.0

    def theta(self, n_agents: int) -> float:
        """Engagement ratio Theta = sum S / (N T)."""
        return self.engaged / (self.steps * n_agents) if self.steps else 0.0
