"""The engine at the paper's size (N = 50, L = 25) against the numpy step,
over the k that take each of its paths: k = 1 (the nearest alone), few
slots with many changing sets, the slot terms in chunks, every pair's term,
and all-to-all; both target policies, with memory relayed (step 5's newest
stamp read in step 7's pass)."""

from __future__ import annotations

from typing import Literal

import numpy as np
import pytest
from helpers import assert_same_agents, assert_same_targets

from zswarm.core.state import initial_world
from zswarm.core.step import step
from zswarm.params import Params
from zswarm.sim import engine


@pytest.mark.parametrize("k", [1, 2, 7, 20, 28, 49])
@pytest.mark.parametrize("policy", ["evasive", "nonevasive"])
def test_engine_equals_the_reference_at_n50(k: int, policy: Literal["evasive", "nonevasive"]) -> None:
    params = Params(k=k, policy=policy, v_agent=0.1, steps=150, seed=k + 50 * (policy == "evasive"))
    world = initial_world(params)
    fast = engine.run(world, params, params.steps, record=True, neighbours=True)
    assert fast.trace is not None and fast.trace.neighbours is not None
    for t in range(params.steps):
        assert np.array_equal(fast.trace.neighbours[t], stable_neighbours(world.agents.x, k)), t
        world, _facts = step(world, params)
        assert world.agents.x.tobytes() == fast.trace.x[t].tobytes(), f"agents differ at step {t}"
        assert np.array_equal(world.agents.tracking, fast.trace.tracking[t]), t
    assert_same_agents(fast.world.agents, world.agents, "engine, last step")
    assert_same_targets(fast.world.targets, world.targets, "engine, last step")
    assert fast.engaged > 0  # somebody saw a target: steps 5 and 6 were exercised


def stable_neighbours(x: np.ndarray, k: int) -> np.ndarray:
    """Step 4 by a stable argsort (ties: the lower id), in ascending id."""
    d2 = ((x[None, :, :] - x[:, None, :]) ** 2).sum(axis=2)
    np.fill_diagonal(d2, np.inf)
    return np.sort(np.argsort(d2, axis=1, kind="stable")[:, :k], axis=1)
