"""`zswarm report RUN_DIR`: the timeline of a run, drawn and measured.

It reads the run directory's `monitor.jsonl` (its last run), and
`params.toml` and `summary.json` when present, draws `timeline.png`
(matplotlib: zswarm[plots]) and prints, per fault, the time to detect and to
recover and Xi before, during and after it (`--json`). The definitions, and
the rules of `RULES`, who may report what (`REPORTED_BY`) and the bound
`MAX_FAULTS` are docs/faults.md, "zswarm report"; the work is linear in the
log. It touches nothing but the files it reads and the image it writes.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from bisect import bisect_left
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from zswarm.params import Params

WINDOW = 50  # ticks of the sliding window
TOLERANCE = 0.05  # of Xi: recovered once windowed Xi is back within this of Xi before
BANDS = {"fault_freeze": "fault_thaw", "fault_partition": "fault_heal"}  # a fault and its undoing
MAX_FAULTS = 10_000  # faults measured at most (the first in the log); the rest are counted only
# Who may report the kinds the report reads (the wire's EVENT_OWNERS says the
# same, tests/unit/test_event_owners.py holds them equal): an event of these
# kinds from any other source is left out. By kind, or by prefix ending in "_".
REPORTED_BY: dict[str, frozenset[str]] = {
    "fault_": frozenset({"up", "fault"}),
    "process_": frozenset({"up"}),
    "agent_join": frozenset({"world"}),
    "agent_leave": frozenset({"world"}),
    "world_": frozenset({"world"}),
    "readmit": frozenset({"world"}),
    "partial_tick": frozenset({"world"}),
    "monitor_": frozenset({"monitor"}),
    "service_": frozenset({"monitor"}),
    "gap": frozenset({"monitor"}),
    "untrusted_tick": frozenset({"monitor"}),
}


def reported_by(source: str, kind: str) -> bool:
    """Whether an event of `kind` from `source` counts (`REPORTED_BY`)."""
    owners = REPORTED_BY.get(kind)
    if owners is None:
        owners = next((v for k, v in REPORTED_BY.items() if k.endswith("_") and kind.startswith(k)), None)
    return owners is None or source in owners


class ReportError(ValueError):
    """A run directory or log that cannot be reported on."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run directory holding monitor.jsonl")
    parser.add_argument(
        "--window", type=int, default=WINDOW, help=f"sliding window in ticks (default {WINDOW})"
    )
    parser.add_argument(
        "--tolerance", type=float, default=TOLERANCE,
        help=f"recovered once windowed Xi is within this of Xi before (default {TOLERANCE})",
    )  # fmt: skip
    parser.add_argument("--out", help="the PNG to write (default RUN_DIR/timeline.png)")
    parser.add_argument("--no-plot", action="store_true", help="the table only")
    parser.add_argument("--format", choices=("text", "json"), default="text",
                        help="text (a table, default) or json: one JSON Lines record")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="the same as --format json")


@dataclass
class Tick:
    t: int
    wall: float | None
    xi: float  # fraction of targets covered at this tick
    alive: int
    duration_ms: float
    filled: bool
    late: int = 0  # agents whose command was missing when the tick closed


@dataclass
class Event:
    kind: str
    t: int | None
    wall: float | None
    source: str
    subject: str
    detail: dict[str, Any]


@dataclass
class Timeline:
    ticks: list[Tick] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    end: dict[str, Any] | None = None
    refused: Counter[str] = field(default_factory=Counter)  # "source kind" of events left out
    _live: tuple[list[float], list[int]] | None = None  # running max of live walls, and their ticks
    _kinds: Kinds | None = None

    @property
    def kinds(self) -> Kinds:
        if self._kinds is None:
            self._kinds = Kinds(self.events)
        return self._kinds

    def tick_at_wall(self, wall: float) -> int | None:
        """The first tick logged live at or after `wall` (in the log's order)."""
        if self._live is None:
            highs: list[float] = []
            ts: list[int] = []
            for tk in self.ticks:
                if not tk.filled and tk.wall is not None:
                    highs.append(max(highs[-1], tk.wall) if highs else tk.wall)
                    ts.append(tk.t)
            self._live = highs, ts
        highs, ts = self._live
        i = bisect_left(highs, wall)  # the first whose running max reaches `wall` is the first that does
        return ts[i] if i < len(ts) else None

    def event_tick(self, ev: Event) -> int | None:
        if ev.t is not None:
            return ev.t
        return self.tick_at_wall(ev.wall) if ev.wall is not None else None


