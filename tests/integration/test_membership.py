"""Membership by liveliness: killed, frozen and restarted agents."""

from __future__ import annotations

import signal
import statistics
import time
from typing import Any

import pytest

from .conftest import Swarm, wait_for

pytestmark = pytest.mark.integration

SMALL = {"n_agents": 5, "k": 3, "arena": 8.0, "seed": 5}


def alive_at_least_since(sw: Swarm, n: int, since: int) -> dict[str, Any] | None:
    return next((r for r in sw.ticks() if r["t"] > since and r["alive"] == n), None)


@pytest.mark.parametrize(
    "hub", [pytest.param(False, marks=pytest.mark.slow), True], ids=["direct", "hub"]
)  # direct: the slow set's
def test_killed_agent_leaves_within_100ms_and_a_restart_rejoins(make_swarm, hub: bool) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm({**SMALL, "steps": 600})
    sw.start(world_args=["--pace", "100"], hub=hub)
    sw.wait_tick(100, 30)

    sw.procs.kill("agent2", signal.SIGKILL)
    killed_at = sw.last_t()
    gone = wait_for(lambda: alive_at_least_since(sw, 4, killed_at), 5, "the alive count to drop")
    around = [r for r in sw.ticks() if killed_at <= r["t"] <= gone["t"]]
    # The barrier let the dead agent go on its liveliness token (typically a
    # few ms), not on the 1 s deadline: the tick it died in took < 100 ms
    # more than a normal one.
    normal = statistics.median(r["duration_ms"] for r in sw.ticks()[:killed_at])
    assert max(r["duration_ms"] for r in around) - normal < 100, around

    left_at = sw.last_t()
    sw.start_agent(2, "agent2-restarted")
    back = wait_for(lambda: alive_at_least_since(sw, 5, left_at), 15, "the restarted agent to rejoin")

    summary = sw.wait_end(timeout=30)
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(600))
    assert summary["ticks"] == 600
    counts = [r["alive"] for r in tk]
    assert counts[0] == 5 and min(counts) == 4 and counts[-1] == 5
    # Once back, it answers every tick: no late commands.
    assert all(r["late"] == [] for r in tk if r["t"] > back["t"] + 1)


def test_a_killed_hub_slows_the_swarm_but_agents_read_directly_and_it_finishes(make_swarm) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm({**SMALL, "steps": 400})
    sw.start(world_args=["--pace", "100"], hub=True)
    sw.wait_tick(100, 30)
    sw.procs.kill("hub", signal.SIGKILL)
    killed_at = sw.last_t()
    summary = sw.wait_end(timeout=30)
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(400)) and summary["ticks"] == 400
    assert all(r["alive"] == 5 for r in tk), "losing the hub loses no agent"
    # At most the tick or two in flight when the hub died wait for their
    # deadline; from then on every agent reads the others directly.
    assert all(r["late"] == [] for r in tk if r["t"] > killed_at + 3)
    for i in range(5):
        after_switch = sw.procs.log(f"agent{i}").split("reading the hub's bundles")[-1]
        assert "reading the other agents' states directly" in after_switch


def test_frozen_agent_leaves_within_the_lease_and_rejoins_when_resumed(make_swarm) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm({**SMALL, "steps": 100000})
    sw.start(world_args=["--pace", "100"])
    sw.wait_tick(50, 30)

    sw.procs.kill("agent1", signal.SIGSTOP)
    frozen_at, t0 = sw.last_t(), time.monotonic()
    wait_for(lambda: alive_at_least_since(sw, 4, frozen_at), 5, "the frozen agent to leave")
    assert time.monotonic() - t0 < 2.0  # lease 1 s (ZENOH-NOTES: 0.75-1.0 x lease), plus polling

    left_at = sw.last_t()
    sw.procs.kill("agent1", signal.SIGCONT)
    wait_for(lambda: alive_at_least_since(sw, 5, left_at), 10, "the resumed agent to rejoin")
    resumed_at = sw.last_t()
    wait_for(lambda: sw.last_t() >= resumed_at + 50, 10, "50 more ticks")
    assert all(r["late"] == [] for r in sw.ticks() if r["t"] > resumed_at + 2)


def test_realtime_logs_late_ticks_of_a_frozen_agent_and_keeps_its_rate(make_swarm) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm({"n_agents": 3, "k": 2, "steps": 100000})
    sw.start(world_args=["--rate", "20"])
    sw.wait_tick(20, 30)
    sw.procs.kill("agent1", signal.SIGSTOP)
    frozen_at = sw.last_t()
    try:
        wait_for(lambda: alive_at_least_since(sw, 2, frozen_at), 5, "the frozen agent to leave")
        left_at = sw.last_t()
        wait_for(lambda: sw.last_t() >= left_at + 10, 5, "10 more ticks")
    finally:
        sw.procs.kill("agent1", signal.SIGCONT)
    tk = [r for r in sw.ticks() if r["t"] > frozen_at + 1]
    assert all(r["mode"] == "real-time" for r in tk)
    frozen = [r for r in tk if r["alive"] == 3]
    assert frozen and all(1 in r["late"] for r in frozen), "ticks without agent 1's command are logged late"
    after = [r for r in tk if r["t"] > left_at + 2]
    assert after and all(r["alive"] == 2 and 1 not in r["late"] for r in after)
    # The clock did not wait for the frozen agent: a tick closes at its period (50 ms).
    assert statistics.median(r["duration_ms"] for r in frozen) < 100
