"""Coverage of the reproduction's intervals: a simulation study of the report's own procedure.

A world whose truth is known: every grid point of the reproduction's plan
has a true mean and standard deviation of Xi and of Theta over seeds, taken
from a stored reproduction (`--from`, default results/paper/runs.jsonl; the
integer k of the refinement, which it may not hold, are interpolated in
log k between its grid points). Each replicate of the study draws every run
of the plan from that world (normal, or `--model t5`: Student t with 5
degrees of freedom scaled to the same sd, for heavier tails than the
seeds show), runs the plan's second stage on those draws as the
reproduction does (`plan.refinement`), and judges every claim with the
report's code (`claims.evaluate`). A check's interval *covers* when it
holds the same statistic computed from the true means (with the choices,
such as the cell of highest Xi, the sample made). k* of every refined
curve (`claims.kstar_estimate`) is counted as well.

Every interval is computed twice from the same draws: the t interval the
report uses (`stats.t_interval`) and the percentile bootstrap it used
before (`stats.percentile_interval`), so the table shows both.

The table goes to stdout and, with the machine, the commit and the command,
to results/bench/coverage.md and coverage.json (tools/benchlog.py; `--out
DIR` writes elsewhere, `--no-save` nowhere). docs/reproduction.md quotes it.

Usage: python tools/interval_coverage.py [--replicates 400] [--workers 2] [--model normal|t5]
       [--grid full|quick]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import re
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import benchlog
import numpy as np

from zswarm.repro import claims
from zswarm.repro.data import Key, Table
from zswarm.repro.plan import PRESETS, Grid, kstar_curves, plan, refinement
from zswarm.repro.stats import Estimate, percentile_interval
from zswarm.sim.sweep import Run

GOAL = 0.94  # coverage a nominal 95 % interval must reach (issue: at least 94 %)
LEVEL = claims.CONFIDENCE
MODELS = ("normal", "t5")


class Truth:
    """The true mean and sd of Xi and Theta at any point of the plan."""

    def __init__(self, table: Table) -> None:
        self.cells: dict[Key, tuple[float, float, float, float]] = {}
        for key, c in table.cells.items():
            if len(c.xi) >= 2:
                self.cells[key] = (c.xi_s.mean, c.xi_s.sd, c.theta_s.mean, c.theta_s.sd)

    def at(self, key: Key) -> tuple[float, float, float, float]:
        if key in self.cells:
            return self.cells[key]
        # A refined k: quadratic in log k through the three nearest grid k of the curve
        # for the means, linear between the two around it for the sds.
        policy, v, j, m, k = key
        ks = sorted(kk for (p, vv, jj, mm, kk) in self.cells if (p, vv, jj, mm) == (policy, v, j, m))
        if len(ks) < 3:
            raise KeyError(f"the stored results lack the k curve of {key}")
        u = math.log(k)
        near = sorted(ks, key=lambda kk: abs(math.log(kk) - u))[:3]
        vals = np.array([self.cells[(policy, v, j, m, kk)] for kk in near])
        us = np.log(np.array(near, dtype=float))
        mean_xi = float(np.polyval(np.polyfit(us, vals[:, 0], 2), u))
        mean_th = float(np.polyval(np.polyfit(us, vals[:, 2], 2), u))
        lo = max(kk for kk in ks if kk < k)
        hi = min(kk for kk in ks if kk > k)
        w = (u - math.log(lo)) / (math.log(hi) - math.log(lo))
        a, b = self.cells[(policy, v, j, m, lo)], self.cells[(policy, v, j, m, hi)]
        sd_xi = (1 - w) * a[1] + w * b[1]
        sd_th = (1 - w) * a[3] + w * b[3]
        self.cells[key] = (mean_xi, sd_xi, mean_th, sd_th)
        return self.cells[key]


def _noise(rng: np.random.Generator, model: str, size: int) -> np.ndarray:
    if model == "normal":
        return rng.standard_normal(size)
    out: np.ndarray = rng.standard_t(5, size) / math.sqrt(5 / 3)  # unit variance
    return out


def draw(truth: Truth, runs: list[Run], rng: np.random.Generator, model: str) -> list[dict[str, Any]]:
    """One simulated result for each run: its point's truth plus noise."""
    out = []
    e = _noise(rng, model, 2 * len(runs)).reshape(-1, 2)
    for run, (ex, et) in zip(runs, e, strict=True):
        p = run.params
        mx, sx, mt, st = truth.at((p.policy, float(p.v_target), p.n_targets, p.memory, p.k))
        out.append({"params": p.to_dict(), "seed": p.seed, "xi": mx + sx * ex, "theta": mt + st * et})
    return out


