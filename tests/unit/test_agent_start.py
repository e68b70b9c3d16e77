"""A new agent started to read the hub waits a moment for the hub's token
before it reads every state directly (agent_logic: `hub_grace`)."""

from __future__ import annotations

import math

from zswarm import testing, wire
from zswarm.net.agent_logic import AgentLogic
from zswarm.params import Params

P = Params(n_agents=3, k=1, arena=8.0, steps=10**6)
KEYS = wire.Keys("s")


def started(now: float = 0.0, grace: float = 5.0) -> AgentLogic:
    a = AgentLogic(0, P, KEYS, now, use_hub=True, stats_period=1.0, hub_grace=grace)
    a.reading_directly(a.reads_directly())  # as its driver does at start
    return a


def lockstep_obs(t: int) -> bytes:
    return testing.obs(0, t, x=(1.0, 1.0), roster=(0, 1, 2), joined=True, lockstep=True, wait=0.5).encode()


def test_the_hubs_token_within_the_grace_means_no_direct_subscription_at_all() -> None:
    a = started()
    assert not a.reads_directly() and not a.switch_due()
    assert a.wake_at() == 1.0  # the counters first, then the end of the grace
    a.on_time(1.0)
    assert a.wake_at() == 2.0 and not a.reads_directly()
    a.on_hub(KEYS.hub_alive, True, now=1.5)
    a.on_time(5.0)
    assert not a.reads_directly() and not a.switch_due()


def test_without_a_hub_the_agent_reads_directly_once_the_grace_is_over() -> None:
    a = started()
    a.counters.due = math.inf  # counters aside
    assert a.wake_at() == 5.0
    assert a.on_time(4.9) == [] and not a.reads_directly()
    a.on_time(5.0)
    assert a.reads_directly() and a.switch_due() and a.wake_at() == -math.inf


def test_the_first_obs_ends_the_grace() -> None:
    a = started()
    out = a.on_obs(KEYS.obs(0), lockstep_obs(0), now=0.5)
    assert [type(m).__name__ for _, m in out] == ["State"]
    assert a.reads_directly() and a.switch_due()


def test_no_grace_reads_directly_from_the_start() -> None:
    a = started(grace=0.0)
    assert a.reads_directly() and not a.switch_due()
