"""What an agent knows when it decides a tick (docs/strategy.md, "Your own strategy").

This module owns `View`, the one argument of every strategy's decision
besides its own state, and `StrategyError`. It sits below
`zswarm.core.strategy` so that a strategy (the shipped baselines among
them) can use it while the loader names them. No numpy: an agent process
runs it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from zswarm.core import one_agent, rng
from zswarm.core.one_agent import Row
from zswarm.params import ParamError, Params


class StrategyError(ParamError):
    """A strategy that cannot be loaded, or that returned what no agent may
    do; the message names the strategy and, for a decision, the tick and
    the agent."""


class Peer(NamedTuple):
    """Another agent as the deciding agent sees it this tick."""

    id: int
    x: tuple[float, float]  # its position x[t]
    offer: tuple[float, float]  # the sighting it offers (meaningless when stamp is NONE)
    stamp: int  # the offer's time step, NONE for no offer


@dataclass(slots=True)
class View:
    """What agent `me.id` knows when it decides tick t, after its own sighting (step 3).

    `ids`, `rows` and `share_t` are its candidates, itself among them,
    sorted by id: four numbers a candidate in `rows` (x0, x1, offered p0,
    offered p1) and the offered stamps in `share_t`. The live agent reads
    them from the tick's States (or the hub's Bundle); the reference driver
    builds them from the same snapshot. Its own entry is its State: use
    `me`, not that entry, for its own memory.
    """

    t: int
    params: Params
    me: Row  # its memory: x = its position x[t], v = the velocity it decided at t - 1, ...
    ids: Sequence[int]
    rows: Sequence[float]
    share_t: Sequence[int]
    targets: Sequence[tuple[int, float, float]]  # the targets within rho of it now: (index, y0, y1)

    def uniform(self, j: int = 0) -> float:
        """Draw j (0, 1, ...) of this agent at this tick: U[0, 1), a pure
        function of (seed, j, agent id, t), the same in every process and engine."""
        if not 0 <= j < rng.STRATEGY_DRAWS:
            raise StrategyError(f"draw j={j} is not allowed: j in [0, {rng.STRATEGY_DRAWS})")
        return rng.uniform_one(self.params.seed, rng.STRATEGY + j, self.me.id, self.t)

    def others(self) -> list[Peer]:
        """Every other candidate, by ascending id."""
        me, rows = self.me.id, self.rows
        return [
            Peer(i, (rows[4 * q], rows[4 * q + 1]), (rows[4 * q + 2], rows[4 * q + 3]), self.share_t[q])
            for q, i in enumerate(self.ids)
            if i != me
        ]

    def nearest(self, k: int) -> list[Peer]:
        """Its k nearest other candidates, nearest first (ties: the lower id), as step 4 picks them."""
        x0, x1 = self.me.x
        order = one_agent.nearest_one(x0, x1, self.me.id, self.ids, self.rows[0::4], self.rows[1::4], k)
        rows = self.rows
        return [
            Peer(self.ids[q], (rows[4 * q], rows[4 * q + 1]), (rows[4 * q + 2], rows[4 * q + 3]),
                 self.share_t[q])
            for q in order
        ]  # fmt: skip

    def fresh(self, stamp: int) -> bool:
        """A stamp still valid at t: t <= stamp + M (NONE never is)."""
        return self.t <= stamp + self.params.memory
