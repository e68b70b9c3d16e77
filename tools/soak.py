#!/usr/bin/env python
"""A soak: a real-time swarm run for long under a chaos plan, watched for leaks and lost ticks.

Runs one `zswarm up --rate HZ` (its own router on a free loopback port, a
hub, N agents) for `--minutes` under a chaos plan that kills, freezes and
restarts agents at `--chaos` faults a minute (each back after 2 s), and
samples, every `--every` seconds, the resident memory (VmRSS) of every
process `up` lists in processes.json, and the machine's load. At the end it
reads the monitor's log and summary.json and reports:

* per kind of process (router, world, hub, monitor, agents): the resident
  memory at the start (the first sample after `--warmup` seconds, once
  start-up has allocated what it keeps and the world's tick history, which
  holds the last HISTORY_TICKS ticks for a resuming monitor, is full) and
  at the end (the last sample), and the growth, over the processes that
  ran the whole time (a restarted agent starts afresh; it is counted apart);
* late ticks, stretched ticks, and ticks lost (never logged) or logged more
  than once;
* the load: the machine's load average through the run and the other
  processes that used a core's tenth or more (the machine may be shared).

The run lasts `--warmup` and then `--minutes`: growth is measured over
the minutes. Goal: resident memory growth under 5 % for every kind, 0
ticks lost. Results in results/bench/soak.md and .json (tools/benchlog.py).

    python tools/soak.py                        # N = 50 at 10 Hz: 11 minutes' warm-up, then 30 measured
    python tools/soak.py --minutes 2 --agents 10 --no-save   # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import benchlog

from zswarm.net.history import HISTORY_TICKS

PLAN = """seed = 21
[chaos]
rate_per_min = {rate}
actions = ["kill", "freeze", "restart"]
targets = "agents"
restart_after_s = 2.0
duration_s = 2.0
start_s = {start}
"""
KINDS = ("router", "world", "hub", "monitor", "agent")


def kind_of(name: str) -> str:
    return "agent" if name.startswith("agent") else name


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        return None
    return None


def family(root: int) -> set[int]:
    """`root` and every process below it (from /proc), to tell the soak's own from the machine's others."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
                parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
    mine, grew = {root}, True
    while grew:
        more = {p for p, pp in parents.items() if pp in mine} - mine
        grew = bool(more)
        mine |= more
    return mine


def others(mine: set[int]) -> list[str]:
    """The other processes of the machine using 10 % of a core or more (ps's lifetime average)."""
    out = subprocess.run(["ps", "-eo", "pid=,pcpu=,args="], capture_output=True, text=True).stdout
    seen = []
    for line in out.splitlines():
        parts = line.split(None, 2)
        if len(parts) < 3 or not parts[0].isdigit() or int(parts[0]) in mine or parts[2].startswith("ps "):
            continue
        try:
            cpu = float(parts[1])
        except ValueError:
            continue
        if cpu >= 10.0:
            # Programs by their names: no paths of the machine in the results.
            words = [os.path.basename(w) if w.startswith("/") else w for w in parts[2].split()]
            what = (
                " ".join(words[:4])
                if "pytest" not in parts[2]
                else "pytest " + " ".join(w for w in words if w.startswith("tests/"))[:80]
            )
            seen.append(what)
    return seen


def sample(run_dir: Path) -> dict[str, tuple[int, float]]:
    """name -> (pid, resident MiB) of every process up lists now."""
    try:
        table = json.loads((run_dir / "processes.json").read_text())
    except (OSError, ValueError):
        return {}
    out = {}
    for p in table:
        mib = rss_mib(int(p["pid"]))
        if mib is not None:
            out[str(p["name"])] = (int(p["pid"]), mib)
    return out


