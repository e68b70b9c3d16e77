"""The fast engine's step with the agents updated one after another (`update = sequential`).

This module owns the compiled twin of `zswarm.core.phases.in_turn`: phases
1 to 3 as in `zswarm.sim.engine`, then, in ascending id, each agent chooses
its k nearest among the agents where they stand (those before it already
moved), decides from the snapshot of offers after phase 3, and moves
before the next one decides. It repeats the reference's expressions
operation for operation, so tests/parity/test_engine.py holds it to the
same bits. docs/strategy.md ("One step") says when the option applies.
One agent's neighbours are found without a sort: the k-th smallest squared
distance by quickselect, then the agents at or below it in ascending id
(the reference's stable order); the newest offer and the repulsion sum are
read in the same pass.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from zswarm.core.state import NONE
from zswarm.sim.engine import (
    F_ALPHA_K,
    F_ARMAX,
    F_ARMIN,
    F_C,
    F_DEXPLORE,
    F_DTRACK,
    F_L,
    F_OMEGA,
    F_RHO,
    F_VA,
    I_BOUNDED,
    I_D,
    I_K,
    I_M,
    I_NORMALISE,
    I_RELAY,
    KERNELS,
    _kth_smallest,
    _move_targets,
    _pair_weight,
    _power,
    uniform,
)


@numba.njit(cache=True)
def run_in_turn(agents, targets, spec, out):  # type: ignore[no-untyped-def]
    """`engine._run` for `update = sequential` (same arguments; no neighbour trace)."""
    ids, x, v, a_r, p_self, t_self, p_att, t_att, tracking = agents
    y, h, w, w_age, contacts, dash = targets
    t0, n_steps, fp, ip, key_r, key_wx, key_wy, _grid = spec
    cov, engaged, trace_x, trace_y, trace_s, _trace_nbr = out
    n = x.shape[0]
    memory = ip[I_M]
    d = ip[I_D]
    rho2 = fp[F_RHO] * fp[F_RHO]
    margin = fp[F_RHO] / 2.0
    hi_wall = fp[F_L] - margin
    kk = min(ip[I_K], n - 1)
    share_p = np.empty((n, 2))
    share_t = np.empty(n, dtype=np.int64)
    d2 = np.empty(n)
    buf = np.empty(n)
    order = np.argsort(ids, kind="mergesort")
    record = trace_x.shape[0] > 0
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
        # 4-9, one agent after another
        for oi in range(n):
            i = order[oi]
            xi0 = x[i, 0]
            xi1 = x[i, 1]
            # 4. the kk nearest where the others stand now
            thr = 0.0
            need = 0
            if kk > 0:
                for j in range(n):
                    if j == i:
                        d2[j] = np.inf
                    else:
                        dx = x[j, 0] - xi0
                        dy = x[j, 1] - xi1
                        d2[j] = dx * dx + dy * dy
                    buf[j] = d2[j]
                thr = _kth_smallest(buf, n, kk - 1)
                need = kk
                for j in range(n):
                    if d2[j] < thr:
                        need -= 1
            # 5. the newest valid offer among them (ties: the nearest, then the lower
            # id), and 7's repulsion sum in ascending id, in one pass
            best_t = NONE
            best_j = -1
            best_d = 0.0
            sx = 0.0
            sy = 0.0
            taken = 0
            for j in range(n):
                if kk == 0 or j == i:
                    continue
                if d2[j] < thr:
                    pass
                elif d2[j] == thr and taken < need:
                    taken += 1
                else:
                    continue
                sj = share_t[j]
                vt = sj if t <= sj + memory else NONE
                if vt > best_t or (vt == best_t and vt != NONE and d2[j] < best_d):
                    best_t = vt
                    best_j = j
                    best_d = d2[j]
                ex = xi0 - x[j, 0]
                ey = xi1 - x[j, 1]
                wgt = _pair_weight(math.sqrt(ex * ex + ey * ey), d)
                sx = sx + wgt * ex
                sy = sy + wgt * ey
            own_t = share_t[i] if t <= share_t[i] + memory else NONE
            if best_t > own_t:
                pax = share_p[best_j, 0]
                pay = share_p[best_j, 1]
                stamp = best_t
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
            # 7. adaptive repulsion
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
            vx = vx + strength * sx
            vy = vy + strength * sy
            # 8.
            s = math.sqrt(vx * vx + vy * vy)
            if ip[I_NORMALISE] == 1:
                scale = fp[F_VA] / s if s > 0.0 else 1.0
            else:
                scale = fp[F_VA] / s if s > fp[F_VA] else 1.0
            v[i, 0] = vx * scale
            v[i, 1] = vy * scale
            # 9. this agent moves before the next one decides
            x[i, 0] = min(max(xi0 + v[i, 0], margin), hi_wall)
            x[i, 1] = min(max(xi1 + v[i, 1], margin), hi_wall)
        if record:
            for i in range(n):
                trace_x[step, i, 0] = x[i, 0]
                trace_x[step, i, 1] = x[i, 1]
                trace_s[step, i] = tracking[i]
            for m in range(y.shape[0]):
                trace_y[step, m, 0] = y[m, 0]
                trace_y[step, m, 1] = y[m, 1]


KERNELS["sequential"] = run_in_turn
