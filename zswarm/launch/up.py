"""`zswarm up`: a whole distributed swarm on this machine, with one command (docs/runtime.md).

This module owns the command: its flags, and their way to the one runner.
It resolves and checks the parameters and the fault plan, turns the flags
into a launch plan (`zswarm.launch.from_flags.up_plan`) or reads `--plan
FILE`, and runs it with `zswarm.launch.start.run_plan`, beside up's own
session (`zswarm.launch.session.UpWatch`); `--dry-run` prints what it
would start instead.
"""

from __future__ import annotations

import argparse
import json
import secrets
import shlex
import time
import tomllib
from pathlib import Path
from typing import Any

from zswarm.faults import plan as plans
from zswarm.faults.plan import FaultPlan
from zswarm.launch import capacity, netns
from zswarm.launch.from_flags import Setting, up_plan
from zswarm.launch.inject import between_ticks
from zswarm.launch.plan import LOCAL, endpoint_host, is_loopback
from zswarm.launch.session import UpWatch
from zswarm.launch.start import HostWatch, Launch, Options, Watch, file_plan, run_plan
from zswarm.launch.supervise import RESTART_POLICIES, free_loopback_port, say
from zswarm.net import lifecycle, zconfig
from zswarm.net.world_logic import DEFAULT_DEADLINE
from zswarm.net.world_node import check_clock
from zswarm.params import ParamError, Params, StartError, add_param_arguments, params_from_args

# A live run's length when neither --ticks, --steps nor --config says: the
# simulator's T = 100,000 would take hours at live tick rates.
DEFAULT_TICKS = 3000


def configure(parser: argparse.ArgumentParser) -> None:
    run = parser.add_argument_group("run")
    run.add_argument(
        "--ticks",
        type=int,
        metavar="T",
        help=f"number of ticks (the parameter steps; default {DEFAULT_TICKS} unless --steps or --config say)",
    )
    mode = run.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="world waits for every live agent (default)")
    mode.add_argument("--rate", type=float, metavar="HZ", help="real-time at a fixed tick rate")
    run.add_argument(
        "--deadline", type=float, default=DEFAULT_DEADLINE,
        help=f"lockstep: the freeze timeout, seconds per tick at most (default {DEFAULT_DEADLINE:g};"
        " departures are seen by tokens, docs/faults.md)",
    )  # fmt: skip
    run.add_argument("--pace", type=float, metavar="HZ", help="lockstep: cap the tick rate")
    run.add_argument(
        "--no-hub", action="store_true",
        help="agents read each other's states directly (N^2 messages a tick) instead of through a hub",
    )  # fmt: skip
    lifecycle.add_sched_argument(run, "batch", who="the agents and the monitor")
    run.add_argument("--run-dir", metavar="DIR", help="where config and logs go (default runs/<timestamp>)")
    run.add_argument("--positions", action="store_true", help="log every agent's pose each tick")
    run.add_argument("--quiet", action="store_true", help="no live status line")
    run.add_argument("--start-timeout", type=float, default=120.0, help="seconds to wait for all agents")
    watch = parser.add_argument_group("watching")
    watch.add_argument("--dash", action="store_true", help="serve the browser dashboard too (zswarm dash)")
    watch.add_argument("--dash-port", type=int, default=0, metavar="PORT", help="its port (default: free)")
    watch.add_argument("--dash-controls", action="store_true", help="its kill, freeze and restart buttons")
    watch.add_argument("--record", metavar="FILE", help="record the run into an MCAP file (zswarm record)")
    run.add_argument(
        "--secure", action="store_true",
        help="TLS, a password and a certificate per process, per-agent access control, attested sightings"
        " (files in RUN_DIR/secure; docs/deployment.md, Security)",
    )  # fmt: skip
    run.add_argument(
        "--insecure", action="store_true",
        help="run open even though the router is reached beyond this machine (--listen or --connect not on"
        " loopback), where --secure is the default; said at every start",
    )  # fmt: skip
    z = parser.add_argument_group("zenoh")
    z.add_argument("--swarm", default="default", help="swarm id (key segment)")
    z.add_argument(
        "--listen", metavar="ENDPOINT",
        help="where the embedded router listens (default tcp/127.0.0.1:<free port>)",
    )  # fmt: skip
    z.add_argument("--connect", metavar="ENDPOINT", help="use this running router instead of starting one")
    z.add_argument("--lease-ms", type=int, default=zconfig.DEFAULT_LEASE_MS, help="link lease on every node")
    f = parser.add_argument_group("supervision and faults (docs/faults.md)")
    f.add_argument(
        "--restart", choices=RESTART_POLICIES, default="on-failure",
        help="router, hub, world and monitor: started again when they fail (default on-failure)",
    )  # fmt: skip
    f.add_argument(
        "--restart-agents", choices=RESTART_POLICIES, default="never",
        help="agents: started again when they fail (default never: a dead agent stays dead)",
    )  # fmt: skip
    f.add_argument(
        "--max-restarts", type=int, default=5, metavar="N",
        help="restarts of one process in a row before up gives up on it (default 5)",
    )  # fmt: skip
    f.add_argument("--faults", metavar="FILE", help="a fault plan to run (TOML; deploy/faults/example.toml)")
    f.add_argument(
        "--chaos", type=float, metavar="RATE", help="faults drawn at RATE a minute from the plan's seed"
    )
    shown = f.add_mutually_exclusive_group()
    shown.add_argument(
        "--report", dest="report", action="store_const", const="always", default="faults",
        help="at the end, the fault report (timeline.png and a table) even for a run without faults"
        " (default: only when the run had faults or restarts)",
    )  # fmt: skip
    shown.add_argument("--no-report", dest="report", action="store_const", const="never", default="faults",
                       help="no fault report at the end")  # fmt: skip
    f.add_argument(
        "--netns", choices=("auto", "all", "none"), default="auto",
        help="agents in network namespaces of their own: those the plan's network faults name (auto),"
        " all (for live network faults), none",
    )  # fmt: skip
    p = parser.add_argument_group("launch files (docs/deployment.md)")
    p.add_argument("--plan", metavar="FILE", help="start the processes a launch file gives this host")
    p.add_argument("--host", metavar="NAME", help="with --plan: which of its hosts this is (default: found)")
    p.add_argument(
        "--dry-run", action="store_true",
        help="print every process up would start (host, name, command line); start and write nothing",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="with --dry-run: as one JSON document")
    p.add_argument(
        "--skip-agent-check", action="store_true",
        help=f"start the agents even past this machine's available memory (about {capacity.AGENT_MIB:g} MiB"
        f" each) or {capacity.MAX_AGENTS} agent processes",
    )  # fmt: skip
    add_param_arguments(parser)


