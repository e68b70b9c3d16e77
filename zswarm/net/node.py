"""What every process of the runtime shares: Zenoh flags and config, QoS, the
inbox, signals and the parent watch.

This module owns how a zswarm process talks to Zenoh (the one place that
builds a `zenoh.Config`) and how it stops. It knows nothing of keys or
messages (`wire`) or of the strategy (`logic`).

Lifecycle rules learnt the hard way (see ZENOH-NOTES.md): a process must
close its session in `finally`, SIGTERM must become SystemExit so that the
`finally` runs, and Zenoh callbacks must not block. Agents and the hub
handle every message on the Zenoh thread that receives it (`Reactor`,
`direct`); the world reads its per-tick messages on its main thread from
`Channel`s; occasional events (liveliness, counters, the monitor's ticks)
come through callbacks into an `Inbox`.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import math
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import zenoh

from zswarm.net import wire
from zswarm.params import ParamError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_LEASE_MS = 1000

# Lockstep observations, states and commands must arrive: BLOCK, high priority
# (ZENOH-NOTES "QoS": express + DROP lost 5-45 % in bursts).
RELIABLE: dict[str, Any] = {
    "congestion_control": zenoh.CongestionControl.BLOCK,
    "priority": zenoh.Priority.INTERACTIVE_HIGH,
}
# The monitor's tick facts should all be logged, but never ahead of control.
MONITOR: dict[str, Any] = {
    "congestion_control": zenoh.CongestionControl.BLOCK,
    "priority": zenoh.Priority.DATA_LOW,
}
# Counters are latest-value-wins: losing one costs nothing.
STATS: dict[str, Any] = {
    "congestion_control": zenoh.CongestionControl.DROP,
    "priority": zenoh.Priority.BACKGROUND,
}


def add_zenoh_arguments(parser: argparse.ArgumentParser, *, router: bool = False) -> None:
    """The flags every process takes: where to connect, the swarm id, the lease."""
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
        "--lease-ms", type=int, default=DEFAULT_LEASE_MS,
        help="link lease: a frozen process leaves within about this (default 1000)",
    )  # fmt: skip
    g.add_argument("--scouting", action="store_true", help="enable multicast scouting (off by default)")
    g.add_argument(
        "--zenoh-config", metavar="FILE",
        help="JSON5 Zenoh config (TLS, auth, ...) loaded first; the flags above override it",
    )  # fmt: skip
    g.add_argument("--exit-with-parent", action="store_true", help=argparse.SUPPRESS)


def check_zenoh_arguments(args: argparse.Namespace) -> None:
    """Refuse bad flags at start, with a message naming the flag."""
    try:
        wire.check_swarm(args.swarm)
    except ValueError as exc:
        raise ParamError(f"--swarm: {exc}") from None
    if not 100 <= args.lease_ms <= 600_000:
        raise ParamError(f"--lease-ms={args.lease_ms} is not allowed: in [100, 600000]")
    endpoints: list[str] = []
    for flag in (args.connect, args.listen):  # `zswarm up` takes one per flag, nodes a list
        endpoints += [flag] if isinstance(flag, str) else flag or []
    for ep in endpoints:
        if "/" not in ep:
            raise ParamError(f"endpoint {ep!r} is not of the form PROTO/ADDRESS, e.g. tcp/127.0.0.1:7447")


def zenoh_config(args: argparse.Namespace, mode: str | None = None) -> zenoh.Config:
    """The session config of a process, from its flags."""
    if args.zenoh_config:
        path = Path(args.zenoh_config)
        if not path.is_file():
            raise ParamError(f"--zenoh-config {path} does not exist")
        conf = zenoh.Config.from_file(str(path))
    else:
        conf = zenoh.Config()
    mode = mode or getattr(args, "mode", "client")
    conf.insert_json5("mode", json.dumps(mode))
    connect = args.connect if args.connect is not None else ([] if mode == "router" else [DEFAULT_ENDPOINT])
    listen = args.listen if args.listen is not None else ([DEFAULT_ENDPOINT] if mode == "router" else [])
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if mode != "router":
        # Start even before the router is up and keep retrying, quickly, so a
        # robot can boot first and an agent rejoins soon after a router restart.
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5("connect/exit_on_failure", "false")
        conf.insert_json5(
            "connect/retry",
            json.dumps({"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}),
        )
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(args.scouting)))
    if not args.scouting:
        conf.insert_json5("scouting/gossip/enabled", "false")
    # The lease of the node that disappears sets how fast it is noticed
    # (ZENOH-NOTES "Failure detection"), so every node sets it.
    conf.insert_json5("transport/link/tx/lease", str(int(args.lease_ms)))
    # Without this the first message over 3 KB maps a 16 MiB pool per process.
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


# Zenoh's worker pools, all handed over to one worker thread. Fewer threads
# per message means fewer context switches, which dominate when dozens of
# processes share two cores (measured at N = 50: about 10 % less CPU per
# agent tick, and the router's CPU per tick fell from 5.8-6.5 to 2.5-3.7 ms,
# lockstep 26-30 -> 32-48 ticks/s). A ZENOH_RUNTIME set by the user wins.
ONE_THREAD_RUNTIME = (
    "(rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app),"
    " app: (worker_threads: 1))"
)


def add_sched_argument(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup, default: str, who: str = "this process"
) -> None:
    parser.add_argument(
        "--sched", choices=("batch", "normal"), default=default,
        help=f"Linux scheduling policy of {who} (default {default}; README 'How a process reads')",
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
    (unlike nice) and needs no privilege. What it measured is in the README.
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


def open_session(args: argparse.Namespace, name: str, mode: str | None = None) -> zenoh.Session:
    """Open the process's session, then install the signal handlers.

    Until the session is open, SIGINT and SIGTERM keep their default action:
    `zenoh.open` can block (no router yet, or refused credentials while it
    retries) and Python handlers cannot run inside it, so a process waiting
    for its router must still die on a plain `kill` (nothing needs closing).
    """
    if os.environ.get("ZENOH_RUNTIME") == "":
        os.environ.pop("ZENOH_RUNTIME")  # an empty value makes zenoh.open panic
    conf = zenoh_config(args, mode)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)
    os.environ.setdefault("ZENOH_RUNTIME", ONE_THREAD_RUNTIME)
    apply_sched(args)
    if (mode or getattr(args, "mode", "client")) != "router":
        log(name, f"connecting to {', '.join(args.connect or [DEFAULT_ENDPOINT])}")
    session = zenoh.open(conf)
    install_signals()
    return session


def _terminate(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def install_signals() -> None:
    """SIGTERM (and SIGHUP) become SystemExit, so `finally: session.close()` runs.

    SIGINT is reset to KeyboardInterrupt too: a process started in the
    background by a shell inherits an ignored SIGINT, and Ctrl-C or `kill
    -INT` must still stop it.
    """
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGHUP, _terminate)


class ParentWatch:
    """Ends a child of `zswarm up` whose parent died (even by SIGKILL)."""

    def __init__(self, enabled: bool) -> None:
        self.parent = os.getppid() if enabled else None
        self._next = 0.0

    def check(self) -> None:
        if self.parent is None:
            return
        now = time.monotonic()
        if now >= self._next:
            self._next = now + 0.25
            if os.getppid() != self.parent:
                raise SystemExit(1)


Item = tuple[str, str, bytes | None]  # (what, key, payload or None for a departure)


class Inbox:
    """A queue for a process's occasional events (liveliness, counters).

    Zenoh runs callbacks on its own thread and a slow one starves the others,
    so a callback only enqueues (tag, key, bytes) and, given a `Waker`, pokes
    the main thread out of whatever `Channel` it waits on; decoding happens
    in the main thread. Liveliness events arrive as (tag, key, b"") for an
    appearance and (tag, key, None) for a departure. Per-tick traffic goes
    through `Channel`s instead (see there why).
    """

    def __init__(self, waker: Waker | None = None) -> None:
        self.q: queue.SimpleQueue[Item] = queue.SimpleQueue()
        self._poke = waker.poke if waker is not None else (lambda: None)

    def data(self, tag: str) -> Callable[[zenoh.Sample], None]:
        put, poke = self.q.put, self._poke

        def on_sample(sample: zenoh.Sample) -> None:
            put((tag, str(sample.key_expr), sample.payload.to_bytes()))
            poke()

        return on_sample

    def liveliness(self, tag: str) -> Callable[[zenoh.Sample], None]:
        put, poke = self.q.put, self._poke

        def on_token(sample: zenoh.Sample) -> None:
            put((tag, str(sample.key_expr), presence(sample)))
            poke()

        return on_token

    def follow(self, session: zenoh.Session, key_expr: str, tag: str) -> Any:
        """Subscribe to the liveliness tokens on `key_expr`, the present ones
        first; keep the returned subscriber (it is undeclared when collected)."""
        return session.liveliness().declare_subscriber(key_expr, self.liveliness(tag), history=True)

    def get(self, timeout: float) -> Item | None:
        try:
            return self.q.get(timeout=max(timeout, 0.0))
        except queue.Empty:
            return None

    def get_nowait(self) -> Item | None:
        if self.q.empty():  # the common case, once per message: cheaper than a raised Empty
            return None
        try:
            return self.q.get_nowait()
        except queue.Empty:
            return None

    def drain(self) -> list[Item]:
        out: list[Item] = []
        while not self.q.empty():  # cheaper than a raised Empty, once or twice a tick
            out.append(self.q.get_nowait())
        return out


class Waker:
    """Wakes the main thread out of `Channel.recv` at a deadline, or at once.

    A channel's blocking `recv()` has no timeout (zenoh-python only checks
    signals every 100 ms inside it), so a deadline needs a sample: this
    thread puts one, session-local (it never leaves the process), on the key
    of the channel being waited on. The thread is only notified when a
    deadline comes earlier than the one it already sleeps towards, so at
    high tick rates (deadlines that keep moving later) it wakes a few times
    a second, not per tick.

    Arming is one uncontended C-level lock, and nothing is undone after the
    wait: the first Python code after a wake-up runs on cold caches, and a
    disarm there cost about 20 µs a wait (measured in situ, N = 50). So
    after `recv` returns the armed channel and deadline are stale until the
    next `arm`; if a stale deadline passes first, or a poke comes, one
    wake-up sample lands in a channel nobody waits on, and its next read
    skips it (`poll`) or returns None ("woken": look at your events), which
    costs one more turn of the loop and nothing else. Either uses the arm
    up: one arm, one wake-up sample at most, so a burst of pokes cannot fill
    a ring channel with wake-ups and push real samples out of it.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._armed: Channel | None = None
        self._deadline = math.inf
        self._target = -math.inf  # when the thread wakes next (-inf: it is running)
        self._poked = False
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="zswarm-waker", daemon=True)
        self._thread.start()

    def arm(self, ch: Channel, deadline: float) -> bool:
        """Before blocking in `ch`; False if a poke is pending (do not block)."""
        with self._lock:
            if self._poked:
                self._poked = False
                return False
            self._armed, self._deadline = ch, deadline
            if deadline < self._target:
                self._cond.notify()
        return True

    def poke(self) -> None:
        """From any thread: have the main thread look at its events now.

        The flag covers a main thread that is not blocked yet (its next `arm`
        refuses); the wake-up covers one that is.
        """
        with self._lock:
            self._poked = True
            # One wake-up per arm at most: a stale arm must not fill a small
            # ring with wake-ups and push real samples out of it.
            ch, self._armed = self._armed, None
        if ch is not None:
            with contextlib.suppress(Exception):  # a session closing under it
                ch.wake()

    def forget(self, ch: Channel) -> None:
        """`ch` is closing: never wake it again."""
        with self._lock:
            if self._armed is ch:
                self._armed, self._deadline = None, math.inf

    def stop(self) -> None:
        with self._lock:
            self._stopped = True
            self._cond.notify()
        self._thread.join(1.0)

    def _run(self) -> None:
        while True:
            with self._lock:
                if self._stopped:
                    return
                now = time.monotonic()
                ch = None
                if self._armed is not None and now >= self._deadline:
                    ch, self._armed, self._deadline = self._armed, None, math.inf
                else:
                    self._target = min(self._deadline, now + 1.0)
                    self._cond.wait(self._target - now)
                    self._target = -math.inf
            if ch is not None:
                with contextlib.suppress(Exception):  # a session closing under it
                    ch.wake()


