"""`zswarm agent --id I`: one agent as its own process (a robot's brain).

This module wires `agent_logic.AgentLogic` to a transport: it declares the
agent's publishers (all under ``zswarm/<swarm>/agent/<I>/``), its
subscriptions and its token, and on the main thread keeps the states
subscription in step with the hub: subscribed exactly while no hub is
there to read. Every message is handled where it arrives (`reactor`).

With `--body KIND` the agent is in hardware mode (docs/hardware.md): it
drives that body (a simulated one, a ROS 2 robot, or a plug-in:
`zswarm.body.plugin`) and publishes its Pose instead of Cmds, within the
safety flags `--stale-s` and `--geofence`; however the process ends
(SIGTERM included) it stops the body first, before its session closes.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import dataclasses
import gc
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from zswarm import wire
from zswarm.body import BODIES, plugin, start_of
from zswarm.body.safety import Geofence
from zswarm.core import strategy
from zswarm.net import counters, lifecycle, zconfig
from zswarm.net.agent_logic import AgentLogic
from zswarm.net.agreement import check_world
from zswarm.net.reactor import Clock, Reactor
from zswarm.net.transport import Closeable, Publisher, QoS, Transport, TransportFactory
from zswarm.params import ParamError, Params, add_param_arguments, params_from_args
from zswarm.security import attest

if TYPE_CHECKING:
    from zswarm.net.pilot import Pilot

# How long a new agent started with --hub waits for the hub's token (at most:
# its first Obs ends the wait) before it reads the other agents directly.
HUB_GRACE = 5.0
# How often an agent's main thread looks at its parent when nothing else is
# due. Each wake-up of a process that has not run for a while costs a
# fraction of a millisecond (cold caches), paid by every agent: at the
# default quarter second they add up to a few percent of the machine with
# 200 agents. The kernel ends an agent of `zswarm up` with its parent anyway
# (lifecycle.ParentWatch), so the look matters only where it cannot; and at
# the stats period (1 s by default) the look falls on the counter report's
# wake-up.
AGENT_POLL = 1.0
# How often (at most) the agent's main thread runs a full garbage collection.
# Besides cycles, a full collection empties the interpreter's free lists,
# where CPython 3.11 keeps every freed tuple of exactly 20 items (up to 2000:
# 0.4 MiB) and never hands one out again; an agent of a 20-agent swarm frees
# a few every tick (a roster, a bundle's columns), hundreds a second in
# lockstep, and what they fill between two collections stays resident.
# Each collection freezes what survived it (`gc.freeze`), so the next walks
# only what was made since: tens of microseconds. Without it every
# collection walked everything made after start-up (the session, the
# modules a run imports on first use, the logic's tables): most of the main
# thread's CPU, a quarter of an agent's at 7 ticks a second
# (docs/scaling.md, "Where an agent's tick goes").
COLLECT_PERIOD = 0.1
# Every this many seconds a collection first unfreezes everything, so that a
# cycle among objects frozen earlier that has since become garbage is still
# freed: what freezing can keep alive is bounded by what a minute makes.
UNFREEZE_PERIOD = 60.0
BODY = "body"  # the key a body's wake-up is handled under (no message: the pilot asks the body)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--id", type=int, required=True, help="this agent's id, 0 <= ID < N")
    parser.add_argument(
        "--hub", action="store_true",
        help="read the others' states from the hub's bundle while a hub is alive (one machine)",
    )  # fmt: skip
    hw = parser.add_argument_group("hardware mode (docs/hardware.md)")
    hw.add_argument(
        "--body", metavar="KIND",
        help=f"drive this body and report its pose (the world runs with --hardware): {', '.join(BODIES)},"
        " a body another package registers, or module:Class",
    )  # fmt: skip
    hw.add_argument(
        "--body-config", metavar="FILE",
        help="the body's configuration, a TOML table ([agents.<id>] overrides it for one agent)",
    )  # fmt: skip
    hw.add_argument(
        "--body-option", action="append", default=[], metavar="KEY=VALUE",
        help="one field of the body's configuration (repeatable; over --body-config)",
    )  # fmt: skip
    hw.add_argument(
        "--stale-s", type=float, default=1.0,
        help="stop the body after this many seconds without an Obs (default 1)",
    )  # fmt: skip
    hw.add_argument(
        "--geofence", type=float, default=0.0, metavar="MARGIN",
        help="turn the body back when it is less than MARGIN inside the walls (default 0: the walls)",
    )  # fmt: skip
    counters.add_stats_argument(parser)
    attest.add_agent_arguments(parser)
    lifecycle.add_sched_argument(parser, "batch")
    zconfig.add_zenoh_arguments(parser)
    add_param_arguments(parser)


class AgentWiring:
    """An agent's logic on a transport: its reactor, and the states
    subscription that follows the hub (`maintain`, main thread only)."""

    def __init__(self, logic: AgentLogic, transport: Transport, log: Publisher,
                 clock: Clock = time.monotonic) -> None:  # fmt: skip
        self.logic, self.transport, self.log = logic, transport, log
        self.reactor = r = Reactor(logic, transport, log, clock)
        keys, i = logic.keys, logic.id
        # Publishers first: a handler may publish as soon as it is subscribed.
        r.publish(keys.state(i), QoS.CONTROL)
        r.publish(keys.cmd(i), QoS.CONTROL)
        r.publish(keys.stats(i), QoS.STATS)
        r.publish(logic.event_key, QoS.MONITOR)  # partial decisions, a quarantine it imposes (quarantine.py)
        if logic.pilot is not None:
            r.publish(keys.pose(i), QoS.CONTROL)
        transport.follow(keys.all_agent_alive, r.on_presence(logic.on_alive))
        transport.follow(keys.world_alive, r.on_presence(logic.on_world))
        transport.subscribe(keys.obs(i), r.on(logic.on_obs))
        if logic.use_hub:
            transport.follow(keys.hub_alive, r.on_presence(logic.on_hub))
            transport.subscribe(keys.hub_states, r.on(logic.on_bundle))
        self.states: list[Closeable] = []
        self.maintain()
        # Declared last: whoever sees the token can rely on the subscriptions.
        transport.token(keys.agent_alive(i))

    def maintain(self) -> None:
        """Subscribe to the others' states exactly while the logic wants them
        directly. Main thread only, never under the lock or in a callback."""
        logic = self.logic
        with self.reactor.lock:
            want = logic.reads_directly()
        if want == bool(self.states):
            return
        keys = logic.keys
        if want:
            # Remote states only: its own would come back inside its own put
            # (the local copy is authoritative anyway).
            others = (keys.state(j) for j in range(logic.params.n_agents) if j != logic.id)
            self.states = [
                self.transport.expect(others),
                self.transport.subscribe(keys.all_states, self.reactor.on(logic.on_state), remote_only=True),
            ]
            if logic.use_hub:
                self.log.put(b"no hub alive: reading the other agents' states directly")
        else:
            for sub in reversed(self.states):
                sub.close()
            self.states = []
            self.log.put(b"reading the hub's bundles")
        self.reactor.call(lambda: logic.reading_directly(want))


def body_setup(args: argparse.Namespace, params: Params) -> plugin.BodySetup | None:
    """Hardware mode's body from the flags, checked (None without --body); no session yet."""
    if not 0 < args.stale_s <= 3600:
        raise ParamError(f"--stale-s={args.stale_s} is not allowed: seconds in (0, 3600]")
    Geofence(params.arena, args.geofence)
    if args.body is None:
        if args.body_config is not None or args.body_option:
            raise ParamError("--body-config and --body-option configure a --body")
        return None
    config, source = plugin.load_config(args.body_config, args.id, args.body_option)
    setup = plugin.BodySetup(args.id, params, start_of(args.id, params), config, source)
    plugin.check(args.body, setup)
    return setup


