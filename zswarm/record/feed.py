"""A swarm's observer traffic, queued for the main thread.

This module owns how a recorder or a Foxglove server listens to a running
swarm: it subscribes to the world's Ticks, the Stats and the Events (or,
with `everything`, to every key of the swarm) and follows the liveliness
tokens, and each sample's callback only appends (key, payload, wall time
in ns) to a queue. The main thread decodes and writes: a callback that did
the work would hold up the router's queue (the Tick travels with blocking
congestion control), and so the world. docs/monitoring.md, "Recording and replay".
"""

from __future__ import annotations

import queue
import time
from dataclasses import dataclass

from zswarm import wire
from zswarm.net.transport import Transport


@dataclass(frozen=True, slots=True)
class Sample:
    key: str
    raw: bytes | None  # None: a liveliness change
    present: bool
    ns: int  # Unix time of receipt, in nanoseconds


class Feed:
    def __init__(self, transport: Transport, swarm: str, everything: bool = False) -> None:
        keys = wire.Keys(swarm)
        self.queue: queue.SimpleQueue[Sample] = queue.SimpleQueue()
        put, now = self.queue.put, time.time_ns

        def on_sample(key: str, raw: bytes) -> None:
            put(Sample(key, raw, True, now()))

        def on_token(key: str, present: bool) -> None:
            put(Sample(key, None, present, now()))

        if everything:
            transport.subscribe(f"{keys.root}/**", on_sample)
        else:
            for expr in (keys.tick, keys.all_agent_stats, keys.hub_stats, keys.all_events):
                transport.subscribe(expr, on_sample)
        transport.follow(keys.all_alive, on_token)

    def get(self, timeout: float) -> Sample | None:
        try:
            return self.queue.get(timeout=timeout) if timeout > 0 else self.queue.get_nowait()
        except queue.Empty:
            return None
