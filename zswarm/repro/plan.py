"""The experiments behind the paper's figures, as one deduplicated list of runs.

A `Grid` says which values each figure sweeps; `runs(grid)` turns it into
simulator runs. Every run is labelled with the same five grid coordinates
(policy, v_target, n_targets, memory, k), whatever figure asked for it, so a
configuration that two figures share (e.g. k = 20, M = 20, v_o = 0.2 is in
figures 1, 3, 4 and 6) has one derived seed and is run once.

Seeds: `seeds` replicates per point, except where `more_seeds` names an
experiment that needs more for a claim's decision to be resolved (see
docs/reproduction.md). A point that two experiments share gets the larger
count; replicate r's seed depends only on the point and r, so adding seeds
keeps the runs already done.

Presets: FULL is the paper's settings (T = 100,000) on a k grid of 15 of the
49 values (results/paper/REPRODUCTION.md gives its wall time on two cores);
QUICK is the same shape, smaller, for a one-to-two-minute check.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from zswarm.params import ParamError, Params
from zswarm.sim.sweep import Run, expand, run_key

POLICIES: tuple[str, ...] = ("evasive", "nonevasive")
V_AGENT = 0.1  # the paper fixes v_a; speeds are given as v_o
V_MAIN = 0.2  # v_o of figures 3-7
M_MAIN = 20  # memory of figures 1-3
K_MEMORY = 20  # k of figures 4-5
AXES: tuple[str, ...] = ("policy", "v_target", "n_targets", "memory", "k")
EXPERIMENTS: tuple[str, ...] = ("speed", "targets", "memory", "memory_k")


@dataclass(frozen=True)
class Grid:
    """What each figure sweeps. Lengths and speeds in the paper's units."""

    name: str
    steps: int
    seeds: int
    ks: tuple[int, ...]  # k axis of figures 1, 2, 3, 6, 7
    speeds: tuple[float, ...]  # v_o of figures 1-2 (v_a = 0.1)
    targets: tuple[int, ...]  # J of figure 3
    memories: tuple[int, ...]  # M of figures 4-5 (at k = 20)
    memories_mk: tuple[int, ...]  # M of figures 6-7 (times every k)
    more_seeds: tuple[tuple[str, int], ...] = ()  # (experiment, seeds) above `seeds`
    base_seed: int = 0
    robot_runs: int = 10
    extra: dict[str, Any] = field(default_factory=dict)  # non-grid settings, recorded only

    def __post_init__(self) -> None:
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise ParamError(f"grid {self.name!r}: {what}")

        need(self.steps >= 1, f"steps={self.steps} must be >= 1")
        need(self.seeds >= 1, f"seeds={self.seeds} must be >= 1")
        for exp, n in self.more_seeds:
            need(exp in EXPERIMENTS, f"more_seeds names {exp!r}; experiments: {', '.join(EXPERIMENTS)}")
            need(n >= self.seeds, f"more_seeds gives {exp!r} {n} seeds, fewer than seeds={self.seeds}")
        need(
            len({e for e, _ in self.more_seeds}) == len(self.more_seeds),
            f"more_seeds names an experiment twice: {self.more_seeds}",
        )
        need(self.robot_runs >= 0, f"robot_runs={self.robot_runs} must be >= 0")
        for axis in ("ks", "speeds", "targets", "memories", "memories_mk"):
            values = getattr(self, axis)
            need(len(values) >= 1, f"{axis} is empty")
            need(len(set(values)) == len(values), f"{axis} has a value twice: {values}")
            need(list(values) == sorted(values), f"{axis} must be increasing: {values}")
        # Params validates each value again when the runs are built; these
        # checks only give the grid's own wording to the common mistakes.
        need(all(1 <= k <= 49 for k in self.ks), f"ks must lie in [1, N-1] = [1, 49]: {self.ks}")
        need(all(v >= 0 for v in self.speeds), f"speeds must be >= 0: {self.speeds}")
        need(all(m >= 0 for m in self.memories + self.memories_mk), "memories must be >= 0")

    def fingerprint(self) -> str:
        """A short hash of everything that decides the runs (not robot_runs)."""
        d = asdict(self)
        d.pop("name")
        d.pop("robot_runs")
        d.pop("extra")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]

    def seeds_for(self, experiment: str) -> int:
        """Replicates per point of one experiment."""
        return dict(self.more_seeds).get(experiment, self.seeds)

    def with_overrides(self, **changes: Any) -> Grid:
        given = {k: v for k, v in changes.items() if v is not None}
        if not given:
            return self
        if "seeds" in given and "more_seeds" not in given:
            given["more_seeds"] = ()  # an explicit seed count holds for every experiment
        return replace(self, name=f"{self.name}+custom", **given)


