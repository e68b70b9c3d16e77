"""The `zswarm` command: one subcommand per module, imported only when used.

Each subcommand module (or namespace class) exposes `configure(parser)` and `run(args) -> int`;
the registry below is the one list of them (and of their one-line help), so
`zswarm sim` never pays for importing Zenoh and `zswarm agent` never compiles
the simulator. An error the user can fix ends the command in one line,
``zswarm <command>: error: ...``, with exit code 2 (a bad command line or
file) or 1 (a runtime failure); see `user_error` (docs/development.md, "Layout").
"""

from __future__ import annotations

import argparse
import errno
import importlib
import signal
import sys
import threading
from typing import Any

from zswarm.launch.node import PROCESS_COMMANDS
from zswarm.params import ParamError, StartError

COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("zswarm.sim.commands:sim", "run one configuration in the batch simulator"),
    "sweep": ("zswarm.sim.commands:sweep", "run a parameter grid on every core, resumably"),
    "up": ("zswarm.launch.up", "start router, hub, world, N agents and monitor as processes"),
    "agent": (PROCESS_COMMANDS["agent"], "one agent process"),
    "world": (PROCESS_COMMANDS["world"], "the world process: kinematics and targets"),
    "monitor": (PROCESS_COMMANDS["monitor"], "log every tick and show a live status line"),
    "hub": (PROCESS_COMMANDS["hub"], "bundle each tick's agent states into one message (one machine)"),
    "router": (PROCESS_COMMANDS["router"], "a Zenoh router (the Python package acting as zenohd)"),
    "acl": ("zswarm.security.acl_command", "write router and process configs with access control"),
    "fault": ("zswarm.launch.fault_command", "apply a fault to a running swarm (kill, freeze, restart, ...)"),
    "resilience": ("zswarm.repro.resilience", "Xi and Theta against agents killed and a chaos rate"),
    "report": ("zswarm.faults.report", "a run's timeline: Xi, alive agents, tick time, faults marked"),
    "reproduce": ("zswarm.repro.command", "reproduce the paper's figures and claims"),
    "compare": ("zswarm.repro.compare", "Xi and Theta of strategies on the same seeds and settings"),
    "dash": ("zswarm.dash.command", "a browser dashboard of a running swarm"),
    "record": ("zswarm.record.command", "record a running swarm into an MCAP file (Foxglove's schemas)"),
    "replay": ("zswarm.record.replay", "play a recording back on the dashboard (pause, seek, speed)"),
    "foxglove": ("zswarm.record.live", "serve a running swarm over Foxglove's WebSocket protocol"),
    "render": ("zswarm.record.render", "turn a recording or a sim trace into MP4, GIF or PNG"),
    "topic": ("zswarm.inspect.topic", "the keys of a swarm: list, echo or time one"),
    "top": ("zswarm.inspect.top", "a live table of a swarm's processes"),
    "robots": ("zswarm.repro.robot_processes", "the paper's robot experiment as processes in hardware mode"),
    "ros2-bridge": ("zswarm.ros2.bridge", "republish the swarm as ROS 2 topics on rmw_zenoh's keys"),
    "doctor": ("zswarm.doctor", "check a deployment: router, processes, versions, clocks, TLS files"),
}


def _top_parser() -> argparse.ArgumentParser:
    lines = "\n".join(f"  {name:<10} {help_}" for name, (_, help_) in COMMANDS.items())
    return argparse.ArgumentParser(
        prog="zswarm",
        description="Swarms that search for and track fast, evasive targets.",
        epilog=f"commands:\n{lines}\n\nzswarm COMMAND --help shows a command's flags.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    top = _top_parser()
    if not argv or argv[0] not in COMMANDS:
        top.add_argument("command", choices=sorted(COMMANDS))
        top.parse_args(argv[:1])  # prints usage, or the list on --help
        return 2
    name = argv[0]
    # "package.module" or "package.module:namespace" (a class of static methods)
    module_name, _, attr = COMMANDS[name][0].partition(":")
    module: Any = importlib.import_module(module_name)
    if attr:
        module = getattr(module, attr)
    parser = argparse.ArgumentParser(prog=f"zswarm {name}", description=COMMANDS[name][1])
    module.configure(parser)
    args = parser.parse_args(argv[1:])
    if threading.current_thread() is threading.main_thread():
        # A command started in the background by a shell inherits an ignored
        # SIGINT: Ctrl-C and `kill -INT` must still stop it (exit 130 below).
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        if name in PROCESS_COMMANDS and getattr(args, "plan", None) is not None:
            from zswarm.launch.node import with_plan

            args = with_plan(args, name, module.configure)
        return int(module.run(args))
    except KeyboardInterrupt:
        return 130
    except Exception as exc:
        told = user_error(exc)
        if told is None:
            raise  # a bug: its traceback is what a report needs
        code, text = told
        parser.exit(code, f"zswarm {name}: error: {text}\n")


# What an OSError on a named file says, in words about that file.
_OS_REASONS = {
    errno.ENOENT: "no such file or directory",
    errno.EISDIR: "is a directory, not a file",
    errno.ENOTDIR: "a part of this path is a file, not a directory",
    errno.EEXIST: "exists and is not a directory",
    errno.EACCES: "permission denied",
    errno.EROFS: "on a read-only file system",
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "the disk quota is exceeded",
    errno.EFBIG: "the file is too large for its file system or the file size limit",
}
_FULL = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})  # a write refused for want of room


def user_error(exc: Exception) -> tuple[int, str] | None:
    """(exit code, message) for an error the user can fix: 2 for a bad command
    line or file, 1 for a runtime one (a file that cannot be written, a port
    in use); None for anything else, which is a bug."""
    if isinstance(exc, ParamError):
        return 2, str(exc)
    if isinstance(exc, StartError):
        return 1, str(exc)
    if isinstance(exc, OSError) and exc.filename is not None:
        reason = _OS_REASONS.get(exc.errno or 0, exc.strerror or str(exc))
        return 1, f"{exc.filename}: {reason}"
    if isinstance(exc, OSError) and exc.errno in _FULL:  # a write or a flush: the file is not named
        reason = _OS_REASONS.get(exc.errno or 0, exc.strerror or "no room")
        return 1, f"{reason}: a write failed (free some space, or write elsewhere)"
    zenoh = sys.modules.get("zenoh")  # loaded only by the commands that use it
    if zenoh is not None and isinstance(exc, zenoh.ZError):
        from zswarm.net.zconfig import zenoh_reason

        return 1, f"Zenoh: {zenoh_reason(exc)}"
    return None


if __name__ == "__main__":
    sys.exit(main())
