"""The live frame source: a running swarm read through Zenoh, without slowing it.

`LiveView` is a plain object that takes raw messages (the world's Ticks,
Stats, Events, the selected agents' States, the hub's Bundles) and makes
frames of them, reading no clock and touching no network; `LiveSource`
feeds it from a Zenoh session through ring channels, drained on its own
thread. docs/monitoring.md, "Dashboard" (How it reads the swarm, and why it
does not slow it).
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable, Iterable
from typing import Any

import msgpack
import numpy as np

from zswarm import wire
from zswarm.core import agents as core_agents
from zswarm.dash.frames import Frame, frame_of_tick, nearest
from zswarm.net.counters import SwarmRefusals
from zswarm.params import Params

MAX_SELECTED = 8  # agents whose detail is read at once (each costs one State a tick)
POLL = 0.05  # seconds between drains of the rings: frames at up to 20 Hz
TICK_RING = 1024  # ticks held between drains; beyond, late ticks go uncounted
EVENT_RING = 4096


def _memory(p: tuple[float, float, int]) -> list[float | int] | None:
    return None if p[2] == wire.NONE_STAMP else [p[0], p[1], p[2]]


# A Tick this far behind the newest is of a world started again, not one
# that overtook another (a world publishes from two threads).
RESTART_BACK = 16
KEEP = 8  # ticks of States and Bundles held for the frame that comes later


def _keep(held: dict[int, Any], t: int, value: Any) -> None:
    held[t] = value
    if len(held) > KEEP:
        del held[min(held)]


class LiveView:
    """Frames of a swarm from its raw messages (no clock, no network)."""

    def __init__(self, params: Params, keys: wire.Keys) -> None:
        self.params = params
        self.keys = keys
        self.drops = wire.Drops()
        self.late_ticks = 0
        self.newest_t = -1  # the newest tick counted
        self.unseen_ticks = 0  # ticks that went by between drains (late ones among them uncounted)
        self.tick_raw: bytes | None = None
        self.tick_wall = 0.0
        self.refusals = SwarmRefusals(keys, self.drops, "dashboard")
        self.events: list[dict[str, Any]] = []
        # The selected agents' recent States and the hub's recent Bundles, by
        # tick: the world publishes a Tick after the next tick's Obs, so
        # the States of tick t + 1 are out before the Tick of t.
        self.states: dict[int, dict[int, wire.State]] = {}
        self.bundles: dict[int, wire.Bundle] = {}
        self.selected: tuple[int, ...] = ()

    # ---- messages in

    def on_tick(self, raw: bytes, wall: float) -> None:
        """Count a late tick; keep the newest to decode."""
        try:
            m = msgpack.unpackb(raw) if len(raw) <= wire.MAX_BYTES else None
        except Exception:  # msgpack raises several unrelated types on garbage
            m = None
        if not (type(m) is list and len(m) == 17 and type(m[2]) is int and type(m[12]) is list):
            self.drops.add(wire.WireError("decode", "a Tick that is not a Tick array"))
            return
        t = m[2]
        if t < self.newest_t - RESTART_BACK:  # a world started again from tick 0
            self.late_ticks, self.newest_t = 0, -1
        if t > self.newest_t:
            self.unseen_ticks += max(t - self.newest_t - 1, 0) if self.newest_t >= 0 else 0
            self.newest_t = t
            self.late_ticks += bool(m[12])
            self.tick_raw, self.tick_wall = raw, wall

    def on_stats(self, key: str, raw: bytes) -> None:
        self.refusals.on_stats(key, raw)

    def on_event(self, key: str, raw: bytes) -> None:
        """An Event, as the run log's record (event, t, wall, source, subject, detail)."""
        try:
            ev = wire.decode_event(raw, self.keys.event_source(key))
        except wire.WireError as err:
            self.drops.add(err)
            return
        t = ev.t if ev.t >= 0 else None
        self.events.append({"event": ev.kind, "t": t, "wall": ev.wall, "source": ev.source,
                            "subject": ev.subject, "detail": dict(ev.detail)})  # fmt: skip

    def on_state(self, key: str, raw: bytes) -> None:
        p = self.params
        try:
            st = wire.decode_state(raw, self.keys.agent_id(key, "state"), p.arena, p.n_agents)
        except wire.WireError as err:
            self.drops.add(err)
            return
        if st.id in self.selected:
            _keep(self.states.setdefault(st.id, {}), st.t, st)

    def on_bundle(self, raw: bytes) -> None:
        p = self.params
        try:
            b = wire.decode_bundle(raw, p.arena, p.n_agents)
        except wire.WireError as err:
            self.drops.add(err)
            return
        _keep(self.bundles, b.t, b)

    def select(self, ids: Iterable[int]) -> tuple[int, ...]:
        """The agents whose detail to read (at most MAX_SELECTED, valid ids only)."""
        chosen = sorted({i for i in ids if 0 <= i < self.params.n_agents})[:MAX_SELECTED]
        self.selected = tuple(chosen)
        self.states = {i: s for i, s in self.states.items() if i in self.selected}
        if not self.selected:
            self.bundles.clear()
        return self.selected

    # ---- frames out

    def frame(self) -> Frame | None:
        """The frame of the newest tick not yet made into one, with the
        events since the last frame; None when no new tick came."""
        raw, self.tick_raw = self.tick_raw, None
        if raw is None:
            return None
        p = self.params
        try:
            tick = wire.decode_tick(raw, p.arena, p.n_agents, p.n_targets)
        except wire.WireError as err:
            self.drops.add(err)
            return None
        events, self.events = tuple(self.events), []
        return frame_of_tick(
            tick, arena=p.arena, rho=p.radius, n_agents=p.n_agents, n_targets=p.n_targets,
            wall=self.tick_wall, late=self.late_ticks, dropped=self.refusals.by_process(tick.dropped),
            events=events, agents=self.details(tick.t),
        )  # fmt: skip

    def details(self, t: int) -> dict[int, dict[str, Any]]:
        """The selected agents' detail at tick t (or their newest State before it)."""
        out = {}
        for i in self.selected:
            held = self.states.get(i, {})
            before = [u for u in held if u <= t]
            if before:
                out[i] = self.detail(held[max(before)])
        return out

    def detail(self, st: wire.State) -> dict[str, Any]:
        """What the page shows of a selected agent: its memory (own
        sighting), what it offers, and, given the hub's Bundle of the same
        tick, its neighbours and attraction point (docs/strategy.md, Step 5)."""
        out: dict[str, Any] = {"t": st.t, "a_r": st.a_r, "own": _memory(st.own), "offer": _memory(st.offer)}
        b = self.bundles.get(st.t)
        if b is None or st.id not in b.ids:
            return out
        rows = b.rows
        xs = [
            (st.x[0], st.x[1]) if i == st.id else (rows[4 * q], rows[4 * q + 1]) for q, i in enumerate(b.ids)
        ]
        nbrs = nearest(b.ids, xs, st.id, self.params.k, f"tick {b.t}")
        index = {i: q for q, i in enumerate(b.ids)}
        nbr_p = np.array([[[rows[4 * index[j] + 2], rows[4 * index[j] + 3]] for j in nbrs]]).reshape(1, -1, 2)
        nbr_t = np.array([[b.offer_t[index[j]] for j in nbrs]], dtype=np.int64).reshape(1, -1)
        att = core_agents.attraction(
            np.array([[st.offer[0], st.offer[1]]]), np.array([st.offer[2]], dtype=np.int64),
            np.array([st.own[2]], dtype=np.int64), nbr_p, nbr_t, st.t, self.params,
        )  # fmt: skip
        stamp = int(att.stamp[0])
        out["neighbours"] = list(nbrs)
        out["attraction"] = (
            None if stamp == wire.NONE_STAMP else [float(att.p[0, 0]), float(att.p[0, 1]), stamp]
        )
        return out


