"""The safety rules an agent applies around its body, as pure functions.

This module owns the geofence: the square [g, L - g]^2 of margin g a body
must stay in, and the command that turns a body outside it back (straight
toward the nearest point of the fence, at most v_a and not beyond that
point). The stale stop and the stop on SIGTERM are the agent's
(`zswarm.net.pilot`). docs/hardware.md, "Safety".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from zswarm.params import ParamError


@dataclass(frozen=True)
class Geofence:
    arena: float
    margin: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.margin < self.arena / 2:
            half = self.arena / 2
            raise ParamError(f"--geofence={self.margin} is not allowed: a margin in [0, L/2) = [0, {half})")

    def inside(self, x: float, y: float) -> bool:
        lo, hi = self.margin, self.arena - self.margin
        return lo <= x <= hi and lo <= y <= hi

    def nearest(self, x: float, y: float) -> tuple[float, float]:
        """The nearest point of the fenced square."""
        lo, hi = self.margin, self.arena - self.margin
        return min(max(x, lo), hi), min(max(y, lo), hi)

    def back(self, x: float, y: float, v_max: float) -> tuple[float, float]:
        """The command that turns a body at (x, y), outside, back in."""
        gx, gy = self.nearest(x, y)
        dx, dy = gx - x, gy - y
        d = math.hypot(dx, dy)
        if d == 0.0:
            return 0.0, 0.0
        s = min(v_max, d) / d
        return dx * s, dy * s
