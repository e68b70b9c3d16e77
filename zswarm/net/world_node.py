"""`zswarm world`: kinematics, targets and the clock of a distributed swarm.

This module wires `world_logic.WorldLogic` to a transport: the Obs, Roster,
Tick and Event publishers (only under ``zswarm/<swarm>/world/``), the
commands and the agents', monitor's and router's tokens, the tick history's
queryable (`history`), its own token, and with `--checkpoint FILE` the
checkpoint file (`checkpoint`), from which it resumes an unfinished run.
Commands are taken where they arrive; ticks open and close on the main
thread. With `--hardware` it is only a virtual-target server.
docs/runtime.md, "Logs" and "Faults the runtime survives"; docs/hardware.md.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path

from zswarm import wire
from zswarm.core.membership import Membership
from zswarm.net import checkpoint, lifecycle, zconfig
from zswarm.net.agreement import AgentGate
from zswarm.net.checkpoint import CHECKPOINT, CheckpointError, CheckpointFile
from zswarm.net.history import RecordingPublisher, TickHistory
from zswarm.net.reactor import Clock, Reactor
from zswarm.net.transport import PresenceHandler, Publisher, QoS, Transport, TransportFactory
from zswarm.net.world_logic import DEFAULT_DEADLINE, WorldLogic
from zswarm.params import ParamError, Params, add_param_arguments, check_output_file, params_from_args
from zswarm.security import attest


def configure(parser: argparse.ArgumentParser) -> None:
    clock = parser.add_argument_group("clock")
    mode = clock.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="wait for every live agent each tick (default)")
    mode.add_argument("--rate", type=float, metavar="HZ", help="real-time: a fixed tick rate")
    clock.add_argument(
        "--deadline", type=float, default=DEFAULT_DEADLINE,
        help="lockstep: the freeze timeout, seconds to wait for the commands of agents alive by their"
        f" tokens (default {DEFAULT_DEADLINE:g}); agents wait half of it for the states, the hub 0.4",
    )  # fmt: skip
    clock.add_argument("--pace", type=float, metavar="HZ", help="lockstep: cap the tick rate")
    clock.add_argument(
        "--membership", metavar="FILE",
        help="lockstep: a fault plan's outages and faults on services, as zswarm up writes them (JSON"
        ' {"outages": [[agent, from_tick, to_tick or null], ...], "holds": [[tick, origin, subject], ...]},'
        " or the outages' list alone): each tick's roster is the plan's, and a tick at which it changes,"
        " or a service's fault lands, waits for it",
    )  # fmt: skip
    start = parser.add_argument_group("start and end")
    start.add_argument(
        "--wait-agents", type=int, metavar="N",
        help="start when this many agents are alive (default: all N)",
    )  # fmt: skip
    start.add_argument(
        "--start-timeout", type=float, default=60.0,
        help="seconds to wait for them; then start with those present (default 60)",
    )  # fmt: skip
    start.add_argument("--wait-monitor", action="store_true", help="also wait for a monitor before tick 0")
    start.add_argument("--summary", metavar="FILE", help="write Xi, Theta and late ticks as JSON at the end")
    attest.add_world_arguments(start)
    start.add_argument(
        "--checkpoint", metavar="FILE",
        help="write the world's state here at every tick; resume from it if it holds this run's",
    )  # fmt: skip
    hw = parser.add_argument_group("hardware mode (docs/hardware.md)")
    hw.add_argument(
        "--hardware", action="store_true",
        help="only a virtual-target server: agents drive their own bodies and report their poses",
    )  # fmt: skip
    hw.add_argument(
        "--target-at", action="append", metavar="X,Y",
        help="hardware mode: start a target here (arena units; once per target)",
    )  # fmt: skip
    zconfig.add_zenoh_arguments(parser)
    add_param_arguments(parser)


def targets_at(args: argparse.Namespace, params: Params) -> list[tuple[float, float]] | None:
    """The targets' start positions given with --target-at, checked."""
    given = args.target_at
    if not given:
        return None
    if not args.hardware:
        raise ParamError("--target-at is a hardware-mode option: add --hardware")
    if len(given) != params.n_targets:
        raise ParamError(f"--target-at given {len(given)} time(s) for J = {params.n_targets} target(s)")
    out = []
    for text in given:
        try:
            x, y = (float(v) for v in text.split(","))
        except ValueError:
            raise ParamError(f"--target-at={text!r} is not X,Y (two numbers)") from None
        if not (0.0 <= x <= params.arena and 0.0 <= y <= params.arena):
            raise ParamError(f"--target-at={text!r} is outside the arena [0, {params.arena}]^2")
        out.append((x, y))
    return out


Hold = tuple[int, str, str]  # a planned fault on a service: the tick it lands before, its origin, its subject


