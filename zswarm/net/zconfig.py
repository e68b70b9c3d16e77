"""Zenoh flags and config: the one place that builds a `zenoh.Config`.

This module owns the flags every process takes to reach the network
(`--swarm`, `--connect`, `--listen`, `--mode`, `--lease-ms`, `--scouting`,
`--zenoh-config`), their validation, the session config made from them, and
the thread layout of Zenoh's runtime. It opens nothing (`lifecycle` does).
docs/runtime.md, "Processes and keys" and "The transport seam".
"""

from __future__ import annotations

import argparse
import ctypes
import json
import re
from collections.abc import Mapping

import zenoh

from zswarm import wire
from zswarm.params import ConfigError, ParamError, read_text_file

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_LEASE_MS = 1000
TOOL_CONNECT_TIMEOUT = 10.0  # seconds a tool (topic, top, dash, record, ...) waits for its router

# The link protocols this Zenoh build opens (others fail only when a session
# opens, or, for a client, retry forever without a word).
IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
PROTOCOLS = (*IP_PROTOCOLS, "unixsock-stream")
_HOST_PORT = re.compile(r"(?P<host>\[[0-9A-Fa-f:.]+\]|[^:\[\]]+):(?P<port>[0-9]{1,5})")

# Zenoh's worker pools, all handed over to one worker thread: fewer threads
# per message means fewer context switches, which dominate when dozens of
# processes share a few cores. A ZENOH_RUNTIME set by the user wins.
ONE_THREAD_RUNTIME = (
    "(rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app),"
    " app: (worker_threads: 1))"
)
# The router's: the same, but for its links' sending on a thread of its own.
# Forwarding a message of several batches (over 64 KiB) with
# CongestionControl.BLOCK, a router on one thread waits for a link's queue on
# the thread that would empty it, and every link of the swarm stalls past its lease.
ROUTER_RUNTIME = (
    "(rx: (handover: app), tx: (worker_threads: 1), acc: (handover: app), net: (handover: app),"
    " app: (worker_threads: 1))"
)

# The router's heap (docs/runtime.md, "The router's memory"), which its
# sessions coming and going kept growing: one malloc arena, as its threads
# free what others allocated; and a fixed mapping threshold, as glibc's own
# starts at 128 KiB and rises: blocks from 32 KiB on (a link's batches are
# up to 64 KiB) that the heap cannot hold without growing are mapped apart
# and given back whole, instead of raising its top among blocks that stay.
ROUTER_ARENAS = 1
ROUTER_MMAP_THRESHOLD = 32 * 1024
_M_ARENA_MAX = -8  # mallopt's parameter numbers in glibc's malloc.h
_M_MMAP_THRESHOLD = -3


def _mallopt(param: int, value: int) -> bool:
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False  # not glibc (musl, macOS): their allocators are their own
    return bool(mallopt(param, value))


def _user_tuned(env: Mapping[str, str], variable: str, tunable: str) -> bool:
    """The user set this allocator setting (glibc read it at start: it wins)."""
    return variable in env or tunable in env.get("GLIBC_TUNABLES", "")


def limit_arenas(n: int, env: Mapping[str, str]) -> bool:
    """Cap glibc's malloc arenas of this process at `n` before Zenoh starts
    its threads; True if done. Nothing where the C library is not glibc, or
    where the user chose MALLOC_ARENA_MAX (or its tunable)."""
    if _user_tuned(env, "MALLOC_ARENA_MAX", "glibc.malloc.arena_max"):
        return False
    return _mallopt(_M_ARENA_MAX, n)


def fix_mmap_threshold(nbytes: int, env: Mapping[str, str]) -> bool:
    """Map a block of `nbytes` or more apart where the heap would grow for
    it, at a fixed threshold (glibc's own rises as mapped blocks are freed,
    and its trimming threshold with it); True if done.
    Nothing where the C library is not glibc, or where the user chose
    MALLOC_MMAP_THRESHOLD_ (or its tunable)."""
    if _user_tuned(env, "MALLOC_MMAP_THRESHOLD_", "glibc.malloc.mmap_threshold"):
        return False
    return _mallopt(_M_MMAP_THRESHOLD, nbytes)


def user_runtime(env: Mapping[str, str]) -> str | None:
    """The ZENOH_RUNTIME of `env` the user chose, or None: not an empty one
    (zenoh.open panics on it), nor one of zswarm's own, which a process
    inherits from a zswarm parent but is each process's to choose."""
    value = env.get("ZENOH_RUNTIME")
    return value if value and value not in (ONE_THREAD_RUNTIME, ROUTER_RUNTIME) else None


