"""The holonomic body: the simulator's kinematics as a `zswarm.body.Body`."""

from __future__ import annotations

import math

import numpy as np

from zswarm.body.base import BodySetup, Localisation, refuse_unknown
from zswarm.core import agents as rules
from zswarm.params import Params


class HolonomicBody:
    """The simulator's kinematics as a body: each command moves it by v at
    once and clamps it to the wall margin (docs/strategy.md, step 9), the
    same arithmetic as the world's move; `now` is not used.

    An agent with this body in hardware mode moves as the world moves it in
    the simulated mode, bit for bit. Its heading is that of its last
    nonzero move (0 at the start).
    """

    def __init__(self, params: Params, start: tuple[float, float]) -> None:
        self.params = params
        self.x = np.array([start], dtype=np.float64)
        self.heading = 0.0
        self.stopped = False

    @classmethod
    def check(cls, setup: BodySetup) -> None:
        refuse_unknown(setup.config, (), setup.source)  # it has no figures

    @classmethod
    def from_setup(cls, setup: BodySetup) -> HolonomicBody:
        cls.check(setup)
        return cls(setup.params, setup.start)

    def pose(self, now: float) -> Localisation:
        return float(self.x[0, 0]), float(self.x[0, 1]), self.heading

    def command(self, vx: float, vy: float, now: float) -> None:
        self.stopped = False
        self.x = rules.move(self.x, np.array([[vx, vy]], dtype=np.float64), self.params)
        if vx or vy:
            self.heading = math.atan2(vy, vx)

    def stop(self) -> None:
        self.stopped = True  # it moves only when commanded: nothing to undo
