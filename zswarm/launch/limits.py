"""The machine's limits as `zswarm up` meets them: the OOM killer's choice and the process limit.

`up` lowers its own OOM score (`UP_OOM_SCORE_ADJ`, where CAP_SYS_RESOURCE
allows it) and raises its children's (`OOM_SCORE_ADJ`), agents first, as
systemd's ``OOMScoreAdjust=`` does: an agent lost is a fault the swarm
survives, `up` lost is the whole run. A child that cannot be started for a
limit (EAGAIN: the process, thread, pid or cgroup pids.max limit) is
`SpawnError`, naming it and the limits. docs/deployment.md, "The security
model" (resources).
"""

from __future__ import annotations

import errno
import resource
from collections.abc import Callable
from pathlib import Path

UP_OOM_SCORE_ADJ = -500  # up itself: lowered when permitted
# Its children, by kind: the first to go are the ones the swarm survives losing.
OOM_SCORE_ADJ = {"agent": 800, "record": 600, "dash": 600, "hub": 400, "monitor": 300, "world": 100,
                 "router": 100}  # fmt: skip
PROC = Path("/proc")


def kind_of(name: str) -> str:
    """A child's kind from its name: "agent3" -> "agent"."""
    return "agent" if name.startswith("agent") and name[5:].isdigit() else name


def set_oom_score_adj(pid: int | str, value: int, proc: Path = PROC) -> str | None:
    """Write `value` to /proc/<pid>/oom_score_adj; None when done, else why not."""
    try:
        (proc / str(pid) / "oom_score_adj").write_text(f"{value}\n")
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


class OomScores:
    """`up`'s OOM choice: its own score lowered, each child's raised as it starts.
    What could not be done is said once (`say`), not at every start."""

    def __init__(self, say: Callable[[str], None], proc: Path = PROC) -> None:
        self.say, self.proc = say, proc
        self.told = False

    def lower_self(self) -> bool:
        why = set_oom_score_adj("self", UP_OOM_SCORE_ADJ, self.proc)
        if why is not None:
            self.say(f"cannot lower up's own OOM score to {UP_OOM_SCORE_ADJ} ({why}: it needs "
                     "CAP_SYS_RESOURCE, as systemd's OOMScoreAdjust= has); its children's are raised, "
                     "agents first")  # fmt: skip
        return why is None

    def raise_child(self, name: str, pid: int) -> None:
        value = OOM_SCORE_ADJ.get(kind_of(name))
        if value is None:
            return
        why = set_oom_score_adj(pid, value, self.proc)
        if why is not None and not self.told:
            self.told = True
            self.say(f"cannot raise the OOM score of {name} (pid {pid}) to {value}: {why}; the kernel's "
                     "OOM killer may pick up itself (said once)")  # fmt: skip


class SpawnError(RuntimeError):
    """A child that could not be started, with the limits that may be why."""


def _read(path: Path) -> str | None:
    try:
        return path.read_text().strip()
    except OSError:
        return None


def cgroup_pids_max(proc: Path = PROC, sys_fs: Path = Path("/sys/fs/cgroup")) -> str | None:
    """This process's cgroup pids.current and pids.max (v2, or v1's pids
    controller), as "current/max", if any."""
    text = _read(proc / "self" / "cgroup") or ""
    for line in text.splitlines():
        _, controllers, path = line.split(":", 2) if line.count(":") >= 2 else ("", "", "")
        if controllers == "":  # v2
            group = sys_fs / path.lstrip("/")
        elif "pids" in controllers.split(","):  # v1
            group = sys_fs / "pids" / path.lstrip("/")
        else:
            continue
        limit, current = _read(group / "pids.max"), _read(group / "pids.current")
        if limit is not None:
            return f"{current or '?'}/{limit}"
    return None


def spawn_limits(proc: Path = PROC) -> str:
    """The limits on new processes and threads, in words."""
    soft, _hard = resource.getrlimit(resource.RLIMIT_NPROC)
    nproc = "unlimited" if soft == resource.RLIM_INFINITY else str(soft)
    parts = [f"ulimit -u {nproc}"]
    for name in ("threads-max", "pid_max"):
        value = _read(proc / "sys" / "kernel" / name)
        if value is not None:
            parts.append(f"kernel.{name} {value}")
    cgroup = cgroup_pids_max(proc)
    if cgroup is not None:
        parts.append(f"cgroup pids {cgroup}")
    return ", ".join(parts)


# What a process that met the process or thread limit says last (Python's
# thread start, fork's EAGAIN, Rust's thread spawn in Zenoh's runtime).
LIMIT_WORDS = ("can't start new thread", "Resource temporarily unavailable", "WouldBlock",
               "failed to spawn thread")  # fmt: skip


def limit_met(name: str, last_line: str) -> SpawnError | None:
    """The error of a child `name` that ended saying `last_line`, when that
    says it met the process or thread limit; None otherwise."""
    if not any(w in last_line for w in LIMIT_WORDS):
        return None
    return SpawnError(f"{name} could not run: {last_line}: the limit of processes or threads is reached "
                      f"({spawn_limits()}); stop some processes or raise the limit")  # fmt: skip


def spawn_error(name: str, exc: OSError) -> SpawnError:
    """The error of a child `name` whose start failed with `exc`."""
    what = exc.strerror or str(exc)
    if exc.errno in (errno.EAGAIN, errno.ENOMEM) or isinstance(exc, BlockingIOError):
        return SpawnError(f"cannot start {name}: {what}: the limit of processes or threads is reached "
                          f"({spawn_limits()}); stop some processes or raise the limit")  # fmt: skip
    return SpawnError(f"cannot start {name}: {what}")