class Channel:
    """A subscription read on the main thread, with a deadline.

    For a main loop that owns its time (the world's tick). Handing samples
    from a plain (indirect) callback to the main thread cost about 2-3x more
    per message than the main thread taking them from a channel itself
    (measured 140-160 against 45-75 microseconds per message received and
    answered); handling them in a `direct` callback instead (`Reactor`) is
    cheaper still. A ring buffer keeps the newest `capacity` samples, so a
    flood or a frozen reader can never block Zenoh's threads.
    """

    def __init__(self, session: zenoh.Session, key_expr: str, waker: Waker, capacity: int,
                 **subscriber: Any) -> None:  # fmt: skip
        if subscriber.get("allowed_origin") == zenoh.Locality.REMOTE:
            raise ValueError("a Channel's wake-ups are session-local: it cannot take remote samples only")
        self.sub = session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(capacity), **subscriber)
        # A key the expression matches, where only this process's wake-ups go.
        self._wake = session.declare_publisher(
            key_expr.replace("*", "_wake"), allowed_destination=zenoh.Locality.SESSION_LOCAL
        )
        self._token = os.urandom(16)  # no remote sample can look like a wake-up
        self._key = key_expr if "*" not in key_expr else None
        self._waker = waker

    def wake(self) -> None:
        self._wake.put(self._token)

    def _unpack(self, sample: zenoh.Sample) -> tuple[str, bytes] | None:
        raw = sample.payload.to_bytes()
        if raw == self._token:
            return None
        # A key without wildcards is the only key its samples can carry, and
        # building it from the sample costs two Zenoh objects per message.
        return (self._key or str(sample.key_expr)), raw

    def poll(self) -> tuple[str, bytes] | None:
        """A waiting sample, if any, without blocking."""
        while (sample := self.sub.try_recv()) is not None:
            got = self._unpack(sample)
            if got is not None:
                return got
        return None

    def recv(self, until: float) -> tuple[str, bytes] | None:
        """The next (key, payload); None at `until` or when woken (look at your events)."""
        sample = self.sub.try_recv()
        if sample is None:
            if time.monotonic() >= until or not self._waker.arm(self, until):
                return None
            sample = self.sub.recv()  # not disarmed after: see Waker
        return self._unpack(sample)

    def close(self) -> None:
        """Main thread only, never while it is in `recv` (ZENOH-NOTES)."""
        self._waker.forget(self)
        self.sub.undeclare()
        self._wake.undeclare()


