"""`zswarm monitor`: log every tick of a distributed run and show a status line.

This module wires `monitor_logic.MonitorLogic` to a transport and to its
outputs: the log file (JSON Lines, appended, flushed per record) and the
status line on stdout, the records in the order the logic returned them
whichever thread delivered what made them (`InOrder`). It only listens, but
for its liveliness token and its questions to the world's tick history
(`HistoryAsker`). It carries on an
unfinished run's log (`monitor_logic.read_resume`) and is its log's one
writer (`LogLock`, `--standby`). docs/runtime.md, "Logs"; docs/faults.md,
"Which ticks the monitor logs".
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import fcntl
import json
import os
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import BinaryIO, TextIO, TypeVar

from zswarm import wire
from zswarm.net import lifecycle, zconfig
from zswarm.net.agreement import check_world
from zswarm.net.monitor_logic import HISTORY, HISTORY_WAIT, RECORD, STATUS, MonitorLogic, Resume, read_resume
from zswarm.net.reactor import Clock, Reactor
from zswarm.net.transport import Handler, Message, Out, Publisher, QoS, Transport, TransportFactory
from zswarm.params import Params, StartError, add_param_arguments, params_from_args
from zswarm.security import attest

# Seconds without a turn of the main thread (which turns at least every
# quarter of a second) that mean the monitor was stopped: a freeze, logged as
# monitor_stall once it runs again. Well above what a loaded machine delays.
STALL = 2.0
STANDBY_POLL = 0.25  # seconds between a standby monitor's tries of the lock
STANDBY_NOTE = 60.0  # seconds between its lines saying it still waits
A = TypeVar("A")  # what a handler is given beside the key: a payload or a presence


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--log", default="monitor.jsonl", help="JSON Lines file to append to")
    parser.add_argument("--positions", action="store_true", help="also log every agent's pose each tick")
    parser.add_argument("--quiet", action="store_true", help="no status line")
    parser.add_argument("--keep-going", action="store_true", help="do not exit after the world's final tick")
    parser.add_argument(
        "--standby", action="store_true",
        help="if another monitor writes the log, wait and take it over when that one ends (default: refuse)",
    )  # fmt: skip
    attest.add_monitor_arguments(parser)
    lifecycle.add_sched_argument(parser, "batch")
    zconfig.add_zenoh_arguments(parser)
    add_param_arguments(parser)


class LogLock:
    """The one writer of a log: an exclusive `flock` on the log file itself
    (whatever path names it), held while the file is open, and released by
    the kernel however the process ends, SIGKILL included. Who holds it (pid,
    host, since) is written beside the log, in `<log>.lock`, for the message
    that refuses a second writer. flock works across hosts on NFS (Linux
    emulates it with POSIX locks there), hence the host."""

    def __init__(self, path: Path, out: BinaryIO) -> None:
        self.path, self.out = path, out
        real = path.resolve()  # a log named through a link has its holder beside the file itself
        self.about = real.with_name(real.name + ".lock")

    def take(self) -> bool:
        """Take the lock if it is free; False if another process holds it."""
        try:
            fcntl.flock(self.out.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        me = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time()}
        tmp = self.about.with_name(self.about.name + f".{os.getpid()}")
        with contextlib.suppress(OSError):  # who holds it is a courtesy; the lock is what counts
            tmp.write_text(json.dumps(me) + "\n")
            os.replace(tmp, self.about)
        return True

    def holder(self) -> str:
        """The holder in words, from `<log>.lock`."""
        try:
            who = json.loads(self.about.read_text())
            since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(float(who["since"])))
            return f"pid {int(who['pid'])} on host {who['host']} (since {since})"
        except (OSError, ValueError, KeyError, TypeError):
            return f"a process that left no {self.about.name} (not a zswarm monitor of this version?)"

    def refused(self) -> StartError:
        return StartError(
            f"the log {self.path} is being written by another monitor: {self.holder()}; stop that one, "
            "give another --log, or add --standby to take over when it ends"
        )

    def wait(self, watch: Callable[[], None], say: Callable[[str], None]) -> None:
        """As a standby: wait until the lock is free and take it."""
        say(f"standby: the log {self.path} is written by {self.holder()}; taking it over when that one ends")
        began = note = time.monotonic()
        while not self.take():
            watch()
            time.sleep(STANDBY_POLL)
            if time.monotonic() - note >= STANDBY_NOTE:
                note = time.monotonic()
                say(f"standby for {note - began:.0f} s: {self.path} is still written by {self.holder()}")
        say(f"took over the log {self.path} after {time.monotonic() - began:.1f} s as a standby")


FULL = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})  # a write refused for want of room


class FileLines:
    """Records appended to a file, each written whole as it comes.

    A full disk (ENOSPC, EDQUOT, EFBIG) stops the log, and only the log: the
    file is cut back to its last whole record, `on_full` says so once (the
    monitor's `log_full` Event, which `up` prints, and a line on its
    stderr), and the records after are counted (`lost`), not written. The
    monitor runs on, so the swarm does: it still follows the ticks, says the
    end to the world (`log_end`) and keeps its status line. Writing again
    when room comes back would leave a log with a hole that says nothing of
    it, so it does not; the world's summary and `up`'s last line give the
    run's result."""

    def __init__(self, out: BinaryIO, on_full: Callable[[str], None] | None = None) -> None:
        self.out, self.on_full = out, on_full
        self.full = False
        self.lost = 0  # records not written since the disk was full

    def put(self, payload: bytes) -> None:
        if self.full:
            self.lost += 1
            return
        fd = self.out.fileno()
        start = os.fstat(fd).st_size
        try:
            self.out.flush()  # what was written through the file object (a torn record's end)
            view = memoryview(payload)
            while view:  # appended (the file is opened to append), whole or cut back below
                view = view[os.write(fd, view) :]
        except OSError as exc:
            if exc.errno not in FULL:
                raise
            with contextlib.suppress(OSError):
                os.ftruncate(fd, start)
            self.full, self.lost = True, 1
            if self.on_full is not None:
                self.on_full(exc.strerror or str(exc))


