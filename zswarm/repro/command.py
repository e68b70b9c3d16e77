"""`zswarm reproduce`: run the paper's experiments, judge its claims, write REPRODUCTION.md.

Driver only: the grid is `plan`'s, the runs go through the simulator's
resumable sweep (`zswarm.sim.sweep.run_sweep`, every core, results appended
to OUT/runs.jsonl as each ends, on local processes or with --dask on a Dask
cluster), and the report is `report`'s. Ctrl-C stops cleanly; the same
command resumes. docs/reproduction.md, "Running it".
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import textwrap
import time
from contextlib import closing
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from zswarm.params import ParamError, Params
from zswarm.repro import claims, plots, robots
from zswarm.repro.data import Table
from zswarm.repro.plan import (
    PRESETS,
    VARIANT_GRID,
    VARIANT_QUICK,
    VARIANTS,
    Grid,
    Plan,
    Variant,
    kstar_curves,
    plan,
    refinement,
    variant_grid,
)
from zswarm.repro.report import RunInfo, Sensitivity, VariantOutcome, render, write_csv
from zswarm.sim import executors
from zswarm.sim.sweep import Progress, batches, load_done, run_key, run_sweep

LIST_FLAGS = {  # flag -> (Grid field, element type)
    "ks": ("ks", int),
    "speeds": ("speeds", float),
    "targets": ("targets", int),
    "memories": ("memories", int),
    "memories_mk": ("memories_mk", int),
}


def _list(kind: type) -> Any:
    def parse(text: str) -> tuple[Any, ...]:
        try:
            return tuple(kind(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a comma-separated list of {kind.__name__}"
            ) from None

    return parse


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--quick",
        action="store_true",
        help="reduced grid (T = 20,000, 2 seeds, fewer k and M): about 1-2 minutes",
    )
    parser.add_argument(
        "--out", metavar="DIR", help="output directory (default results/paper, or results/quick)"
    )
    parser.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    parser.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run the simulations on the Dask cluster whose scheduler is at ADDRESS "
        "(tcp://host:8786; docs/cluster.md); the robot experiment and the report stay here",
    )
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="run nothing: rebuild the report from the results already in DIR",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--allow-dirty",
        action="store_true",
        help="write the report although the code has uncommitted changes (the report says so in red)",
    )
    g = parser.add_argument_group("grid (defaults: the preset's; see REPRODUCTION.md)")
    g.add_argument("--steps", type=int, help="T of every simulation")
    g.add_argument(
        "--seeds",
        type=int,
        help="replicates per grid point, the same in every experiment (default: the preset's)",
    )
    g.add_argument(
        "--seed", type=int, dest="base_seed", help="base seed every run's seed is derived from (default 0)"
    )
    g.add_argument("--ks", type=_list(int), help="k values, e.g. 1,2,4,8")
    g.add_argument("--speeds", type=_list(float), help="v_o values of figures 1-2, e.g. 0.1,0.15,0.2,0.25")
    g.add_argument("--targets", type=_list(int), help="J values of figure 3, e.g. 1,2,3")
    g.add_argument("--memories", type=_list(int), help="M values of figures 4-5 (k = 20)")
    g.add_argument("--memories-mk", type=_list(int), help="M values of figures 6-7 (times every k)")
    v = parser.add_argument_group("variants (docs/reproduction.md, 'Verdicts under every option')")
    v.add_argument(
        "--variant",
        action="append",
        metavar="NAME",
        choices=[*VARIANTS, "all"],
        help="also judge the claims under this option or reading (repeatable; 'all': every one): "
        + ", ".join(VARIANTS),
    )
    r = parser.add_argument_group("robot experiment")
    r.add_argument("--robot-runs", type=int, help="runs per condition (default 10; 0 skips the robots)")
    r.add_argument(
        "--turn-rate",
        type=float,
        help=f"robot turn-rate limit, degrees/s (default {robots.TURN_RATE_DEG_S:.1f})",
    )
    r.add_argument("--arena-m", type=float, help="robot arena side, metres (default 5)")
    r.add_argument("--tick-hz", type=float, help="robot decision rate, Hz (default 4/3: one simulator step)")
    r.add_argument("--no-sensitivity", action="store_true", help="skip the robot sensitivity table")


def grid_from_args(args: argparse.Namespace) -> Grid:
    preset = PRESETS["quick" if args.quick else "full"]
    changes = {field: getattr(args, flag) for flag, (field, _) in LIST_FLAGS.items()}
    changes.update(steps=args.steps, seeds=args.seeds, base_seed=args.base_seed, robot_runs=args.robot_runs)
    return preset.with_overrides(**changes)


def robot_setup(args: argparse.Namespace, grid: Grid) -> robots.RobotSetup:
    changes = {"turn_rate_deg_s": args.turn_rate, "arena_m": args.arena_m, "tick_hz": args.tick_hz}
    return replace(
        robots.RobotSetup(runs=grid.robot_runs), **{k: v for k, v in changes.items() if v is not None}
    )


def explicit_command(args: argparse.Namespace, out: Path) -> str:
    """The command line that redoes this reproduction: preset plus every override given."""
    parts = ["zswarm reproduce"] + (["--quick"] if args.quick else [])
    for flag in ("steps", "seeds", "base_seed", "robot_runs", "turn_rate", "arena_m", "tick_hz"):
        value = getattr(args, flag)
        if value is not None:
            name = "seed" if flag == "base_seed" else flag.replace("_", "-")
            parts.append(f"--{name} {value:g}" if isinstance(value, float) else f"--{name} {value}")
    for flag in LIST_FLAGS:
        value = getattr(args, flag)
        if value is not None:
            parts.append(f"--{flag.replace('_', '-')} " + ",".join(f"{v:g}" for v in value))
    for name in args.variant or ():
        parts.append(f"--variant {name}")
    if args.no_sensitivity:
        parts.append("--no-sensitivity")
    if args.allow_dirty:
        parts.append("--allow-dirty")
    parts.append(f"--out {out}")
    return " ".join(parts)


def calibrate() -> tuple[float, float]:
    """Seconds per step of one N = 50 run at k = 2 and at k = 20, as the
    reproduction runs it (a block of the multi-run engine shared by its
    runs), measured now on this machine."""
    from zswarm.sim.lanes import LANES
    from zswarm.sim.runner import run_many

    steps = 2000
    out = []
    for k in (2, 20):
        results = run_many([Params(k=k, steps=steps, seed=s) for s in range(LANES)])
        out.append(sum(r.wall_s for r in results) / (len(results) * steps))
    return out[0], out[1]


def estimate_s(todo: list[Any], workers: int, per_step: tuple[float, float]) -> float:
    # The k-nearest search grows with k up to about 20, then flattens
    # (measured); interpolate between the two calibration points. The runs
    # go as the sweep batches them, and a block costs a full one.
    def cost(p: Params) -> float:
        w = min(max((p.k - 2) / 18, 0.0), 1.0)
        return p.steps * (per_step[0] + w * (per_step[1] - per_step[0])) * p.n_agents / 50

    from zswarm.sim.lanes import LANES

    total = 0.0
    for batch in batches(todo):
        total += sum(cost(r.params) for r in batch) * (LANES / len(batch) if len(batch) > 1 else 1)
    return total / max(1, workers)


def _clock(s: float) -> str:
    return f"{s / 60:.1f} min" if s >= 60 else f"{s:.0f} s"


CODE_PATHS = ("zswarm", "tools", "pyproject.toml")  # what decides the numbers; results/ and docs/ do not


def code_state() -> tuple[str, bool]:
    """(the commit, whether the code has uncommitted changes); not a checkout counts as clean."""
    root = Path(__file__).resolve().parent.parent.parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", *CODE_PATHS],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown (not a git checkout)", False
    return f"git {rev}" + (" with uncommitted changes in " + ", ".join(CODE_PATHS) if dirty else ""), bool(
        dirty
    )


def _refuse_dirty(args: argparse.Namespace) -> None:
    _, dirty = code_state()
    if dirty and not args.allow_dirty:
        raise ParamError(
            "the code has uncommitted changes (git status -- " + " ".join(CODE_PATHS) + "): commit them, "
            "or pass --allow-dirty to write a report marked as made from uncommitted code"
        )


def _sessions(path: Path, fingerprint: str) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue  # a line cut by a kill: that session's time is lost, nothing else
        if rec.get("fingerprint") == fingerprint:
            out.append(rec)
    return out


def _log_session(path: Path, fingerprint: str, started: float, ran: int, interrupted: bool) -> None:
    rec = {
        "fingerprint": fingerprint,
        "started": datetime.fromtimestamp(started, UTC).isoformat(timespec="seconds"),
        "wall_s": time.time() - started,
        "ran": ran,
        "interrupted": interrupted,
        # The CPU is shared: the load says how much of the wall time was waiting.
        "load_avg_end": round(os.getloadavg()[0], 2),
    }
    with path.open("a") as fh:
        fh.write(json.dumps(rec) + "\n")


def _loads(sessions: list[dict[str, Any]]) -> str:
    return ", ".join(str(s["load_avg_end"]) for s in sessions if "load_avg_end" in s) or "?"


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def claim_line(number: int, status: str, text: str, width: int = 100) -> str:
    """A claim's verdict for the terminal, its text wrapped under itself (never cut)."""
    head = f"claim {number:>2}: {status:<13} "
    return textwrap.fill(" ".join(text.split()), width=width, initial_indent=head,
                         subsequent_indent=" " * len(head), break_on_hyphens=False)  # fmt: skip


