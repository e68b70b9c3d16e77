"""The hub's process logic: each tick's agent states in, one Bundle out.

Per tick the world's Roster(t) names the agents; the hub waits for their
State(t), at most `Roster.wait` seconds, then publishes Bundle(t). It runs
no strategy, and validates every State as an agent would, the plausibility
checks included (`zswarm.security.plausible`, which agents reading the
bundle cannot run); a State's attestation travels in the bundle unchanged.
It reads no clock and touches no network (`hub_node` wires it).
docs/runtime.md, "The hub" and "Membership and clocks"; docs/faults.md,
"What is exact in lockstep".
"""

from __future__ import annotations

import math

from zswarm import wire
from zswarm.net.counters import CounterReport
from zswarm.net.gather import StateStore, overslept
from zswarm.net.quarantine import Refusals
from zswarm.net.transport import Out
from zswarm.params import Params
from zswarm.security.plausible import Plausibility

NOTHING: list[Out] = []  # returned, never changed


class HubLogic:
    def __init__(self, params: Params, keys: wire.Keys, now: float, stats_period: float = 1.0,
                 wall_offset: float = 0.0, authenticated: bool = False) -> None:  # fmt: skip
        """`authenticated`: as AgentLogic's (quarantine.Refusals)."""
        self.params = params
        self.keys = keys
        self.wall_offset = wall_offset  # Unix time minus the logic's clock, for Event.wall
        self.event_key = keys.event("hub")
        self.world_gone = False  # the world's token left: the wait does not run
        self.drops = wire.Drops()
        self.store = StateStore()
        self.roster: wire.Roster | None = None  # the tick being gathered, until its bundle is out
        self.deadline = math.inf
        self.bundles = 0
        self.counters = CounterReport("hub", keys.hub_stats, self.drops, stats_period, now, params.steps - 1)
        self.plausible = Plausibility(params)
        self.refusals = Refusals(self.drops, self.store, keys.event("hub"), wall_offset, lambda: self.store.t,
                                 authenticated=authenticated)  # fmt: skip
        self.done = False  # the hub serves until it is stopped

    def on_roster(self, key: str, raw: bytes, now: float) -> list[Out]:
        try:
            roster = wire.decode_roster(raw, self.params.n_agents)
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        # Any other tick than the one being gathered: the next tick, or a
        # restarted world's first. (A forged one costs one tick: the world's
        # next Roster replaces it.)
        if roster.t != self.store.t:
            if roster.t < self.store.t:
                self.plausible.forget()  # a restarted world: its agents' poses start afresh
            self.store.begin(roster.t)
            self.refusals.refresh(now)
        elif not roster.lockstep:
            return NOTHING  # real time: the world sends each Roster once
        # A new tick, or lockstep's same Roster(t) again: the roster to wait
        # for (smaller when an agent left), the wait from now, and the bundle
        # (again) once whole.
        self.roster = roster
        self.deadline = math.inf if roster.lockstep and self.world_gone else now + roster.wait
        return self._complete(now)

    def on_state(self, key: str, raw: bytes, now: float) -> list[Out]:
        # A state may come before its tick's Roster: the StateStore keeps a
        # few ticks ahead, and the Roster's tick then finds it there.
        try:
            sender = self.keys.agent_id(key, "state")
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        state, complete = lambda: self._state(raw, sender, now), lambda _: self._complete(now)
        return self.refusals.take(sender, now, state, complete)

    def _state(self, raw: bytes, sender: int, now: float) -> None:
        p = self.params
        self.refusals.accept(wire.decode_state(raw, sender, p.arena, p.n_agents), self.plausible, now)

    def on_alive(self, key: str, present: bool, now: float) -> list[Out]:
        try:
            self.store.presence(self.keys.agent_id(key, "alive"), present)
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        return self._complete(now)  # real time: a departure may complete the tick

    def on_world(self, key: str, present: bool, now: float) -> list[Out]:
        """The world's token: while it is gone (the world or the router is
        down) the lockstep wait does not run; when it is back it starts again."""
        self.world_gone = not present
        if self.roster is not None and self.roster.lockstep:
            self.deadline = now + self.roster.wait if present else math.inf
        return NOTHING

    def wake_at(self) -> float:
        due = self.counters.due
        return min(due, self.deadline) if self.roster is not None else due

    def on_time(self, now: float) -> list[Out]:
        out: list[Out] = []
        if self.roster is not None and now >= self.deadline:
            if self.roster.lockstep and overslept(now, self.deadline):
                self.deadline = now + self.roster.wait  # the hub was stopped: its queue first
            else:
                out += self._bundle_out(now)
        report = self.counters.report(now, self.store.t)
        return out + report if report else out

    def _complete(self, now: float) -> list[Out]:
        """The bundle as soon as every awaited state is in."""
        if self.roster is None or self.missing():
            return NOTHING
        return [(self.keys.hub_states, self.bundle()), *self.counters.at_tick(now, self.store.t)]

    def _bundle_out(self, now: float) -> list[Out]:
        """The bundle at the end of the wait: in lockstep, with the Event of a partial one."""
        roster = self.roster
        assert roster is not None
        missing = self.missing() if roster.lockstep else 0
        out: list[Out] = [(self.keys.hub_states, self.bundle())]
        if missing:
            why = (
                f"the hub sent the bundle of tick {roster.t} at its freeze timeout without {missing} state(s)"
            )
            detail: dict[str, int | float | str | bool] = {
                "missing": missing, "exact": False, "may_differ_from": roster.t, "why": why,
            }  # fmt: skip
            wall = max(now + self.wall_offset, 0.0)
            out.append((self.event_key, wire.Event(roster.t, wall, "hub", "partial_bundle", "hub", detail)))
        return out + self.counters.at_tick(now, self.store.t)

    def missing(self) -> int:
        """Roster states not here (in real time, of agents not known to have left)."""
        assert self.roster is not None
        return self.store.missing(self.roster.ids, excuse_gone=not self.roster.lockstep)

    def bundle(self) -> wire.Bundle:
        """Bundle of the tick being gathered; the hub then waits for the next Roster."""
        roster = self.roster
        assert roster is not None
        self.roster = None
        self.deadline = math.inf
        self.bundles += 1
        missing = self.store.missing(roster.ids, excuse_gone=False) if roster.lockstep else 0
        if missing:
            self.drops.partial(f"bundle of tick {roster.t} without {missing} state(s)")
        return wire.Bundle.of(roster.t, self.store.gathered(roster.ids, roster.lockstep))
