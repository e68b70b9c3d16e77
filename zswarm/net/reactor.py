"""The reading model of every process: callbacks feed a pure logic under one
lock, and what it returns is published after the lock is released.

This module owns how a process's logic (`agent_logic`, `hub_logic`,
`world_logic`, `monitor_logic`) meets its transport and the clock: the
handlers, on the thread that delivered the sample; the main thread's clock
(`serve`, which calls `on_time` at the logic's `wake_at`); and a callback's
exception, raised on the main thread. `turn` is one step of the main thread
without waiting: the in-memory swarm drives every process with it.
docs/runtime.md, "The reading model".
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Protocol, TypeVar

from zswarm.net import signals
from zswarm.net.transport import LOG, Handler, Out, PresenceHandler, Publisher, QoS, Transport

POLL = 0.25  # seconds: by default the main thread looks at its parent this often at least

Clock = Callable[[], float]  # seconds, monotonic
A = TypeVar("A")  # what a handler is given beside the key: a payload or a presence


class Logic(Protocol):
    """What a process's logic offers its reactor (besides its message methods)."""

    @property
    def done(self) -> bool:
        """The process has nothing more to do (the world after its last tick, say)."""
        ...

    def wake_at(self) -> float:
        """When `on_time` must run next (-inf: at once)."""
        ...

    def on_time(self, now: float) -> Sequence[Out]:
        """Whatever is due at `now`: deadlines, schedules, reports."""
        ...


class Reactor:
    def __init__(self, logic: Logic, transport: Transport, log: Publisher,
                 clock: Clock = time.monotonic) -> None:  # fmt: skip
        self.logic = logic
        self.transport = transport
        self.clock = clock
        self.lock = threading.Lock()
        self._cond = threading.Condition(self.lock)
        self._waits_until = math.inf  # while the main thread sleeps: when it wakes at the latest
        self._sending = 0  # outputs taken from the logic and not published yet
        self.failure: BaseException | None = None
        self.pubs: dict[str, Publisher] = {LOG: log}

    def publish(self, key: str, qos: QoS) -> None:
        """Declare the publisher of `key`; the logic's outputs on it go there."""
        self.pubs[key] = self.transport.publisher(key, qos)

    def _send(self, out: Sequence[Out]) -> None:
        """Outside the lock: publish, in order, then say so (the end waits for it)."""
        pubs = self.pubs
        for key, msg in out:
            pubs[key].put(msg.encode())
        with self.lock:
            self._sending -= 1
            if self._sending == 0 and self.logic.done:
                self._cond.notify()

    def on(self, method: Callable[[str, bytes, float], Sequence[Out]]) -> Handler:
        """The handler of a subscription whose samples go to `method(key, payload, now)`."""
        return self._handler(method)

    def on_presence(self, method: Callable[[str, bool, float], Sequence[Out]]) -> PresenceHandler:
        """The handler of followed tokens: `method(key, present, now)`."""
        return self._handler(method)

    def _handler(self, method: Callable[[str, A, float], Sequence[Out]]) -> Callable[[str, A], None]:
        lock, clock, logic, cond = self.lock, self.clock, self.logic, self._cond

        def handle(key: str, value: A) -> None:
            try:
                with lock:
                    out = method(key, value, clock())
                    if logic.wake_at() < self._waits_until or logic.done:
                        cond.notify()  # due earlier than the main thread sleeps, or nothing left to do
                    if out:
                        self._sending += 1
                if out:
                    self._send(out)
            except BaseException as exc:
                self.fail(exc)

        return handle

    def fail(self, exc: BaseException) -> None:
        """From any thread: the main thread raises `exc`."""
        with self.lock:
            if self.failure is None:
                self.failure = exc
            self._cond.notify()

    def turn(self) -> bool:
        """One step of the main thread, without waiting: whatever is due now.
        True if it published anything."""
        with self.lock:
            if self.failure is not None:
                raise self.failure
            out = self.logic.on_time(self.clock())
            if out:
                self._sending += 1
        if out:
            self._send(out)
        return bool(out)

    def call(self, method: Callable[[], Sequence[Out]]) -> None:
        """Run `method` of the logic under the lock on this thread, and publish what it returns."""
        with self.lock:
            out = method()
            if out:
                self._sending += 1
        if out:
            self._send(out)

    def finished(self) -> bool:
        """The logic is done and everything it returned is published."""
        with self.lock:
            return self.logic.done and self._sending == 0

    def serve(
        self, watch: Callable[[], None], maintain: Callable[[], None] | None = None, poll: float = POLL
    ) -> None:
        """The main thread: keep the clock until the logic is done (and its
        last outputs are out), `watch` raises, or a callback fails.
        `maintain` runs after every turn, outside the lock; `watch` at least
        every `poll` seconds."""
        while True:
            sent = self.turn()
            if maintain is not None:
                maintain()
            with self.lock:
                if self.failure is not None:
                    raise self.failure
                if self.logic.done and self._sending == 0:
                    return
                if sent:
                    continue  # more may be due already
                watch()
                now = self.clock()
                until = min(self.logic.wake_at(), now + poll)
                if until > now and not self.logic.done:
                    self._waits_until = until
                    signals.wait(self._cond, until - now)
                    self._waits_until = math.inf
                elif self.logic.done:
                    signals.wait(self._cond, poll)  # for the last outputs of a callback
