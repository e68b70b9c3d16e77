"""How a process of the runtime starts and stops.

This module owns a process's life around its logic: the scheduling policy,
signals, the parent watch, its log lines, waiting for its router
(`open_session`, `Waiting`), and the one shell (`run_process`) that opens
the process's resources and always closes them, newest first, by the rules
of docs/runtime.md, "Lifecycle and shutdown". It knows nothing of keys,
messages or the strategy.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import errno
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO, TypeVar

import zenoh

from zswarm import wire
from zswarm.net import signals, zconfig
from zswarm.net.transport import Transport, TransportFactory
from zswarm.net.zenoh_transport import ZenohTransport
from zswarm.params import Params, StartError
from zswarm.version import __version__

T = TypeVar("T")
TransportT = TypeVar("TransportT", bound=Transport)


def write_line(stream: TextIO, text: str, end: str = "\n") -> None:
    """`text` on `stream` in one write, and nothing raised when it cannot be
    written: a process's log on a full disk loses its lines, the process
    goes on. Straight to the file descriptor, so that nothing is left in a
    buffer that would fail again at the exit (Python then exits with 120)."""
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):  # not a file (a test's capture)
        with contextlib.suppress(OSError, ValueError):
            print(text, end=end, file=stream, flush=True)
        return
    with contextlib.suppress(OSError, ValueError):
        stream.flush()
        os.write(fd, (text + end).encode(errors="replace"))


def log(name: str, text: str) -> None:
    """One line on stderr (per-process logs under `zswarm up`); lost, not
    raised, when stderr cannot be written (a full disk)."""
    stamp = time.strftime("%H:%M:%S")
    write_line(sys.stderr, f"{stamp} {name}: {text}")


class LogLines:
    """A publisher whose payloads are lines of the process's log."""

    def __init__(self, name: str) -> None:
        self.name = name

    def put(self, payload: bytes) -> None:
        log(self.name, payload.decode())


def add_sched_argument(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup, default: str, who: str = "this process"
) -> None:
    parser.add_argument(
        "--sched", choices=("batch", "normal"), default=default,
        help=f"Linux scheduling policy of {who} (default {default}; docs/runtime.md)",
    )  # fmt: skip


def apply_sched(args: argparse.Namespace) -> None:
    """`--sched batch`: SCHED_BATCH for every thread of this process, and so
    for every thread started after (Zenoh's: this runs before `zenoh.open`).
    `--sched normal` undoes an inherited SCHED_BATCH and leaves any other
    policy (a robot's real-time one, say) alone; without the flag nothing
    changes.

    Why batch: when one message wakes dozens of processes on a few cores, a
    normal process preempts whichever one is running, which then finishes
    its work later from cold caches. A SCHED_BATCH process never preempts on
    waking; it waits for the running one to block, which an agent does
    within a fraction of a millisecond. It keeps its share of the CPU
    (unlike nice) and needs no privilege.
    """
    want = getattr(args, "sched", None)
    if want is None or not hasattr(os, "SCHED_BATCH"):
        return
    try:  # the threads there already too (numpy's BLAS starts one at import)
        threads = [int(tid) for tid in os.listdir("/proc/self/task")]
    except OSError:
        threads = [0]
    for tid in threads:
        with contextlib.suppress(OSError):  # not worth failing a process over
            if want == "batch":
                os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0))
            elif os.sched_getscheduler(tid) == os.SCHED_BATCH:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))


PARENT_PID_ENV = "ZSWARM_PARENT_PID"  # set by `zswarm up` for its children: who their parent must be
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent() -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies; False if it cannot.

    SIGKILL rather than SIGTERM: a child that is frozen (SIGSTOP) when its
    parent dies would keep a SIGTERM pending for ever, and one still inside
    `zenoh.open` cannot run a handler anyway; an orphan has nothing to save.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)) == 0
    except (OSError, AttributeError):  # not Linux
        return False


class Stopped(Exception):
    """A process run in a thread of another was asked to stop (`run_process`'s `stop`)."""


