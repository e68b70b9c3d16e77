"""The in-memory swarm: the real logic, wiring and reactor of the world, the
agents, the hub and the monitor, over the in-memory transport in one
process, reproduce the simulator bit for bit; and membership behaves as
documented."""

from __future__ import annotations

import numpy as np
import pytest

from zswarm.core.state import initial_world
from zswarm.net.world_logic import SETTLE
from zswarm.params import Params
from zswarm.sim import engine
from zswarm.testing import MemorySwarm

# A small arena, so that targets are found, sightings shared and tracking
# states change: every branch of the step takes part.
PARITY = Params.from_dict(
    {"n_agents": 10, "k": 5, "memory": 20, "arena": 8.0, "policy": "evasive", "steps": 300, "seed": 5}
)


@pytest.mark.parametrize("hub", [False, True], ids=["direct", "hub"])
def test_the_in_memory_swarm_reproduces_the_simulator_bit_for_bit(hub: bool) -> None:
    p = PARITY
    ref = engine.run(initial_world(p), p, p.steps, record=True)
    assert ref.trace is not None and ref.covered > 0 and ref.engaged > 0, "too quiet to test parity"
    sw = MemorySwarm(p, hub=hub)
    sw.run()
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(p.steps))
    for r in tk:
        assert r["ids"] == list(range(p.n_agents)) and r["late"] == [] and "dropped" not in r, r
        assert np.array_equal(np.array(r["x"]), ref.trace.x[r["t"]]), f"tick {r['t']} differs"
    summary = sw.world.summary()
    assert (summary["covered"], summary["engaged"]) == (ref.covered, ref.engaged)
    assert summary["xi"] == ref.covered / (p.steps * p.n_targets)
    assert summary["theta"] == ref.engaged / (p.steps * p.n_agents)
    assert sw.clock.now == 0.0, "no deadline was ever waited for"
    assert sw.records.records[-1]["event"] == "end" and sw.processes["monitor"].stopped
    reading = sw.processes["agent0"].log.lines
    assert reading[-1:] == (["reading the hub's bundles"] if hub else [])


def test_a_stopped_agent_leaves_the_barrier_and_a_restarted_one_rejoins() -> None:
    p = Params.from_dict({"n_agents": 5, "k": 3, "arena": 8.0, "seed": 5, "steps": 60})
    sw = MemorySwarm(p, hub=True)
    sw.run(until=lambda: sw.world.step.t >= 20)
    sw.stop("agent2")
    sw.run(until=lambda: sw.world.step.t >= 40)
    sw.start_agent(2)
    sw.run()
    alive = [r["alive"] for r in sw.ticks()]
    assert alive[0] == 5 and min(alive) == 4 and alive[-1] == 5
    assert all(r["late"] == [] for r in sw.ticks()), "a departure releases the barrier at once"
    assert sw.clock.now == pytest.approx(SETTLE), "after SETTLE, the router's token still there"
    assert sw.world.summary()["ticks"] == 60


def test_when_the_hub_dies_agents_read_directly_and_the_run_finishes() -> None:
    p = Params.from_dict({"n_agents": 5, "k": 3, "arena": 8.0, "seed": 5, "steps": 60})
    sw = MemorySwarm(p, hub=True)
    sw.run(until=lambda: sw.world.step.t >= 20)
    sw.stop("hub")
    sw.run()
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(60)) and all(r["alive"] == 5 for r in tk)
    killed = 20
    assert all(r["late"] == [] for r in tk if r["t"] > killed + 2)
    for i in range(5):
        assert (
            sw.processes[f"agent{i}"].log.lines[-1]
            == "no hub alive: reading the other agents' states directly"
        )


def test_a_real_time_in_memory_run_closes_every_tick_on_schedule() -> None:
    p = Params.from_dict({"n_agents": 5, "k": 3, "arena": 8.0, "seed": 5, "steps": 50})
    sw = MemorySwarm(p, hub=True, rate=10.0)
    sw.run()
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(50)) and all(r["mode"] == "real-time" for r in tk)
    assert all(r["late"] == [] for r in tk), "every command came within its tick"
    assert sw.clock.now == pytest.approx(5.0) and sw.world.summary()["stretched_ticks"] == 0


@pytest.mark.parametrize("hub", [False, True], ids=["direct", "hub"])
@pytest.mark.parametrize("stop_at", [100, 217])
def test_a_world_restarted_from_its_checkpoint_reproduces_the_simulator(hub: bool, stop_at: int) -> None:
    """Stopped right after it opened a tick (its agents have decided it, the
    previous tick's facts are out or not), the world resumes from the
    checkpoint of that tick's opening: the agents send that tick's State and
    Cmd again, and the run equals the simulator's, tick by tick, to the end."""
    p = PARITY
    ref = engine.run(initial_world(p), p, p.steps, record=True)
    assert ref.trace is not None
    sw = MemorySwarm(p, hub=hub, checkpoints=True)
    sw.run(until=lambda: sw.world.step.t >= stop_at)
    sw.restart_world()
    sw.run()
    tk = sw.ticks()
    by_t: dict[int, dict[str, object]] = {}
    for r in tk:  # a tick whose facts were out before the stop is published again, the same
        assert by_t.setdefault(r["t"], r) == r, f"tick {r['t']} published twice, differently"
    assert sorted(by_t) == list(range(p.steps))
    assert len(tk) - len(by_t) <= 1
    for t, r in by_t.items():
        assert r["ids"] == list(range(p.n_agents)) and r["late"] == [], r
        assert np.array_equal(np.array(r["x"]), ref.trace.x[t]), f"tick {t} differs"
    summary = sw.world.summary()
    assert (summary["covered"], summary["engaged"], summary["ticks"]) == (ref.covered, ref.engaged, p.steps)
    assert sw.clock.now == 0.0, "no deadline was ever waited for"
    assert sw.processes["world"].log.lines[0].startswith(f"resumed from the checkpoint of tick {stop_at}:")
