"""`zswarm top`: a live table of a swarm's processes.

One row per process the swarm shows (its liveliness token, its Stats, or
the run directory's processes.json): whether its token is up, the newest
tick it reported and how far that was behind the world's when the report
came (not when the table is drawn), how long ago that was, its CPU and
memory (from /proc, for the processes of `--run-dir` on this host; the
wire carries no CPU figures), and the messages it refused, by reason.
`--format json` prints each table as JSON Lines. docs/monitoring.md,
"Terminal tools".
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from zswarm import wire
from zswarm.inspect import session
from zswarm.inspect.decode import Decoder, writer
from zswarm.inspect.topic import columns
from zswarm.params import ParamError

_TICKS = os.sysconf("SC_CLK_TCK")
_PAGE = os.sysconf("SC_PAGE_SIZE")
HEADER = ("PROCESS", "ALIVE", "TICK", "BEHIND", "AGO", "CPU%", "RSS MiB", "REFUSED")


def canonical(name: str) -> str:
    """`up`'s process names ('agent3') as the wire's sources ('agent/3')."""
    return f"agent/{name[5:]}" if name.startswith("agent") and name[5:].isdigit() else name


@dataclass
class Row:
    alive: bool | None = None  # None: no token seen
    tick: int | None = None
    behind: int | None = None  # the world's tick minus `tick`, when `tick` was reported
    heard: float | None = None  # when `tick` was reported (the tool's clock)
    refused: dict[str, int] = field(default_factory=dict)
    pid: int | None = None
    cpu: float | None = None  # percent of one core since the previous look
    rss_mib: float | None = None


def proc_times(pid: int) -> tuple[float, float] | None:
    """CPU seconds (user + system) and resident MiB of a local process, or None."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        with open(f"/proc/{pid}/statm") as f:
            rss_pages = int(f.read().split()[1])
    except (OSError, IndexError, ValueError):
        return None
    return (int(fields[11]) + int(fields[12])) / _TICKS, rss_pages * _PAGE / 2**20