def _announce(p: Plan, done: int, where: str) -> None:
    g = p.grid
    _say(f"zswarm reproduce: grid {g.name} ({g.fingerprint()}), T = {g.steps:,}, k in {list(g.ks)}")
    for name, n in p.by_experiment.items():
        _say(f"  {name:<9} {n:>5} runs ({g.seeds_for(name)} seeds per point)")
    _say(
        f"  {len(p.runs)} distinct simulations (shared points run once), {done} already done, "
        f"{len(p.runs) - done} to run on {where}"
    )


SENSITIVITY_LATENCY_S = (0.0, 0.25, 0.75, 2.0)
SENSITIVITY_TURN_DEG_S = (20.0, 40.0, 160.0, 360.0)
SENSITIVITY_START_M = (1.0, 1.5, 2.0, 2.5)
SENSITIVITY_ARENA_M = (3.0, 4.0, 6.0, 8.0)  # the arena is not in the paper
BIG_RUNS = 100
BIG_ARENA_M = (3.0, 8.0)  # the arenas also run at BIG_RUNS (the extremes: the full reproduction's time)


def sensitivity_variants(setup: robots.RobotSetup, big: bool) -> list[tuple[str, robots.RobotSetup]]:
    """Table 1 under other loop latencies, turn rates, target starts, arena
    sizes, the strategy's lengths kept in rho and a target that coasts from
    the start (and, if `big`, the chosen setup and the arenas of BIG_ARENA_M
    at BIG_RUNS runs), for the report. Each row changes one thing from the
    chosen setup."""
    variants: list[tuple[str, robots.RobotSetup]] = [("chosen setup", setup)]
    variants += [(f"latency {s:g} s", replace(setup, latency_s=s)) for s in SENSITIVITY_LATENCY_S]
    variants += [(f"turn {tr:g} °/s", replace(setup, turn_rate_deg_s=tr)) for tr in SENSITIVITY_TURN_DEG_S]
    variants += [
        (f"target starts {d:g} m out", replace(setup, target_start_m=d)) for d in SENSITIVITY_START_M
    ]
    arenas = [
        (f"arena {a:g} m", replace(setup, arena_m=a)) for a in SENSITIVITY_ARENA_M if a != setup.arena_m
    ]
    variants += arenas
    variants += [
        ("lengths kept in rho (a_R,max = 12 rho)", replace(setup, length_scale="rho")),
        ("evasive target coasts from t = 0", replace(setup, target_before_contact="coast")),
    ]
    if big:
        variants.append((f"chosen setup, {BIG_RUNS} runs", replace(setup, runs=BIG_RUNS)))
        variants += [
            (f"{label}, {BIG_RUNS} runs", replace(st, runs=BIG_RUNS))
            for label, st in arenas
            if st.arena_m in BIG_ARENA_M
        ]
    return variants