def add_stats_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--stats-period", type=float, default=1.0, help="seconds between counter reports")


def check_stats_period(args: argparse.Namespace) -> None:
    if not 0.05 <= args.stats_period <= 3600:
        raise ParamError(f"--stats-period={args.stats_period} is not allowed: seconds in [0.05, 3600]")


class CounterReport:
    """A process's counters (`wire.Drops`) on its stats key every `period`
    seconds, and a log line whenever they have grown since the last one."""

    def __init__(self, name: str, source: str, publisher: zenoh.Publisher, drops: wire.Drops,
                 period: float) -> None:  # fmt: skip
        self.name, self.source, self.publisher, self.drops = name, source, publisher, drops
        self.period = period
        self.due = time.monotonic() + period  # the next report
        self._logged = 0

    def report_if_due(self, now: float, t: int) -> None:
        if now < self.due:
            return
        self.due = now + self.period
        self.publisher.put(wire.Stats(self.source, t, self.drops.as_dict()).encode())
        if self.drops.total() != self._logged:
            self._logged = self.drops.total()
            log(self.name, f"refused or partial so far: {self.drops.as_dict()}; last: {self.drops.last}")


def log(name: str, text: str) -> None:
    """One line on stderr (per-process logs under `zswarm up`)."""
    stamp = time.strftime("%H:%M:%S")
    print(f"{stamp} {name}: {text}", file=sys.stderr, flush=True)


