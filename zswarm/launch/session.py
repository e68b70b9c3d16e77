"""`zswarm up`'s own session beside its processes (docs/runtime.md, docs/faults.md).

This module owns what `up` does while its plan runs (`UpWatch`, a
`zswarm.launch.start.Watch`): its small Zenoh session (`Events`), which
publishes up's events (exits, restarts, faults) and follows the world's
tick; the fault injector (planned, chaos and live faults); the control
endpoint of `zswarm fault`; its messages, and the fault report at the end.
"""

from __future__ import annotations

import argparse
import contextlib
import subprocess
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from zswarm import wire
from zswarm.faults.plan import FaultPlan
from zswarm.launch import netns
from zswarm.launch.control import ControlServer
from zswarm.launch.inject import FaultError, Injector, Timed, live_fault
from zswarm.launch.supervise import Detail, child_env, entry, say
from zswarm.net import lifecycle
from zswarm.net.transport import QoS
from zswarm.net.zenoh_transport import ZenohTransport
from zswarm.params import ParamError, Params

if TYPE_CHECKING:
    from zswarm.launch.start import Launch

# Events of up's router that mean its process ended, or is about to (up
# signalled it), and with it every session's link to it; each comes before
# the router is started again (a restart fault's process_exit does too).
ROUTER_ENDS = frozenset({"fault_kill", "fault_stop", "process_exit"})


class Events:
    """`up`'s own small Zenoh session: it publishes up's Events and follows
    the world's tick (the clock of planned faults).

    Events are held back while no monitor is alive (a monitor being
    restarted, say) and sent once one is, so the log gets them all; a
    fault's Event goes out at once as well, for the world, which holds a
    tick for a planned fault on a service until it hears it was applied.
    The end of up's own router cuts this session too, but Zenoh notices
    that only some milliseconds later, and a put meanwhile is lost: an
    Event that says the router ended (ROUTER_ENDS) forgets every monitor
    seen, so it and the Events after it wait until a monitor's token
    comes again, over the link to the next router.
    """

    def __init__(self, swarm: str, lease_ms: int, endpoint: str, params: Params,
                 zenoh_config: Path | None = None) -> None:  # fmt: skip
        self.params = params
        self.keys = wire.Keys(swarm)
        conf = argparse.Namespace(
            connect=[endpoint], listen=None, mode="client", lease_ms=lease_ms,
            scouting=False, zenoh_config=None if zenoh_config is None else str(zenoh_config), sched=None,
        )  # fmt: skip
        self.transport = ZenohTransport(lifecycle.open_session(conf, "up", announce=False))
        self.out = self.transport.publisher(self.keys.event("up"), QoS.MONITOR)
        self._raw_tick: bytes | None = None
        self._tick = -1
        self.first_tick_at: float | None = None
        self.monitors: set[str] = set()
        self.held: list[wire.Event] = []
        self.said: list[str] = []  # the monitor's words for up to print (its log_full), from Zenoh's thread
        self._subs = [
            self.transport.subscribe(self.keys.tick, self._on_tick),
            self.transport.follow(self.keys.monitor_alive, self._on_monitor),
            self.transport.subscribe(self.keys.event("monitor"), self._on_monitor_event),
        ]

    def _on_monitor_event(self, key: str, payload: bytes) -> None:
        with contextlib.suppress(wire.WireError):
            ev = wire.decode_event(payload, "monitor")
            if ev.kind == "log_full":
                self.said.append(f"error: the monitor cannot write its log {ev.detail.get('log')}: "
                                 f"{ev.detail.get('why')}; it stopped writing it at tick "
                                 f"{ev.detail.get('after')} and the swarm runs on")  # fmt: skip

    def _on_tick(self, key: str, payload: bytes) -> None:
        self._raw_tick = payload  # decoded on the main thread, at most once a loop

    def _on_monitor(self, key: str, present: bool) -> None:
        (self.monitors.add if present else self.monitors.discard)(key)

    def tick(self) -> int:
        raw, self._raw_tick = self._raw_tick, None
        if raw is not None:
            with contextlib.suppress(wire.WireError):
                p = self.params
                self._tick = max(self._tick, wire.decode_tick(raw, p.arena, p.n_agents, p.n_targets).t)
                if self.first_tick_at is None:
                    self.first_tick_at = time.monotonic()
        return self._tick

    def __call__(self, kind: str, subject: str, detail: Detail) -> None:
        event = wire.Event(self._tick, time.time(), "up", kind, subject, dict(list(detail.items())[:16]))
        shown = " ".join(f"{k}={v}" for k, v in detail.items())
        when = f" at tick {self._tick}" if self._tick >= 0 else ""
        if not (kind == "process_exit" and detail.get("code") == 0):  # a normal end: logged, not said
            say(f"{kind} {subject}" + (f" ({shown})" if shown else "") + when)
        if subject == "router" and kind in ROUTER_ENDS:
            self.monitors.clear()
        elif not self.monitors and kind.startswith("fault_"):
            self.out.put(event.encode())  # for the world; the log gets the held copy
        self.held.append(event)
        self.flush()

    def flush(self) -> None:
        if self.monitors:
            for event in self.held:
                self.out.put(event.encode())
            self.held = []

    def close(self) -> None:
        self.transport.close()


