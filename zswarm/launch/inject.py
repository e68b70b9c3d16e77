"""Applying faults to a running swarm: planned, chaos and live ones alike.

This module owns what a fault does (kill = SIGKILL, stop = SIGTERM, freeze
= SIGSTOP then SIGCONT, restart = the same command line again, and the
network faults on an agent's link, `netns`), keeps the plan's pending faults
and the timers that undo them, fires them at their tick or time, and reports
each as an Event through the sink it is given. It signals `up`'s processes
only through `Processes`. In lockstep (`by_tick`) a plan's faults land
between ticks: docs/faults.md, "Fault plans", "Network faults" and "Faults
between ticks".
"""

from __future__ import annotations

import functools
import heapq
import itertools
import signal
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

from zswarm.core.membership import Outage
from zswarm.faults import plan as plans
from zswarm.faults.plan import Entry, Fault, FaultPlan, Timed
from zswarm.launch.netns import Links, NetnsError, Shape
from zswarm.params import Params

STOPPING_POLL_S = 0.05  # how often a stopped process due to start again is looked at until it has ended
CHAOS_LOOKAHEAD_S = 60.0  # chaos faults are drawn this far ahead of the run's clock


class FaultError(ValueError):
    """A fault that cannot be applied to this run; the message says why."""


class Processes(Protocol):
    """What the injector needs of the processes `up` supervises."""

    def has(self, name: str) -> bool: ...
    def running(self, name: str) -> bool: ...
    def signal(self, name: str, sig: int) -> bool: ...
    def hold(self, name: str) -> None: ...
    def start_again(self, name: str, reason: str) -> None: ...
    def restart(self, name: str, reason: str) -> None: ...
    def alive_agents(self) -> list[int]: ...


class Sink(Protocol):
    def __call__(self, kind: str, subject: str, detail: dict[str, int | float | str | bool]) -> None: ...


def process_name(subject: str) -> str:
    """An Event subject ("agent/3", "world") as the process's name in processes.json ("agent3")."""
    return subject.replace("/", "") if subject.startswith("agent/") else subject


