"""`zswarm up`'s flags as a launch plan: one pure function, `up_plan` (docs/runtime.md).

This module owns what `up` starts and with which flags: a router (unless
`--connect`), the monitor, the dashboard (`--dash`), the recorder
(`--record`), a hub (unless `--no-hub`), the world and N agents, all on this
machine, in a routed plan that `zswarm.launch.start` runs as it runs a
launch file. It reads no file, opens no socket and starts nothing: what
comes from the machine or the moment (free ports, the run directory, the
namespaces' addresses, the lockstep membership of a fault plan) comes in as
a `Setting`.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

from zswarm.launch.netns import Namespaces
from zswarm.launch.plan import LOCAL, Plan, Process
from zswarm.params import Params

SOURCE = "zswarm up"


@dataclass(frozen=True)
class Setting:
    """What `up_plan` takes from outside its flags."""

    run_dir: Path
    router_port: int = 7447  # the router's port when neither --listen nor --connect says
    dash_port: int = 0  # the dashboard's when --dash-port does not say (fixed: a restart keeps the address)
    namespaces: Namespaces | None = None  # the agents that run in network namespaces of their own
    # lockstep: what the world holds each tick for (BetweenTicks.membership: outages, holds)
    membership: dict[str, list[list[int | str | None]]] | None = None


def _port(endpoint: str) -> str:
    return endpoint.rsplit(":", 1)[-1]


def endpoint_of(args: argparse.Namespace, router_port: int) -> str:
    """Where every process reaches the router: --connect's, --listen's, or the free port's."""
    if args.connect:
        return str(args.connect)
    proto = "tls" if args.secure else "tcp"
    return str(args.listen or f"{proto}/127.0.0.1:{router_port}")


def up_plan(args: argparse.Namespace, params: Params, at: Setting) -> Plan:
    """The plan of `zswarm up` with these flags (parsed by `up.configure`),
    its resolved parameters and its `Setting`."""
    run_dir = at.run_dir
    proto = "tls" if args.secure else "tcp"
    endpoint = endpoint_of(args, at.router_port)
    spaces = at.namespaces
    here = LOCAL.name
    plan = Plan(
        source=SOURCE, swarm=args.swarm, mode="routed", lease_ms=args.lease_ms, params=params,
        params_file=run_dir / "params.toml", params_table={}, hosts={here: LOCAL}, connect=endpoint,
        secure_dir=run_dir / "secure" if args.secure else None, secure_fresh=bool(args.secure),
        namespaces=spaces,
    )  # fmt: skip
    if args.insecure:
        plan.warning = (f"warning: an open swarm on {endpoint} (--insecure): whoever reaches it can steer, "
                        "stall or impersonate any process (docs/deployment.md, Security)")  # fmt: skip
    procs = plan.processes
    if not args.connect:
        ends = [f"{proto}/{spaces.host_address(i)}:{_port(endpoint)}" for i in spaces.ids] if spaces else []
        procs.append(Process("router", "router", here, listen=(endpoint, *ends)))
    monitor = ["--log", str(run_dir / "monitor.jsonl"), "--sched", args.sched]
    monitor += ["--positions"] * bool(args.positions) + ["--quiet"] * bool(args.quiet)
    procs.append(Process("monitor", "monitor", here, tuple(monitor)))
    # Before the world: the page and the file then hold the run from its first tick.
    if args.dash:
        dash = ["--run-dir", str(run_dir), "--port", str(args.dash_port or at.dash_port)]
        procs.append(Process("dash", "dash", here, (*dash, *["--controls"] * bool(args.dash_controls))))
    if args.record:
        record = (str(Path(args.record).resolve()), "--overwrite", "--sched", args.sched)
        procs.append(Process("record", "record", here, record))
    if not args.no_hub:  # before the agents: they then read the bundles from their first tick
        procs.append(Process("hub", "hub", here))
    clock = ["--rate", str(args.rate)] if args.rate else ["--lockstep", "--deadline", str(args.deadline)]
    if args.pace and not args.rate:
        clock += ["--pace", str(args.pace)]
    world = [*clock, "--wait-monitor", "--summary", str(run_dir / "summary.json"), "--start-timeout",
             str(args.start_timeout), "--checkpoint", str(run_dir / "world.checkpoint")]  # fmt: skip
    if at.membership is not None:  # lockstep: the world holds each tick for the plan's membership
        path = run_dir / "membership.json"
        plan.files = ((path, json.dumps(at.membership) + "\n"),)
        world += ["--membership", str(path)]
    procs.append(Process("world", "world", here, tuple(world)))
    agent = ("--sched", args.sched, *["--hub"] * (not args.no_hub))
    for i in range(params.n_agents):
        if spaces is not None and i in spaces.ids:
            where = f"{proto}/{spaces.host_address(i)}:{_port(endpoint)}"
            procs.append(Process(f"agent{i}", "agent", here, agent, agent_id=i, connect=where,
                                 prefix=spaces.prefix(i)))  # fmt: skip
        else:
            procs.append(Process(f"agent{i}", "agent", here, agent, agent_id=i))
    return plan
