"""The statistics of the reproduction against published values (no scipy needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zswarm.repro.stats import (
    Layout,
    betainc,
    bootstrap_means,
    paired_t_test,
    percentile_interval,
    point_draws,
    spearman,
    summarise,
    t_cdf,
    t_interval,
    t_quantile,
    t_sf_two_sided,
    welch_t_test,
)

# The paper's Table 1 (tracking %, 10 robot runs each).
WITHOUT = [39.0, 31.8, 47.1, 39.9, 37.6, 40.5, 32.9, 37.1, 30.8, 35.1]
WITH = [48.8, 63.8, 46.6, 44.0, 64.4, 37.0, 40.1, 58.4, 48.1, 42.8]


@pytest.mark.parametrize(
    ("a", "b", "x", "expected"),
    [
        (1.0, 1.0, 0.3, 0.3),  # I_x(1, 1) = x
        (2.5, 1.0, 0.6, 0.6**2.5),  # I_x(a, 1) = x^a
        (1.0, 3.0, 0.2, 1 - 0.8**3),  # I_x(1, b) = 1 - (1 - x)^b
        (7.0, 7.0, 0.5, 0.5),  # symmetry
        (0.5, 0.5, 0.25, 2 / math.pi * math.asin(0.5)),  # arcsine distribution
    ],
)
def test_betainc_closed_forms(a: float, b: float, x: float, expected: float) -> None:
    assert betainc(a, b, x) == pytest.approx(expected, abs=1e-13)


@pytest.mark.parametrize(
    ("t", "df", "cdf"),
    [
        # Student t critical values from standard tables (two-sided 5%, 1%, 0.1%).
        (2.228, 10, 0.975),
        (2.086, 20, 0.975),
        (4.032, 5, 0.995),
        (3.169, 10, 0.995),
        (12.706, 1, 0.975),
        (31.599, 2, 0.9995),
        (1.0, 1, 0.75),  # Cauchy: 1/2 + atan(1)/pi
        (0.0, 3.7, 0.5),
        (-2.228, 10, 0.025),
        (1.959964, 1e7, 0.975),  # the normal limit
    ],
)
def test_t_cdf_table_values(t: float, df: float, cdf: float) -> None:
    assert t_cdf(t, df) == pytest.approx(cdf, abs=2e-4)


def test_t_tails_agree_with_scipy_when_present() -> None:
    stats = pytest.importorskip("scipy.stats")
    for t in (-8.0, -1.3, 0.2, 2.5, 40.0):
        for df in (0.7, 1.0, 3.3, 13.3, 250.0):
            assert t_sf_two_sided(t, df) == pytest.approx(2 * stats.t.sf(abs(t), df), rel=1e-9, abs=1e-300)


def test_welch_on_the_papers_table() -> None:
    res = welch_t_test(WITH, WITHOUT)
    # Reference: t, Welch-Satterthwaite df and p computed with scipy 1.17 ttest_ind(equal_var=False).
    assert res.t == pytest.approx(3.5796343578115, rel=1e-10)
    assert res.df == pytest.approx(13.298749289687, rel=1e-10)
    assert res.p == pytest.approx(0.0032504700857549, rel=1e-8)
    assert summarise(WITHOUT).mean == pytest.approx(37.18)
    assert summarise(WITH).mean == pytest.approx(49.4)


def test_welch_edge_cases() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        welch_t_test([1.0], [1.0, 2.0])
    assert welch_t_test([1.0, 1.0], [1.0, 1.0]).p == 1.0
    assert welch_t_test([2.0, 2.0], [1.0, 1.0]).p == 0.0


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="a > 0"):
        betainc(0.0, 1.0, 0.5)
    with pytest.raises(ValueError, match="0 <= x <= 1"):
        betainc(1.0, 1.0, 1.5)
    with pytest.raises(ValueError, match="degrees of freedom"):
        t_cdf(1.0, 0.0)


def test_spearman() -> None:
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    assert spearman([1, 2, 3], [1, 3, 2]) == pytest.approx(0.5)
    assert math.isnan(spearman([1, 2, 3], [5, 5, 5]))


def test_betainc_welch_and_t_quantile_agree_with_scipy_when_present() -> None:
    special = pytest.importorskip("scipy.special")
    stats = pytest.importorskip("scipy.stats")
    for a, b, x in ((0.5, 0.5, 0.3), (2.0, 7.5, 0.2), (30.0, 0.5, 0.97), (1.5, 40.0, 0.01)):
        assert betainc(a, b, x) == pytest.approx(float(special.betainc(a, b, x)), rel=1e-10)
    ref = stats.ttest_ind(WITH, WITHOUT, equal_var=False)
    assert welch_t_test(WITH, WITHOUT).p == pytest.approx(float(ref.pvalue), rel=1e-9)
    for p in (0.9, 0.975, 0.995):
        for df in (1.0, 2.0, 4.5, 30.0):
            assert t_quantile(p, df) == pytest.approx(float(stats.t.ppf(p, df)), rel=1e-8)


def test_t_interval_half_width() -> None:
    s = summarise([1.0, 2.0, 3.0])
    assert s.half_width() == pytest.approx(4.302652729 * 1.0 / math.sqrt(3), rel=1e-8)
    assert math.isnan(summarise([1.0]).half_width())
    assert t_quantile(0.025, 10) == pytest.approx(-2.228139, abs=1e-5)
    with pytest.raises(ValueError, match="0 < p < 1"):
        t_quantile(1.0, 3)


def test_bootstrap_over_seeds_has_the_variance_of_the_mean() -> None:
    values = [0.2, 0.5, 0.4, 0.9, 0.3]
    draws = bootstrap_means(values, 20000, seed=3, label="point")
    s = summarise(values)
    assert draws[0] == pytest.approx(s.mean)
    assert float(np.std(draws[1:])) == pytest.approx(
        s.se, rel=0.03
    )  # not the plain bootstrap's sqrt(4/5) of it
    again = bootstrap_means(values, 20000, seed=3, label="point")
    assert np.array_equal(draws, again)
    assert not np.array_equal(draws, bootstrap_means(values, 20000, seed=3, label="another point"))
    est = percentile_interval(draws)
    assert est.lo < s.mean < est.hi
    assert est.hi - est.lo == pytest.approx(2 * 1.96 * s.se, rel=0.05)
    one = percentile_interval(bootstrap_means([0.5], 100, seed=0, label="p"))
    assert one.value == 0.5 and not one.known
    joint = bootstrap_means(np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0]]), 50, seed=0, label="p")
    assert np.allclose(joint[:, 1], 10 * joint[:, 0])  # columns resampled with the same seeds


def test_t_interval_of_one_mean_is_students() -> None:
    values = [0.2, 0.5, 0.4, 0.9, 0.3]
    s = summarise(values)
    layout = Layout(20000, np.array([4.0]))
    draws = point_draws(values, layout, 0, seed=1, label="p")
    assert draws.shape == (20000 + 2,)
    est = t_interval(draws, layout)
    assert est.df == pytest.approx(4.0, rel=1e-6)  # Welch-Satterthwaite of one point: its n - 1
    assert est.hi - est.lo == pytest.approx(2 * t_quantile(0.975, 4) * s.se, rel=0.03)
    assert est.covers(s.mean) and not est.covers(s.mean + 3 * s.se * t_quantile(0.975, 4))


def test_t_interval_df_of_a_difference_follows_welch() -> None:
    a, b = [1.0, 2.0, 4.0], [0.5, 0.7, 0.4, 0.6, 0.55, 0.65]
    layout = Layout(4000, np.array([2.0, 5.0]))
    da, db = point_draws(a, layout, 0, 0, "a"), point_draws(b, layout, 1, 0, "b")
    est = t_interval(da - db, layout)
    w = welch_t_test(a, b)
    assert est.df == pytest.approx(w.df, rel=1e-3)
    assert est.value == pytest.approx(summarise(a).mean - summarise(b).mean)


def test_paired_t_test() -> None:
    a, b = [10.0, 12.0, 9.0, 14.0], [8.0, 11.0, 8.5, 11.0]
    r = paired_t_test(a, b)
    d = summarise([x - y for x, y in zip(a, b, strict=True)])
    assert r.df == 3 and r.t == pytest.approx(d.mean / d.se)
    assert r.p == pytest.approx(t_sf_two_sided(r.t, 3))
    assert paired_t_test([1.0, 2.0], [1.0, 2.0]).p == 1.0
    with pytest.raises(ValueError, match="equal length"):
        paired_t_test([1.0, 2.0], [1.0])