@dataclass
class FaultMeasure:
    kind: str
    subject: str
    tick: int
    missed: bool  # every process it aimed at was down already: nothing to detect or recover
    detect_tick: int | None
    detect_ticks: int | None
    detect_s: float | None
    recover_tick: int | None
    recover_ticks: int | None
    recover_s: float | None
    xi_before: float | None
    xi_during: float | None
    xi_after: float | None


def load(path: Path) -> Timeline:
    """The last run of a monitor log."""
    if not path.is_file():
        raise ReportError(f"{path} does not exist or is not a file")
    runs: list[Timeline] = [Timeline()]
    with path.open(encoding="utf-8", errors="replace") as lines:
        for n, line in enumerate(lines, 1):
            try:
                rec = json.loads(line)
            except ValueError:
                continue  # a line torn by a kill
            if not isinstance(rec, dict):
                continue
            try:
                _take(rec, runs)
            except (KeyError, TypeError, ValueError) as exc:
                raise ReportError(f"{path}:{n}: a record the monitor does not write ({exc!r})") from None
    run = runs[-1]
    if not run.ticks:
        raise ReportError(f"{path} holds no tick of its last run")
    return run


def _take(rec: dict[str, Any], runs: list[Timeline]) -> None:
    event = rec.get("event")
    run = runs[-1]
    if event == "start":
        runs.append(Timeline())
    elif event == "end":
        run.end = rec
    elif event is None:
        coverage = rec["coverage"]
        xi = sum(coverage) / max(len(coverage), 1)
        filled = bool(rec.get("filled", False))
        late = len(rec.get("late") or ())
        run.ticks.append(
            Tick(
                int(rec["t"]), rec.get("wall"), xi, int(rec["alive"]), float(rec["duration_ms"]), filled, late
            )
        )
    else:
        ev = Event(str(event), rec.get("t"), rec.get("wall"), str(rec.get("source", "")),
                   str(rec.get("subject", "")), dict(rec.get("detail") or {}))  # fmt: skip
        if reported_by(ev.source, ev.kind):
            run.events.append(ev)
        else:
            run.refused[f"{ev.source} {ev.kind}"] += 1


class Series:
    """The ticks by t, with windowed means."""

    def __init__(self, ticks: list[Tick], window: int) -> None:
        self.ticks = sorted(ticks, key=lambda tk: tk.t)
        self.ts = [tk.t for tk in self.ticks]
        self.window = window
        self.sums = [0.0]
        for tk in self.ticks:
            self.sums.append(self.sums[-1] + tk.xi)

        self._trees: dict[str, FirstAtLeast] = {}
        self._live_walls: list[float] | None = None

    def index(self, t: int) -> int:
        """The position of the first tick logged at or after t."""
        return bisect_left(self.ts, t)

    def tree(self, what: str) -> FirstAtLeast:
        """One of the searches over the ticks, built once: "alive", "fewer"
        (minus alive), "live" (0, -inf filled), "whole" (minus late, -inf filled)."""
        if what not in self._trees:
            value: Callable[[Tick], float] = {
                "alive": lambda tk: tk.alive, "fewer": lambda tk: -tk.alive,
                "live": lambda tk: -math.inf if tk.filled or tk.wall is None else 0.0,
                "whole": lambda tk: -math.inf if tk.filled or tk.wall is None else -tk.late,
            }[what]  # fmt: skip
            self._trees[what] = FirstAtLeast([value(tk) for tk in self.ticks])
        return self._trees[what]

    def live_from(self, wall: float) -> int:
        """The position (by t) from which live ticks are at or after `wall`:
        the first whose running max of live walls reaches it."""
        if self._live_walls is None:
            highs, high = [], -math.inf
            for tk in self.ticks:
                if not tk.filled and tk.wall is not None:
                    high = max(high, tk.wall)
                highs.append(high)
            self._live_walls = highs
        return bisect_left(self._live_walls, wall)

    def mean(self, t0: int, t1: int) -> float | None:
        """The mean xi of the ticks logged in [t0, t1)."""
        a, b = self.index(t0), self.index(t1)
        return (self.sums[b] - self.sums[a]) / (b - a) if b > a else None

    def windowed(self, t: int) -> float | None:
        return self.mean(t - self.window + 1, t + 1)

    def at(self, t: int) -> Tick | None:
        i = self.index(t)
        return self.ticks[i] if i < len(self.ticks) and self.ts[i] == t else None

    def seconds(self, t0: int, t1: int) -> float | None:
        a, b = self.at(t0), self.at(t1)
        if a is None or b is None or a.wall is None or b.wall is None or a.filled or b.filled:
            return None
        return b.wall - a.wall


