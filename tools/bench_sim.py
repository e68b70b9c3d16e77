"""Benchmark of the batch simulator, on one core.

Measures, in one process and one run so the ratios are fair on a noisy machine:

* the headline: the numba engine over full T-step runs at the paper's size
  (N = 50, J = 1), several seeds;
* a table over N = 50, 200, 1,000 and 10,000, at the paper's density (the
  arena grown as L = 25 sqrt(N / 50), rho = 1) and in the paper's arena
  (L = 25): the engine as it chooses (`neighbour_search="auto"`), each of its
  two neighbour searches forced, the engine as it was before the grid search
  (loaded from git, `--baseline`), and the plain numpy reference step
  (`zswarm.core.step.step`) where it is practical;
* memory: the peak resident memory a run adds, at two T, and per agent;
* sweeps: blocks of 8 runs (seeds 0-7) in the multi-run engine
  (`zswarm.sim.lanes`) against the same runs one by one in the engine,
  interleaved and repeated, over k at N = 50 and over N, with the numpy
  reference step beside them;
* the full reproduction's expected wall time (zswarm/repro/plan.py, FULL on
  two cores), from short runs of a sample of its runs, for the engine now
  (as `zswarm reproduce` runs it: blocks of the multi-run engine), the
  engine run by run, and the engine before.

The tables go to stdout and, with the machine, the commit and the command,
to results/bench/sim.md and sim.json (tools/benchlog.py; `--out DIR` writes
elsewhere, `--no-save` nowhere). docs/performance.md says what each row means.

Usage: python tools/bench_sim.py [--steps 100000] [--repeats 3] [--agent-steps 2000000]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import benchlog

from zswarm.core.state import World, initial_world
from zswarm.core.step import step
from zswarm.params import Params
from zswarm.repro import plan
from zswarm.sim import engine, lanes
from zswarm.sim import sweep as sweeping
from zswarm.sim.runner import warm_up, warm_up_lanes

SIZES = (50, 200, 1_000, 10_000)
GOAL_N50 = 10e6  # agent-steps/s on one core at N = 50
GOAL_N10K = 3e6  # agent-steps/s on one core at N = 10,000
GOAL_REPRO_S = 300.0  # the full reproduction on two cores
GOAL_SWEEP = 2.0  # a sweep at N = 50 in blocks over the same runs one by one, per core
SWEEP_KS = (1, 2, 4, 8, 12, 20, 30, 40, 49)  # at N = 50
SWEEP_SIZES = (12, 25, 100, 200)  # at the paper's density, k = min(20, N - 1)
BASELINE = "f2f66d1"  # the engine before the grid search: all pairs only
NUMPY_MAX_N = 1_000  # beyond, the reference's N x N arrays take seconds per step
ALL_PAIRS_MAX_AGENT_STEPS = 2e5  # at N = 10,000 all pairs is slow: few steps

Stepper = Callable[[World, Params, int], Any]


def load_baseline(rev: str) -> ModuleType:
    """zswarm/sim/engine.py as of git revision `rev`, imported as its own module."""
    root = Path(__file__).resolve().parent.parent
    source = subprocess.run(
        ["git", "show", f"{rev}:zswarm/sim/engine.py"], cwd=root, capture_output=True, text=True, check=True
    ).stdout
    folder = Path(tempfile.gettempdir()) / f"zswarm-engine-{rev}"
    folder.mkdir(exist_ok=True)
    path = folder / "engine_baseline.py"
    if not path.exists() or path.read_text() != source:
        path.write_text(source)
    spec = importlib.util.spec_from_file_location("engine_baseline", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def rate(run: Stepper, params: Params, steps: int, repeats: int) -> list[float]:
    """Agent-steps/s of `repeats` runs of `steps` steps (seeds 0, 1, ...), fastest first."""
    rates = []
    for rep in range(repeats):
        p = params.replace(seed=rep)
        world = initial_world(p)
        start = time.perf_counter()
        run(world, p, steps)
        rates.append(p.n_agents * steps / (time.perf_counter() - start))
    return sorted(rates, reverse=True)


def numpy_rate(params: Params, steps: int) -> float:
    world = initial_world(params)
    start = time.perf_counter()
    for _ in range(steps):
        world, _ = step(world, params)
    return params.n_agents * steps / (time.perf_counter() - start)


def _status_kib(field: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def peak_added_bytes(params: Params, steps: int) -> int | None:
    """Peak resident memory one run adds to a fresh process, or None off Linux.

    A fresh process, since freed memory that this one keeps would hide what
    a run needs; the engine is loaded first with a run of 3 agents (the same
    compiled code), so that compiling and loading do not count.
    """
    if not Path("/proc/self/clear_refs").exists():
        return None
    spec = json.dumps({"params": params.to_dict(), "steps": steps})
    done = subprocess.run(
        [sys.executable, __file__, "--memory-child", spec], capture_output=True, text=True, check=True
    )
    return int(done.stdout.split()[-1])


def memory_child(spec: str) -> int:
    """In the child: the run's peak resident memory over the RSS before it (VmHWM after a reset)."""
    job = json.loads(spec)
    params = Params.from_dict(job["params"])
    tiny = Params(n_agents=3, k=2)
    engine.run(initial_world(tiny), tiny, 2)
    Path("/proc/self/clear_refs").write_text("5")  # resets the peak to the current RSS
    before = _status_kib("VmRSS")
    engine.run(initial_world(params), params, job["steps"])
    peak = _status_kib("VmHWM")
    print(0 if before is None or peak is None else max(peak - before, 0) * 1024)
    return 0