def robot_experiments(
    setup: robots.RobotSetup, base_seed: int, sensitive: bool, big: bool, workers: int | None, progress: bool
) -> tuple[robots.RobotExperiment, Sensitivity | None]:
    """The robot experiment and, if `sensitive`, the sensitivity table, all runs over local processes.

    The table's first row is the chosen setup itself, the same runs as the
    experiment, so they run once.
    """
    variants = sensitivity_variants(setup, big) if sensitive else [("chosen setup", setup)]
    total = 2 * sum(st.runs for _, st in variants)
    bar = Progress(total, label="robot runs") if progress else None
    with closing(executors.LocalPool(workers)) as pool:
        exps = robots.experiments([st for _, st in variants], base_seed, pool, bar.advance if bar else None)
    sens = (
        Sensitivity([(label, st, e) for (label, st), e in zip(variants, exps, strict=True)])
        if sensitive
        else None
    )
    return exps[0], sens


def requested_variants(args: argparse.Namespace) -> list[Variant]:
    """The variants asked for, in VARIANTS' order; an option brings "defaults"
    (SPEC's defaults on the options' grid, the column it is compared with)."""
    names = set(args.variant or [])
    if "all" in names:
        return list(VARIANTS.values())
    if any(VARIANTS[n].options for n in names):
        names.add("defaults")
    return [v for v in VARIANTS.values() if v.name in names]