def _follow_k(args: argparse.Namespace, fixed: dict[str, Any]) -> str:
    """With k left unset, k = min(default k, N - 1): the default 20 would
    refuse every swarm of 20 or fewer. Returns the log line, or ""."""
    if args.k is not None:
        return ""
    n = args.n_agents
    if args.config:
        try:
            data = tomllib.loads(Path(args.config).read_text())
        except (OSError, ValueError):
            return ""  # params_from_args names what is wrong with the file
        if "k" in data:
            return ""
        n = n if n is not None else data.get("n_agents")
    default = Params()
    n = default.n_agents if n is None else n
    if not isinstance(n, int) or n < 2 or n - 1 >= default.k:
        return ""
    fixed["k"] = n - 1
    return f"k = {n - 1} (N - 1: the default k = {default.k} needs more than {default.k} agents; --k sets it)"


def _services(args: argparse.Namespace) -> list[str]:
    return ["world", "monitor"] + ([] if args.no_hub else ["hub"]) + ([] if args.connect else ["router"])


def _load_plan(args: argparse.Namespace, n_agents: int) -> FaultPlan:
    fault_plan = plans.load(args.faults) if args.faults else FaultPlan()
    if args.chaos is not None:
        fault_plan = fault_plan.with_chaos(args.chaos)
    fault_plan.check(n_agents, _services(args))
    if not 0 <= args.max_restarts <= 100:
        raise ParamError(f"--max-restarts={args.max_restarts} is not allowed: in [0, 100]")
    return fault_plan


def _netns_agents(args: argparse.Namespace, fault_plan: FaultPlan, n_agents: int) -> list[int]:
    """The agents that get their own namespace; ParamError if they cannot have one."""
    ids = {"none": [], "all": list(range(n_agents))}.get(args.netns, fault_plan.network_agents(n_agents))
    if not ids:
        return []
    why = netns.unavailable()
    if why is None and args.connect:
        why = "network faults need the router up starts (not --connect)"
    if why:
        source = f"--faults {args.faults}" if fault_plan.needs_network() else f"--netns {args.netns}"
        raise ParamError(f"{source}: {why}; nothing was started")
    return ids


def _options(args: argparse.Namespace, run_dir: Path) -> Options:
    return Options(run_dir, args.restart, args.restart_agents, args.max_restarts, args.quiet,
                   args.skip_agent_check)  # fmt: skip


