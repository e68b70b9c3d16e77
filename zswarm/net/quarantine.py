"""Sources refused again and again, set aside for a while (docs/deployment.md, Security).

This module owns when an agent (as a source of States, read by another
agent or the hub) is quarantined: after `AFTER` of its messages in a row
were refused, for `PERIOD` seconds. Meanwhile its messages are dropped
unread (counted `quarantined`) and nobody waits for its state, and the
reader says so once in a `quarantine` event naming the source; a message
accepted from it ends the count of refusals in a row. It reads no clock
and touches no network: the logic that holds it passes the time.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from zswarm import wire
from zswarm.net.gather import StateStore
from zswarm.net.transport import Out
from zswarm.net.writers import SecondWriters, state_said

if TYPE_CHECKING:
    from zswarm.security.plausible import Plausibility

NOTHING: list[Out] = []  # returned, never changed

AFTER = 5  # refusals in a row that quarantine a source
PERIOD = 10.0  # seconds a quarantine lasts


class Quarantine:
    def __init__(self, after: int = AFTER, period: float = PERIOD) -> None:
        self.after, self.period = after, period
        self.strikes: dict[int, int] = {}  # source -> refusals in a row
        self.until: dict[int, float] = {}  # quarantined source -> when it ends

    def held(self, i: int, now: float) -> bool:
        """Whether source i is quarantined at `now` (a quarantine over is lifted)."""
        end = self.until.get(i)
        if end is None:
            return False
        if now < end:
            return True
        del self.until[i]
        return False

    def refused(self, i: int, now: float) -> bool:
        """One more refusal of source i; True when it starts a quarantine."""
        n = self.strikes.get(i, 0) + 1
        if n < self.after:
            self.strikes[i] = n
            return False
        self.strikes.pop(i, None)
        self.until[i] = now + self.period
        return True

    def accepted(self, i: int) -> None:
        if self.strikes:
            self.strikes.pop(i, None)

    def current(self, now: float) -> set[int]:
        """The sources quarantined at `now`."""
        return {i for i in list(self.until) if self.held(i, now)}


class Refusals:
    """A reader's handling of one kind of message from many sources: each
    refusal counted (`drops`), the sender of a refused State absent from its
    tick at once (the handler says so to `store`), a source refused `AFTER`
    times in a row quarantined and named in one `quarantine` event on
    `event_key`, and its messages meanwhile dropped unread."""

    def __init__(self, drops: wire.Drops, store: StateStore, event_key: str, wall_offset: float,
                 tick: Callable[[], int], quarantine: Quarantine | None = None,
                 authenticated: bool = True) -> None:  # fmt: skip
        self.drops, self.store, self.event_key = drops, store, event_key
        self.wall_offset, self.tick = wall_offset, tick
        self.quarantine = quarantine or Quarantine()
        # Open (no login, no access control): anyone may write on agent i's
        # keys, so a refused message says nothing of agent i. Its real state is
        # still waited for and nobody is set aside (an outsider could silence
        # any agent, and the run would leave the simulator's); a source refused
        # AFTER times in a row is named in a `forged` event, once a PERIOD.
        # `forgers` keeps that count and that PERIOD apart from `quarantine`,
        # whose sources are set aside (`refresh`): here nobody may be.
        self.authenticated = authenticated
        self.forgers = Quarantine(self.quarantine.after, self.quarantine.period)
        self.source = event_key.split("/", 2)[2].rsplit("/", 1)[0]  # zswarm/<swarm>/<source>/event
        # Open: a second writer of a key is named (`writers`); where senders
        # log in only agent i writes agent i's keys.
        self.writers = None if authenticated else SecondWriters(self.source, event_key, wall_offset)
        self.said: list[Out] = []  # events of `accept`, returned by `take`

    def take(self, sender: int, now: float, handle: Callable[[], None],
             after: Callable[[float], list[Out]]) -> list[Out]:  # fmt: skip
        """`handle()` a message of `sender` (it raises WireError to refuse it),
        then what `after(now)` returns: the barrier may be complete."""
        out = self._take(sender, now, handle, after)
        if self.said:
            out, self.said = [*self.said, *out], []
        return out

    def accept(self, st: wire.State, plausible: Plausibility | None, now: float) -> None:
        """A decoded State into the store once `plausible` (if any) passes it;
        else, where senders log in, its sender absent from its tick at once."""
        if plausible is not None:
            try:
                plausible.check(st)
            except wire.WireError:
                if self.authenticated:  # its sender's own lie
                    self.store.refuse(st.id, st.t)
                raise
        if self.writers is not None:
            self.said += self.writers.check(f"agent/{st.id}", "State", st.t, state_said(st), now)
        self.store.add(st)

    def _take(self, sender: int, now: float, handle: Callable[[], None],
              after: Callable[[float], list[Out]]) -> list[Out]:  # fmt: skip
        q = self.quarantine
        if not self.authenticated:
            return self._open(sender, now, handle, after)
        if q.until and q.held(sender, now):
            self.drops.add(wire.WireError("quarantined", f"agent {sender} is quarantined"))
            return NOTHING
        try:
            handle()
        except wire.WireError as err:
            self.drops.add(err)
            if not q.refused(sender, now):
                return after(now)
            self.store.quarantined(q.current(now))
            return [self._event(sender, err, now), *after(now)]
        q.accepted(sender)
        return after(now)

    def _open(self, sender: int, now: float, handle: Callable[[], None],
              after: Callable[[float], list[Out]]) -> list[Out]:  # fmt: skip
        """`take` on an open swarm: refusals counted and named, nobody set aside."""
        q = self.forgers
        try:
            handle()
        except wire.WireError as err:
            self.drops.add(err)
            if q.held(sender, now) or not q.refused(sender, now):  # held: named this PERIOD already
                return NOTHING
            return [self._event(sender, err, now, "forged")]
        q.accepted(sender)
        return after(now)

    def refresh(self, now: float) -> None:
        """At a new tick: quarantines that are over are lifted (waited for again)."""
        if self.quarantine.until or self.store.set_aside:
            self.store.quarantined(self.quarantine.current(now))

    def _event(self, sender: int, err: wire.WireError, now: float, kind: str = "quarantine") -> Out:
        q = self.quarantine
        detail: dict[str, int | float | str | bool] = {
            "reason": err.reason, "refused": q.after, "seconds": q.period, "why": str(err)[:200],
        }  # fmt: skip
        wall = max(now + self.wall_offset, 0.0)
        event = wire.Event(self.tick(), wall, self.source, kind, f"agent/{sender}", detail)
        return (self.event_key, event)