def variant_base(args: argparse.Namespace, grid: Grid) -> Grid:
    """The grid the option variants run on (plan.VARIANT_GRID, or its quick form), with
    the base seed of this reproduction."""
    return replace(VARIANT_QUICK if args.quick else VARIANT_GRID, base_seed=grid.base_seed)


def _stored(p: Plan, grid: Grid, done: dict[str, dict[str, Any]]) -> tuple[Plan, list[dict[str, Any]]]:
    """The results of a plan and its refinement already in the store."""
    records = [done[run_key(r.params)] for r in p.runs if run_key(r.params) in done]
    p = replace(p, refined=refinement(grid, Table.from_records(records)))
    records += [done[run_key(r.params)] for r in p.refined if run_key(r.params) in done]
    return p, records


def _complete(p: Plan, records: list[dict[str, Any]]) -> bool:
    """Every run of the plan and of its refinement has a result (the refinement
    is whole once the first stage is)."""
    return len(records) == len(p.runs) + len(p.refined)


def _sweep(
    p: Plan, grid: Grid, results_path: Path, executor: Any, quiet: bool, done: dict[str, dict[str, Any]]
) -> tuple[Plan, list[dict[str, Any]], int]:
    """Run a plan, then its second stage (plan.refinement); (the plan with it, every result, runs made)."""
    ran = sum(run_key(r.params) not in done for r in p.runs)
    records = run_sweep(p.runs, results_path, progress=not quiet, executor=executor)
    # The second stage: where the first stage's optima lie (plan.refinement).
    p = replace(p, refined=refinement(grid, Table.from_records(records)))
    more = [r for r in p.refined if run_key(r.params) not in done]
    _say(
        f"  refinement: {len(p.refined)} runs at the integer k around the optima of "
        f"{len(kstar_curves(grid))} k curves, {len(more)} to run"
    )
    records += run_sweep(p.refined, results_path, progress=not quiet, executor=executor)
    return p, records, ran + len(more)


