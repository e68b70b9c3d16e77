"""`drive_substep` compiled with numba, for the in-process robot experiment.

The experiment steps six robots through 25 substeps a tick; as numpy calls on
six-element arrays that is almost all per-call overhead. Here one call drives
every robot through a span of substeps under one command, the same formulas
in the same order, with the same bits as `drive_substep` once per substep (a
test): the command's course comes from `command_course` (numpy's arctan2 can
differ from libm's in the last bit), cos and sin are libm's in both, and `%`
is Python's floored remainder in both. Agent processes keep the numpy
`drive_substep` and never import numba (docs/hardware.md, "One tick in
hardware mode").
"""

from __future__ import annotations

import math

import numba

from zswarm.body.diffdrive import DriveState, Limits
from zswarm.core.state import F64

_PI = math.pi
_TWO_PI = 2 * math.pi  # as diffdrive._wrap writes it


@numba.njit(cache=True, inline="always")
def _wrap(a: float) -> float:
    return (a + _PI) % _TWO_PI - _PI


@numba.njit(cache=True)
def _drive(  # type: ignore[no-untyped-def]
    x, heading, speed, turn, s_cmd, want, count, v_max, omega_max, accel, turn_accel, dt, margin, arena
):
    # In place, robot by robot; each line is the element of drive_substep's array expression.
    turn_step = turn_accel * dt
    speed_step = accel * dt
    two_turn_accel = 2 * turn_accel
    top = arena - margin
    for i in range(x.shape[0]):
        h, w, v, s = heading[i], turn[i], speed[i], s_cmd[i]
        x0, x1 = x[i, 0], x[i, 1]
        moving = s > 0
        for _ in range(count):
            err = _wrap(want[i] - h) if moving else 0.0
            abs_err = abs(err)
            mag = min(min(omega_max, math.sqrt(two_turn_accel * abs_err)), abs_err / dt)
            sign = 1.0 if err > 0 else (-1.0 if err < 0 else 0.0)
            w = min(max(sign * mag, w - turn_step), w + turn_step)
            w = min(max(w, -omega_max), omega_max)
            h = _wrap(h + w * dt)
            aligned = s * max(0.0, math.cos(_wrap(want[i] - h))) if moving else 0.0
            budget = v_max * (1.0 - abs(w) / omega_max)
            v = min(max(aligned, v - speed_step), v + speed_step)
            v = min(max(v, 0.0), budget)
            travel = v * dt
            x0 = min(max(travel * math.cos(h) + x0, margin), top)
            x1 = min(max(travel * math.sin(h) + x1, margin), top)
        heading[i], turn[i], speed[i] = h, w, v
        x[i, 0], x[i, 1] = x0, x1


def drive_substeps(body: DriveState, course: tuple[F64, F64], count: int, lim: Limits) -> DriveState:
    """`count` substeps of `drive_substep` under one command, given as its `command_course`."""
    x, heading, speed, turn = body.x.copy(), body.heading.copy(), body.speed.copy(), body.turn.copy()
    s_cmd, want = course
    _drive(
        x, heading, speed, turn, s_cmd, want, count,
        lim.v_max, lim.omega_max, lim.accel, lim.turn_accel, lim.dt, lim.margin, lim.arena,
    )  # fmt: skip
    return DriveState(x=x, heading=heading, speed=speed, turn=turn)
