"""Target policies (docs/strategy.md, "Target policies") and coverage, as pure functions.

A target knows only which agents are within rho of it, never a gradient.
Headings are unit vectors, so no trigonometry runs per step (the cosine and
sine of a turn limit are constants); the numba engine repeats these
expressions operation for operation. Targets are few (J <= 3 in the paper),
so the per-target logic is a plain loop; the agent axis is vectorised.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from zswarm.core.agents import pair_weight, power
from zswarm.core.state import F64, Targets, draw_waypoints
from zswarm.params import Params


def contact_d2(y: F64, x: F64) -> F64:
    """Squared distances (J, N) between targets y and agents x."""
    dx = x[None, :, 0] - y[:, None, 0]
    dy = x[None, :, 1] - y[:, None, 1]
    out: F64 = dx * dx + dy * dy
    return out


def coverage(d2: F64, params: Params) -> NDArray[np.bool_]:
    """cov(m, t): some agent within rho of target m."""
    return np.asarray((d2 <= params.radius * params.radius).any(axis=1))


def turn_constants(params: Params) -> tuple[float, float]:
    """cos and sin of the per-step turn limit, computed once per run."""
    phi = math.radians(params.turn_limit)
    return math.cos(phi), math.sin(phi)


def _turn_toward(hx: float, hy: float, ux: float, uy: float, params: Params) -> tuple[float, float]:
    if params.turn_limit >= 180.0:
        return ux, uy
    cos_l, sin_l = turn_constants(params)
    if hx * ux + hy * uy >= cos_l:
        return ux, uy
    sign = 1.0 if hx * uy - hy * ux >= 0.0 else -1.0
    return hx * cos_l - sign * hy * sin_l, sign * hx * sin_l + hy * cos_l


def _reflect(pos: F64, heading: F64, arena: float) -> None:
    # Clamp to the walls and mirror the heading on the wall that was hit.
    for a in range(2):
        if pos[a] < 0.0:
            pos[a] = 0.0
            heading[a] = abs(heading[a])
        elif pos[a] > arena:
            pos[a] = arena
            heading[a] = -abs(heading[a])


def _straight(pos: F64, heading: F64, params: Params) -> None:
    pos[0] = pos[0] + params.v_target * heading[0]
    pos[1] = pos[1] + params.v_target * heading[1]


def _waypoint_move(m: int, tg: Targets, t: int, params: Params) -> None:
    pos, heading, w = tg.y[m], tg.heading[m], tg.waypoint[m]
    wx, wy = w[0] - pos[0], w[1] - pos[1]
    dist = math.sqrt(wx * wx + wy * wy)
    if dist <= params.waypoint_radius or tg.waypoint_age[m] >= params.waypoint_period:
        w[:] = draw_waypoints(params, np.array([m]), t)[0]
        tg.waypoint_age[m] = 0
        wx, wy = w[0] - pos[0], w[1] - pos[1]
        dist = math.sqrt(wx * wx + wy * wy)
    if dist > 0.0:
        heading[0], heading[1] = _turn_toward(heading[0], heading[1], wx / dist, wy / dist, params)
    _straight(pos, heading, params)


def _flee(pos: F64, heading: F64, near: F64, params: Params) -> None:
    # Repulsion from the agents within rho in the agents' form
    # alpha_t**d * sum of w(r) * (y - x_a) (see agents.pair_weight), summed
    # in ascending agent id order.
    dx = pos[0] - near[:, 0]
    dy = pos[1] - near[:, 1]
    w = pair_weight(np.sqrt(dx * dx + dy * dy), params.d)
    sx = 0.0
    sy = 0.0
    for q in range(len(near)):
        sx = sx + w[q] * dx[q]
        sy = sy + w[q] * dy[q]
    strength = power(np.array([math.sqrt(math.pi / len(near))]), params.d)[0]
    vx = strength * sx
    vy = strength * sy
    s = math.sqrt(vx * vx + vy * vy)
    if s == 0.0:  # every contact sits on the target: no direction to flee in
        _straight(pos, heading, params)
        return
    heading[0] = vx / s
    heading[1] = vy / s
    if s > params.v_target:
        scale = params.v_target / s
        vx = vx * scale
        vy = vy * scale
    pos[0] = pos[0] + vx
    pos[1] = pos[1] + vy


def move_targets(targets: Targets, x: F64, d2: F64, t: int, params: Params) -> Targets:
    """Step 1: every target's policy gives its velocity; it moves.

    x: agent positions x[t]; d2: contact_d2(targets.y, x).
    """
    tg = targets.copy()
    rho2 = params.radius * params.radius
    for m in range(len(tg.y)):
        near = x[d2[m] <= rho2]
        pos, heading = tg.y[m], tg.heading[m]
        if params.policy == "nonevasive":
            _waypoint_move(m, tg, t, params)
        elif tg.dash[m] > 0:
            if params.evasion == "coast":
                _waypoint_move(m, tg, t, params)
            else:  # literal: straight along the escape heading
                _straight(pos, heading, params)
            tg.dash[m] -= 1
            if tg.dash[m] == 0:
                tg.contacts[m] = 0
        elif len(near):
            # A counter below 0 means "never met" (evasive_start = waypoints).
            tg.contacts[m] = max(tg.contacts[m], 0) + 1
            _flee(pos, heading, near, params)
            if tg.contacts[m] >= params.t_limit:
                tg.dash[m] = params.t_evade
                if params.t_evade == 0:
                    tg.contacts[m] = 0
        elif tg.contacts[m] < 0:  # not met yet: the non-evasive policy until the first contact
            _waypoint_move(m, tg, t, params)
        elif params.evasion == "coast":
            tg.contacts[m] = max(tg.contacts[m] - 1, 0)
            _straight(pos, heading, params)
        else:  # literal: waypoint motion between contacts, consecutive counter
            tg.contacts[m] = 0
            _waypoint_move(m, tg, t, params)
        _reflect(pos, heading, params.arena)
        tg.waypoint_age[m] += 1
    return tg


def visible_targets(y: F64, x: F64, params: Params) -> list[list[int]]:
    """For each agent, the indices of targets within rho of it (what it is told)."""
    within = contact_d2(y, x) <= params.radius * params.radius  # (J, N)
    # One conversion, not a numpy call per agent (the world runs this every tick).
    return [[m for m, seen in enumerate(row) if seen] for row in within.T.tolist()]
