"""`zswarm monitor`: log every tick of a distributed run and show a status line.

This module owns the run's log: an append-only JSON Lines file, one line per
record, flushed as it is written, so a crashed or killed run leaves every
tick logged up to its end. Records:

* ``{"event": "start", "swarm", "params", "time"}`` when the monitor starts;
* one tick record per world Tick: ``t``, ``coverage`` (cov(m, t) per
  target), running ``xi`` and ``theta``, ``alive`` (agents in the tick's
  roster), ``engaged``, ``duration_ms``, ``late`` (ids whose command was
  missing when the tick closed), ``mode``, ``dropped`` (refused messages:
  {"world": {...}, "agents": {...}, "hub": {...}, "monitor": {...}} by
  reason, only when any; `wire.Drops` says what ``partial`` counts), and
  with ``--positions`` the ``ids`` and poses ``x``;
* ``{"event": "end", "ticks", "xi", "theta", "late_ticks", "late_pct"}``
  after the world's final tick; the monitor then exits.

It only listens: it writes nothing but its liveliness token.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, TextIO

from zswarm.net import node, wire
from zswarm.params import Params, add_param_arguments, params_from_args


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--log", default="monitor.jsonl", help="JSON Lines file to append to")
    parser.add_argument("--positions", action="store_true", help="also log every agent's pose each tick")
    parser.add_argument("--quiet", action="store_true", help="no status line")
    parser.add_argument("--keep-going", action="store_true", help="do not exit after the world's final tick")
    node.add_sched_argument(parser, "batch")
    node.add_zenoh_arguments(parser)
    add_param_arguments(parser)


class Monitor:
    def __init__(self, params: Params, keys: wire.Keys, out: TextIO, positions: bool) -> None:
        self.params = params
        self.keys = keys
        self.out = out
        self.positions = positions
        self.drops = wire.Drops()
        self.agent_drops: dict[str, dict[str, int]] = {}
        self.hub_drops: dict[str, int] = {}
        self.world_drops: dict[str, int] = {}
        self.late_ticks = 0
        self.ticks = 0
        self.last: dict[str, Any] = {}

    def write(self, record: dict[str, Any]) -> None:
        self.out.write(json.dumps(record, separators=(",", ":")) + "\n")
        self.out.flush()

    def dropped(self) -> dict[str, dict[str, int]]:
        agents: Counter[str] = Counter()
        for counts in self.agent_drops.values():
            agents.update(counts)
        out = {"world": self.world_drops, "agents": dict(agents), "hub": self.hub_drops,
               "monitor": self.drops.as_dict()}  # fmt: skip
        return {k: v for k, v in out.items() if v}

    def on_tick(self, raw: bytes) -> bool:
        """Log one tick; True when it was the final one."""
        p = self.params
        tick = wire.decode_tick(raw, p.arena, p.n_agents, p.n_targets)
        self.world_drops = tick.dropped
        self.ticks += 1
        if tick.late:
            self.late_ticks += 1
        steps = max(tick.steps, 1)
        record: dict[str, Any] = {
            "t": tick.t,
            "coverage": [int(c) for c in tick.covered],
            "xi": tick.covered_sum / (steps * p.n_targets),
            "theta": tick.engaged_sum / (steps * p.n_agents),
            "alive": len(tick.ids),
            "engaged": tick.engaged,
            "duration_ms": round(tick.duration * 1e3, 3),
            "late": list(tick.late),
            "mode": "lockstep" if tick.lockstep else "real-time",
        }
        dropped = self.dropped()
        if dropped:
            record["dropped"] = dropped
        if self.positions:
            record["ids"] = list(tick.ids)
            record["x"] = [[tick.x[2 * q], tick.x[2 * q + 1]] for q in range(len(tick.ids))]
        self.write(record)
        self.last = record
        if tick.final:
            self.write(
                {
                    "event": "end",
                    "ticks": tick.steps,
                    "xi": record["xi"],
                    "theta": record["theta"],
                    "late_ticks": self.late_ticks,
                    "late_pct": 100.0 * self.late_ticks / max(self.ticks, 1),
                    "dropped": dropped,
                }
            )
        return tick.final

    def on_stats(self, key: str, raw: bytes) -> None:
        stats = wire.decode_stats(raw, self.keys.stats_source(key))
        if stats.source == "hub":
            self.hub_drops = stats.dropped
        else:
            self.agent_drops[stats.source] = stats.dropped

    def status(self) -> str:
        r = self.last
        if not r:
            return "waiting for the world..."
        refused = sum(sum(c.values()) for c in self.dropped().values())
        return (
            f"t={r['t']:>7}  alive={r['alive']:>4}  xi={r['xi']:.4f}  theta={r['theta']:.4f}  "
            f"tick={r['duration_ms']:7.2f} ms  late ticks={self.late_ticks}  refused={refused}"
        )


def run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    node.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)
    watch = node.ParentWatch(args.exit_with_parent)
    path = Path(args.log)
    path.parent.mkdir(parents=True, exist_ok=True)
    tty = sys.stdout.isatty()
    session = node.open_session(args, "monitor")
    try:
        with path.open("a", encoding="utf-8") as out:
            mon = Monitor(params, keys, out, args.positions)
            inbox = node.Inbox()
            held: list[object] = [  # undeclared when garbage-collected: keep them
                session.declare_subscriber(keys.tick, inbox.data("tick")),
                session.declare_subscriber(keys.all_agent_stats, inbox.data("stats")),
                session.declare_subscriber(keys.hub_stats, inbox.data("stats")),
                session.liveliness().declare_token(keys.monitor_alive),
            ]
            mon.write(
                {"event": "start", "swarm": args.swarm, "params": params.to_dict(), "time": time.time()}
            )
            next_status = 0.0
            final = False
            while not final or args.keep_going:
                watch.check()
                item = inbox.get(0.25)
                while item is not None:
                    tag, key, raw = item
                    try:
                        if raw is not None and tag == "tick":
                            final = mon.on_tick(raw) or final
                        elif raw is not None:
                            mon.on_stats(key, raw)
                    except wire.WireError as err:
                        mon.drops.add(err)
                    item = None if (final and not args.keep_going) else inbox.get_nowait()
                now = time.monotonic()
                if not args.quiet and (now >= next_status or final):
                    next_status = now + (0.2 if tty else 2.0)
                    line = mon.status()
                    if tty:
                        print("\r" + line, end="\x1b[K", flush=True)
                    else:
                        print(line, flush=True)
            if tty and not args.quiet:
                print()
            del held
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        session.close()
