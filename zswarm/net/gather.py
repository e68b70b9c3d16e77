"""The States of recent ticks, as an agent reading directly or the hub gathers them.

This module owns which states are kept (a few ticks ahead, the newest of
each agent), which are refused (from too far ahead), who is known to have
left, whose state of a tick was refused (not waited for: absent at once)
or who is quarantined (`quarantine`), and how many of a roster's states
are still missing. It reads no clock and touches no network. Who has left
excuses a missing state only in real time: in lockstep only the world takes
an agent out of a tick's roster (docs/runtime.md, "Membership and clocks").
"""

from __future__ import annotations

from collections.abc import Iterable

from zswarm.wire import State, WireError

STALE_TICKS = 5  # real time: older states are of agents that stopped acting
FUTURE_TICKS = 4  # states this far ahead are kept (peers may see Obs first)
# Lockstep: a freeze timeout noticed this much after it fell means that the
# process itself was stopped (SIGSTOP, a suspended machine) while it ran
# out: what it waited for may be in its queue, so the wait starts again
# rather than deciding without it.
OVERSLEPT = 0.5


def overslept(now: float, deadline: float) -> bool:
    """Whether a lockstep freeze timeout that fell at `deadline` is seen only
    now because this process was stopped meanwhile (OVERSLEPT)."""
    return now > deadline + OVERSLEPT


class StateStore:
    """The States of recent ticks, as an agent reading directly or the hub gathers them.

    `by_tick` holds the states of the current tick and of a few ahead (a peer
    may see Obs(t) and publish State(t) before this process knows tick t);
    `newest` holds each agent's newest state, for the real-time clock.
    """

    def __init__(self, skip: int | None = None) -> None:
        self.skip = skip  # an agent's own id: its local copy is authoritative
        self.t = -1  # the tick being gathered (-1: none known yet)
        self.by_tick: dict[int, dict[int, State]] = {}
        self.newest: dict[int, State] = {}
        self.gone: set[int] = set()  # agents whose latest liveliness event is a departure
        # Agents whose state of a tick failed the checks: absent from that
        # tick at once (waiting for them until the deadline would let one
        # insider slow everyone); and the agents quarantined, absent from all.
        self.refused: dict[int, set[int]] = {}
        self.set_aside: frozenset[int] = frozenset()
        # What missing() found for the roster tuple `_waiting_for`, kept up to
        # date as states and departures come: asked after every state, it
        # would otherwise cost N^2 steps a tick (the hub's largest cost).
        self._waiting: set[int] | None = None
        self._waiting_for: tuple[int, ...] | None = None
        self._excused = True  # whether `_waiting` leaves out those known to have left

    def add(self, st: State) -> None:
        """Keep a state; one from further ahead than FUTURE_TICKS raises WireError('time')."""
        if st.id == self.skip:
            return
        if self.t >= 0 and st.t > self.t + FUTURE_TICKS:
            # As "newest" it would outrank every honest state of that agent to come.
            raise WireError("time", f"State of tick {st.t} while this node is at tick {self.t}")
        prev = self.newest.get(st.id)
        if prev is None or st.t >= prev.t:
            self.newest[st.id] = st
        if self.t <= st.t:
            self.by_tick.setdefault(st.t, {})[st.id] = st
            if st.t == self.t and self._waiting is not None:
                self._waiting.discard(st.id)
            if len(self.by_tick) > FUTURE_TICKS + 1:
                del self.by_tick[min(self.by_tick)]
                self._waiting = None

    def refuse(self, i: int, t: int) -> None:
        """Agent i's State(t) failed the checks: it is absent from tick t."""
        if i == self.skip or t < self.t:
            return
        if len(self.refused) > FUTURE_TICKS + 1 and t not in self.refused:
            return  # ticks ahead are bounded like the states kept
        self.refused.setdefault(t, set()).add(i)
        if t == self.t and self._waiting is not None:
            self._waiting.discard(i)

    def quarantined(self, ids: set[int]) -> None:
        """The agents quarantined now: absent from every tick while they are."""
        if ids != self.set_aside:
            self.set_aside = frozenset(ids)
            self._waiting = None

    def begin(self, t: int) -> None:
        """Gather for tick t from now on; forget older ticks.

        A tick before the current one means a restarted world: every state
        kept is of the old run and goes (who has left is still known).
        """
        if t < self.t:
            self.by_tick.clear()
            self.newest.clear()
        self.t = t
        self._waiting = None
        for old in [u for u in self.by_tick if u < t]:
            del self.by_tick[old]
        for old in [u for u in self.refused if u < t or u > t + FUTURE_TICKS]:
            del self.refused[old]

    def presence(self, i: int, present: bool) -> None:
        if present:
            self.gone.discard(i)
            self._waiting = None  # it may be waited for again
        else:
            self.gone.add(i)
            self.newest.pop(i, None)
            if self._waiting is not None and self._excused:
                self._waiting.discard(i)

    def missing(self, roster: Iterable[int], excuse_gone: bool = True) -> int:
        """Roster agents whose state of tick t is not here; with `excuse_gone`
        (real time) only those not known to have left.

        For a tuple (a message's roster, which cannot change) the answer is
        kept and updated; any other iterable is counted afresh.
        """
        if self._waiting is None or roster is not self._waiting_for or excuse_gone != self._excused:
            have, gone = self.by_tick.get(self.t, {}), self.gone if excuse_gone else ()
            self._waiting = {i for i in roster if i != self.skip and i not in have and i not in gone}
            self._waiting -= self.refused.get(self.t, set())
            self._waiting -= self.set_aside
            self._waiting_for = roster if type(roster) is tuple else None
            self._excused = excuse_gone
        return len(self._waiting)

    def gathered(self, roster: Iterable[int], lockstep: bool) -> list[State]:
        """Lockstep: the roster's states of tick t. Real time: the newest of each
        not known to have left (a state may come after its agent's departure), if recent."""
        if lockstep:
            have = self.by_tick.get(self.t, {})
            return [have[i] for i in roster if i in have]
        oldest = self.t - STALE_TICKS
        newest, gone = self.newest, self.gone
        return [st for i in roster if (st := newest.get(i)) is not None and st.t >= oldest and i not in gone]