class FirstAtLeast:
    """The first position at or after `start` whose value is at least `x`,
    in O(log n): a tree of maxima over the values."""

    def __init__(self, values: list[float]) -> None:
        self.n = n = max(1, len(values))
        self.size = size = 1 << (n - 1).bit_length()
        self.high = [-math.inf] * (2 * size)
        self.high[size : size + len(values)] = values
        for i in range(size - 1, 0, -1):
            self.high[i] = max(self.high[2 * i], self.high[2 * i + 1])

    def first(self, start: int, x: float) -> int | None:
        if start >= self.n or self.high[1] < x:
            return None
        i, lo, hi = 1, 0, self.size  # descend, keeping the leftmost subtree that can hold it
        return self._first(i, lo, hi, max(start, 0), x)

    def _first(self, i: int, lo: int, hi: int, start: int, x: float) -> int | None:
        if hi <= start or self.high[i] < x:
            return None
        if hi - lo == 1:
            return lo
        mid = (lo + hi) // 2
        left = self._first(2 * i, lo, mid, start, x)
        return left if left is not None else self._first(2 * i + 1, mid, hi, start, x)


class Kinds:
    """The run's events of each kind, in the log's order, with the running
    max of their walls: where to start looking for one after a moment."""

    def __init__(self, events: list[Event]) -> None:
        self.of: dict[str, list[tuple[int, Event]]] = {}
        for n, ev in enumerate(events):
            self.of.setdefault(ev.kind, []).append((n, ev))
        self.highs: dict[str, list[float] | None] = {}
        for kind, evs in self.of.items():
            highs: list[float] | None = []
            high = -math.inf
            for _, ev in evs:
                if ev.wall is None:  # by tick then: looked for from the start
                    highs = None
                    break
                high = max(high, ev.wall)
                highs.append(high)  # type: ignore[union-attr]
            self.highs[kind] = highs

    def from_(self, kind: str, since: Moment) -> int:
        """Where in `kind`'s list to start: no earlier one is at or after `since`."""
        highs = self.highs.get(kind)
        if highs is None or since.wall is None:
            return 0
        return bisect_left(highs, since.wall)


@dataclass(frozen=True)
class Rule:
    """What detected and recovered mean for a kind of target (docs/faults.md,
    "zswarm report")."""

    noticed: frozenset[str]  # event kinds that say the runtime noticed the fault
    alive_drop: bool  # fewer agents alive than before the fault detects it too
    back: frozenset[str]  # event kinds after which the process serves again
    # "swarm": alive and windowed Xi back; "ticks": a live tick after `back`;
    # "whole": and no agent late in it; "alive": and as many agents alive as before
    recovered: str


RULES = {
    "agent": Rule(frozenset({"agent_leave", "partial_tick"}), True, frozenset(), "swarm"),
    "world": Rule(frozenset({"process_exit", "world_resume", "service_leave"}), False,
                  frozenset({"world_resume", "fault_thaw"}), "ticks"),
    "monitor": Rule(frozenset({"process_exit", "monitor_resume", "monitor_stall"}), False,
                    frozenset({"monitor_resume", "fault_thaw"}), "ticks"),
    "hub": Rule(frozenset({"process_exit", "partial_tick", "service_leave"}), False,
                frozenset({"process_restart", "fault_thaw"}), "whole"),
    "router": Rule(frozenset({"process_exit", "service_leave"}), True, frozenset({"readmit", "fault_thaw"}),
                   "alive"),
}  # fmt: skip
# Kinds whose subject is the process itself: they count for that process only.
OWN_SUBJECT = frozenset({"process_exit", "process_restart", "fault_thaw", "agent_leave", "service_leave",
                         "service_join", "monitor_stall"})  # fmt: skip