def _estimates(d: claims.Draws, grid: Grid, percentile: bool) -> list[tuple[str, Estimate]]:
    """(name, estimate) of every check and of every refined curve's k*."""
    if percentile:
        d.estimate = lambda rows, fewest=False: percentile_interval(rows, LEVEL, d.n_boot)  # type: ignore[method-assign]
    out = []
    for v in claims.evaluate(d.table, grid, None, draws=d):
        for c in v.checks:
            assert c.estimate is not None
            out.append((f"claim {v.number}: {_name(c.what)}", c.estimate))
    for (policy, vo, j, m), _ in kstar_curves(grid).items():
        try:
            est = claims.kstar_estimate(d, policy, vo, j, m, grid.ks)
        except claims.Missing:
            continue
        out.append((f"k*: {policy} J={j} M={m}", est))
    return out


def replicate(job: tuple[Truth, Grid, int, int, str, int]) -> list[tuple[str, float, bool, bool, bool]]:
    """One replicate: (name, truth, t covers, percentile covers, t verdict wrong) of every estimate."""
    truth, grid, seed, r, model, n_boot = job
    rng = np.random.default_rng([seed, r])
    base = plan(grid).runs
    records = draw(truth, base, rng, model)
    extra = refinement(grid, Table.from_records(records))
    records += draw(truth, extra, rng, model)
    table = Table.from_records(records)
    sample = claims.Draws(table, n_boot=n_boot, seed=r)
    t_est = _estimates(sample, grid, percentile=False)
    p_est = _estimates(claims.Draws(table, n_boot=n_boot, seed=r), grid, percentile=True)
    true_table = Table.from_records(
        {"params": {"policy": k[0], "v_target": k[1], "n_targets": k[2], "memory": k[3], "k": k[4]},
         "seed": 0, "xi": truth.at(k)[0], "theta": truth.at(k)[2]}
        for k in table.cells
    )  # fmt: skip
    exact = claims.Draws(true_table, n_boot=0)
    exact.chooser = sample  # the true statistic, with the choices this sample made
    true_est = _estimates(exact, grid, percentile=False)
    out = []
    for (name, te), (pname, pe), (tname, tv) in zip(t_est, p_est, true_est, strict=True):
        assert name == pname == tname, (name, pname, tname)
        out.append((name, tv.value, te.covers(tv.value), pe.covers(tv.value), te.known))
    return out


def _name(text: str) -> str:
    """An estimate's name without what a sample chose (a cell, an M): the same over replicates."""
    return re.sub(r" \([^)]*\)", "", text)


def _group(name: str) -> str:
    return name.split(":", 1)[0]


def run_study(
    truth: Truth, grid: Grid, replicates: int, workers: int, model: str, n_boot: int, seed: int
) -> dict[str, dict[str, list[bool]]]:
    """name -> {"t": [...], "percentile": [...]} coverage outcomes over replicates."""
    jobs = [(truth, grid, seed, r, model, n_boot) for r in range(replicates)]
    got: dict[str, dict[str, list[bool]]] = defaultdict(lambda: {"t": [], "percentile": []})
    start = time.monotonic()

    def results() -> Iterator[list[tuple[str, float, bool, bool, bool]]]:
        if workers <= 1:
            yield from map(replicate, jobs)
            return
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            yield from pool.imap_unordered(replicate, jobs)

    for i, rows in enumerate(results(), 1):
        for name, _, t_ok, p_ok, _ in rows:
            got[name]["t"].append(t_ok)
            got[name]["percentile"].append(p_ok)
        if i % 20 == 0 or i == replicates:
            print(f"  {i}/{replicates} replicates, {time.monotonic() - start:.0f} s", file=sys.stderr)
    return dict(got)


