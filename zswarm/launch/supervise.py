"""The processes `zswarm up` starts: started, supervised and stopped by their pids.

This module owns a child's life under `up` (docs/faults.md, "Supervision
and restart policies"): how a child runs zswarm (`entry`, `child_env`), its
command line and restart policy, the doubling wait before a restart, the
events of its exits and restarts, and the stop (SIGTERM, then SIGKILL after
STOP_SECONDS).
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from zswarm.launch.limits import OomScores, limit_met, spawn_error
from zswarm.net import lifecycle, zconfig

STOP_SECONDS = 1.5  # SIGTERM grace before SIGKILL: the whole stop stays under 2 s


def entry() -> list[str]:
    """How a child runs zswarm: this interpreter with `-P`, so that its
    working directory is not put first on its module path, where a folder
    named zswarm (a checkout, say) would shadow the package (docs/runtime.md)."""
    return [sys.executable, "-P", "-m", "zswarm.cli"]


def child_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of a child started with `entry`: `base` (default this
    process's), and, when this process imported zswarm from the folder `-P`
    leaves out (``python -m zswarm.cli`` run in a checkout), that folder put
    first on PYTHONPATH, so that every child runs the code this one runs."""
    env = dict(os.environ if base is None else base)
    if zconfig.user_runtime(env) is None:
        env.pop("ZENOH_RUNTIME", None)  # each child chooses its own (lifecycle.open_session)
    root = Path(__file__).resolve().parents[2]  # the folder holding this zswarm package
    unsafe = None if sys.flags.safe_path or not sys.path else Path(sys.path[0] or ".").resolve()
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if unsafe == root and not any(Path(p).resolve() == root for p in paths):
        env["PYTHONPATH"] = os.pathsep.join([str(root), *paths])
    return env


def command_line(argv: list[str], prefix: Sequence[str] = ()) -> list[str]:
    """A child's whole command line: `argv` from the zswarm command's name on,
    under `prefix` (``ip netns exec NS``), ended with its parent."""
    return [*prefix, *entry(), *argv, "--exit-with-parent"]


def free_loopback_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


RESTART_POLICIES = ("on-failure", "never")
BACKOFF_S = (0.5, 8.0)  # first wait before a restart, and the cap as it doubles
STEADY_S = 30.0  # a process up this long has its restart count cleared (systemd's StartLimitIntervalSec)

Detail = dict[str, int | float | str | bool]
EventSink = Callable[[str, str, Detail], None]


def subject_of(name: str) -> str:
    """A process's name ("agent3", "world") as an Event subject ("agent/3", "world")."""
    return f"agent/{name[5:]}" if name.startswith("agent") and name[5:].isdigit() else name


@dataclass
class Child:
    """One supervised process: its command line, policy and what became of it."""

    name: str
    argv: list[str]
    policy: str
    stdout: int | IO[Any] | None
    proc: subprocess.Popen[bytes]
    attempts: int = 0
    started: float = 0.0
    held: bool = False  # ended on purpose (a fault, the user): supervision leaves it down
    noticed: bool = False  # its exit has been reported
    next_start: float | None = None
    gave_up: bool = False
    reason: str = ""  # why the next start happens