def run(args: argparse.Namespace) -> int:
    grid = grid_from_args(args)
    setup = robot_setup(args, grid)
    if args.workers is not None and args.workers < 1:
        raise ParamError(f"workers={args.workers} is not allowed: at least 1")
    _refuse_dirty(args)  # before the runs, not after half an hour of them
    out = Path(args.out) if args.out else Path("results") / ("quick" if args.quick else "paper")
    out.mkdir(parents=True, exist_ok=True)
    results_path, sessions_path = out / "runs.jsonl", out / "sessions.jsonl"
    p = plan(grid)
    asked = requested_variants(args)
    vbase = variant_base(args, grid)
    # Every option variant the report can show: those asked for, and (so a
    # rebuilt report keeps them) those whose runs are all in the store.
    optional = [v for v in VARIANTS.values() if v.simulated]
    vplans = {v.name: plan(variant_grid(v, vbase)) for v in optional}
    started = time.time()
    done = load_done(results_path)
    n_done = sum(run_key(r.params) in done for r in p.runs)
    todo = [r for r in p.runs if run_key(r.params) not in done]
    vrecords: dict[str, list[dict[str, Any]]] = {}
    if args.report_only:
        _announce(p, n_done, "nothing (--report-only)")
        p, records = _stored(p, grid, done)
        where = ""
        ran = 0
    else:
        # Connected (and the workers' code checked) before anything runs.
        with closing(executors.connect(args.dask, args.workers)) as executor:
            vtodo = [
                r for v in asked if v.simulated for r in vplans[v.name].runs if run_key(r.params) not in done
            ]
            workers = max(1, min(executor.slots, len(todo) + len(vtodo) or 1))
            where = executor.describe() if args.dask else ""
            _announce(p, n_done, where or f"{workers} worker(s)")
            if todo or vtodo:
                eta = _clock(estimate_s(todo + vtodo, workers, calibrate()))
                n_var = len([v for v in asked if v.simulated])
                _say(
                    f"  estimated {eta} for the simulations ({len(vtodo)} of them for {n_var} variants; "
                    "measured on this machine now), and the refinement around the optima after them"
                )
            try:
                p, records, ran = _sweep(p, grid, results_path, executor, args.quiet, done)
                for v in asked:
                    if v.simulated:
                        _say(f"variant {v.name}: {v.what}")
                        vg = variant_grid(v, vbase)
                        vstart = time.time()
                        vp, vrecords[v.name], vran = _sweep(vplans[v.name], vg, results_path, executor,
                                                             args.quiet, done)  # fmt: skip
                        vplans[v.name] = vp
                        _log_session(sessions_path, vg.fingerprint(), vstart, vran, interrupted=False)
            except (KeyboardInterrupt, executors.ClusterError) as exc:
                all_runs = [r for pl in (p, *vplans.values()) for r in pl.runs + pl.refined]
                stored = load_done(results_path)
                saved = sum(run_key(r.params) in stored for r in all_runs)
                before = sum(run_key(r.params) in done for r in all_runs)
                _log_session(sessions_path, grid.fingerprint(), started, saved - before, interrupted=True)
                if isinstance(exc, executors.ClusterError):
                    raise  # its message says what failed; the cli prints it
                _say(
                    f"\ninterrupted: {saved} of {len(all_runs)} runs are saved in {results_path}; "
                    "run the same command again to resume"
                )
                return 130
        done = load_done(results_path)
    for v in optional:
        if v.name not in vrecords:
            vplans[v.name], recs = _stored(vplans[v.name], variant_grid(v, vbase), done)
            if _complete(vplans[v.name], recs):
                vrecords[v.name] = recs
    shown = [
        v
        for v in VARIANTS.values()
        if v.name in vrecords or (v.moderate_m is not None and (asked or vrecords))
    ]
    variants = [(v, vplans.get(v.name), vrecords.get(v.name)) for v in shown]
    return _finish(args, grid, setup, p, records, out, started, ran, where, variants)


Variants = list[tuple[Variant, Plan | None, list[dict[str, Any]] | None]]


