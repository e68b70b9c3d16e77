"""Frames from wire payloads: what a live swarm or a recording says, tick by tick.

This module owns how the messages a swarm publishes for its observers
(the world's Tick, the Stats of agents and hub, Events) become dashboard
frames (`zswarm.dash.frames.Frame`): the running Xi and Theta of each Tick,
the late ticks so far, the refused messages by process and reason, and the
events since the previous frame. The recorder, the Foxglove server and the
replay all use it, so a replay computes every frame the way the live run
did. It reads no clock and touches no network. docs/monitoring.md,
"Recording and replay".
"""

from __future__ import annotations

from typing import Any

from zswarm import wire
from zswarm.dash.frames import Frame, frame_of_tick
from zswarm.inspect.decode import message_name
from zswarm.net.counters import SwarmRefusals
from zswarm.params import Params
from zswarm.record.scene import event_record


class FrameBuilder:
    """Feed it payloads in arrival order; each valid Tick gives a frame."""

    def __init__(self, params: Params, swarm: str) -> None:
        self.params = params
        self.keys = wire.Keys(swarm)
        self.drops = wire.Drops()  # what this reader refused
        self.refusals = SwarmRefusals(self.keys, self.drops, "reader")
        self.late_ticks = 0
        self.ticks = 0
        self.final = False
        self.last: Frame | None = None
        self._events: list[dict[str, Any]] = []

    def feed(self, key: str, raw: bytes, wall: float) -> Frame | None:
        """One payload; the frame it completes (a Tick's) or None."""
        kind = message_name(key)
        if kind == "Tick" and key == self.keys.tick:
            return self.tick(raw, wall)
        if kind == "Stats":
            self.refusals.on_stats(key, raw)
        elif kind == "Event":
            self.event(key, raw)
        return None

    def tick(self, raw: bytes, wall: float) -> Frame | None:
        p = self.params
        try:
            tick = wire.decode_tick(raw, p.arena, p.n_agents, p.n_targets)
        except wire.WireError as err:
            self.drops.add(err)
            return None
        self.ticks += 1
        if tick.late:
            self.late_ticks += 1
        self.final = self.final or tick.final
        events, self._events = tuple(self._events), []
        self.last = frame_of_tick(
            tick, arena=p.arena, rho=p.radius, n_agents=p.n_agents, n_targets=p.n_targets, wall=wall,
            late=self.late_ticks, dropped=self.refusals.by_process(tick.dropped), events=events,
        )  # fmt: skip
        return self.last

    def event(self, key: str, raw: bytes) -> wire.Event | None:
        try:
            event = wire.decode_event(raw, self.keys.event_source(key))
        except wire.WireError as err:
            self.drops.add(err)
            return None
        self._events.append(event_record(event))
        return event
