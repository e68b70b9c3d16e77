"""Step 7's two layouts of the repulsion terms give the same bits."""

from __future__ import annotations

import numpy as np
import pytest

from zswarm.core.agents import R_FLOOR
from zswarm.core.state import initial_world
from zswarm.core.step import step
from zswarm.params import Params
from zswarm.sim import engine


def layout(g: np.random.Generator, n: int) -> np.ndarray:
    """Agents spread, clustered closer than the repulsion floor, on shared
    coordinates and on top of each other (differences of zero)."""
    x = g.uniform(0.0, 5.0, (n, 2))
    kind = g.integers(0, 4)
    if kind == 1:
        x = 2.5 + g.normal(0.0, R_FLOOR, (n, 2))
    elif kind == 2:
        x = np.round(x)
    elif kind == 3:
        x[: n // 2] = x[0]
    return x


def both_sums(x: np.ndarray, kk: int, d: int, g: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = x.shape[0]
    nbr = np.zeros((n, kk + 1), dtype=np.int64)
    for i in range(n):
        others = np.delete(np.arange(n), i)
        nbr[i, :kk] = np.sort(g.choice(others, kk, replace=False))
    xs, ys = np.ascontiguousarray(x[:, 0]), np.ascontiguousarray(x[:, 1])
    slots = np.empty(kk * min(n, engine.PAIR_CHUNK))
    per_slot = np.empty((2, n))
    valid_t = np.full(n, engine.NONE, dtype=np.int64)  # step 5's inputs and outputs, not checked here
    best_t = np.empty(n, dtype=np.int64)
    engine._pair_terms(nbr, xs, ys, kk, d, slots, slots.copy(), per_slot[0], per_slot[1], valid_t, best_t)
    term = np.empty(n * n, dtype=np.uint64)
    engine._pair_order(n, term)
    pairs = np.empty(n * (n - 1))
    every = np.empty((2, n))
    engine._every_pair_terms(
        nbr, xs, ys, kk, d, term, pairs, pairs.copy(), every[0], every[1], valid_t, best_t
    )
    return per_slot, every


def test_every_pair_terms_equal_the_slot_terms_bit_for_bit() -> None:
    g = np.random.Generator(np.random.PCG64(16))
    for trial in range(300):
        n = int(g.integers(2, 60))
        kk = int(g.integers(1, n))
        d = int(g.integers(0, 17))
        per_slot, every = both_sums(layout(g, n), kk, d, g)
        assert per_slot.tobytes() == every.tobytes(), (trial, n, kk, d)


@pytest.mark.parametrize("n", [2, 3, 4, 7, 50, 51])
def test_pair_order_lists_every_ordered_pair_once_and_its_reverse_as_its_negation(n: int) -> None:
    term = np.empty(n * n, dtype=np.uint64)
    engine._pair_order(n, term)
    half = n * (n - 1) // 2
    off = ~np.eye(n, dtype=bool).ravel()
    assert sorted(term[off].tolist()) == list(range(2 * half))
    t = term.reshape(n, n).astype(np.int64)
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    assert (np.abs(t[i, j] - t[j, i]) == half).all()


def test_every_pair_is_taken_for_dense_sets_only() -> None:
    assert engine.every_pair(50, 49) and engine.every_pair(50, 28)
    assert not engine.every_pair(50, 20) and not engine.every_pair(50, 1)
    assert not engine.every_pair(engine.PAIR_CHUNK + 1, engine.PAIR_CHUNK)


@pytest.mark.parametrize("k", [17, 24, 29])
def test_engine_with_every_pair_terms_equals_the_reference(k: int) -> None:
    """Sets that change (k < N - 1) and all-to-all, every step against the numpy step."""
    params = Params(n_agents=30, k=k, arena=10.0, steps=200, seed=k, policy="nonevasive")
    assert engine.every_pair(params.n_agents, k)
    world = initial_world(params)
    fast = engine.run(world, params, params.steps, record=True)
    assert fast.trace is not None
    for t in range(params.steps):
        world, _facts = step(world, params)
        assert world.agents.x.tobytes() == fast.trace.x[t].tobytes(), f"agents differ at step {t}"
    assert world.agents.v.tobytes() == fast.world.agents.v.tobytes()
