"""The experiments behind the paper's figures, as one deduplicated list of runs.

A `Grid` says which values each figure sweeps; `runs(grid)` turns it into
simulator runs, each labelled with the same five grid coordinates so that a
configuration two figures share has one derived seed and is run once, with
the larger of their seed counts (`more_seeds`). The k curves whose k* a
claim compares get a second stage (`refinement`: every integer k around
the argmax). Presets: FULL, the paper's settings (T = 100,000) on a k grid
of 15 of the 49 values, and QUICK, the same shape, smaller; `VARIANTS` and
their grids judge the claims under options. docs/reproduction.md, "The grid".
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Any

from zswarm.params import ParamError, Params
from zswarm.sim.sweep import Run, expand, run_key

if TYPE_CHECKING:
    from zswarm.repro.data import Table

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
    refine: bool = True  # the second stage: integer k around the optimum of every kstar_curves curve
    options: tuple[tuple[str, Any], ...] = ()  # Params fields every run sets (a variant's options)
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
        fixed = set(AXES) | {"steps", "seed", "v_agent"}
        for name, _ in self.options:
            need(name not in fixed, f"options may not set {name!r}: the grid decides it")
        try:
            Params(**dict(self.options))
        except (ParamError, TypeError) as exc:
            need(False, f"options {dict(self.options)}: {exc}")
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
    """The paper's settings (the defaults: N = 50, L = 25, rho = 1, v_a = 0.1), with the grid's options."""
    return Params(v_agent=V_AGENT, steps=grid.steps, seed=grid.base_seed, **dict(grid.options))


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
    refined: list[Run] = field(default_factory=list)  # the second stage (`refinement`), once known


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


Curve = tuple[str, float, int, int]  # policy, v_target, n_targets, memory: one k curve


def kstar_curves(grid: Grid) -> dict[Curve, int]:
    """The k curves whose k* the claims compare, with the seeds of their points.

    Claims 3 and 5 compare k* over J (v_o = 0.2, M = 20), claim 8 over the
    M > 0 of the (M, k) grid; a curve's seeds are the largest count of the
    experiments it belongs to, as for its grid points."""
    out: dict[Curve, int] = {}
    for policy in POLICIES:
        for j in grid.targets:
            out[(policy, V_MAIN, j, M_MAIN)] = grid.seeds_for("targets")
        for m in grid.memories_mk:
            if m > 0:
                c = (policy, V_MAIN, 1, m)
                out[c] = max(out.get(c, 0), grid.seeds_for("memory_k"))
        if V_MAIN in grid.speeds:
            c = (policy, V_MAIN, 1, M_MAIN)
            if c in out:
                out[c] = max(out[c], grid.seeds_for("speed"))
    return out


def refined_ks(grid: Grid, means: dict[int, float]) -> list[int]:
    """The integer k strictly between the grid neighbours of the argmax of
    `means` (mean Xi by grid k), not already in the grid; none when the
    argmax is an end of the grid (no interior optimum to refine)."""
    ks = list(grid.ks)
    best = max(range(len(ks)), key=lambda i: (means[ks[i]], -i))  # the first on a tie
    if best in (0, len(ks) - 1):
        return []
    return [k for k in range(ks[best - 1] + 1, ks[best + 1]) if k not in grid.ks]


def refinement(grid: Grid, table: Table) -> list[Run]:
    """The second stage: the runs that put every integer k around each
    `kstar_curves` curve's optimum, as read from the grid's results in
    `table`. A curve the table does not yet hold whole is not refined (its
    first stage has not finished); the result depends only on the
    first stage's results, so a resumed or report-only reproduction
    computes the same runs."""
    if not grid.refine:
        return []
    base = base_params(grid)
    seen: dict[str, Run] = {}
    for (policy, v, j, m), n in kstar_curves(grid).items():
        cells = [table.get(policy, v, j, m, k) for k in grid.ks]
        if any(c is None or len(c.xi) < n for c in cells):
            continue
        means = {k: c.xi_s.mean for k, c in zip(grid.ks, cells, strict=True) if c is not None}
        for k in refined_ks(grid, means):
            p = {"policy": policy, "v_target": v, "n_targets": j, "memory": m, "k": k}
            for run in expand(base, [(a, [p[a]]) for a in AXES], n):
                seen.setdefault(run_key(run.params), run)
    return list(seen.values())


@dataclass(frozen=True)
class Variant:
    """A reading of the paper the claims are judged under besides the default.

    `options` are Params fields every simulation (and robot run) sets; a
    reading of a claim's words (`moderate_m`) needs no runs of its own and is
    judged on the default grid's."""

    name: str
    what: str  # one line: the option and where SPEC or the paper has it
    options: tuple[tuple[str, Any], ...] = ()
    moderate_m: int | None = None  # claim 7's "moderate memory", when the variant is that reading
    robots: bool = True  # claim 10 runs under the options (False: the robots cannot take them)

    @property
    def simulated(self) -> bool:
        """It needs simulations of its own (every variant but a reading of a claim's words)."""
        return self.moderate_m is None


VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("defaults", "SPEC's defaults on the options' grid: the column every option is compared with"),
        Variant("evasion-literal", "evasion = literal: the paper's text for the evasive target "
                "(waypoints between contacts, consecutive counter, straight dash)",
                (("evasion", "literal"),)),
        Variant("evasive-start-waypoints", "evasive_start = waypoints: the target follows waypoints until "
                "its first contact (the paper's text), then coasts", (("evasive_start", "waypoints"),)),
        Variant("a_r-bounded", "a_r_rule = bounded: a_R kept in [a_R,min, a_R,max]",
                (("a_r_rule", "bounded"),)),
        Variant("share-relay", "share = relay: agents pass on their attraction point (several hops)",
                (("share", "relay"),)),
        Variant("speed-normalise", "speed_limit = normalise: every speed set to v_a (Algorithm 1 read "
                "literally)", (("speed_limit", "normalise"),)),
        Variant("omega-c-algorithm1", "omega = 1, c = 0.5: Algorithm 1's pair instead of the text's 2 and 2",
                (("omega", 1.0), ("c", 0.5))),
        Variant("placement-centre", "placement = centre: agents start clustered at the centre (as the "
                "robots did)", (("placement", "centre"),)),
        Variant("update-sequential", "update = sequential: agents updated one after another in place, as "
                "the authors' code does", (("update", "sequential"),), robots=False),
        Variant("moderate-50", "claim 7 with 'moderate memory' read as M <= 50", moderate_m=50),
        Variant("moderate-100", "claim 7 with 'moderate memory' read as M <= 100 (the default reading)",
                moderate_m=100),
    )
}  # fmt: skip


# The grid the option variants are run on: the full grid's shape at half its
# T and with fewer seeds, so that all of them take about as long as the
# default reproduction (docs/reproduction.md, "Verdicts under every option").
# One place to change: raise steps or seeds here when runs get faster.
VARIANT_GRID = replace(
    FULL, name="variants", steps=50_000, seeds=2, more_seeds=(("targets", 4), ("memory", 6), ("memory_k", 3))
)
VARIANT_QUICK = replace(QUICK, name="variants-quick", seeds=2, more_seeds=(("memory", 2),))


def variant_grid(variant: Variant, base: Grid) -> Grid:
    """The grid a variant with options runs on: `base` with them set."""
    return replace(base, name=f"{base.name}:{variant.name}", options=variant.options)
