"""The transport seam: what a process needs of the network, and an in-memory bus.

`Transport` names the seven operations a process uses (publish, subscribe,
a liveliness token, following tokens, `expect`, a queryable, a get);
`zenoh_transport.ZenohTransport` is the real one, `MemoryBus` wires several
processes inside one Python process and `ThreadedBus` does so for processes
that run in threads. It also names what a logic returns: a list of `Out`
(a key and a message, in order); the key `LOG` is not on the network. It
knows nothing of Zenoh, of the strategy or of any one process.
docs/runtime.md, "The transport seam"; docs/api.md, "The transport seam".
"""

from __future__ import annotations

import enum
import re
import threading
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    import argparse


class QoS(enum.Enum):
    """How a publication should travel (the Zenoh transport maps each to its QoS)."""

    CONTROL = "control"  # must arrive, ahead of everything else: Obs, State, Cmd, Roster, Bundle
    MONITOR = "monitor"  # should all arrive, but never ahead of control: the world's Tick facts
    STATS = "stats"  # latest value wins: losing one costs nothing


Handler = Callable[[str, bytes], None]  # (key, payload)
PresenceHandler = Callable[[str, bool], None]  # (token key, True on appearance, False on departure)
# A queryable's handler: the query's payload in, the reply payloads out (on
# the queryable's key, in order). It runs on a transport thread, not under
# any reactor lock: whatever it reads must be safe to read from there.
Answer = Callable[[bytes], list[bytes]]


class Message(Protocol):
    def encode(self) -> bytes: ...


Out = tuple[str, Message]  # publish this message on this key

LOG = ""  # the key of lines for the process's own log (no network key is empty)


@dataclass(frozen=True, slots=True)
class Note:
    """A line for the process's log, returned by a logic like any message."""

    text: str

    def encode(self) -> bytes:
        return self.text.encode()


@dataclass(frozen=True, slots=True)
class Encoded:
    """A message already encoded (a Tick kept in a checkpoint, say), published as it is."""

    raw: bytes

    def encode(self) -> bytes:
        return self.raw


class Publisher(Protocol):
    def put(self, payload: bytes) -> None: ...


class Closeable(Protocol):
    def close(self) -> None: ...


class Transport(Protocol):
    """One process's view of the network."""

    def publisher(self, key: str, qos: QoS) -> Publisher: ...

    def subscribe(self, key_expr: str, handler: Handler, *, remote_only: bool = False) -> Closeable:
        """Call `handler(key, payload)` for every sample on `key_expr`;
        `remote_only` leaves out this process's own publications."""
        ...

    def follow(self, key_expr: str, handler: PresenceHandler) -> Closeable:
        """Call `handler(key, present)` for the liveliness tokens on
        `key_expr`: the present ones first, then every change."""
        ...

    def token(self, key: str) -> Closeable: ...

    def expect(self, keys: Iterable[str]) -> Closeable:
        """The concrete keys a wildcard subscription will receive on (a hint)."""
        ...

    def queryable(self, key: str, answer: Answer) -> Closeable:
        """Answer every query on `key` with the payloads `answer(payload)` returns."""
        ...

    def get(self, key: str, payload: bytes, timeout: float) -> list[bytes]:
        """Ask `key` and wait (at most `timeout` seconds) for every reply;
        their payloads, as they came (none when nobody answers)."""
        ...

    def close(self) -> None:
        """Undeclare everything this transport declared, then disconnect."""
        ...


class TransportFactory(Protocol):
    """What opens a process's transport, given the process's parsed flags,
    its name ("agent 3", "world") and the Zenoh mode it asks for (None, or
    "router" for `zswarm router`). A process shell (`lifecycle.run_process`)
    calls it once, and closes what it returns when the process ends."""

    def __call__(self, args: argparse.Namespace, name: str, mode: str | None) -> Transport: ...


# ---------------------------------------------------------------- in memory