def growth(first: dict[str, tuple[int, float]], last: dict[str, tuple[int, float]]) -> dict[str, Any]:
    """Per kind: start and end MiB (medians over processes with the same pid at both), growth %."""
    out: dict[str, Any] = {}
    for kind in KINDS:
        same = [(first[n][1], last[n][1]) for n in first
                if kind_of(n) == kind and n in last and last[n][0] == first[n][0]]  # fmt: skip
        restarted = sum(1 for n in last if kind_of(n) == kind and n in first and last[n][0] != first[n][0])
        if not same:
            out[kind] = {"processes": 0, "restarted": restarted}
            continue
        each = [100.0 * (b / a - 1.0) for a, b in same]
        out[kind] = {
            "processes": len(same), "restarted": restarted,
            "start_mib": statistics.median(a for a, _ in same),
            "end_mib": statistics.median(b for _, b in same),
            "growth_pct_median": statistics.median(each), "growth_pct_max": max(each),
        }  # fmt: skip
    return out


def ticks_of(log: Path) -> list[int]:
    out = []
    for line in log.read_text().splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if isinstance(rec, dict) and "t" in rec and "event" not in rec:
            out.append(int(rec["t"]))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, default=50)
    ap.add_argument("--rate", type=float, default=10.0, help="ticks per second (real time)")
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--chaos", type=float, default=4.0, help="faults a minute on the agents")
    ap.add_argument("--warmup", type=float, default=None,
                    help="seconds before the start sample (default: the world's tick history full, "
                         "HISTORY_TICKS at the rate, and a minute)")  # fmt: skip
    ap.add_argument("--every", type=float, default=30.0, help="seconds between samples")
    ap.add_argument("--no-save", action="store_true", help="do not write results/bench/soak.md and .json")
    args = ap.parse_args()
    if args.warmup is None:
        args.warmup = HISTORY_TICKS / args.rate + 60.0
    if args.minutes <= 0 or args.warmup < 0 or args.rate <= 0:
        ap.error("--minutes and --rate must be positive, --warmup at least 0")
    ticks = round((args.warmup + args.minutes * 60) * args.rate)
    chaos_from = min(60.0, args.warmup / 2)
    with tempfile.TemporaryDirectory(prefix="zswarm-soak-") as tmp:
        run_dir, plan = Path(tmp) / "run", Path(tmp) / "plan.toml"
        plan.write_text(PLAN.format(rate=args.chaos, start=chaos_from))
        argv = [sys.executable, "-m", "zswarm.cli", "up", "--agents", str(args.agents), "--ticks", str(ticks),
                "--rate", str(args.rate), "--faults", str(plan), "--run-dir", str(run_dir), "--quiet",
                "--no-report", "--swarm", f"soak{os.getpid()}"]  # fmt: skip
        print(f"soak: {ticks} ticks at {args.rate:g} Hz ({args.warmup:g} s, then {args.minutes:g} min), "
              f"N = {args.agents}, "
              f"chaos {args.chaos:g}/min", file=sys.stderr, flush=True)  # fmt: skip
        out = (Path(tmp) / "up.out").open("w")
        up = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        began = time.monotonic()
        samples: list[tuple[float, dict[str, tuple[int, float]]]] = []
        loads: list[float] = []
        busy: Counter[str] = Counter()
        first: dict[str, tuple[int, float]] | None = None
        try:
            while up.poll() is None:
                time.sleep(args.every)
                now = time.monotonic() - began
                got = sample(run_dir)
                if got:
                    samples.append((now, got))
                    if first is None and now >= args.warmup:
                        first = got
                loads.append(os.getloadavg()[0])
                busy.update(set(others(family(up.pid) | {os.getpid()})))
                print(f"soak: {now:6.0f} s, load {loads[-1]:.1f}, {len(got)} processes", file=sys.stderr,
                      flush=True)  # fmt: skip
        finally:
            if up.poll() is None:
                os.killpg(up.pid, signal.SIGTERM)  # up stops what it started, by pid
                up.wait(30)
            out.close()
        elapsed = time.monotonic() - began
        text_out = (Path(tmp) / "up.out").read_text()
        if up.returncode != 0:
            raise SystemExit(f"zswarm up failed ({up.returncode}):\n{text_out[-3000:]}")
        summary = json.loads((run_dir / "summary.json").read_text())
        logged = ticks_of(run_dir / "monitor.jsonl")
        lines = (run_dir / "monitor.jsonl").read_text().splitlines()
        events = [json.loads(x) for x in lines if '"event"' in x and x.endswith("}")]
    # the last sample before the end (processes still up): the one before the final tick's shutdown
    last = next((got for _, got in reversed(samples) if len(got) >= len(samples[0][1]) // 2), {})
    mem = growth(first or {}, last)
    counts = Counter(logged)
    missing = sorted(set(range(ticks)) - set(counts))
    twice = sorted(t for t, n in counts.items() if n > 1)
    faults = Counter(e["event"] for e in events if str(e.get("event", "")).startswith("fault_"))
    rows: list[list[object]] = [["process", "processes", "restarted", "RSS start MiB", "RSS end MiB",
                                 "growth (median)", "growth (max)"]]  # fmt: skip
    for kind in KINDS:
        m = mem[kind]
        if not m["processes"]:
            rows.append([kind, 0, m["restarted"], "-", "-", "-", "-"])
            continue
        rows.append([kind, m["processes"], m["restarted"], f"{m['start_mib']:.1f}", f"{m['end_mib']:.1f}",
                     f"{m['growth_pct_median']:+.2f} %", f"{m['growth_pct_max']:+.2f} %"])  # fmt: skip
    whole = [["ticks run", "logged", "lost", "logged twice", "late ticks", "stretched", "faults", "minutes"],
             [ticks, len(logged), len(missing), len(twice),
              f"{summary['late_ticks']} ({summary['late_pct']:.2f} %)", summary.get("stretched_ticks", "-"),
              sum(faults.values()), f"{elapsed / 60:.1f}"]]  # fmt: skip
    worst = max((m.get("growth_pct_median", 0.0) for m in mem.values()), default=0.0)
    met = worst < 5.0 and not missing
    load = ""
    if loads:
        low, mid, high = min(loads), statistics.median(loads), max(loads)
        load = f"load average (1 min) through the run: min {low:.1f}, median {mid:.1f}, max {high:.1f}"
        load += f" on {os.cpu_count()} cores"
    shared = ", ".join(f"{what} ({n} of {len(loads)} looks)" for what, n in busy.most_common(8))
    verdict = "met" if met else "NOT met"
    text = (benchlog.markdown_table(rows) + "\n\n" + benchlog.markdown_table(whole)
            + f"\n\nGoal (RSS growth under 5 % for every kind, 0 ticks lost): {verdict}.")  # fmt: skip
    print(text)
    print(load)
    print(f"also running: {shared or 'nothing else above a tenth of a core'}")
    if not args.no_save:
        notes = (
            f"N = {args.agents}, real time at {args.rate:g} Hz, {args.warmup:g} s and then "
            f"{args.minutes:g} minutes, a hub, lease "
            f"1000 ms; a chaos plan of {args.chaos:g} faults a minute on the agents (kill, freeze, restart; "
            f"each back after 2 s), from {chaos_from:g} s on: {dict(faults)}. Resident memory (VmRSS) "
            f"sampled every {args.every:g} s; *start* is the first sample after {args.warmup:g} s (the "
            f"world's history of {HISTORY_TICKS} ticks full), *end* "
            "the last before the end; growth is over the processes that ran from start to end (medians "
            "over the agents; the router, world, hub and monitor are one each), restarted ones counted "
            "apart. "
            f"{load}. Other processes using a tenth of a core or more while it ran (the machine is shared): "
            f"{shared or 'none'}."
        )
        data = {"memory": mem, "missing": missing, "twice": twice, "summary": summary, "faults": dict(faults),
                "loads": loads, "others": dict(busy), "samples": [[t, s] for t, s in samples],
                "met": met, "minutes": elapsed / 60}  # fmt: skip
        md, _ = benchlog.write_results("soak", text, data, title="Soak: memory and ticks over a long run",
                                       notes=notes)  # fmt: skip
        print(f"written: {md}")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
