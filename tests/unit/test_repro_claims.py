"""Claim evaluation on synthetic data whose answer is known by construction."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any, cast

import numpy as np
import pytest

from zswarm.repro import claims
from zswarm.repro.data import Table, optimum_k, optimum_k_rows, optimum_k_window
from zswarm.repro.plan import FULL, QUICK, Grid, base_params, plan
from zswarm.repro.stats import NUDGE, Estimate, Layout, t_interval, t_quantile

GRID = Grid(
    name="synthetic",
    steps=100,
    seeds=2,
    ks=(1, 2, 4, 8, 16, 32, 49),
    speeds=(0.1, 0.2, 0.3),
    targets=(1, 2, 3),
    memories=(0, 5, 20, 100, 2000),
    memories_mk=(0, 5, 20, 2000),
)

Model = Callable[[str, float, int, int, int], tuple[float, float]]


def paper_like(policy: str, v: float, j: int, m: int, k: float) -> tuple[float, float]:
    """Xi and Theta shaped the way the paper describes: every claim 1-9 holds."""
    ev = policy == "evasive"
    theta = (0.4 if ev else 0.6) * (1 - math.exp(-k / 6))
    if math.isclose(v, 0.1):
        return (0.95 if ev else 0.97), theta
    kstar = (8.0 if ev else 16.0) / j * (20 / (m + 20)) ** 0.1 if m > 0 else (8.0 if ev else 16.0) / j
    peak = (0.7 if ev else 0.8) * (0.2 / v) / j**0.5
    if ev:
        peak *= 0.15 if m == 0 else math.exp(-(math.log(m / 50) ** 2) / (4 if m < 50 else 18))  # steep rise
    else:
        peak *= 1 / (1 + m / 2000)
    return peak * math.exp(-(math.log(k / kstar) ** 2) / (2 * 1.2**2)), theta


def records(model: Model, grid: Grid = GRID, noise: float = 0.001) -> list[dict[str, Any]]:
    out = []
    for run in plan(grid).runs:
        p = run.params
        xi, theta = model(p.policy, p.v_target, p.n_targets, p.memory, p.k)
        e = noise * (1 if run.replicate % 2 else -1)  # known seed noise: exact means
        e_theta = -e if p.policy == "evasive" else e  # not the same noise as Xi's for both policies
        out.append({"params": p.to_dict(), "seed": p.seed, "xi": xi + e, "theta": theta + e_theta})
    return out


def verdicts(
    model: Model, robots: claims.RobotOutcome | None = None, noise: float = 0.001
) -> dict[int, claims.Verdict]:
    table = Table.from_records(records(model, noise=noise))
    return {v.number: v for v in claims.evaluate(table, GRID, robots)}


def _with(policy_model: Callable[..., tuple[float, float] | None]) -> Model:
    """paper_like, except where policy_model returns a value."""

    def model(policy: str, v: float, j: int, m: int, k: int) -> tuple[float, float]:
        got = policy_model(policy, v, j, m, k)
        return got if got is not None else paper_like(policy, v, j, m, k)

    return model


def _swap_policies(policy: str, v: float, j: int, m: int, k: int) -> tuple[float, float]:
    other = "nonevasive" if policy == "evasive" else "evasive"
    xi, _ = paper_like(other, v, j, m, k)
    return xi * (0.9 if policy == "evasive" else 1.0), paper_like(policy, v, j, m, k)[1]


def _scaled_kstar(factor: Callable[[int, int], float]) -> Model:
    """paper_like with k* of every curve multiplied by factor(J, M)."""

    def model(policy: str, v: float, j: int, m: int, k: int) -> tuple[float, float]:
        if math.isclose(v, 0.1):
            return paper_like(policy, v, j, m, k)
        return paper_like(policy, v, j, m, max(1e-9, k / factor(j, m)))[0], paper_like(policy, v, j, m, k)[1]

    return model


# For each claim, data that breaks exactly what the claim says.
BROKEN: dict[int, Model] = {
    1: lambda p, v, j, m, k: (0.5, 0.3),  # flat in k: no optimum anywhere
    2: lambda p, v, j, m, k: paper_like(p, 0.4 - v if v > 0.1 else v, j, m, k),  # faster is tracked better
    3: _swap_policies,
    4: lambda p, v, j, m, k: (paper_like(p, v, j, m, k)[0], 0.01 * k),  # Theta grows without limit
    5: _scaled_kstar(lambda j, m: float(j * j)),  # more targets, higher k*
    6: _with(lambda p, v, j, m, k: (0.99, 0.3) if p == "evasive" and m == 0 else None),  # M = 0 wins
    7: _with(lambda p, v, j, m, k: (0.5, 0.3) if p == "nonevasive" and 0 < m <= 100 else None),
    8: _scaled_kstar(lambda j, m: (1 + m / 20) ** 0.6),  # longer memory, higher k*
    9: lambda p, v, j, m, k: (paper_like(p, v, j, m, k)[0], 0.9 if p == "evasive" else 0.1),
}


@pytest.mark.parametrize("n", range(1, 10))
def test_each_claim_can_pass_fail_and_be_inconclusive(n: int) -> None:
    ok = verdicts(paper_like)[n]
    assert ok.status == "PASS", [c.text for c in ok.checks if not c.ok]
    broken = verdicts(BROKEN[n])[n]
    assert broken.status == "FAIL", [c.text for c in broken.checks]
    # The paper's shapes under seed noise far larger than the effects: the seeds cannot tell.
    noisy = verdicts(paper_like, noise=1.0)[n]
    assert noisy.status == "INCONCLUSIVE", [(c.status, c.text) for c in noisy.checks]


class OnePoint:
    """Draws of one point with 10 seeds: row 0, 99 resamples, one nudge row."""

    layout = Layout(99, np.array([9.0]))

    def estimate(self, rows: np.ndarray) -> Estimate:
        return t_interval(rows, self.layout, claims.CONFIDENCE)


def test_a_check_reads_the_t_interval_against_the_threshold() -> None:
    boot = np.linspace(0.3, 0.7, 99)
    base = np.array([0.5, *boot, 0.5 + NUDGE * 0.1])
    d = cast(claims.Draws, OnePoint())
    half = t_quantile(0.975, 9) * float(np.std(boot, ddof=1))  # t with the point's n - 1 = 9 df
    assert claims.check(d, "x", base, 0.5 - half - 0.01).status == "PASS"
    assert claims.check(d, "x", base, 0.5 - half + 0.01).status == "INCONCLUSIVE"
    assert claims.check(d, "x", base, 0.8).status == "FAIL"
    assert claims.check(d, "x", base, 0.8, above=False).status == "PASS"
    assert claims.check(d, "x", base, 0.2, above=False).status == "FAIL"
    one_seed = np.array([0.5, *[math.nan] * 99, 0.5])
    assert claims.check(d, "x", one_seed, 0.0).status == "INCONCLUSIVE"
    text = claims.check(d, "x", base, 0.2, detail="seen").text
    assert f"x (seen) = 0.500 [{0.5 - half:.3f}, {0.5 + half:.3f}], claim > 0.2" in text


def test_verdict_of_a_claim_combines_its_checks() -> None:
    p, f, i = (claims.Check("c", s) for s in ("PASS", "FAIL", "INCONCLUSIVE"))
    assert claims.combine([p, p]) == "PASS"
    assert claims.combine([p, i]) == "INCONCLUSIVE"
    assert claims.combine([i, f, p]) == "FAIL"


def test_the_bootstrap_is_deterministic_and_leaves_global_random_state_alone() -> None:
    import pickle
    import random

    table = Table.from_records(records(paper_like, noise=0.05))
    before = (random.getstate(), pickle.dumps(np.random.get_state()))
    a = claims.kstar_estimate(claims.Draws(table), "evasive", 0.2, 1, 20, GRID.ks)
    d = claims.Draws(table)
    d.xi("nonevasive", 0.3, 1, 20, 49)  # another point first: each point has its own generator
    b = claims.kstar_estimate(d, "evasive", 0.2, 1, 20, GRID.ks)
    assert a == b
    assert a.lo < a.value < a.hi
    assert random.getstate() == before[0]
    assert pickle.dumps(np.random.get_state()) == before[1]
    other = claims.Draws(table, seed=1).xi("evasive", 0.2, 1, 20, 8)
    assert not np.array_equal(other, claims.Draws(table).xi("evasive", 0.2, 1, 20, 8))


def test_claim_6_compares_slopes_per_decade_of_m() -> None:
    ms = [1, 10, 100, 1000]
    # rise 0.3 over one decade, fall 0.3 over two: steeper rise, slower fall
    rise, fall = claims.per_decade(np.array([[0.3], [0.6], [0.45], [0.3]]), ms)
    assert rise[0] == pytest.approx(0.3)
    assert fall[0] == pytest.approx(0.15)
    # the same totals the other way round: the fall is the steeper one
    rise, fall = claims.per_decade(np.array([[0.3], [0.45], [0.6], [0.3]]), ms)
    assert rise[0] == pytest.approx(0.15)
    assert fall[0] == pytest.approx(0.3)


def test_claim_1_ignores_the_sparse_k_at_equal_speed() -> None:
    def sparse_dip(policy: str, v: float, j: int, m: int, k: int) -> tuple[float, float]:
        xi, theta = paper_like(policy, v, j, m, k)
        if math.isclose(v, 0.1) and k <= claims.SPARSE_K_MAX:
            xi = 0.05 * k  # the smallest few k track badly: not what the claim is about
        return xi, theta

    assert verdicts(sparse_dip)[1].status == "PASS"


def test_claim_2_skips_saturated_points() -> None:
    def tie_at_saturation(policy: str, v: float, j: int, m: int, k: int) -> tuple[float, float]:
        xi, theta = paper_like(policy, v, j, m, k)
        if math.isclose(v, 0.1):
            xi = 0.999 if policy == "evasive" else 0.998  # evasive "better", but both saturated
        return xi, theta

    out = verdicts(tie_at_saturation)[2]
    assert out.status == "PASS"
    assert not any("v_o/v_a=1:" in c.text for c in out.checks)


def test_robot_claim() -> None:
    good = claims.RobotOutcome([50, 52, 49, 51], [30, 31, 29, 32], p=0.0001)
    unresolved = claims.RobotOutcome([50, 52, 49, 51], [30, 31, 29, 32], p=0.2)
    worse = claims.RobotOutcome([30, 31, 29, 32], [50, 52, 49, 51], p=0.0001)
    assert verdicts(paper_like, good)[10].status == "PASS"
    assert verdicts(paper_like, unresolved)[10].status == "INCONCLUSIVE"
    assert verdicts(paper_like, worse)[10].status == "FAIL"
    assert verdicts(paper_like)[10].status == "NOT EVALUATED"


def test_missing_data_is_not_evaluated_never_passed() -> None:
    recs = [r for r in records(paper_like) if r["params"]["n_targets"] == 1 or r["params"]["k"] != 8]
    out = {v.number: v for v in claims.evaluate(Table.from_records(recs), GRID, None)}
    assert out[3].status == "NOT EVALUATED"
    assert out[5].status == "NOT EVALUATED"
    assert out[1].status == "PASS"
    narrow = replace(GRID, speeds=(0.2, 0.3))
    out = {
        v.number: v for v in claims.evaluate(Table.from_records(records(paper_like, narrow)), narrow, None)
    }
    assert out[1].status == "NOT EVALUATED"
    assert "v_o = v_a" in out[1].note


def test_optimum_k_refines_between_grid_points() -> None:
    t = Table.from_records(
        {
            "params": {"policy": "evasive", "v_target": 0.2, "n_targets": 1, "memory": 20, "k": k},
            "seed": 0,
            "xi": 1 - (math.log(k) - math.log(7)) ** 2,
            "theta": 0.0,
        }
        for k in (1, 2, 4, 8, 16, 32)
    )
    curve = t.over_k("evasive", 0.2, 1, 20, [1, 2, 4, 8, 16, 32])
    assert optimum_k(curve) == pytest.approx(7.0)  # a parabola in log k is fitted exactly
    rising = Table.from_records(
        {
            "params": {"policy": "evasive", "v_target": 0.2, "n_targets": 1, "memory": 20, "k": k},
            "seed": 0,
            "xi": k / 10,
            "theta": 0.0,
        }
        for k in (1, 2, 4)
    )
    assert optimum_k(rising.over_k("evasive", 0.2, 1, 20, [1, 2, 4])) == 4.0


def test_optimum_k_over_a_window_fits_every_point_in_it() -> None:
    ks = [4, 5, 6, 7, 8, 10]
    peak = np.array([[1 - (math.log(k) - math.log(6.5)) ** 2] for k in ks])
    assert optimum_k_window(ks, peak, 4, 8)[0] == pytest.approx(6.5)  # 10 lies outside the window
    # noise on one point moves the vertex less than the three-point rule moves it
    noisy = peak.copy()
    noisy[ks.index(7), 0] += 0.01
    window = optimum_k_window(ks, noisy, 4, 8)[0]
    three = optimum_k_rows(ks, noisy, ks.index(7))[0]
    assert abs(window - 6.5) < abs(three - 6.5)
    # a peak beyond the window is kept at the window's end; a valley gives the end rated higher
    rising = np.array([[-((math.log(k) - math.log(20)) ** 2)] for k in ks])
    assert optimum_k_window(ks, rising, 4, 8)[0] == pytest.approx(8.0)
    valley = np.array([[(math.log(k) - math.log(5.5)) ** 2 + (0.1 if k == 4 else 0.0)] for k in ks])
    assert optimum_k_window(ks, valley, 4, 8)[0] == pytest.approx(4.0)
    with pytest.raises(ValueError, match="needs 3"):
        optimum_k_window(ks, peak, 8, 10)


def test_kstar_reads_the_second_stages_window_when_it_was_run() -> None:
    grid_ks = (1, 2, 4, 8, 16, 32, 49)

    def rec(k: int) -> dict[str, Any]:
        return {"params": {"policy": "evasive", "v_target": 0.2, "n_targets": 1, "memory": 20, "k": k},
                "seed": 0, "xi": 1 - (math.log(k) - math.log(5.5)) ** 2, "theta": 0.0}  # fmt: skip

    first = claims.Draws(Table.from_records(rec(k) for k in grid_ks), n_boot=0)
    assert first.kstar("evasive", 0.2, 1, 20, grid_ks)[0] == pytest.approx(5.5)  # three grid points
    second = [rec(k) for k in (*grid_ks, 3, 5, 6, 7)]
    second[-1]["xi"] += 0.02  # a noisy k = 7: the rules now differ
    refined = claims.Draws(Table.from_records(second), n_boot=0)
    assert refined.refined_window("evasive", 0.2, 1, 20, grid_ks) == (2, 8)
    every = [1, 2, 3, 4, 5, 6, 7, 8, 16, 32, 49]
    means = refined.over_k("evasive", 0.2, 1, 20, every)
    got = refined.kstar("evasive", 0.2, 1, 20, grid_ks)[0]
    assert got == pytest.approx(optimum_k_window(every, means, 2, 8)[0])
    assert got != pytest.approx(optimum_k_rows(every, means, int(np.argmax(means[:, 0])))[0])
    # a window not wholly run (k = 6 missing) is no window: the three-point rule
    partial = claims.Draws(Table.from_records(r for r in second if r["params"]["k"] != 6), n_boot=0)
    assert partial.refined_window("evasive", 0.2, 1, 20, grid_ks) is None


def test_plan_runs_shared_points_once_with_distinct_seeds() -> None:
    p = plan(QUICK)
    seeds = [r.params.seed for r in p.runs]
    assert len(set(seeds)) == len(seeds)
    assert len(p.runs) < sum(p.by_experiment.values())  # shared points were merged
    b = base_params(FULL)
    assert (b.n_agents, b.arena, b.radius, b.v_agent, b.steps) == (50, 25.0, 1.0, 0.1, 100_000)
    assert FULL.fingerprint() != replace(FULL, steps=99).fingerprint()


def test_bad_grids_are_refused() -> None:
    from zswarm.params import ParamError

    with pytest.raises(ParamError, match="ks must lie"):
        replace(GRID, ks=(0, 1))
    with pytest.raises(ParamError, match="increasing"):
        replace(GRID, memories=(20, 0))
    with pytest.raises(ParamError, match="seeds"):
        replace(GRID, seeds=0)


def test_more_seeds_per_experiment_and_shared_points_take_the_larger_count() -> None:
    from zswarm.repro.plan import EXPERIMENTS

    p = plan(FULL)
    assert set(p.by_experiment) == set(EXPERIMENTS)
    reps: dict[tuple[object, ...], set[int]] = {}
    for r in p.runs:
        reps.setdefault(tuple(r.point.values()), set()).add(r.replicate)
    # k = 20, M = 20, v_o = 0.2, J = 1 is in every experiment: it gets the most seeds
    shared = ("evasive", 0.2, 1, 20, 20)
    assert reps[shared] == set(range(max(FULL.seeds_for(e) for e in EXPERIMENTS)))
    assert reps[("evasive", 0.1, 1, 20, 1)] == set(range(FULL.seeds))  # speed only
    # an explicit seed count holds everywhere; the first replicates keep their seeds
    one = FULL.with_overrides(seeds=1)
    assert all(one.seeds_for(e) == 1 for e in EXPERIMENTS)
    assert {r.params.seed for r in plan(one).runs} <= {r.params.seed for r in p.runs}


def test_bad_more_seeds_are_refused() -> None:
    from zswarm.params import ParamError

    with pytest.raises(ParamError, match="experiments"):
        replace(GRID, more_seeds=(("figure9", 4),))
    with pytest.raises(ParamError, match="fewer than"):
        replace(GRID, more_seeds=(("memory", 1),))
