"""CMOMMT's search and track (Parker 2002) as a strategy (docs/strategy.md, "Baselines").

L. E. Parker, "Distributed algorithms for multi-robot observation of
multiple moving targets", Autonomous Robots 12(3), 2002, the A-CMOMMT
approach the paper cites: each robot moves along a local force vector, the
weighted sum of an attraction to each target it knows of and a repulsion
from each robot nearby. Plain Python: an agent process loads no numpy.
"""

from __future__ import annotations

import math

from zswarm.core.one_agent import Row
from zswarm.core.view import View
from zswarm.params import Params

Point = tuple[float, float]


def target_magnitude(d: float, do1: float, do2: float, do3: float, do4: float) -> float:
    """Parker's force magnitude of a target at distance d: -1 at d = 0 rising
    to 0 at do1 (too close), 0 to 1 from do1 to do2, 1 up to do3 (the sensing
    range), falling to 0 at do4 (the predictive tracking range), 0 beyond."""
    if d <= do1:
        return d / do1 - 1.0
    if d <= do2:
        return (d - do1) / (do2 - do1)
    if d <= do3:
        return 1.0
    if d <= do4:
        return (do4 - d) / (do4 - do3)
    return 0.0


def robot_magnitude(d: float, dr1: float, dr2: float) -> float:
    """Parker's force magnitude of another robot: -1 (repulsion) up to dr1,
    rising to 0 at dr2, 0 beyond."""
    if d <= dr1:
        return -1.0
    if d <= dr2:
        return (d - dr2) / (dr2 - dr1)
    return 0.0


class CMOMMT:
    """A-CMOMMT's weighted local force vectors, with a random-waypoint search.

    Ranges scale with the detection radius rho (the sensing range):
    do1 = rho/4, do2 = rho/2, do3 = rho, do4 = 2 rho; dr1 = rho, dr2 = 2 rho.
    A target another agent also sees has weight SHARED_WEIGHT instead of 1.
    The state is the search waypoint.
    """

    SHARED_WEIGHT = 0.5

    def start(self, agent_id: int, params: Params) -> Point | None:
        return None  # the first search draws the first waypoint

    def decide(self, view: View, waypoint: Point | None) -> tuple[Row, Point | None]:
        p, me, t = view.params, view.me, view.t
        rho = p.radius
        x0, x1 = me.x
        # The targets it knows of: those within its own sensing range, and
        # those the others see this tick (what they offer, stamped t).
        me_id, ids, rows = me.id, view.ids, view.rows
        seen_by_others = [
            (rows[4 * q + 2], rows[4 * q + 3])
            for q, s in enumerate(view.share_t)
            if s == t and ids[q] != me_id
        ]
        known = [((y0, y1), (y0, y1) in seen_by_others) for _, y0, y1 in view.targets]
        mine = {y for y, _ in known}
        known += [(y, True) for y in dict.fromkeys(seen_by_others) if y not in mine]
        fx = fy = 0.0
        tracking = False
        for (y0, y1), shared in known:
            dx, dy = y0 - x0, y1 - x1
            d = math.sqrt(dx * dx + dy * dy)
            m = target_magnitude(d, rho / 4, rho / 2, rho, 2 * rho)
            if d > 0.0 and m != 0.0:
                tracking = True
                w = self.SHARED_WEIGHT if shared else 1.0
                fx += w * m * dx / d
                fy += w * m * dy / d
        reach2 = 4 * rho * rho  # dr2 squared: farther robots exert nothing
        for q, i in enumerate(ids):
            dx, dy = rows[4 * q] - x0, rows[4 * q + 1] - x1
            d2 = dx * dx + dy * dy
            if i == me_id or d2 > reach2 or d2 == 0.0:
                continue
            d = math.sqrt(d2)
            m = robot_magnitude(d, rho, 2 * rho)
            fx += m * dx / d
            fy += m * dy / d
        if not tracking:  # search: head for a waypoint, a new one when reached
            if waypoint is None or math.hypot(waypoint[0] - x0, waypoint[1] - x1) <= p.v_agent:
                margin = rho / 2
                span = p.arena - 2 * margin
                waypoint = (margin + view.uniform(0) * span, margin + view.uniform(1) * span)
            dx, dy = waypoint[0] - x0, waypoint[1] - x1
            d = math.sqrt(dx * dx + dy * dy)
            if d > 0.0:
                fx += dx / d
                fy += dy / d
        # The force's direction at full speed from magnitude 1 on, slower below.
        f = math.sqrt(fx * fx + fy * fy)
        scale = p.v_agent / f if f > 1.0 else p.v_agent
        return me.replace(v=(fx * scale, fy * scale), tracking=tracking), waypoint