def load_membership(path: str, args: argparse.Namespace, params: Params) -> tuple[Membership, list[Hold]]:
    """The outages and service faults of --membership, checked (ParamError naming what is wrong)."""
    if args.rate is not None or args.hardware:
        raise ParamError("--membership is a lockstep option: leave out --rate and --hardware")
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ParamError(f"--membership {path} cannot be read: {exc.strerror}") from None
    except (ValueError, UnicodeDecodeError):
        raise ParamError(f"--membership {path} is not JSON") from None
    holds: list[Hold] = []
    if isinstance(data, dict):
        extra = sorted(set(data) - {"outages", "holds"})
        raw = data.get("holds", [])
        good = isinstance(raw, list) and all(
            isinstance(h, list) and len(h) == 3 and type(h[0]) is int and h[0] >= 0
            and isinstance(h[1], str) and isinstance(h[2], str) for h in raw
        )  # fmt: skip
        if extra or not good:
            what = (
                f"unknown field {extra[0]!r}" if extra else "holds must be a list of [tick, origin, subject]"
            )
            raise ParamError(f"--membership {path}: {what}")
        holds = [(h[0], h[1], h[2]) for h in raw]
        data = data.get("outages", [])
    ok = isinstance(data, list) and all(
        isinstance(o, list) and len(o) == 3 and isinstance(o[0], int) and isinstance(o[1], int)
        and (o[2] is None or isinstance(o[2], int)) and not any(isinstance(v, bool) for v in o)
        for o in data
    )  # fmt: skip
    if not ok:
        raise ParamError(f"--membership {path}: must be a list of [agent, from_tick, to_tick or null]")
    try:
        return Membership.of(params.n_agents, [(o[0], o[1], o[2]) for o in data]), holds
    except ParamError as exc:
        raise ParamError(f"--membership {path}: {exc}") from None


def check_clock(args: argparse.Namespace, params: Params) -> None:
    if args.rate is not None and not 0.1 <= args.rate <= 1000:
        raise ParamError(f"--rate={args.rate} is not allowed: a tick rate in [0.1, 1000] Hz")
    if not 0.01 <= args.deadline <= 60:
        raise ParamError(f"--deadline={args.deadline} is not allowed: seconds in [0.01, 60]")
    if args.pace is not None and not 0.1 <= args.pace <= 10000:
        raise ParamError(f"--pace={args.pace} is not allowed: a tick rate in [0.1, 10000] Hz")
    if args.wait_agents is not None and not 0 <= args.wait_agents <= params.n_agents:
        raise ParamError(f"--wait-agents={args.wait_agents} is not allowed: in [0, N={params.n_agents}]")
    if not 0 <= args.start_timeout <= 3600:
        raise ParamError(f"--start-timeout={args.start_timeout} is not allowed: seconds in [0, 3600]")


def wire_world(
    logic: WorldLogic, transport: Transport, log: Publisher, clock: Clock = time.monotonic,
    checkpoint_file: Publisher | None = None, history: TickHistory | None = None,
    follow_router: bool = True, admit: Callable[[Reactor, PresenceHandler], PresenceHandler] | None = None,
) -> Reactor:  # fmt: skip
    """`admit`: a door before the logic's agent tokens (the parameter check,
    `agreement.AgentGate`), given the reactor and the logic's handler."""
    r = Reactor(logic, transport, log, clock)
    keys = logic.keys
    history = history if history is not None else TickHistory()
    r.publish(keys.roster, QoS.CONTROL)
    r.publish(keys.tick, QoS.MONITOR)
    r.pubs[keys.tick] = RecordingPublisher(r.pubs[keys.tick], history)
    r.publish(logic.event_key, QoS.MONITOR)
    if checkpoint_file is not None:
        r.pubs[CHECKPOINT] = checkpoint_file
    for key in logic.obs_keys:
        r.publish(key, QoS.CONTROL)
    transport.queryable(keys.history, history.answer)
    on_agent = r.on_presence(logic.on_alive)
    transport.follow(keys.all_agent_alive, admit(r, on_agent) if admit is not None else on_agent)
    transport.follow(keys.monitor_alive, r.on_presence(logic.on_monitor))
    if logic.want_monitor:  # the end waits for a monitor to say it logged it
        transport.subscribe(keys.event("monitor"), r.on(logic.on_monitor_event))
    transport.follow(keys.hub_alive, r.on_presence(logic.on_hub))
    if logic.fault_holds:  # up says when it applied a planned fault on a service
        transport.subscribe(keys.event("up"), r.on(logic.on_up_event))
    if follow_router:  # a peer swarm does not go through a router: losing one cuts nobody off
        transport.follow(keys.router_alive, r.on_presence(logic.on_router))
    if logic.hardware:  # agents move themselves: their poses, no commands
        transport.expect(keys.pose(i) for i in range(logic.params.n_agents))
        transport.subscribe(keys.all_poses, r.on(logic.on_pose))
    else:
        transport.expect(keys.cmd(i) for i in range(logic.params.n_agents))
        transport.subscribe(keys.all_cmds, r.on(logic.on_cmd))
    transport.token(keys.world_alive)
    return r


