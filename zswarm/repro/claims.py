"""The paper's claims 1-10 (docs/reproduction.md) judged on the data: PASS, FAIL, INCONCLUSIVE, NOT EVALUATED.

The words of a claim become checks: one statistic of the seed means and its
95 % t interval (`stats.t_interval`: a bootstrap standard error over seeds,
Welch-Satterthwaite degrees of freedom), on one side of a threshold. The
verdict rules and the thresholds (the constants below, fixed before the
full run and printed in the report) are docs/reproduction.md, "How each
claim is judged".
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from zswarm.repro.data import Key, Table, optimum_k_rows, optimum_k_window
from zswarm.repro.plan import K_MEMORY, M_MAIN, POLICIES, V_AGENT, V_MAIN, Grid
from zswarm.repro.stats import Estimate, Layout, point_draws, spearman, t_interval

PASS, FAIL, INCONCLUSIVE, NOT_EVALUATED = "PASS", "FAIL", "INCONCLUSIVE", "NOT EVALUATED"

CONFIDENCE = 0.95  # level of every interval a check is decided on
N_BOOT = 2000  # bootstrap resamples
BOOT_SEED = 0  # the bootstrap's own generator; no global random state
PEAK_MARGIN = 0.02  # claim 1: "clearly above" means by more than 2 points of Xi
SPARSE_K_MAX = 4  # claim 1: "the sparse networks of the smallest few k" are k <= 4
NEAR_MAX = 0.05  # claim 1: "near its maximum" means within 0.05 of the best Xi
SATURATED = 0.95  # claim 2: a (v_o, k) point where either policy has Xi >= 0.95 is saturated
SATURATION_RATIO = 0.25  # claim 4: "levels off": upper-half slope below a quarter of the lower half's
FAIL_FRACTION = 0.5  # claim 6: "M = 0 fails": Xi(M = 0) below half the best Xi over M
MODERATE_M = 100  # claim 7: "moderate memory" is 0 < M <= 100 (up to 5 x the default 20)
SMALL_COST = 0.10  # claim 7: "a small decrease" is a loss of at most 10 % of Xi(M = 0)
P_LEVEL = 0.01  # claim 10: the paper's significance level

THRESHOLDS: dict[str, tuple[float, str]] = {
    "CONFIDENCE": (CONFIDENCE, "level of the t interval every check is decided on"),
    "N_BOOT": (N_BOOT, "bootstrap resamples over seeds (the intervals' standard errors)"),
    "PEAK_MARGIN": (PEAK_MARGIN, "claim 1: Xi at the optimum must beat both ends of the k grid by this"),
    "SPARSE_K_MAX": (SPARSE_K_MAX, "claim 1 at v_o = v_a: the sparse k left out ('the smallest few')"),
    "NEAR_MAX": (NEAR_MAX, "claim 1 at v_o = v_a: largest allowed drop of Xi below its maximum"),
    "SATURATED": (SATURATED, "claim 2: points where either policy tracks at least this well are skipped"),
    "SATURATION_RATIO": (SATURATION_RATIO, "claim 4: upper-half slope of Theta below this x lower-half"),
    "FAIL_FRACTION": (FAIL_FRACTION, "claim 6: Xi(M = 0) below this x the best Xi over M"),
    "MODERATE_M": (MODERATE_M, "claim 7: largest 'moderate' memory"),
    "SMALL_COST": (SMALL_COST, "claim 7: largest 'small' relative loss of Xi against M = 0"),
    "P_LEVEL": (P_LEVEL, "claim 10: the paired t-test's two-sided p must be below this"),
}

CLAIMS = {
    1: "An interior optimum k* of Xi over k appears when v_o > v_a (Xi at k* clearly above Xi at "
    "k = N - 1 and at the smallest k); at v_o = v_a there is none: past the smallest few k, Xi stays "
    "near its maximum up to all-to-all.",
    2: "Xi falls as v_o rises, for both policies; at the same settings an evasive target is tracked less "
    "well than a non-evasive one (where neither is saturated).",
    3: "k* is lower for evasive than for non-evasive targets (single and 2-3 targets, v_o = 0.2, M = 20).",
    4: "For targets faster than the agents, Theta rises with k and levels off at an upper limit, for both "
    "policies.",
    5: "More targets lower both k* and Xi.",
    6: "Against an evasive target, M = 0 fails; Xi rises steeply with M to an optimum, then degrades "
    "slowly (per decade of M); M = 2000 degrades both policies; every M > 0 beats M = 0 (k = 20, v_o = 0.2).",
    7: "With a non-evasive target, moderate memory costs only a small decrease of Xi against M = 0.",
    8: "Longer memory lowers k*.",
    9: "The engagement at the optimum is lower for evasive than for non-evasive.",
    10: "Robot experiment: tracking is higher with memory (M = 15 s) than without (p < 0.01).",
}


@dataclass(frozen=True)
class Check:
    text: str
    status: str  # PASS, FAIL or INCONCLUSIVE
    what: str = ""  # the statistic's name (the text up to its value)
    estimate: Estimate | None = None  # the statistic with its interval (None: claim 10's test)

    @property
    def ok(self) -> bool:
        return self.status == PASS


@dataclass(frozen=True)
class Verdict:
    number: int
    claim: str
    status: str  # PASS, FAIL, INCONCLUSIVE or NOT EVALUATED
    checks: tuple[Check, ...]
    note: str = ""

    @property
    def seen(self) -> str:
        """The checks that decided the verdict: the failed ones, else the unresolved, else all."""
        for status in (FAIL, INCONCLUSIVE):
            hit = [c.text for c in self.checks if c.status == status]
            if hit:
                return "; ".join(hit)
        return "; ".join(c.text for c in self.checks)


class Missing(Exception):
    """The grid or the results lack what a claim needs."""


@dataclass(frozen=True)
class RobotOutcome:
    """What claim 10 needs from the robot experiment (tracking in %) and the
    test its p comes from (the runs are paired by seed across the conditions)."""

    with_memory: Sequence[float]
    without_memory: Sequence[float]
    p: float
    test: str = "paired t-test"


class Draws:
    """Seed means, their bootstrap resamples and their nudges, per grid point, computed once.

    Each point gives an array of `stats.Layout` rows (row 0: the observed
    mean; then N_BOOT resamples; then one row per point of the table, this
    point's mean nudged in its own row) for Xi and for Theta, resampled with
    the same seeds. Every statistic is computed row-wise on these arrays, so
    its interval (`estimate`) reads both its bootstrap and its linearisation."""

    def __init__(self, table: Table, n_boot: int = N_BOOT, seed: int = BOOT_SEED) -> None:
        self.table = table
        self.n_boot = n_boot
        self.seed = seed
        keys = sorted(k for k, c in table.cells.items() if c.xi)
        self._index = {k: i for i, k in enumerate(keys)}
        self.layout = Layout(n_boot, np.array([len(table.cells[k].xi) - 1 for k in keys], dtype=float))
        self._cache: dict[Key, np.ndarray] = {}
        # Where a choice made once from the observed means (a cell, an
        # optimum) reads them: these draws' own row 0, or (tools/interval_coverage.py,
        # judging the true means by the choices a sample made) another's.
        self.chooser: Draws = self
        self._curves: dict[tuple[str, float, int, int], list[int]] = {}
        for policy, v, j, m, k in keys:
            self._curves.setdefault((policy, v, j, m), []).append(k)

    def _point(self, key: Key) -> np.ndarray:
        if key not in self._cache:
            cell = self.table.cells.get(key)
            if cell is None or not cell.xi:
                raise Missing(f"no result at {dict(zip(('policy', 'v_o', 'J', 'M', 'k'), key, strict=True))}")
            values = np.column_stack([cell.xi, cell.theta])
            self._cache[key] = point_draws(values, self.layout, self._index[key], self.seed, repr(key))
        return self._cache[key]

    def estimate(self, rows: np.ndarray, fewest: bool = False) -> Estimate:
        """A statistic computed row-wise on these draws, with its t interval
        (`fewest`: on the fewest degrees of freedom of its points, for k*)."""
        return t_interval(rows, self.layout, CONFIDENCE, fewest)

    def xi(self, policy: str, v: float, j: int, m: int, k: int) -> np.ndarray:
        return self._point((policy, float(v), j, m, k))[:, 0]

    def theta(self, policy: str, v: float, j: int, m: int, k: int) -> np.ndarray:
        return self._point((policy, float(v), j, m, k))[:, 1]

    def over_k(
        self, policy: str, v: float, j: int, m: int, ks: Sequence[int], which: str = "xi"
    ) -> np.ndarray:
        """Shape (len(ks), rows)."""
        if len(ks) < 3:
            raise Missing(f"needs at least three values of k, the grid has {list(ks)}")
        get = self.xi if which == "xi" else self.theta
        return np.stack([get(policy, v, j, m, k) for k in ks])

    def over_m(self, policy: str, ms: Sequence[int], which: str = "xi") -> np.ndarray:
        get = self.xi if which == "xi" else self.theta
        return np.stack([get(policy, V_MAIN, 1, m, K_MEMORY) for m in ms])

    def curve_ks(self, policy: str, v: float, j: int, m: int, ks: Sequence[int]) -> list[int]:
        """The grid's ks with the refinement around this curve's optimum (plan.refinement), if run."""
        return sorted(set(ks) | set(self._curves.get((policy, float(v), j, m), [])))

    def refined_window(
        self, policy: str, v: float, j: int, m: int, ks: Sequence[int]
    ) -> tuple[int, int] | None:
        """The grid neighbours of the curve's optimum over the grid's ks, when
        every integer k between them was run (the second stage, plan.refinement)."""
        grid = sorted(ks)
        best = int(np.argmax(self.chooser.over_k(policy, v, j, m, grid)[:, 0]))  # the first on a tie
        if best in (0, len(grid) - 1):
            return None
        lo, hi = grid[best - 1], grid[best + 1]
        have = set(self.curve_ks(policy, v, j, m, ks))
        return (lo, hi) if hi - lo > 1 and all(k in have for k in range(lo, hi + 1)) else None

    def kstar(self, policy: str, v: float, j: int, m: int, ks: Sequence[int]) -> np.ndarray:
        """k* of a curve over the grid's ks and the refined ks around its optimum.

        Where the second stage ran, the vertex of the least-squares parabola
        in log k through every k of its window (`data.optimum_k_window`): a
        smooth function of all those means, where the parabola through the
        argmax and its two neighbours swings across its bracket on a flat
        peak, in a skewed way no t interval follows (tools/interval_coverage.py
        finds that rule's intervals well under their nominal 95 %).
        Elsewhere (no second stage, or the optimum at an end of the grid) the
        three-point rule of `data.optimum_k_rows`. The window and the argmax
        are chosen once, from the observed means: re-choosing them in every
        resample makes k* jump between brackets, and its interval with it."""
        every = self.curve_ks(policy, v, j, m, ks)
        window = self.refined_window(policy, v, j, m, ks)
        if window is not None:
            return optimum_k_window(every, self.over_k(policy, v, j, m, every), *window)
        at = int(np.argmax(self.chooser.over_k(policy, v, j, m, every)[:, 0]))
        return optimum_k_rows(every, self.over_k(policy, v, j, m, every), at)


def kstar_estimate(draws: Draws, policy: str, v: float, j: int, m: int, ks: Sequence[int]) -> Estimate:
    """k* with its t interval, kept inside the k grid (for the report's tables)."""
    est = draws.estimate(draws.kstar(policy, v, j, m, ks), fewest=True)
    if not est.known:
        return est
    every = draws.curve_ks(policy, v, j, m, ks)
    lo, hi = max(est.lo, every[0]), min(est.hi, every[-1])
    return replace(est, lo=lo, hi=hi)


def _decide(est: Estimate, threshold: float, above: bool) -> str:
    if not est.known:
        return INCONCLUSIVE  # one seed somewhere: no spread to judge by
    lo, hi = (est.lo, est.hi) if above else (-est.hi, -est.lo)
    t = threshold if above else -threshold
    if lo > t:
        return PASS
    if hi < t:
        return FAIL
    return INCONCLUSIVE


def check(
    d: Draws,
    what: str,
    rows: np.ndarray,
    threshold: float,
    above: bool = True,
    digits: int = 3,
    detail: str = "",
    fewest: bool = False,
) -> Check:
    """The claim: the statistic `what` (row-wise on `d`'s draws) is above (or below) the threshold.

    `detail`, shown in brackets after `what`, is what the data say beside it (not part of its name);
    `fewest`: the interval on the fewest degrees of freedom (a statistic of k*, `stats.t_interval`)."""
    est = d.estimate(rows, fewest=True) if fewest else d.estimate(rows)
    side = ">" if above else "<"
    text = f"{what}{f' ({detail})' if detail else ''} = {est.text(digits)}, claim {side} {threshold:g}"
    return Check(text, _decide(est, threshold, above), what, est)


def _vr(v: float) -> str:
    return f"v_o/v_a={v / V_AGENT:g}"


def _fast(g: Grid) -> list[float]:
    return [v for v in g.speeds if v > V_AGENT + 1e-12]


def claim1(d: Draws, g: Grid) -> list[Check]:
    fast = _fast(g)
    if not any(math.isclose(v, V_AGENT) for v in g.speeds) or not fast:
        raise Missing(f"needs v_o = v_a = {V_AGENT} and some v_o > v_a in speeds {g.speeds}")
    wide = [k for k in g.ks if k > SPARSE_K_MAX]
    if len(wide) < 2:
        raise Missing(f"needs at least two k > {SPARSE_K_MAX} in {g.ks}")
    checks = []
    for policy in POLICIES:
        for v in fast:
            xs = d.over_k(policy, v, 1, M_MAIN, g.ks)
            peak = xs.max(axis=0)
            for end, row in ((g.ks[0], xs[0]), (g.ks[-1], xs[-1])):
                checks.append(check(d, f"{policy} {_vr(v)}: max Xi - Xi(k={end})", peak - row, PEAK_MARGIN))
        xs = d.over_k(policy, V_AGENT, 1, M_MAIN, wide)
        checks.append(
            check(
                d,
                f"{policy} v_o=v_a: max - min of Xi over k={wide[0]}..{wide[-1]}",
                xs.max(axis=0) - xs.min(axis=0),
                NEAR_MAX,
                above=False,
            )
        )
    return checks


def _unsaturated_gap(d: Draws, g: Grid, v: float) -> tuple[np.ndarray, list[int]]:
    """Mean over unsaturated k of Xi(non-evasive) - Xi(evasive), and those k."""
    ev = d.over_k("evasive", v, 1, M_MAIN, g.ks)
    ne = d.over_k("nonevasive", v, 1, M_MAIN, g.ks)
    seen_ev = d.chooser.over_k("evasive", v, 1, M_MAIN, g.ks)[:, 0]
    seen_ne = d.chooser.over_k("nonevasive", v, 1, M_MAIN, g.ks)[:, 0]
    keep = [i for i in range(len(g.ks)) if max(seen_ev[i], seen_ne[i]) < SATURATED]
    if not keep:
        return np.full(ev.shape[1], np.nan), []
    return (ne[keep] - ev[keep]).mean(axis=0), [g.ks[i] for i in keep]


def claim2(d: Draws, g: Grid) -> list[Check]:
    if len(g.speeds) < 2:
        raise Missing("needs at least two target speeds")
    checks = []
    for policy in POLICIES:
        means = [d.over_k(policy, v, 1, M_MAIN, g.ks).mean(axis=0) for v in g.speeds]
        for i in range(len(g.speeds) - 1):
            what = f"{policy}: mean Xi over k, {_vr(g.speeds[i])} minus {_vr(g.speeds[i + 1])}"
            checks.append(check(d, what, means[i] - means[i + 1], 0.0))
    for v in g.speeds:
        gap, ks = _unsaturated_gap(d, g, v)
        if not ks:
            continue  # saturated at every k: nothing to compare (the claim's own proviso)
        where = f"k={ks[0]}..{ks[-1]}, {len(ks)} of {len(g.ks)} k" if len(ks) > 1 else f"k={ks[0]}"
        checks.append(check(d, f"{_vr(v)}: mean Xi non-evasive - evasive over unsaturated {where}", gap, 0.0))
    if not any("unsaturated" in c.text for c in checks):
        raise Missing(f"every (v_o, k) point is saturated (Xi >= {SATURATED})")
    return checks


def claim3(d: Draws, g: Grid) -> list[Check]:
    return [
        check(
            d,
            f"J={j}: k* non-evasive - k* evasive",
            d.kstar("nonevasive", V_MAIN, j, M_MAIN, g.ks) - d.kstar("evasive", V_MAIN, j, M_MAIN, g.ks),
            0.0,
            fewest=True,
            digits=1,
        )
        for j in g.targets
    ]


def claim4(d: Draws, g: Grid) -> list[Check]:
    fast = _fast(g)
    if not fast:
        raise Missing(f"needs some v_o > v_a in speeds {g.speeds}")
    if len(g.ks) < 3:
        raise Missing("needs at least three values of k")
    x = g.ks
    mid_k = (x[0] + x[-1]) / 2
    mid = min(range(len(x)), key=lambda i: (abs(x[i] - mid_k), i))
    if mid in (0, len(x) - 1):
        raise Missing(f"needs a k between the ends of {x}")
    checks = []
    for policy in POLICIES:
        for v in fast:
            th = d.over_k(policy, v, 1, M_MAIN, g.ks, "theta")
            label = f"{policy} {_vr(v)}"
            checks.append(check(d, f"{label}: Theta(k={x[-1]}) - Theta(k={x[0]})", th[-1] - th[0], 0.0))
            low = (th[mid] - th[0]) / (x[mid] - x[0])
            high = (th[-1] - th[mid]) / (x[-1] - x[mid])
            checks.append(
                check(
                    d,
                    f"{label}: slope of Theta over k={x[mid]}..{x[-1]} - {SATURATION_RATIO:g} x slope over "
                    f"k={x[0]}..{x[mid]}",
                    high - SATURATION_RATIO * low,
                    0.0,
                    above=False,
                    digits=4,
                )
            )
    return checks


def claim5(d: Draws, g: Grid) -> list[Check]:
    if len(g.targets) < 2:
        raise Missing("needs at least two target counts J")
    checks = []
    for policy in POLICIES:
        ks = [d.kstar(policy, V_MAIN, j, M_MAIN, g.ks) for j in g.targets]
        best = [d.over_k(policy, V_MAIN, j, M_MAIN, g.ks).max(axis=0) for j in g.targets]
        for i in range(len(g.targets) - 1):
            ja, jb = g.targets[i], g.targets[i + 1]
            checks.append(
                check(d, f"{policy}: k*(J={ja}) - k*(J={jb})", ks[i] - ks[i + 1], 0.0, digits=1, fewest=True)
            )
            checks.append(
                check(d, f"{policy}: best Xi(J={ja}) - best Xi(J={jb})", best[i] - best[i + 1], 0.0)
            )
    return checks


def _memories(g: Grid) -> list[int]:
    if g.memories[0] != 0 or len(g.memories) < 4:
        raise Missing(f"needs M = 0 and at least three M > 0 in memories {g.memories}")
    return list(g.memories)


def per_decade(xs: np.ndarray, ms: Sequence[int], at: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rise per decade of M from the smallest M > 0 to the optimum, and fall per decade after it.

    `xs` holds Xi over ms (all > 0), shape (len(ms), rows). The optimum is
    index `at` of ms, or each row's argmax if None; a row whose optimum is an
    end of the range has no rise (or no fall) there and gets 0 for it."""
    logm = np.log10(np.asarray(ms, dtype=float))
    cols = np.arange(xs.shape[1])
    best = np.argmax(xs, axis=0) if at is None else np.full(xs.shape[1], at)
    peak = xs[best, cols]
    with np.errstate(divide="ignore", invalid="ignore"):
        rise = np.where(best > 0, (peak - xs[0]) / (logm[best] - logm[0]), 0.0)
        fall = np.where(best < len(ms) - 1, (peak - xs[-1]) / (logm[-1] - logm[best]), 0.0)
    return rise, fall


def claim6(d: Draws, g: Grid) -> list[Check]:
    ms = _memories(g)
    ev = d.over_m("evasive", ms)
    pos = ms[1:]
    best = ev[1:].max(axis=0)
    # The optimum M is chosen once, from the observed means: re-choosing it in
    # every resample makes the rate jump between near-equal cells.
    at = int(np.argmax(d.chooser.over_m("evasive", ms)[1:, 0]))
    rise, fall = per_decade(ev[1:], pos, at)
    checks = [
        check(d, f"evasive: {FAIL_FRACTION:g} x best Xi over M - Xi(M=0)", FAIL_FRACTION * best - ev[0], 0.0),
        check(d, f"evasive: lowest Xi over M={pos[0]}..{pos[-1]} - Xi(M=0)", ev[1:].min(axis=0) - ev[0], 0.0),
        check(
            d,
            f"evasive: best Xi over M - Xi at the ends M={pos[0]}, M={pos[-1]} (an interior optimum)",
            best - np.maximum(ev[1], ev[-1]),
            0.0,
        ),
        check(
            d,
            f"evasive: rise of Xi per decade of M before the optimum (M={pos[at]}) - fall per decade after",
            rise - fall,
            0.0,
        ),
    ]
    for policy in POLICIES:
        xs = ev if policy == "evasive" else d.over_m(policy, ms)
        checks.append(check(d, f"{policy}: best Xi over M - Xi(M={ms[-1]})", xs.max(axis=0) - xs[-1], 0.0))
    return checks


def claim7(d: Draws, g: Grid, moderate_m: int = MODERATE_M) -> list[Check]:
    ms = _memories(g)
    moderate = [i for i, m in enumerate(ms) if 0 < m <= moderate_m]
    if not moderate:
        raise Missing(f"needs some 0 < M <= {moderate_m}")
    xs = d.over_m("nonevasive", ms)
    with np.errstate(divide="ignore", invalid="ignore"):
        loss = (xs[0] - xs[moderate]) / xs[0]
    return [
        check(
            d,
            f"largest loss of Xi over M={ms[moderate[0]]}..{ms[moderate[-1]]} relative to Xi(M=0)",
            loss.max(axis=0),
            SMALL_COST,
            above=False,
        )
    ]


def log_slope(ms: Sequence[int], ys: np.ndarray) -> np.ndarray:
    """Least-squares slope of each column of ys against log10(M)."""
    u = np.log10(np.asarray(ms, dtype=float))
    u = u - u.mean()
    return (u[:, None] * (ys - ys.mean(axis=0))).sum(axis=0) / (u**2).sum()


def kstar_over_m(t: Table, g: Grid, policy: str) -> list[tuple[int, float]]:
    """(M, k*) of the observed means, for every M of the (M, k) grid with a full k curve."""
    d = Draws(t, n_boot=0)
    out = []
    for m in g.memories_mk:
        try:
            out.append((m, float(d.kstar(policy, V_MAIN, 1, m, g.ks)[0])))
        except Missing:
            continue
    return out


def claim8(d: Draws, g: Grid) -> list[Check]:
    ms = [m for m in g.memories_mk if m > 0]
    if len(ms) < 2:
        raise Missing(f"needs two or more M > 0 in memories_mk {g.memories_mk}")
    checks = []
    for policy in POLICIES:
        ks = np.stack([d.kstar(policy, V_MAIN, 1, m, g.ks) for m in ms])
        rho = spearman([float(m) for m in ms], list(ks[:, 0]))
        seen = ", ".join(f"M={m}: {k:.1f}" for m, k in zip(ms, ks[:, 0], strict=True))
        checks.append(
            check(
                d,
                f"{policy}: slope of k* per decade of M",
                log_slope(ms, ks),
                0.0,
                above=False,
                digits=2,
                detail=f"{seen}; Spearman {rho:.2f}",
                fewest=True,
            )
        )
    return checks


def _theta_at_best(d: Draws, g: Grid, policy: str) -> tuple[np.ndarray, tuple[int, int]]:
    """Theta at the (M, k) of highest mean Xi, with its resamples.

    The cell is chosen once, from the observed means: choosing it again in
    every resample would pick, among near-equal cells, the one whose seeds
    happened to be resampled high, and bias Theta with it."""
    cells = [(m, k) for m in g.memories_mk for k in d.curve_ks(policy, V_MAIN, 1, m, g.ks)]
    best = max(cells, key=lambda c: d.chooser.xi(policy, V_MAIN, 1, *c)[0])
    return d.theta(policy, V_MAIN, 1, *best), best


def claim9(d: Draws, g: Grid) -> list[Check]:
    te, (me, ke) = _theta_at_best(d, g, "evasive")
    tn, (mn, kn) = _theta_at_best(d, g, "nonevasive")
    return [
        check(
            d,
            f"Theta at the best (M, k): non-evasive (M={mn}, k={kn}) - evasive (M={me}, k={ke})",
            tn - te,
            0.0,
        )
    ]


def claim10(robots: RobotOutcome | None) -> list[Check]:
    if robots is None or len(robots.with_memory) < 2 or len(robots.without_memory) < 2:
        raise Missing("needs at least two robot runs per condition")
    mw = sum(robots.with_memory) / len(robots.with_memory)
    mo = sum(robots.without_memory) / len(robots.without_memory)
    higher = mw > mo
    # The test is the interval here: below P_LEVEL the difference is resolved.
    status = (PASS if higher else FAIL) if robots.p < P_LEVEL else INCONCLUSIVE
    return [
        Check(
            f"mean tracking with memory {mw:.1f}% vs without {mo:.1f}%, {robots.test} p = {robots.p:.2g} "
            f"(claim: higher, p < {P_LEVEL:g})",
            status,
            "robots: tracking with memory - without",
        )
    ]


def combine(checks: Sequence[Check]) -> str:
    statuses = {c.status for c in checks}
    if FAIL in statuses:
        return FAIL
    if INCONCLUSIVE in statuses or not checks:
        return INCONCLUSIVE
    return PASS


def _verdict(number: int, run: Callable[[], list[Check]]) -> Verdict:
    try:
        checks = tuple(run())
    except Missing as exc:
        return Verdict(number, CLAIMS[number], NOT_EVALUATED, (), note=str(exc))
    return Verdict(number, CLAIMS[number], combine(checks), checks)


def evaluate(
    table: Table,
    grid: Grid,
    robots: RobotOutcome | None,
    draws: Draws | None = None,
    moderate_m: int = MODERATE_M,
) -> list[Verdict]:
    """The verdict on every claim, in order; `moderate_m` is claim 7's reading of "moderate"."""
    d = draws if draws is not None else Draws(table)
    sims: list[Callable[[Draws, Grid], list[Check]]] = [
        claim1,
        claim2,
        claim3,
        claim4,
        claim5,
        claim6,
        functools.partial(claim7, moderate_m=moderate_m),
        claim8,
        claim9,
    ]
    out = [_verdict(i + 1, functools.partial(f, d, grid)) for i, f in enumerate(sims)]
    out.append(_verdict(10, lambda: claim10(robots)))
    return out