class Children:
    """The processes `up` started, supervised and ended only by their pids.

    Every process is started from the main thread: a child's parent-death
    signal (lifecycle.ParentWatch) fires when the thread that started it
    ends, so a child started from another thread would die with that thread.
    """

    def __init__(self, run_dir: Path, events: EventSink, max_restarts: int,
                 oom: OomScores | None = None) -> None:  # fmt: skip
        self.run_dir = run_dir
        self.events = events
        self.max_restarts = max_restarts
        self.oom = oom  # the children's OOM scores raised as they start (zswarm.launch.limits)
        self.kids: dict[str, Child] = {}
        self.unwritten: set[str] = set()  # up's own files it could not write, said once each
        self.env = dict(child_env(), **{lifecycle.PARENT_PID_ENV: str(os.getpid())})

    @property
    def procs(self) -> dict[str, subprocess.Popen[bytes]]:
        return {n: c.proc for n, c in self.kids.items()}

    def _spawn(self, argv: list[str], name: str, stdout: int | IO[Any] | None) -> subprocess.Popen[bytes]:
        """Start a child; SpawnError (naming it and the limits) when it cannot be."""
        try:
            proc = self._popen(argv, name, stdout)
        except OSError as exc:  # BlockingIOError (EAGAIN) at fork: the process or thread limit
            raise spawn_error(name, exc) from None
        if self.oom is not None:
            self.oom.raise_child(name, proc.pid)
        return proc

    def _popen(self, argv: list[str], name: str, stdout: int | IO[Any] | None) -> subprocess.Popen[bytes]:
        with (self.run_dir / f"{name}.log").open("ab") as err:
            return subprocess.Popen(
                argv,
                stdout=stdout if stdout is not None else err,
                stderr=err,
                stdin=subprocess.DEVNULL,
                env=self.env,
                # Own process group: a terminal's Ctrl-C reaches `up` alone,
                # which then stops the children in order. Not a new session:
                # Linux puts each session in its own scheduler autogroup, and
                # dozens of agents in as many groups starve the world of the
                # CPU at the wrong moments (real-time ticks then come late).
                process_group=0,
            )

    def start(
        self, name: str, argv: list[str], stdout: int | IO[Any] | None = None,
        policy: str = "never", prefix: Sequence[str] = (),
    ) -> subprocess.Popen[bytes]:  # fmt: skip
        full = command_line(argv, prefix)
        proc = self._spawn(full, name, stdout)
        # A restart writes its "ready" line to the log: nobody reads a pipe then.
        again = None if stdout == subprocess.PIPE else stdout
        self.kids[name] = Child(name, full, policy, again, proc, started=time.monotonic())
        return proc

    def record(self) -> None:
        """processes.json: every child's name, pid and command line. A file up
        cannot write (a full disk) is said once and the run goes on."""
        table = [{"name": n, "pid": c.proc.pid, "args": c.argv} for n, c in self.kids.items()]
        tmp = self.run_dir / "processes.json.tmp"
        try:
            tmp.write_text(json.dumps(table, indent=1) + "\n")
            tmp.replace(self.run_dir / "processes.json")
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            self.cannot_write("processes.json", exc)
            return
        self.unwritten.discard("processes.json")

    def cannot_write(self, what: str, exc: OSError) -> None:
        if what not in self.unwritten:
            self.unwritten.add(what)
            say(f"error: cannot write {self.run_dir / what}: {exc.strerror or exc}; the run goes on")

    # -- what the fault injector uses (zswarm.launch.inject.Processes) ---------
    def has(self, name: str) -> bool:
        return name in self.kids

    def running(self, name: str) -> bool:
        return name in self.kids and self.kids[name].proc.poll() is None

    def signal(self, name: str, sig: int) -> bool:
        if not self.running(name):
            return False
        with contextlib.suppress(ProcessLookupError):
            self.kids[name].proc.send_signal(sig)
            return True
        return False

    def hold(self, name: str) -> None:
        child = self.kids[name]
        child.held, child.next_start = True, None

    def alive_agents(self) -> list[int]:
        return sorted(int(n[5:]) for n, c in self.kids.items()
                      if n.startswith("agent") and not c.held and c.proc.poll() is None)  # fmt: skip

    def start_again(self, name: str, reason: str) -> None:
        """Start a process that is down again (now), with its command line."""
        child = self.kids[name]
        if child.proc.poll() is None:
            return
        self._notice(child)
        child.held, child.gave_up = False, False
        self._restart(child, reason)

    def restart(self, name: str, reason: str) -> None:
        """Stop a process (SIGTERM, SIGKILL after the grace) and start it again."""
        child = self.kids[name]
        child.held = True
        self.stop([name])
        self.start_again(name, reason)

    # -- supervision ----------------------------------------------------------
    def _notice(self, child: Child) -> None:
        if child.noticed:
            return
        child.noticed = True
        code = child.proc.returncode
        detail: Detail = {"code": code} if code >= 0 else {"signal": signal.Signals(-code).name}
        detail["pid"] = child.proc.pid
        if child.held:
            detail["held"] = True
        elif code != 0:  # why, in its own words: a limit met in zenoh.open, say, said at once
            why = last_line(self.run_dir / f"{child.name}.log")
            if why:
                detail["why"] = why
        self.events("process_exit", subject_of(child.name), detail)
        limit = None if child.held or code == 0 else limit_met(child.name, str(detail.get("why", "")))
        if limit is not None:  # the machine is at its limit: a restart would meet it again; the run ends
            raise limit

    def _restart(self, child: Child, reason: str) -> None:
        child.attempts += 1
        try:
            child.proc = self._spawn(child.argv, child.name, child.stdout)
        except RuntimeError as exc:  # SpawnError: said at once, tried again after the wait, up to the limit
            say(f"error: {exc}")
            child.next_start = None
            if child.attempts >= self.max_restarts:
                child.gave_up = True
                self.events("process_gave_up", subject_of(child.name), {"attempts": child.attempts})
            else:
                child.next_start = time.monotonic() + min(BACKOFF_S[0] * 2**child.attempts, BACKOFF_S[1])
                child.reason = reason
            return
        child.started, child.noticed, child.next_start = time.monotonic(), False, None
        self.record()
        self.events("process_restart", subject_of(child.name),
                    {"attempt": child.attempts, "by": reason, "pid": child.proc.pid})  # fmt: skip

    def supervise(self, now: float) -> None:
        """Report exits; restart on failure (after a doubling wait), up to the limit."""
        for child in self.kids.values():
            if child.proc.poll() is None:
                if child.attempts and now - child.started > STEADY_S:
                    child.attempts = 0
                continue
            if not child.noticed:
                self._notice(child)
                failed = child.proc.returncode != 0
                if child.held or child.policy != "on-failure" or not failed:
                    continue
                if child.attempts >= self.max_restarts:
                    child.gave_up = True
                    self.events("process_gave_up", subject_of(child.name), {"attempts": child.attempts})
                    continue
                wait = min(BACKOFF_S[0] * 2**child.attempts, BACKOFF_S[1])
                child.next_start, child.reason = now + wait, "supervision"
            if child.next_start is not None and now >= child.next_start:
                self._restart(child, child.reason)

    def down_for_good(self, name: str) -> bool:
        """Whether a process is down with no restart to come (held, gave up, or no policy)."""
        child = self.kids[name]
        if child.proc.poll() is None or child.next_start is not None:
            return False
        return child.held or child.gave_up or child.policy != "on-failure" or child.proc.returncode == 0

    def stop(self, names: list[str] | None = None) -> None:
        chosen = [c.proc for n, c in self.kids.items() if names is None or n in names]
        live = [p for p in chosen if p.poll() is None]
        for p in live:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(signal.SIGTERM)
                p.send_signal(signal.SIGCONT)  # a frozen process handles its SIGTERM only once thawed
        end = time.monotonic() + STOP_SECONDS
        for p in live:
            try:
                p.wait(max(end - time.monotonic(), 0.0))
            except subprocess.TimeoutExpired:
                p.kill()
        for p in live:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(1.0)
        if names is None:
            for p in chosen:
                if p.stdout is not None:
                    p.stdout.close()


def last_line(log: Path, tail: int = 4096) -> str:
    """The last line of a log that says something (at most 200 characters), or ""."""
    try:
        with log.open("rb") as f:
            size = f.seek(0, 2)
            f.seek(max(size - tail, 0))
            lines = [x.strip() for x in f.read().decode(errors="replace").splitlines() if x.strip()]
    except OSError:
        return ""
    return lines[-1][-200:] if lines else ""


def wait_ready(proc: subprocess.Popen[bytes], name: str, timeout: float, log: Path) -> str:
    """The "ready ..." line a router or hub prints once it serves; else an
    error that quotes the last line of its log (the reason, in its words)."""
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    line = proc.stdout.readline().decode(errors="replace").strip() if ready else ""
    if not line.startswith("ready"):
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(1.0)  # a process that failed has written its reason by now
        reason = ""
        with contextlib.suppress(OSError):
            lines = [x.strip() for x in log.read_text(errors="replace").splitlines() if x.strip()]
            reason = f": {lines[-1]}" if lines else ""
        raise RuntimeError(f"the {name} did not start{reason} (see {log})")
    return line


def say(text: str) -> None:
    print(f"zswarm up: {text}", flush=True)