def write_summary(path: Path, summary: dict[str, object]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    os.replace(tmp, path)


def resume_from(path: Path, params: Params, swarm: str) -> checkpoint.Checkpoint | None:
    """The checkpoint to resume from: None for no file or a finished run's
    (a new run then overwrites it); another run's is refused."""
    try:
        cp = checkpoint.load(path, params, swarm)
    except CheckpointError as err:
        raise ParamError(f"--checkpoint {path}: {err}; remove it or give another file") from None
    if cp is not None and cp.t >= params.steps:
        lifecycle.log("world", f"{path} holds a finished run: starting a new one")
        return None
    return cp


def run(
    args: argparse.Namespace, transport: TransportFactory | None = None, stop: threading.Event | None = None
) -> int:
    params = params_from_args(args)
    params.require_sync("the live swarm (zswarm world)")
    check_clock(args, params)
    starts = targets_at(args, params)
    zconfig.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)
    # Every file it writes, checked before anything connects (a bad path would end the run at its end).
    cp_path = check_output_file(args.checkpoint, "--checkpoint") if args.checkpoint else None
    if args.summary:
        check_output_file(args.summary, "--summary")
    resume = resume_from(cp_path, params, args.swarm) if cp_path is not None else None
    signer = attest.signer_of(args)
    members, holds = load_membership(args.membership, args, params) if args.membership else (None, [])

    def body(shell: lifecycle.Shell) -> int:
        transport = shell.open_transport(params=params)
        now = time.monotonic()
        logic = WorldLogic(
            params, keys, now, rate=args.rate, deadline=args.deadline, pace=args.pace,
            wait_agents=args.wait_agents, wait_monitor=args.wait_monitor, start_timeout=args.start_timeout,
            wall_offset=time.time() - now, checkpoints=cp_path is not None,
            fingerprint=checkpoint.fingerprint(params, args.swarm), resume=resume, signer=signer,
            hardware=args.hardware, targets_at=starts, members=members, holds=holds,
            lease=args.lease_ms / 1000.0, authenticated=zconfig.logs_in(args),
        )  # fmt: skip
        cp_file = (
            shell.enter(CheckpointFile(cp_path, lambda text: lifecycle.log("world", f"error: {text}")))
            if cp_path is not None
            else None
        )

        def admit(r: Reactor, on_agent: PresenceHandler) -> PresenceHandler:
            def refuse(i: int, why: str) -> None:
                what = why if why.startswith("the wire") else f"its parameters differ from the world's: {why}"
                lifecycle.log("world", f"agent {i} refused: {what}")
                detail: dict[str, str | int | float | bool] = {"why": why[:200]}
                event = wire.Event(-1, time.time(), "world", "agent_refused", f"agent/{i}", detail)
                r.pubs[logic.event_key].put(event.encode())

            def say(text: str) -> None:
                lifecycle.log("world", text)

            return AgentGate(transport, keys, params, on_agent, say, refuse).on_alive

        reactor = wire_world(logic, transport, lifecycle.LogLines("world"), checkpoint_file=cp_file,
                             follow_router=args.mode != "peer", admit=admit)  # fmt: skip
        monitor = " and a monitor" if args.wait_monitor else ""
        since = f", to resume at tick {resume.t}" if resume is not None else ""
        posed = " to report their poses (hardware mode)" if args.hardware else ""
        if members is not None:
            lifecycle.log(
                "world",
                f"the fault plan's membership: {len(members.outages)} outage(s) and {len(holds)} fault(s)"
                f" on services from {args.membership}",
            )
        lifecycle.log("world", f"waiting for {logic.want_agents} agent(s){posed}{monitor}{since}")
        try:
            reactor.serve(shell.watch.check)
        finally:  # interrupted: a tick stepped is a tick logged
            with contextlib.suppress(Exception):
                reactor.call(logic.take_unsent)
        if cp_file is not None and logic.step.t >= params.steps:  # a restart then starts a new run
            reactor.call(lambda: [(CHECKPOINT, logic.checkpoint())])
        summary = logic.summary()
        lifecycle.log("world", "end: " + json.dumps(summary))
        if args.summary:
            try:
                write_summary(Path(args.summary), summary)
            except OSError as exc:  # a full disk: the run has ended well, its result is in the log line above
                lifecycle.log(
                    "world", f"error: cannot write the summary {args.summary}: {exc.strerror or exc}"
                )
                with contextlib.suppress(OSError):
                    Path(args.summary).with_suffix(".tmp").unlink()
        return 0

    return lifecycle.run_process(args, "world", body, transport, stop)