def add_zenoh_arguments(
    parser: argparse.ArgumentParser, *, router: bool = False, connect_timeout: float | None = None
) -> None:
    """The flags every process takes: where to connect, the swarm id, the lease.

    `connect_timeout`: the default of `--connect-timeout`, how long to wait
    for a router before giving up: a number for tools (a user waits for
    them), None for the swarm's processes, which wait for ever (robots boot
    in any order) and say so as they wait (`lifecycle.Waiting`).
    """
    g = parser.add_argument_group("zenoh")
    g.add_argument("--swarm", default="default", help="swarm id: the key segment that keeps swarms apart")
    if router:
        g.add_argument(
            "--listen", action="append", metavar="ENDPOINT",
            help=f"endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT})",
        )  # fmt: skip
        g.add_argument("--connect", action="append", metavar="ENDPOINT", help="other routers to join")
    else:
        g.add_argument(
            "--connect", action="append", metavar="ENDPOINT",
            help=f"router endpoint (repeatable; default {DEFAULT_ENDPOINT})",
        )  # fmt: skip
        g.add_argument("--listen", action="append", metavar="ENDPOINT", help="endpoints to listen on too")
        g.add_argument(
            "--mode", choices=("client", "peer"), default="client",
            help="client (through a router, default) or peer",
        )  # fmt: skip
        g.add_argument(
            "--connect-timeout", type=float, default=connect_timeout, metavar="S",
            help="give up after S seconds without a router (default "
            + (f"{connect_timeout:g})" if connect_timeout is not None else "none: wait for ever, saying so)"),
        )  # fmt: skip
    g.add_argument(
        "--lease-ms", type=int, default=DEFAULT_LEASE_MS,
        help="link lease: a frozen process leaves within about this (default 1000)",
    )  # fmt: skip
    g.add_argument("--scouting", action="store_true", help="enable multicast scouting (off by default)")
    g.add_argument(
        "--scouting-interface", metavar="IF",
        help="the interface multicast scouting uses (default: Zenoh's choice, auto)",
    )  # fmt: skip
    g.add_argument(
        "--plan", metavar="FILE",
        help="a launch file: this process's endpoints, mode, swarm, lease and parameters come from it",
    )  # fmt: skip
    g.add_argument(
        "--zenoh-config", metavar="FILE",
        help="JSON5 Zenoh config (TLS, auth, ...) loaded first; the flags above override it",
    )  # fmt: skip
    g.add_argument("--exit-with-parent", action="store_true", help=argparse.SUPPRESS)


def check_zenoh_arguments(args: argparse.Namespace, mode: str | None = None) -> None:
    """Refuse bad flags and a bad --zenoh-config at start, with a message naming them."""
    try:
        wire.check_swarm(args.swarm)
    except ValueError as exc:
        raise ParamError(f"--swarm: {exc}") from None
    if not 100 <= args.lease_ms <= 600_000:
        raise ParamError(f"--lease-ms={args.lease_ms} is not allowed: in [100, 600000]")
    limit = getattr(args, "connect_timeout", None)
    if limit is not None and not 0.1 <= limit <= 3600:  # NaN too
        raise ParamError(f"--connect-timeout={limit} is not allowed: seconds in [0.1, 3600]")
    for name in ("connect", "listen"):
        flag = getattr(args, name)
        for ep in [flag] if isinstance(flag, str) else flag or []:  # `zswarm up` takes one, nodes a list
            check_endpoint(ep, f"--{name}", listen=name == "listen")
    if hasattr(args, "zenoh_config"):  # a node's flags: build its config now, not at open
        zenoh_config(args, mode)


def check_endpoint(ep: str, flag: str, *, listen: bool) -> None:
    """Refuse an endpoint Zenoh could not open, naming the flag and what is wrong."""
    example = "e.g. tcp/127.0.0.1:7447"
    proto, sep, rest = ep.partition("/")
    if not sep or not proto or not rest:
        raise ParamError(f"{flag} {ep!r} is not an endpoint of the form PROTO/ADDRESS, {example}")
    if proto not in PROTOCOLS:
        raise ParamError(f"{flag} {ep!r}: unknown protocol {proto!r}; one of {', '.join(PROTOCOLS)}")
    if proto not in IP_PROTOCOLS:
        return
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    m = _HOST_PORT.fullmatch(address)
    if m is None:
        raise ParamError(f"{flag} {ep!r}: the address is not HOST:PORT, {example}")
    port = int(m["port"])
    if not (0 if listen else 1) <= port <= 65535:
        low = "0 (any free port)" if listen else "1"
        raise ParamError(f"{flag} {ep!r}: port {port} is not in [{low}, 65535]")


