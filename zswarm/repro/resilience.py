"""`zswarm resilience`: Xi and Theta against the fraction of agents killed at
once and against a chaos rate, in the simulator with many seeds, and a few
points over the runtime's own code that must agree exactly (docs/faults.md,
"Faults in the simulator and the resilience experiment").

Every condition is a fault plan, built here and read by the same
`plan.agent_outages` as `zswarm up --faults` and `zswarm sim --faults`. Runs
are saved one line each in runs.jsonl as they end, so a run started again
skips what is done; they execute on local processes or a Dask cluster
(`zswarm.sim.executors`). The runtime points run the in-memory swarm
(`zswarm.net.memory_swarm`) and, with `--runtime processes` or `both`, real
processes (`resilience_processes`); each must equal the simulator.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zswarm.core import NUMERICS_VERSION
from zswarm.core.membership import Membership
from zswarm.core.seeds import derive_seed
from zswarm.faults import plan as plans
from zswarm.params import ParamError, Params, add_param_arguments, params_from_args
from zswarm.repro import resilience_processes as procs
from zswarm.repro.command import code_state
from zswarm.repro.stats import summarise
from zswarm.sim import executors
from zswarm.sim.sweep import Progress

FRACTIONS = tuple(round(0.1 * i, 1) for i in range(9))  # 0 to 80 %
CHAOS_RATES = (0.0, 1.0, 2.0, 5.0, 10.0, 20.0)  # kills per 1000 ticks
DEFAULT_STEPS = 20_000  # the paper's T = 100,000 is --steps 100000
TICK_S = 1.0  # plan seconds per tick: the conditions' times are in ticks
RUNTIMES = ("memory", "processes", "both")


@dataclass(frozen=True)
class Condition:
    """One point of a curve: `curve` is "lost", "returned" or "chaos"."""

    curve: str
    x: float  # the fraction killed, or the chaos rate
    kill_at: int
    delay: int

    def plan(self, seed: int) -> plans.FaultPlan:
        return plans.from_dict(self.plan_data(seed), f"<{self.curve} {self.x:g}>")

    def plan_data(self, seed: int) -> dict[str, Any]:
        """The plan's fields, as a plan file holds them."""
        back = {"restart_after_s": self.delay * TICK_S}
        data: dict[str, Any] = {"seed": seed}
        if self.curve == "chaos" and self.x > 0:
            rate = self.x / 1000.0 * 60.0 / TICK_S
            data["chaos"] = {
                "rate_per_min": rate,
                "actions": ["kill"],
                "start_s": self.kill_at * TICK_S,
                **back,
            }
        elif self.curve != "chaos" and self.x > 0:
            kill = {"at_tick": self.kill_at, "action": "kill", "target": f"fraction:{self.x:g}"}
            data["fault"] = [{**kill, **(back if self.curve == "returned" else {})}]
        return data

    def members(self, params: Params) -> Membership:
        outages = plans.agent_outages(self.plan(params.seed), params.n_agents, TICK_S, ticks=params.steps)
        return Membership.of(params.n_agents, outages)


@dataclass(frozen=True)
class Job:
    params: Params
    condition: Condition
    replicate: int
    outages: tuple[tuple[int, int, int | None], ...]

    def key(self) -> str:
        return json.dumps(
            {"numerics": NUMERICS_VERSION, "params": self.params.to_dict(), "outages": list(self.outages)},
            sort_keys=True,
        )


def conditions(
    fractions: Sequence[float], rates: Sequence[float], kill_at: int, delay: int
) -> list[Condition]:
    out = [Condition(c, f, kill_at, delay) for c in ("lost", "returned") for f in fractions]
    return out + [Condition("chaos", r, kill_at, delay) for r in rates]


def jobs(base: Params, conds: Sequence[Condition], seeds: int) -> list[Job]:
    """Replicate r of every condition has the same seed (common random
    numbers: the curves differ by the faults, not by the draws)."""
    out = []
    for c in conds:
        for r in range(seeds):
            p = base.replace(seed=derive_seed(base.seed, {"resilience": r}, r))
            out.append(Job(p, c, r, c.members(p).outages))
    return out


