"""The transport seam's in-memory bus and the reactor that every process reads
its messages through, without Zenoh."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence

import pytest

from zswarm.net.reactor import Reactor
from zswarm.net.transport import LOG, Note, Out, QoS, key_matcher
from zswarm.testing import MemoryBus


@pytest.mark.parametrize(
    ("expr", "key", "matches"),
    [
        ("z/agent/*/state", "z/agent/3/state", True),
        ("z/agent/*/state", "z/agent/3/cmd", False),
        ("z/agent/*/state", "z/agent/3/x/state", False),
        ("z/**/alive", "z/agent/3/alive", True),
        ("z/**/alive", "z/alive", True),
        ("z/**", "z/a/b/c", True),
        ("z/world/tick", "z/world/tick", True),
        ("z/world/tick", "z/world/ticks", False),
    ],
)
def test_key_expressions_match_as_in_zenoh(expr: str, key: str, matches: bool) -> None:
    assert key_matcher(expr)(key) is matches


def test_the_bus_delivers_in_order_only_when_pumped_and_remote_only_skips_its_own() -> None:
    bus = MemoryBus()
    a, b = bus.transport(), bus.transport()
    got: list[tuple[str, str, bytes]] = []
    a.subscribe("s/*", lambda k, raw: got.append(("a", k, raw)), remote_only=True)
    b.subscribe("s/*", lambda k, raw: got.append(("b", k, raw)))
    pa, pb = a.publisher("s/1", QoS.CONTROL), b.publisher("s/2", QoS.CONTROL)
    pa.put(b"one")
    pb.put(b"two")
    assert got == []
    assert bus.pump() == 3
    assert got == [("b", "s/1", b"one"), ("a", "s/2", b"two"), ("b", "s/2", b"two")]


def test_tokens_are_followed_present_ones_first_and_leave_when_their_transport_closes() -> None:
    bus = MemoryBus()
    agent, world = bus.transport(), bus.transport()
    agent.token("s/agent/1/alive")
    events: list[tuple[str, bool]] = []
    world.follow("s/agent/*/alive", lambda k, present: events.append((k, present)))
    bus.pump()
    assert events == [("s/agent/1/alive", True)]
    agent.close()
    bus.pump()
    assert events[-1] == ("s/agent/1/alive", False)
    with pytest.raises(RuntimeError, match="after its transport closed"):
        agent.publisher("s/agent/1/state", QoS.CONTROL).put(b"x")


def test_a_get_gathers_every_reply_of_the_queryable_on_its_key_until_it_closes() -> None:
    bus = MemoryBus()
    world, monitor = bus.transport(), bus.transport()
    asked: list[bytes] = []

    def answer(payload: bytes) -> list[bytes]:
        asked.append(payload)
        return [payload + b"-1", payload + b"-2"]

    world.queryable("s/world/history", answer)
    assert monitor.get("s/world/history", b"q", 1.0) == [b"q-1", b"q-2"]
    assert monitor.get("s/world/other", b"q", 1.0) == []
    assert asked == [b"q"]
    world.close()
    assert monitor.get("s/world/history", b"q", 1.0) == []


class Echo:
    """A logic that answers each message once, and has a deadline."""

    def __init__(self) -> None:
        self.deadline = math.inf
        self.seen: list[tuple[str, bytes, float]] = []
        self.done = False

    def on_ping(self, key: str, raw: bytes, now: float) -> Sequence[Out]:
        self.seen.append((key, raw, now))
        self.deadline = now + 1.0
        return [("pong", Note(raw.decode()))]

    def on_bug(self, key: str, raw: bytes, now: float) -> Sequence[Out]:
        raise RuntimeError("a bug in a handler")

    def wake_at(self) -> float:
        return self.deadline

    def on_time(self, now: float) -> Sequence[Out]:
        if now < self.deadline:
            return []
        self.deadline = math.inf
        return [(LOG, Note(f"deadline at {now}"))]


class Checked:
    """A publisher that records what it gets and whether the reactor's lock was free."""

    def __init__(self, reactor: Reactor | None = None) -> None:
        self.reactor = reactor
        self.got: list[tuple[bytes, bool]] = []

    def put(self, payload: bytes) -> None:
        assert self.reactor is not None
        self.got.append((payload, self.reactor.lock.locked()))


def test_a_handler_calls_the_logic_with_the_time_and_publishes_after_the_lock_is_released() -> None:
    bus = MemoryBus()
    now = [5.0]
    logic, log = Echo(), Checked()
    r = Reactor(logic, bus.transport(), log, clock=lambda: now[0])
    log.reactor, pong = r, Checked(r)
    r.pubs["pong"] = pong
    bus.transport().publisher("ping", QoS.CONTROL).put(b"hi")
    r.transport.subscribe("ping", r.on(logic.on_ping))
    bus.transport().publisher("ping", QoS.CONTROL).put(b"hi")
    bus.pump()
    assert logic.seen == [("ping", b"hi", 5.0)] and pong.got == [(b"hi", False)]
    assert not r.turn()  # nothing due before the deadline
    now[0] = 6.0
    assert r.turn() and log.got == [(b"deadline at 6.0", False)]


def test_a_handlers_failure_is_raised_on_the_main_thread_and_wakes_it() -> None:
    bus = MemoryBus()
    logic = Echo()
    r = Reactor(logic, bus.transport(), Checked())
    r.transport.subscribe("bug", r.on(logic.on_bug))
    sender = bus.transport().publisher("bug", QoS.CONTROL)

    def later() -> None:
        time.sleep(0.2)
        sender.put(b"x")
        bus.pump()  # on this thread, as Zenoh's would run the callback

    threading.Thread(target=later, daemon=True).start()
    began = time.monotonic()
    with pytest.raises(RuntimeError, match="a bug in a handler"):
        r.serve(lambda: None)
    assert time.monotonic() - began < 1.0  # woken by the failure, not by a poll alone
