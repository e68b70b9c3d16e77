"""The agents' rules (docs/strategy.md, steps 3 to 9) as pure functions on a leading agent axis.

Every function takes arrays whose first axis is "the agents being stepped":
the whole swarm in the simulator, or one row in an agent's own process. The
neighbour candidates are a second set of rows that must contain the stepped
agents themselves and be sorted by agent id; then one row stepped alone gives
exactly the row of the batch (a test keeps that true).

Floating-point order is part of the contract: the numba engine repeats these
expressions operation for operation, and sums over neighbours run in
ascending id order, so the two engines agree to the last bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from zswarm.core import rng
from zswarm.core.constants import R_FLOOR, SPEED_TOLERANCE
from zswarm.core.state import F64, I64, NONE, Agents
from zswarm.params import Params


def valid(stamp: I64, t: int, memory: int) -> NDArray[np.bool_]:
    """Memory entries still valid at step t (expiry when t > stamp + M)."""
    return t <= stamp + memory


def power(base: F64, d: int) -> F64:
    """base**d by square-and-multiply, a fixed sequence of products.

    Not `**`: numpy's and numba's pow may round differently, and the fast
    engine must give the same bits (it runs this very sequence).
    """
    out = np.ones_like(base)
    b = base
    e = d
    while e > 0:
        if e & 1:
            out = out * b
        b = b * b
        e >>= 1
    return out


def pair_weight(r: F64, d: int) -> F64:
    """w(r) = rc**-(d+1) with rc = max(r, R_FLOOR).

    The repulsion sum over j of (alpha / r)**d * dx / r is computed as
    alpha**d * (sum over j of w(r) * dx): the same number for r >= R_FLOOR
    up to rounding, in an order both engines share; w depends on the pair
    alone, so an engine may compute it once for all pairs.
    """
    return power(1.0 / np.maximum(r, R_FLOOR), d + 1)


def sight(x: F64, p_self: F64, t_self: I64, target_y: F64, t: int, params: Params) -> tuple[F64, I64]:
    """Step 3: store the nearest target within rho as own sighting, else expire.

    `target_y` are the targets' new positions; an agent process passes only
    the targets the world told it about (an empty (0, 2) array when none).
    """
    p_self = p_self.copy()
    t_self = np.where(valid(t_self, t, params.memory), t_self, NONE)
    if len(target_y):
        dx = target_y[None, :, 0] - x[:, None, 0]
        dy = target_y[None, :, 1] - x[:, None, 1]
        d2 = dx * dx + dy * dy
        nearest = np.argmin(d2, axis=1)  # ties: lowest target index
        seen = d2[np.arange(len(x)), nearest] <= params.radius * params.radius
        p_self[seen] = target_y[nearest[seen]]
        t_self = np.where(seen, t, t_self)
    return p_self, t_self


def shared_memory(
    p_self: F64, t_self: I64, p_att: F64, t_att: I64, t: int, params: Params
) -> tuple[F64, I64]:
    """What an agent offers its neighbours in step 5 (after its step 3).

    own (default): its own sighting. relay: the newer of its own sighting and
    the attraction point it held last step, with the original timestamp, so
    information travels several hops (a tie goes to the own sighting).
    """
    if params.share == "own":
        return p_self, t_self
    att_ok = valid(t_att, t, params.memory) & (t_att > t_self)
    return np.where(att_ok[:, None], p_att, p_self), np.where(att_ok, t_att, t_self)


def neighbours(x: F64, ids: I64, cand_x: F64, cand_ids: I64, k: int) -> tuple[I64, F64]:
    """Step 4: the k nearest other candidates of each row, nearest first.

    Order is by (squared distance, candidate position), and the candidates are
    sorted by id, so distance ties go to the lower id in every engine. Returns
    candidate indices (n, kk) and their squared distances, kk = min(k, m - 1).
    """
    dx = cand_x[None, :, 0] - x[:, None, 0]
    dy = cand_x[None, :, 1] - x[:, None, 1]
    d2 = dx * dx + dy * dy
    d2 = np.where(cand_ids[None, :] == ids[:, None], np.inf, d2)
    kk = min(k, len(cand_ids) - 1)
    order = np.argsort(d2, axis=1, kind="stable")[:, :kk]
    return order, np.take_along_axis(d2, order, axis=1)


@dataclass(frozen=True)
class Attraction:
    p: F64  # (n, 2) attraction point (meaningless where not tracking)
    stamp: I64  # (n,) its timestamp, or NONE
    tracking: NDArray[np.bool_]  # (n,) S_i
    t_self: I64  # (n,) own sighting time after step 5 (NONE once forgotten)


def attraction(
    own_p: F64,
    own_t: I64,
    t_self: I64,
    nbr_p: F64,
    nbr_t: I64,
    t: int,
    params: Params,
) -> Attraction:
    """Step 5: the attraction point from own memory and the neighbours'.

    own_p/own_t: what this agent itself offers (see shared_memory).
    nbr_p (n, kk, 2) / nbr_t (n, kk): what its neighbours offer, nearest
    first. The newest valid neighbour entry wins if it is strictly newer than
    the own one (ties among neighbours: the nearest), and then the own
    sighting is forgotten; on a tie the agent keeps its own.
    """
    n = len(own_t)
    nbr_t = np.where(valid(nbr_t, t, params.memory), nbr_t, NONE)
    if nbr_t.shape[1]:
        best = np.argmax(nbr_t, axis=1)  # first maximum: the nearest
        best_t = nbr_t[np.arange(n), best]
        best_p = nbr_p[np.arange(n), best]
    else:
        best_t = np.full(n, NONE, dtype=np.int64)
        best_p = np.zeros((n, 2))
    own_t = np.where(valid(own_t, t, params.memory), own_t, NONE)
    adopt = best_t > own_t
    p = np.where(adopt[:, None], best_p, own_p)
    stamp = np.where(adopt, best_t, own_t)
    return Attraction(
        p=p,
        stamp=stamp,
        tracking=stamp != NONE,
        t_self=np.where(adopt, NONE, t_self),
    )


def pso_r(ids: I64, t: int, params: Params) -> F64:
    """The scalar r ~ U(0, 1) of each agent at step t (one for both axes)."""
    return rng.uniform(params.seed, rng.AGENT_R, ids, t)


def attraction_velocity(v: F64, x: F64, att: Attraction, r: F64, params: Params) -> F64:
    """Step 6: omega * v + c * r * (p - x), or omega * v with no point."""
    cr = params.c * r
    pull = np.where(att.tracking[:, None], cr[:, None] * (att.p - x), 0.0)
    out: F64 = params.omega * v + pull
    return out


def next_repulsion_strength(a_r: F64, tracking: NDArray[np.bool_], params: Params) -> F64:
    """Step 7, first half: a_R falls while tracking, rises while exploring.

    spec (default): a tracking agent with a_R > a_R,min loses delta_track and
    an exploring one with a_R < a_R,max gains delta_explore, so a tracking
    agent's a_R may end below a_R,min (down to a_R,min - delta_track) and
    stays there while it tracks. bounded: a step that would cross a bound
    stops at it, so a_R stays in [a_R,min, a_R,max].
    """
    down = a_r - params.delta_track
    up = a_r + params.delta_explore
    if params.a_r_rule == "bounded":
        down = np.maximum(down, params.a_r_min)
        up = np.minimum(up, params.a_r_max)
    return np.where(
        tracking, np.where(a_r > params.a_r_min, down, a_r), np.where(a_r < params.a_r_max, up, a_r)
    )


def repulsion_velocity(x: F64, cand_x: F64, nbr_order: I64, alpha: F64, d: int) -> F64:
    """Step 7, second half: sum of (alpha / r)^d (x_i - x_j) / r over neighbours.

    nbr_order (n, kk) holds, per row, candidate indices in ascending id
    order: the summation order both engines share.
    """
    n, kk = nbr_order.shape
    # Each pair's terms at once (elementwise: the same numbers pair by pair),
    # then summed one neighbour after another, in that order.
    other = cand_x[nbr_order]
    dx = x[:, 0, None] - other[:, :, 0]
    dy = x[:, 1, None] - other[:, :, 1]
    w = pair_weight(np.sqrt(dx * dx + dy * dy), d)
    wx, wy = w * dx, w * dy
    acc = np.zeros((n, 2))
    for q in range(kk):
        acc[:, 0] = acc[:, 0] + wx[:, q]
        acc[:, 1] = acc[:, 1] + wy[:, q]
    # alpha**d outside the sum: the sum then does not depend on a_R, so an
    # engine can form it in the same pass that finds the neighbours.
    out: F64 = power(alpha, d)[:, None] * acc
    return out


def limit_speed(v: F64, params: Params) -> F64:
    """Step 8: clip |v| to v_a (default) or normalise every v to v_a."""
    s = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])
    if params.speed_limit == "clip":
        scale = np.where(s > params.v_agent, params.v_agent / np.where(s > 0, s, 1.0), 1.0)
    else:  # a standing agent has no direction to normalise: it stays put
        scale = np.where(s > 0, params.v_agent / np.where(s > 0, s, 1.0), 1.0)
    out: F64 = v * scale[:, None]
    return out


def clip_commands(v: F64, params: Params) -> F64:
    """The world's check of commanded velocities before step 9: a speed
    clearly above v_a (beyond SPEED_TOLERANCE) is scaled to v_a, because the
    world does not trust agents; any other is left to the last bit. Returns
    a new array."""
    v = v.copy()
    speed = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])
    over = speed > params.v_agent * (1.0 + SPEED_TOLERANCE)
    if over.any():
        v[over] *= (params.v_agent / speed[over])[:, None]
    return v


def move(x: F64, v: F64, params: Params) -> F64:
    """Step 9: x + v, clamped to a margin rho/2 inside the walls."""
    margin = params.radius / 2
    out: F64 = np.clip(x + v, margin, params.arena - margin)
    return out


def repulsion_alpha(a_r: F64, params: Params) -> F64:
    """alpha = a_R * sqrt(pi / k), with the parameter k (not the live count)."""
    out: F64 = a_r * math.sqrt(math.pi / params.k)
    return out


@dataclass(frozen=True)
class Candidates:
    """The rows an agent chooses its neighbours from, sorted by id."""

    ids: I64
    x: F64
    share_p: F64
    share_t: I64


def decide(me: Agents, cands: Candidates, t: int, params: Params) -> Agents:
    """Steps 4 to 8 for the rows in `me` (after their step 3).

    Returns the rows with the new velocity, a_R, attraction point, tracking
    state and own-sighting time; positions are unchanged (the world moves).
    """
    nbr, _ = neighbours(me.x, me.ids, cands.x, cands.ids, params.k)
    own_p, own_t = shared_memory(me.p_self, me.t_self, me.p_att, me.t_att, t, params)
    att = attraction(own_p, own_t, me.t_self, cands.share_p[nbr], cands.share_t[nbr], t, params)
    v_att = attraction_velocity(me.v, me.x, att, pso_r(me.ids, t, params), params)
    a_r = next_repulsion_strength(me.a_r, att.tracking, params)
    by_id = np.sort(nbr, axis=1)  # candidates are id-sorted: index order is id order
    v_rep = repulsion_velocity(me.x, cands.x, by_id, repulsion_alpha(a_r, params), params.d)
    v = limit_speed(v_att + v_rep, params)
    return Agents(
        ids=me.ids,
        x=me.x,
        v=v,
        a_r=a_r,
        p_self=me.p_self,
        t_self=att.t_self,
        p_att=att.p,
        t_att=att.stamp,
        tracking=att.tracking,
    )