def flags_launch(args: argparse.Namespace) -> tuple[Launch, Watch, list[str]]:
    """`up`'s flags, checked, as the launch of this machine's plan, up's
    watch of it, and what to say first. Opens and writes nothing; in a dry
    run it does not ask the system for free namespace addresses either."""
    if args.host is not None:
        raise ParamError("--host goes with --plan only")
    notes: list[str] = []
    zconfig.check_zenoh_arguments(args)  # endpoints that parse, before where they lead is judged
    far = beyond_loopback(args)
    if args.secure and args.insecure:
        raise ParamError("--secure and --insecure: give one of them")
    if far is not None and not args.secure and not args.insecure:
        if args.connect:
            raise ParamError(f"--connect {far}: a router beyond this machine, where the swarm would be open "
                             "to anyone who reaches it; give --insecure to run it open, or start it from a "
                             "launch file with secure = true (docs/deployment.md, Security)")  # fmt: skip
        args.secure = True
        if args.listen.startswith("tcp/"):
            args.listen = "tls/" + args.listen[len("tcp/") :]
        notes.append(f"secure: the router listens on {args.listen}, beyond this machine, so --secure is on "
                     "(--insecure runs the swarm open)")  # fmt: skip
    if args.secure and args.connect:
        raise ParamError("--secure starts its own router with its own certificates: leave out --connect")
    if args.ticks is not None:
        fixed: dict[str, Any] = {"steps": args.ticks}
    elif args.steps is None and not args.config:
        fixed = {"steps": DEFAULT_TICKS}
    else:
        fixed = {}
    k_note = _follow_k(args, fixed)
    params = params_from_args(args, **fixed)
    params.require_sync("the live swarm (zswarm up)")
    args.wait_agents = None
    check_clock(args, params)
    zconfig.check_zenoh_arguments(args)
    fault_plan = _load_plan(args, params.n_agents)
    ids = _netns_agents(args, fault_plan, params.n_agents)
    if args.dash:
        if not 0 <= args.dash_port <= 65535:
            raise ParamError(f"--dash-port={args.dash_port} is not a port: in [0, 65535]")
        if not args.dry_run:  # before anything starts
            lifecycle.check_port_free("127.0.0.1", args.dash_port, "--dash-port")
    notes += [k_note] if k_note else []
    if params.strategy != "paper":
        notes.append(f"strategy {params.strategy}: every agent decides with it; in lockstep the run equals"
                     f" zswarm sim --strategy {params.strategy} (the reference driver)")  # fmt: skip
    between, why_not = (None, "") if args.rate else between_ticks(fault_plan, params, args.pace)
    if why_not:
        notes.append(why_not)
    spaces = None
    if ids:
        try:
            first = 0 if args.dry_run else netns.free_block(ids)
        except netns.NetnsError as exc:
            raise StartError(f"network namespaces: {exc}; nothing was started") from None
        spaces = netns.Namespaces(secrets.token_hex(3), tuple(sorted(ids)), first)
    run_dir = _run_dir(args)
    port = 0 if args.connect or args.listen else free_loopback_port()
    dash_port = free_loopback_port() if args.dash and not args.dash_port else 0
    members = None if between is None else between.membership()
    setting = Setting(run_dir, port, dash_port, spaces, members)
    plan = up_plan(args, params, setting)
    watch = UpWatch(args, run_dir / "monitor.jsonl", fault_plan, None if between is None else between.faults)
    return Launch(plan, LOCAL.name, _options(args, run_dir)), watch, notes


def beyond_loopback(args: argparse.Namespace) -> str | None:
    """The endpoint of --listen or --connect that reaches beyond this machine, if one does."""
    for ep in (args.listen, args.connect):
        if ep and not is_loopback(endpoint_host(ep)):
            return str(ep)
    return None


def plan_launch(args: argparse.Namespace) -> tuple[Launch, Watch, list[str]]:
    """`up --plan FILE`: the launch of this host's share of the file's plan, and its watch."""
    plan, host = file_plan(args, configure)
    return Launch(plan, host, _options(args, _run_dir(args))), HostWatch(plan, host), []


def _run_dir(args: argparse.Namespace) -> Path:
    return Path(args.run_dir or Path("runs") / time.strftime("%Y%m%d-%H%M%S"))


def run(args: argparse.Namespace) -> int:
    if args.json and not args.dry_run:
        raise ParamError("--json goes with --dry-run")
    if args.plan is not None:
        launch, watch, notes = plan_launch(args)
    else:
        launch, watch, notes = flags_launch(args)
    would = launch.check()
    if launch.plan.warning and args.dry_run:
        notes.append(launch.plan.warning)
    if args.dry_run:
        dry_run(launch, [*notes, *([would] if would else [])], args.json)
        return 0
    for note in notes:
        say(note)
    return run_plan(launch, watch)


def dry_run(launch: Launch, notes: list[str], as_json: bool) -> None:
    """What `up` would start, in order: each process's host, name and whole command line."""
    plan = launch.plan
    if plan.namespaces is not None:
        notes.append("the namespaces' addresses are those of the first block; a run takes the first free one")
    commands = launch.commands()
    if as_json:
        doc = {
            "plan": plan.source, "host": launch.host, "run_dir": str(launch.run_dir), "swarm": plan.swarm,
            "mode": plan.mode, "router": plan.router_endpoint(), "notes": notes,
            "processes": [{"name": p.name, "kind": p.kind, "host": p.host,
                           "restart": launch.options.policy(p.kind), "argv": argv} for p, argv in commands],
        }  # fmt: skip
        print(json.dumps(doc, indent=1))
        return
    for note in notes:
        say(note)
    say(f"dry run: {len(commands)} processes of {plan.source} on host {launch.host} (run directory "
        f"{launch.run_dir}); nothing was started or written")  # fmt: skip
    for proc, argv in commands:
        print(f"{proc.host} {proc.name}: {shlex.join(argv)}")