def key_matcher(key_expr: str) -> Callable[[str], bool]:
    """Whether a concrete key matches a key expression (``*``: one chunk,
    ``**``: any number of chunks, none included), as Zenoh matches them."""
    pattern = tuple(
        None if chunk == "**" else re.compile("[^/]*".join(re.escape(p) for p in chunk.split("*")))
        for chunk in key_expr.split("/")
    )
    known: dict[str, bool] = {}  # the same few keys come again and again

    def match(p: int, chunks: list[str], k: int) -> bool:
        if p == len(pattern):
            return k == len(chunks)
        here = pattern[p]
        if here is None:
            return match(p + 1, chunks, k) or (k < len(chunks) and match(p, chunks, k + 1))
        return k < len(chunks) and here.fullmatch(chunks[k]) is not None and match(p + 1, chunks, k + 1)

    def matches(key: str) -> bool:
        got = known.get(key)
        if got is None:
            got = known[key] = match(0, key.split("/"), 0)
        return got

    return matches


class _Closer:
    def __init__(self, close: Callable[[], None]) -> None:
        self._close: Callable[[], None] | None = close

    def close(self) -> None:
        close, self._close = self._close, None
        if close is not None:
            close()


class MemoryBus:
    """Processes wired in one Python process, with Zenoh's delivery rules.

    Publications and liveliness events are queued and delivered, in order,
    by `pump()`: a handler that publishes never runs inside another's call,
    so a whole swarm can run for any number of ticks on one thread, one
    message at a time and the same way every time.
    """

    def __init__(self) -> None:
        self._queue: deque[tuple[Callable[..., None], str, bytes | bool]] = deque()
        self._subs: list[tuple[MemoryTransport, Callable[[str], bool], Handler, bool]] = []
        self._followers: list[tuple[Callable[[str], bool], PresenceHandler]] = []
        self._tokens: dict[str, int] = {}
        self._queryables: list[tuple[str, Answer]] = []

    def transport(self) -> MemoryTransport:
        return MemoryTransport(self)

    def pump(self, limit: int = 10_000_000) -> int:
        """Deliver every queued sample and event (and those they cause); how many."""
        done = 0
        while self._queue:
            if done >= limit:
                raise RuntimeError(f"more than {limit} deliveries in one pump: a message loop?")
            handler, key, payload = self._queue.popleft()
            handler(key, payload)
            done += 1
        return done

    def _put(self, origin: MemoryTransport, key: str, payload: bytes) -> None:
        for owner, matches, handler, remote_only in self._subs:
            if matches(key) and not (remote_only and owner is origin):
                self._queue.append((handler, key, payload))

    def _subscribe(
        self, owner: MemoryTransport, key_expr: str, handler: Handler, remote_only: bool
    ) -> _Closer:
        entry = (owner, key_matcher(key_expr), handler, remote_only)
        self._subs.append(entry)
        return _Closer(lambda: self._subs.remove(entry))

    def _follow(self, key_expr: str, handler: PresenceHandler) -> _Closer:
        entry = (key_matcher(key_expr), handler)
        self._followers.append(entry)
        for key in self._tokens:
            if entry[0](key):
                self._queue.append((handler, key, True))
        return _Closer(lambda: self._followers.remove(entry))

    def _token(self, key: str) -> _Closer:
        self._tokens[key] = self._tokens.get(key, 0) + 1
        if self._tokens[key] == 1:
            self._presence(key, True)

        def undeclare() -> None:
            self._tokens[key] -= 1
            if self._tokens[key] == 0:
                del self._tokens[key]
                self._presence(key, False)

        return _Closer(undeclare)

    def _queryable(self, key: str, answer: Answer) -> _Closer:
        entry = (key, answer)
        self._queryables.append(entry)
        return _Closer(lambda: self._queryables.remove(entry))

    def _get(self, key: str, payload: bytes) -> list[bytes]:
        """Every queryable on `key` answers at once, in the caller's thread."""
        return [reply for qkey, answer in list(self._queryables) if qkey == key for reply in answer(payload)]

    def _presence(self, key: str, present: bool) -> None:
        for matches, handler in self._followers:
            if matches(key):
                self._queue.append((handler, key, present))


class _MemoryPublisher:
    def __init__(self, transport: MemoryTransport, key: str) -> None:
        self._transport, self._key = transport, key

    def put(self, payload: bytes) -> None:
        if self._transport.closed:
            raise RuntimeError(f"put on {self._key!r} after its transport closed")
        self._transport.bus._put(self._transport, self._key, payload)


