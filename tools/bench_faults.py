#!/usr/bin/env python
"""Benchmark of fault handling: how fast a live swarm notices and recovers, and what the log loses.

Runs one `zswarm up` (lockstep, paced, embedded router on a free loopback
port) under a fault plan that hits every kind of process: agents killed and
restarted, agents frozen, an agent stopped for good, the monitor, the world
and the router killed (SIGKILL) and started again a second later, and a partition of two
agents (network namespaces; left out with a note where they cannot be made).
It then reads the run's log with `zswarm report --json` and writes, per
fault, the time to detect and to recover with Xi before, during and after,
and for the whole log the ticks logged, missing and duplicated, to
results/bench/faults.md and .json (tools/benchlog.py).

    python tools/bench_faults.py                  # N = 20, J = 5, L = 20, 2000 ticks at 50 Hz
    python tools/bench_faults.py --agents 16 --no-partition

The default setting is one where the swarm finds and tracks its targets all
along (Xi over a 50-tick window between 0.05 and 0.25 at every fault's tick
in the simulator, 0.12 over the run), so that the Xi columns say what a
fault costs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import benchlog

PLAN = """seed = 11
[[fault]]
at_tick = 200
action = "kill"
target = "agents:1,2"
restart_after_s = 2.0
[[fault]]
at_tick = 450
action = "freeze"
target = "agents:3"
duration_s = 2.0
[[fault]]
at_tick = 700
action = "kill"
target = "monitor"
restart_after_s = 1.0
[[fault]]
at_tick = 900
action = "kill"
target = "world"
restart_after_s = 1.0
[[fault]]
at_tick = 1100
action = "kill"
target = "router"
restart_after_s = 1.0
[[fault]]
at_tick = 1300
action = "stop"
target = "agents:4"
"""

PARTITION = """[[fault]]
at_tick = 1500
action = "partition"
target = "agents:5,6"
duration_s = 3.0
"""


def namespaces_possible() -> bool:
    """Root and iproute2: what network faults need (docs/faults.md)."""
    return os.geteuid() == 0 and all(
        subprocess.run(["which", tool], capture_output=True).returncode == 0 for tool in ("ip", "tc")
    )


def simulated(params_path: Path, plan: Path, pace: float) -> tuple[float, float]:
    """Xi and Theta of `zswarm sim --faults PLAN` with the run's parameters, ticks of 1 / pace."""
    from zswarm.faults import plan as plans
    from zswarm.params import Params
    from zswarm.sim.runner import SimFaults, run_one

    params = Params.from_toml(params_path)
    sim = run_one(params, faults=SimFaults.of_plan(plans.load(plan), params, tick_s=1.0 / pace))
    return sim.xi, sim.theta


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, default=20)
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--pace", type=float, default=50.0, help="lockstep ticks per second at most")
    ap.add_argument("--arena", type=float, default=20.0, help="side L: small enough for N agents to track")
    ap.add_argument("--targets", type=int, default=5, help="J: enough for Xi in a window to say something")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-partition", action="store_true", help="leave out the network fault")
    ap.add_argument("--no-save", action="store_true", help="do not write results/bench/faults.md and .json")
    args = ap.parse_args()
    if args.agents < 8 or args.ticks < 1700:
        ap.error("the plan needs at least 8 agents and 1700 ticks")
    partition = not args.no_partition and namespaces_possible()
    with tempfile.TemporaryDirectory(prefix="zswarm-faults-") as tmp:
        run_dir, plan = Path(tmp) / "run", Path(tmp) / "plan.toml"
        plan.write_text(PLAN + (PARTITION if partition else ""))
        argv = [sys.executable, "-m", "zswarm.cli", "up", "--agents", str(args.agents), "--ticks",
                str(args.ticks), "--pace", str(args.pace), "--faults", str(plan), "--run-dir", str(run_dir),
                "--quiet", "--lease-ms", "1000", "--arena", str(args.arena), "--targets", str(args.targets),
                "--seed", str(args.seed), "--k", "5",
                "--swarm", f"benchfaults{os.getpid()}"]  # fmt: skip
        print(f"running zswarm up under the fault plan ({args.ticks} ticks)...", file=sys.stderr, flush=True)
        up = subprocess.run(argv, capture_output=True, text=True, timeout=30 + 4 * args.ticks / args.pace)
        if up.returncode != 0:
            raise SystemExit(f"zswarm up failed:\n{up.stdout}\n{up.stderr}")
        report = subprocess.run([sys.executable, "-m", "zswarm.cli", "report", str(run_dir), "--json",
                                 "--no-plot"], capture_output=True, text=True, check=True)  # fmt: skip
        result: dict[str, Any] = json.loads(report.stdout)
        logged = [r["t"] for r in map(json.loads, (run_dir / "monitor.jsonl").read_text().splitlines())
                  if "t" in r and "event" not in r]  # fmt: skip
        summary = json.loads((run_dir / "summary.json").read_text())
        sim = simulated(run_dir / "params.toml", plan, args.pace)
    counts = Counter(logged)
    missing = sorted(set(range(args.ticks)) - set(counts))
    duplicated = sorted(t for t, n in counts.items() if n > 1)
    rows: list[list[object]] = [
        ["fault", "subject", "tick", "detect", "recover", "Xi before", "during", "after"]
    ]

    def num(v: Any, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    for f in result["faults"]:
        rows.append([f["kind"], f["subject"], f["tick"],
                     f"{num(f['detect_ticks'], 'd')} ticks / {num(f['detect_s'], '.2f')} s",
                     f"{num(f['recover_ticks'], 'd')} ticks / {num(f['recover_s'], '.2f')} s",
                     *(num(f[k], ".3f") for k in ("xi_before", "xi_during", "xi_after"))])  # fmt: skip
    head: list[object] = ["ticks run", "ticks logged", "missing", "logged twice",
                          "gaps filled from the history", "Xi, Theta", "zswarm sim --faults"]  # fmt: skip
    whole: list[list[object]] = [head,
             [args.ticks, len(logged), len(missing), len(duplicated),
              sum(1 for g in result["gaps"] if g.get("filled")),
              f"{summary['xi']:.6f}, {summary['theta']:.6f}", f"{sim[0]:.6f}, {sim[1]:.6f}"
              + (" (equal)" if sim == (summary["xi"], summary["theta"]) else " (**differs**)")]]  # fmt: skip
    text = benchlog.markdown_table(rows) + "\n\n" + benchlog.markdown_table(whole)
    print(text)
    if not partition:
        print("(no partition: network namespaces need root and iproute2)")
    if not args.no_save:
        notes = (
            f"N = {args.agents}, k = 5, J = {args.targets}, L = {args.arena:g}, seed {args.seed}, lockstep"
            f" paced at {args.pace:g} Hz, lease 1000 ms, default flags otherwise; "
            "the killed monitor, world and router are started again 1 s later with the same command "
            "line. *detect*: from "
            "the fault to the first agent_leave or drop of alive agents; *recover*: to alive agents back "
            "and Xi in a sliding window back within the report's tolerance of its level before "
            "(docs/faults.md, Timeline and report)."
            + ("" if partition else " The partition was left out: network namespaces could not be made.")
        )
        data = {"report": result, "missing": missing, "duplicated": duplicated, "partition": partition,
                "xi_theta": [summary["xi"], summary["theta"]], "simulator": list(sim)}  # fmt: skip
        md, _ = benchlog.write_results("faults", text, data, title="Faults: detection, recovery, ticks lost",
                                       notes=notes)  # fmt: skip
        print(f"written: {md}")
    return 0 if not missing and not duplicated else 1


if __name__ == "__main__":
    sys.exit(main())
