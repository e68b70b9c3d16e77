"""`zswarm compare`: Xi and Theta of several strategies on the same seeds and settings (docs/strategy.md).

This module owns the comparison: one run per strategy and seed, every
strategy on the same seeds (so the runs pair by seed), with the settings
of the parameter flags; each strategy's mean Xi and Theta with a Student t
interval over the seeds, and its paired difference from the first strategy
(the paper's by default). The runs are a sweep's (`zswarm.sim.sweep`): the
paper's strategy in the numba engine, any other in the reference driver,
on every core, resumable with `--out`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zswarm.core import strategy
from zswarm.core.seeds import derive_seed
from zswarm.params import ParamError, Params, add_param_arguments, params_from_args
from zswarm.repro.stats import Summary, summarise
from zswarm.sim import executors
from zswarm.sim import sweep as sweeping

DEFAULT_STRATEGIES = ("paper", "cmommt", "levy")
# A comparison's length when neither --steps nor --config says: the reference
# driver steps a strategy in Python, so the simulator's T = 100,000 would take hours.
DEFAULT_STEPS = 2000
DEFAULT_SEEDS = 5


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--strategies", default=",".join(DEFAULT_STRATEGIES), metavar="A,B,...",
        help="the strategies, comma-separated: shipped names or module:attr of plug-ins; the first is the"
        f" one the others are compared with (default {','.join(DEFAULT_STRATEGIES)})",
    )  # fmt: skip
    parser.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, help="runs per strategy, the same seeds"
                        f" for every strategy (default {DEFAULT_SEEDS})")  # fmt: skip
    parser.add_argument("--level", type=float, default=0.95, help="confidence level of the intervals")
    parser.add_argument("--out", metavar="FILE", help="keep the runs in this results file (resumed if there)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_param_arguments(parser)


@dataclass(frozen=True)
class Interval:
    """A mean with its interval (nan below two values)."""

    mean: float
    lo: float
    hi: float
    sd: float
    n: int

    @classmethod
    def of(cls, values: Sequence[float], level: float, bounded: bool = False) -> Interval:
        """The t interval of the mean; `bounded`: of a fraction, so clipped to [0, 1]."""
        s: Summary = summarise(values)
        h = s.half_width(level)
        lo, hi = s.mean - h, s.mean + h
        if bounded:
            lo, hi = max(lo, 0.0), min(hi, 1.0)
        return cls(s.mean, lo, hi, s.sd, s.n)

    def text(self, digits: int = 3, signed: bool = False) -> str:
        sign = "+" if signed else ""
        if math.isnan(self.lo):
            return f"{self.mean:{sign}.{digits}f}"
        return f"{self.mean:{sign}.{digits}f} [{self.lo:{sign}.{digits}f}, {self.hi:{sign}.{digits}f}]"

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "lo": _num(self.lo), "hi": _num(self.hi), "sd": self.sd, "n": self.n}


def _num(x: float) -> float | None:
    return None if math.isnan(x) else x


@dataclass(frozen=True)
class Row:
    """One strategy's runs and their figures."""

    name: str
    engine: str
    runs: list[dict[str, Any]]  # in seed order
    xi: Interval
    theta: Interval
    xi_diff: Interval | None  # minus the first strategy's, paired by seed
    theta_diff: Interval | None


def strategies_of(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",")]
    if not all(names):
        raise ParamError(f"--strategies={text!r}: an empty name; give names separated by commas")
    if len(set(names)) != len(names):
        raise ParamError(f"--strategies={text!r}: a strategy is named twice")
    for name in names:
        Params(strategy=name)  # the name's form
        strategy.load(name)  # and the plug-in's module, here first
    return names


def runs_of(base: Params, names: Sequence[str], seeds: int) -> list[sweeping.Run]:
    """Every strategy on the same `seeds` seeds (derived from the base seed, not from the strategy)."""
    if seeds < 1:
        raise ParamError(f"--seeds={seeds} is not allowed: at least 1")
    seed_list = [derive_seed(base.seed, {}, r) for r in range(seeds)]
    return [
        sweeping.Run(base.replace(strategy=name, seed=seed), {"strategy": name}, r)
        for name in names
        for r, seed in enumerate(seed_list)
    ]