class ParentWatch:
    """Ends a child of `zswarm up` whose parent died (even by SIGKILL).

    Enabled, it first sets the parent-death signal, then checks that the
    parent is still the `up` that started it (its pid in ZSWARM_PARENT_PID):
    a parent that died before the signal was set has already handed the
    child to another process, so the child leaves at once. From then on the
    kernel ends the child when `up` dies, whatever it is doing (importing,
    blocked in `zenoh.open`, frozen); `check` looks again every quarter of a
    second where the kernel has no such signal. A process run in a thread
    of another has no parent to watch, but can be told to `stop`.
    """

    PERIOD = 0.25  # seconds between looks

    def __init__(self, enabled: bool, stop: threading.Event | None = None) -> None:
        self.parent: int | None = None
        self.stop = stop
        self.checks: list[Callable[[], None]] = []
        self._next = 0.0
        if enabled:
            expected = os.environ.get(PARENT_PID_ENV, "")
            self.parent = int(expected) if expected.isdigit() else os.getppid()
            die_with_parent()
            if os.getppid() != self.parent:
                raise SystemExit(1)

    def also(self, check: Callable[[], None]) -> None:
        """Run `check` too at every look (from the main thread): it raises to end the process."""
        self.checks.append(check)

    def check(self) -> None:
        if self.stop is not None and self.stop.is_set():
            raise Stopped
        for also in self.checks:
            also()
        if self.parent is None:
            return
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self.PERIOD
            if os.getppid() != self.parent:
                raise SystemExit(1)


# When a process still waiting for its router says so (seconds after it began
# to wait), then once a minute: the first within 2 s, so nobody stares at a
# silent terminal wondering what it waits for.
WAIT_NOTICES = (1.0, 5.0, 15.0, 30.0, 60.0)
WAIT_EVERY = 60.0
PROBE_TIMEOUT = 0.5  # seconds a notice's TCP probe of an endpoint waits


def endpoint_probe(endpoint: str, timeout: float = PROBE_TIMEOUT) -> str:
    """What a TCP connection to a ``tcp/`` or ``tls/`` endpoint finds, in
    words ("" for other protocols): why a session may not open there."""
    import socket  # only while waiting: an agent that connects at once never loads it

    proto, _, rest = endpoint.partition("/")
    host, sep, port = re.split(r"[?#]", rest, maxsplit=1)[0].rpartition(":")
    if proto not in ("tcp", "tls") or not sep or not port.isdigit():
        return ""
    host = host.strip("[]")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            return (
                "it accepts TCP connections, but no Zenoh session has opened yet (if this lasts: TLS or "
                "credentials, --zenoh-config)"
            )
    except socket.gaierror:
        return f"cannot resolve the host name {host!r}"
    except ConnectionRefusedError:
        return "nothing listens there (connection refused)"
    except TimeoutError:
        return "no answer (a wrong address, a firewall, or the host is down)"
    except OSError as exc:
        return exc.strerror or str(exc)


def _why(endpoints: list[str]) -> str:
    found = [(ep, endpoint_probe(ep)) for ep in endpoints]
    said = [f"{ep}: {why}" if len(found) > 1 else why for ep, why in found if why]
    return ": " + "; ".join(said) if said else ""


def check_port_free(host: str, port: int, flag: str) -> None:
    """Refuse, before anything connects, a TCP port this process could not
    serve on (in use, or an address not on this machine); port 0 (any free
    one) always passes. StartError names the flag, the port and why."""
    if port == 0:
        return
    import socket  # only for a process that serves a port

    try:
        with socket.create_server((host, port)):  # SO_REUSEADDR, as the servers themselves bind
            pass
    except OSError as exc:
        why = "in use by another process" if exc.errno == errno.EADDRINUSE else exc.strerror or str(exc)
        raise StartError(f"{flag} {port}: cannot serve on {host}:{port}: {why}") from None


