"""`node.Channel` and `node.Waker` on a real Zenoh session of this process
alone (peer mode, listening on nothing, scouting off): deadlines, pokes, and
the wake-up samples left behind by a stale arm (the Waker never disarms).
And `node.direct`, whose callbacks need remote samples (a loopback router),
and how the agent's driver hands a callback's failure to its main thread."""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh

from zswarm.net import node, wire
from zswarm.net.agent_node import AgentDriver, AgentNode
from zswarm.params import Params

from .conftest import Router, wait_for, zenoh_conf

pytestmark = pytest.mark.integration


@pytest.fixture()
def session() -> Iterator[zenoh.Session]:
    s = zenoh.open(zenoh_conf("peer"))
    try:
        yield s
    finally:
        s.close()


@pytest.fixture()
def waker() -> Iterator[node.Waker]:
    w = node.Waker()
    try:
        yield w
    finally:
        w.stop()


def test_recv_returns_a_sample_its_key_or_none_at_the_deadline(
    session: zenoh.Session, waker: node.Waker
) -> None:
    exact = node.Channel(session, "t/obs/3", waker, 4)
    wild = node.Channel(session, "t/agent/*/state", waker, 4)
    session.put("t/obs/3", b"one")
    session.put("t/agent/7/state", b"two")
    assert exact.recv(time.monotonic() + 5) == ("t/obs/3", b"one")
    assert wild.recv(time.monotonic() + 5) == ("t/agent/7/state", b"two")
    began = time.monotonic()
    assert exact.recv(began + 0.2) is None
    waited = time.monotonic() - began
    assert 0.19 <= waited < 1.0, waited
    assert exact.recv(time.monotonic() - 1) is None  # a deadline already past: no wait at all


def test_a_poke_before_or_during_the_wait_returns_at_once(session: zenoh.Session, waker: node.Waker) -> None:
    ch = node.Channel(session, "t/obs/1", waker, 4)
    waker.poke()
    began = time.monotonic()
    assert ch.recv(began + 5) is None
    assert time.monotonic() - began < 0.5
    timer = threading.Timer(0.2, waker.poke)
    timer.start()
    try:
        began = time.monotonic()
        assert ch.recv(began + 5) is None
        assert 0.15 <= time.monotonic() - began < 2.0
    finally:
        timer.cancel()


def test_a_stale_arm_costs_at_most_one_empty_return_and_never_a_sample(
    session: zenoh.Session, waker: node.Waker
) -> None:
    ch = node.Channel(session, "t/obs/2", waker, 8)
    session.put("t/obs/2", b"a")
    assert ch.recv(time.monotonic() + 0.1) == ("t/obs/2", b"a")  # armed only if it had to wait
    other = node.Channel(session, "t/hub/states", waker, 8)
    threading.Timer(0.05, lambda: session.put("t/hub/states", b"b")).start()
    assert other.recv(time.monotonic() + 0.15) == ("t/hub/states", b"b")  # waited, so armed
    time.sleep(0.3)  # the stale deadline passes: a wake-up sample lands in `other`
    session.put("t/hub/states", b"c")
    assert other.poll() == ("t/hub/states", b"c")  # poll skips wake-ups
    session.put("t/hub/states", b"d")
    got = [other.recv(time.monotonic() + 1) for _ in range(2)]
    assert ("t/hub/states", b"d") in got and all(g is None or g == ("t/hub/states", b"d") for g in got)
    # A closed channel is never woken again, by a deadline or a poke.
    threading.Timer(0.05, lambda: session.put("t/obs/2", b"e")).start()
    assert ch.recv(time.monotonic() + 0.1) == ("t/obs/2", b"e")
    ch.close()  # it was the armed one: a poke now must not touch it, and stays pending
    waker.poke()
    began = time.monotonic()
    assert other.recv(began + 5) is None
    assert time.monotonic() - began < 0.5


def test_pokes_while_the_main_thread_works_never_push_a_sample_out(
    session: zenoh.Session, waker: node.Waker
) -> None:
    # A burst of liveliness events (pokes) while the main thread is not
    # waiting must not fill a small ring with wake-ups and evict what came.
    ch = node.Channel(session, "t/obs/4", waker, 2)
    threading.Timer(0.05, lambda: session.put("t/obs/4", b"first")).start()
    assert ch.recv(time.monotonic() + 2) == ("t/obs/4", b"first")  # it waited: `ch` stays armed
    session.put("t/obs/4", b"second")
    time.sleep(0.05)
    for _ in range(6):
        waker.poke()
    time.sleep(0.05)
    got = [ch.recv(time.monotonic() + 0.3) for _ in range(3)]
    assert ("t/obs/4", b"second") in got, got


def test_a_direct_callback_runs_on_zenohs_thread_and_keeps_its_python_state(router: Router) -> None:
    """`node.direct`: remote samples run the callback on the Zenoh thread that
    received them, and that thread's Python state outlives each call (without
    `_keep_thread_state`, zenoh-python makes a new one per call, and a
    thread-local value set in one call is gone in the next); what it raises
    goes to `on_error`."""
    receiver = zenoh.open(zenoh_conf("client", [router.endpoint]))
    sender = zenoh.open(zenoh_conf("client", [router.endpoint]))
    try:
        local = threading.local()
        seen: list[tuple[int, int]] = []  # (thread, calls this thread-local has counted)
        done = threading.Event()

        def count(sample: zenoh.Sample) -> None:
            local.calls = getattr(local, "calls", 0) + 1
            seen.append((threading.get_ident(), local.calls))
            if len(seen) == 20:
                done.set()
            if len(seen) == 10:
                raise ValueError("the tenth")  # goes to on_error; the next samples still come

        errors: list[BaseException] = []
        sub = receiver.declare_subscriber("t/direct", node.direct(count, errors.append))
        pub = sender.declare_publisher("t/direct")
        wait_for(lambda: pub.matching_status.matching, 10, "the subscription to reach the sender")
        for _ in range(20):
            pub.put(b"x")
            time.sleep(0.005)  # one sample per call, not a batch
        assert done.wait(10), (seen, errors)
        assert [str(e) for e in errors] == ["the tenth"]
        threads = {tid for tid, _ in seen}
        assert threading.get_ident() not in threads  # not this (the main) thread
        for tid in threads:  # each thread's count runs on: its state was kept
            counts = [n for t, n in seen if t == tid]
            assert counts == list(range(1, len(counts) + 1)), seen
        sub.undeclare()
    finally:
        sender.close()
        receiver.close()


def test_an_agent_callbacks_failure_is_raised_on_its_main_thread(session: zenoh.Session) -> None:
    """Zenoh only logs what a callback raises: the agent's driver hands it to
    its main thread, which raises it (and so the process ends, not hangs)."""
    params = Params(n_agents=3, k=2)
    me = AgentNode(1, params, wire.Keys("tfail"))
    driver = AgentDriver(session, me, argparse.Namespace(stats_period=1.0), "agent 1")

    def fail_later() -> None:
        time.sleep(0.2)
        try:
            raise RuntimeError("a bug in a handler")
        except RuntimeError as exc:
            driver.fail(exc)

    threading.Thread(target=fail_later, daemon=True).start()
    began = time.monotonic()
    with pytest.raises(RuntimeError, match="a bug in a handler"):
        driver.serve(node.ParentWatch(False))
    assert time.monotonic() - began < 1.0  # woken by the failure, not by its 0.25 s poll alone
