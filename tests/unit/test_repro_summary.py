"""The report's summary says what drives a claim that misses, from the data."""

from __future__ import annotations

from zswarm.repro import report
from zswarm.repro.data import Cell, Table
from zswarm.repro.plan import FULL, K_MEMORY, V_MAIN
from zswarm.repro.robots import RobotExperiment, RobotRun, RobotSetup
from zswarm.repro.stats import WelchResult


def _run(memory: bool, tracking: float) -> RobotRun:
    return RobotRun(memory, 0, tracking, 0.0, 0.05, 0.04)


def test_claim7_driver_lists_xi_and_theta_along_memory() -> None:
    t = Table()
    for m, xi, theta in ((0, 0.80, 0.40), (20, 0.76, 0.49), (100, 0.69, 0.52)):
        t.cells[("nonevasive", V_MAIN, 1, m, K_MEMORY)] = Cell([xi, xi], [theta, theta], [1, 2])
    text = report._drivers(t, FULL, None, None)[7]
    assert "M=0: Xi 0.800, Theta 0.400" in text
    assert "M=20: Xi 0.760 (+5.0 % loss), Theta 0.490" in text
    assert "M=100: Xi 0.690 (+13.8 % loss), Theta 0.520" in text


def test_claim10_driver_counts_the_two_peaks_and_quotes_the_larger_runs() -> None:
    setup = RobotSetup()
    ten = RobotExperiment(setup, [_run(True, 0.5)] * 10,
                          [_run(False, x) for x in (0.01, 0.02, 0.9, 0.85, 0.05, 0.3, 0.7, 0.01, 0.02, 0.88)],
                          WelchResult(0.5, 17.0, 0.5), 1.0)  # fmt: skip
    hundred = RobotExperiment(setup, [_run(True, 0.6)] * 100, [_run(False, 0.3)] * 100,
                              WelchResult(5.0, 190.0, 3e-6), 1.0, WelchResult(6.0, 99.0, 2e-8))  # fmt: skip
    arena = RobotExperiment(setup, [_run(True, 0.9)] * 100, [_run(False, 0.9)] * 100, None, 1.0,
                            WelchResult(0.0, 99.0, 1.0))  # fmt: skip
    sens = report.Sensitivity(
        [("chosen setup, 100 runs", setup, hundred), ("arena 3 m, 100 runs", setup, arena)]
    )
    text = report._drivers(Table(), FULL, ten, sens)[10]
    assert "5 of 10 runs tracked under 10 % and 4 over 60 %" in text
    assert "with 100 runs a condition" in text and "30.0 % without against 60.0 % with" in text
    assert "paired p = 2e-08" in text  # the chosen setup's 100 runs, not the last row's
    assert 10 not in report._drivers(Table(), FULL, None, None)
