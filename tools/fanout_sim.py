#!/usr/bin/env python
"""Message fan-out of the distributed runtime, simulated on the simulator's trajectories; not a test.

For each swarm size and arena, the batch simulator (`zswarm.sim.engine`)
records every agent's position at every tick, and this tool counts, tick by
tick, what each agent would receive under three ways of sharing states
(docs/scaling.md explains them):

* direct: every agent subscribes to every State: N - 1 messages each;
* hub: one Bundle of N rows each (and N States into the hub);
* spatial keys: an agent subscribes to the cells of side s within ring R of
  its own cell, R chosen after each tick so that its k nearest of the next
  tick must lie inside (R s + e >= d_k + 3 v_a, e the distance to its own
  cell's edge); it checks that they did (d_k < the distance from its new
  pose to the edge of the square it read) and fetches a wider square when
  the check fails.

It also counts how often the true k nearest lay outside the square read,
and how often that went unnoticed (it must be never), the cells subscribed
and unsubscribed per tick, and how often an agent's own cell (its
publication key) changed.

    python tools/fanout_sim.py            # N = 200, 1,000, 10,000, grown and fixed arena (a few minutes)
    python tools/fanout_sim.py --quick    # fewer ticks
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import benchlog
import numpy as np
from numpy.typing import NDArray

from zswarm import wire
from zswarm.core.state import initial_world
from zswarm.params import Params
from zswarm.sim import engine

PAPER_N, PAPER_L = 50, 25.0  # the paper's density
K = 20

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def knn_distances(x: F64, k: int) -> tuple[F64, I64]:
    """Each agent's k-th nearest distance and its k nearest (exact, a k-d tree)."""
    try:
        from scipy.spatial import cKDTree
    except ImportError:
        raise SystemExit("tools/fanout_sim.py needs scipy (pip install -e '.[dev]')") from None
    d, idx = cKDTree(x).query(x, k=k + 1)  # the first is the agent itself
    return d[:, k], idx[:, 1:]


def square_count(prefix: I64, lo: I64, hi: I64) -> I64:
    """Agents in the cells [lo, hi) (per axis, clipped), from a 2-D prefix sum."""
    n = prefix.shape[0] - 1
    a0, b0 = np.clip(lo[:, 0], 0, n), np.clip(lo[:, 1], 0, n)
    a1, b1 = np.clip(hi[:, 0], 0, n), np.clip(hi[:, 1], 0, n)
    return prefix[a1, b1] - prefix[a0, b1] - prefix[a1, b0] + prefix[a0, b0]


def cell_prefix(cells: I64, n: int) -> I64:
    grid = np.zeros((n, n), dtype=np.int64)
    np.add.at(grid, (cells[:, 0], cells[:, 1]), 1)
    prefix = np.zeros((n + 1, n + 1), dtype=np.int64)
    prefix[1:, 1:] = grid.cumsum(0).cumsum(1)
    return prefix


def overlap(lo_a: I64, hi_a: I64, lo_b: I64, hi_b: I64, n: int) -> I64:
    """Cells (inside the grid) shared by two squares of cells, per agent."""
    lo = np.clip(np.maximum(lo_a, lo_b), 0, n)
    hi = np.clip(np.minimum(hi_a, hi_b), 0, n)
    side = np.maximum(hi - lo, 0)
    return side[:, 0] * side[:, 1]


def cells_in(lo: I64, hi: I64, n: int) -> I64:
    return overlap(lo, hi, lo, hi, n)


@dataclass
class Fanout:
    """One configuration's counts, per agent and tick unless said otherwise."""

    n: int
    arena: float
    density: float
    cell: float  # cell side s
    r_k: float  # mean k-th nearest distance
    ring: float  # mean ring radius R (cells)
    direct_msgs: float
    hub_msgs: float
    spatial_msgs: float  # mean States read
    spatial_p99: float
    spatial_max: float
    direct_bytes: float
    hub_bytes: float
    spatial_bytes: float
    obs_roster_bytes: float  # today's Obs roster (N ids), which spatial keys replace by a count
    fetch_pct: float  # agent-ticks whose check failed: a wider square fetched
    outside_pct: float  # agent-ticks with a true k-nearest outside the square read
    unnoticed: int  # of those, how many the check passed (must be 0)
    subs_changed: float  # cell subscriptions declared plus undeclared
    subs_held: float  # cells subscribed
    cell_moves: float  # agents whose publication cell changed