def execute(job: Job) -> dict[str, Any]:
    from zswarm.sim.runner import SimFaults, run_one

    res = run_one(job.params, faults=SimFaults(Membership(job.params.n_agents, job.outages), tick_s=TICK_S))
    rec = res.to_dict()
    rec.update(curve=job.condition.curve, x=job.condition.x, replicate=job.replicate, key=job.key())
    return rec


def run_all(
    todo: Sequence[Job], path: Path, executor: executors.Executor, progress: bool
) -> list[dict[str, Any]]:
    """The jobs' results, running only those not in `path` yet (one line each, appended as they end)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    done: dict[str, dict[str, Any]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                rec = json.loads(line)
                done[rec["key"]] = rec
            except (ValueError, KeyError):
                continue  # a line cut short by an interruption: its run is done again
    pending = list(
        {j.key(): j for j in todo if j.key() not in done}.values()
    )  # fault-free points are one run
    bar = Progress(len(pending), label="simulations") if progress and pending else None
    with path.open("a") as fh:
        for rec in executor.imap_unordered(execute, pending):
            fh.write(json.dumps(rec, sort_keys=True) + "\n")
            fh.flush()
            done[rec["key"]] = rec
            if bar is not None:
                bar.advance()
    return [
        {**done[j.key()], "curve": j.condition.curve, "x": j.condition.x, "replicate": j.replicate}
        for j in todo
    ]


@dataclass(frozen=True)
class Point:
    curve: str
    x: float
    n: int
    xi: float
    xi_hw: float  # half-width of the 95 % interval
    theta: float
    theta_hw: float


def summarise_points(results: Sequence[dict[str, Any]]) -> list[Point]:
    groups: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((r["curve"], r["x"]), []).append(r)
    out = []
    for (curve, x), rs in groups.items():
        xi, th = summarise([r["xi"] for r in rs]), summarise([r["theta"] for r in rs])
        out.append(Point(curve, x, xi.n, xi.mean, xi.half_width(), th.mean, th.half_width()))
    return out


# ------------------------------------------------------------- runtime points
def runtime_point(params: Params, members: Membership, hub: bool = True) -> dict[str, Any]:
    """A lockstep run of the in-memory swarm with these outages: each agent
    stopped right before the tick it leaves at and started again right
    before the one it returns at. Its covered and engaged sums."""
    from zswarm.net.memory_swarm import Lines, MemorySwarm, Process
    from zswarm.net.world_logic import WorldLogic
    from zswarm.net.world_node import wire_world

    class PacedSwarm(MemorySwarm):
        # A paced world waits between ticks (on the fake clock), so a fault
        # applied then lands exactly between them.
        def start_world(self, resume: object = None) -> None:
            self.world = WorldLogic(self.params, self.keys, self.clock.now, deadline=self.deadline,
                                    wait_monitor=True, pace=1000.0)  # fmt: skip
            t, log = self.bus.transport(), Lines()
            self.processes["world"] = Process("world", wire_world(self.world, t, log, self.clock), t, log)

    sw = PacedSwarm(params, hub=hub)
    changes = sorted({s for _, s, _ in members.outages} | {e for *_, e in members.outages if e is not None})
    for t in (c for c in changes if c < params.steps):
        sw.run(until=lambda t=t: sw.world.step.t >= t and not sw.world.open)  # type: ignore[misc]
        for i, s, e in members.outages:
            if s == t:
                sw.stop(f"agent{i}")
            if e == t:
                sw.start_agent(i)
    sw.run()
    summary = sw.world.summary()
    return {"covered": summary["covered"], "engaged": summary["engaged"], "ticks": sw.ticks(), "swarm": sw}


# ------------------------------------------------------------- output
def write_table(
    path: Path,
    points: Sequence[Point],
    runtime: Sequence[dict[str, Any]],
    about: str,
    processes: Sequence[dict[str, Any]] = (),
    agreement: Sequence[dict[str, Any]] = (),
) -> None:
    names = {"lost": "killed at once, never back", "returned": "killed at once, back after the delay",
             "chaos": "chaos kills (per 1000 ticks), each back after the delay"}  # fmt: skip
    lines = ["# Resilience: Xi and Theta under faults", "", about, ""]
    for curve in ("lost", "returned", "chaos"):
        rows = sorted((p for p in points if p.curve == curve), key=lambda p: p.x)
        if not rows:
            continue
        head = "fraction killed" if curve != "chaos" else "kills per 1000 ticks"
        lines += [f"## {names[curve]}", "", f"| {head} | runs | Xi | 95 % CI | Theta | 95 % CI |",
                  "|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
        for p in rows:
            lines.append(
                f"| {p.x:g} | {p.n} | {p.xi:.4f} | ± {p.xi_hw:.4f} | {p.theta:.4f} | ± {p.theta_hw:.4f} |"
            )
        lines.append("")
    if runtime:
        lines += ["## The runtime's code against the simulator (lockstep, same plan and seed)", "",
                  "| condition | N, arena | ticks | seed | Xi runtime | Xi simulator | Theta runtime "
                  "| Theta simulator | equal |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---|"]  # fmt: skip
        for r in runtime:
            lines.append(
                f"| {r['condition']} | {r['n']}, L = {r['arena']:g} | {r['steps']} | {r['seed']} "
                f"| {r['xi_runtime']:.4f} "
                f"| {r['xi_sim']:.4f} | {r['theta_runtime']:.4f} | {r['theta_sim']:.4f} "
                f"| {'yes, bit for bit' if r['equal'] else 'NO'} |"
            )
        lines.append("")
    lines += procs.table_lines(processes, agreement)
    path.write_text("\n".join(lines))


def write_plots(
    out: Path,
    points: Sequence[Point],
    runtime: Sequence[dict[str, Any]] = (),
    processes: Sequence[dict[str, Any]] = (),
    agreement: Sequence[dict[str, Any]] = (),
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for name, curves, xlabel in (
        ("fraction", ("lost", "returned"), "fraction of agents killed at once"),
        ("chaos", ("chaos",), "chaos kills per 1000 ticks (each back after the delay)"),
    ):
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
        for ax, metric, label in ((axes[0], "xi", "Xi"), (axes[1], "theta", "Theta")):
            for curve in curves:
                rows = sorted((p for p in points if p.curve == curve), key=lambda p: p.x)
                ys = [getattr(p, metric) for p in rows]
                hw = [0.0 if math.isnan(h) else h for h in (getattr(p, metric + "_hw") for p in rows)]
                ax.errorbar([p.x for p in rows], ys, yerr=hw, marker="o", capsize=3, label=curve)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if len(curves) > 1:
                ax.legend(title="killed agents")
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        files.append(path)
    drawn = procs.plot(out / "runtime.png", processes, agreement, runtime)
    return files + ([drawn] if drawn is not None else [])


# ------------------------------------------------------------- the command
def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = "Xi and Theta against the fraction of agents killed and against a chaos rate."
    parser.add_argument("--out", default="results/resilience", metavar="DIR", help="output folder")
    parser.add_argument("--seeds", type=int, default=8, help="replicates per point (default 8)")
    parser.add_argument("--kill-at", type=int, default=None, metavar="TICK",
                        help="tick of the kill at once and start of chaos (default: steps / 10)")  # fmt: skip
    parser.add_argument("--delay", type=int, default=None, metavar="TICKS",
                        help="ticks before a killed agent returns (default: steps / 10)")  # fmt: skip
    parser.add_argument("--fractions", default=",".join(f"{f:g}" for f in FRACTIONS), metavar="F,F,...")
    parser.add_argument("--rates", default=",".join(f"{r:g}" for r in CHAOS_RATES), metavar="R,R,...",
                        help="chaos kills per 1000 ticks")  # fmt: skip
    parser.add_argument("--runtime-seeds", type=int, default=2, metavar="N",
                        help="runtime points per condition, 0 for none (default 2)")  # fmt: skip
    parser.add_argument("--runtime-agents", type=int, default=10, metavar="N",
                        help="agents of the runtime points (default 10)")  # fmt: skip
    parser.add_argument("--runtime-steps", type=int, default=300, metavar="T",
                        help="ticks of the runtime points (default 300)")  # fmt: skip
    parser.add_argument("--runtime-arena", type=float, default=8.0, metavar="L",
                        help="arena side of the runtime points (default 8)")  # fmt: skip
    parser.add_argument("--runtime", choices=RUNTIMES, default="memory",
                        help="which runtime points: the in-memory swarm (default), real processes under "
                        "zswarm up, or both")  # fmt: skip
    parser.add_argument(
        "--process-fractions",
        default=",".join(f"{f:g}" for f in procs.PROCESS_FRACTIONS),
        metavar="F,F,...",
        help="real processes: the fractions killed at once, never back",
    )
    parser.add_argument(
        "--process-pace",
        type=float,
        default=procs.PACE_HZ,
        metavar="HZ",
        help=f"real processes: ticks a second at most (default {procs.PACE_HZ:g})",
    )
    parser.add_argument(
        "--process-deadline",
        type=float,
        default=procs.DEADLINE_S,
        metavar="S",
        help=f"real processes: a tick's deadline (default {procs.DEADLINE_S:g} s)",
    )
    parser.add_argument("--workers", type=int, default=None, help="local processes (default: every core)")
    parser.add_argument("--dask", metavar="ADDRESS", help="run the simulations on this Dask scheduler")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_param_arguments(parser)


def _numbers(text: str, name: str, low: float, high: float) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ParamError(f"--{name}={text!r}: a comma-separated list of numbers") from None
    if not values or any(not low <= v <= high for v in values):
        raise ParamError(f"--{name}={text!r}: every value must be in [{low:g}, {high:g}]")
    return values


def run(args: argparse.Namespace) -> int:
    given = getattr(args, "steps", None) is not None or getattr(args, "config", None) is not None
    fixed = {} if given else {"steps": DEFAULT_STEPS}
    base = params_from_args(args, **fixed)
    if args.seeds < 1:
        raise ParamError(f"seeds={args.seeds} is not allowed: at least 1")
    kill_at = base.steps // 10 if args.kill_at is None else args.kill_at
    delay = base.steps // 10 if args.delay is None else args.delay
    if not 0 <= kill_at < base.steps or delay < 1:
        raise ParamError(f"--kill-at={kill_at} must be in [0, steps) and --delay={delay} at least 1")
    fractions = _numbers(args.fractions, "fractions", 0.0, 1.0)
    proc_fractions = _numbers(args.process_fractions, "process-fractions", 0.0, 1.0)
    if args.process_pace <= 0 or args.process_deadline <= 0:
        raise ParamError("--process-pace and --process-deadline must be positive")
    conds = conditions(fractions, _numbers(args.rates, "rates", 0.0, 1000.0), kill_at, delay)
    out = Path(args.out)
    todo = jobs(base, conds, args.seeds)
    with closing(executors.connect(args.dask, args.workers)) as executor:
        results = run_all(todo, out / "runs.jsonl", executor, progress=not args.quiet)
    points = summarise_points(results)
    seeded = args.runtime_seeds > 0
    runtime = runtime_points(base, conds, args) if seeded and args.runtime in ("memory", "both") else []
    processes: tuple[list[dict[str, Any]], list[dict[str, Any]]] = ([], [])
    if seeded and args.runtime in ("processes", "both"):
        lost = [
            Condition("lost", f, args.runtime_steps // 5, args.runtime_steps // 5) for f in proc_fractions
        ]
        try:
            processes = procs.process_points(
                small_params(base, args), lost, args.runtime_seeds, max(args.seeds, args.runtime_seeds),
                out / "processes", args.process_pace, args.process_deadline, args.quiet,
            )  # fmt: skip
        except (RuntimeError, OSError, ValueError) as exc:
            print(f"zswarm resilience: a real-process point failed: {exc}", file=sys.stderr)
            return 1
    about = (
        f"Simulator at the paper's default parameters unless a flag changed them: N = {base.n_agents}, "
        f"k = {base.k}, T = {base.steps} ticks, {args.seeds} seeds a point (replicate r has the same seed "
        f"at every point). The kill at once, and the start of chaos, at tick {kill_at}; a killed agent that "
        f"returns does so {delay} ticks later, where it was, with a fresh memory. Xi and Theta over the "
        "whole run (Theta over all N agents, present or not, as the runtime counts it); 95 % t intervals "
        f"of the mean. Code: {code_state()[0]}."
    )
    write_table(out / "table.md", points, runtime, about, *processes)
    write_plots(out, points, runtime, *processes)
    (out / "points.json").write_text(json.dumps([p.__dict__ for p in points], indent=1) + "\n")
    if runtime or processes[0]:
        both = {"memory": runtime, "processes": processes[0], "agreement": processes[1]}
        (out / "runtime.json").write_text(json.dumps(both, indent=1) + "\n")
    print(f"{len(results)} simulations, table and plots in {out}")
    for r in processes[0]:
        if not r["equal"]:
            print(f"zswarm resilience: the real-process point {r['curve']} {r['x']:g}, seed {r['seed']}, "
                  f"is not the simulator's: {r['why']}", file=sys.stderr)  # fmt: skip
    return 0 if all(r["equal"] for r in [*runtime, *processes[0]]) else 1


def runtime_points(
    base: Params, conds: Sequence[Condition], args: argparse.Namespace
) -> list[dict[str, Any]]:
    """A few conditions over the runtime's code, small N, against the simulator
    with the same plan and seed. The run being short, kills come at a fifth
    of it, agents return a fifth later, and chaos is ten times faster."""
    from zswarm.core.state import initial_world
    from zswarm.sim import engine

    small = small_params(base, args)
    steps = small.steps
    picked = []
    for curve in ("lost", "returned", "chaos"):  # the middle point of each curve with faults
        faulty = sorted((c for c in conds if c.curve == curve and c.x > 0), key=lambda c: c.x)
        picked += faulty[len(faulty) // 2 : len(faulty) // 2 + 1]
    out = []
    for c in picked:
        scaled = Condition(c.curve, c.x if c.curve != "chaos" else c.x * 10, steps // 5, steps // 5)
        for r in range(args.runtime_seeds):
            p = small.replace(seed=procs.point_seed(base.seed, r))
            members = scaled.members(p)
            live = runtime_point(p, members)
            sim = engine.run_members(initial_world(p), p, steps, members)
            J, N = p.n_targets, p.n_agents
            what = f"{c.curve} {scaled.x:g} at tick {scaled.kill_at}, {len(members.outages)} outages"
            out.append({
                "condition": what, "curve": c.curve, "x": scaled.x,
                "n": N, "arena": p.arena, "steps": steps, "seed": p.seed,
                "xi_runtime": live["covered"] / (steps * J), "xi_sim": sim.covered / (steps * J),
                "theta_runtime": live["engaged"] / (steps * N), "theta_sim": sim.engaged / (steps * N),
                "equal": (live["covered"], live["engaged"]) == (sim.covered, sim.engaged),
            })  # fmt: skip
            if not args.quiet:
                print(f"runtime point: {out[-1]['condition']}, seed {p.seed}: equal = {out[-1]['equal']}",
                      file=sys.stderr)  # fmt: skip
    return out


def small_params(base: Params, args: argparse.Namespace) -> Params:
    """The runtime points' parameters: few agents, a short run and a small
    arena, so that a few agents find and track targets in a short run."""
    n = args.runtime_agents
    return base.replace(n_agents=n, k=min(base.k, n // 2), steps=args.runtime_steps, arena=args.runtime_arena)