# k: dense where the optima sit (k* ~ 5-25 at v_o = 0.2 in the lineage), sparse
# towards all-to-all; 15 values instead of all 49 take about a third of the time.
# Seeds: 3 where the claims' differences are large against the spread over
# seeds (figures 1-2); more where a decision rests on a small difference: k*
# over J (claims 3, 5: 6), Xi over M at k = 20 (claims 6, 7: 8, cheap: one
# k), k* over M (claims 8, 9: 4, the biggest experiment).
FULL_KS = (1, 2, 3, 4, 6, 8, 10, 12, 15, 20, 25, 30, 35, 40, 49)
FULL = Grid(
    name="full",
    steps=100_000,
    seeds=3,
    more_seeds=(("targets", 6), ("memory", 8), ("memory_k", 4)),
    ks=FULL_KS,
    speeds=(0.1, 0.15, 0.2, 0.25, 0.3),  # v_o/v_a = 1, 1.5, 2, 2.5 and 3 (cheap)
    targets=(1, 2, 3),
    memories=(0, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000),  # 1-2-5 log spacing
    memories_mk=(0, 5, 20, 50, 200, 500, 2000),
)
QUICK = Grid(
    name="quick",
    steps=20_000,
    seeds=2,
    more_seeds=(("memory", 4),),
    ks=(1, 2, 4, 8, 12, 20, 30, 49),
    speeds=(0.1, 0.15, 0.2, 0.25),
    targets=(1, 2, 3),
    memories=(0, 2, 10, 20, 100, 500, 2000),
    memories_mk=(0, 20, 500, 2000),
)
PRESETS = {"full": FULL, "quick": QUICK}


def base_params(grid: Grid) -> Params:
    """The paper's settings (the defaults: N = 50, L = 25, rho = 1, v_a = 0.1)."""
    return Params(v_agent=V_AGENT, steps=grid.steps, seed=grid.base_seed)


def points(grid: Grid) -> dict[str, list[dict[str, Any]]]:
    """The grid points of each experiment (figure group), before seeds."""

    def combos(**axes: tuple[Any, ...]) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = [{}]
        for name in AXES:
            out = [{**p, name: v} for p in out for v in axes[name]]
        return out

    return {
        "speed": combos(policy=POLICIES, v_target=grid.speeds, n_targets=(1,), memory=(M_MAIN,), k=grid.ks),
        "targets": combos(
            policy=POLICIES, v_target=(V_MAIN,), n_targets=grid.targets, memory=(M_MAIN,), k=grid.ks
        ),
        "memory": combos(
            policy=POLICIES, v_target=(V_MAIN,), n_targets=(1,), memory=grid.memories, k=(K_MEMORY,)
        ),
        "memory_k": combos(
            policy=POLICIES, v_target=(V_MAIN,), n_targets=(1,), memory=grid.memories_mk, k=grid.ks
        ),
    }


@dataclass(frozen=True)
class Plan:
    grid: Grid
    runs: list[Run]  # unique, in a fixed order
    by_experiment: dict[str, int]  # runs each experiment needs (shared ones counted in each)


def plan(grid: Grid) -> Plan:
    base = base_params(grid)
    seen: dict[str, Run] = {}
    counts: dict[str, int] = {}
    for name, pts in points(grid).items():
        n = grid.seeds_for(name)
        counts[name] = len(pts) * n
        for p in pts:
            # One run per point through `expand`, with all five axes named, so
            # the derived seed depends only on the configuration.
            for run in expand(base, [(a, [p[a]]) for a in AXES], n):
                seen.setdefault(run_key(run.params), run)
    return Plan(grid=grid, runs=list(seen.values()), by_experiment=counts)
