"""A process's refused-message counters, reported on its stats key.

This module owns when a process reports its `wire.Drops` (every
`--stats-period` seconds, as a `wire.Stats`) and when it says so in its
log (only when they grew since the last report), and how a reader of the
swarm gathers those reports (`SwarmRefusals`). It reads no clock: the
logic that holds it passes the time. docs/wire.md, "Validation and the
refusal counters".
"""

from __future__ import annotations

import argparse
from collections import Counter

from zswarm import wire
from zswarm.net.transport import LOG, Note, Out
from zswarm.params import ParamError


def add_stats_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--stats-period", type=float, default=1.0, help="seconds between counter reports")


def check_stats_period(args: argparse.Namespace) -> None:
    if not 0.05 <= args.stats_period <= 3600:
        raise ParamError(f"--stats-period={args.stats_period} is not allowed: seconds in [0.05, 3600]")


class CounterReport:
    """`drops` on `key` every `period` seconds from `now`, and once more at
    the run's `last_tick`; a log line when they grew."""

    def __init__(self, source: str, key: str, drops: wire.Drops, period: float, now: float,
                 last_tick: int) -> None:  # fmt: skip
        self.source, self.key, self.drops, self.period = source, key, drops, period
        self.last_tick = last_tick
        self.due = now + period  # the next report
        self._logged = 0

    def report(self, now: float, t: int, final: bool = False) -> list[Out]:
        """What to publish at `now` (nothing before the report is due, unless
        `final`); t: the newest tick seen."""
        if now < self.due and not final:
            return []
        self.due = now + self.period
        out: list[Out] = [(self.key, wire.Stats(self.source, t, self.drops.as_dict()))]
        if self.drops.total() != self._logged:
            self._logged = self.drops.total()
            out.append(
                (LOG, Note(f"refused or partial so far: {self.drops.as_dict()}; last: {self.drops.last}"))
            )
        return out

    def at_tick(self, now: float, t: int) -> list[Out]:
        """With the message of tick t, the report at once if t is the run's
        last: the monitor's end record takes the newest report, not one a
        period old."""
        return self.report(now, t, final=True) if t == self.last_tick else []


class SwarmRefusals:
    """What a reader of the swarm (the monitor, the dashboard, a recording)
    knows of refused messages: its own counters, and the newest the hub and
    each agent reported on their stats keys. A Stats it cannot trust is
    counted in its own."""

    def __init__(self, keys: wire.Keys, own: wire.Drops, own_name: str) -> None:
        self.keys, self.own, self.own_name = keys, own, own_name
        self.agents: dict[str, dict[str, int]] = {}
        self.hub: dict[str, int] = {}

    def on_stats(self, key: str, raw: bytes) -> None:
        try:
            stats = wire.decode_stats(raw, self.keys.stats_source(key))
        except wire.WireError as err:
            self.own.add(err)
            return
        if stats.source == "hub":
            self.hub = stats.dropped
        else:
            self.agents[stats.source] = stats.dropped

    def by_process(self, world: dict[str, int]) -> dict[str, dict[str, int]]:
        """Refused messages by process and reason (the agents' summed), as the monitor's log has them."""
        agents: Counter[str] = Counter()
        for counts in self.agents.values():
            agents.update(counts)
        out = {"world": world, "agents": dict(agents), "hub": self.hub, self.own_name: self.own.as_dict()}
        return {k: dict(v) for k, v in out.items() if v}