def fanout(trace: F64, params: Params, cell: float, state_bytes: int, bundle_bytes: int,
           obs_bytes: int) -> Fanout:  # fmt: skip
    """Counts of the three schemes over a trajectory (T, N, 2); tick 0 only sets the subscriptions."""
    T, N, _ = trace.shape
    k, va, L = params.k, params.v_agent, params.arena
    ncell = max(1, math.ceil(L / cell))

    def cells_of(x: F64) -> I64:
        return np.clip(np.floor(x / cell).astype(np.int64), 0, ncell - 1)

    def ring_for(x: F64, c: I64, dk: F64) -> I64:
        # The smallest R with R s + e >= d_k + 3 v_a, e the distance to the own cell's nearest edge.
        e = np.minimum(x - c * cell, (c + 1) * cell - x).min(axis=1)
        return np.maximum(1, np.ceil((dk + 3 * va - e) / cell)).astype(np.int64)

    x = trace[0]
    dk, _ = knn_distances(x, k)
    centre, ring = cells_of(x), ring_for(x, cells_of(x), dk)
    reads: list[I64] = []
    rk, rings, fetched, outside, unnoticed, changed, held, moved = [], [], 0, 0, 0, [], [], []
    for t in range(1, T):
        x = trace[t]
        dk, nbr = knn_distances(x, k)
        c = cells_of(x)
        lo, hi = centre - ring[:, None], centre + ring[:, None] + 1
        prefix = cell_prefix(c, ncell)
        inside_self = np.all((c >= lo) & (c < hi), axis=1)
        read = square_count(prefix, lo, hi) - inside_self
        # Distance from the agent to the edge of the square read; a side on the
        # arena's edge bounds nothing (no agent lies beyond it).
        low_side = np.where(lo <= 0, np.inf, x - lo * cell)
        high_side = np.where(hi >= ncell, np.inf, hi * cell - x)
        covered = np.minimum(low_side, high_side).min(axis=1)
        ok = dk < covered
        nc = c[nbr]  # (N, k, 2): the cells of each agent's true k nearest
        all_in = np.all((nc >= lo[:, None, :]) & (nc < hi[:, None, :]), axis=(1, 2))
        fetched += int((~ok).sum())
        outside += int((~all_in).sum())
        unnoticed += int((~all_in & ok).sum())
        # A failed check fetches the square that passes it, once.
        wide = ring_for(x, c, dk) + 1
        wlo, whi = c - wide[:, None], c + wide[:, None] + 1
        extra = np.where(ok, 0, square_count(prefix, wlo, whi) - 1 - read)
        reads.append(read + np.maximum(extra, 0))
        # The subscription for the next tick: own cell, ring kept while it is enough and not two too wide.
        need = ring_for(x, c, dk)
        new_ring = np.where((ring >= need) & (ring <= need + 1), ring, need)
        nlo, nhi = c - new_ring[:, None], c + new_ring[:, None] + 1
        both = overlap(lo, hi, nlo, nhi, ncell)
        changed.append(cells_in(lo, hi, ncell) + cells_in(nlo, nhi, ncell) - 2 * both)
        held.append(cells_in(nlo, nhi, ncell))
        moved.append(np.any(c != centre, axis=1))
        rk.append(dk)
        rings.append(new_ring)
        centre, ring = c, new_ring
    msgs = np.concatenate(reads).astype(np.float64)
    cells = T - 1
    return Fanout(
        n=N, arena=L, density=N / L**2, cell=cell, r_k=float(np.mean(rk)), ring=float(np.mean(rings)),
        direct_msgs=N - 1, hub_msgs=1, spatial_msgs=float(msgs.mean()),
        spatial_p99=float(np.percentile(msgs, 99)), spatial_max=float(msgs.max()),
        direct_bytes=(N - 1) * state_bytes, hub_bytes=bundle_bytes,
        spatial_bytes=float(msgs.mean()) * state_bytes,
        obs_roster_bytes=obs_bytes, fetch_pct=100.0 * fetched / (N * cells),
        outside_pct=100.0 * outside / (N * cells), unnoticed=unnoticed,
        subs_changed=float(np.mean(changed)), subs_held=float(np.mean(held)),
        cell_moves=float(np.mean(moved)),
    )  # fmt: skip


def message_sizes(n: int) -> tuple[int, int, int]:
    """Payload bytes of one State, of a Bundle of n rows, and of an Obs's roster of n ids (msgpack)."""
    none3 = (0.0, 0.0, wire.NONE_STAMP)
    st = wire.State(1234, n - 1, (12.345678, 3.456789), 2.0, False, none3, (5.6, 7.8, 1201))
    bundle = wire.Bundle.of(1234, [wire.State(1234, i, st.x, 2.0, False, none3, st.offer) for i in range(n)])
    with_roster = wire.Obs(1234, 0, st.x, (), tuple(range(n)), False, True, 0.5).encode()
    without = wire.Obs(1234, 0, st.x, (), (), False, True, 0.5).encode()
    return len(st.encode()), len(bundle.encode()), len(with_roster) - len(without)


