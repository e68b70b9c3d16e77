"""Second writers of a key on an open swarm, named in an event (docs/deployment.md, "The security model").

On an open swarm anyone may write any key, and a forgery that passes every
check cannot be told from the message it imitates; but it can be told from
a second message: each key's one writer sends one message a tick (sent
again unchanged when asked). `SecondWriters` keeps, per subject, what the
newest tick's message said, and says when another of that tick says
something else: a `second_writer` event, at most once a `PERIOD` a subject.
It changes nothing the reader decides. It reads no clock and touches no network.
"""

from __future__ import annotations

from zswarm import wire
from zswarm.net.transport import Out

PERIOD = 10.0  # seconds between two events naming the same subject


class SecondWriters:
    def __init__(self, source: str, event_key: str, wall_offset: float, period: float = PERIOD) -> None:
        self.source, self.event_key = source, event_key
        self.wall_offset, self.period = wall_offset, period
        self.seen: dict[str, tuple[int, object]] = {}  # subject -> (newest tick, what it said)
        self.named: dict[str, float] = {}  # subject -> when it was last named

    def check(self, subject: str, kind: str, t: int, said: object, now: float) -> list[Out]:
        """`subject`'s message `kind` of tick t, `said` what matters of it: a
        `second_writer` event when another of tick t said something else."""
        seen = self.seen.get(subject)
        if seen is None or t > seen[0]:
            self.seen[subject] = (t, said)
            return []
        if t < seen[0] or said == seen[1]:
            return []
        last = self.named.get(subject)
        if last is not None and now < last + self.period:
            return []
        self.named[subject] = now
        why = f"{subject}'s {kind}({t}) came from a second writer: two differ"
        detail: dict[str, int | float | str | bool] = {"message": kind, "seconds": self.period, "why": why}
        wall = max(now + self.wall_offset, 0.0)
        return [(self.event_key, wire.Event(t, wall, self.source, "second_writer", subject, detail))]


def state_said(st: wire.State) -> tuple[object, ...]:
    """What a State says: what two writers of one tick's State may differ in."""
    return (st.x, st.a_r, st.s, st.own, st.offer, st.origin, st.proof)
