"""The fast engine: the canonical step (docs/strategy.md) compiled with numba, for whole runs.

It repeats `zswarm.core` (agents, targets, step) operation for operation, in
loops instead of array expressions, so that for the same parameters and seed
it produces the same bits (tests/parity/test_engine.py at every step, over
option sets that take every option value). Its neighbour search is all pairs
or a grid of cells ("auto" takes the grid from GRID_FROM_N agents), which
choose the same sets (tests/parity/test_neighbours.py). How it organises the
work: docs/performance.md, "What the engine does to be fast, and what it may
not do". The state arrays are updated in place; `run` copies the caller's
state first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from zswarm.core import rng
from zswarm.core.agents import R_FLOOR
from zswarm.core.membership import Membership
from zswarm.core.state import NONE, World, rejoined
from zswarm.core.targets import turn_constants
from zswarm.params import ParamError, Params

_GOLDEN = np.uint64(rng.GOLDEN)
_MUL1 = np.uint64(rng.MUL1)
_MUL2 = np.uint64(rng.MUL2)
_S11 = np.uint64(11)
_S27 = np.uint64(27)
_S30 = np.uint64(30)
_S31 = np.uint64(31)
_TWO_M53 = 1.0 / 9007199254740992.0

# Indices into the packed parameter arrays.
(F_L, F_RHO, F_VA, F_VO, F_OMEGA, F_C, F_ARMIN, F_ARMAX, F_DTRACK, F_DEXPLORE, F_ALPHA_K,
 F_WR, F_TURN, F_COS, F_SIN) = range(15)  # fmt: skip
(I_K, I_M, I_D, I_EVASIVE, I_COAST, I_RELAY, I_NORMALISE, I_TLIMIT, I_TEVADE,
 I_WPERIOD, I_BOUNDED) = range(11)  # fmt: skip
# (evasive_start is in the initial state: a contact counter of -1, "not met yet")


def pack(params: Params) -> tuple[np.ndarray, np.ndarray]:
    cos_l, sin_l = turn_constants(params)
    fp = np.array(
        [
            params.arena,
            params.radius,
            params.v_agent,
            params.v_target,
            params.omega,
            params.c,
            params.a_r_min,
            params.a_r_max,
            params.delta_track,
            params.delta_explore,
            math.sqrt(math.pi / params.k),
            params.waypoint_radius,
            params.turn_limit,
            cos_l,
            sin_l,
        ]
    )
    ip = np.array(
        [
            params.k,
            params.memory,
            params.d,
            params.policy == "evasive",
            params.evasion == "coast",
            params.share == "relay",
            params.speed_limit == "normalise",
            params.t_limit,
            params.t_evade,
            params.waypoint_period,
            params.a_r_rule == "bounded",
        ],
        dtype=np.int64,
    )
    return fp, ip


@numba.njit(cache=True, inline="always")
def _mix64(z: np.uint64) -> np.uint64:
    z = (z ^ (z >> _S30)) * _MUL1
    z = (z ^ (z >> _S27)) * _MUL2
    return z ^ (z >> _S31)


@numba.njit(cache=True)
def uniform(key: np.uint64, entity: int, counter: int) -> float:
    """The scalar twin of `rng.uniform` (same bits)."""
    z = _mix64(key ^ (np.uint64(entity) * _GOLDEN))
    z = _mix64(z + np.uint64(counter) * _GOLDEN)
    return float(z >> _S11) * _TWO_M53


@numba.njit(cache=True, inline="always")
def _power(base: float, d: int) -> float:
    # square-and-multiply, exactly as agents.power
    out = 1.0
    b = base
    e = d
    while e > 0:
        if e & 1:
            out = out * b
        b = b * b
        e >>= 1
    return out


@numba.njit(cache=True, inline="always")
def _pair_weight(r: float, d: int) -> float:
    return _power(1.0 / max(r, R_FLOOR), d + 1)


@numba.njit(cache=True)
def _kth_smallest(buf, n, kth):  # type: ignore[no-untyped-def]
    # Hoare quickselect on buf[0:n]; reorders buf, returns the kth value.
    lo = 0
    hi = n - 1
    while lo < hi:
        a = buf[lo]
        b = buf[(lo + hi) // 2]
        c = buf[hi]
        pivot = max(min(a, b), min(max(a, b), c))  # median of three
        i = lo
        j = hi
        while i <= j:
            while buf[i] < pivot:
                i += 1
            while buf[j] > pivot:
                j -= 1
            if i <= j:
                tmp = buf[i]
                buf[i] = buf[j]
                buf[j] = tmp
                i += 1
                j -= 1
        if kth <= j:
            hi = j
        elif kth >= i:
            lo = i
        else:
            break
    return buf[kth]


_BIGGEST = np.int64(0x7FFFFFFFFFFFFFFF)


@intrinsic
def _bits(typingctx, x):  # type: ignore[no-untyped-def]
    """The bits of a double read as an int64: non-negative doubles (infinity
    included) order like them, and integer max/min reductions vectorise
    where float ones may not."""

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], context.get_value_type(types.int64))

    return types.int64(types.float64), codegen


@numba.njit(cache=True)
def _select_neighbours(i, kk, thr, m, cand_d2, cand_id, nbr, member):  # type: ignore[no-untyped-def]
    """Agent i's kk neighbours given the kk-th distance thr, into nbr[i, :kk],
    from m candidates (squared distances and ascending ids in cand_*) that
    hold them and every member of the old set, so that member[i] (-1 for a
    member, else 0) needs updating only for them.

    All candidates below thr, then those at thr by ascending id while places
    are left (the reference's stable sort), listed in ascending id.
    """
    below = 0
    for s in range(m):
        below += cand_d2[s] < thr
    room = kk - below
    count = 0
    for s in range(m):
        d = cand_d2[s]
        j = cand_id[s]
        take = d < thr
        if d == thr and room > 0:
            take = True
            room -= 1
        member[i, j] = -np.int8(take)
        nbr[i, count] = j
        count += take


@numba.njit(cache=True)
def _drop_farthest(i, m, cand_d2, cand_id, nbr, member):  # type: ignore[no-untyped-def]
    """_select_neighbours for m = kk + 1 candidates (the usual change: one
    agent in, one out): all but the farthest, of the farthest tied the
    highest id (the lowest are kept), found in one pass."""
    top = np.int64(-1)
    out = 0
    for s in range(m):
        b = _bits(cand_d2[s])
        later = b >= top  # ties: the later, higher id
        top = b if later else top
        out = s if later else out
    q = 0
    for s in range(m):
        j = cand_id[s]
        keep = s != out
        member[i, j] = -np.int64(keep)
        nbr[i, q] = j
        q += keep


@numba.njit(cache=True)
def _reflect(y, h, m, L):  # type: ignore[no-untyped-def]
    for a in range(2):
        if y[m, a] < 0.0:
            y[m, a] = 0.0
            h[m, a] = abs(h[m, a])
        elif y[m, a] > L:
            y[m, a] = L
            h[m, a] = -abs(h[m, a])


@numba.njit(cache=True)
def _waypoint_move(m, y, h, w, w_age, t, fp, ip, key_wx, key_wy):  # type: ignore[no-untyped-def]
    wx = w[m, 0] - y[m, 0]
    wy = w[m, 1] - y[m, 1]
    dist = math.sqrt(wx * wx + wy * wy)
    if dist <= fp[F_WR] or w_age[m] >= ip[I_WPERIOD]:
        w[m, 0] = uniform(key_wx, m, t) * fp[F_L]
        w[m, 1] = uniform(key_wy, m, t) * fp[F_L]
        w_age[m] = 0
        wx = w[m, 0] - y[m, 0]
        wy = w[m, 1] - y[m, 1]
        dist = math.sqrt(wx * wx + wy * wy)
    if dist > 0.0:
        ux = wx / dist
        uy = wy / dist
        if fp[F_TURN] >= 180.0 or h[m, 0] * ux + h[m, 1] * uy >= fp[F_COS]:
            h[m, 0] = ux
            h[m, 1] = uy
        else:
            hx = h[m, 0]
            hy = h[m, 1]
            sign = 1.0 if hx * uy - hy * ux >= 0.0 else -1.0
            h[m, 0] = hx * fp[F_COS] - sign * hy * fp[F_SIN]
            h[m, 1] = sign * hx * fp[F_SIN] + hy * fp[F_COS]
    y[m, 0] = y[m, 0] + fp[F_VO] * h[m, 0]
    y[m, 1] = y[m, 1] + fp[F_VO] * h[m, 1]


@numba.njit(cache=True)
def _move_targets(x, y, h, w, w_age, contacts, dash, cov, t, fp, ip, key_wx, key_wy):  # type: ignore[no-untyped-def]
    n = x.shape[0]
    rho2 = fp[F_RHO] * fp[F_RHO]
    vo = fp[F_VO]
    d = ip[I_D]
    for m in range(y.shape[0]):
        n_near = 0
        for a in range(n):
            dx = x[a, 0] - y[m, 0]
            dy = x[a, 1] - y[m, 1]
            if dx * dx + dy * dy <= rho2:
                n_near += 1
        cov[m] += 1 if n_near > 0 else 0
        straight = False
        if ip[I_EVASIVE] == 0:
            _waypoint_move(m, y, h, w, w_age, t, fp, ip, key_wx, key_wy)
        elif dash[m] > 0:
            if ip[I_COAST] == 1:
                _waypoint_move(m, y, h, w, w_age, t, fp, ip, key_wx, key_wy)
            else:
                straight = True
            dash[m] -= 1
            if dash[m] == 0:
                contacts[m] = 0
        elif n_near > 0:
            contacts[m] = max(contacts[m], 0) + 1  # below 0: not met yet (evasive_start)
            sx = 0.0
            sy = 0.0
            for a in range(n):
                ex = x[a, 0] - y[m, 0]
                ey = x[a, 1] - y[m, 1]
                if ex * ex + ey * ey <= rho2:
                    dx = y[m, 0] - x[a, 0]
                    dy = y[m, 1] - x[a, 1]
                    wa = _pair_weight(math.sqrt(dx * dx + dy * dy), d)
                    sx = sx + wa * dx
                    sy = sy + wa * dy
            strength = _power(math.sqrt(math.pi / n_near), d)
            vx = strength * sx
            vy = strength * sy
            s = math.sqrt(vx * vx + vy * vy)
            if s == 0.0:
                straight = True
            else:
                h[m, 0] = vx / s
                h[m, 1] = vy / s
                if s > vo:
                    scale = vo / s
                    vx = vx * scale
                    vy = vy * scale
                y[m, 0] = y[m, 0] + vx
                y[m, 1] = y[m, 1] + vy
            if contacts[m] >= ip[I_TLIMIT]:
                dash[m] = ip[I_TEVADE]
                if ip[I_TEVADE] == 0:
                    contacts[m] = 0
        elif contacts[m] < 0:  # not met yet: waypoints until the first contact
            _waypoint_move(m, y, h, w, w_age, t, fp, ip, key_wx, key_wy)
        elif ip[I_COAST] == 1:
            contacts[m] = max(contacts[m] - 1, 0)
            straight = True
        else:
            contacts[m] = 0
            _waypoint_move(m, y, h, w, w_age, t, fp, ip, key_wx, key_wy)
        if straight:
            y[m, 0] = y[m, 0] + vo * h[m, 0]
            y[m, 1] = y[m, 1] + vo * h[m, 1]
        _reflect(y, h, m, fp[F_L])
        w_age[m] += 1


@numba.njit(cache=True)
def _all_pairs_neighbours(xs, ys, kk, row, member, cached, buf, cand_d2, cand_id, nbr):  # type: ignore[no-untyped-def]
    """Step 4 from all N^2 squared distances (self: +inf, so never a neighbour).

    Last step's set of an agent is kept if all its members are still nearer
    than every other agent (strictly: a tie is left to the exact selection);
    agents move little, so it mostly is. Otherwise the k nearest are among
    the agents within the old set's farthest member, so the k-th distance
    is found, and the set chosen, among those few. With k = N - 1 every
    other agent is a neighbour: once found, the sets never change.

    member[i, j] (int8) is -1 if j is in i's set, else 0, and -1 for j = i (at
    distance 0, it leaves the largest member distance as it is), so that
    one pass over a row finds its distances and both extremes with integer
    ands, ors, max and min on their bits (_bits).
    """
    n = xs.shape[0]
    if kk == n - 1 and cached[0]:
        return
    for i in range(n):
        xi0 = xs[i]
        xi1 = ys[i]
        far = np.int64(-1)  # the members' largest distance; the others' smallest
        near = _BIGGEST
        for j in range(n):
            dx = xs[j] - xi0
            dy = ys[j] - xi1
            d = dx * dx + dy * dy
            row[j] = d
            b = _bits(d)
            m = np.int64(member[i, j])  # -1 or 0, sign-extended
            far = max(far, b & m)
            near = min(near, b | (m & _BIGGEST))
        if cached[i] and far < near:
            continue
        row[i] = np.inf
        if not cached[i]:
            for j in range(n):
                cand_d2[j] = row[j]
                cand_id[j] = j
                buf[j] = row[j]
            thr = _kth_smallest(buf, n, kk - 1)
            _select_neighbours(i, kk, thr, n, cand_d2, cand_id, nbr, member)
            member[i, i] = -1
            cached[i] = True
            continue
        if kk == 1:  # the nearest is at near: the first (lowest id) there
            j = 0
            while _bits(row[j]) != near:
                j += 1
            member[i, nbr[i, 0]] = 0
            member[i, j] = -1
            nbr[i, 0] = j
            continue
        m = 0
        for j in range(n):
            d = row[j]
            cand_d2[m] = d
            cand_id[m] = j
            m += _bits(d) <= far
        if m == kk + 1:
            _drop_farthest(i, m, cand_d2, cand_id, nbr, member)
        else:
            thr = _kth_of_candidates(cand_d2, m, kk, buf)
            _select_neighbours(i, kk, thr, m, cand_d2, cand_id, nbr, member)


# The grid's functions allocate nothing, so they are compiled without numba's
# runtime (its option _nrt=False): the arrays passed to the calls made per
# agent then cost no atomic increments and decrements of their reference
# counts, which took much of the time of those short calls.
_NO_NRT: dict[str, Any] = {"_nrt": False}

# Agents per cell the grid aims at: small cells fit the searched square
# closely to the disc of the k nearest, large ones cost fewer cell visits.
_PER_CELL = 2.0
# Height over width of a cell: a square is searched row by row, each row a
# contiguous run of the cell-sorted agents, and a row costs more to start
# than an agent to test, so fewer, longer rows are quicker.
_TALL = 8.0


@numba.njit(cache=True, **_NO_NRT)
def _grid_layout(xs, ys, geo):  # type: ignore[no-untyped-def]
    """Cells over the agents' bounding box, about _PER_CELL agents each,
    _TALL times as high as wide.

    Writes (lowest x, lowest y, 1 / width, 1 / height, rounding margin) into
    geo and returns the cell counts across x and y, at most 4 N + 4 cells in all.
    """
    n = xs.shape[0]
    lox = hix = xs[0]
    loy = hiy = ys[0]
    for i in range(n):
        lox = min(lox, xs[i])
        hix = max(hix, xs[i])
        loy = min(loy, ys[i])
        hiy = max(hiy, ys[i])
    w = hix - lox
    h = hiy - loy
    side = max(math.sqrt(w * h * _PER_CELL / n), max(w, h) * _PER_CELL / n)
    if not side > 0.0:  # every agent on one point
        side = 1.0
    sx = side / math.sqrt(_TALL)  # the same area, taller than wide
    sy = side * math.sqrt(_TALL)
    while (w / sx + 1.0) * (h / sy + 1.0) > 4.0 * n + 4.0:
        sx *= 2.0
        sy *= 2.0
    geo[0] = lox
    geo[1] = loy
    geo[2] = 1.0 / sx
    geo[3] = 1.0 / sy
    # Cell indices and cell edges are rounded; an agent is never further than
    # this outside the cell it is filed in (far more than the rounding).
    geo[4] = 1e-9 * (abs(lox) + abs(loy) + w + h + sx + sy)
    return int(w / sx) + 1, int(h / sy) + 1


@numba.njit(cache=True, inline="always", **_NO_NRT)
def _cell(p, lo, inv_side, cells):  # type: ignore[no-untyped-def]
    # monotone in p, clipped to the grid: what lies beyond it is in an edge cell
    return max(min(int((p - lo) * inv_side), cells - 1), 0)


@numba.njit(cache=True, **_NO_NRT)
def _build_grid(xs, ys, geo, ncx, ncy, home, start, gx, gy, gid):  # type: ignore[no-untyped-def]
    """Counting sort of the agents by cell (row-major), ascending id within a cell."""
    n = xs.shape[0]
    ncell = ncx * ncy
    for c in range(ncell + 1):
        start[c] = 0
    for i in range(n):
        c = _cell(ys[i], geo[1], geo[3], ncy) * ncx + _cell(xs[i], geo[0], geo[2], ncx)
        home[i] = c
        start[c + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    for i in range(n):
        c = home[i]
        s = start[c]
        gx[s] = xs[i]
        gy[s] = ys[i]
        gid[s] = i
        start[c] = s + 1
    for c in range(ncell, 0, -1):  # back to the first slot of each cell
        start[c] = start[c - 1]
    start[0] = 0


@numba.njit(cache=True, inline="always", **_NO_NRT)
def _square(px, py, reach, geo, ncx, ncy):  # type: ignore[no-untyped-def]
    # the cells under the square [p - reach, p + reach], as column and row ranges
    x0 = _cell(px - reach, geo[0], geo[2], ncx)
    x1 = _cell(px + reach, geo[0], geo[2], ncx)
    y0 = _cell(py - reach, geo[1], geo[3], ncy)
    y1 = _cell(py + reach, geo[1], geo[3], ncy)
    return x0, x1, y0, y1


@numba.njit(cache=True, **_NO_NRT)
def _window(i, px, py, hi, geo, ncx, ncy, start, gx, gy, gid, band_d2, band_id):  # type: ignore[no-untyped-def]
    """The other agents within hi of (px, py), from the cells of the square
    [p - hi, p + hi], with their squared distances, into band_*; returns
    their count.

    The square is widened by the rounding margin, so that no agent whose
    squared distance is at most hi^2 is outside it.
    """
    x0, x1, y0, y1 = _square(px, py, hi + geo[4], geo, ncx, ncy)
    return _scan(i, px, py, hi * hi, x0, x1, y0, y1, ncx, start, gx, gy, gid, band_d2, band_id)


@numba.njit(cache=True, **_NO_NRT)
def _scan(i, px, py, lim2, x0, x1, y0, y1, ncx, start, gx, gy, gid, band_d2, band_id):  # type: ignore[no-untyped-def]
    """The agents but i of the cells x0..x1, y0..y1 whose squared distance
    from (px, py) is at most lim2, with those distances, into band_*;
    returns their count."""
    nb = 0
    for row in range(y0, y1 + 1):
        first = start[row * ncx + x0]
        last = start[row * ncx + x1 + 1]
        rx = gx[first:last]  # indexed from 0: no wraparound (_grid_update)
        ry = gy[first:last]
        rid = gid[first:last]
        for u in range(last - first):
            j = rid[u]
            dx = rx[u] - px
            dy = ry[u] - py
            d2 = dx * dx + dy * dy
            band_d2[nb] = d2
            band_id[nb] = j
            nb += (j != i) & (d2 <= lim2)
    return nb


# Up to this many values, an order statistic is found by counting ranks:
# more comparisons than a quickselect, but none of its mispredicted branches.
_RANK_MAX = 48


@numba.njit(cache=True)
def _order_statistic(values, m, want, buf):  # type: ignore[no-untyped-def]
    """The want-th smallest (from 0) of values[:m]; values is left as it is."""
    if m <= _RANK_MAX:
        for s in range(m):
            v = values[s]
            less = 0
            same = 0
            for u in range(m):
                less += values[u] < v
                same += values[u] == v
            if less <= want < less + same:
                return v
    for s in range(m):
        buf[s] = values[s]
    return _kth_smallest(buf, m, want)


@numba.njit(cache=True, **_NO_NRT)
def _choose(i, kk, nb, band_d2, band_id, buf, sel, tie, nbr):  # type: ignore[no-untyped-def]
    """Agent i's kk nearest into nbr[i, :kk] in ascending id, from nb
    candidates (squared distances and ids in band_*) that hold them all.

    The kk-th distance thr is an order statistic of the candidates; then
    those below it, and the lowest ids at it while places are left.
    """
    thr = _order_statistic(band_d2, nb, kk - 1, buf)
    q = 0
    nt = 0
    for s in range(nb):
        d = band_d2[s]
        j = band_id[s]
        sel[q] = j
        q += d < thr
        tie[nt] = j
        nt += d == thr
    for a in range(kk - q):
        low = a
        for b in range(a + 1, nt):
            if tie[b] < tie[low]:
                low = b
        sel[q] = tie[low]
        tie[low] = tie[a]
        q += 1
    _insertion_sort(sel, kk)
    for a in range(kk):
        nbr[i, a] = sel[a]


@numba.njit(cache=True, inline="always", **_NO_NRT)
def _insertion_sort(a, m):  # type: ignore[no-untyped-def]
    for u in range(1, m):
        j = a[u]
        b = u - 1
        while b >= 0 and a[b] > j:
            a[b + 1] = a[b]
            b -= 1
        a[b + 1] = j


@numba.njit(cache=True, inline="always", **_NO_NRT)
def _farthest(i, px, py, xs, ys, kk, nbr):  # type: ignore[no-untyped-def]
    """The largest squared distance from (px, py) of the members nbr[i, :kk],
    computed as the grid's scans compute it, so the same bits.

    Four running maxima, not one: a maximum is exact in any order, and four
    independent chains let the loads and comparisons overlap.
    """
    f0 = f1 = f2 = f3 = 0.0
    a = 0
    while a + 4 <= kk:
        j0 = nbr[i, a]
        j1 = nbr[i, a + 1]
        j2 = nbr[i, a + 2]
        j3 = nbr[i, a + 3]
        dx0 = xs[j0] - px
        dy0 = ys[j0] - py
        dx1 = xs[j1] - px
        dy1 = ys[j1] - py
        dx2 = xs[j2] - px
        dy2 = ys[j2] - py
        dx3 = xs[j3] - px
        dy3 = ys[j3] - py
        f0 = max(f0, dx0 * dx0 + dy0 * dy0)
        f1 = max(f1, dx1 * dx1 + dy1 * dy1)
        f2 = max(f2, dx2 * dx2 + dy2 * dy2)
        f3 = max(f3, dx3 * dx3 + dy3 * dy3)
        a += 4
    while a < kk:
        j = nbr[i, a]
        dx = xs[j] - px
        dy = ys[j] - py
        f0 = max(f0, dx * dx + dy * dy)
        a += 1
    return max(max(f0, f1), max(f2, f3))


@numba.njit(cache=True, **_NO_NRT)
def _grid_update(  # type: ignore[no-untyped-def]
    i, xs, ys, kk, geo, ncx, ncy, start, gx, gy, gid, band_d2, band_id, buf, sel, tie, mark, nbr, count_first,
):  # fmt: skip
    """Agent i's kk nearest, from last step's set in nbr[i, :kk].

    Those kk agents are within far, the largest of their squared distances
    now, so the kk nearest are all within it too: the candidates are the
    agents of the square [p - sqrt(far), p + sqrt(far)] with a squared
    distance of at most far. Agents move little, so these are mostly the old
    set itself (then nothing changes) or a few more (_update_set).

    count_first (a guess that the set stands, as it did last step): the
    candidates are first only counted, in a loop that vectorises, and listed
    only if there are others than the old set. Returns whether it stood.
    """
    px = xs[i]
    py = ys[i]
    far = _farthest(i, px, py, xs, ys, kk, nbr)
    x0, x1, y0, y1 = _square(px, py, math.sqrt(far) + geo[4], geo, ncx, ncy)
    if count_first:
        within = 0  # agent i itself and its old set are among them
        for row in range(y0, y1 + 1):
            first = start[row * ncx + x0]
            last = start[row * ncx + x1 + 1]
            # views indexed from 0: numba then needs no wraparound of a
            # negative index, and the loop loads contiguously, not by gathers
            rx = gx[first:last]
            ry = gy[first:last]
            for u in range(last - first):
                dx = rx[u] - px
                dy = ry[u] - py
                within += dx * dx + dy * dy <= far
        if within == kk + 1:
            return True
    m = _scan(i, px, py, far, x0, x1, y0, y1, ncx, start, gx, gy, gid, band_d2, band_id)
    if m == kk:  # only the old set is within far: it stands
        return True
    for a in range(kk):
        mark[nbr[i, a]] = True
    _update_set(i, kk, m, band_d2, band_id, buf, sel, tie, mark, nbr)
    return False


# Up to this many candidates beyond kk, the kk-th distance is found as the
# (m - kk + 1)-th largest, keeping the few largest seen in a sorted list;
# beyond, counting ranks (_order_statistic) is quicker than its insertions.
_FEW_MORE = 2


@numba.njit(cache=True, inline="always")
def _kth_of_few_more(values, m, kk, top):  # type: ignore[no-untyped-def]
    """The kk-th smallest of values[:m] (m - kk small): the (m - kk + 1)-th largest."""
    e = m - kk + 1
    for a in range(e):
        top[a] = -np.inf
    for s in range(m):
        v = values[s]
        if v > top[e - 1]:  # among the e largest so far: insert, descending
            b = e - 1
            while b > 0 and top[b - 1] < v:
                top[b] = top[b - 1]
                b -= 1
            top[b] = v
    return top[e - 1]


@numba.njit(cache=True, inline="always")
def _kth_of_candidates(cand_d2, m, kk, buf):  # type: ignore[no-untyped-def]
    """The kk-th smallest of cand_d2[:m], m >= kk (cand_d2 is left as it is)."""
    if m - kk <= _FEW_MORE:
        return _kth_of_few_more(cand_d2, m, kk, buf)
    return _order_statistic(cand_d2, m, kk - 1, buf)


@numba.njit(cache=True, inline="always", **_NO_NRT)
def _update_set(i, kk, m, cand_d2, cand_id, buf, sel, tie, mark, nbr):  # type: ignore[no-untyped-def]
    """Agent i's new set from m > kk candidates that hold its kk nearest,
    where mark[j] says j was in last step's set nbr[i, :kk] (cleared here).

    The kk-th distance thr is found among the candidates; those nearer and,
    at thr, the lowest ids while places are left (the reference's stable
    sort) are kept. Old members not kept leave; the few newcomers kept are
    merged into the old set's ascending order, so no full sort is needed.
    """
    thr = _kth_of_candidates(cand_d2, m, kk, buf)
    room = kk
    nt = 0
    for s in range(m):
        d = cand_d2[s]
        room -= d < thr
        tie[nt] = cand_id[s]
        nt += d == thr
    cut = _BIGGEST  # ids at thr up to cut are kept
    if nt > room:
        _insertion_sort(tie, nt)
        cut = tie[room - 1] if room > 0 else np.int64(-1)
    nn = 0  # newcomers kept
    for s in range(m):
        j = cand_id[s]
        d = cand_d2[s]
        kept = (d < thr) | ((d == thr) & (j <= cut))
        old = mark[j]
        tie[nn] = j
        nn += kept & ~old
        mark[j] = kept & old
    _insertion_sort(tie, nn)
    q = 0
    u = 0
    for a in range(kk):
        j = nbr[i, a]
        if mark[j]:
            while u < nn and tie[u] < j:
                sel[q] = tie[u]
                q += 1
                u += 1
            sel[q] = j
            q += 1
            mark[j] = False
    while u < nn:
        sel[q] = tie[u]
        q += 1
        u += 1
    for a in range(kk):
        nbr[i, a] = sel[a]


# The fresh search's first square reaches a little beyond the k-th distance
# the density predicts, so that most agents need no second; each retry
# widens it only a little, so that the candidates stay few.
_FRESH_START = 1.15
_FRESH_GROW = 1.25


@numba.njit(cache=True, **_NO_NRT)
def _grid_fresh(  # type: ignore[no-untyped-def]
    i, xs, ys, kk, geo, ncx, ncy, start, gx, gy, gid, reach0, band_d2, band_id, buf, sel, tie, nbr,
):  # fmt: skip
    """Agent i's kk nearest with no last step to start from: the square
    searched grows from reach0 (a little beyond the density's estimate)
    until it holds kk agents within its half-width, which then include the
    kk nearest."""
    hi = reach0
    while True:
        nb = _window(i, xs[i], ys[i], hi, geo, ncx, ncy, start, gx, gy, gid, band_d2, band_id)
        if nb >= kk:
            break
        hi *= _FRESH_GROW
    _choose(i, kk, nb, band_d2, band_id, buf, sel, tie, nbr)


@numba.njit(cache=True, **_NO_NRT)
def _grid_neighbours(  # type: ignore[no-untyped-def]
    xs, ys, kk, geo, home, start, gx, gy, gid, known, stood, band_d2, band_id, buf, sel, tie, mark, nbr,
):  # fmt: skip
    """Step 4 by a uniform grid of cells (cell lists): the same sets as all pairs.

    known[i]: nbr[i] holds agent i's set of last step (false at a run's start);
    stood[i]: that set was the one of the step before too.
    """
    n = xs.shape[0]
    if kk == 0:
        return
    ncx, ncy = _grid_layout(xs, ys, geo)
    _build_grid(xs, ys, geo, ncx, ncy, home, start, gx, gy, gid)
    # a little beyond the k-th distance if the agents were spread evenly over their box
    reach0 = _FRESH_START * math.sqrt(kk / (math.pi * _PER_CELL * geo[2] * geo[3]))
    for i in range(n):
        if known[i]:
            stood[i] = _grid_update(i, xs, ys, kk, geo, ncx, ncy, start, gx, gy, gid, band_d2, band_id, buf,
                                    sel, tie, mark, nbr, stood[i])  # fmt: skip
        else:
            _grid_fresh(i, xs, ys, kk, geo, ncx, ncy, start, gx, gy, gid, reach0, band_d2, band_id, buf, sel,
                        tie, nbr)  # fmt: skip
            known[i] = True
            stood[i] = False


# Up to this many agents step 7 may compute every pair's term (its arrays
# grow as N^2).
PAIR_CHUNK = 256

# From k >= EVERY_PAIR_FROM (n - 1) on (and N <= PAIR_CHUNK), step 7 computes
# every pair's term once (_every_pair_terms) instead of each slot's: the
# N (N - 1) / 2 terms cost about as much as 0.58 N (N - 1) slots' terms,
# since a slot's sum then only reads its term (measured at N = 50 on plan
# FULL's runs; tests/parity/test_pair_terms.py checks both give the same bits).
EVERY_PAIR_FROM = 0.57


# Slots whose terms _pair_terms computes together (whole agents, at least
# one): few enough that the gather of the next chunk overlaps the divisions
# of this one, enough that each vector loop runs long.
SLOT_CHUNK = 40


@numba.njit(cache=True)
def slot_chunk(kk: int) -> int:
    """Agents whose slot terms _pair_terms computes together."""
    return max(1, -(-SLOT_CHUNK // kk))


@numba.njit(cache=True)
def every_pair(n: int, kk: int) -> bool:
    """Whether step 7 computes every pair's term once for N = n and kk slots an agent."""
    return n <= PAIR_CHUNK and kk >= EVERY_PAIR_FROM * (n - 1)