def direct(
    callback: Callable[[zenoh.Sample], None], on_error: Callable[[BaseException], None]
) -> zenoh.handlers.Callback[zenoh.Sample]:
    """A handler that runs `callback` on the Zenoh thread that received the
    sample. A plain callable runs on a Python thread of its own instead, one
    more wake-up per sample (zenoh-python's `indirect`, marked unstable).

    Zenoh only logs what a callback raises, so anything raised goes to
    `on_error` (which must not raise). The thread's Python state is kept from
    its first sample on: a Zenoh thread has none, and zenoh-python makes and
    destroys one around every call, a page fault and about 10 µs a sample
    (measured: 20 000 samples, 20 002 minor faults and 0.30 s of CPU, against
    2 and 0.07 s kept).
    """

    def on_sample(sample: zenoh.Sample) -> None:
        if threading.get_ident() not in _KEPT_STATES:
            _keep_thread_state()
        try:
            callback(sample)
        except BaseException as exc:
            on_error(exc)

    return zenoh.handlers.Callback(on_sample, indirect=False)


_KEPT_STATES: set[int] = set()


def _keep_thread_state() -> None:
    """Hold one more reference to this thread's Python state, never dropped,
    so that leaving a callback does not destroy it (the C API's own way:
    PyGILState_Ensure nests, and the state lives while the count is > 0)."""
    ctypes.pythonapi.PyGILState_Ensure()
    _KEPT_STATES.add(threading.get_ident())