def make_pilot(args: argparse.Namespace, params: Params, keys: wire.Keys, now: float,
               session: Any = None, wake: Any = None) -> Pilot | None:  # fmt: skip
    """Hardware mode's body and safety rules from the flags (None without --body)."""
    setup = body_setup(args, params)
    if setup is None:
        return None
    from zswarm.net.pilot import Pilot  # only for an agent with a body

    setup = dataclasses.replace(setup, session=session, wake=wake or setup.wake)
    body = plugin.make(args.body, setup)
    return Pilot(args.id, params, keys, body, now, tick_hz=float(getattr(body, "tick_hz", 1.0)),
                 stale_s=args.stale_s, fence=Geofence(params.arena, args.geofence))  # fmt: skip


def memory() -> str:
    """This process's resident memory now and at its peak (Linux), for its last log line."""
    try:
        status = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines())
        now, peak = (int(status[f].split()[0]) / 1024 for f in ("VmRSS", "VmHWM"))
    except (OSError, KeyError, ValueError):
        return "resident memory unknown"
    return f"resident memory {now:.1f} MiB (peak {peak:.1f} MiB)"


class Collector:
    """A full garbage collection at most every `period` seconds, freezing
    what survives it, and every `unfreeze` seconds one over everything
    (COLLECT_PERIOD and UNFREEZE_PERIOD say why)."""

    def __init__(
        self, clock: Clock, period: float = COLLECT_PERIOD, unfreeze: float = UNFREEZE_PERIOD
    ) -> None:
        self.clock, self.period, self.unfreeze = clock, period, unfreeze
        self.due = clock() + period
        self.thaw_due = clock() + unfreeze

    def __call__(self) -> None:
        now = self.clock()
        if now >= self.due:
            if now >= self.thaw_due:
                gc.unfreeze()
                self.thaw_due = now + self.unfreeze
            gc.collect()
            gc.freeze()
            self.due = now + self.period


