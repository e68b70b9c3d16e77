"""`zswarm doctor`: check what a deployment needs and say what is wrong in words.

Each check prints one line, ``OK``, ``WARN``, ``FAIL`` or ``SKIP``, and a
sentence (with `--format json`, a JSON object: ``{"status", "check",
"text"}``); the exit status is 1 when any check failed. The checks, in
order: the TLS files given (`tls`), the router, the processes alive on the
swarm, their versions, clock offsets and multicast scouting.
docs/deployment.md, "Doctor" says what each finds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

from zswarm import wire
from zswarm.doctor.multicast import check_multicast
from zswarm.doctor.report import Check, Status, skip
from zswarm.doctor.swarm import (
    Offset,
    Reply,
    alive_sources,
    alive_tokens,
    ask_info,
    check_alive,
    check_clocks,
    check_tcp,
    check_versions,
    endpoint_address,
    listen,
    offsets_from_replies,
    open_session,
)
from zswarm.doctor.tls import check_tls
from zswarm.net import lifecycle, zconfig
from zswarm.params import ParamError

__all__ = [
    "Check",
    "Offset",
    "Reply",
    "Status",
    "alive_sources",
    "check_alive",
    "check_arguments",
    "check_clocks",
    "check_multicast",
    "check_tcp",
    "check_tls",
    "check_versions",
    "configure",
    "diagnose",
    "endpoint_address",
    "offsets_from_replies",
    "open_session",
    "run",
]


def configure(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("doctor")
    g.add_argument("--agents", type=int, metavar="N", help="the swarm should have agents 0..N-1 alive")
    g.add_argument("--timeout", type=float, default=3.0,
                   help="seconds to wait for answers: tokens, versions (default 3)")  # fmt: skip
    g.add_argument("--listen-time", type=float, default=2.0,
                   help="seconds to listen for messages that carry wall time (default 2)")  # fmt: skip
    g.add_argument("--clock-warn", type=float, default=0.1, help="warn above this clock offset (s)")
    g.add_argument("--multicast", metavar="INTERFACE",
                   help="check multicast scouting on this interface (127.0.0.1, eth0, ...)")  # fmt: skip
    g.add_argument("--multicast-address", default="224.0.0.224:7446", help="scouting group (Zenoh's default)")
    g.add_argument("--ca", type=Path, help="CA certificate (PEM) to check")
    g.add_argument("--cert", type=Path, help="certificate (PEM) to check, against --ca and --key")
    g.add_argument("--key", type=Path, help="private key (PEM) to check, against --cert")
    g.add_argument("--expiry-warn-days", type=int, default=30, help="warn when a certificate expires sooner")
    g.add_argument(
        "--openssl", action="store_true", help="read TLS files with openssl even if cryptography is there"
    )
    g.add_argument("--no-network", action="store_true", help="only the TLS checks")
    g.add_argument("--format", choices=("text", "json"), default="text",
                   help="text (default) or json: JSON Lines, one check a line")  # fmt: skip
    zconfig.add_zenoh_arguments(parser, connect_timeout=zconfig.TOOL_CONNECT_TIMEOUT)


def check_arguments(args: argparse.Namespace) -> None:
    zconfig.check_zenoh_arguments(args)
    if not 0.1 <= args.timeout <= 120:
        raise ParamError(f"--timeout={args.timeout} is not allowed: in [0.1, 120] seconds")
    if not 0 <= args.listen_time <= 600:
        raise ParamError(f"--listen-time={args.listen_time} is not allowed: in [0, 600] seconds")
    if args.agents is not None and not 1 <= args.agents <= 100_000:
        raise ParamError(f"--agents={args.agents} is not allowed: in [1, 100000]")


def diagnose(args: argparse.Namespace, emit: Callable[[Check], None]) -> list[Check]:
    """Run every check asked for, emitting each as soon as it is known."""
    done: list[Check] = []

    def say(checks: Iterable[Check]) -> None:
        for c in checks:
            done.append(c)
            emit(c)

    say(check_tls(args.ca, args.cert, args.key, warn_days=args.expiry_warn_days, prefer_openssl=args.openssl))
    if args.no_network:
        return done
    keys = wire.Keys(args.swarm)
    endpoints = args.connect or [zconfig.DEFAULT_ENDPOINT]
    with lifecycle.Waiting("doctor", "a router", endpoints, args.connect_timeout):
        reach = [check_tcp(ep, args.connect_timeout) for ep in endpoints]
        if all(c.status is Status.FAIL for c in reach):
            session, opened = None, skip("router", "no endpoint is reachable: no Zenoh session tried")
        else:
            session, opened = open_session(args)
    say([*reach, opened])
    if session is not None:
        try:
            by_swarm = alive_sources(alive_tokens(session, keys, args.timeout), args.swarm)
            say(check_alive(by_swarm, args.swarm, args.agents))
            alive = by_swarm.get(args.swarm, [])
            replies = ask_info(session, keys, args.timeout)
            say(check_versions(replies, alive, args.swarm, args.timeout))
            heard = listen(session, keys, args.listen_time) if alive or replies else []
            say(check_clocks(offsets_from_replies(replies) + heard, args.clock_warn, bool(alive or replies)))
        finally:
            session.close()
    if args.multicast:
        say(check_multicast(args.multicast, args.multicast_address, args.timeout))
    else:
        say([skip("multicast", "give --multicast INTERFACE to check multicast scouting there")])
    return done


def run(args: argparse.Namespace) -> int:
    check_arguments(args)
    if os.environ.get("ZENOH_RUNTIME") == "":
        os.environ.pop("ZENOH_RUNTIME")  # an empty value makes zenoh.open panic

    def show(c: Check) -> None:
        print(json.dumps(c.record()) if args.format == "json" else c.line(), flush=True)

    checks = diagnose(args, show)
    failed = sum(c.status is Status.FAIL for c in checks)
    warned = sum(c.status is Status.WARN for c in checks)
    print(f"doctor: {failed} check(s) failed, {warned} warned", file=sys.stderr)
    return 1 if failed else 0
