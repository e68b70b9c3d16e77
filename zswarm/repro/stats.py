"""Small statistics without scipy: summaries, t intervals, Welch's and the
paired t-test, Spearman's rho, and the intervals the claims are judged with.

The Student t distribution's CDF comes from the regularized incomplete beta
function, I_x(a, b), evaluated by its continued fraction with the modified
Lentz method (Numerical Recipes, 3rd ed., section 6.4; DLMF 8.17.22). The
tests check it against published table values. docs/reproduction.md, "How
each claim is judged".
"""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_EPS = 1e-15
_TINY = 1e-300
_MAX_ITER = 500


def _beta_cf(a: float, b: float, x: float) -> float:
    # Continued fraction of I_x(a, b); converges fast for x < (a+1)/(a+b+2).
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > _TINY else _TINY)
    h = d
    for m in range(1, _MAX_ITER + 1):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > _TINY else _TINY)
        c = 1.0 + aa / c
        c = c if abs(c) > _TINY else _TINY
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > _TINY else _TINY)
        c = 1.0 + aa / c
        c = c if abs(c) > _TINY else _TINY
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            return h
    raise ArithmeticError(f"incomplete beta did not converge for a={a}, b={b}, x={x}")


def betainc(a: float, b: float, x: float) -> float:
    """The regularized incomplete beta function I_x(a, b), a, b > 0, 0 <= x <= 1."""
    if a <= 0 or b <= 0:
        raise ValueError(f"betainc needs a > 0 and b > 0, got a={a}, b={b}")
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"betainc needs 0 <= x <= 1, got x={x}")
    if x in (0.0, 1.0):
        return x
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    front = math.exp(log_front)
    # Use the fraction where it converges, and the symmetry I_x(a,b) = 1 - I_{1-x}(b,a) elsewhere.
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _beta_cf(a, b, x) / a
    return 1.0 - front * _beta_cf(b, a, 1.0 - x) / b


def t_sf_two_sided(t: float, df: float) -> float:
    """P(|T| >= |t|) for Student's t with df degrees of freedom (df > 0, may be fractional)."""
    if df <= 0:
        raise ValueError(f"degrees of freedom must be > 0, got {df}")
    if math.isinf(t):
        return 0.0
    return betainc(df / 2.0, 0.5, df / (df + t * t))


def t_cdf(t: float, df: float) -> float:
    """P(T <= t) for Student's t with df degrees of freedom."""
    tail = 0.5 * t_sf_two_sided(t, df)
    return 1.0 - tail if t >= 0 else tail


def t_quantile(p: float, df: float) -> float:
    """The t with P(T <= t) = p, by bisection on `t_cdf` (0 < p < 1, df > 0)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"t_quantile needs 0 < p < 1, got p={p}")
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        lo, hi = hi, hi * 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class Summary:
    """Mean, sample standard deviation (ddof 1) and standard error of a sample."""

    n: int
    mean: float
    sd: float

    @property
    def se(self) -> float:
        return self.sd / math.sqrt(self.n) if self.n > 0 else math.nan

    def half_width(self, level: float = 0.95) -> float:
        """Half-width of the t confidence interval of the mean; nan below two values."""
        if self.n < 2:
            return math.nan
        return t_quantile(0.5 + level / 2.0, self.n - 1) * self.se


def summarise(values: Sequence[float]) -> Summary:
    n = len(values)
    if n == 0:
        return Summary(0, math.nan, math.nan)
    mean = math.fsum(values) / n
    if n == 1:
        return Summary(1, mean, 0.0)
    var = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    return Summary(n, mean, math.sqrt(var))


@dataclass(frozen=True)
class WelchResult:
    t: float
    df: float
    p: float  # two-sided


def welch_t_test(a: Sequence[float], b: Sequence[float]) -> WelchResult:
    """Welch's unequal-variance t-test of mean(a) == mean(b), two-sided."""
    if len(a) < 2 or len(b) < 2:
        raise ValueError(f"Welch's t-test needs at least 2 values per group, got {len(a)} and {len(b)}")
    sa, sb = summarise(a), summarise(b)
    va, vb = sa.sd**2 / sa.n, sb.sd**2 / sb.n
    se2 = va + vb
    diff = sa.mean - sb.mean
    if se2 == 0.0:
        # Two constant samples: identical means are no evidence of a difference,
        # different ones are certain (t is infinite).
        return WelchResult(0.0 if diff == 0 else math.copysign(math.inf, diff), math.inf, float(diff == 0))
    t = diff / math.sqrt(se2)
    df = se2**2 / (va**2 / (sa.n - 1) + vb**2 / (sb.n - 1))
    return WelchResult(t, df, t_sf_two_sided(t, df))