class UpWatch:
    """`zswarm up`'s run beside its processes: its events, faults, `zswarm
    fault`, messages and report (a `zswarm.launch.start.Watch`)."""

    def __init__(self, args: argparse.Namespace, log: Path, fault_plan: FaultPlan,
                 by_tick: list[Timed] | None) -> None:  # fmt: skip
        self.args, self.fault_plan, self.by_tick = args, fault_plan, by_tick
        self.log: Path | None = log
        self.label = ""
        self.events: Events | None = None
        self.held: list[tuple[str, str, Detail]] = []  # events before the session is open
        self.injector: Injector | None = None
        self.control: ControlServer | None = None
        self.n_agents = 0

    def event(self, kind: str, subject: str, detail: Detail) -> None:
        if self.events is not None:
            self.events(kind, subject, detail)
        else:
            self.held.append((kind, subject, detail))

    def prepared(self, launch: Launch) -> None:
        links = launch.links
        if (
            links is not None
            and not links.netem
            and any(e.action in ("delay", "loss") for e in self.fault_plan.entries)
        ):
            raise ParamError(f"--faults {self.args.faults}: {netns.NO_NETEM}; nothing was started")

    def router_up(self, launch: Launch) -> None:
        plan = launch.plan
        endpoint = plan.router_endpoint()
        assert endpoint is not None
        say(f"router {endpoint}; run directory {launch.run_dir}")
        secure = plan.secure_dir / "up.json5" if plan.secure_dir is not None else None
        self.events = Events(plan.swarm, plan.lease_ms, endpoint, plan.params, secure)
        for item in self.held:
            self.events(*item)
        self.held = []

    def started(self, launch: Launch) -> None:
        assert launch.kids is not None
        params = launch.plan.params
        self.n_agents = params.n_agents
        self.injector = Injector(launch.kids, self.event, params.n_agents, self.fault_plan, launch.links,
                                 by_tick=self.by_tick)  # fmt: skip
        self.control = ControlServer(launch.run_dir, launch.plan.swarm)
        args = self.args
        mode = f"real-time at {args.rate} Hz" if args.rate else "lockstep"
        hub_note = "" if args.no_hub else "hub, "
        say(f"started {hub_note}world, monitor and {params.n_agents} agents ({mode}, {params.steps} ticks)")
        spaces = launch.plan.namespaces
        if spaces is not None:
            say(f"agents {','.join(map(str, spaces.ids))} run in network namespaces of their own")
        say("Ctrl-C stops every process")

    def step(self, now: float) -> None:
        events, injector, control = self.events, self.injector, self.control
        assert events is not None and injector is not None and control is not None
        tick = events.tick()
        events.flush()
        while events.said:
            say(events.said.pop(0))
        injector.step(now, tick, events.first_tick_at)
        for req in control.pending():
            req.reply.put(_live(req.body, injector, self.n_agents, self.fault_plan.seed, now))

    def restarting(self, name: str) -> bool:
        return self.injector is not None and name in self.injector.restarting

    def release(self) -> None:
        if self.injector is not None:
            self.injector.thaw_all()

    def close(self) -> None:
        if self.control is not None:
            self.control.close()
        if self.events is not None:
            self.events.close()

    def finished(self, launch: Launch) -> None:
        say(f"log: {launch.run_dir / 'monitor.jsonl'}")
        bounded_report(launch.run_dir, self.args.report)


REPORT_S = 60.0  # up's end-of-run report: at most this long, then it is left to `zswarm report`


def bounded_report(run_dir: Path, when: str, limit_s: float = REPORT_S) -> None:
    """`zswarm.faults.report.after_up` in a process of its own, ended by its
    pid past `limit_s`: whatever the log holds, `up` ends in bounded time."""
    if when == "never":
        return
    argv = [*entry()[:-2], "-m", "zswarm.faults.report", str(run_dir), when]
    try:
        proc = subprocess.Popen(argv, env=child_env(), stdin=subprocess.DEVNULL)
    except OSError as exc:
        say(f"no report: cannot start it ({exc.strerror or exc}); zswarm report {run_dir} tries again")
        return
    try:
        proc.wait(limit_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        say(f"no report: not done in {limit_s:g} s; zswarm report {run_dir} makes it")


def _live(body: dict[str, Any], injector: Injector, n_agents: int, seed: int, now: float) -> dict[str, Any]:
    """Apply a `zswarm fault` request (zswarm.launch.fault_command) through the planned faults' code."""
    try:
        fault = live_fault(body, n_agents, injector.procs.alive_agents(), seed)
        done = injector.apply(fault, now)
    except (FaultError, netns.NetnsError) as exc:
        return {"ok": False, "error": str(exc)}
    return {"ok": True, "action": fault.action, "subjects": done}