def variant_outcomes(
    args: argparse.Namespace,
    setup: robots.RobotSetup,
    grid: Grid,
    table: Table,
    outcome: claims.RobotOutcome | None,
    variants: Variants,
) -> list[VariantOutcome]:
    """The verdicts under each variant: a reading on this report's runs, an
    option on its own grid's, with claim 10 from robot runs under the option
    (the same seeds as this report's; not evaluated where the robots cannot
    take it, Variant.robots)."""
    out = []
    for v, vp, recs in variants:
        if v.moderate_m is not None:
            out.append(VariantOutcome(v, claims.evaluate(table, grid, outcome, moderate_m=v.moderate_m)))
            continue
        if vp is None or recs is None:
            continue
        robot = None
        opts = tuple((k, x) for k, x in v.options if k not in robots.SETUP_DECIDES)
        if v.robots and setup.runs >= 2:
            _say(f"robot experiment under {v.name} ...")
            ex = robots.experiments([replace(setup, options=opts)], grid.base_seed, None)[0]
            if ex.paired is not None:
                robot = claims.RobotOutcome(ex.percent(True), ex.percent(False), ex.paired.p)
        vs = claims.evaluate(Table.from_records(recs), vp.grid, robot)
        if not v.robots:  # say why claim 10 has no verdict here
            vs = [
                replace(x, note=f"the robots cannot run {', '.join(f'{k} = {y}' for k, y in v.options)}")
                if x.number == 10
                else x
                for x in vs
            ]
        out.append(VariantOutcome(v, vs, vp.grid, len(recs)))
    return out


def _finish(
    args: argparse.Namespace,
    grid: Grid,
    setup: robots.RobotSetup,
    p: Plan,
    records: list[dict[str, Any]],
    out: Path,
    started: float,
    ran: int,
    where: str = "",
    variants: Variants | None = None,
) -> int:
    commit, dirty = code_state()
    if dirty and not args.allow_dirty:  # the code changed while the runs ran
        _log_session(out / "sessions.jsonl", grid.fingerprint(), started, ran, interrupted=False)
        _say(f"not writing the report: {commit}; commit, then run again with --report-only")
        return 1
    table = Table.from_records(records)
    exp = sens = None
    if setup.runs > 0:
        sensitive = not args.no_sensitivity and setup.runs >= 2
        _say(
            f"robot experiment: {setup.runs} runs with and {setup.runs} without memory"
            + (", and the sensitivity table" if sensitive else "")
            + " ..."
        )
        exp, sens = robot_experiments(
            setup, grid.base_seed, sensitive, not args.quick, args.workers, not args.quiet
        )
        _say("  " + robots.summary_line(exp))
    outcome = None
    if exp is not None and exp.paired is not None:
        outcome = claims.RobotOutcome(exp.percent(True), exp.percent(False), exp.paired.p)
    _say("judging the claims (t intervals) ...")
    verdicts = claims.evaluate(table, grid, outcome)
    outcomes = variant_outcomes(args, setup, grid, table, outcome, variants or [])

    figures = None
    if plots.available():
        figures = plots.draw_all(table, grid, exp, out / "figures",
                                 on_figure=lambda q, n, name: _say(f"figure {q}/{n}: {name}"))  # fmt: skip
        note = f"{len(figures)} PNG files in `figures/` (matplotlib)"
    else:
        note = (
            "**not drawn: matplotlib is not installed** (`pip install zswarm[plots]`); "
            "the data tables below are complete"
        )
        _say("matplotlib is not installed: the report has tables but no images (pip install zswarm[plots])")
    write_csv(out / "data" / "runs.csv", records)

    _log_session(out / "sessions.jsonl", grid.fingerprint(), started, ran, interrupted=False)
    sessions = _sessions(out / "sessions.jsonl", grid.fingerprint())
    info = RunInfo(
        command=explicit_command(args, out),
        started=sessions[0]["started"] if sessions else "?",
        wall_s=sum(float(s["wall_s"]) for s in sessions),
        sessions=len(sessions),
        compute_s=sum(float(r["wall_s"]) for r in records),
        done=len(records),
        total=len(p.runs) + len(p.refined),
        machine=f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}, load average {_loads(sessions)} at the end of each session"
        + (f"; this session's simulations ran on {where}" if where else ""),
        commit=commit,
        dirty=dirty,
    )
    report = out / "REPRODUCTION.md"
    report.write_text(render(p, table, verdicts, exp, sens, figures, note, info, outcomes))
    for v in verdicts:
        _say(claim_line(v.number, v.status, v.note or v.seen))
    _say(f"report: {report}  (wall {_clock(info.wall_s)} over {info.sessions} session(s))")
    return 0
