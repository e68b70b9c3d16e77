"""The world's history of recent ticks, and its answers to HistoryQuery.

This module owns the bounded store of the Ticks the world published, kept
as the exact bytes that went out, and the answer to a query for a range of
them (`wire.HistoryQuery` in, `wire.History` replies out, docs/wire.md).
The world's driver puts a `RecordingPublisher` in front of its tick
publisher, so every Tick published is kept with no second encoding, and
answers queries on `Keys.history` from a transport thread: the store has
a lock of its own and never takes the world's.
"""

from __future__ import annotations

import threading
from collections import deque

from zswarm import wire
from zswarm.net.transport import Publisher

# 60 s at 100 ticks/s: a monitor restarted within a minute fills its gap.
HISTORY_TICKS = 6000


class TickHistory:
    def __init__(self, bound: int = HISTORY_TICKS) -> None:
        self.ticks: deque[tuple[int, bytes]] = deque(maxlen=bound)
        self.lock = threading.Lock()

    def record(self, raw: bytes) -> None:
        """Keep an encoded Tick; one of a tick already kept (a resumed world's
        first) is kept once."""
        t = wire.tick_number(raw)
        with self.lock:
            if self.ticks and t <= self.ticks[-1][0]:
                return
            self.ticks.append((t, raw))

    def answer(self, payload: bytes) -> list[bytes]:
        """The History replies to a query; none to a malformed one."""
        try:
            q = wire.decode_history_query(payload)
        except wire.WireError:
            return []
        with self.lock:
            held = list(self.ticks)  # a copy under the lock; the rest outside it
        first, last = (held[0][0], held[-1][0]) if held else (-1, -1)
        asked = [raw for t, raw in held if q.first <= t <= q.last]
        return [r.encode() for r in wire.history_replies(first, last, asked)]


class RecordingPublisher:
    """The tick publisher, keeping each Tick it puts in the history."""

    def __init__(self, inner: Publisher, history: TickHistory) -> None:
        self.inner, self.history = inner, history

    def put(self, payload: bytes) -> None:
        self.history.record(payload)
        self.inner.put(payload)
