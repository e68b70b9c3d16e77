"""A terminal tool's connection to a swarm: the Zenoh flags, one session, closed at the end.

The tools open their session from the flags (`zconfig`) with the runtime's
`lifecycle.open_session`, but without the rest of its process shell: they
run in the foreground, Ctrl-C ends them, and the session is closed however
they end. They wait for their router at most `--connect-timeout` seconds
(default 10), saying what they wait for after the first second
(docs/runtime.md, "Processes and keys").
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
from collections.abc import Callable, Iterator
from typing import Any

from zswarm import wire
from zswarm.net import lifecycle, zconfig
from zswarm.net.agreement import check_world
from zswarm.net.zenoh_transport import ZenohTransport
from zswarm.params import Params, params_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The Zenoh flags, and `--config` for the run's parameters (optional)."""
    zconfig.add_zenoh_arguments(parser, connect_timeout=zconfig.TOOL_CONNECT_TIMEOUT)
    parser.add_argument(
        "--config", metavar="FILE",
        help="the run's params.toml: decode with its bounds (arena, N, J) instead of open ones",
    )  # fmt: skip


def add_format(parser: argparse.ArgumentParser) -> None:
    """`--format text|json`: json is JSON Lines, one object a line, for `jq` and scripts."""
    parser.add_argument("--format", choices=("text", "json"), default="text",
                        help="text (default) or json: JSON Lines, one object a line")  # fmt: skip


def _finite(value: Any) -> Any:
    """JSON has no infinity nor NaN: they go as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def emit(record: dict[str, Any]) -> None:
    """One JSON Lines record on stdout, flushed (a pipe reads each as it comes)."""
    print(json.dumps(_finite(record), separators=(",", ":"), allow_nan=False), flush=True)


def params(args: argparse.Namespace) -> Params | None:
    return params_from_args(args) if args.config else None


@contextlib.contextmanager
def transport(args: argparse.Namespace, name: str) -> Iterator[ZenohTransport]:
    """The tool's session as a transport; StartError when no router answers in time."""
    zconfig.check_zenoh_arguments(args)
    wire.check_swarm(args.swarm)
    t = ZenohTransport(lifecycle.open_session(args, name, announce=False))
    try:
        yield t
    finally:
        t.close()


def agreement(args: argparse.Namespace, t: ZenohTransport, name: str) -> Callable[[], None]:
    """With --config: a check (call it from the tool's loop) that raises
    `ParamsDiffer` once the world turns out to run other parameters; without,
    one that does nothing (the tool reads any swarm)."""
    given = params(args)
    if given is None:
        return lambda: None
    return check_world(t, wire.Keys(args.swarm), given, f"this {name}", name).check
