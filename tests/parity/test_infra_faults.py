"""Lockstep stays the simulator's run, bit for bit, under any fault of the
runtime's own processes at any message: the router lost (every link down,
the links back in any order), the hub killed, restarted or cut off, the
world killed and resumed from its checkpoint or cut off, the monitor
restarted or cut off, for as long as it lasts (docs/faults.md, "What is
exact"). Played on the in-memory swarm (`MemorySwarm.deliver` lands a fault
between any two deliveries), on examples drawn from seeded streams."""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import pytest

from zswarm.core.state import initial_world
from zswarm.net import checkpoint
from zswarm.net.memory_swarm import MemorySwarm
from zswarm.params import Params
from zswarm.sim import engine

P = Params.from_dict(
    {"n_agents": 8, "k": 4, "memory": 20, "arena": 7.0, "policy": "evasive", "steps": 120, "seed": 5}
)
EXAMPLES = 20  # drawn faults in the default run; the slow set plays the next MORE_EXAMPLES
MORE_EXAMPLES = 40
KINDS = (
    "router", "router_staggered", "hub_kill", "hub_restart", "hub_cut", "world_restart", "world_cut",
    "monitor_restart", "monitor_cut",
)  # fmt: skip


@pytest.fixture(scope="module")
def reference() -> Any:
    ref = engine.run(initial_world(P), P, P.steps, record=True)
    assert ref.trace is not None and ref.covered > 0 and ref.engaged > 0, "too quiet to test parity"
    return ref


def play(kind: str, hub: bool, tick: int, k: int, down: float, seed: int) -> MemorySwarm:
    """A run with the fault `kind` landing k deliveries after tick `tick` opened, lasting `down` s."""
    sw = MemorySwarm(P, hub=hub, checkpoints=True, seed=seed)
    sw.run(until=lambda: sw.world.step.t >= tick)
    sw.deliver(k)
    if kind == "router":
        sw.cut()
        sw.advance(down)
        sw.mend()
    elif kind == "router_staggered":  # the router back first, then each process reconnects in turn
        sw.cut()
        sw.advance(down)
        names = sorted(sw.processes)
        sw.bus.rng.shuffle(names)
        sw.bus.mend([sw.router])
        for name in names:
            sw.advance(0.05)
            sw.mend([name])
    elif kind == "hub_kill":
        sw.stop("hub")
    elif kind == "hub_restart":
        sw.stop("hub")
        sw.advance(down)
        sw.start_hub()
    elif kind in ("hub_cut", "world_cut", "monitor_cut"):
        name = kind.split("_")[0]
        sw.cut([name])
        sw.advance(min(down, 8.0) if name == "monitor" else down)
        sw.mend([name])
    elif kind == "world_restart":
        sw.stop("world")
        sw.bus.pump()
        sw.advance(down)
        saved = sw.saved.latest  # none yet before tick 0 closed: the world starts the run afresh
        sw.start_world(checkpoint.decode(saved, sw.params, sw.swarm) if saved else None)
    elif kind == "monitor_restart":
        sw.stop("monitor")
        sw.advance(min(down, 8.0))  # back before the world's last wait for it ends (MONITOR_RETURN_WAIT)
        sw.start_monitor(restart=True)
    sw.run()
    return sw


def assert_exact(sw: MemorySwarm, ref: Any, what: str) -> None:
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(P.steps)), f"{what}: every tick logged once, in order"
    for r in tk:
        assert r["ids"] == list(range(P.n_agents)) and r["late"] == [], f"{what}: {r}"
        assert np.array_equal(np.array(r["x"]), ref.trace.x[r["t"]]), f"{what}: tick {r['t']} differs"
        assert "partial" not in str(r.get("dropped", {})), f"{what}: tick {r['t']}: {r['dropped']}"
    summary = sw.world.summary()
    assert (summary["covered"], summary["engaged"]) == (ref.covered, ref.engaged), what
    departed = [r for r in sw.records.records if r.get("detail", {}).get("exact") is False]
    assert not departed, f"{what}: {departed}"
    assert sw.records.records[-1]["event"] == "end", what


@pytest.mark.parametrize("hub", [False, True], ids=["direct", "hub"])
@pytest.mark.parametrize("kind", KINDS)
def test_a_fault_mid_tick_of_each_kind_keeps_the_run_exact(reference: Any, kind: str, hub: bool) -> None:
    if kind.startswith("hub") and not hub:
        pytest.skip("no hub")
    for k in (0, 9, 31):  # at a tick's opening, among its Obs, among its States and Cmds
        what = f"{kind} {'hub' if hub else 'direct'} k={k}"
        assert_exact(play(kind, hub, 40, k, 3.0, seed=k), reference, what)


def example(i: int) -> tuple[str, bool, int, int, float, int]:
    """Example i of the drawn faults: a pure function of i (its own seeded stream)."""
    r = random.Random(i)
    kind = r.choice(KINDS)
    hub = kind.startswith("hub") or r.random() < 0.5
    return (
        kind,
        hub,
        r.randrange(0, 101),
        r.randrange(0, 121),
        round(r.uniform(0.0, 12.0), 2),
        r.randrange(2**16),
    )


def test_the_default_runs_drawn_faults_take_every_kind() -> None:
    # The default run plays the first EXAMPLES drawn faults (beside each kind at
    # three points of a tick above); the slow set plays MORE_EXAMPLES after them.
    assert {example(i)[0] for i in range(EXAMPLES)} == set(KINDS)


@pytest.mark.parametrize(
    "i",
    [
        *range(EXAMPLES),
        *(pytest.param(i, marks=pytest.mark.slow) for i in range(EXAMPLES, EXAMPLES + MORE_EXAMPLES)),
    ],
)
def test_any_fault_of_an_infrastructure_process_at_any_message_keeps_the_run_exact(
    reference: Any, i: int
) -> None:
    kind, hub, tick, k, down, seed = example(i)
    what = f"example {i}: {kind} {'hub' if hub else 'direct'} tick={tick} k={k} down={down} seed={seed}"
    assert_exact(play(kind, hub, tick, k, down, seed), reference, what)


def test_a_router_lost_for_good_by_one_agent_is_said_on_readmit(reference: Any) -> None:
    """The router back without one of the agents: the open tick goes on
    without it, and the readmit says from which tick the run may differ."""
    sw = MemorySwarm(P, hub=True, checkpoints=True)
    sw.run(until=lambda: sw.world.step.t >= 30)
    sw.deliver(12)
    sw.cut()
    sw.advance(1.0)
    sw.bus.mend([sw.router, *(p.transport for n, p in sw.processes.items() if n != "agent3")])
    sw.advance(6.0)  # more than READMIT_WAIT
    sw.stop("agent3")
    sw.run()
    (readmit,) = [r for r in sw.records.records if r.get("event") == "readmit"]
    assert readmit["detail"]["exact"] is False and readmit["detail"]["may_differ_from"] == 31, readmit
    assert "agent(s) 3 did not come back" in readmit["detail"]["why"]
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(P.steps))
    for r in tk[:31]:  # tick 30 was decided before the cut
        assert np.array_equal(np.array(r["x"]), reference.trace.x[r["t"]]), f"tick {r['t']} differs"