class StatusLine:
    """The status line: redrawn in place on a terminal, one line each otherwise."""

    def __init__(self, out: TextIO, tty: bool) -> None:
        self.out, self.tty = out, tty

    def put(self, payload: bytes) -> None:  # lost, not raised, on a full disk (lifecycle.write_line)
        if self.tty:
            lifecycle.write_line(self.out, "\r" + payload.decode(), end="\x1b[K")
        else:
            lifecycle.write_line(self.out, payload.decode())


class HistoryAsker:
    """The publisher of the logic's history questions: each payload is asked
    of the world's history key, and the replies, then the end of the
    answer, go back to the logic.

    `threaded`: ask on a thread of its own. A Zenoh get waits for replies
    that Zenoh's thread delivers, and a question can come from a callback on
    that very thread; the in-memory bus answers in the caller's thread, so
    there it asks inline."""

    def __init__(self, transport: Transport, key: str, reply: Handler, done: Handler, threaded: bool) -> None:
        self.transport, self.key, self.reply, self.done, self.threaded = transport, key, reply, done, threaded

    def put(self, payload: bytes) -> None:
        if self.threaded:
            threading.Thread(target=self.ask, args=(payload,), name="history", daemon=True).start()
        else:
            self.ask(payload)

    def ask(self, payload: bytes) -> None:
        try:
            replies = self.transport.get(self.key, payload, HISTORY_WAIT)
        except Exception as exc:  # the transport closed under it, say: the logic settles it anyway
            lifecycle.log("monitor", f"asking the world's history failed: {exc!r}")
            replies = []
        for raw in replies:
            self.reply(self.key, raw)
        self.done(self.key, b"")


class _Queued:
    """What the reactor publishes in place of the records queued by `InOrder.take`."""

    def encode(self) -> bytes:
        return b""


QUEUED = _Queued()


class InOrder:
    """The log's records written in the order the logic returned them,
    whichever thread publishes them.

    The reactor publishes a callback's outputs after its lock is released
    (docs/runtime.md, "The reading model"), so the outputs of two threads
    can interleave: a live tick that follows a fill from the world's
    history, logged on Zenoh's thread, would be written among the filled
    ticks the history's thread is still writing. So the logic's records
    join one queue under the reactor's lock (`take`, in the logic's order),
    and what the reactor publishes in their place (`put`) writes the queue
    out: one thread at a time, a thread that finds another writing leaving
    its records to that one, which writes until the queue is empty. The
    writing thread's own output counts as unpublished until then, so the
    monitor still ends only once its log is whole."""

    def __init__(self, lines: Publisher) -> None:
        self.lines = lines
        self.guard = threading.Lock()  # held only to queue or take records, never to write them
        self.queue: list[Message] = []
        self.writing = False

    def take(self, out: Sequence[Out]) -> list[Out]:
        """Under the reactor's lock: queue the logic's records; the outputs
        to publish, with one `QUEUED` where the last record was."""
        last = max((i for i, (key, _) in enumerate(out) if key == RECORD), default=-1)
        if last < 0:
            return list(out)
        with self.guard:
            self.queue += [msg for key, msg in out if key == RECORD]
        rest = [(key, msg) for key, msg in out[:last] if key != RECORD]
        return [*rest, (RECORD, QUEUED), *out[last + 1 :]]

    def put(self, payload: bytes) -> None:
        """Outside the lock: write what is queued, unless another thread is writing it."""
        with self.guard:
            if self.writing:
                return
            self.writing = True
        try:
            while True:
                with self.guard:
                    batch, self.queue = self.queue, []
                    if not batch:
                        self.writing = False
                        return
                for msg in batch:
                    self.lines.put(msg.encode())
        except BaseException:
            with self.guard:
                self.writing = False
            raise


class _Logic:
    """The monitor's logic as its reactor sees it: the records of what it
    returns are queued by `InOrder` under the reactor's lock."""

    def __init__(self, logic: MonitorLogic, order: InOrder) -> None:
        self.logic, self.order = logic, order

    @property
    def done(self) -> bool:
        return self.logic.done

    def wake_at(self) -> float:
        return self.logic.wake_at()

    def on_time(self, now: float) -> list[Out]:
        return self.order.take(self.logic.on_time(now))

    def of(self, method: Callable[[str, A, float], Sequence[Out]]) -> Callable[[str, A, float], list[Out]]:
        """`method` of the logic, its records queued."""
        return lambda key, value, now: self.order.take(method(key, value, now))