def zenoh_reason(exc: BaseException) -> str:
    """Zenoh's error text on one line, without the Rust source location."""
    text = re.sub(r"\s+at /\S+\.rs:\d+\.?", "", str(exc))
    # "bound to tcp/A:P: [A:P: Address already in use]": the address once is enough
    text = re.sub(r": \[(?:\[[^\]]*\]|[^\[\] ]+):\d+: ([^\]]+)\]", r": \1", text)
    # A value of the wrong type or name comes as a Rust struct: keep where and what.
    m = re.search(
        r'Message \{ msg: "(.*)", location: (?:Some\(Location \{ line: (\d+), column: (\d+) \}\)|None)', text
    )
    if m:
        return (f"line {m[2]}, column {m[3]}: " if m[2] else "") + m[1].replace('\\"', '"')
    # A JSON5 syntax error comes as a drawing of the line: keep where and what.
    where, what = re.search(r"-->\s*(\d+):(\d+)", text), re.search(r"^\s*= (.+)$", text, re.M)
    if where and what:
        return f"line {where[1]}, column {where[2]}: {what[1].strip()}"
    return " ".join(text.split())


def load_zenoh_config(path: str) -> zenoh.Config:
    """The file of --zenoh-config (JSON5, or YAML by its name), or a ConfigError
    saying what is wrong with it."""
    text = read_text_file(path, "--zenoh-config")  # missing, a directory, binary: said here
    if not text.strip():
        raise ConfigError(f"--zenoh-config {path}: the file is empty; a JSON5 object is needed, e.g. {{}}")
    try:
        return zenoh.Config.from_file(path)  # Zenoh picks the format by the name's suffix
    except zenoh.ZError as exc:
        json_like = not path.endswith((".yaml", ".yml"))
        shape = " (a JSON5 object { ... } is needed)" if json_like and text.lstrip()[:1] == "[" else ""
        raise ConfigError(f"--zenoh-config {path}: Zenoh refuses it{shape}: {zenoh_reason(exc)}") from None


def logs_in(args: argparse.Namespace) -> bool:
    """Whether this process logs in to its router with a user of its own
    (`--zenoh-config` with transport/auth/usrpwd/user, as `zswarm up --secure`
    and `zswarm acl` write them): then the router's access control lets only
    agent i write agent i's keys, and a message on them is agent i's own."""
    path = getattr(args, "zenoh_config", None)
    if not path:
        return False
    try:
        user = json.loads(load_zenoh_config(path).get_json("transport/auth/usrpwd/user"))
    except (zenoh.ZError, ValueError, ConfigError):
        return False
    return isinstance(user, str) and bool(user)


def session_mode(args: argparse.Namespace, mode: str | None = None) -> str:
    return str(mode or getattr(args, "mode", "client"))


def dialled(args: argparse.Namespace, mode: str | None = None) -> list[str]:
    """The endpoints a session made from these flags connects to."""
    mode = session_mode(args, mode)
    alone = mode == "router" or (mode == "peer" and args.scouting)
    return list(args.connect) if args.connect is not None else ([] if alone else [DEFAULT_ENDPOINT])


def zenoh_config(args: argparse.Namespace, mode: str | None = None) -> zenoh.Config:
    """The session config of a process, from its flags (ConfigError if Zenoh refuses it)."""
    conf = zenoh.Config() if args.zenoh_config is None else load_zenoh_config(args.zenoh_config)
    try:
        _apply_flags(conf, args, session_mode(args, mode))
    except zenoh.ZError as exc:
        where = f" over --zenoh-config {args.zenoh_config}" if args.zenoh_config else ""
        raise ConfigError(f"the Zenoh flags do not apply{where}: {zenoh_reason(exc)}") from None
    return conf


def _apply_flags(conf: zenoh.Config, args: argparse.Namespace, mode: str) -> None:
    conf.insert_json5("mode", json.dumps(mode))
    connect = dialled(args, mode)  # a router, or a peer that scouts, dials nobody unless told
    listen = args.listen if args.listen is not None else ([DEFAULT_ENDPOINT] if mode == "router" else [])
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if mode != "router":
        # Start even before the router is up and keep retrying, quickly, so a
        # robot can boot first and an agent rejoins soon after a router restart.
        # A tool gives up after --connect-timeout instead; once connected it
        # reconnects after a router restart all the same (the retry below).
        limit = getattr(args, "connect_timeout", None)
        conf.insert_json5("connect/timeout_ms", "-1" if limit is None else str(max(1, round(limit * 1000))))
        conf.insert_json5("connect/exit_on_failure", "false" if limit is None else "true")
        conf.insert_json5(
            "connect/retry",
            json.dumps({"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}),
        )
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(args.scouting)))
    interface = getattr(args, "scouting_interface", None)
    if args.scouting and interface:
        conf.insert_json5("scouting/multicast/interface", json.dumps(interface))
    if not args.scouting:
        conf.insert_json5("scouting/gossip/enabled", "false")
    # How fast a frozen node is noticed is set by the lease of the node that
    # disappears, so every node sets it.
    conf.insert_json5("transport/link/tx/lease", str(int(args.lease_ms)))
    # Without this the first message over 3 KB maps a 16 MiB pool per process.
    conf.insert_json5("transport/shared_memory/enabled", "false")