class MemoryTransport:
    """One process's connection to a `MemoryBus`."""

    def __init__(self, bus: MemoryBus) -> None:
        self.bus = bus
        self.closed = False
        self._held: list[_Closer] = []

    def _hold(self, closer: _Closer) -> _Closer:
        self._held.append(closer)
        return closer

    def publisher(self, key: str, qos: QoS) -> Publisher:
        return _MemoryPublisher(self, key)

    def subscribe(self, key_expr: str, handler: Handler, *, remote_only: bool = False) -> Closeable:
        return self._hold(self.bus._subscribe(self, key_expr, handler, remote_only))

    def follow(self, key_expr: str, handler: PresenceHandler) -> Closeable:
        return self._hold(self.bus._follow(key_expr, handler))

    def token(self, key: str) -> Closeable:
        return self._hold(self.bus._token(key))

    def expect(self, keys: Iterable[str]) -> Closeable:
        return _Closer(lambda: None)

    def queryable(self, key: str, answer: Answer) -> Closeable:
        return self._hold(self.bus._queryable(key, answer))

    def get(self, key: str, payload: bytes, timeout: float) -> list[bytes]:
        if self.closed:
            raise RuntimeError(f"get on {key!r} after its transport closed")
        return self.bus._get(key, payload)

    def close(self) -> None:
        """As a process that exits: its subscriptions end and its tokens leave."""
        for closer in reversed(self._held):
            closer.close()
        self._held.clear()
        self.closed = True


class ThreadedBus(MemoryBus):
    """A `MemoryBus` that delivers on a thread of its own, as Zenoh delivers
    on its threads: for processes whose main thread serves
    (`Reactor.serve`), such as the process shells run in threads of one
    Python process (`lifecycle.run_process` with a transport factory).

    Deliveries keep their order; a handler runs on the bus's thread, never
    under the bus's lock. `start` starts the thread, `close` stops it once
    every queued delivery is made; `pump` is not for this bus.
    """

    def __init__(self) -> None:
        super().__init__()
        self._lock = threading.RLock()
        self._wake = threading.Condition(self._lock)
        self._thread: threading.Thread | None = None
        self._stopping = False
        self.failure: BaseException | None = None  # what a handler raised, which stops the bus

    def start(self) -> ThreadedBus:
        with self._lock:
            if self._thread is not None:
                raise RuntimeError("the bus's thread is already started")
            self._thread = threading.Thread(target=self._deliver, name="threaded-bus", daemon=True)
        self._thread.start()
        return self

    def close(self, timeout: float = 5.0) -> None:
        """Make what is queued, then stop the thread (at most `timeout` seconds)."""
        with self._lock:
            self._stopping = True
            self._wake.notify()
        if self._thread is not None:
            self._thread.join(timeout)

    def pump(self, limit: int = 10_000_000) -> int:
        raise RuntimeError("a ThreadedBus delivers on its own thread: start() it instead of pumping")

    def _deliver(self) -> None:
        while True:
            with self._lock:
                while not self._queue and not self._stopping:
                    self._wake.wait()
                if not self._queue:
                    return
                handler, key, payload = self._queue.popleft()
            try:
                handler(key, payload)
            except BaseException as exc:  # a handler's bug: kept, and nothing more is delivered
                self.failure = exc
                return

    def _locked(self, closer: _Closer) -> _Closer:
        def close() -> None:
            with self._lock:
                closer.close()
                self._wake.notify()

        return _Closer(close)

    def _put(self, origin: MemoryTransport, key: str, payload: bytes) -> None:
        with self._lock:
            super()._put(origin, key, payload)
            self._wake.notify()

    def _subscribe(
        self, owner: MemoryTransport, key_expr: str, handler: Handler, remote_only: bool
    ) -> _Closer:
        with self._lock:
            return self._locked(super()._subscribe(owner, key_expr, handler, remote_only))

    def _follow(self, key_expr: str, handler: PresenceHandler) -> _Closer:
        with self._lock:
            closer = self._locked(super()._follow(key_expr, handler))
            self._wake.notify()
            return closer

    def _token(self, key: str) -> _Closer:
        with self._lock:
            closer = self._locked(super()._token(key))
            self._wake.notify()
            return closer

    def _queryable(self, key: str, answer: Answer) -> _Closer:
        with self._lock:
            return self._locked(super()._queryable(key, answer))

    def _get(self, key: str, payload: bytes) -> list[bytes]:
        with self._lock:
            answers = [answer for qkey, answer in self._queryables if qkey == key]
        return [reply for answer in answers for reply in answer(payload)]  # outside the lock, as a query