def wire_monitor(logic: MonitorLogic, transport: Transport, log: Publisher, records: Publisher,
                 status: Publisher, swarm: str, clock: Clock = time.monotonic,
                 threaded_history: bool = False) -> Reactor:  # fmt: skip
    order = InOrder(records)
    seen = _Logic(logic, order)
    r = Reactor(seen, transport, log, clock)
    keys = logic.keys
    done = r.on(seen.of(lambda key, raw, now: logic.on_history_done(now)))
    asker = HistoryAsker(transport, keys.history, r.on(seen.of(logic.on_history)), done, threaded_history)
    r.pubs[RECORD], r.pubs[STATUS], r.pubs[HISTORY] = order, status, asker
    r.publish(keys.event("monitor"), QoS.MONITOR)  # its log_end, for the world
    r.call(lambda: order.take(logic.start(swarm, time.time())))
    transport.subscribe(keys.tick, r.on(seen.of(logic.on_tick)))
    transport.subscribe(keys.all_events, r.on(seen.of(logic.on_event)))
    transport.subscribe(keys.all_agent_stats, r.on(seen.of(logic.on_stats)))
    transport.subscribe(keys.hub_stats, r.on(seen.of(logic.on_stats)))
    for service in (keys.world_alive, keys.hub_alive, keys.router_alive):
        transport.follow(service, r.on_presence(seen.of(logic.on_service)))
    transport.token(keys.monitor_alive)
    return r


def resume_from(path: Path, swarm: str, params: Params) -> Resume | None:
    """Where the log at `path` stands, if its last run is this one and has not ended."""
    if not path.is_file():
        return None
    with path.open(encoding="utf-8", errors="replace") as lines:
        return read_resume(lines, swarm, params)


def ends_a_line(path: Path) -> bool:
    """Whether the file is empty or its last byte ends a line."""
    with path.open("rb") as f:
        if f.seek(0, 2) == 0:
            return True
        f.seek(-1, 2)
        return f.read(1) == b"\n"


def run(
    args: argparse.Namespace, transport: TransportFactory | None = None, stop: threading.Event | None = None
) -> int:
    params = params_from_args(args)
    zconfig.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)
    verifier = attest.verifier_of(args)
    path = Path(args.log)
    tty = sys.stdout.isatty()

    def body(shell: lifecycle.Shell) -> int:
        path.parent.mkdir(parents=True, exist_ok=True)
        out = shell.enter(path.open("ab"))  # closed after the transport: no callback writes then
        lock = LogLock(path, out)
        took_over = False
        if not lock.take():  # before anything is read or connects: one writer per log
            if not args.standby:
                raise lock.refused()
            lock.wait(shell.watch.check, lambda text: lifecycle.log("monitor", text))
            took_over = True
        resume = resume_from(path, args.swarm, params)  # what the log holds now that it is ours
        if took_over and resume is None and path.stat().st_size > 0:
            # The holder ended its run (or the log holds another's): a new start record would
            # hide that run from `zswarm report`, so a standby has nothing to take over.
            lifecycle.log("monitor", f"standby: the run in {path} has ended; nothing to take over")
            return 0
        if resume is not None and not ends_a_line(path):
            out.write(b"\n")  # a record torn by a kill ends here; the next starts on its own line
        transport = shell.open_transport(params=params)
        period = None if args.quiet else (0.2 if tty else 2.0)
        logic = MonitorLogic(params, keys, time.monotonic(), positions=args.positions,
                             keep_going=args.keep_going, status_period=period, resume=resume,
                             stall=STALL, verifier=verifier)  # fmt: skip
        if resume is not None:
            lifecycle.log("monitor", f"resuming the log of {path} after tick {resume.last.t}")
        records = FileLines(out)
        reactor = wire_monitor(logic, transport, lifecycle.LogLines("monitor"), records,
                               StatusLine(sys.stdout, tty), args.swarm, threaded_history=True)  # fmt: skip

        def full(why: str) -> None:  # said on the wire (up prints it) and on stderr, once
            t = logic.chain.last.t
            lifecycle.log("monitor", f"error: cannot write the log {path}: {why}; the monitor stops "
                          f"writing it at tick {t} and the swarm runs on")  # fmt: skip
            detail: dict[str, int | float | str | bool] = {
                "log": str(path)[-200:],
                "why": why[:200],
                "after": t,
            }
            event = wire.Event(t, time.time(), "monitor", "log_full", "monitor", detail)
            reactor.pubs[keys.event("monitor")].put(event.encode())

        records.on_full = full
        check_world(transport, keys, params, "this monitor", "monitor", on_differ=reactor.fail)
        reactor.serve(shell.watch.check)
        if tty and not args.quiet:
            print()
        return 0

    return lifecycle.run_process(args, "monitor", body, transport, stop)
