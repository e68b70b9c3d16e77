"""The monitor's bound on Events: per-source buckets, a size bound, summaries (zswarm.net.event_gate)."""

from __future__ import annotations

from zswarm.net.event_gate import EVENT_BYTES, SUMMARY_S, EventGate, allowance


def test_a_flood_from_one_source_is_cut_to_its_burst_then_its_rate_and_others_pass() -> None:
    gate = EventGate(n_agents=10)
    burst = allowance("agent/3", 10)
    admitted = sum(gate.admit("agent/3", 100, 0.001 * i) for i in range(10_000))  # 10 s of a flood
    assert int(burst.burst) <= admitted <= int(burst.burst + burst.rate * 10.0) + 1
    assert gate.totals()["agent/3"]["rate"] == 10_000 - admitted
    assert gate.admit("world", 100, 10.0) and gate.admit("agent/4", 100, 10.0)  # each its own bucket


def test_the_services_take_a_burst_as_large_as_the_swarm() -> None:
    n = 1000
    gate = EventGate(n_agents=n)
    assert all(gate.admit("world", 300, 0.0) for _ in range(2 * n))  # every agent leaves and joins
    assert all(gate.admit("up", 300, 0.0) for _ in range(2 * n))  # every agent's exit and restart


def test_an_event_over_the_size_bound_is_refused_and_counted_by_reason() -> None:
    gate = EventGate(n_agents=4)
    assert not gate.admit("up", EVENT_BYTES + 1, 0.0)
    assert gate.admit("up", EVENT_BYTES, 0.0)
    assert gate.totals() == {"up": {"size": 1}}


def test_only_the_swarms_own_sources_have_buckets() -> None:
    gate = EventGate(n_agents=4)
    assert gate.source_known("agent/3") and gate.source_known("world") and gate.source_known("fault")
    assert not gate.source_known("agent/4") and not gate.source_known("agent/99999")
    assert not gate.source_known("monitor")


def test_summaries_say_what_was_refused_at_once_then_at_most_every_period() -> None:
    gate = EventGate(n_agents=4)
    assert gate.due() is None and gate.summary(0.0) is None
    for i in range(100):
        gate.admit("agent/1", 10, 1.0 + i * 1e-4)
    due = gate.due()
    assert due is not None and due <= 1.0  # the first one at once
    first = gate.summary(1.01)
    assert first is not None and first["dropped"] == 100 - 20 and first["rate"] == 80 and first["size"] == 0
    assert "agent/1 rate 80" in str(first["by"])
    assert gate.due() is None  # nothing since
    gate.admit("agent/1", EVENT_BYTES + 1, 2.0)
    assert gate.due() == 1.01 + SUMMARY_S
    second = gate.summary(1.01 + SUMMARY_S)
    assert second is not None and second["dropped"] == 1 and second["size"] == 1
    assert gate.totals() == {"agent/1": {"rate": 80, "size": 1}}
