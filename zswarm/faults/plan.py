"""Fault plans: what to break, when, and how long for (docs/faults.md).

This module owns the plan's TOML format, its validation (a bad plan is
refused before anything starts, with a message naming the entry and the
field), the resolution of targets into subjects ("agent/3", "world") by a
seeded draw, the chaos stream, and what the batch simulator can model of a
plan (`agent_outages`). It opens no process and touches no network.

Every draw is counter based (`zswarm.core.rng`): a fraction's choice is a
pure function of (seed, entry, alive ids) and chaos fault i of (seed, i),
so the same plan and seed give the same faults on every run.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from zswarm.core import rng
from zswarm.core.membership import Outage
from zswarm.params import MAX_STEPS, ParamError

PROCESS_ACTIONS = ("kill", "stop", "freeze", "restart")
NETWORK_ACTIONS = ("delay", "loss", "partition", "heal")
ACTIONS = PROCESS_ACTIONS + NETWORK_ACTIONS
SERVICES = ("world", "monitor", "hub", "router")
UNDONE_AFTER = ("freeze", "delay", "loss", "partition")  # actions that take duration_s
RESTARTABLE = ("kill", "stop")  # actions that take restart_after_s

# Purposes of the plan's random streams, apart from the strategy's (zswarm.core.rng).
FRACTION_DRAW = 1001
CHAOS_GAP = 1002
CHAOS_ACTION = 1003
CHAOS_SUBJECT = 1004

# Bounds of a plan's times: a tick no run reaches (T is at most MAX_STEPS),
# and seconds past a century, are mistakes, refused before anything starts.
MAX_TICK = MAX_STEPS
MAX_SECONDS = 3.2e9

ENTRY_FIELDS = {
    "at_tick", "at_s", "action", "target", "duration_s", "restart_after_s", "ms", "jitter_ms", "pct",
}  # fmt: skip
CHAOS_FIELDS = {
    "rate_per_min", "actions", "targets", "restart_after_s", "duration_s", "ms", "jitter_ms", "pct",
    "start_s", "until_s",
}  # fmt: skip
MAX_DELAY_MS = 10_000.0


class PlanError(ParamError):
    """A fault plan that cannot run; the message names the entry and the field."""


@dataclass(frozen=True, slots=True)
class Target:
    """Who a fault hits: agent ids, a fraction of the alive agents, or a service."""

    kind: str  # "agents" | "fraction" | "service" | "all" (heal everything)
    ids: tuple[int, ...] = ()
    fraction: float = 0.0
    name: str = ""

    @staticmethod
    def parse(text: str) -> Target:
        """ "agents:3,7", "fraction:0.2", "world", ...; ValueError says what is wrong."""
        if not isinstance(text, str):
            raise ValueError(f'must be a string such as "agents:3,7", got {text!r}')
        head, sep, rest = text.partition(":")
        if text in SERVICES:
            return Target("service", name=text)
        if head == "agents" and sep:
            try:
                ids = tuple(int(s) for s in rest.split(","))
            except ValueError:
                raise ValueError(f'{text!r}: agent ids must be integers, e.g. "agents:3,7"') from None
            if any(i < 0 for i in ids) or len(set(ids)) != len(ids):
                raise ValueError(f"{text!r}: agent ids must be distinct and >= 0")
            return Target("agents", ids=ids)
        if head == "fraction" and sep:
            try:
                f = float(rest)
            except ValueError:
                raise ValueError(f"{text!r}: the fraction must be a number in (0, 1]") from None
            if not 0.0 < f <= 1.0:
                raise ValueError(f"{text!r}: the fraction must be in (0, 1]")
            return Target("fraction", fraction=f)
        raise ValueError(
            f'{text!r} is not a target: "agents:<ids>", "fraction:<f>" or one of {", ".join(SERVICES)}'
        )

    def text(self) -> str:
        if self.kind == "agents":
            return "agents:" + ",".join(map(str, self.ids))
        if self.kind == "fraction":
            return f"fraction:{self.fraction:g}"
        return self.name or "agents"


@dataclass(frozen=True, slots=True)
class Fault:
    """One fault to apply: an action on resolved subjects, at a tick or a time.

    `subjects` are "agent/<id>" or a service name. `origin` says where it came
    from ("fault[1]" for the plan's first entry, "chaos[4]", "live").
    """

    action: str
    subjects: tuple[str, ...]
    at_tick: int | None = None
    at_s: float | None = None
    duration_s: float | None = None
    restart_after_s: float | None = None
    ms: float | None = None
    jitter_ms: float | None = None
    pct: float | None = None
    origin: str = "live"

    def agent_ids(self) -> list[int]:
        return [int(s.split("/", 1)[1]) for s in self.subjects if s.startswith("agent/")]

    def detail(self) -> dict[str, int | float | str | bool]:
        """The fault's parameters, as an Event's detail."""
        out: dict[str, int | float | str | bool] = {"origin": self.origin}
        for name in ("at_tick", "at_s", "duration_s", "restart_after_s", "ms", "jitter_ms", "pct"):
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        if len(self.subjects) > 1:
            ids = self.agent_ids()
            whole = len(ids) == len(self.subjects)
            out["group"] = ",".join(map(str, ids)) if whole else ",".join(self.subjects)
        return out

    def subject(self) -> str:
        """What an Event about this fault is about: the one subject, or "agents"."""
        return self.subjects[0] if len(self.subjects) == 1 else "agents"


@dataclass(frozen=True, slots=True)
class Entry:
    """One [[fault]] of a plan, its target not yet resolved."""

    number: int  # 1-based, as a user counts the [[fault]] tables
    action: str
    target: Target
    at_tick: int | None = None
    at_s: float | None = None
    duration_s: float | None = None
    restart_after_s: float | None = None
    ms: float | None = None
    jitter_ms: float | None = None
    pct: float | None = None

    def where(self) -> str:
        return f"[[fault]] number {self.number}"


@dataclass(frozen=True, slots=True)
class Chaos:
    """Faults drawn from a seeded stream: a Poisson process of `rate_per_min`."""

    rate_per_min: float
    actions: tuple[str, ...] = ("kill", "freeze")
    targets: tuple[Target, ...] = (Target("all"),)  # "all": any agent
    restart_after_s: float | None = 2.0
    duration_s: float = 2.0
    ms: float = 50.0
    jitter_ms: float | None = None
    pct: float = 10.0
    start_s: float = 0.0
    until_s: float | None = None


@dataclass(frozen=True)
class FaultPlan:
    seed: int = 0
    entries: tuple[Entry, ...] = ()
    chaos: Chaos | None = None
    source: str = "<plan>"

    def check(self, n_agents: int, services: Iterable[str] = SERVICES) -> None:
        """Refuse what this run cannot do: agent ids beyond N, a service it does not have."""
        have = set(services)
        targets = [(e.where(), e.target) for e in self.entries]
        if self.chaos is not None:
            targets += [("[chaos]", t) for t in self.chaos.targets]
        for where, t in targets:
            bad = [i for i in t.ids if i >= n_agents]
            if bad:
                raise PlanError(
                    f"{self.source}: {where}, field target: agent {bad[0]} does not exist"
                    f" (this run has agents 0..{n_agents - 1})"
                )
            if t.kind == "service" and t.name not in have:
                raise PlanError(f"{self.source}: {where}, field target: this run has no {t.name} to fault")

    def needs_network(self) -> bool:
        """Whether some fault shapes links (agents then need their own namespaces)."""
        return any(e.action in NETWORK_ACTIONS for e in self.entries) or (
            self.chaos is not None and any(a in NETWORK_ACTIONS for a in self.chaos.actions)
        )

    def network_agents(self, n_agents: int) -> list[int]:
        """The agents a network fault of this plan may touch (all of them for a
        fraction or chaos, whose draw depends on who is alive then)."""
        ids: set[int] = set()
        for e in self.entries:
            if e.action not in NETWORK_ACTIONS or e.target.kind == "all":
                continue
            if e.target.kind == "agents":
                ids.update(e.target.ids)
            else:
                return list(range(n_agents))
        if self.chaos is not None and any(a in NETWORK_ACTIONS for a in self.chaos.actions):
            for t in self.chaos.targets:
                ids.update(t.ids if t.kind == "agents" else range(n_agents))
        return sorted(ids)

    def with_chaos(self, rate_per_min: float) -> FaultPlan:
        """The plan with chaos at this rate (`--chaos RATE`): its [chaos] keeps
        its other fields, or the defaults when it has none."""
        if not (math.isfinite(rate_per_min) and rate_per_min > 0):
            raise PlanError(f"--chaos={rate_per_min} is not allowed: a rate per minute > 0")
        base = self.chaos or Chaos(rate_per_min=rate_per_min)
        return replace(self, chaos=replace(base, rate_per_min=rate_per_min))

    def resolve(self, entry: Entry, n_agents: int, alive_ids: Iterable[int] | None = None) -> Fault:
        """The entry as a fault on concrete subjects; a fraction is a seeded
        draw of the alive agents (all N when `alive_ids` is None)."""
        t = entry.target
        if t.kind == "service":
            subjects: tuple[str, ...] = (t.name,)
        elif t.kind == "agents":
            subjects = tuple(f"agent/{i}" for i in t.ids)
        elif t.kind == "fraction":
            alive = sorted(set(range(n_agents) if alive_ids is None else alive_ids))
            subjects = tuple(f"agent/{i}" for i in draw_fraction(self.seed, entry.number, alive, t.fraction))
        else:
            subjects = ("agents",)
        return Fault(
            action=entry.action, subjects=subjects, at_tick=entry.at_tick, at_s=entry.at_s,
            duration_s=entry.duration_s, restart_after_s=entry.restart_after_s, ms=entry.ms,
            jitter_ms=entry.jitter_ms, pct=entry.pct, origin=f"fault[{entry.number}]",
        )  # fmt: skip

    def schedule(self, n_agents: int, alive_ids: Iterable[int] | None = None) -> list[Fault]:
        """Every entry resolved (deterministic for the same plan and alive ids),
        in the plan's order."""
        alive = None if alive_ids is None else sorted(set(alive_ids))
        return [self.resolve(e, n_agents, alive) for e in self.entries]

    def chaos_faults(self, n_agents: int, until_s: float | None = None) -> list[Fault]:
        """The chaos stream's faults up to `until_s` (or the [chaos] until_s),
        at times after the first tick. Fault i is a pure function of (seed, i)."""
        c = self.chaos
        if c is None:
            return []
        ends = [x for x in (until_s, c.until_s) if x is not None]
        if not ends:
            raise PlanError(f"{self.source}: [chaos] needs an end: until_s, or a run of known length")
        end = min(ends)
        pool = chaos_pool(c.targets, n_agents)
        per_s = c.rate_per_min / 60.0
        out: list[Fault] = []
        t = c.start_s
        i = 0
        while True:
            gap = -math.log1p(-rng.uniform_one(self.seed, CHAOS_GAP, 0, i)) / per_s
            t += gap
            if t >= end:
                return out
            action = c.actions[int(rng.uniform_one(self.seed, CHAOS_ACTION, 0, i) * len(c.actions))]
            subject = pool[int(rng.uniform_one(self.seed, CHAOS_SUBJECT, 0, i) * len(pool))]
            out.append(
                Fault(
                    action=action,
                    subjects=(subject,),
                    at_s=round(t, 6),
                    duration_s=c.duration_s if action in UNDONE_AFTER else None,
                    restart_after_s=c.restart_after_s if action in RESTARTABLE else None,
                    ms=c.ms if action == "delay" else None,
                    jitter_ms=c.jitter_ms if action == "delay" else None,
                    pct=c.pct if action == "loss" else None,
                    origin=f"chaos[{i}]",
                )
            )
            i += 1


def draw_fraction(seed: int, entry: int, alive: Sequence[int], fraction: float) -> list[int]:
    """round(fraction * len(alive)) of the alive ids (at least one), drawn by
    ranking each id's counter-based key: the same ids for the same inputs."""
    if not alive:
        return []
    m = max(1, min(len(alive), math.floor(fraction * len(alive) + 0.5)))
    keys = rng.uniform(seed, FRACTION_DRAW, entry, np.asarray(alive, dtype=np.int64))
    order = np.argsort(keys, kind="stable")
    return sorted(int(alive[j]) for j in order[:m])


def chaos_pool(targets: Sequence[Target], n_agents: int) -> list[str]:
    pool: list[str] = []
    for t in targets:
        if t.kind == "service":
            pool.append(t.name)
        elif t.kind == "agents":
            pool += [f"agent/{i}" for i in t.ids]
        else:
            pool += [f"agent/{i}" for i in range(n_agents)]
    return list(dict.fromkeys(pool))


def _number(where: str, name: str, value: Any, *, integer: bool = False, low: float = 0.0,
            low_open: bool = False, high: float = math.inf) -> float:  # fmt: skip
    kinds = "an integer" if integer else "a number"
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if integer:
        ok = ok and isinstance(value, int)
    if not ok or not math.isfinite(value):
        raise PlanError(f"{where}, field {name}: must be {kinds}, got {value!r}")
    if value < low or (low_open and value == low) or value > high:
        lo = "(" if low_open else "["
        hi = "]" if math.isfinite(high) else ")"
        raise PlanError(f"{where}, field {name}: must be in {lo}{low:g}, {high:g}{hi}, got {value!r}")
    return value if integer else float(value)


def _opt(where: str, table: Mapping[str, Any], name: str, **kw: Any) -> float | None:
    return None if name not in table else _number(where, name, table[name], **kw)


def _unknown(where: str, table: Mapping[str, Any], allowed: set[str]) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise PlanError(f"{where}: unknown field {extra[0]!r} (fields: {', '.join(sorted(allowed))})")


def _forbid(where: str, table: Mapping[str, Any], action: str, name: str, only: Sequence[str]) -> None:
    if name in table and action not in only:
        raise PlanError(f"{where}, field {name}: only {', '.join(only)} take it, not {action}")


def parse_entry(where: str, number: int, table: Any) -> Entry:
    if not isinstance(table, dict):
        raise PlanError(f"{where}: must be a table ([[fault]]), got {table!r}")
    _unknown(where, table, ENTRY_FIELDS)
    action = table.get("action")
    if action not in ACTIONS:
        raise PlanError(f"{where}, field action: must be one of {', '.join(ACTIONS)}, got {action!r}")
    if ("at_tick" in table) == ("at_s" in table):
        raise PlanError(f"{where}: needs exactly one of at_tick and at_s")
    at_tick = _opt(where, table, "at_tick", integer=True, high=MAX_TICK)
    at_s = _opt(where, table, "at_s", high=MAX_SECONDS)
    if "target" not in table:
        if action != "heal":
            raise PlanError(f'{where}, field target: missing ("agents:<ids>", "fraction:<f>" or a service)')
        target = Target("all")
    else:
        try:
            target = Target.parse(table["target"])
        except ValueError as exc:
            raise PlanError(f"{where}, field target: {exc}") from None
    if action in NETWORK_ACTIONS and target.kind == "service":
        raise PlanError(
            f"{where}, field target: {action} shapes agents' links; {target.name} is not an agent"
        )
    _forbid(where, table, action, "duration_s", UNDONE_AFTER)
    _forbid(where, table, action, "restart_after_s", RESTARTABLE)
    _forbid(where, table, action, "ms", ("delay",))
    _forbid(where, table, action, "jitter_ms", ("delay",))
    _forbid(where, table, action, "pct", ("loss",))
    if action == "delay" and "ms" not in table:
        raise PlanError(f"{where}, field ms: delay needs the added delay in milliseconds")
    if action == "loss" and "pct" not in table:
        raise PlanError(f"{where}, field pct: loss needs the packet loss percent")
    return Entry(
        number=number, action=action, target=target,
        at_tick=None if at_tick is None else int(at_tick), at_s=at_s,
        duration_s=_opt(where, table, "duration_s", low_open=True, high=MAX_SECONDS),
        restart_after_s=_opt(where, table, "restart_after_s", high=MAX_SECONDS),
        ms=_opt(where, table, "ms", low_open=True, high=MAX_DELAY_MS),
        jitter_ms=_opt(where, table, "jitter_ms", high=MAX_DELAY_MS),
        pct=_opt(where, table, "pct", low_open=True, high=100.0),
    )  # fmt: skip


def parse_chaos(table: Any) -> Chaos:
    where = "[chaos]"
    if not isinstance(table, dict):
        raise PlanError(f"{where}: must be a table, got {table!r}")
    _unknown(where, table, CHAOS_FIELDS)
    if "rate_per_min" not in table:
        raise PlanError(f"{where}, field rate_per_min: missing (faults per minute)")
    rate = _number(where, "rate_per_min", table["rate_per_min"], low_open=True, high=6000.0)
    defaults = Chaos(rate_per_min=rate)
    actions = table.get("actions", list(defaults.actions))
    if not isinstance(actions, list) or not actions or any(a not in ACTIONS or a == "heal" for a in actions):
        allowed = ", ".join(a for a in ACTIONS if a != "heal")
        raise PlanError(f"{where}, field actions: must be a non-empty list of {allowed}, got {actions!r}")
    raw = table.get("targets", "agents")
    raw_list = raw if isinstance(raw, list) else [raw]
    targets: list[Target] = []
    for item in raw_list:
        try:
            targets.append(Target("all") if item == "agents" else Target.parse(item))
        except ValueError as exc:
            raise PlanError(f'{where}, field targets: {exc} (or "agents": any agent)') from None
    if not targets or any(t.kind == "fraction" for t in targets):
        raise PlanError(f'{where}, field targets: "agents", "agents:<ids>" or services, got {raw!r}')
    if any(a in NETWORK_ACTIONS for a in actions) and any(t.kind == "service" for t in targets):
        raise PlanError(f"{where}, field targets: network actions shape agents' links only, not services")
    start = _opt(where, table, "start_s", high=MAX_SECONDS)
    until = _opt(where, table, "until_s", low_open=True, high=MAX_SECONDS)
    if until is not None and start is not None and until <= start:
        raise PlanError(f"{where}, field until_s: must be after start_s")
    return Chaos(
        rate_per_min=rate, actions=tuple(actions), targets=tuple(targets),
        restart_after_s=_opt(where, table, "restart_after_s", high=MAX_SECONDS) if "restart_after_s" in table
        else defaults.restart_after_s,
        duration_s=_opt(where, table, "duration_s", low_open=True, high=MAX_SECONDS) or defaults.duration_s,
        ms=_opt(where, table, "ms", low_open=True, high=MAX_DELAY_MS) or defaults.ms,
        jitter_ms=_opt(where, table, "jitter_ms", high=MAX_DELAY_MS),
        pct=_opt(where, table, "pct", low_open=True, high=100.0) or defaults.pct,
        start_s=start or 0.0, until_s=until,
    )  # fmt: skip


def from_dict(data: Mapping[str, Any], source: str = "<plan>") -> FaultPlan:
    """A plan from its parsed TOML; PlanError names the entry and the field."""
    try:
        extra = sorted(set(data) - {"seed", "fault", "chaos"})
        if extra:
            raise PlanError(f"unknown top-level field {extra[0]!r} (fields: seed, [[fault]], [chaos])")
        seed = int(_number("the plan", "seed", data.get("seed", 0), integer=True, high=2**63 - 1))
        raw = data.get("fault", [])
        if not isinstance(raw, list):
            raise PlanError("field fault: must be an array of tables, written [[fault]]")
        entries = tuple(parse_entry(f"[[fault]] number {i + 1}", i + 1, e) for i, e in enumerate(raw))
        chaos = parse_chaos(data["chaos"]) if "chaos" in data else None
    except PlanError as exc:
        raise PlanError(f"fault plan {source}: {exc}") from None
    return FaultPlan(seed=seed, entries=entries, chaos=chaos, source=source)


def load(path: str | Path) -> FaultPlan:
    """Read and validate a plan; PlanError (a ParamError) says what is wrong."""
    p = Path(path)
    if p.is_dir():
        raise PlanError(f"fault plan {p} is a directory, not a TOML file")
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise PlanError(f"fault plan {p} does not exist") from None
    except UnicodeDecodeError:
        raise PlanError(f"fault plan {p} is not a text (UTF-8 TOML) file") from None
    except OSError as exc:
        raise PlanError(f"fault plan {p} cannot be read: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PlanError(f"fault plan {p} is not valid TOML: {exc}") from None
    return from_dict(data, str(p))


def agent_outages(plan: FaultPlan, n_agents: int, tick_s: float, ticks: int | None = None) -> list[Outage]:
    """What the batch simulator can model of a plan: agents removed at a tick
    and returned at a later one, as (agent_id, from_tick, to_tick | None).

    kill and stop remove an agent until restart_after_s (if given); freeze and
    partition until their duration (or a heal); restart for at least one tick
    (restart_after_s, if given, longer). Delay and loss change no membership,
    and faults on services are not agents': both are left out. Times become
    ticks at `tick_s` seconds a tick (at_s / tick_s, rounded down); chaos runs
    to `ticks` (or its until_s). A fraction is drawn from the agents present
    at its tick, as the runtime does.
    """
    return timed_faults(plan, n_agents, tick_s, ticks)[1]


# Services whose fault stops the ticks (no tick opens while they are down or
# frozen): their faults are undone after seconds, not ticks.
CLOCK_SERVICES = ("world", "router")


@dataclass(frozen=True, slots=True)
class Timed:
    """A plan's fault as a lockstep run applies it (`planned_faults`).

    at: the tick it lands before (it fires once tick at - 1 has closed);
    missed: its agents the plan has out of the arena at that tick already
    (the simulator's view: a fault on an absent agent does nothing), left
    untouched; back: the tick before which it is undone (a thaw, a start
    again, the end of a delay, loss or partition): a duration counts ticks
    of the plan, not the seconds a held tick stretches. None when nothing
    undoes it, or when its subject is the world or the router, whose
    durations stay in seconds: no tick opens while they are down.
    """

    at: int
    fault: Fault
    missed: tuple[str, ...] = ()
    back: int | None = None


def ticks_of(seconds: float | None, tick_s: float) -> int | None:
    """A duration in ticks of `tick_s` seconds: at least one, rounded up (None stays None)."""
    return None if seconds is None else max(1, math.ceil(seconds / tick_s - 1e-9))


def timed_faults(
    plan: FaultPlan, n_agents: int, tick_s: float, ticks: int | None = None
) -> tuple[list[tuple[int, Fault]], list[Outage]]:
    """Every fault of the plan (its entries and chaos) resolved, each with the
    tick it lands before, in the order they apply; and the outages they make
    (`agent_outages`). A lockstep runtime fires these very faults, so its
    membership is the simulator's."""
    timed, outages = planned_faults(plan, n_agents, tick_s, ticks)
    return [(x.at, x.fault) for x in timed], outages


def planned_faults(
    plan: FaultPlan, n_agents: int, tick_s: float, ticks: int | None = None, service_ticks: bool = True
) -> tuple[list[Timed], list[Outage]]:
    """`timed_faults` with what a lockstep runtime needs to apply each fault as
    the simulator models it (`Timed`): the agents it misses, and the tick it
    is undone at (for a hub or monitor only with `service_ticks`: when
    `tick_s` is a tick's real length, not a stand-in)."""
    if not (math.isfinite(tick_s) and tick_s > 0):
        raise ValueError(f"tick_s={tick_s} must be > 0")

    def tick_of(seconds: float) -> int:
        return math.floor(seconds / tick_s + 1e-9)

    def span(seconds: float | None) -> int | None:
        return ticks_of(seconds, tick_s)

    timed: list[tuple[int, int, Entry | Fault]] = []
    for e in plan.entries:
        at = e.at_tick if e.at_tick is not None else tick_of(e.at_s or 0.0)
        timed.append((at, len(timed), e))
    if plan.chaos is not None:
        until = None if ticks is None else ticks * tick_s
        for f in plan.chaos_faults(n_agents, until):
            timed.append((tick_of(f.at_s or 0.0), len(timed), f))
    timed.sort(key=lambda x: (x[0], x[1]))

    open_until: dict[int, int | None] = {}  # agent -> tick it returns (None: never)
    out: list[Outage] = []
    faults: list[Timed] = []
    partitioned: dict[int, int] = {}  # agent -> its index in `out` while partitioned with no end

    def absent(i: int, at: int) -> bool:
        end = open_until.get(i, -1)
        return end is None or (end is not None and end > at)

    for at, _, item in timed:
        alive = [i for i in range(n_agents) if not absent(i, at)]
        fault = plan.resolve(item, n_agents, alive) if isinstance(item, Entry) else item
        faults.append(_timed(at, fault, absent, span, service_ticks))
        if fault.action == "heal":
            for i, k in list(partitioned.items()):
                if (fault.subjects == ("agents",) or f"agent/{i}" in fault.subjects) and out[k][1] <= at:
                    out[k] = (i, out[k][1], max(at, out[k][1] + 1))
                    open_until[i] = out[k][2]
                    del partitioned[i]
            continue
        if fault.action in ("delay", "loss"):
            continue
        if fault.action in RESTARTABLE:
            length = span(fault.restart_after_s)
        elif fault.action == "restart":
            length = span(fault.restart_after_s) or 1
        else:  # freeze, partition
            length = span(fault.duration_s)
        for i in fault.agent_ids():
            if absent(i, at):
                continue
            end = None if length is None else at + length
            out.append((i, at, end))
            open_until[i] = end
            if fault.action == "partition" and end is None:
                partitioned[i] = len(out) - 1
    return faults, sorted(out)


def _timed(at: int, fault: Fault, absent: Any, span: Any, service_ticks: bool) -> Timed:
    """The fault of tick `at` with the agents it misses and the tick it is undone at."""
    missed = () if fault.action == "heal" else tuple(f"agent/{i}" for i in fault.agent_ids() if absent(i, at))
    if fault.action in RESTARTABLE:
        length = span(fault.restart_after_s)
    elif fault.action in UNDONE_AFTER:
        length = span(fault.duration_s)
    else:  # restart (its process starts again at once), heal
        length = None
    in_seconds = any(s in CLOCK_SERVICES or (s in SERVICES and not service_ticks) for s in fault.subjects)
    back = None if length is None or in_seconds else at + length
    return Timed(at, fault, missed, back)


def seconds_field(plan: FaultPlan, every: bool = False) -> str:
    """The first field of the plan in seconds that changes an agent's
    membership (with `every`, any time in seconds: an at_s of any entry too),
    or "". Such a plan needs a tick length to become ticks."""
    for e in plan.entries:
        if every and e.at_s is not None:
            return f"{e.where()}, field at_s"
        if e.target.kind == "service" or e.action not in (*PROCESS_ACTIONS, "partition", "heal"):
            continue
        for name in ("at_s", "restart_after_s", "duration_s"):
            if getattr(e, name) is not None:
                return f"{e.where()}, field {name}"
    c = plan.chaos
    if c is not None and (every or any(a in PROCESS_ACTIONS or a == "partition" for a in c.actions)):
        return "[chaos], field rate_per_min"
    return ""


def lockstep_faults(
    plan: FaultPlan, n_agents: int, ticks: int, tick_s: float | None
) -> tuple[list[tuple[int, Fault]], list[Outage]] | None:
    """A lockstep run's faults by tick and its membership (`timed_faults`),
    or None for an empty plan, or one with a time in seconds and no tick
    length (`tick_s`, e.g. 1 / pace) to turn it into ticks."""
    found = lockstep_plan(plan, n_agents, ticks, tick_s)
    return None if found is None else ([(x.at, x.fault) for x in found[0]], found[1])


def lockstep_plan(
    plan: FaultPlan, n_agents: int, ticks: int, tick_s: float | None
) -> tuple[list[Timed], list[Outage]] | None:
    """`lockstep_faults` as `planned_faults` gives them."""
    if not plan.entries and plan.chaos is None:
        return None
    if tick_s is None:
        if seconds_field(plan, every=True):
            return None
        # No agent's time in seconds to convert: any length gives the same
        # ticks; a service's durations then stay in seconds.
        return planned_faults(plan, n_agents, 1.0, ticks, service_ticks=False)
    return planned_faults(plan, n_agents, tick_s, ticks)
