"""The state of agents and targets, and the initial state of a run.

Agent arrays share one leading agent axis of length n: the whole swarm in the
simulator (n = N, row i = agent id i) or a single row in an agent's own
process (n = 1). Target arrays have a leading target axis of length J.

Times are integer step numbers. A memory slot that holds nothing has the time
`NONE`, chosen so that `NONE + M` cannot overflow and is always in the past:
"valid at t" is then simply `t <= stamp + M` (docs/strategy.md, "World").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from zswarm.core import rng
from zswarm.core.constants import NONE
from zswarm.params import Params

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class Agents:
    """Per-agent state (leading agent axis)."""

    ids: I64  # agent ids: key of the random streams and of tie-breaks
    x: F64  # (n, 2) positions
    v: F64  # (n, 2) stored velocities (the wall clamp leaves them alone)
    a_r: F64  # (n,) repulsion strength a_R
    p_self: F64  # (n, 2) own sighting: the target's position
    t_self: I64  # (n,) its time, or NONE
    p_att: F64  # (n, 2) attraction point of the last step
    t_att: I64  # (n,) its timestamp, or NONE
    tracking: NDArray[np.bool_]  # (n,) S_i as left by the last step

    def row(self, i: int) -> Agents:
        """Agent at index i as a one-row state."""
        return Agents(**{name: getattr(self, name)[i : i + 1] for name in _AGENT_FIELDS})

    def take(self, order: NDArray[np.int64]) -> Agents:
        """The rows in another order (or a subset)."""
        return Agents(**{name: getattr(self, name)[order] for name in _AGENT_FIELDS})

    def copy(self) -> Agents:
        return Agents(**{name: getattr(self, name).copy() for name in _AGENT_FIELDS})


_AGENT_FIELDS = tuple(Agents.__dataclass_fields__)


@dataclass(frozen=True)
class Targets:
    """Per-target state (leading target axis)."""

    y: F64  # (J, 2) positions
    heading: F64  # (J, 2) unit heading vectors (no angles: no trig per step)
    waypoint: F64  # (J, 2)
    waypoint_age: I64  # (J,) steps since the waypoint was drawn
    # (J,) contact counter of the evasive policy (-1: no contact yet, evasive_start = waypoints)
    contacts: I64
    dash: I64  # (J,) steps of dash still to go (0 = not dashing)

    def copy(self) -> Targets:
        return replace(self, **{n: getattr(self, n).copy() for n in Targets.__dataclass_fields__})


@dataclass(frozen=True)
class World:
    """Everything that changes during a run, at the start of step t."""

    t: int
    agents: Agents
    targets: Targets


def initial_agents(params: Params) -> Agents:
    n = params.n_agents
    ids = np.arange(n, dtype=np.int64)
    zero = np.zeros(n, dtype=np.int64)
    ux = rng.uniform(params.seed, rng.AGENT_INIT_X, ids, zero)
    uy = rng.uniform(params.seed, rng.AGENT_INIT_Y, ids, zero)
    margin = params.radius / 2
    if params.placement == "uniform":
        span = params.arena - 2 * margin
        x = np.stack([margin + ux * span, margin + uy * span], axis=1)
    else:  # uniform in a disc at the centre (sqrt: uniform in area)
        assert params.centre_radius is not None
        r = params.centre_radius * np.sqrt(ux)
        phi = 2 * math.pi * uy
        x = params.arena / 2 + np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
        x = np.clip(x, margin, params.arena - margin)
    none = np.full(n, NONE, dtype=np.int64)
    return Agents(
        ids=ids,
        x=x,
        v=np.zeros((n, 2)),
        a_r=np.full(n, params.a_r_min),
        p_self=np.zeros((n, 2)),
        t_self=none.copy(),
        p_att=np.zeros((n, 2)),
        t_att=none.copy(),
        tracking=np.zeros(n, dtype=np.bool_),
    )


def rejoined(agents: Agents, joined: NDArray[np.bool_], params: Params) -> Agents:
    """The rows in `joined` with the initial memory (as a fresh agent process
    starts: velocity zero, a_R = a_R,min, nothing remembered, not tracking),
    each at the position it has now."""
    if not joined.any():
        return agents
    fresh = initial_agents(params)
    return Agents(
        **{
            name: (getattr(agents, name) if name in ("ids", "x") else _where(joined, fresh, agents, name))
            for name in _AGENT_FIELDS
        }
    )


def _where(rows: NDArray[np.bool_], new: Agents, old: Agents, name: str) -> Any:
    a, b = getattr(new, name), getattr(old, name)
    return np.where(rows.reshape((-1,) + (1,) * (b.ndim - 1)), a, b)


def initial_targets(params: Params) -> Targets:
    """Targets uniform in the arena, pairwise at least 2*rho apart (rejection)."""
    J, L = params.n_targets, params.arena
    placed: list[tuple[float, float]] = []
    attempt = 0
    while len(placed) < J:
        m = len(placed)
        px = float(rng.uniform(params.seed, rng.TARGET_INIT_X, m, attempt)[0]) * L
        py = float(rng.uniform(params.seed, rng.TARGET_INIT_Y, m, attempt)[0]) * L
        attempt += 1
        if all(math.hypot(px - qx, py - qy) >= 2 * params.radius for qx, qy in placed):
            placed.append((px, py))
    ids = np.arange(J, dtype=np.int64)
    phi = 2 * math.pi * rng.uniform(params.seed, rng.TARGET_INIT_HEADING, ids, 0)
    # The first waypoint is drawn like every later one: at step -1, so the
    # draw at step 0 (if any) is a different number.
    waypoint = draw_waypoints(params, ids, np.full(J, -1, dtype=np.int64))
    return Targets(
        y=np.array(placed, dtype=np.float64),
        heading=np.stack([np.cos(phi), np.sin(phi)], axis=1),
        waypoint=waypoint,
        waypoint_age=np.zeros(J, dtype=np.int64),
        # -1: the evasive target has not met an agent yet, and follows waypoints until it does.
        contacts=np.full(J, -1 if _waypoints_first(params) else 0, dtype=np.int64),
        dash=np.zeros(J, dtype=np.int64),
    )


def _waypoints_first(params: Params) -> bool:
    return params.policy == "evasive" and params.evasive_start == "waypoints"


def draw_waypoints(params: Params, target_ids: I64, t: I64 | int) -> F64:
    """Waypoints uniform in the arena: the draw of target m at step t."""
    wx = rng.uniform(params.seed, rng.WAYPOINT_X, target_ids, t)
    wy = rng.uniform(params.seed, rng.WAYPOINT_Y, target_ids, t)
    return np.stack([wx, wy], axis=1) * params.arena


def initial_world(params: Params) -> World:
    return World(t=0, agents=initial_agents(params), targets=initial_targets(params))
