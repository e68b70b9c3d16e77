"""The differential-drive steering law in plain floats: a velocity command to a forward speed and a turn rate.

This module owns the controller half of `diffdrive.drive_substep`, for one
robot that is driven through a speed and a turn rate (a ROS 2 robot's
geometry_msgs/Twist, `zswarm.body.ros2`): `steer` gives the next speed and
turn rate, with the same formulas in the same order; `roll`, the unicycle
update, is the other half (a robot's own business, here for the tests).
`steer` then `roll` equals one `drive_substep`, bit for bit
(tests/unit/test_ros2_body.py). Units are the body's: arena units, speeds
per tick, `dt` in ticks. docs/hardware.md, "A ROS 2 robot".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_PI = math.pi
_TWO_PI = 2 * math.pi  # as diffdrive._wrap writes it


def wrap(a: float) -> float:
    """An angle in [-pi, pi)."""
    return (a + _PI) % _TWO_PI - _PI


@dataclass(frozen=True)
class SteerLimits:
    """A robot's limits per tick: top speed, top turn rate, their accelerations."""

    v_max: float  # units per tick
    omega_max: float  # radians per tick
    accel: float  # units per tick^2
    turn_accel: float  # radians per tick^2

    def __post_init__(self) -> None:
        for name in ("v_max", "omega_max", "accel", "turn_accel"):
            if not getattr(self, name) > 0:
                raise ValueError(f"steering limit {name}={getattr(self, name)} must be > 0")


def course(vx: float, vy: float) -> tuple[float, float]:
    """A velocity command's speed and direction (radians)."""
    return math.sqrt(vx * vx + vy * vy), math.atan2(vy, vx)


def steer(s_cmd: float, want: float, heading: float, speed: float, turn: float, lim: SteerLimits,
          dt: float) -> tuple[float, float]:  # fmt: skip
    """The next (speed, turn rate): turn toward `want` as fast as still stops on it, within the
    turn-rate and angular-acceleration limits; drive forward at the command's speed times the
    cosine of what is left of the heading error (never backward), within the acceleration limit
    and the wheel speed the turn leaves, v_max (1 - |turn| / omega_max). A zero command brakes."""
    moving = s_cmd > 0
    err = wrap(want - heading) if moving else 0.0
    abs_err = abs(err)
    mag = min(min(lim.omega_max, math.sqrt(2 * lim.turn_accel * abs_err)), abs_err / dt)
    sign = 1.0 if err > 0 else (-1.0 if err < 0 else 0.0)
    turn_step = lim.turn_accel * dt
    w = min(max(sign * mag, turn - turn_step), turn + turn_step)
    w = min(max(w, -lim.omega_max), lim.omega_max)
    ahead = wrap(heading + w * dt)  # where the turn will have brought the heading
    aligned = s_cmd * max(0.0, math.cos(wrap(want - ahead))) if moving else 0.0
    budget = lim.v_max * (1.0 - abs(w) / lim.omega_max)
    speed_step = lim.accel * dt
    v = min(max(aligned, speed - speed_step), speed + speed_step)
    v = min(max(v, 0.0), budget)
    return v, w


def roll(
    x: float, y: float, heading: float, speed: float, turn: float, dt: float
) -> tuple[float, float, float]:
    """The unicycle update of a robot that turns at `turn` and drives at `speed` for `dt`:
    the heading first, then the move along the new heading (drive_substep's order)."""
    h = wrap(heading + turn * dt)
    travel = speed * dt
    return travel * math.cos(h) + x, travel * math.sin(h) + y, h