# `up` logs a restart fault after doing it: the process's exit and its restart
# come first in the log. They are the fault's own when they come within this
# many seconds before it, with no other fault on that process in between.
BEFORE_S = 10.0


def target_kind(subject: str) -> str:
    """The rule a fault's subject goes by: "agent" (agent/<id>, agents) or the service's name."""
    return subject if subject in RULES else "agent"


def _ids(text: object) -> list[str]:
    return [i.strip() for i in str(text or "").split(",") if i.strip()]


def _subjects(ev: Event) -> frozenset[str] | None:
    """Whom a fault is about, for OWN_SUBJECT events (None: any agent), but
    those it missed (already down when it fired)."""
    missed = frozenset(_ids(ev.detail.get("missed")))
    if ev.subject == "agents":
        ids = _ids(ev.detail.get("group"))
        return frozenset(f"agent/{i}" for i in ids) - missed if ids else None
    return frozenset({ev.subject}) - missed


def _overlap(a: frozenset[str] | None, b: frozenset[str] | None) -> bool:
    """Whether two faults' subjects share a process (None: any agent)."""
    if a is None or b is None:
        agents = lambda s: s is None or any(x.startswith("agent/") for x in s)  # noqa: E731
        return agents(a) and agents(b)
    return bool(a & b)


def _is_fault(ev: Event) -> bool:
    return ev.kind.startswith("fault_") and ev.kind not in BANDS.values()


@dataclass(frozen=True)
class Span:
    """A fault in the log: its event, whom it touched, its own events logged
    before it (a restart's exit and start), where it began, and where the
    next fault on the same processes begins (its detection must come before)."""

    event: Event
    about: frozenset[str] | None
    own: tuple[Event, ...]
    begin: Moment
    until: Moment | None


def spans(run: Timeline, limit: int = MAX_FAULTS) -> list[Span]:
    """The first `limit` faults of the run with a tick, with their spans
    (`Span`), in the log's order (a fault that missed every process has an
    empty `about`)."""
    found: list[tuple[Event, frozenset[str] | None, tuple[Event, ...], Moment]] = []
    later: list[tuple[frozenset[str] | None, Moment]] = []  # the faults past the limit: only where they begin
    for j, ev in enumerate(run.events):
        if not _is_fault(ev):
            continue
        about = _subjects(ev)
        if len(found) >= limit:
            t = run.event_tick(ev)
            if t is not None:
                later.append((about, Moment(t, ev.wall)))
            continue
        own: list[Event] = []
        for k in range(j - 1, -1, -1):
            before = run.events[k]
            if _is_fault(before) and _overlap(_subjects(before), about):
                break
            if ev.wall is not None and before.wall is not None and ev.wall - before.wall > BEFORE_S:
                break
            mine = about is not None and before.subject in about
            by = before.detail.get("by")
            if mine and before.kind == "process_restart" and by == ev.detail.get("origin"):
                own.append(before)
            elif mine and before.kind == "process_exit" and before.detail.get("held") and own:
                own.append(before)  # the exit just before that restart
        t = run.event_tick(ev)
        if t is None:
            continue
        walls = [e.wall for e in own if e.wall is not None] + ([ev.wall] if ev.wall is not None else [])
        ticks = [tt for tt in (run.event_tick(e) for e in own) if tt is not None] + [t]
        found.append((ev, about, tuple(reversed(own)), Moment(min(ticks), min(walls, default=None))))
    # The next fault on the same processes: from the last backwards, the
    # nearest later fault on each subject, on any agent (None), and on some
    # agent or any, kept with its place in the log.
    Seen = tuple[int, Moment]
    nexts: list[Moment | None] = []
    by_subject: dict[str, Seen] = {}
    any_agent: Seen | None = None
    agentish: Seen | None = None
    every = [*((a, b) for _, a, _, b in found), *later]
    for n in range(len(every) - 1, -1, -1):
        about, begin = every[n]
        agents = about is None or any(x.startswith("agent/") for x in about)
        if about is None:
            hit = agentish
        else:
            hits = [by_subject[x] for x in about if x in by_subject]
            if agents and any_agent is not None:
                hits.append(any_agent)
            hit = min(hits, key=lambda h: h[0], default=None)
        nexts.append(None if hit is None else hit[1])
        if about is None:
            any_agent = (n, begin)
        else:
            for x in about:
                by_subject[x] = (n, begin)
        if agents:
            agentish = (n, begin)
    nexts.reverse()
    return [Span(ev, about, its, begin, nexts[n]) for n, (ev, about, its, begin) in enumerate(found)]