def _ranks(values: Sequence[float]) -> list[float]:
    order = sorted(range(len(values)), key=lambda i: values[i])
    ranks = [0.0] * len(values)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and values[order[j + 1]] == values[order[i]]:
            j += 1
        for q in range(i, j + 1):  # ties share their mean rank
            ranks[order[q]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return ranks


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rank correlation (Pearson on mid-ranks); nan if a side is constant."""
    if len(x) != len(y) or len(x) < 2:
        raise ValueError("spearman needs two sequences of equal length >= 2")
    rx, ry = _ranks(x), _ranks(y)
    mx, my = sum(rx) / len(rx), sum(ry) / len(ry)
    sxy = sum((a - mx) * (b - my) for a, b in zip(rx, ry, strict=True))
    sxx = sum((a - mx) ** 2 for a in rx)
    syy = sum((b - my) ** 2 for b in ry)
    if sxx == 0 or syy == 0:
        return math.nan
    return sxy / math.sqrt(sxx * syy)


def paired_t_test(a: Sequence[float], b: Sequence[float]) -> WelchResult:
    """The paired t-test of mean(a - b) == 0, two-sided (a[i] and b[i] share run i's seed).

    Returned as a WelchResult (t, df = n - 1, p)."""
    if len(a) != len(b) or len(a) < 2:
        raise ValueError(
            f"the paired t-test needs two samples of equal length >= 2, got {len(a)} and {len(b)}"
        )
    d = summarise([x - y for x, y in zip(a, b, strict=True)])
    if d.sd == 0.0:
        return WelchResult(
            0.0 if d.mean == 0 else math.copysign(math.inf, d.mean), d.n - 1.0, float(d.mean == 0)
        )
    t = d.mean / d.se
    return WelchResult(t, d.n - 1.0, t_sf_two_sided(t, d.n - 1.0))


@dataclass(frozen=True)
class Estimate:
    """A statistic of the seed means with its interval (and, for a t interval, its se and df)."""

    value: float  # the statistic of the observed means
    lo: float
    hi: float
    se: float = math.nan
    df: float = math.nan

    @property
    def known(self) -> bool:
        return not any(math.isnan(x) for x in (self.value, self.lo, self.hi))

    def covers(self, truth: float) -> bool:
        return self.known and self.lo <= truth <= self.hi

    def text(self, digits: int = 3) -> str:
        if math.isnan(self.value):
            return "—"
        if math.isnan(self.lo) or math.isnan(self.hi):
            return f"{self.value:.{digits}f} [no interval]"
        return f"{self.value:.{digits}f} [{self.lo:.{digits}f}, {self.hi:.{digits}f}]"


def bootstrap_means(values: Sequence[float] | np.ndarray, n_boot: int, seed: int, label: str) -> np.ndarray:
    """Row 0: the mean of `values`; rows 1..n_boot: means of resamples of them.

    `values` holds one value per seed, or one row per seed (then every column
    is resampled with the same seeds, as Xi and Theta of one run belong together).

    Resampling is over the seeds of one grid point. The deviations from the
    mean are scaled by sqrt(n / (n - 1)) first, so the resampled means have
    the variance s^2 / n of the sample mean instead of the plain bootstrap's
    (n - 1) / n of it. With one value there is no spread to resample: rows
    1.. are nan. The generator is seeded by `seed` and `label` (the point),
    so the result does not depend on which point was resampled first.
    """
    x = np.asarray(values, dtype=float)
    n = len(x)
    out = np.full((n_boot + 1, *x.shape[1:]), np.nan)
    if n == 0:
        return out
    mean = x.mean(axis=0)
    out[0] = mean
    if n == 1:
        return out
    scaled = mean + (x - mean) * math.sqrt(n / (n - 1))
    digest = hashlib.sha256(f"{seed}|{label}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    out[1:] = scaled[rng.integers(0, n, size=(n_boot, n))].mean(axis=1)
    return out


# How far one point's mean is moved, in its standard errors, to read a
# statistic's dependence on it (its linearisation, for the degrees of freedom).
NUDGE = 1e-3


@dataclass(frozen=True)
class Layout:
    """The rows of a point's draws: row 0 the observed mean, rows 1..n_boot the
    bootstrap, then one row per point p of the table with p's mean moved by
    NUDGE standard errors (every other point's row there is its mean).

    A statistic computed row-wise on such draws carries, beside its bootstrap,
    its own linearisation: (row_p - row_0) / NUDGE is its change per standard
    error of point p, whose square is p's share of the statistic's variance."""

    n_boot: int
    dof: np.ndarray  # (P,) n_p - 1 of each point (0: one seed)

    @property
    def points(self) -> int:
        return len(self.dof)


def point_draws(
    values: Sequence[float] | np.ndarray, layout: Layout, index: int, seed: int, label: str
) -> np.ndarray:
    """One point's draws in `layout` (it is point `index` of the table)."""
    x = np.asarray(values, dtype=float)
    boot = bootstrap_means(x, layout.n_boot, seed, label)
    nudged = np.repeat(boot[:1], layout.points, axis=0)
    if len(x) >= 2:
        nudged[index] = boot[0] + NUDGE * x.std(axis=0, ddof=1) / math.sqrt(len(x))
    return np.concatenate([boot, nudged])


def welch_df(shares: np.ndarray, dof: np.ndarray) -> float:
    """Welch-Satterthwaite degrees of freedom of a sum of variance shares with
    dof[p] degrees of freedom each; shares of points with dof 0 must be 0."""
    used = shares > 0
    if not used.any():
        return math.nan
    total = float(shares[used].sum())
    return total * total / float((shares[used] ** 2 / dof[used]).sum())


@functools.lru_cache(maxsize=4096)
def _t_crit(df: float, level: float) -> float:
    return t_quantile(0.5 + level / 2.0, df)


def t_interval(draws: np.ndarray, layout: Layout, level: float = 0.95, fewest: bool = False) -> Estimate:
    """The statistic (row 0) plus and minus t(df) standard errors.

    The standard error is the sd of the bootstrap rows, which follows the
    statistic through maxima, argmaxima and ratios. The degrees of freedom
    are Welch-Satterthwaite's over the points the statistic depends on,
    weighted by their shares of its linearised variance (`Layout`): with a
    handful of seeds a point, the t quantile, not the normal one, holds the
    level. nan bounds when a point has one seed (no spread to judge by)."""
    value = float(draws[0])
    boot = draws[1 : layout.n_boot + 1]
    if len(boot) < 2 or np.isnan(boot).any():
        return Estimate(value, math.nan, math.nan)
    se = float(np.std(boot, ddof=1))
    nudged = draws[layout.n_boot + 1 :]
    shares = ((nudged - draws[0]) / NUDGE) ** 2 if len(nudged) == layout.points else np.zeros(0)
    df = welch_df(shares, layout.dof) if len(shares) else math.nan
    if fewest and len(shares) and (shares > 0).any():
        # A ratio of differences (k*, the vertex of a parabola) is far from
        # linear in the means: the fewest degrees of freedom of the points it
        # depends on, not their Welch-Satterthwaite sum (tools/interval_coverage.py).
        df = float(layout.dof[shares > 0].min())
    if math.isnan(df):
        # The statistic is locally flat in every mean (an argmax at the end of
        # the grid, say) while its resamples move: the fewest degrees of
        # freedom of any point, the widest reading.
        positive = layout.dof[layout.dof > 0]
        df = float(positive.min()) if len(positive) else math.nan
    if se == 0.0 or math.isnan(df):
        return Estimate(value, value, value, se, df)
    half = _t_crit(round(df, 6), level) * se
    return Estimate(value, value - half, value + half, se, df)


def percentile_interval(draws: np.ndarray, level: float = 0.95, n_boot: int | None = None) -> Estimate:
    """The percentile bootstrap interval (rows 1..n_boot; all rows after 0 if None).

    Not what the claims are judged with (it covers less than its level with
    the few seeds of a grid point: tools/interval_coverage.py); kept for that comparison."""
    rest = draws[1:] if n_boot is None else draws[1 : n_boot + 1]
    if len(rest) == 0 or np.isnan(rest).any():
        return Estimate(float(draws[0]), math.nan, math.nan)
    tail = (1.0 - level) / 2.0 * 100.0
    lo, hi = np.percentile(rest, [tail, 100.0 - tail])
    return Estimate(float(draws[0]), float(lo), float(hi))
