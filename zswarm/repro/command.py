"""`zswarm reproduce`: run the paper's experiments, judge its claims, write REPRODUCTION.md.

Driver only: the grid is `plan`'s, the runs go through the simulator's
resumable sweep (`zswarm.sim.sweep.run_sweep`, every core, results appended
to OUT/runs.jsonl as each ends, on local processes or with --dask on a Dask
cluster), and the report is `report`'s. Ctrl-C stops
cleanly; running the same command again resumes where it stopped. Wall time
is summed over the sessions of one grid (OUT/sessions.jsonl), so a resumed
reproduction still reports its whole cost.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from contextlib import closing
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from zswarm.params import ParamError, Params
from zswarm.repro import claims, plots, robots
from zswarm.repro.data import Table
from zswarm.repro.plan import PRESETS, Grid, Plan, plan
from zswarm.repro.report import RunInfo, Sensitivity, render, write_csv
from zswarm.sim import executors
from zswarm.sim.sweep import Progress, load_done, run_key, run_sweep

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
    if args.no_sensitivity:
        parts.append("--no-sensitivity")
    if args.allow_dirty:
        parts.append("--allow-dirty")
    parts.append(f"--out {out}")
    return " ".join(parts)


def calibrate() -> tuple[float, float]:
    """Seconds per step of one N = 50 run at k = 2 and at k = 20, measured now on this machine."""
    from zswarm.sim.runner import run_one

    steps = 4000
    return tuple(run_one(Params(k=k, steps=steps)).wall_s / steps for k in (2, 20))  # type: ignore[return-value]


def estimate_s(todo: list[Any], workers: int, per_step: tuple[float, float]) -> float:
    # The k-nearest search dominates and grows with k up to about 20, then
    # flattens (measured); interpolate between the two calibration points.
    def cost(p: Params) -> float:
        w = min(max((p.k - 2) / 18, 0.0), 1.0)
        return p.steps * (per_step[0] + w * (per_step[1] - per_step[0])) * p.n_agents / 50

    return sum(cost(r.params) for r in todo) / max(1, workers)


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


def sensitivity_variants(setup: robots.RobotSetup, big: bool) -> list[tuple[str, robots.RobotSetup]]:
    """Table 1 under other loop latencies, turn rates and target starts (and more runs), for the report."""
    variants: list[tuple[str, robots.RobotSetup]] = [("chosen setup", setup)]
    variants += [(f"latency {s:g} s", replace(setup, latency_s=s)) for s in SENSITIVITY_LATENCY_S]
    variants += [(f"turn {tr:g} °/s", replace(setup, turn_rate_deg_s=tr)) for tr in SENSITIVITY_TURN_DEG_S]
    variants += [
        (f"target starts {d:g} m out", replace(setup, target_start_m=d)) for d in SENSITIVITY_START_M
    ]
    if big:
        variants.append(("chosen setup, 100 runs", replace(setup, runs=100)))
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
    started = time.time()
    done = load_done(results_path)
    n_done = sum(run_key(r.params) in done for r in p.runs)
    todo = [r for r in p.runs if run_key(r.params) not in done]
    if args.report_only:
        _announce(p, n_done, "nothing (--report-only)")
        records = [done[run_key(r.params)] for r in p.runs if run_key(r.params) in done]
        where = ""
    else:
        # Connected (and the workers' code checked) before anything runs.
        with closing(executors.connect(args.dask, args.workers)) as executor:
            workers = max(1, min(executor.slots, len(todo) or 1))
            where = executor.describe() if args.dask else ""
            _announce(p, n_done, where or f"{workers} worker(s)")
            if todo:
                _say(
                    f"  estimated {_clock(estimate_s(todo, workers, calibrate()))} for the simulations "
                    "(measured on this machine now)"
                )
            try:
                records = run_sweep(p.runs, results_path, progress=not args.quiet, executor=executor)
            except (KeyboardInterrupt, executors.ClusterError) as exc:
                saved = sum(run_key(r.params) in load_done(results_path) for r in p.runs)
                _log_session(sessions_path, grid.fingerprint(), started, saved - n_done, interrupted=True)
                if isinstance(exc, executors.ClusterError):
                    raise  # its message says what failed; the cli prints it
                _say(
                    f"\ninterrupted: {saved} of {len(p.runs)} runs are saved in {results_path}; "
                    "run the same command again to resume"
                )
                return 130
    ran = len(todo) if not args.report_only else 0
    return _finish(args, grid, setup, p, records, out, started, ran, where)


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
    if exp is not None and exp.welch is not None:
        outcome = claims.RobotOutcome(exp.percent(True), exp.percent(False), exp.welch.p)
    verdicts = claims.evaluate(table, grid, outcome)

    figures = None
    if plots.available():
        figures = plots.draw_all(table, grid, exp, out / "figures")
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
        total=len(p.runs),
        machine=f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}, load average {_loads(sessions)} at the end of each session"
        + (f"; this session's simulations ran on {where}" if where else ""),
        commit=commit,
        dirty=dirty,
    )
    report = out / "REPRODUCTION.md"
    report.write_text(render(p, table, verdicts, exp, sens, figures, note, info))
    for v in verdicts:
        _say(f"claim {v.number:>2}: {v.status:<13} {v.note or v.seen}"[:220])
    _say(f"report: {report}  (wall {_clock(info.wall_s)} over {info.sessions} session(s))")
    return 0