def trajectory(n: int, arena: float, steps: int, seed: int) -> tuple[F64, Params]:
    params = Params(n_agents=n, k=K, arena=arena, steps=steps, seed=seed)
    result = engine.run(initial_world(params), params, steps, record=True)
    assert result.trace is not None
    return result.trace.x, params


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer ticks")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-save", action="store_true", help="do not write results/bench/fanout.md and .json")
    args = ap.parse_args()
    sizes = ((200, 300), (1000, 200), (10_000, 30))
    scale = 0.3 if args.quick else 1.0
    rows: list[Fanout] = []
    for n, steps in sizes:
        steps = max(10, int(steps * scale))
        for label, arena in (("grown", PAPER_L * math.sqrt(n / PAPER_N)), ("fixed", PAPER_L)):
            began = time.monotonic()
            trace, params = trajectory(n, arena, steps, args.seed)
            sizes_b = message_sizes(n)
            # Cell sides in units of the expected k-th nearest distance at this density.
            expected_rk = math.sqrt(K / (math.pi * n / arena**2))
            for frac in (1.0, 0.5, 0.25):
                rows.append(fanout(trace, params, frac * expected_rk, *sizes_b))
            took = time.monotonic() - began
            print(
                f"N = {n}, {label} arena L = {arena:.1f}: {steps} ticks in {took:.0f} s",
                file=sys.stderr,
                flush=True,
            )
    head: list[object] = [
            "N", "L", "agents/unit^2", "mean d_k", "cell s", "mean R", "direct msgs", "hub msgs",
            "spatial msgs (p99, max)", "direct B", "hub B", "spatial B", "Obs roster B", "fetch %",
            "k-NN outside %", "unnoticed", "cells (re)subscribed", "cells held", "cell moves %"]  # fmt: skip
    table: list[list[object]] = [head]
    for r in rows:
        table.append([
            r.n, f"{r.arena:.1f}", f"{r.density:.3g}", f"{r.r_k:.2f}", f"{r.cell:.2f}", f"{r.ring:.2f}",
            r.direct_msgs, r.hub_msgs, f"{r.spatial_msgs:.1f} ({r.spatial_p99:.0f}, {r.spatial_max:.0f})",
            f"{r.direct_bytes:.0f}", f"{r.hub_bytes:.0f}", f"{r.spatial_bytes:.0f}",
            f"{r.obs_roster_bytes:.0f}",
            f"{r.fetch_pct:.3f}", f"{r.outside_pct:.3f}", r.unnoticed, f"{r.subs_changed:.2f}",
            f"{r.subs_held:.1f}", f"{100 * r.cell_moves:.2f}",
        ])  # fmt: skip
    print(benchlog.markdown_table(table))
    if not args.no_save:
        data: dict[str, Any] = {"k": K, "seed": args.seed, "rows": [asdict(r) for r in rows]}
        md, _ = benchlog.write_results(
            "fanout", table, data, title="Message fan-out per agent and tick: direct, hub, spatial keys",
            notes=NOTES,
        )  # fmt: skip
        print(f"\nwritten: {md}")
    return 0


NOTES = """Per agent and tick, over the batch simulator's trajectories (k = 20, seed 1; tick 0 only sets
the subscriptions). *direct*: N - 1 States; *hub*: one Bundle of N rows; *spatial*: the States of the
cells read (docs/scaling.md), with the p99 and the maximum over agent-ticks, fetches included. Bytes are
msgpack payloads (a State, a Bundle of N rows), without Zenoh's framing. *Obs roster B*: what each Obs
spends today on its roster of N ids, which spatial keys replace by one count. *fetch %*: agent-ticks
whose check failed (a wider square fetched); *k-NN outside %*: agent-ticks whose true k nearest were not
all in the square read; *unnoticed*: those the check passed (a wrong decision: must be 0). *cells
(re)subscribed*: cell subscriptions declared plus undeclared; *cell moves %*: agents whose own cell, so
their publication key, changed. Cell side s = 1, 1/2, 1/4 of the expected k-th nearest distance
sqrt(k / (pi density)). *grown*: the arena grown to keep the paper's density (N = 50 in L = 25);
*fixed*: L = 25."""


if __name__ == "__main__":
    sys.exit(main())
