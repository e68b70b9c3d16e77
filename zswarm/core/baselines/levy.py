"""A Lévy-walk search with a greedy track, as a strategy (docs/strategy.md, "Baselines").

The search is the Lévy walk of G. M. Viswanathan et al., "Optimizing the
success of random searches", Nature 401, 1999: straight flights in
uniformly random directions whose lengths l >= l_min follow
p(l) ~ l^(-mu), with mu = 2, their optimum for targets that can be found
again. An agent that sees a target heads for its own sighting while the
sighting is fresh (the memory M), then searches again: no communication at
all, the baseline of the social strategies. Plain Python: an agent
process loads no numpy.
"""

from __future__ import annotations

import math

from zswarm.core.one_agent import Row
from zswarm.core.view import View
from zswarm.params import Params

Flight = tuple[float, float, int]  # heading (unit vector) and steps left


class LevyWalk:
    """Flights of length l = l_min u^(-1 / (mu - 1)), u ~ U(0, 1], l_min = rho,
    at most the arena's side, flown at v_a; a flight that would leave the
    walls' margin is mirrored on that wall, as a target's heading is."""

    MU = 2.0

    def start(self, agent_id: int, params: Params) -> Flight | None:
        return None  # the first decision draws the first flight

    def flight(self, view: View) -> Flight:
        p = view.params
        phi = 2.0 * math.pi * view.uniform(0)
        u = 1.0 - view.uniform(1)  # in (0, 1]
        length = min(p.radius * u ** (-1.0 / (self.MU - 1.0)), p.arena)
        return math.cos(phi), math.sin(phi), max(1, round(length / p.v_agent))

    def decide(self, view: View, flight: Flight | None) -> tuple[Row, Flight | None]:
        p, me = view.params, view.me
        x0, x1 = me.x
        if view.fresh(me.t_self):  # track: to its own sighting, at most v_a
            dx, dy = me.p_self[0] - x0, me.p_self[1] - x1
            d = math.sqrt(dx * dx + dy * dy)
            scale = p.v_agent / d if d > p.v_agent else 1.0
            return me.replace(v=(dx * scale, dy * scale), tracking=True), None
        if flight is None or flight[2] <= 0:
            flight = self.flight(view)
        hx, hy, left = flight
        margin = p.radius / 2
        nx, ny = x0 + hx * p.v_agent, x1 + hy * p.v_agent
        if not margin <= nx <= p.arena - margin:
            hx = -hx
        if not margin <= ny <= p.arena - margin:
            hy = -hy
        return me.replace(v=(hx * p.v_agent, hy * p.v_agent), tracking=False), (hx, hy, left - 1)