def table(names: Sequence[str], results: Sequence[dict[str, Any]], level: float) -> list[Row]:
    by_name: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
    for rec in results:
        by_name[rec["params"]["strategy"]].append(rec)
    for recs in by_name.values():
        recs.sort(key=lambda rec: rec["replicate"])
    first = by_name[names[0]]
    rows = []
    for i, name in enumerate(names):
        recs = by_name[name]
        xi, theta = [r["xi"] for r in recs], [r["theta"] for r in recs]
        diffs = None
        if i > 0:
            diffs = (
                Interval.of([a - b for a, b in zip(xi, [r["xi"] for r in first], strict=True)], level),
                Interval.of([a - b for a, b in zip(theta, [r["theta"] for r in first], strict=True)], level),
            )
        rows.append(Row(name, recs[0].get("engine", "numba"), recs, Interval.of(xi, level, bounded=True),
                        Interval.of(theta, level, bounded=True), *(diffs or (None, None))))  # fmt: skip
    return rows


def settings_text(base: Params, seeds: int) -> str:
    """The settings the strategies share: N, T, the seeds, and every parameter not at its default."""
    default = Params(n_agents=base.n_agents, k=min(Params().k, base.n_agents - 1)).to_dict()
    ours = base.to_dict()
    shown = [f"{k}={v}" for k, v in ours.items() if k not in ("n_agents", "steps", "seed", "strategy")
             and v != default[k]]  # fmt: skip
    head = f"N = {base.n_agents}, T = {base.steps:,}, {seeds} seed(s) (the same for every strategy)"
    return head + (f"; {', '.join(shown)}" if shown else "; every other parameter at its default")


def print_table(rows: Sequence[Row], base: Params, seeds: int, level: float) -> None:
    pct = f"{level * 100:g} %"
    print(f"zswarm compare: {settings_text(base, seeds)}")
    first = rows[0].name
    head = ["strategy", "engine", f"Xi [{pct}]", f"Theta [{pct}]", f"Xi - {first} [paired]",
            f"Theta - {first} [paired]"]  # fmt: skip
    body = [
        [r.name, r.engine, r.xi.text(), r.theta.text(), r.xi_diff.text(signed=True) if r.xi_diff else "-",
         r.theta_diff.text(signed=True) if r.theta_diff else "-"]
        for r in rows
    ]  # fmt: skip
    widths = [max(len(line[c]) for line in [head, *body]) for c in range(len(head))]
    for line in [head, *body]:
        print("  ".join(cell.ljust(w) for cell, w in zip(line, widths, strict=True)).rstrip())
    print(f"intervals: Student t over the {seeds} seeds (Xi and Theta clipped to [0, 1]); a paired difference"
          f" subtracts {first}'s run of the same seed (the same starts of agents and targets, the same"
          " waypoint draws)")  # fmt: skip


def to_json(rows: Sequence[Row], base: Params, seeds: int, level: float) -> dict[str, Any]:
    settings = {k: v for k, v in base.to_dict().items() if k not in ("strategy", "seed")}
    return {
        "settings": settings, "base_seed": base.seed, "seeds": [r["seed"] for r in rows[0].runs],
        "level": level, "baseline": rows[0].name,
        "strategies": [
            {"name": r.name, "engine": r.engine, "xi": r.xi.to_dict(), "theta": r.theta.to_dict(),
             "xi_minus_baseline": r.xi_diff.to_dict() if r.xi_diff else None,
             "theta_minus_baseline": r.theta_diff.to_dict() if r.theta_diff else None,
             "runs": [{"seed": x["seed"], "xi": x["xi"], "theta": x["theta"], "wall_s": x["wall_s"]}
                      for x in r.runs]}
            for r in rows
        ],
    }  # fmt: skip


def run(args: argparse.Namespace) -> int:
    if args.strategy is not None:
        raise ParamError("compare runs --strategies A,B,...; --strategy is one run's")
    if not 0.0 < args.level < 1.0:
        raise ParamError(f"--level={args.level} is not allowed: in (0, 1)")
    fixed = {} if args.steps is not None or args.config else {"steps": DEFAULT_STEPS}
    base = params_from_args(args, **fixed)
    names = strategies_of(args.strategies)
    runs = runs_of(base, names, args.seeds)
    with tempfile.TemporaryDirectory(prefix="zswarm-compare-") as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "runs.jsonl"
        executor = executors.LocalPool(args.workers)
        results = sweeping.run_sweep(runs, out, progress=not args.quiet, executor=executor)
    rows = table(names, results, args.level)
    if args.json:
        print(json.dumps(to_json(rows, base, args.seeds, args.level), indent=1))
    else:
        print_table(rows, base, args.seeds, args.level)
    sys.stdout.flush()
    return 0