def release_startup_memory() -> bool:
    """Give back to the system the memory start-up freed; False where there
    is no `malloc_trim` to do it (not glibc).

    Importing compiles the modules (from source, where there is no bytecode
    cache) and parsing builds parsers and a config; what they freed stays
    in glibc's heap, counted in the resident set, unless it is trimmed
    (docs/scaling.md, "Memory"). What start-up made and kept is frozen
    (`gc.freeze`): no later collection walks it. Run once, before the
    session opens.
    """
    gc.collect()
    gc.freeze()
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        return False
    trim(0)  # 1 if it released pages, 0 if there were none to release
    return True


def run(
    args: argparse.Namespace, transport: TransportFactory | None = None, stop: threading.Event | None = None
) -> int:
    params = params_from_args(args)
    params.require_sync("the live swarm (zswarm agent)")
    if not 0 <= args.id < params.n_agents:
        raise ParamError(f"--id={args.id} is not allowed: an agent id in [0, N) = [0, {params.n_agents})")
    counters.check_stats_period(args)
    zconfig.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)
    name = f"agent {args.id}"
    verifier = attest.verifier_of(args)

    body_setup(args, params)  # bad flags are refused before anything opens (the body's module loaded)
    # Its strategy's module too, before start-up's memory is released (a plug-in names it, module:attr).
    strategy.load(params.strategy)

    def body(shell: lifecycle.Shell) -> int:
        release_startup_memory()
        transport = shell.open_transport(params=params)
        now = time.monotonic()
        woken: list[Callable[[], None]] = []  # the reactor's, once it is there

        def wake() -> None:
            if woken:
                woken[0]()

        pilot = make_pilot(args, params, keys, now, session=getattr(transport, "session", None), wake=wake)
        logic = AgentLogic(args.id, params, keys, now, use_hub=args.hub, stats_period=args.stats_period,
                           pilot=pilot, verifier=verifier, hub_grace=HUB_GRACE,
                           wall_offset=time.time() - now, authenticated=zconfig.logs_in(args))  # fmt: skip
        shell.at_end(lambda: lifecycle.log(name, f"stopped after {logic.cmds} command(s); {memory()}"))
        agent = AgentWiring(logic, transport, lifecycle.LogLines(name))
        if pilot is not None:
            on_body = agent.reactor.on(logic.on_body)
            woken.append(lambda: on_body(BODY, b""))
        # Ends the agent (ParamsDiffer) if the world runs other parameters or another wire.
        check_world(transport, keys, params, "this agent", name, on_differ=agent.reactor.fail)
        # Registered after the transport, so it runs before the session
        # closes: the body stops first, however the process ends.
        shell.at_end(lambda: stop_body(agent))
        lifecycle.log(name, f"up on swarm {args.swarm!r}, prefix {keys.agent_prefix(args.id)}")
        collect = Collector(time.monotonic)

        def after_turn() -> None:
            agent.maintain()
            collect()

        agent.reactor.serve(shell.watch.check, after_turn, poll=AGENT_POLL)
        return 0

    return lifecycle.run_process(args, name, body, transport, stop)


def stop_body(agent: AgentWiring) -> None:
    """Stop the body (under the lock), then try to say so on the wire, then close the body."""
    with agent.reactor.lock:
        out = agent.logic.shutdown()
    with contextlib.suppress(Exception):  # the body is stopped; the message is a courtesy
        for key, msg in out:
            agent.reactor.pubs[key].put(msg.encode())
    pilot = agent.logic.pilot
    close = getattr(pilot.body, "close", None) if pilot is not None else None
    if close is not None:
        close()  # a body with a link of its own sends its last stop and leaves, before the session closes