class Waiting:
    """While the main thread waits (in `zenoh.open`, which Python cannot
    interrupt), a thread says on stderr what it waits for, where, for how
    long and what a TCP probe of the endpoint finds: at WAIT_NOTICES, then
    every WAIT_EVERY seconds, and once more when the wait ends after a
    notice. `limit` (seconds) is said too when the wait has one."""

    def __init__(self, name: str, what: str, endpoints: list[str], limit: float | None = None,
                 say: Callable[[str, str], None] = log, found: str = "connected to") -> None:  # fmt: skip
        self.name, self.what, self.endpoints, self.limit, self.say = name, what, endpoints, limit, say
        self.found = found
        self.began = time.monotonic()
        self.noticed = 0
        self._done = threading.Event()
        self._said = threading.Lock()  # no notice is said after the end is
        self._thread = threading.Thread(target=self._run, name="waiting", daemon=True)

    def where(self) -> str:
        return f"{self.what} at {', '.join(self.endpoints)}" if self.endpoints else self.what

    def line(self, waited: float) -> str:
        limit = f" of {self.limit:g}" if self.limit is not None else ""
        return f"waiting for {self.where()} ({waited:.0f} s{limit}){_why(self.endpoints)}"

    def _run(self) -> None:
        notices = iter(WAIT_NOTICES)
        at = next(notices)
        while not self._done.wait(max(0.0, self.began + at - time.monotonic())):
            text = self.line(time.monotonic() - self.began)  # the probe, outside the lock
            with self._said:
                if self._done.is_set():
                    return
                self.say(self.name, text)
                self.noticed += 1
            at = next(notices, at + WAIT_EVERY)

    def __enter__(self) -> Waiting:
        self.began = time.monotonic()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop(exc[0] is None)
        self._thread.join()

    def stop(self, found: bool = True) -> None:
        """The wait is over (`found`: what it waited for came). From any
        thread, any number of times; it never waits for the notices' thread."""
        with self._said:
            if self._done.is_set():
                return
            self._done.set()
            if self.noticed and found:
                waited = time.monotonic() - self.began
                self.say(self.name, f"{self.found} {self.where()} after {waited:.0f} s")


def open_session(
    args: argparse.Namespace, name: str, mode: str | None = None, announce: bool = True
) -> zenoh.Session:
    """Open the process's session, then install the signal handlers.

    A client waits for its router (a peer for the endpoints it dials) and
    says so while it waits (`Waiting`); with `--connect-timeout` it gives up
    after that many seconds with a StartError naming the endpoints."""
    conf = zconfig.zenoh_config(args, mode)
    # Signals belong to the main thread; a tool run on another (a test, a
    # notebook) leaves them to its process.
    main = threading.current_thread() is threading.main_thread()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP) if main else ():
        signal.signal(sig, signal.SIG_DFL)
    kind = zconfig.session_mode(args, mode)
    own = zconfig.ROUTER_RUNTIME if kind == "router" else zconfig.ONE_THREAD_RUNTIME
    os.environ["ZENOH_RUNTIME"] = zconfig.user_runtime(os.environ) or own
    if kind == "router":
        zconfig.limit_arenas(zconfig.ROUTER_ARENAS, os.environ)
        zconfig.fix_mmap_threshold(zconfig.ROUTER_MMAP_THRESHOLD, os.environ)
    apply_sched(args)
    endpoints = zconfig.dialled(args, mode) if kind != "router" else []
    if announce and kind != "router":
        log(name, f"connecting to {', '.join(endpoints) or 'peers found by scouting'}")
    limit = getattr(args, "connect_timeout", None)
    wait = Waiting(name, "a router" if kind == "client" else "a peer", endpoints, limit)
    try:
        with wait if endpoints else contextlib.nullcontext():
            session = zenoh.open(conf)
    except zenoh.ZError:
        if limit is None or time.monotonic() - wait.began < 0.9 * limit:
            raise  # not the wait running out: Zenoh's own reason says more
        raise StartError(
            f"no {wait.where()[2:]} after {limit:g} s (--connect-timeout){_why(endpoints)}"
        ) from None
    if main:
        signals.install()
    return session