@numba.njit(cache=True, inline="always")
def _weigh(wx, wy, count, d):  # type: ignore[no-untyped-def]
    """(wx, wy)[:count], differences x_i - x_j, times w(r) in place, with
    exactly _pair_weight's operations.

    Contiguous arrays only, so the loop vectorises (an indexed load inside
    it keeps LLVM from vectorising). The power's loop runs over a fixed five
    bits (d + 1 <= 17), taking a product only where d + 1 has the bit, which
    is the product sequence of _power.
    """
    e = d + 1
    for s in range(np.uint64(count)):
        a = wx[s]
        b = wy[s]
        r = math.sqrt(a * a + b * b)
        base = 1.0 / (r if r > R_FLOOR else R_FLOOR)  # max(r, R_FLOOR)
        out = 1.0
        for bit in range(5):
            out = out * base if (e >> bit) & 1 else out
            base = base * base
        wx[s] = out * a
        wy[s] = out * b


# Indices are unsigned in the loops of step 7: numba then leaves out the
# wrap-around of negative indices, a few instructions per array access.


@numba.njit(cache=True)
def _pair_terms(nbr, xs, ys, kk, d, wx, wy, sx, sy, valid_t, best_t):  # type: ignore[no-untyped-def]
    """Step 7's sums: per neighbour slot q of agent i, w(r) (x_i - x_j),
    summed per agent in slot order (ascending id), slot_chunk(kk) agents at
    a time (wx, wy: at least kk slot_chunk(kk)), and step 5's
    newest stamp among i's neighbours into best_t[i], from the same reads.

    The differences are gathered first, so that _weigh reads and writes
    contiguous arrays; the chunks are small, so that the gather of one
    runs while the divisions of the last are still under way.
    """
    n = xs.shape[0]
    ukk = np.uint64(kk)
    chunk = slot_chunk(kk)
    for first in range(0, n, chunk):
        last = min(first + chunk, n)
        row = np.uint64(0)  # slot offsets by increment: LLVM compiles (i - first) * kk into slower loops
        for i in range(first, last):
            xi = xs[i]
            yi = ys[i]
            newest = NONE
            for q in range(ukk):
                j = np.uint64(nbr[i, q])
                wx[row + q] = xi - xs[j]
                wy[row + q] = yi - ys[j]
                newest = max(newest, valid_t[j])
            best_t[i] = newest
            row += ukk
        _weigh(wx, wy, (last - first) * kk, d)
        row = np.uint64(0)
        for i in range(first, last):
            ax = 0.0
            ay = 0.0
            for q in range(ukk):
                ax = ax + wx[row + q]
                ay = ay + wy[row + q]
            sx[i] = ax
            sy[i] = ay
            row += ukk