def size_params(n: int, arena: float, k: int) -> Params:
    return Params(n_agents=n, arena=arena, rho=1.0, k=min(k, n - 1), n_targets=1)


def mega(x: float | None) -> str:
    return "-" if x is None else f"{x / 1e6:.2f} M"


def size_table(args: argparse.Namespace, before: ModuleType) -> tuple[list[list[str]], list[dict[str, Any]]]:
    def search(name: str) -> Stepper:
        return lambda w, p, s: engine.run(w, p, s, neighbour_search=name)

    rows = [
        [
            "N",
            "arena L",
            "T per run",
            "engine (auto: search)",
            "grid",
            "all pairs",
            "engine before",
            "numpy reference",
            "auto / before",
            "auto / numpy",
        ]
    ]
    data = []
    for n in SIZES:
        arenas = [("paper density", 25.0 * math.sqrt(n / 50))] + ([("fixed arena", 25.0)] if n != 50 else [])
        for label, arena in arenas:
            p = size_params(n, arena, args.k)
            steps = max(100, min(args.steps, int(args.agent_steps / n)))
            auto = rate(search("auto"), p, steps, args.repeats)[0]
            grid = rate(search("grid"), p, steps, args.repeats)[0]
            few = max(3, min(steps, int(ALL_PAIRS_MAX_AGENT_STEPS / n)))
            pairs = rate(search("all_pairs"), p, few if n > NUMPY_MAX_N else steps, args.repeats)[0]
            old = rate(before.run, p, few if n > NUMPY_MAX_N else steps, args.repeats)[0]
            ref = numpy_rate(p, max(3, min(args.numpy_steps, int(2e5 / n)))) if n <= NUMPY_MAX_N else None
            chosen = "grid" if engine.uses_grid(n) else "all pairs"
            rows.append(
                [
                    f"{n:,}",
                    f"{arena:.0f} ({label})",
                    f"{steps:,}",
                    f"{mega(auto)} ({chosen})",
                    mega(grid),
                    mega(pairs),
                    mega(old),
                    mega(ref),
                    f"{auto / old:.1f} x",
                    "-" if ref is None else f"{auto / ref:.0f} x",
                ]
            )
            data.append(
                {
                    "n_agents": n,
                    "arena": arena,
                    "density": label,
                    "steps": steps,
                    "auto_search": chosen,
                    "auto": auto,
                    "grid": grid,
                    "all_pairs": pairs,
                    "before": old,
                    "numpy": ref,
                }
            )
            print(" | ".join(rows[-1]), file=sys.stderr)
    return rows, data


def memory_table(args: argparse.Namespace) -> tuple[list[list[str]], list[dict[str, Any]]]:
    short, long = args.memory_steps, 10 * args.memory_steps
    rows = [["N (paper density)", f"added at T = {short:,}", f"added at T = {long:,}", "per agent"]]
    data = []
    for n in SIZES:
        p = size_params(n, 25.0 * math.sqrt(n / 50), args.k)
        a, b = peak_added_bytes(p, short), peak_added_bytes(p, long)
        per = "-" if b is None else f"{b / n:,.0f} B"
        rows.append([f"{n:,}", kib(a), kib(b), per])
        data.append({"n_agents": n, "steps": [short, long], "peak_added_bytes": [a, b]})
    return rows, data


