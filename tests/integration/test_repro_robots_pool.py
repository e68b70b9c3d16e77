"""The robot experiment over a pool of processes gives the runs it gives here,
seed for seed and bit for bit."""

from __future__ import annotations

from contextlib import closing
from dataclasses import replace

import numpy as np

from zswarm.repro.robots import RobotSetup, experiments
from zswarm.sim.executors import LocalPool

SETUP = RobotSetup()


def test_experiments_over_processes_equal_the_experiments_run_here() -> None:
    setups = [replace(SETUP, runs=2, duration_s=6.0), replace(SETUP, runs=1, duration_s=4.5, latency_s=0.0)]
    here = experiments(setups, base_seed=3)
    ends: list[None] = []
    with closing(LocalPool(2)) as pool:
        there = experiments(setups, base_seed=3, executor=pool, on_run=lambda: ends.append(None))
    assert len(ends) == 2 * (2 + 1)
    for a, b in zip(here, there, strict=True):
        assert a.setup == b.setup and a.welch == b.welch
        for ra, rb in zip(a.with_memory + a.without_memory, b.with_memory + b.without_memory, strict=True):
            assert (ra.seed, ra.tracking, ra.engagement, ra.robot_speed) == (
                rb.seed,
                rb.tracking,
                rb.engagement,
                rb.robot_speed,
            )
            assert (ra.path_x is None) == (rb.path_x is None)
            if ra.path_x is not None:
                assert np.array_equal(ra.path_x, rb.path_x) and np.array_equal(ra.path_y, rb.path_y)