class LiveSource:
    """Frames of a running swarm, read from its Zenoh session with ring channels.

    `session` is an open zenoh.Session (the caller closes it, after `close`).
    """

    def __init__(self, session: Any, keys: wire.Keys, params: Params,
                 clock: Callable[[], float], poll: float = POLL) -> None:  # fmt: skip
        import zenoh

        self._zenoh = zenoh
        self.session = session
        self.view = LiveView(params, keys)
        self.clock = clock
        self.poll = poll
        ring = zenoh.handlers.RingChannel
        self._ticks = session.declare_subscriber(keys.tick, ring(TICK_RING))
        self._events = session.declare_subscriber(keys.all_events, ring(EVENT_RING))
        self._stats = session.declare_subscriber(keys.all_agent_stats, ring(4 * params.n_agents + 16))
        self._hub_stats = session.declare_subscriber(keys.hub_stats, ring(4))
        self._states: dict[int, Any] = {}
        self._bundle: Any = None
        self.keys = keys

    def select(self, ids: Iterable[int]) -> tuple[int, ...]:
        """Read the detail of these agents (their States, and the hub's Bundles) from now on."""
        chosen = self.view.select(ids)
        ring = self._zenoh.handlers.RingChannel
        for i in list(self._states):
            if i not in chosen:
                self._states.pop(i).undeclare()
        for i in chosen:
            if i not in self._states:
                self._states[i] = self.session.declare_subscriber(self.keys.state(i), ring(8))
        if chosen and self._bundle is None:
            self._bundle = self.session.declare_subscriber(self.keys.hub_states, ring(8))
        elif not chosen and self._bundle is not None:
            self._bundle.undeclare()
            self._bundle = None
        return chosen

    def drain(self) -> Frame | None:
        """Everything the rings hold, into the view; the frame of the newest tick, if any came."""
        v = self.view
        wall = self.clock()
        while (s := self._ticks.try_recv()) is not None:
            v.on_tick(s.payload.to_bytes(), wall)
        for sub in (self._stats, self._hub_stats):
            while (s := sub.try_recv()) is not None:
                v.on_stats(str(s.key_expr), s.payload.to_bytes())
        while (s := self._events.try_recv()) is not None:
            v.on_event(str(s.key_expr), s.payload.to_bytes())
        for sub in self._states.values():
            while (s := sub.try_recv()) is not None:
                v.on_state(str(s.key_expr), s.payload.to_bytes())
        if self._bundle is not None:
            while (s := self._bundle.try_recv()) is not None:
                v.on_bundle(s.payload.to_bytes())
        return v.frame()

    async def frames(self) -> AsyncIterator[Frame]:
        while True:
            f = self.drain()
            if f is not None:
                yield f
            await asyncio.sleep(self.poll)

    def close(self) -> None:
        """Undeclare every subscriber (before the session closes)."""
        subs = [self._ticks, self._events, self._stats, self._hub_stats, *self._states.values()]
        if self._bundle is not None:
            subs.append(self._bundle)
        for sub in reversed(subs):
            try:
                sub.undeclare()
            except Exception:  # a session closing under it
                continue
        self._states.clear()
        self._bundle = None