@dataclass(frozen=True)
class Moment:
    """A tick and, when known, its wall time."""

    t: int
    wall: float | None


def measure(run: Timeline, window: int = WINDOW, tolerance: float = TOLERANCE,
            limit: int = MAX_FAULTS) -> list[FaultMeasure]:  # fmt: skip
    """Detection, recovery and Xi around the first `limit` faults (the module's header)."""
    s = Series(run.ticks, window)
    out = []
    for span in spans(run, limit):
        ev, fault = span.event, span.begin
        tf = fault.t
        rule = RULES[target_kind(ev.subject)]
        i = s.index(tf)
        alive_before = s.ticks[i - 1].alive if i > 0 else None  # the last tick logged before the fault
        xi_before = s.mean(tf - window, tf)
        missed = span.about is not None and not span.about  # every subject was down already
        detect = None if missed else _detect(run, s, span, rule, alive_before)
        since = detect or fault
        if missed:
            recover = None
        elif rule.recovered == "swarm":
            recover = _recover(s, since.t, alive_before, xi_before, tolerance)
        else:
            recover = _back(run, s, span, rule, alive_before)  # a quick restart may come before
        end = s.ts[-1] + 1
        rt = None if recover is None else recover.t
        out.append(FaultMeasure(
            kind=ev.kind, subject=ev.subject, tick=tf, missed=missed,
            detect_tick=None if detect is None else detect.t,
            detect_ticks=None if detect is None else detect.t - tf,
            detect_s=None if detect is None else _seconds(s, fault, detect),
            recover_tick=rt, recover_ticks=None if rt is None else rt - tf,
            recover_s=None if recover is None else _seconds(s, fault, recover),
            xi_before=xi_before, xi_during=s.mean(tf, rt if rt is not None else end),
            xi_after=None if rt is None else s.mean(rt, rt + window),
        ))  # fmt: skip
    return out


def _after(run: Timeline, ev: Event, since: Moment) -> bool:
    """Whether an event comes at or after a moment: by wall time when both
    have one (a resumed world's event carries its checkpoint's tick), else by tick."""
    if ev.wall is not None and since.wall is not None:
        return ev.wall >= since.wall
    t = run.event_tick(ev)
    return t is not None and t >= since.t


def _first_event(run: Timeline, span: Span, kinds: frozenset[str], since: Moment,
                 until: Moment | None = None) -> Event | None:  # fmt: skip
    """The first event of `kinds` in the log from `since` (none if an event of
    them after `until` comes first) about the fault's processes. Each kind's
    list is looked at from where its walls reach `since`."""
    about = span.about
    index = run.kinds
    first: tuple[int, Event | None] | None = None  # the first accepted, or the first past `until` (None)
    for kind in kinds:
        evs = index.of.get(kind, [])
        for n, ev in evs[index.from_(kind, since) :]:
            if first is not None and n > first[0]:
                break  # one of another kind comes first in the log
            if not _after(run, ev, since):
                continue
            if until is not None and _after(run, ev, until):
                first = (n, None)
                break
            if ev.kind in OWN_SUBJECT and about is not None and ev.subject not in about:
                continue
            first = (n, ev)
            break
    return None if first is None else first[1]


