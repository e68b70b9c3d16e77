"""The paper's strategy through the plug-in interface and the reference driver
(`zswarm.core.drive`, one `strategy.decide` per agent per step) against the
numba engine, bit for bit: the interface is the paper's rule, not a copy of it."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import assert_eventful, parity_cases, parity_id

from zswarm.core.membership import Membership
from zswarm.core.state import initial_world
from zswarm.params import ParamError, Params
from zswarm.sim import engine, reference

# The driver decides every agent over one snapshot: update = sync only. The
# 150 agents run 200 steps, 500 in the slow set (helpers.parity_cases).
SYNC_CASES = [
    c for c in parity_cases(500, in_turn=500, large=200) if c.values[0].get("update", "sync") == "sync"
]


def test_the_driver_refuses_agents_updated_one_after_another() -> None:
    with pytest.raises(ParamError, match="update='sequential' is not allowed in the driver of a strategy"):
        reference.run(Params(update="sequential", steps=5))


@pytest.mark.parametrize(("options", "steps"), SYNC_CASES)
def test_the_paper_through_the_driver_is_the_engine(options: dict[str, object], steps: int) -> None:
    params = Params(steps=steps, seed=3, **options)  # type: ignore[arg-type]
    fast = engine.run(initial_world(params), params, params.steps, record=True)
    ref = reference.run(params, record=True)
    assert fast.trace is not None and ref.trace is not None
    assert ref.trace.x.tobytes() == fast.trace.x.tobytes()
    assert ref.trace.y.tobytes() == fast.trace.y.tobytes()
    assert np.array_equal(ref.trace.tracking, fast.trace.tracking)
    assert (ref.covered, ref.engaged) == (fast.covered, fast.engaged)
    assert fast.engaged > 0  # somebody saw a target
    if steps < 500:  # cut short (helpers.parity_cases): it still holds what the longer run adds
        assert_eventful(fast.trace.tracking, parity_id(options))


def test_the_paper_through_the_driver_is_the_engine_with_agents_absent() -> None:
    params = Params(n_agents=12, k=4, arena=6.0, rho=0.8, memory=30, steps=300, seed=7)
    members = Membership.of(12, [(0, 0, 40), (3, 50, 120), (3, 200, None), (11, 10, 11)])
    fast = engine.run_members(initial_world(params), params, params.steps, members, record=True)
    ref = reference.run(params, members=members, record=True)
    assert fast.trace is not None and ref.trace is not None
    assert ref.trace.x.tobytes() == fast.trace.x.tobytes()
    assert np.array_equal(ref.trace.tracking, fast.trace.tracking)
    assert (ref.covered, ref.engaged) == (fast.covered, fast.engaged) and fast.engaged > 0