@numba.njit(cache=True)
def _pair_order(n, term):  # type: ignore[no-untyped-def]
    """The layout of _every_pair_terms, into term (n * n): term[i * n + j]
    is where agent i's term from j lies in its wx, wy (P = n (n - 1) / 2).

    The unordered pairs are listed by shift, (i, i + s mod n) for s = 1, 2,
    ..., n // 2 (for s = n / 2 only i < n / 2), so that each shift's
    differences are read from contiguous arrays; a pair listed as (i, j)
    holds x_i - x_j's term at p and its negation at P + p.
    """
    half = n * (n - 1) // 2
    p = 0
    for s in range(1, n // 2 + 1):
        for i in range(n if 2 * s < n else n // 2):
            j = (i + s) % n
            term[i * n + j] = p
            term[j * n + i] = half + p
            p += 1


@numba.njit(cache=True)
def _every_pair_terms(nbr, xs, ys, kk, d, term, wx, wy, sx, sy, valid_t, best_t):  # type: ignore[no-untyped-def]
    """_pair_terms from every pair's term, computed once (laid out by
    _pair_order in term; wx, wy: n (n - 1)), for when most pairs are
    some agent's neighbours.

    The term of j from i is exactly the negation of i's from j: the
    differences negate exactly and give the same r. The sums are as in
    _pair_terms, slot order; a term can differ only as -0.0 against 0.0,
    which leaves a sum from 0.0 the same.
    """
    n = xs.shape[0]
    half = n * (n - 1) // 2
    un = np.uint64(n)
    p = np.uint64(0)
    for s in range(1, n // 2 + 1):
        us = np.uint64(s)
        if 2 * s < n:
            for i in range(un - us):  # two runs over contiguous arrays: j = i + s, then i + s - n
                wx[p + i] = xs[i] - xs[i + us]
                wy[p + i] = ys[i] - ys[i + us]
            for i in range(un - us, un):
                wx[p + i] = xs[i] - xs[i + us - un]
                wy[p + i] = ys[i] - ys[i + us - un]
            p += un
        else:
            for i in range(us):
                wx[p + i] = xs[i] - xs[i + us]
                wy[p + i] = ys[i] - ys[i + us]
    _weigh(wx, wy, half, d)
    uhalf = np.uint64(half)
    for s in range(uhalf):
        wx[uhalf + s] = -wx[s]
        wy[uhalf + s] = -wy[s]
    row = np.uint64(0)
    for i in range(n):
        ax = 0.0
        ay = 0.0
        newest = NONE
        for q in range(kk):
            j = np.uint64(nbr[i, q])
            u = term[row + j]
            ax = ax + wx[u]
            ay = ay + wy[u]
            newest = max(newest, valid_t[j])
        sx[i] = ax
        sy[i] = ay
        best_t[i] = newest
        row += un


@numba.njit(cache=True)
def _nearest_newest(nbr, xs, ys, kk, valid_t, best_t, slot_j, best_j):  # type: ignore[no-untyped-def]
    """Step 5's rest: per agent i whose neighbours' newest valid stamp
    best_t[i] (from step 7's reads) is newer than its own, the nearest
    neighbour holding it (ties: the lower id) into best_j[i]; distances are
    computed only for the few slots that hold it."""
    n = xs.shape[0]
    ukk = np.uint64(kk)  # unsigned indices: no negative-index wrap-around code
    for i in range(n):
        newest = best_t[i]
        if newest > valid_t[i]:
            m = 0
            for q in range(ukk):
                j = nbr[i, q]
                slot_j[m] = j
                m += valid_t[np.uint64(j)] == newest
            near = np.inf
            for s in range(m):  # in ascending id, as the slots
                j = slot_j[s]
                a = xs[i] - xs[j]
                b = ys[i] - ys[j]
                dj = a * a + b * b
                if dj < near:
                    near = dj
                    best_j[i] = j


class AgentArrays(NamedTuple):
    """The agents' state (`Agents`' fields), updated in place by `_run`."""

    ids: np.ndarray  # (N,) int64
    x: np.ndarray  # (N, 2)
    v: np.ndarray  # (N, 2)
    a_r: np.ndarray  # (N,)
    p_self: np.ndarray  # (N, 2)
    t_self: np.ndarray  # (N,) int64
    p_att: np.ndarray  # (N, 2)
    t_att: np.ndarray  # (N,) int64
    tracking: np.ndarray  # (N,) bool


class TargetArrays(NamedTuple):
    """The targets' state (`Targets`' fields), updated in place by `_run`."""

    y: np.ndarray  # (J, 2)
    heading: np.ndarray  # (J, 2)
    waypoint: np.ndarray  # (J, 2)
    waypoint_age: np.ndarray  # (J,) int64
    contacts: np.ndarray  # (J,) int64
    dash: np.ndarray  # (J,) int64


class RunSpec(NamedTuple):
    """What a call of `_run` does: its steps, the packed parameters, the
    random streams' keys and the neighbour search."""

    t0: int  # the first step's t
    n_steps: int
    fp: np.ndarray  # float parameters, indexed by F_*
    ip: np.ndarray  # integer parameters, indexed by I_*
    key_r: np.uint64  # rng.stream_key of AGENT_R, WAYPOINT_X, WAYPOINT_Y
    key_wx: np.uint64
    key_wy: np.uint64
    grid: bool  # step 4 on the grid, else all pairs


class RunOutputs(NamedTuple):
    """What `_run` adds to (cov, engaged) or fills (the traces; length 0: none)."""

    cov: np.ndarray  # (J,) int64: sum of cov(m, t)
    engaged: np.ndarray  # (1,) int64: sum of S_i[t]
    trace_x: np.ndarray  # (T, N, 2)
    trace_y: np.ndarray  # (T, J, 2)
    trace_s: np.ndarray  # (T, N) bool
    trace_nbr: np.ndarray  # (T, N, kk) int64


@numba.njit(cache=True)
def _run(agents, targets, spec, out):  # type: ignore[no-untyped-def]
    ids, x, v, a_r, p_self, t_self, p_att, t_att, tracking = agents
    y, h, w, w_age, contacts, dash = targets
    t0, n_steps, fp, ip, key_r, key_wx, key_wy, grid = spec
    cov, engaged, trace_x, trace_y, trace_s, trace_nbr = out
    n = x.shape[0]
    k = ip[I_K]
    memory = ip[I_M]
    d = ip[I_D]
    rho2 = fp[F_RHO] * fp[F_RHO]
    margin = fp[F_RHO] / 2.0
    hi_wall = fp[F_L] - margin
    kk = min(k, n - 1)
    share_p = np.empty((n, 2))
    share_t = np.empty(n, dtype=np.int64)
    xs = np.empty(n)
    ys = np.empty(n)
    buf = np.empty(n)
    # step 4's result: slot q of agent i is nbr[i, q], ascending id in q (the
    # extra column is scratch for the all-pairs selection)
    nbr = np.zeros((n, kk + 1), dtype=np.int64)
    every = every_pair(n, kk)
    # step 7's terms: of every pair, or of the slots of one chunk of agents
    wx = np.empty(n * (n - 1) if every else kk * slot_chunk(kk))
    wy = np.empty(wx.shape[0])
    term = np.empty(n * n if every else 0, dtype=np.uint64)
    if every:
        _pair_order(n, term)
    valid_t = np.empty(n, dtype=np.int64)
    sx = np.empty(n)
    sy = np.empty(n)
    best_t = np.empty(n, dtype=np.int64)
    best_j = np.empty(n, dtype=np.int64)
    slot_j = np.empty(kk, dtype=np.int64)  # step 5's scratch: one agent's slots
    # all pairs: N x N (none with the grid)
    side = 0 if grid else n
    row = np.empty(side)  # one agent's squared distances
    member = np.zeros((side, side), dtype=np.int8)
    cached = np.zeros(n, dtype=np.bool_)  # agent i's set in nbr is from last step
    # candidates of a changed set, with their squared distances (both searches)
    sel = np.empty(n, dtype=np.int64)
    band_d2 = np.empty(n)
    band_id = np.empty(n, dtype=np.int64)
    tie = np.empty(n, dtype=np.int64)
    # the grid: O(N)
    cells = 4 * n + 5 if grid else 0
    geo = np.empty(5)
    start = np.empty(cells + 1, dtype=np.int64)
    home = np.empty(n if grid else 0, dtype=np.int64)
    gx = np.empty(n if grid else 0)
    gy = np.empty(n if grid else 0)
    gid = np.empty(n if grid else 0, dtype=np.int64)
    mark = np.zeros(n if grid else 0, dtype=np.bool_)
    stood = np.zeros(n if grid else 0, dtype=np.bool_)
    record = trace_x.shape[0] > 0
    record_nbr = trace_nbr.shape[0] > 0
    for step in range(n_steps):
        t = t0 + step
        # 1. targets
        _move_targets(x, y, h, w, w_age, contacts, dash, cov, t, fp, ip, key_wx, key_wy)
        # 2. engagement as left by step t-1
        for i in range(n):
            if tracking[i]:
                engaged[0] += 1
        # 3. own sightings; then the snapshot each agent offers
        for i in range(n):
            if not t <= t_self[i] + memory:
                t_self[i] = NONE
            best_m = -1
            best_md2 = 0.0
            for m in range(y.shape[0]):
                dx = y[m, 0] - x[i, 0]
                dy = y[m, 1] - x[i, 1]
                md2 = dx * dx + dy * dy
                if best_m < 0 or md2 < best_md2:
                    best_m = m
                    best_md2 = md2
            if best_m >= 0 and best_md2 <= rho2:
                p_self[i, 0] = y[best_m, 0]
                p_self[i, 1] = y[best_m, 1]
                t_self[i] = t
        for i in range(n):
            if ip[I_RELAY] == 1 and t <= t_att[i] + memory and t_att[i] > t_self[i]:
                share_p[i, 0] = p_att[i, 0]
                share_p[i, 1] = p_att[i, 1]
                share_t[i] = t_att[i]
            else:
                share_p[i, 0] = p_self[i, 0]
                share_p[i, 1] = p_self[i, 1]
                share_t[i] = t_self[i]
        # 4. neighbours (contiguous coordinate copies let the loops vectorise)
        for i in range(n):
            xs[i] = x[i, 0]
            ys[i] = x[i, 1]
        if grid:
            _grid_neighbours(xs, ys, kk, geo, home, start, gx, gy, gid, cached, stood,
                             band_d2, band_id, buf, sel, tie, mark, nbr)  # fmt: skip
        else:
            _all_pairs_neighbours(xs, ys, kk, row, member, cached,
                                  buf, band_d2, band_id, nbr)  # fmt: skip
        if record_nbr:
            for i in range(n):
                for q in range(kk):
                    trace_nbr[step, i, q] = nbr[i, q]
        # 5. the newest valid neighbour entry (ties: the nearest, then the
        # lower id); only an entry newer than the agent's own matters. The
        # newest stamps are read with step 7's differences.
        for j in range(n):
            sj = share_t[j]
            valid_t[j] = sj if t <= sj + memory else NONE
        # 7. the repulsion sums, over neighbours in ascending id order
        if every:
            _every_pair_terms(nbr, xs, ys, kk, d, term, wx, wy, sx, sy, valid_t, best_t)
        else:
            _pair_terms(nbr, xs, ys, kk, d, wx, wy, sx, sy, valid_t, best_t)
        _nearest_newest(nbr, xs, ys, kk, valid_t, best_t, slot_j, best_j)
        # 5-8. every agent decides from the snapshot
        for i in range(n):
            xi0 = xs[i]
            xi1 = ys[i]
            own_t = valid_t[i]
            if best_t[i] > own_t:
                pax = share_p[best_j[i], 0]
                pay = share_p[best_j[i], 1]
                stamp = best_t[i]
                t_self[i] = NONE
            else:
                pax = share_p[i, 0]
                pay = share_p[i, 1]
                stamp = own_t
            p_att[i, 0] = pax
            p_att[i, 1] = pay
            t_att[i] = stamp
            is_tracking = stamp != NONE
            tracking[i] = is_tracking
            # 6. social-only PSO attraction
            cr = fp[F_C] * uniform(key_r, ids[i], t)
            vx = fp[F_OMEGA] * v[i, 0]
            vy = fp[F_OMEGA] * v[i, 1]
            if is_tracking:
                vx = vx + cr * (pax - xi0)
                vy = vy + cr * (pay - xi1)
            # 7. adaptive repulsion (agents.next_repulsion_strength)
            ar = a_r[i]
            if is_tracking and ar > fp[F_ARMIN]:
                ar = ar - fp[F_DTRACK]
                if ip[I_BOUNDED] == 1:
                    ar = max(ar, fp[F_ARMIN])
            elif not is_tracking and ar < fp[F_ARMAX]:
                ar = ar + fp[F_DEXPLORE]
                if ip[I_BOUNDED] == 1:
                    ar = min(ar, fp[F_ARMAX])
            a_r[i] = ar
            strength = _power(ar * fp[F_ALPHA_K], d)
            rx = strength * sx[i]
            ry = strength * sy[i]
            # step 8
            vx = vx + rx
            vy = vy + ry
            s = math.sqrt(vx * vx + vy * vy)
            if ip[I_NORMALISE] == 1:
                scale = fp[F_VA] / s if s > 0.0 else 1.0
            else:
                scale = fp[F_VA] / s if s > fp[F_VA] else 1.0
            # the new velocity; positions move only once all have decided
            v[i, 0] = vx * scale
            v[i, 1] = vy * scale
        # 9. move and clamp
        for i in range(n):
            x[i, 0] = min(max(x[i, 0] + v[i, 0], margin), hi_wall)
            x[i, 1] = min(max(x[i, 1] + v[i, 1], margin), hi_wall)
        if record:
            for i in range(n):
                trace_x[step, i, 0] = x[i, 0]
                trace_x[step, i, 1] = x[i, 1]
                trace_s[step, i] = tracking[i]
            for m in range(y.shape[0]):
                trace_y[step, m, 0] = y[m, 0]
                trace_y[step, m, 1] = y[m, 1]


@dataclass(frozen=True)
class Trace:
    """Per-step record of a short run: state after each step."""

    x: np.ndarray  # (T, N, 2) agent positions
    tracking: np.ndarray  # (T, N) S_i
    y: np.ndarray  # (T, J, 2) target positions
    neighbours: np.ndarray | None  # (T, N, kk) step t's neighbours by ascending id, if asked for


@dataclass(frozen=True)
class EngineResult:
    world: World
    covered: int  # sum of cov(m, t)
    engaged: int  # sum of S_i[t]
    trace: Trace | None


NEIGHBOUR_SEARCHES = ("auto", "grid", "all_pairs")

# From this many agents on, "auto" searches the grid. tools/bench_sim.py
# measures both searches over N: the grid is level with all pairs at about
# 300 agents at the paper's density and a little ahead in the paper's arena,
# and far ahead beyond, so N alone decides.
GRID_FROM_N = 300


def uses_grid(n_agents: int, neighbour_search: str = "auto") -> bool:
    """Whether step 4 runs on the grid; both searches give the same neighbours."""
    if neighbour_search not in NEIGHBOUR_SEARCHES:
        raise ValueError(
            f"neighbour_search={neighbour_search!r} is not allowed: one of {', '.join(NEIGHBOUR_SEARCHES)}"
        )
    if neighbour_search == "auto":
        return n_agents >= GRID_FROM_N
    return neighbour_search == "grid"


# The kernels of the other Params.update modes, same arguments as `_run`:
# zswarm.sim.in_turn adds "sequential" (zswarm/sim/__init__.py imports it,
# so it is here whenever this module is).
KERNELS: dict[str, Any] = {}


def paper_only(params: Params) -> None:
    """The engine compiles the paper's strategy: any other is refused, never run as the paper's."""
    if params.strategy != "paper":
        raise ParamError(
            f"strategy={params.strategy!r}: the numba engine runs the paper's strategy only;"
            " zswarm.sim.runner.run_one runs any other in the reference driver"
        )


def run(
    world: World,
    params: Params,
    steps: int,
    record: bool = False,
    neighbours: bool = False,
    neighbour_search: str = "auto",
) -> EngineResult:
    """Advance `world` by `steps` steps; the caller's arrays are not touched.

    record: keep a Trace; neighbours (with record): also each step's
    neighbour lists, to check step 4 against the reference (not with
    update = sequential, where each agent chooses at its own turn: -1).
    neighbour_search: "grid" (cell lists), "all_pairs" (all N^2 distances)
    or "auto" (by N); the results are the same bits, only the speed differs.
    """
    paper_only(params)
    grid = uses_grid(world.agents.x.shape[0], neighbour_search)
    a = world.agents.copy()
    tg = world.targets.copy()
    fp, ip = pack(params)
    n, J = a.x.shape[0], tg.y.shape[0]
    rec = steps if record else 0
    trace_x = np.zeros((rec, n, 2))
    trace_y = np.zeros((rec, J, 2))
    trace_s = np.zeros((rec, n), dtype=np.bool_)
    trace_nbr = np.full((rec if neighbours else 0, n, min(params.k, n - 1)), -1, dtype=np.int64)
    cov = np.zeros(J, dtype=np.int64)
    engaged = np.zeros(1, dtype=np.int64)
    kernel = _run if params.update == "sync" else KERNELS[params.update]
    kernel(
        AgentArrays(a.ids, a.x, a.v, a.a_r, a.p_self, a.t_self, a.p_att, a.t_att, a.tracking),
        TargetArrays(tg.y, tg.heading, tg.waypoint, tg.waypoint_age, tg.contacts, tg.dash),
        RunSpec(
            world.t, steps, fp, ip,
            np.uint64(rng.stream_key(params.seed, rng.AGENT_R)),
            np.uint64(rng.stream_key(params.seed, rng.WAYPOINT_X)),
            np.uint64(rng.stream_key(params.seed, rng.WAYPOINT_Y)),
            grid,
        ),
        RunOutputs(cov, engaged, trace_x, trace_y, trace_s, trace_nbr),
    )  # fmt: skip
    nbr = trace_nbr if neighbours else None
    trace = Trace(x=trace_x, tracking=trace_s, y=trace_y, neighbours=nbr) if record else None
    return EngineResult(
        world=World(t=world.t + steps, agents=a, targets=tg),
        covered=int(cov.sum()),
        engaged=int(engaged[0]),
        trace=trace,
    )


def run_members(
    world: World,
    params: Params,
    steps: int,
    members: Membership,
    record: bool = False,
    neighbour_search: str = "auto",
) -> EngineResult:
    """`run` with agents absent and returning as `members` says (the rules of
    `zswarm.core.step.step_members`).

    The fault-free `run` is left as it is, so it pays nothing for faults:
    between two changes of membership the agents present are run as a
    swarm of their own (their ids keep their random streams and
    tie-breaks), and the absent rows wait unchanged. A trace holds every
    row, absent ones where they wait.
    """
    paper_only(params)
    n = world.agents.x.shape[0]
    a, tg = world.agents.copy(), world.targets.copy()
    t, end = world.t, world.t + steps
    covered = engaged = 0
    traces: list[Trace] = []
    for stop in [*members.changes(t, end), end]:
        alive = members.alive(t)
        if t > 0:
            a = rejoined(a, alive & ~members.alive(t - 1), params)
        rows = np.flatnonzero(alive)
        if len(rows) == 0:  # nobody in the arena: only the targets move
            res = _targets_alone(World(t, a.take(rows), tg), params, stop - t, record)
        else:
            res = run(World(t, a.take(rows), tg), params, stop - t, record=record,
                      neighbour_search=neighbour_search)  # fmt: skip
        for name in a.__dataclass_fields__:
            getattr(a, name)[rows] = getattr(res.world.agents, name)
        tg = res.world.targets
        covered, engaged = covered + res.covered, engaged + res.engaged
        if record:
            assert res.trace is not None
            x = np.repeat(a.x[None], stop - t, axis=0)
            s = np.repeat(a.tracking[None], stop - t, axis=0)
            x[:, rows], s[:, rows] = res.trace.x, res.trace.tracking
            traces.append(Trace(x=x, tracking=s, y=res.trace.y, neighbours=None))
        t = stop
    trace = None
    if record:
        trace = Trace(
            x=np.concatenate([tr.x for tr in traces]) if traces else np.zeros((0, n, 2)),
            tracking=np.concatenate([tr.tracking for tr in traces]) if traces else np.zeros((0, n), bool),
            y=np.concatenate([tr.y for tr in traces]) if traces else np.zeros((0, tg.y.shape[0], 2)),
            neighbours=None,
        )
    return EngineResult(
        world=World(t=end, agents=a, targets=tg), covered=covered, engaged=engaged, trace=trace
    )


def _targets_alone(world: World, params: Params, steps: int, record: bool) -> EngineResult:
    """Steps with no agent in the arena, by the reference's target step (rare: not worth compiling)."""
    from zswarm.core.step import step as reference_step

    ys = []
    for _ in range(steps):
        world, _facts = reference_step(world, params)
        ys.append(world.targets.y.copy())
    trace = None
    if record:
        y = np.stack(ys) if ys else np.zeros((0, world.targets.y.shape[0], 2))
        trace = Trace(x=np.zeros((steps, 0, 2)), tracking=np.zeros((steps, 0), bool), y=y, neighbours=None)
    return EngineResult(world=world, covered=0, engaged=0, trace=trace)