def _detect(run: Timeline, s: Series, span: Span, rule: Rule, alive_before: int | None) -> Moment | None:
    at, until = span.begin, span.until
    found = []
    ev = _first_event(run, span, rule.noticed, at, until)
    if ev is not None:
        t = run.event_tick(ev)
        found.append(Moment(max(t if t is not None else at.t, at.t), ev.wall))
    if rule.alive_drop and alive_before is not None:
        j = s.tree("fewer").first(s.index(at.t), -(alive_before - 1))  # alive <= alive_before - 1
        if j is not None and (until is None or s.ticks[j].t < until.t):
            tk = s.ticks[j]
            found.append(Moment(tk.t, None if tk.filled else tk.wall))
    return min(found, key=lambda m: m.t, default=None)


def _recover(s: Series, since: int, alive_before: int | None, xi_before: float | None,
             tolerance: float) -> Moment | None:  # fmt: skip
    j: int | None = s.index(since)
    while j is not None and j < len(s.ticks):
        if alive_before is not None:  # the next tick with as many alive
            j = s.tree("alive").first(j, alive_before)
            if j is None:
                return None
        tk = s.ticks[j]
        w = s.windowed(tk.t)
        if xi_before is None or (w is not None and w >= xi_before - tolerance):
            return Moment(tk.t, None if tk.filled else tk.wall)
        j += 1
    return None


def _back(run: Timeline, s: Series, span: Span, rule: Rule, alive_before: int | None) -> Moment | None:
    """A runtime process's recovery: the first live tick after its comeback
    that meets the rule (no agent late, or as many alive as before)."""
    ev = _first_event(run, span, rule.back, span.begin)
    if ev is None or ev.wall is None:
        return None
    j: int | None = s.live_from(ev.wall)  # live ticks' walls grow with t (the monitor's clock)
    while j is not None and j < len(s.ticks):
        if rule.recovered == "whole":
            j = s.tree("whole").first(j, 0.0)  # live, no agent late
        elif rule.recovered == "alive" and alive_before is not None:
            j = s.tree("alive").first(j, alive_before)
        else:
            j = s.tree("live").first(j, 0.0)
        if j is None:
            return None
        tk = s.ticks[j]
        if tk.filled or tk.wall is None or tk.wall < ev.wall:
            j += 1
            continue
        return Moment(tk.t, tk.wall)
    return None


def _seconds(s: Series, fault: Moment, m: Moment) -> float | None:
    """Seconds from the fault (its own wall time when known) to a moment."""
    if fault.wall is not None and m.wall is not None:
        return m.wall - fault.wall
    return s.seconds(fault.t, m.t)


def gaps(run: Timeline) -> list[dict[str, Any]]:
    return [ev.detail for ev in run.events if ev.kind == "gap"]


def untrusted(run: Timeline) -> list[dict[str, Any]]:
    return [{"t": ev.t, **ev.detail} for ev in run.events if ev.kind == "untrusted_tick"]


# ------------------------------------------------------------------ output


