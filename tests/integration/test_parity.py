"""Parity: world + N agent processes in lockstep reproduce the simulator."""

from __future__ import annotations

import numpy as np
import pytest

from zswarm.core.state import initial_world
from zswarm.params import Params
from zswarm.sim import engine

from .conftest import Swarm

pytestmark = pytest.mark.integration

# A small arena, so that in 300 ticks targets are found, sightings are shared
# and tracking states change: every branch of the step takes part.
PARITY = {"n_agents": 10, "k": 5, "memory": 20, "arena": 8.0, "policy": "evasive", "steps": 300, "seed": 5}


@pytest.mark.parametrize("hub", [False, True], ids=["direct", "hub"])
def test_lockstep_processes_reproduce_the_simulator(make_swarm, hub: bool) -> None:  # type: ignore[no-untyped-def]
    params = Params.from_dict(PARITY)
    ref = engine.run(initial_world(params), params, params.steps, record=True)
    assert ref.trace is not None
    assert ref.covered > 0 and ref.engaged > 0, "parameters too quiet to test parity"

    sw: Swarm = make_swarm(PARITY)
    sw.start(monitor_args=["--positions"], hub=hub)
    summary = sw.wait_end(timeout=90)

    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(params.steps))
    for r in tk:
        assert r["ids"] == list(range(params.n_agents)), f"an agent missed tick {r['t']}"
        assert r["late"] == []
        # The record holds x[t] after step t, as the engine's trace does.
        err = np.abs(np.array(r["x"]) - ref.trace.x[r["t"]]).max()
        assert err <= 1e-9, f"tick {r['t']}: positions differ by {err}"
    assert summary["covered"] == ref.covered
    assert summary["engaged"] == ref.engaged
    assert summary["xi"] == ref.covered / (params.steps * params.n_targets)
    assert summary["theta"] == ref.engaged / (params.steps * params.n_agents)
    end = sw.records()[-1]
    assert end["event"] == "end" and end["xi"] == summary["xi"] and end["theta"] == summary["theta"]