class Table:
    """What the tool has learnt of each process; fed from Zenoh's thread, read by the main one."""

    def __init__(self, keys: wire.Keys, decoder: Decoder, pids: dict[str, int],
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.clock = clock
        self.keys, self.decoder = keys, decoder
        self.lock = threading.Lock()
        self.rows: dict[str, Row] = {name: Row(pid=pid) for name, pid in pids.items()}
        self.refused: dict[str, int] = {}  # what this tool could not decode, by reason
        self._cpu_seen: dict[str, tuple[float, float]] = {}

    def row(self, name: str) -> Row:
        return self.rows.setdefault(name, Row())

    def on_token(self, key: str, present: bool) -> None:
        with self.lock:
            self.row(writer(self.keys, key)).alive = present

    def on_message(self, key: str, raw: bytes) -> None:
        try:
            msg = self.decoder.decode(key, raw)
        except wire.WireError as err:
            with self.lock:
                self.refused[err.reason] = self.refused.get(err.reason, 0) + 1
            return
        with self.lock:
            if isinstance(msg, wire.Tick):
                row = self.row("world")
                row.tick, row.refused, row.heard = msg.t, msg.dropped, self.clock()
            elif isinstance(msg, wire.Stats):
                row = self.row(msg.source)
                row.tick, row.refused, row.heard = msg.t, msg.dropped, self.clock()
                world = self.rows.get("world")
                # A process may be at the tick the world has opened, one past its last Tick: not behind.
                row.behind = None if world is None or world.tick is None else max(0, world.tick - msg.t)

    def look(self, now: float) -> None:
        """CPU and memory of the local processes since the previous look."""
        with self.lock:
            for name, row in self.rows.items():
                got = proc_times(row.pid) if row.pid is not None else None
                if got is None:
                    row.cpu = row.rss_mib = None
                    continue
                cpu_s, row.rss_mib = got
                before = self._cpu_seen.get(name)
                self._cpu_seen[name] = (now, cpu_s)
                if before is not None and now > before[0]:
                    row.cpu = 100.0 * (cpu_s - before[1]) / (now - before[0])

    def records(self) -> list[dict[str, Any]]:
        """The table as JSON data, one object a process (`--format json`)."""
        now = self.clock()
        with self.lock:
            world = self.rows.get("world")
            now_t = world.tick if world else None
            return [{"process": name, "alive": r.alive, "tick": r.tick, "world_tick": now_t,
                     "behind": None if name == "world" else r.behind,
                     "ago_s": None if r.heard is None else round(now - r.heard, 3),
                     "cpu_pct": r.cpu, "rss_mib": r.rss_mib,
                     "refused": {k: v for k, v in sorted(r.refused.items()) if v}}
                    for name, r in sorted(self.rows.items(), key=lambda kv: _order(kv[0]))]  # fmt: skip

    def render(self) -> str:
        now = self.clock()
        with self.lock:
            world = self.rows.get("world")
            now_t = world.tick if world else None
            lines: list[tuple[str, ...]] = [HEADER]
            for name in sorted(self.rows, key=_order):
                r = self.rows[name]
                behind = "-" if r.behind is None or name == "world" else str(r.behind)
                lines.append((
                    name, {None: "?", True: "yes", False: "no"}[r.alive],
                    "-" if r.tick is None else str(r.tick), behind,
                    "-" if r.heard is None else f"{now - r.heard:.1f}",
                    "-" if r.cpu is None else f"{r.cpu:.1f}",
                    "-" if r.rss_mib is None else f"{r.rss_mib:.0f}",
                    " ".join(f"{k}={v}" for k, v in sorted(r.refused.items()) if v) or "-",
                ))  # fmt: skip
            refused = f"; this tool refused {self.refused}" if self.refused else ""
        alive = sum(1 for r in self.rows.values() if r.alive)
        head = f"swarm {self.keys.swarm!r}: {alive} processes alive, world at tick {now_t}{refused}"
        return f"{head}\n{columns(lines)}"


def _order(name: str) -> tuple[int, int, str]:
    first = ("router", "world", "hub", "monitor")
    if name in first:
        return (first.index(name), 0, name)
    if name.startswith("agent/") and name[6:].isdigit():
        return (len(first), int(name[6:]), name)
    return (len(first) + 1, 0, name)


def read_pids(run_dir: Path) -> dict[str, int]:
    path = run_dir / "processes.json"
    try:
        table = json.loads(path.read_text())
        return {canonical(str(p["name"])): int(p["pid"]) for p in table}
    except FileNotFoundError:
        raise ParamError(f"--run-dir {run_dir}: no processes.json: not a zswarm up run") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise ParamError(f"{path} is not a list of processes with name and pid: {exc}") from None


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", help="a `zswarm up` run directory: CPU and memory of its processes")
    parser.add_argument("--interval", type=float, default=1.0, help="seconds between refreshes (default 1)")
    parser.add_argument("--iterations", type=int, default=0, help="stop after N tables (default: never)")
    session.add_format(parser)
    session.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    if not args.interval > 0:
        raise ParamError(f"--interval={args.interval} is not allowed: a positive number of seconds")
    if args.iterations < 0:
        raise ParamError(f"--iterations={args.iterations} is not allowed: at least 0")
    keys = wire.Keys(args.swarm)
    pids = read_pids(Path(args.run_dir)) if args.run_dir else {}
    table = Table(keys, Decoder(keys, session.params(args)), pids)
    tty = sys.stdout.isatty()
    shown = 0
    with session.transport(args, "top") as t:
        t.subscribe(keys.tick, table.on_message)
        t.subscribe(keys.all_agent_stats, table.on_message)
        t.subscribe(keys.hub_stats, table.on_message)
        t.follow(keys.all_alive, table.on_token)
        agree = session.agreement(args, t, "top")
        table.look(time.monotonic())
        while not (args.iterations and shown >= args.iterations):
            time.sleep(args.interval)
            agree()
            table.look(time.monotonic())
            shown += 1
            if args.format == "json":
                for record in table.records():
                    session.emit({"table": shown, **record})
                continue
            text = table.render()
            print(("\x1b[H\x1b[J" + text) if tty else text + "\n", flush=True)
    return 0