def summarise(got: dict[str, dict[str, list[bool]]]) -> tuple[list[list[str]], dict[str, Any]]:
    """Rows by claim (and k*), overall last, and the figures behind them."""
    groups: dict[str, list[str]] = defaultdict(list)
    for name in got:
        groups[_group(name)].append(name)
    rows = [
        ["group", "estimates", "t interval (report)", "worst estimate, t", "percentile bootstrap (before)"]
    ]
    data: dict[str, Any] = {"groups": {}, "estimates": {}}

    def cov(names: list[str], method: str) -> float:
        xs = [x for n in names for x in got[n][method]]
        return sum(xs) / len(xs)

    def order(g: str) -> tuple[int, int]:
        head, _, num = g.partition(" ")
        return (1, 0) if head == "k*" else (0, int(num) if num.isdigit() else 0)

    for g in sorted(groups, key=order):
        names = groups[g]
        worst = min(names, key=lambda n: cov([n], "t"))
        rows.append([g, str(len(names)), f"{100 * cov(names, 't'):.1f} %",
                     f"{100 * cov([worst], 't'):.1f} % ({worst.split(': ', 1)[1]})",
                     f"{100 * cov(names, 'percentile'):.1f} %"])  # fmt: skip
        data["groups"][g] = {"estimates": len(names), "t": cov(names, "t"),
                             "percentile": cov(names, "percentile"),
                             "worst_t": cov([worst], "t"), "worst": worst}  # fmt: skip
    every = list(got)
    overall_t, overall_p = cov(every, "t"), cov(every, "percentile")
    low = sorted(every, key=lambda n: cov([n], "t"))
    rows.append(["**all**", str(len(every)), f"**{100 * overall_t:.1f} %**",
                 f"{100 * cov([low[0]], 't'):.1f} % ({low[0]})", f"{100 * overall_p:.1f} %"])  # fmt: skip
    data["overall"] = {"t": overall_t, "percentile": overall_p, "goal": GOAL, "met": overall_t >= GOAL}
    for n in every:
        data["estimates"][n] = {"t": cov([n], "t"), "percentile": cov([n], "percentile")}
    return rows, data


NOTES = """\
Each replicate draws every run of the plan from a world whose means and sds are
a stored reproduction's, runs the second stage (the integer k around each
optimum), and judges every claim with the report's code; an interval covers
when it holds the statistic of the true means. *t interval*: what the report
uses (bootstrap standard error, Welch-Satterthwaite degrees of freedom over the
points each statistic depends on). *percentile bootstrap*: the interval the
report used before, from the same draws. Groups are the claims' checks and the
k* of every refined curve; *worst estimate* is the one check (or k*) of the
group with the lowest coverage. With R replicates a coverage of 95 % is known
to about 2.2/sqrt(R) percentage points (one estimate) and much better over a
group. docs/reproduction.md, "How each claim is judged", says how the report uses it.
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--from", dest="source", default="results/paper/runs.jsonl",
                    help="stored results the world's means and sds are taken from")  # fmt: skip
    ap.add_argument("--grid", choices=sorted(PRESETS), default="full", help="the plan studied")
    ap.add_argument("--replicates", type=int, default=400)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--model", choices=MODELS, default="normal")
    ap.add_argument("--n-boot", type=int, default=claims.N_BOOT, help="bootstrap resamples (the report's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="directory of the results (default results/bench)")
    ap.add_argument("--no-save", action="store_true")
    args = ap.parse_args(argv)
    if args.replicates < 1 or args.workers < 1:
        ap.error("--replicates and --workers must be at least 1")
    source = Path(args.source)
    try:
        records = [json.loads(line) for line in source.read_text().splitlines() if line.strip()]
    except (OSError, ValueError) as exc:
        ap.error(f"--from {source}: {exc}")
    truth = Truth(Table.from_records(records))
    grid = PRESETS[args.grid]
    start = time.monotonic()
    print(f"coverage study: {args.replicates} replicates of the {grid.name} plan, {args.model} seeds, "
          f"world from {source}", file=sys.stderr)  # fmt: skip
    got = run_study(truth, grid, args.replicates, args.workers, args.model, args.n_boot, args.seed)
    rows, data = summarise(got)
    data.update(replicates=args.replicates, model=args.model, grid=grid.name, source=str(source),
                n_boot=args.n_boot, seconds=time.monotonic() - start,
                seeds={e: grid.seeds_for(e) for e in ("speed", "targets", "memory", "memory_k")})  # fmt: skip
    table = benchlog.markdown_table(rows)
    print(table)
    ok = data["overall"]["met"]
    print(f"overall coverage of the t intervals {100 * data['overall']['t']:.1f} % "
          f"({'meets' if ok else 'misses'} the goal of {100 * GOAL:.0f} %)")  # fmt: skip
    if not args.no_save:
        name = (
            "coverage"
            if args.model == "normal" and args.grid == "full"
            else f"coverage-{args.grid}-{args.model}"
        )
        title = "Coverage of the reproduction's 95 % intervals"
        md, js = benchlog.write_results(name, table, data, title=title, notes=NOTES, out_dir=args.out)
        print(f"written: {md}, {js}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
