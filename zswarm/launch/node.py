"""A process started with ``--plan FILE``: its flags filled in from the plan.

This module owns how a plan reaches one process: for each of `zswarm agent`,
`world`, `monitor`, `hub` and `router`, `zswarm.cli` calls `with_plan` first, which finds
the process in the plan (the agent by its `--id`) and takes from it every
flag the command line left at its default; a flag given on the command line
wins. It also checks, before anything starts, that every process's command
line in a plan is one its command accepts (`check_flags`).
docs/deployment.md, "Launch files".
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NoReturn

if TYPE_CHECKING:
    from zswarm.launch.plan import Plan, Process

# `zswarm.launch.plan` is imported where a plan is read: a process started
# without --plan (every one under `zswarm up`) never loads it.

Configure = Callable[[argparse.ArgumentParser], None]

# The processes a plan starts, by kind: the module of each one's command
# (`configure(parser)` and `run(args)`); `zswarm.cli` registers them too.
PROCESS_COMMANDS = {
    "agent": "zswarm.net.agent_node",
    "world": "zswarm.net.world_node",
    "monitor": "zswarm.net.monitor_node",
    "hub": "zswarm.net.hub_node",
    "router": "zswarm.net.router",
}


class _Refusing(argparse.ArgumentParser):
    """A parser whose errors are raised, not printed and exited on."""

    def error(self, message: str) -> NoReturn:
        from zswarm.launch.plan import LaunchError

        raise LaunchError(message)


def configure_of(kind: str) -> Configure:
    module: Any = importlib.import_module(PROCESS_COMMANDS[kind])
    configure: Configure = module.configure
    return configure


def parse_planned(plan: Plan, proc: Process, configure: Configure | None = None) -> argparse.Namespace:
    """The process's command line from the plan, parsed by its own command's parser."""
    from zswarm.launch.plan import LaunchError

    parser = _Refusing(prog=f"zswarm {proc.kind}")
    (configure or configure_of(proc.kind))(parser)
    try:
        return parser.parse_args(plan.argv(proc)[1:])
    except LaunchError as exc:
        raise LaunchError(f"{proc.entry}, field flags: zswarm {proc.kind} refuses them: {exc}") from None


def check_flags(plan: Plan) -> None:
    """Refuse a plan any of whose processes' flags its command would refuse."""
    for proc in plan.processes:
        parse_planned(plan, proc)


def defaults_of(configure: Configure) -> dict[str, Any]:
    parser = argparse.ArgumentParser()
    configure(parser)
    return {a.dest: a.default for a in parser._actions if a.dest != "help"}


def with_plan(args: argparse.Namespace, kind: str, configure: Configure) -> argparse.Namespace:
    """`args` with what the plan of ``--plan`` says for this process, where the
    command line left a flag at its default; unchanged without ``--plan``."""
    path = getattr(args, "plan", None)
    if path is None:
        return args
    from zswarm.launch.plan import LaunchError, load

    plan = load(path)
    name = f"agent{args.id}" if kind == "agent" else kind
    proc = plan.find(name)
    if proc is None:
        where = f"agent {args.id}" if kind == "agent" else f"a {kind}"
        raise LaunchError(f"--plan {path}: the plan has no {where}")
    planned = parse_planned(plan, proc, configure)
    defaults = defaults_of(configure)
    for dest, value in vars(planned).items():
        if dest != "plan" and getattr(args, dest, None) == defaults.get(dest):
            setattr(args, dest, value)
    return args