def zenoh_transport(args: argparse.Namespace, name: str, mode: str | None) -> ZenohTransport:
    """The default `TransportFactory`: the process's Zenoh session, from its flags."""
    return ZenohTransport(open_session(args, name, mode))


class Shell:
    """What `run_process` hands a process's body: its resources, closed at the end."""

    def __init__(self, args: argparse.Namespace, name: str, stack: contextlib.ExitStack,
                 transport: TransportFactory = zenoh_transport,
                 stop: threading.Event | None = None) -> None:  # fmt: skip
        self.args, self.name, self.stack = args, name, stack
        self.make_transport = transport
        self.watch = ParentWatch(args.exit_with_parent, stop)

    def open_transport(self, mode: str | None = None, params: Params | None = None) -> Transport:
        """The process's transport (its Zenoh session unless the shell was given
        another factory), closed when the body ends. It answers the info query
        (`zswarm doctor`, the parameter check of `agreement`) under the
        process's prefix, with `params` if given."""
        transport = self._held(self.make_transport(self.args, self.name, mode), params)
        if threading.current_thread() is threading.main_thread():
            signals.install()  # as `open_session` does: whatever the transport, SIGTERM closes it
        return transport

    def open_zenoh(self, mode: str | None = None, params: Params | None = None) -> ZenohTransport:
        """As `open_transport`, but always a Zenoh session: for a front end that
        uses Zenoh itself beside the transport (the dashboard, the ROS 2 bridge)."""
        return self._held(zenoh_transport(self.args, self.name, mode), params)

    def _held(self, transport: TransportT, params: Params | None) -> TransportT:
        self.stack.callback(transport.close)
        source = self.name.replace(" ", "/")  # "agent 3" -> "agent/3"
        swarm = getattr(self.args, "swarm", None)
        if isinstance(swarm, str):
            with contextlib.suppress(ValueError):  # a process with no info source answers nothing
                transport.queryable(wire.Keys(swarm).info(source), info_answer(source, params))
        return transport

    def enter(self, resource: contextlib.AbstractContextManager[T]) -> T:
        """A resource (a file, say) closed when the body ends, before those opened earlier."""
        return self.stack.enter_context(resource)

    def at_end(self, fn: Callable[[], object]) -> None:
        """Run `fn` when the body ends, after the resources opened later are closed."""
        self.stack.callback(fn)


def zenoh_version() -> str:
    import importlib.metadata  # with email and csv: only when a process is asked who it is

    try:
        return importlib.metadata.version("eclipse-zenoh")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def this_process(source: str, params: Params | None = None, digest: str = "") -> wire.Info:
    """This process's Info, stamped now (with its parameters and their digest, if any)."""
    import platform  # only when asked
    import socket

    values = params.to_dict() if params is not None else {}
    digest = digest or (params.digest() if params is not None else "")
    return wire.Info(source, __version__, wire.VERSION, zenoh_version(), platform.python_version(),
                     socket.gethostname(), os.getpid(), time.time(), digest, values)  # fmt: skip


def info_answer(source: str, params: Params | None = None) -> Callable[[bytes], list[bytes]]:
    """A `Transport.queryable` answer: this process's Info, stamped when asked."""
    digest = params.digest() if params is not None else ""  # once, at start-up

    def answer(payload: bytes) -> list[bytes]:
        return [this_process(source, params, digest).encode()]

    return answer


def run_process(
    args: argparse.Namespace,
    name: str,
    body: Callable[[Shell], int],
    transport: TransportFactory | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Run a process's body in one shell: whatever it opened is closed, newest
    first, however it ends (return, exception, Ctrl-C or a signal).

    The body's transport comes from `transport` (by default, a Zenoh session
    from the flags). A body run in a thread of another process (a notebook,
    a test) ends when `stop` is set, as it would on SIGTERM, and returns 0.
    """
    try:
        with contextlib.ExitStack() as stack:
            return body(Shell(args, name, stack, transport or zenoh_transport, stop))
    except Stopped:
        return 0
    except KeyboardInterrupt:
        return 130
