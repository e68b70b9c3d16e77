"""`zenoh_transport` on real Zenoh: callbacks run on Zenoh's thread and keep
its Python state, what they raise reaches the process's main thread through
the reactor, and a transport's close undeclares what it declared."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
import zenoh

from zswarm import wire
from zswarm.net.agent_logic import AgentLogic
from zswarm.net.agent_node import AgentWiring
from zswarm.net.lifecycle import LogLines
from zswarm.net.transport import QoS
from zswarm.net.zenoh_transport import ZenohTransport
from zswarm.params import Params

from .conftest import Router, wait_for, zenoh_conf

pytestmark = pytest.mark.integration


@pytest.fixture()
def pair(router: Router) -> Iterator[tuple[ZenohTransport, ZenohTransport]]:
    receiver = ZenohTransport(zenoh.open(zenoh_conf("client", [router.endpoint])))
    sender = ZenohTransport(zenoh.open(zenoh_conf("client", [router.endpoint])))
    try:
        yield receiver, sender
    finally:
        sender.close()
        receiver.close()


def test_a_handler_runs_on_zenohs_thread_and_keeps_its_python_state(
    pair: tuple[ZenohTransport, ZenohTransport],
) -> None:
    """Remote samples run the handler on the Zenoh thread that received them,
    and that thread's Python state outlives each call (zenoh-python would
    otherwise make a new one per call, and a thread-local value set in one
    call would be gone in the next)."""
    receiver, sender = pair
    local = threading.local()
    seen: list[tuple[int, int, str]] = []  # (thread, calls this thread-local has counted, key)
    done = threading.Event()

    def count(key: str, raw: bytes) -> None:
        local.calls = getattr(local, "calls", 0) + 1
        seen.append((threading.get_ident(), local.calls, key))
        if len(seen) == 20:
            done.set()

    receiver.subscribe("t/direct/*", count)
    pub = sender.publisher("t/direct/7", QoS.CONTROL)
    wait_for(lambda: pub.matching_status.matching, 10, "the subscription to reach the sender")  # type: ignore[attr-defined]
    for _ in range(20):
        pub.put(b"x")
        time.sleep(0.005)  # one sample per call, not a batch
    assert done.wait(10), seen
    assert {key for _, _, key in seen} == {"t/direct/7"}
    threads = {tid for tid, _, _ in seen}
    assert threading.get_ident() not in threads  # not this (the main) thread
    for tid in threads:  # each thread's count runs on: its state was kept
        counts = [n for t, n, _ in seen if t == tid]
        assert counts == list(range(1, len(counts) + 1)), seen


def test_tokens_are_followed_and_leave_when_their_transport_closes(router: Router) -> None:
    watcher = ZenohTransport(zenoh.open(zenoh_conf("client", [router.endpoint])))
    agent = ZenohTransport(zenoh.open(zenoh_conf("client", [router.endpoint])))
    try:
        events: list[tuple[str, bool]] = []
        agent.token("t/agent/3/alive")
        watcher.follow("t/agent/*/alive", lambda key, present: events.append((key, present)))
        wait_for(lambda: events == [("t/agent/3/alive", True)], 10, "the present token")
        agent.close()
        wait_for(lambda: events[-1:] == [("t/agent/3/alive", False)], 10, "its departure")
    finally:
        agent.close()
        watcher.close()


def test_a_get_gets_every_reply_of_a_queryable_unconsolidated(
    pair: tuple[ZenohTransport, ZenohTransport],
) -> None:
    """Many replies on one key all arrive, in order (Zenoh's default
    consolidation would keep one per key), and nobody answering is no reply."""
    world, monitor = pair
    world.queryable("t/world/history", lambda payload: [payload + str(i).encode() for i in range(50)])
    want = [b"q" + str(i).encode() for i in range(50)]
    got = wait_for(lambda: monitor.get("t/world/history", b"q", 5.0), 10, "the queryable to answer")
    assert got == want
    assert monitor.get("t/world/nobody", b"q", 0.5) == []


def test_an_agents_handler_failure_is_raised_on_its_main_thread(
    pair: tuple[ZenohTransport, ZenohTransport],
) -> None:
    """Zenoh only logs what a callback raises: the reactor hands it to the
    main thread, which raises it (and so the process ends, not hangs)."""
    receiver, sender = pair
    keys = wire.Keys("tfail")
    logic = AgentLogic(1, Params(n_agents=3, k=2), keys, time.monotonic())

    def broken(key: str, raw: bytes, now: float) -> list[tuple[str, wire.State]]:
        raise RuntimeError("a bug in a handler")

    logic.on_obs = broken  # type: ignore[method-assign]
    agent = AgentWiring(logic, receiver, LogLines("agent 1"))
    pub = sender.publisher(keys.obs(1), QoS.CONTROL)
    wait_for(lambda: pub.matching_status.matching, 10, "the agent's subscription")  # type: ignore[attr-defined]
    threading.Timer(0.2, lambda: pub.put(b"anything")).start()
    began = time.monotonic()
    with pytest.raises(RuntimeError, match="a bug in a handler"):
        agent.reactor.serve(lambda: None, agent.maintain)
    assert time.monotonic() - began < 1.0  # woken by the failure, not by its 0.25 s poll alone
