"""The monitor's bound on Events: how many each source may log, and how large.

One token bucket per source (a burst, then a rate a second; the services'
grow with N, an agent's is small), Events over `EVENT_BYTES` refused
unread, and only the swarm's own sources (the services and agents 0..N-1):
an unbounded stream would fill the disk. What it refuses is counted by
source and reason and said in a summary at most every `SUMMARY_S` seconds
and at the end. It reads no clock and touches no network.
docs/deployment.md, "The security model".
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

EVENT_BYTES = 2048  # an Event larger than this, encoded, is refused unread at the monitor
SUMMARY_S = 5.0  # seconds between two summaries of what was refused
SERVICES = ("world", "hub", "up", "fault")


@dataclass(frozen=True, slots=True)
class Bucket:
    """A source's allowance: `burst` Events at once, then `rate` a second."""

    burst: float
    rate: float


def allowance(source: str, n_agents: int) -> Bucket:
    """The bucket of a source of a swarm of `n_agents` agents."""
    if source.startswith("agent/"):
        return Bucket(20.0, 2.0)
    return Bucket(200.0 + 4.0 * n_agents, 50.0 + n_agents)


@dataclass
class _Tokens:
    bucket: Bucket
    tokens: float
    at: float


@dataclass
class EventGate:
    """Per-source token buckets on the Events a monitor logs (the module's header)."""

    n_agents: int
    tokens: dict[str, _Tokens] = field(default_factory=dict)
    dropped: dict[str, Counter[str]] = field(default_factory=dict)  # source -> reason -> Events, in all
    since: Counter[str] = field(default_factory=Counter)  # "source reason" -> Events since the last summary
    last_summary: float | None = None  # when the last summary was made
    first_drop: float = 0.0  # when the first Event since the last summary was refused

    def source_known(self, source: str) -> bool:
        """Whether `source` can be one of this swarm's: a service, or an agent 0..N-1."""
        if source.startswith("agent/"):
            return source[6:].isdigit() and int(source[6:]) < self.n_agents
        return source in SERVICES

    def admit(self, source: str, size: int, now: float) -> bool:
        """Whether an Event of `source`, `size` bytes encoded, may be logged at `now`; counted if not."""
        if size > EVENT_BYTES:
            self._drop(source, "size", now)
            return False
        t = self.tokens.get(source)
        if t is None:
            bucket = allowance(source, self.n_agents)
            t = self.tokens[source] = _Tokens(bucket, bucket.burst, now)
        t.tokens = min(t.bucket.burst, t.tokens + max(now - t.at, 0.0) * t.bucket.rate)
        t.at = now
        if t.tokens < 1.0:
            self._drop(source, "rate", now)
            return False
        t.tokens -= 1.0
        return True

    def _drop(self, source: str, reason: str, now: float) -> None:
        if not self.since:
            self.first_drop = now
        self.dropped.setdefault(source, Counter())[reason] += 1
        self.since[f"{source} {reason}"] += 1

    def due(self) -> float | None:
        """When the next summary is due, or None when nothing was refused since the last."""
        if not self.since:
            return None
        return -float("inf") if self.last_summary is None else self.last_summary + SUMMARY_S

    def summary(self, now: float) -> dict[str, int | float | str | bool] | None:
        """The detail of an `events_dropped` event for what was refused since
        the last summary (None: nothing), and the count starts again."""
        if not self.since:
            return None
        total = sum(self.since.values())
        top = ", ".join(f"{what} {n}" for what, n in self.since.most_common(8))
        more = len(self.since) - 8
        detail: dict[str, int | float | str | bool] = {
            "dropped": total,
            "rate": sum(n for what, n in self.since.items() if what.endswith(" rate")),
            "size": sum(n for what, n in self.since.items() if what.endswith(" size")),
            "by": (top + (f", {more} more" if more > 0 else ""))[:200],
            "seconds": round(max(now - self.first_drop, 0.0), 3),  # from the first of them
        }
        self.since = Counter()
        self.last_summary = now
        return detail

    def totals(self) -> dict[str, dict[str, int]]:
        """Every Event refused, by source and reason (the end record's ``events_dropped``)."""
        return {source: dict(c) for source, c in sorted(self.dropped.items())}