def _num(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def table(faults: list[FaultMeasure]) -> str:
    head = f"{'fault':<16} {'subject':<12} {'tick':>7} {'detect':>14} {'recover':>14} {'Xi before':>9} "
    head += f"{'during':>7} {'after':>7}"
    rows = [head]
    for f in faults:
        detect = f"{_num(f.detect_ticks, 'd')} t / {_num(f.detect_s, '.2f')} s"
        recover = f"{_num(f.recover_ticks, 'd')} t / {_num(f.recover_s, '.2f')} s"
        if f.missed:
            detect = recover = "missed"
        rows.append(
            f"{f.kind:<16} {f.subject:<12} {f.tick:>7} {detect:>14} {recover:>14} "
            f"{_num(f.xi_before, '.3f'):>9} {_num(f.xi_during, '.3f'):>7} {_num(f.xi_after, '.3f'):>7}"
        )
    return "\n".join(rows)


def draw(run: Timeline, faults: list[FaultMeasure], window: int, path: Path, title: str) -> None:
    """The timeline figure; ImportError without matplotlib."""
    import matplotlib

    matplotlib.use("Agg")  # files only: no display
    import matplotlib.pyplot as plt

    s = Series(run.ticks, window)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(10, 7))
    ax_xi, ax_alive, ax_dur = axes
    ax_xi.plot(s.ts, [s.windowed(t) for t in s.ts], lw=1.2, label=f"Xi, window {window} ticks")
    ax_xi.set_ylabel("Xi (window)")
    ax_xi.set_ylim(-0.02, 1.02)
    ax_alive.step(s.ts, [tk.alive for tk in s.ticks], where="post", lw=1.2)
    ax_alive.set_ylabel("alive agents")
    ax_dur.plot(s.ts, [tk.duration_ms for tk in s.ticks], lw=0.8)
    ax_dur.set_ylabel("tick (ms)")
    ax_dur.set_xlabel("tick")
    # Every mark in one call a kind (a log of many events draws in the same time).
    undo_at: dict[tuple[str, str], list[int]] = {}
    for u in run.events:
        tu = run.event_tick(u) if u.kind in BANDS.values() else None
        if tu is not None:
            undo_at.setdefault((u.kind, u.subject), []).append(tu)
    for ticks in undo_at.values():
        ticks.sort()
    restarts: list[int] = []
    crosses: list[int] = []
    for ev in run.events:
        t = run.event_tick(ev)
        if t is None:
            continue
        if ev.kind in BANDS:
            after = undo_at.get((BANDS[ev.kind], ev.subject), [])
            k = bisect_left(after, t)
            undo = after[k] if k < len(after) else s.ts[-1]
            for ax in axes:
                ax.axvspan(t, undo, color="tab:red", alpha=0.12, lw=0)
        elif ev.kind == "gap" and ev.detail.get("filled") is False:
            for ax in axes:
                ax.axvspan(int(ev.detail["from"]), int(ev.detail["to"]) + 1, color="grey", alpha=0.3, lw=0)
        elif ev.kind == "untrusted_tick":
            crosses.append(t)
        elif ev.kind in ("process_restart", "world_resume", "monitor_resume", "readmit"):
            restarts.append(t)
    if crosses:
        ax_xi.plot(crosses, [0.0] * len(crosses), "x", color="black", ms=4)
    for ax in axes:
        ax.vlines([f.tick for f in faults], 0, 1, transform=ax.get_xaxis_transform(), color="tab:red",
                  lw=0.8, ls="--")  # fmt: skip
        if restarts:
            ax.vlines(restarts, 0, 1, transform=ax.get_xaxis_transform(), color="tab:green", lw=0.6, ls=":")
    for f in faults[:50]:  # named while they can be read
        ax_xi.annotate(f"{f.kind[6:]} {f.subject}", (f.tick, 1.0), rotation=90, fontsize=7, va="top",
                       ha="right", color="tab:red")  # fmt: skip
    for ax in axes:
        ax.grid(alpha=0.3)
    ax_xi.legend(loc="lower left", fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def build(run_dir: Path, window: int, tolerance: float, figure: Path | None) -> tuple[dict[str, Any], str]:
    """The measures of a run directory as JSON-able data, and its text (the
    header lines and the table); draws the figure at `figure` unless None.
    ReportError when the log cannot be read; ImportError never (a missing
    matplotlib is said in `result["no_figure"]`)."""
    timeline = load(run_dir / "monitor.jsonl")
    faults = measure(timeline, window, tolerance)
    title = str(run_dir)
    params_path = run_dir / "params.toml"
    if params_path.is_file():
        with_params = Params.from_toml(params_path)
        title += f": N = {with_params.n_agents}, J = {with_params.n_targets}, {with_params.steps} ticks"
    summary = _json_file(run_dir / "summary.json")
    result: dict[str, Any] = {
        "ticks": len(timeline.ticks), "first": timeline.ticks[0].t, "last": timeline.ticks[-1].t,
        "ended": timeline.end is not None, "gaps": gaps(timeline), "untrusted": untrusted(timeline),
        "faults": [asdict(f) for f in faults], "window": window, "tolerance": tolerance,
        "unmeasured": sum(map(_is_fault, timeline.events)) - len(faults),
        "refused_events": dict(timeline.refused),
        **({"summary": summary} if summary is not None else {}),
    }  # fmt: skip
    if figure is not None:
        try:
            draw(timeline, faults, window, figure, title)
            result["figure"] = str(figure)
        except ImportError:
            result["no_figure"] = "matplotlib is not installed, no figure drawn (pip install zswarm[plots])"
    # Every Event that says the run may no longer be the simulator's (a world
    # resumed late, a router's readmit without everyone, a decision at a
    # freeze timeout, an agent gone mid-tick, a hold that timed out).
    departed = [ev for ev in timeline.events if ev.detail.get("exact") is False]
    result["may_differ"] = [{"from": ev.detail.get("may_differ_from"), "why": ev.detail.get("why"),
                             "kind": ev.kind, "source": ev.source} for ev in departed]  # fmt: skip
    unfilled = [g for g in result["gaps"] if g.get("filled") is False]
    missing = sum(int(g["to"]) - int(g["from"]) + 1 for g in unfilled)
    lines = [title,
             f"{result['ticks']} ticks logged ({result['first']}..{result['last']}), "
             f"{'ended' if result['ended'] else 'no end record'}; "
             f"{missing} missing in {len(unfilled)} gap(s); "
             f"{len(result['untrusted'])} untrusted tick(s) recorded",
             table(faults) if faults else "no fault in the log"]  # fmt: skip
    if result["unmeasured"]:
        lines.append(f"{result['unmeasured']} more fault(s) not measured: the report measures the first "
                     f"{MAX_FAULTS}")  # fmt: skip
    refused = sum(timeline.refused.values())
    if refused:
        top = ", ".join(f"{k} ({n})" for k, n in timeline.refused.most_common(3))
        lines.append(f"{refused} event(s) left out, from a source that may not report their kind: {top}")
    for m in result["may_differ"][:20]:
        said = f"{m['kind']} ({m['source']})"
        lines.append(f"{said}: the run may differ from the simulator from tick {m['from']}: {m['why']}")
    if len(result["may_differ"]) > 20:
        lines.append(f"... and {len(result['may_differ']) - 20} more such event(s) (--json lists them)")
    if "figure" in result:
        lines.append(f"figure: {result['figure']}")
    return result, "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    run_dir = Path(args.run_dir)
    if args.window < 1:
        print(
            f"zswarm report: error: --window {args.window} is not a positive number of ticks", file=sys.stderr
        )
        return 2
    if not 0.0 <= args.tolerance <= 1.0:  # NaN too: a fraction of Xi
        print(f"zswarm report: error: --tolerance {args.tolerance} is not a fraction of Xi in [0, 1]",
              file=sys.stderr)  # fmt: skip
        return 2
    figure = None if args.no_plot else Path(args.out) if args.out else run_dir / "timeline.png"
    try:
        result, text = build(run_dir, args.window, args.tolerance, figure)
    except ReportError as exc:
        print(f"zswarm report: error: {exc}", file=sys.stderr)
        return 1
    if "no_figure" in result:
        print(f"zswarm report: {result['no_figure']}", file=sys.stderr)
    print(json.dumps(result, separators=(",", ":")) if args.json or args.format == "json" else text)
    return 0


REPORT_WHEN = ("faults", "always", "never")


def had_faults(run_dir: Path) -> bool:
    """Whether a run's log holds a fault (planned, chaos or live) or a restart by supervision."""
    try:
        run = load(run_dir / "monitor.jsonl")
    except ReportError:
        return False
    return any(ev.kind.startswith("fault_") or ev.kind == "process_restart" for ev in run.events)


def after_up(run_dir: Path, when: str, say: Callable[[str], None]) -> None:
    """The report at the end of `zswarm up`: timeline.png in the run directory
    and the table on the output, when `when` says ("faults": only for a run
    with faults or restarts). It never raises: a report that fails says why."""
    if when == "never" or (when == "faults" and not had_faults(run_dir)):
        return
    try:
        result, text = build(run_dir, WINDOW, TOLERANCE, run_dir / "timeline.png")
    except Exception as exc:  # the run is done and good whatever the report does
        say(f"no report: {type(exc).__name__}: {exc} (zswarm report {run_dir} tries again)")
        return
    say(f"report (zswarm report {run_dir} for its options):")
    print(text, flush=True)
    if "no_figure" in result:
        say(str(result["no_figure"]))


def _json_file(path: Path) -> Any:
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except ValueError:
        return None


if __name__ == "__main__":  # `zswarm up`'s end-of-run report, run apart so that up bounds it in time
    after_up(Path(sys.argv[1]), sys.argv[2], lambda text: print(f"zswarm up: {text}", flush=True))
