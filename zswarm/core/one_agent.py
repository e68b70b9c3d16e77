"""The agents' rules for ONE agent, in plain Python floats and ints.

An agent process steps a single agent per tick, and the array functions of
`zswarm.core.agents` on one-row arrays are dominated by numpy's per-call
overhead (about 320 µs for `decide` with 50 candidates); these do the same
work with `math` and Python scalars. Every function here must stay
operation-for-operation equal to its counterpart in `agents.py` (same IEEE
operations, order and tie-breaks): tests/parity/test_one_agent.py compares
the two exactly, and a change to `agents.py` must be repeated here (and in
the numba engine). An agent runs `engagement_one` (2), `sight_one` (3) and
`decide_one` (4-8; its step 4 `nearest_one`, which the dashboard also uses);
inputs are what `ndarray.tolist()` gives, candidates sorted by id, the
stepped agent among them. docs/development.md, "Layout".
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from operator import mul as _mul
from typing import TYPE_CHECKING, Any

from zswarm.core import rng
from zswarm.core.constants import NONE, R_FLOOR
from zswarm.params import Params

if TYPE_CHECKING:  # numpy only for the conversions (tests): an agent process never loads it
    from zswarm.core.state import Agents

_INF = math.inf


@dataclass(slots=True)
class Row:
    """One agent's memory (one row of `Agents`) as Python scalars.

    Never changed once built (the functions here return new rows), but not
    frozen: an agent process builds three a tick, and a frozen dataclass's
    `__init__` (one `object.__setattr__` per field) costs five times more.
    """

    id: int
    x: tuple[float, float]
    v: tuple[float, float]
    a_r: float
    p_self: tuple[float, float]
    t_self: int
    p_att: tuple[float, float]
    t_att: int
    tracking: bool

    def replace(self, **changes: Any) -> Row:
        """A copy with these fields changed: what a strategy returns
        (`view.me.replace(v=..., tracking=...)`, docs/strategy.md)."""
        return replace(self, **changes)

    @classmethod
    def from_agents(cls, agents: Agents, q: int) -> Row:
        """Row q of `agents`."""
        x, v, p_self, p_att = (getattr(agents, f)[q].tolist() for f in ("x", "v", "p_self", "p_att"))
        return cls(
            id=int(agents.ids[q]),
            x=(x[0], x[1]),
            v=(v[0], v[1]),
            a_r=float(agents.a_r[q]),
            p_self=(p_self[0], p_self[1]),
            t_self=int(agents.t_self[q]),
            p_att=(p_att[0], p_att[1]),
            t_att=int(agents.t_att[q]),
            tracking=bool(agents.tracking[q]),
        )

    def to_agents(self) -> Agents:
        """This row as a one-row `Agents`."""
        import numpy as np

        from zswarm.core.state import Agents

        return Agents(
            ids=np.array([self.id], dtype=np.int64),
            x=np.array([self.x], dtype=np.float64),
            v=np.array([self.v], dtype=np.float64),
            a_r=np.array([self.a_r], dtype=np.float64),
            p_self=np.array([self.p_self], dtype=np.float64),
            t_self=np.array([self.t_self], dtype=np.int64),
            p_att=np.array([self.p_att], dtype=np.float64),
            t_att=np.array([self.t_att], dtype=np.int64),
            tracking=np.array([self.tracking], dtype=np.bool_),
        )


def _valid(stamp: int, t: int, memory: int) -> bool:
    """agents.valid for one stamp: t <= stamp + M.

    Exact in int64 as in numpy: Params bounds M by MAX_STEPS (10**12), and
    stamps lie in [NONE, t], so stamp + M never wraps.
    """
    return t <= stamp + memory


def _power(base: float, d: int) -> float:
    """agents.power: base**d by the same square-and-multiply sequence."""
    out = 1.0
    b = base
    e = d
    while e > 0:
        if e & 1:
            out = out * b
        b = b * b
        e >>= 1
    return out


def _powers(bases: list[float], d: int) -> list[float]:
    """`_power` of every base, by the same sequence of products, each step
    over the whole list at C level (a call per neighbour cost more than the
    products). The first product, 1.0 * b, is b itself, so it is skipped."""
    out: list[float] | None = None
    b = bases
    e = d
    while e > 0:
        if e & 1:
            out = b if out is None else list(map(_mul, out, b))
        e >>= 1
        if e:
            b = list(map(_mul, b, b))
    return [1.0] * len(bases) if out is None else out


def engagement_one(row: Row) -> bool:
    """Phase 2 (step 2) for one agent: its S as left by the last step. The
    agent reports it with its command; the world counts the reports."""
    return row.tracking


def sight_one(row: Row, seen: Sequence[tuple[float, float]], t: int, params: Params) -> Row:
    """Step 3 (agents.sight) at the row's position `row.x`.

    `seen`: the targets' new positions, in the order agents.sight gets them.
    """
    t_self = row.t_self if _valid(row.t_self, t, params.memory) else NONE
    p_self = row.p_self
    if len(seen):
        x0, x1 = row.x
        best = -1
        best_d2 = 0.0
        for m, (y0, y1) in enumerate(seen):
            dx = y0 - x0
            dy = y1 - x1
            d2 = dx * dx + dy * dy
            if d2 != d2:  # np.argmin stops at the first NaN
                best, best_d2 = m, d2
                break
            if best < 0 or d2 < best_d2:  # ties: the lowest index
                best, best_d2 = m, d2
        if best_d2 <= params.radius * params.radius:
            y0, y1 = seen[best]
            p_self = (float(y0), float(y1))
            t_self = t
    return Row(row.id, row.x, row.v, row.a_r, p_self, t_self, row.p_att, row.t_att, row.tracking)


def shared_memory_one(row: Row, t: int, params: Params) -> tuple[tuple[float, float], int]:
    """What the row offers its neighbours in step 5 (agents.shared_memory)."""
    if params.share == "own":
        return row.p_self, row.t_self
    if _valid(row.t_att, t, params.memory) and row.t_att > row.t_self:
        return row.p_att, row.t_att
    return row.p_self, row.t_self


def nearest_one(
    x0: float, x1: float, me: int, cand_ids: Sequence[int], xs: Sequence[float], ys: Sequence[float], k: int
) -> list[int]:
    """Step 4 (agents.neighbours) for the agent `me` at (x0, x1): the indices
    of its k nearest other candidates, nearest first.

    The candidates are `cand_ids` (ascending, `me` among them or not) at
    (xs[j], ys[j]). As in agents.neighbours: squared distances (candidate
    minus self), the rows of `me` at +inf, a stable sort (ties: the lower
    index, so the lower id; NaNs last, in index order), the first
    min(k, m - 1).
    """
    m = len(cand_ids)
    d2 = [(a - x0) * (a - x0) + (b - x1) * (b - x1) for a, b in zip(xs, ys, strict=True)]
    j = bisect.bisect_left(cand_ids, me)  # ids ascending: its rows (one, normally) from here
    while j < m and cand_ids[j] == me:
        d2[j] = _INF
        j += 1
    total = sum(d2)  # NaN exactly when some d2 is: all are >= 0 (at most inf)
    if total == total:
        order = sorted(range(m), key=d2.__getitem__)
    else:  # a NaN: numpy sorts NaNs last, in index order; Python's sort would not
        order = sorted(range(m), key=lambda i: (True, 0.0) if d2[i] != d2[i] else (False, d2[i]))
    # min(k, m - 1) is -1 only when m = 0, and then the slice is empty.
    return order[: min(k, m - 1)]


def decide_one(
    row: Row,
    cand_ids: Sequence[int],
    cand_rows: Sequence[float],
    share_t: Sequence[int],
    t: int,
    params: Params,
) -> Row:
    """Steps 4 to 8 for the row (agents.decide), after its step 3.

    The candidates (ids ascending, the row itself among them) are given as
    parallel sequences: ids, `cand_rows` with four numbers per candidate
    (x0, x1, offered p0, offered p1: the layout of the hub's Bundle) and the
    offered stamps. The row's own candidate entry only gives its place: it
    is never its own neighbour, and it offers itself its own memory.
    """
    me = row.id
    x0, x1 = row.x
    memory = params.memory
    xs = cand_rows[0::4]
    ys = cand_rows[1::4]

    # 4. agents.neighbours
    nbr = nearest_one(x0, x1, me, cand_ids, xs, ys, params.k)

    # 5. agents.attraction: the first maximum of the valid stamps, nearest
    # first (a stamp is valid while t <= stamp + M: `_valid`, written out).
    own_p, own_t = shared_memory_one(row, t, params)
    if nbr:
        best_j = nbr[0]
        best_t = share_t[best_j] if t <= share_t[best_j] + memory else NONE
        for j in nbr[1:]:
            tj = share_t[j]
            if tj > best_t and t <= tj + memory:  # an invalid stamp counts as NONE, never above
                best_j, best_t = j, tj
        best_p = (float(cand_rows[4 * best_j + 2]), float(cand_rows[4 * best_j + 3]))
    else:
        best_t = NONE
        best_p = (0.0, 0.0)
    if not t <= own_t + memory:
        own_t = NONE
    adopt = best_t > own_t
    p = best_p if adopt else own_p
    stamp = best_t if adopt else own_t
    tracking = stamp != NONE
    t_self = NONE if adopt else row.t_self

    # 6. agents.attraction_velocity; `+ 0.0` as np.where's 0.0 pull (it turns -0.0 into 0.0).
    cr = params.c * rng.uniform_one(params.seed, rng.AGENT_R, me, t)
    v0, v1 = row.v
    omega = params.omega
    if tracking:
        vx = omega * v0 + cr * (p[0] - x0)
        vy = omega * v1 + cr * (p[1] - x1)
    else:
        vx = omega * v0 + 0.0
        vy = omega * v1 + 0.0

    # 7. agents.next_repulsion_strength and agents.repulsion_velocity (sum in
    # ascending id order, i.e. ascending candidate index).
    a_r = row.a_r
    bounded = params.a_r_rule == "bounded"
    if tracking:
        if a_r > params.a_r_min:
            a_r = a_r - params.delta_track
            if bounded and not a_r > params.a_r_min:  # np.maximum: the bound when equal
                a_r = params.a_r_min
    elif a_r < params.a_r_max:
        a_r = a_r + params.delta_explore
        if bounded and not a_r < params.a_r_max:
            a_r = params.a_r_max
    d = params.d
    dxs = []
    dys = []
    bases = []
    for j in sorted(nbr):
        dx = x0 - xs[j]
        dy = x1 - ys[j]
        r = math.sqrt(dx * dx + dy * dy)
        dxs.append(dx)
        dys.append(dy)
        bases.append(1.0 / (R_FLOOR if r < R_FLOOR else r))  # np.maximum keeps a NaN
    sx = 0.0
    sy = 0.0
    for w, dx, dy in zip(_powers(bases, d + 1), dxs, dys, strict=True):
        sx = sx + w * dx
        sy = sy + w * dy
    strength = _power(a_r * math.sqrt(math.pi / params.k), d)
    vx = vx + strength * sx
    vy = vy + strength * sy

    # 8. agents.limit_speed
    s = math.sqrt(vx * vx + vy * vy)
    if params.speed_limit == "clip":
        scale = params.v_agent / s if s > params.v_agent else 1.0
    else:
        scale = params.v_agent / s if s > 0 else 1.0
    return Row(me, row.x, (vx * scale, vy * scale), a_r, row.p_self, t_self, p, stamp, tracking)