class Injector:
    """The faults of one run: pending planned and chaos faults, and their undoing."""

    def __init__(
        self, processes: Processes, events: Sink, n_agents: int,
        plan: FaultPlan | None = None, links: Links | None = None,
        by_tick: list[Timed] | None = None,
    ) -> None:  # fmt: skip
        self.procs, self.events, self.n_agents = processes, events, n_agents
        self.plan = plan or FaultPlan()
        self.links = links
        self.pending: list[Entry] = list(self.plan.entries) if by_tick is None else []
        # Between ticks: the plan's faults (chaos included), in the order they
        # apply: a tick's faults on agents first (the world sees them go),
        # then the hub's and the monitor's, the router's, the world's own last.
        self.by_tick: list[Timed] | None = None
        if by_tick is not None:
            self.by_tick = sorted(by_tick, key=lambda x: (x.at, _rank(x.fault)))
        self.undo_at: list[tuple[int, int, Callable[[], None]]] = []  # between ticks: undoing by tick
        self.chaos: list[Fault] = []
        self.chaos_until = 0.0
        self.timers: list[tuple[float, int, Callable[[], None]]] = []
        self.restarting: set[str] = set()  # processes a fault killed or stopped and will start again
        self._seq = itertools.count()
        self.frozen: set[str] = set()
        self.now = 0.0  # the newest `step`'s time

    # -- the clock ---------------------------------------------------------
    def step(self, now: float, tick: int, first_tick_at: float | None) -> None:
        """Fire what is due at monotonic time `now`, world tick `tick` (-1
        before the first) and the first tick's time (None before it)."""
        self.now = now
        while self.timers and self.timers[0][0] <= now:
            _, _, fn = heapq.heappop(self.timers)
            self._safely(fn)
        if self.by_tick is not None:
            while self.undo_at and self.undo_at[0][0] <= tick + 1:  # undone before the tick's faults
                _, _, fn = heapq.heappop(self.undo_at)
                self._safely(fn)
            while self.by_tick and self.by_tick[0].at <= tick + 1:  # tick t - 1 has closed
                planned = self.by_tick.pop(0)
                self._safely(functools.partial(self.apply, planned.fault, now, planned), planned.fault.origin)
            return
        elapsed = None if first_tick_at is None else now - first_tick_at
        due = [e for e in self.pending if _due(e.at_tick, e.at_s, tick, elapsed)]
        for e in due:
            self.pending.remove(e)
            self._safely(functools.partial(self._apply_entry, e, now), f"fault[{e.number}]")
        if elapsed is not None and self.plan.chaos is not None:
            if elapsed + CHAOS_LOOKAHEAD_S / 2 > self.chaos_until:
                self.chaos_until = elapsed + CHAOS_LOOKAHEAD_S
                known = {f.origin for f in self.chaos}
                drawn = self.plan.chaos_faults(self.n_agents, self.chaos_until)
                self.chaos += [f for f in drawn if f.origin not in known and (f.at_s or 0.0) >= elapsed]
            for f in [f for f in self.chaos if (f.at_s or 0.0) <= elapsed]:
                self.chaos.remove(f)
                self._safely(functools.partial(self.apply, f, now), f.origin)

    def _apply_entry(self, entry: Entry, now: float) -> None:
        """A planned fault, its fraction drawn from the agents alive now."""
        self.apply(self.plan.resolve(entry, self.n_agents, self.procs.alive_agents()), now)

    def _safely(self, fn: Callable[[], object], origin: str = "") -> None:
        """A planned fault that cannot be applied is an event, not the end of the run."""
        try:
            fn()
        except (FaultError, NetnsError) as exc:
            detail: dict[str, int | float | str | bool] = {"error": str(exc)[:200]}
            if origin:
                detail["origin"] = origin  # a tick held for it opens: it has done all it will
            self.events("fault_failed", "agents", detail)

    def _start_again(self, name: str, origin: str) -> None:
        if self.procs.running(name):
            # Still stopping: its session's close can take seconds (a router
            # frozen meanwhile); it starts again once it has ended.
            self.after(self.now, STOPPING_POLL_S, functools.partial(self._start_again, name, origin))
            return
        self.restarting.discard(name)
        self.procs.start_again(name, origin)

    def after(self, now: float, seconds: float, fn: Callable[[], None]) -> None:
        heapq.heappush(self.timers, (now + seconds, next(self._seq), fn))

    def _later(self, now: float, seconds: float, planned: Timed | None, fn: Callable[[], None]) -> None:
        """Undo a fault: at its plan's tick (between ticks), else after `seconds`."""
        if planned is not None and planned.back is not None:
            heapq.heappush(self.undo_at, (planned.back, next(self._seq), fn))
        else:
            self.after(now, seconds, fn)

    # -- one fault ----------------------------------------------------------
    def check(self, fault: Fault) -> None:
        """Refuse, before anything changes, a fault this run cannot apply."""
        if fault.action in plans.NETWORK_ACTIONS:
            ids = self._link_ids(fault)
            missing = [i for i in ids if self.links is None or not self.links.has(i)]
            if missing:
                raise FaultError(
                    f"agent {missing[0]} has no network namespace: start up with --netns all"
                    " (or a plan that names it) to shape its link"
                )
            needs_netem = fault.action in ("delay", "loss")
            if needs_netem and self.links is not None and not self.links.netem:
                from zswarm.launch.netns import NO_NETEM

                raise FaultError(NO_NETEM)
            return
        for s in fault.subjects:
            if not self.procs.has(process_name(s)):
                raise FaultError(f"this run has no {s} (up did not start it)")

    def apply(self, fault: Fault, now: float, planned: Timed | None = None) -> list[str]:
        """Apply one fault now (with `planned`, as the plan's tick says: its
        missed agents untouched, its undoing at its tick); the subjects it
        touched. FaultError if it cannot."""
        self.check(fault)
        if fault.action in plans.NETWORK_ACTIONS:
            return self._network(fault, now, planned)
        done: list[str] = []
        skip = set(planned.missed) if planned is not None else set()
        for s in fault.subjects:
            if s in skip:
                continue
            name = process_name(s)
            if fault.action in ("kill", "stop"):
                self.procs.hold(name)  # a fault's death is not restarted by supervision
                self._thaw(name)
                sig = signal.SIGKILL if fault.action == "kill" else signal.SIGTERM
                if self.procs.signal(name, sig):
                    if fault.action == "stop" and name in self.frozen:
                        self.procs.signal(name, signal.SIGCONT)
                    done.append(s)
                if fault.restart_after_s is not None:
                    self.restarting.add(name)
                    again = functools.partial(self._start_again, name, fault.origin)
                    self._later(now, fault.restart_after_s, planned, again)
            elif fault.action == "freeze":
                if self.procs.signal(name, signal.SIGSTOP):
                    self.frozen.add(name)
                    done.append(s)
                    if fault.duration_s is not None:
                        thaw = functools.partial(self._thaw, name, fault.origin)
                        self._later(now, fault.duration_s, planned, thaw)
            elif fault.action == "restart":
                self.frozen.discard(name)
                self.procs.restart(name, fault.origin)
                done.append(s)
        self._report(fault, done)
        return done

    def _thaw(self, name: str, origin: str | None = None) -> None:
        if name in self.frozen:
            self.frozen.discard(name)
            if self.procs.signal(name, signal.SIGCONT) and origin is not None:
                subject = f"agent/{name[5:]}" if name.startswith("agent") else name
                self.events("fault_thaw", subject, {"origin": origin})

    def thaw_all(self) -> None:
        for name in list(self.frozen):
            self._thaw(name, "end")

    def _link_ids(self, fault: Fault) -> list[int]:
        if fault.subjects == ("agents",):  # heal with no target: every shaped link
            return [] if self.links is None else list(self.links.made)
        return fault.agent_ids()

    def _network(self, fault: Fault, now: float, planned: Timed | None = None) -> list[str]:
        assert self.links is not None or not self._link_ids(fault)
        skip = {int(s.split("/", 1)[1]) for s in planned.missed} if planned is not None else set()
        ids = [i for i in self._link_ids(fault) if i not in skip]
        for i in ids:
            self._reshape(i, fault.action, fault)
        if fault.action != "heal" and fault.duration_s is not None and ids:
            self._later(now, fault.duration_s, planned, lambda: self._undo(ids, fault))
        done = [f"agent/{i}" for i in ids]
        self._report(fault, done)
        return done

    def _reshape(self, i: int, action: str, fault: Fault | None) -> None:
        assert self.links is not None
        old = self.links.shapes[i]
        if action == "delay" and fault is not None:
            new = replace(old, delay_ms=fault.ms or 0.0, jitter_ms=fault.jitter_ms or 0.0)
        elif action == "loss" and fault is not None:
            new = replace(old, loss_pct=fault.pct or 0.0)
        elif action == "partition":
            new = replace(old, partitioned=True)
        elif action == "undo-delay":
            new = replace(old, delay_ms=0.0, jitter_ms=0.0)
        elif action == "undo-loss":
            new = replace(old, loss_pct=0.0)
        elif action == "undo-partition":
            new = replace(old, partitioned=False)
        else:  # heal
            new = Shape()
        self.links.shape(i, new)

    def _undo(self, ids: list[int], fault: Fault) -> None:
        for i in ids:
            self._reshape(i, f"undo-{fault.action}", None)
        subject = f"agent/{ids[0]}" if len(ids) == 1 else "agents"
        detail: dict[str, int | float | str | bool] = {"origin": fault.origin, "of": fault.action}
        if len(ids) > 1:
            detail["group"] = ",".join(map(str, ids))
        self.events("fault_heal", subject, detail)

    def _report(self, fault: Fault, done: list[str]) -> None:
        detail = fault.detail()
        if len(done) != len(fault.subjects) and fault.subjects != ("agents",):
            detail["missed"] = ",".join(s for s in fault.subjects if s not in done)[:200]
        self.events(f"fault_{fault.action}", fault.subject(), detail)