def kib(x: int | None) -> str:
    return "-" if x is None else f"{x / 1024:,.0f} KiB"


def block_rates(params: list[Params], steps: int, repeats: int) -> dict[str, Any]:
    """The same runs one by one in the engine and as blocks of the multi-run
    engine, `repeats` times, interleaved (the order alternating): agent-steps
    per second of each, per pair, and their ratios."""
    worlds = [initial_world(p) for p in params]
    agent_steps = sum(p.n_agents for p in params) * steps
    single: list[float] = []
    multi: list[float] = []
    for rep in range(repeats):
        for which in ("single", "multi") if rep % 2 == 0 else ("multi", "single"):
            start = time.perf_counter()
            if which == "single":
                for w, p in zip(worlds, params, strict=True):
                    engine.run(w, p, steps)
                single.append(agent_steps / (time.perf_counter() - start))
            else:
                lanes.run(worlds, params, steps)
                multi.append(agent_steps / (time.perf_counter() - start))
    ratios = [m / s for s, m in zip(single, multi, strict=True)]
    return {"single": single, "multi": multi, "ratios": ratios}


def middle(xs: list[float]) -> float:
    """The median (the upper one of an even count)."""
    return sorted(xs)[len(xs) // 2]


def sweep_table(args: argparse.Namespace) -> tuple[list[list[str]], list[dict[str, Any]]]:
    """Blocks of LANES runs against the runs one by one, over k at N = 50 and over N."""
    rows = [
        [
            "N",
            "k",
            "T per run",
            "run by run (agent-steps/s)",
            "multi-run engine",
            "multi / run by run (median, range)",
            "numpy reference",
            "multi / numpy",
        ]
    ]
    data = []
    cases = [(50, k) for k in SWEEP_KS] + [(n, min(args.k, n - 1)) for n in SWEEP_SIZES]
    for n, k in cases:
        base = size_params(n, 25.0 * math.sqrt(n / 50), k)
        params = [base.replace(seed=s) for s in range(lanes.LANES)]
        steps = max(100, min(args.sweep_steps, int(args.sweep_agent_steps / n)))
        got = block_rates(params, steps, args.repeats)
        ref = numpy_rate(base, max(3, min(args.numpy_steps // 4, int(5e4 / n))))
        single, multi, ratios = middle(got["single"]), middle(got["multi"]), got["ratios"]
        rows.append(
            [
                f"{n:,}",
                f"{k}",
                f"{steps:,}",
                mega(single),
                mega(multi),
                f"{middle(ratios):.2f} x ({min(ratios):.2f}-{max(ratios):.2f})",
                mega(ref),
                f"{multi / ref:.0f} x",
            ]
        )
        data.append({"n_agents": n, "k": k, "steps": steps, "numpy": ref, **got})
        print(" | ".join(rows[-1]), file=sys.stderr)
    return rows, data


def reproduction_estimate(
    args: argparse.Namespace, before: ModuleType
) -> tuple[list[list[str]], dict[str, Any]]:
    """Seconds per agent-step over a sample of FULL's runs, times its agent-steps, over two cores;
    for the multi-run engine, seconds per step of a sample of the blocks `zswarm reproduce` runs,
    times T and the number of blocks."""
    runs = plan.plan(plan.FULL).runs
    sample = runs[:: max(1, len(runs) // args.repro_sample)]
    total = sum(r.params.n_agents * r.params.steps for r in runs)
    out: dict[str, Any] = {"runs": len(runs), "sample": len(sample), "sample_steps": args.repro_steps}
    rows = [["full reproduction, 2 cores", "agent-steps/s (sample)", "expected wall time"]]
    batches = sweeping.batches(runs)
    picked = batches[:: max(1, len(batches) // args.repro_sample)]
    seconds = steps = 0.0
    per_step = []
    for batch in picked:
        params = [r.params for r in batch]
        worlds = [initial_world(p) for p in params]
        start = time.perf_counter()
        if len(batch) > 1:
            lanes.run(worlds, params, args.repro_steps)
        else:
            engine.run(worlds[0], params[0], args.repro_steps)
        took = time.perf_counter() - start
        per_step.append(took / args.repro_steps)
        seconds += took
        steps += sum(p.n_agents for p in params) * args.repro_steps
    wall = sum(per_step) / len(per_step) * plan.FULL.steps * len(batches) / 2
    out["engine now"] = {
        "agent_steps_per_s": steps / seconds,
        "wall_s": wall,
        "batches": len(batches),
        "sample_batches": len(picked),
    }
    full = sum(len(b) == lanes.LANES for b in batches)
    rows.append(
        [
            f"engine now: {len(runs)} runs in {len(batches)} blocks ({full} of {lanes.LANES} runs)",
            mega(steps / seconds),
            f"{wall / 60:.1f} min",
        ]
    )
    for name, run in (("run by run", engine.run), ("engine before", before.run)):
        seconds = steps = 0.0
        for r in sample:
            p = r.params
            start = time.perf_counter()
            run(initial_world(p), p, args.repro_steps)
            seconds += time.perf_counter() - start
            steps += p.n_agents * args.repro_steps
        speed = steps / seconds
        wall = total / speed / 2
        out[name] = {"agent_steps_per_s": speed, "wall_s": wall}
        label = f"{name}: {len(runs)} runs, T = {plan.FULL.steps:,}, one at a time"
        rows.append([label, mega(speed), f"{wall / 60:.1f} min"])
    return rows, out


NOTES = """\
One core (the process pins itself to one). *Headline*: whole runs of T steps at
N = 50, J = 1, k = 20, seeds 0, 1, ..., best and median. *Sizes*: best of the
repeats, runs from the initial state of T steps (fewer for the slow all-pairs
searches at N = 10,000), at the paper's density (L = 25 sqrt(N / 50), so about
20 agents within the 20th neighbour's distance as at N = 50) and in the paper's
arena (L = 25). *auto* is what `zswarm sim` runs; *grid* and *all pairs* force
one neighbour search (the same bits: tests/parity/test_neighbours.py); *engine before*
is zswarm/sim/engine.py at the baseline revision, measured in this run;
*numpy reference* is the plain vectorised step the engine is tested against.
*Memory*: the peak resident memory a run adds (Linux VmHWM after a reset),
at two T: equal figures mean nothing is allocated per step. *Sweeps*: 8 runs
(seeds 0-7) of each N and k from the initial state, one by one in the engine
and as one block of the multi-run engine (zswarm/sim/lanes.py, the same bits:
tests/parity/test_lanes.py), in pairs whose order alternates; rates are
medians, the ratio is each pair's; the numpy reference runs a few steps. *Full
reproduction*: short runs of a sample of what zswarm reproduce runs (every m-th
block of zswarm/repro/plan.py FULL's runs as sweep.batches groups them), their
seconds per step applied to T and every block, over two workers; and every
m-th run of FULL one at a time, its agent-steps per second applied to all of
FULL's agent-steps. The simulations only: the measured full reproduction
(compilation, the robot experiment and the report included) is in
results/paper/REPRODUCTION.md."""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=100_000, help="T of the headline runs")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--agent-steps", type=int, default=2_000_000, help="N x T of each run in the size table")
    ap.add_argument("--numpy-steps", type=int, default=2_000)
    ap.add_argument("--memory-steps", type=int, default=200, help="the shorter T of the memory table")
    ap.add_argument("--sweep-steps", type=int, default=10_000, help="T of each run in the sweep table")
    ap.add_argument(
        "--sweep-agent-steps", type=int, default=500_000, help="N x T of each run in the sweep table, at most"
    )
    ap.add_argument("--repro-sample", type=int, default=40, help="runs (and blocks) of FULL to time")
    ap.add_argument("--repro-steps", type=int, default=10_000, help="steps of each sampled run")
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--baseline", default=BASELINE, help="git revision of the engine to compare with")
    ap.add_argument("--out", type=Path, default=benchlog.RESULTS, help="where sim.md and sim.json go")
    ap.add_argument("--no-save", action="store_true", help="print only; write no results files")
    ap.add_argument("--memory-child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.memory_child:
        return memory_child(args.memory_child)
    counts = (
        "steps",
        "repeats",
        "agent_steps",
        "numpy_steps",
        "memory_steps",
        "sweep_steps",
        "sweep_agent_steps",
        "repro_sample",
        "repro_steps",
    )
    for flag in counts:
        if getattr(args, flag) < 1:
            ap.error(f"--{flag.replace('_', '-')}={getattr(args, flag)} is not allowed: at least 1")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as the goals say
    t0 = time.perf_counter()
    warm_up()
    warm_up_lanes()
    for search in ("grid", "all_pairs"):
        p = Params(n_agents=3, k=2)
        engine.run(initial_world(p), p, 2, neighbour_search=search)
    before = load_baseline(args.baseline)
    before.run(initial_world(Params(n_agents=3, k=2)), Params(n_agents=3, k=2), 2)
    compile_s = time.perf_counter() - t0
    print(f"engines compile/load: {compile_s:.1f} s", file=sys.stderr)

    head = size_params(50, 25.0, args.k).replace(steps=args.steps)
    rates = rate(engine.run, head, args.steps, args.repeats)
    old = rate(before.run, head, args.steps, args.repeats)
    fast, median = rates[0], rates[len(rates) // 2]
    headline = [
        ["N = 50, J = 1, k = 20", "engine", "engine before"],
        [f"best of {args.repeats} (agent-steps/s)", mega(fast), mega(old[0])],
        [f"median of {args.repeats} (agent-steps/s)", mega(median), mega(old[len(old) // 2])],
        [
            f"seconds per {args.steps:,}-step run (best)",
            f"{50 * args.steps / fast:.2f}",
            f"{50 * args.steps / old[0]:.2f}",
        ],
    ]
    print(benchlog.markdown_table(headline))
    sizes, size_data = size_table(args, before)
    print(benchlog.markdown_table(sizes))
    memory, memory_data = memory_table(args)
    print(benchlog.markdown_table(memory))
    sweeps, sweep_data = sweep_table(args)
    print(benchlog.markdown_table(sweeps))
    repro, repro_data = reproduction_estimate(args, before)
    print(benchlog.markdown_table(repro))

    at = {(d["n_agents"], d["density"]): d["auto"] for d in size_data}
    k20 = next(d for d in sweep_data if d["n_agents"] == 50 and d["k"] == args.k)
    sweep_ratio = middle(k20["ratios"])
    n10k = max(at[(10_000, "paper density")], at[(10_000, "fixed arena")])
    goals = [
        ["goal", "target", "measured", "status"],
        ["N = 50, one core", mega(GOAL_N50), mega(fast), status(fast, GOAL_N50)],
        [
            "N = 10,000, one core (paper density / fixed arena)",
            mega(GOAL_N10K),
            f"{mega(at[(10_000, 'paper density')])} / {mega(at[(10_000, 'fixed arena')])}",
            status(n10k, GOAL_N10K),
        ],
        [
            f"sweep N = 50, k = {args.k}, one core: multi-run engine / run by run",
            f"{GOAL_SWEEP:.1f} x",
            f"{sweep_ratio:.2f} x",
            status(sweep_ratio, GOAL_SWEEP),
        ],
        [
            "full reproduction, 2 cores (simulations, expected)",
            f"{GOAL_REPRO_S / 60:.0f} min",
            f"{repro_data['engine now']['wall_s'] / 60:.1f} min",
            status(GOAL_REPRO_S, repro_data["engine now"]["wall_s"]),
        ],
    ]
    print(benchlog.markdown_table(goals))
    if not args.no_save:
        md = "\n\n".join(benchlog.markdown_table(t) for t in (goals, headline, sizes, memory, sweeps, repro))
        data = {
            "baseline": args.baseline,
            "k": args.k,
            "repeats": args.repeats,
            "headline": {"steps": args.steps, "engine_rates": rates, "before_rates": old},
            "sizes": size_data,
            "memory": memory_data,
            "sweeps": {"lanes": lanes.LANES, "rows": sweep_data},
            "reproduction": repro_data,
            "compile_or_load_s": compile_s,
            "grid_from_n": engine.GRID_FROM_N,
        }
        title = "Simulator speed, one core"
        paths = benchlog.write_results("sim", md, data, title=title, notes=NOTES, out_dir=args.out)
        print("wrote " + ", ".join(str(path) for path in paths), file=sys.stderr)
    return 0


def status(measured: float, goal: float) -> str:
    """'met', or how far off: measured as a fraction of the goal."""
    return "met" if measured >= goal else f"NOT met ({measured / goal:.0%} of it)"


if __name__ == "__main__":
    sys.exit(main())