def declare_keys(session: zenoh.Session, key_exprs: Iterable[str]) -> list[zenoh.KeyExpr]:
    """Declare the concrete keys a wildcard subscription will receive on
    (every agent's state key, say); keep the result while subscribed.

    Zenoh matches a declared key against the session's subscriptions once
    and keeps the answer; a key it has not seen declared is matched again
    for every sample (`Resource::get_matches`: a tenth of the hub's CPU in
    `perf`; measured in a receiving process, about 4.2-6.2 against
    2.5-4.7 µs per sample).
    """
    return [session.declare_keyexpr(k) for k in key_exprs]


def presence(sample: zenoh.Sample) -> bytes | None:
    """A liveliness sample as an `Item` carries it: b"" appears, None leaves."""
    return None if sample.kind == zenoh.SampleKind.DELETE else b""


class Reactor:
    """A process that handles its messages where Zenoh delivers them
    (`direct` callbacks) while its main thread keeps the clock.

    Why: an agent is woken twice a tick and answers each time with one put.
    Read from a `Channel` on the main thread, every message cost three thread
    wake-ups (Zenoh's thread receives and wakes the main thread, which
    decodes, decides and puts, which wakes Zenoh's thread to send), each on
    caches the other processes have emptied. In a direct callback all of it
    runs on the thread that received the sample, and the put leaves from
    there: one wake-up per message (README "How a process reads its messages").

    Everything the handlers touch is guarded by `lock`: the callbacks (one
    Zenoh thread, unless a user's ZENOH_RUNTIME gives it more) and the main
    thread (deadlines, counter reports, the parent watch; it also declares
    and undeclares subscribers, which it never does under the lock or inside
    a callback). A callback's exception goes to `fail`, and the main thread
    raises it.

    A put in a callback is sent by the very thread that runs it, once the
    callback returns. It could only wait if the link's queue (two 64 KB
    batches per priority) were full of unsent messages, which needs a socket
    nobody reads; each callback puts one message, and Zenoh closes a link
    blocked for `wait_before_close` (5 s by default).
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.clock = threading.Condition(self.lock)  # the main thread sleeps on it
        self.waits_until = math.inf  # while it sleeps: when it wakes at the latest
        self.failure: BaseException | None = None

    def direct(self, handler: Callable[[zenoh.Sample], None]) -> zenoh.handlers.Callback[zenoh.Sample]:
        return direct(handler, self.fail)

    def fail(self, exc: BaseException) -> None:
        with self.lock:
            if self.failure is None:
                self.failure = exc
            self.clock.notify()

    def wake_by(self, deadline: float) -> None:
        """Under the lock: have the main thread up by `deadline`."""
        if deadline < self.waits_until:
            self.clock.notify()

    def sleep(self, now: float, until: float) -> None:
        """Main thread, under the lock: raise a callback's failure, or sleep
        until `until`, a `wake_by` that needs it earlier, or a failure."""
        if self.failure is not None:
            raise self.failure
        self.waits_until = until
        self.clock.wait(max(until - now, 0.0))
        self.waits_until = math.inf