@dataclass(frozen=True)
class BetweenTicks:
    """A lockstep run's plan as `up` applies it between ticks: the faults by
    tick, the membership they make (the world's --membership outages), and
    the ticks the world holds for a fault on a service (tick, origin, subject)."""

    faults: list[Timed]
    outages: list[Outage]
    holds: list[tuple[int, str, str]]

    def membership(self) -> dict[str, list[list[int | str | None]]]:
        """What `zswarm world --membership` reads."""
        return {"outages": [list(o) for o in self.outages], "holds": [list(h) for h in self.holds]}


def between_ticks(plan: FaultPlan, params: Params, pace: float | None) -> tuple[BetweenTicks | None, str]:
    """A lockstep run's faults by tick and the membership they make, or None
    and why not (nothing said for an empty plan): a time in seconds becomes
    a tick of 1 / pace seconds, and without --pace it cannot."""
    found = plans.lockstep_plan(plan, params.n_agents, params.steps, 1.0 / pace if pace else None)
    if found is not None:
        timed, outages = found
        # Undone at the end at the latest (a freeze past the run's last tick,
        # say): a monitor frozen then still logs the end.
        end = params.steps
        timed = [x if x.back is None or x.back <= end else replace(x, back=end) for x in timed]
        holds = [(x.at, x.fault.origin, s) for x in timed for s in x.fault.subjects if s in plans.SERVICES]
        return BetweenTicks(timed, outages, holds), ""
    if not plan.entries and plan.chaos is None:
        return None, ""
    field = plans.seconds_field(plan, every=True)
    return None, (
        f"the fault plan has a time in seconds ({field}) and lockstep ticks no length without --pace:"
        " its faults land when up sees their tick or time, not between two ticks"
    )


def _rank(fault: Fault) -> int:
    """Where a fault goes among those of its tick: agents, hub and monitor, router, world."""
    order = {"hub": 1, "monitor": 1, "router": 2, "world": 3}
    return max((order.get(s, 0) for s in fault.subjects), default=0)


def _due(at_tick: int | None, at_s: float | None, tick: int, elapsed: float | None) -> bool:
    if at_tick is not None:
        return tick >= at_tick
    return elapsed is not None and at_s is not None and elapsed >= at_s


def live_fault(body: dict[str, object], n_agents: int, alive: list[int], seed: int) -> Fault:
    """A `zswarm fault` request as a fault, validated by the plan's own rules."""
    table = {k: v for k, v in body.items() if k != "op"}
    table["at_s"] = 0.0
    if isinstance(table.get("target"), str) and str(table["target"]).startswith("agent/"):
        table["target"] = "agents:" + str(table["target"])[len("agent/") :]
    try:
        entry = plans.parse_entry("the fault", 1, table)
        plans.FaultPlan(entries=(entry,), source="the request").check(n_agents)
    except plans.PlanError as exc:
        raise FaultError(str(exc)) from None
    return replace(FaultPlan(seed=seed).resolve(entry, n_agents, alive), at_s=None, origin="live")
