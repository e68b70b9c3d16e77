#!/usr/bin/env python
"""Chaos parity: random fault plans over real processes, each run held to the simulator's.

Each plan is drawn from its own seeded stream (`random_plan`): one to four
faults, and now and then a [chaos] table, over every kind of process and
action (kill, stop, freeze, restart and partition; agents, a fraction of
them, the hub, the world, the monitor and the router), at any tick, often
overlapping on one subject. `run_plan` runs it under `zswarm up` (lockstep,
paced, embedded router on a free loopback port, default flags otherwise)
and requires:

* every tick logged exactly once (no tick lost or duplicated);
* the run equal to `zswarm sim --faults PLAN` bit for bit (the roster and
  every agent's position at every tick, the covered and engaged sums, Xi
  and Theta), or else an Event that says from which tick it may differ
  (`exact` false, `may_differ_from`, `why`) at or before the first tick
  that differs, every tick before it equal: a departure said, not a silent
  one;
* no process of the run left behind, and no network namespace.

    python tools/chaos.py --plans 200            # results/bench/chaos.md and .json
    python tools/chaos.py --plans 5 --first 40   # plans 40..44 (a pure function of --seed and the index)
    python tools/chaos.py --table                # each service killed, stopped, restarted mid-run

The table mode runs `zswarm up --agents 16 --k 5
--ticks 1500 --pace 60` (seed 0) and faults one process of each kind in the
middle of the run from outside (SIGKILL, SIGSTOP for 3 s, `zswarm fault
restart`), supervision restarting it, and compares Xi and Theta with the
simulator's.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import benchlog
import numpy as np

SERVICES = ("hub", "world", "monitor", "router")
PROCESS_ACTIONS = ("kill", "stop", "freeze", "restart")

# The run every plan is played on: small enough for a minute's run, a swarm
# that finds and tracks its target within it (engaged agents at most ticks).
RUN: dict[str, Any] = {"n_agents": 8, "k": 4, "arena": 12.0, "seed": 5}
TICKS = 300
LEFT_WAIT_S = 5.0  # seconds after up's end for its children to be gone
PACE = 50.0


# ------------------------------------------------------------ the plans


def random_plan(seed: int, index: int, ticks: int, n_agents: int, pace: float, network: bool) -> str:
    """Plan `index` of stream `seed` as TOML: a pure function of its arguments."""
    r = random.Random(f"zswarm-chaos:{seed}:{index}")
    lines = [f"seed = {r.randrange(2**31)}", ""]
    last: tuple[str, int] | None = None
    for _ in range(r.randint(1, 4)):
        if last is not None and r.random() < 0.35:  # overlap the previous fault's subject
            target, at = last[0], max(1, min(ticks - 20, last[1] + r.randint(-15, 25)))
        else:
            target, at = _target(r, n_agents), r.randint(5, ticks - 30)
        actions = (
            [*PROCESS_ACTIONS, "partition"]
            if network and target.startswith(("agents", "fraction"))
            else PROCESS_ACTIONS
        )
        action = r.choice(actions)
        lines += ["[[fault]]"]
        lines += [f"at_s = {at / pace:.4f}" if r.random() < 0.2 else f"at_tick = {at}"]
        lines += [f'action = "{action}"', f'target = "{target}"']
        service = target in SERVICES
        if action in ("kill", "stop") and (service or r.random() < 0.6):
            # A service always comes back: the world and the router carry the
            # run, and the log is the monitor's.
            lines += [f"restart_after_s = {r.uniform(0.1, 2.5):.2f}"]
        elif action == "freeze":
            lines += [f"duration_s = {r.uniform(0.1, 3.0):.2f}"]
        elif action == "partition":
            lines += [f"duration_s = {r.uniform(0.3, 3.0):.2f}"]
        lines += [""]
        last = (target, at)
    if r.random() < 0.15:
        chosen = r.sample(PROCESS_ACTIONS, r.randint(1, 3))
        targets = ["agents", *r.sample(SERVICES, r.randint(0, 2))]
        lines += [
            "[chaos]",
            f"rate_per_min = {r.uniform(6.0, 20.0):.1f}",
            "actions = [" + ", ".join(f'"{a}"' for a in chosen) + "]",
            "targets = [" + ", ".join(f'"{t}"' for t in targets) + "]",
            f"restart_after_s = {r.uniform(0.3, 2.0):.2f}",
            f"duration_s = {r.uniform(0.2, 2.0):.2f}",
            f"until_s = {(ticks - 20) / pace:.2f}",
            "",
        ]
    return "\n".join(lines)


def _target(r: random.Random, n_agents: int) -> str:
    roll = r.random()
    if roll < 0.4:
        return "agents:" + ",".join(map(str, sorted(r.sample(range(n_agents), r.randint(1, 2)))))
    if roll < 0.5:
        return f"fraction:{r.choice((0.2, 0.25, 0.5))}"
    return r.choice(SERVICES)


def summary_of(plan: str) -> str:
    """A plan in one short line: action target@tick, ..."""
    data = tomllib.loads(plan)
    parts = []
    for f in data.get("fault", []):
        when = f"@{f['at_tick']}" if "at_tick" in f else f"@{f['at_s']:g}s"
        extra = f.get("restart_after_s", f.get("duration_s"))
        parts.append(f"{f['action']} {f['target']}{when}" + (f"({extra:g}s)" if extra is not None else ""))
    if "chaos" in data:
        parts.append(f"chaos {data['chaos']['rate_per_min']}/min")
    return "; ".join(parts)


# --------------------------------------------------------- one plan's run


@dataclass
class Outcome:
    """What one plan's run gave, against the simulator's."""

    index: int
    plan: str
    verdict: str = "failed"  # exact | departed (said) | silent | failed
    ticks: int = 0
    logged: int = 0
    lost: int = 0
    duplicated: int = 0
    first_diff: int | None = None
    departures: list[dict[str, Any]] = field(default_factory=list)
    leftovers: list[str] = field(default_factory=list)
    xi: float | None = None
    theta: float | None = None
    sim_xi: float | None = None
    sim_theta: float | None = None
    seconds: float = 0.0
    error: str = ""

    @property
    def ok(self) -> bool:
        return (
            self.verdict in ("exact", "departed")
            and not self.lost
            and not self.duplicated
            and not self.leftovers
        )


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def namespaces_possible() -> bool:
    """Root and iproute2: what partitions need (docs/faults.md, Network faults)."""
    return os.geteuid() == 0 and all(
        subprocess.run(["which", tool], capture_output=True).returncode == 0 for tool in ("ip", "tc")
    )


def _netns() -> set[str]:
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True)
    return {line.split()[0] for line in out.stdout.splitlines() if line.startswith("zs-")}


def left_behind(marker: str) -> list[str]:
    """Processes whose command line holds `marker` (the run's directory), but this one."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if marker in cmd:
            found.append(f"{entry.name}: {cmd[:120]}")
    return found


def up_argv(run: dict[str, Any], ticks: int, pace: float, plan: Path, run_dir: Path, swarm: str) -> list[str]:
    flags = [f"--{k.replace('_', '-')}" if k != "n_agents" else "--agents" for k in run]
    argv = [sys.executable, "-m", "zswarm.cli", "up", "--ticks", str(ticks), "--pace", str(pace)]
    for flag, value in zip(flags, run.values(), strict=True):
        argv += [flag, str(value)]
    return [
        *argv,
        "--faults",
        str(plan),
        "--positions",
        "--quiet",
        "--no-report",
        "--run-dir",
        str(run_dir),
        "--swarm",
        swarm,
        "--listen",
        f"tcp/127.0.0.1:{_free_port()}",
    ]


def run_plan(
    index: int,
    plan: str,
    work: Path,
    *,
    run: dict[str, Any] = RUN,
    ticks: int = TICKS,
    pace: float = PACE,
    timeout: float = 300.0,
    compare_to: str | None = None,
) -> Outcome:
    """Run one plan under `zswarm up` in `work` and hold it to the simulator's
    run of the same plan (or of `compare_to`: the harness's own test)."""
    from zswarm.core.state import initial_world
    from zswarm.faults import plan as plans
    from zswarm.params import Params
    from zswarm.sim import engine
    from zswarm.sim.runner import SimFaults, run_one

    out = Outcome(index, plan, ticks=ticks)
    work.mkdir(parents=True, exist_ok=True)
    plan_path, run_dir = work / "plan.toml", work / "run"
    plan_path.write_text(plan)
    before = _netns() if namespaces_possible() else set()
    start = time.monotonic()
    argv = up_argv(run, ticks, pace, plan_path, run_dir, f"chaos{os.getpid()}x{index}")
    try:
        up = subprocess.run(argv, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        out.error = f"zswarm up did not end within {timeout:g} s"
        up = None
    out.seconds = time.monotonic() - start
    # The children end with up (their parent-death signal): within
    # milliseconds, or a few seconds on a loaded machine; left is what remains.
    ends = time.monotonic() + LEFT_WAIT_S
    while left_behind(str(run_dir)) and time.monotonic() < ends:
        time.sleep(0.1)
    out.leftovers = left_behind(str(run_dir)) + sorted(_netns() - before)
    if up is None:
        return out
    if up.returncode != 0:
        said = (up.stdout + up.stderr).strip()[-600:].replace(str(run_dir), "RUN_DIR")  # no machine paths
        out.error = f"zswarm up exited with {up.returncode}: " + said
        return out
    records = [
        json.loads(line)
        for line in (run_dir / "monitor.jsonl").read_text().splitlines()
        if line.endswith("}")
    ]
    tick_records = [r for r in records if "t" in r and "event" not in r]
    counts = Counter(r["t"] for r in tick_records)
    out.logged = len(counts)
    out.lost = len(set(range(ticks)) - set(counts))
    out.duplicated = sum(1 for n in counts.values() if n > 1)
    out.departures = [
        {"kind": r["event"], "source": r["source"], "t": r.get("t"), **r["detail"]}
        for r in records
        if "event" in r and isinstance(r.get("detail"), dict) and r["detail"].get("exact") is False
    ]
    summary = json.loads((run_dir / "summary.json").read_text())
    out.xi, out.theta = summary["xi"], summary["theta"]

    params = Params.from_toml(run_dir / "params.toml")
    sim_plan = plans.load(plan_path) if compare_to is None else plans.from_dict(tomllib.loads(compare_to))
    faults = SimFaults.of_plan(sim_plan, params, tick_s=1.0 / pace)
    members = faults.members
    ref = engine.run_members(initial_world(params), params, params.steps, members, record=True)
    sim = run_one(params, faults=faults)
    out.sim_xi, out.sim_theta = sim.xi, sim.theta
    assert ref.trace is not None
    first: int | None = None
    for r in sorted(tick_records, key=lambda r: r["t"]):
        t = r["t"]
        ids = np.flatnonzero(members.alive(t)).tolist()
        x = np.array(r["x"], dtype=np.float64).reshape(-1, 2)
        if r["ids"] != ids or x.tobytes() != ref.trace.x[t][ids].tobytes():
            first = t
            break
    same_sums = (summary["covered"], summary["engaged"]) == (sim.covered, sim.engaged)
    if first is None and not same_sums:
        first = ticks  # equal ticks but other sums: a difference nothing above caught
    out.first_diff = first
    if first is None and (summary["xi"], summary["theta"]) == (sim.xi, sim.theta) and not out.lost:
        out.verdict = "exact"
    elif first is None and out.lost:
        out.verdict = "exact"  # every tick logged equals the simulator's; the lost ones are counted
    else:
        said = [d for d in out.departures if isinstance(d.get("may_differ_from"), int)]
        froms = [d["may_differ_from"] for d in said]
        out.verdict = "departed" if froms and first is not None and min(froms) <= first else "silent"
    return out


# ------------------------------------------------------------- the table


def table_rows(work: Path) -> tuple[list[list[object]], list[dict[str, Any]]]:
    """The table: each service faulted mid-run from outside, supervision restarting it."""
    from zswarm.params import Params
    from zswarm.sim.runner import run_one

    ticks, pace = 1500, 60.0
    sim = run_one(Params.from_dict({"n_agents": 16, "k": 5, "steps": ticks, "seed": 0}))
    rows: list[list[object]] = [
        [
            "process",
            "fault",
            "ticks logged (once each)",
            "Xi",
            "Theta",
            "simulator's",
            "events that say the run departed",
        ]
    ]
    data = []
    for name in SERVICES:
        for how in ("kill", "stop 3 s", "restart"):
            run_dir = work / f"{name}-{how.split()[0]}"
            argv = [
                sys.executable,
                "-m",
                "zswarm.cli",
                "up",
                "--agents",
                "16",
                "--k",
                "5",
                "--ticks",
                str(ticks),
                "--pace",
                str(pace),
                "--seed",
                "0",
                "--run-dir",
                str(run_dir),
                "--quiet",
                "--no-report",
                "--swarm",
                f"table{os.getpid()}",
                "--listen",
                f"tcp/127.0.0.1:{_free_port()}",
            ]
            up = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
            _fault_midway(up, run_dir, name, how, ticks // 2)
            text, _ = up.communicate(timeout=600)
            records = [
                json.loads(x) for x in (run_dir / "monitor.jsonl").read_text().splitlines() if x.endswith("}")
            ]
            ts = [r["t"] for r in records if "t" in r and "event" not in r]
            said = [
                f"{r['event']} ({r['detail'].get('why', '')})"
                for r in records
                if "event" in r and isinstance(r.get("detail"), dict) and r["detail"].get("exact") is False
            ]
            summary = json.loads((run_dir / "summary.json").read_text()) if up.returncode == 0 else {}
            xi, theta = summary.get("xi"), summary.get("theta")
            same = "equal" if (xi, theta) == (sim.xi, sim.theta) else "**differs**"
            once = f"{len(set(ts))} of {ticks}" + (
                "" if len(ts) == len(set(ts)) else f", {len(ts) - len(set(ts))} twice"
            )
            rows.append([name, how, once, _f(xi), _f(theta), same, "; ".join(said) or "-"])
            data.append(
                {
                    "process": name,
                    "fault": how,
                    "rc": up.returncode,
                    "logged": len(ts),
                    "unique": len(set(ts)),
                    "xi": xi,
                    "theta": theta,
                    "sim_xi": sim.xi,
                    "sim_theta": sim.theta,
                    "departed": said,
                    "leftovers": left_behind(str(run_dir)),
                    "out": text.decode(errors="replace")[-2000:],
                }
            )
            print(" | ".join(map(str, rows[-1])), flush=True)
    return rows, data


def _f(v: float | None) -> str:
    return "-" if v is None else f"{v:.6f}"


def _fault_midway(up: subprocess.Popen[bytes], run_dir: Path, name: str, how: str, at: int) -> None:
    log = run_dir / "monitor.jsonl"
    while up.poll() is None:
        if _last_tick(log) >= at:
            pid = next(
                p["pid"] for p in json.loads((run_dir / "processes.json").read_text()) if p["name"] == name
            )
            if how == "kill":
                os.kill(pid, signal.SIGKILL)
            elif how.startswith("stop"):
                os.kill(pid, signal.SIGSTOP)
                time.sleep(3.0)
                os.kill(pid, signal.SIGCONT)
            else:
                subprocess.run(
                    [sys.executable, "-m", "zswarm.cli", "fault", str(run_dir), "restart", name],
                    capture_output=True,
                    timeout=60,
                )
            return
        time.sleep(0.05)


def _last_tick(log: Path) -> int:
    try:
        lines = log.read_text().splitlines()
    except OSError:
        return -1
    for line in reversed(lines):
        if line.startswith('{"t":'):
            try:
                return int(json.loads(line)["t"])
            except ValueError:
                continue
    return -1


# ------------------------------------------------------------------ main


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plans", type=int, default=10, help="how many plans (default 10)")
    ap.add_argument("--first", type=int, default=0, help="the first plan's index (default 0)")
    ap.add_argument("--seed", type=int, default=0, help="the stream the plans are drawn from (default 0)")
    ap.add_argument("--ticks", type=int, default=TICKS)
    ap.add_argument("--pace", type=float, default=PACE)
    ap.add_argument("--table", action="store_true", help="a table of each service faulted mid-run")
    ap.add_argument("--keep", metavar="DIR", help="keep every run's directory here")
    ap.add_argument("--no-save", action="store_true", help="do not write results/bench/chaos.md and .json")
    args = ap.parse_args()
    if args.plans < 1 or args.ticks < 60 or args.pace <= 0:
        ap.error("--plans >= 1, --ticks >= 60 and --pace > 0")
    with tempfile.TemporaryDirectory(prefix="zswarm-chaos-") as tmp:
        work = Path(args.keep) if args.keep else Path(tmp)
        if args.table:
            rows, data = table_rows(work)
            text = benchlog.markdown_table(rows)
            print(text)
            if not args.no_save:
                data = without_dir(data, work)
                notes = (
                    "`zswarm up --agents 16 --k 5 --ticks 1500 --pace 60` (seed 0, default flags); at tick"
                    " 750 one process SIGKILLed, SIGSTOPped for 3 s, or restarted with `zswarm fault RUN"
                    " restart`; up's supervision starts a killed one again. *simulator's*: Xi and Theta"
                    " against `zswarm sim` of the same parameters."
                )
                md, _ = benchlog.write_results(
                    "chaos-table",
                    text,
                    {"rows": data},
                    argv=without_dir(sys.argv, work),
                    title="Faults of each service mid-run against the simulator",
                    notes=notes,
                )
                print(f"written: {md}")
            return 0 if all(d["rc"] == 0 and d["xi"] == d["sim_xi"] for d in data) else 1
        network = namespaces_possible()
        outcomes: list[Outcome] = []
        for index in range(args.first, args.first + args.plans):
            plan = random_plan(args.seed, index, args.ticks, RUN["n_agents"], args.pace, network)
            o = run_plan(index, plan, work / f"plan{index}", ticks=args.ticks, pace=args.pace)
            outcomes.append(o)
            said = ",".join(sorted({d["kind"] for d in o.departures})) or "-"
            print(
                f"plan {index}: {o.verdict}, first diff {o.first_diff}, said {said}, lost {o.lost}, "
                f"twice {o.duplicated}, left {len(o.leftovers)}, {o.seconds:.0f} s: {summary_of(plan)}"
                + (f"\n  {o.error}" if o.error else ""),
                flush=True,
            )
    rows, text = report(outcomes)
    print(text)
    if not args.no_save:
        notes = (
            f"Each plan run under `zswarm up` (N = {RUN['n_agents']}, k = {RUN['k']}, L = {RUN['arena']:g},"
            f" seed {RUN['seed']}, {args.ticks} ticks, lockstep paced at {args.pace:g} Hz, default flags"
            " otherwise) "
            "and held to `zswarm sim --faults PLAN` with tick_s = 1 / pace: *exact* is the simulator's run "
            "bit for bit (roster and positions at every tick, sums, Xi, Theta); *departed* differs from "
            "the tick an Event said (`may_differ_from`) on; *silent* differs with no such Event (the goal: "
            "none). Partitions "
            + ("included (network namespaces)." if network else "left out: no namespaces here.")
        )
        record = {"outcomes": [asdict(o) for o in outcomes], "seed": args.seed, "network": network}
        md, _ = benchlog.write_results(
            "chaos",
            without_dir(text, work),
            without_dir(record, work),
            argv=without_dir(sys.argv, work),
            title="Chaos parity: random fault plans against the simulator",
            notes=notes,
        )
        print(f"written: {md}")
    return 0 if all(o.ok for o in outcomes) else 1


def without_dir(value: Any, work: Path) -> Any:
    """`value` with the runs' directory written DIR (its strings, in lists
    and dicts): no paths of this machine in the committed results."""
    if isinstance(value, str):
        return value.replace(str(work), "DIR")
    if isinstance(value, list):
        return [without_dir(v, work) for v in value]
    if isinstance(value, dict):
        return {k: without_dir(v, work) for k, v in value.items()}
    return value


def report(outcomes: list[Outcome]) -> tuple[list[list[object]], str]:
    """The totals and one row per plan that was not exact."""
    verdicts = Counter(o.verdict for o in outcomes)
    kinds = Counter(d["kind"] for o in outcomes for d in o.departures)
    totals: list[list[object]] = [
        [
            "plans",
            "exact",
            "departed (said)",
            "silent divergences",
            "failed runs",
            "ticks lost",
            "ticks twice",
            "processes left",
            "Events that said a departure",
        ],
        [
            len(outcomes),
            verdicts["exact"],
            verdicts["departed"],
            verdicts["silent"],
            verdicts["failed"],
            sum(o.lost for o in outcomes),
            sum(o.duplicated for o in outcomes),
            sum(len(o.leftovers) for o in outcomes),
            ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())) or "-",
        ],
    ]
    rows: list[list[object]] = [
        [
            "plan",
            "faults",
            "verdict",
            "first tick differing",
            "said (kind: may differ from)",
            "lost",
            "twice",
            "left",
            "Xi (sim)",
        ]
    ]
    for o in outcomes:
        if o.verdict == "exact" and o.ok:
            continue
        said = "; ".join(f"{d['kind']}: {d.get('may_differ_from')}" for d in o.departures) or "-"
        xi = "-" if o.xi is None else f"{o.xi:.4f} ({o.sim_xi:.4f})"
        rows.append(
            [
                o.index,
                summary_of(o.plan),
                o.verdict + (f": {o.error[:80]}" if o.error else ""),
                "-" if o.first_diff is None else o.first_diff,
                said,
                o.lost,
                o.duplicated,
                len(o.leftovers),
                xi,
            ]
        )
    text = benchlog.markdown_table(totals)
    if len(rows) > 1:
        text += "\n\nPlans that were not exact:\n\n" + benchlog.markdown_table(rows)
    return rows, text


if __name__ == "__main__":
    sys.exit(main())
