"""The multi-run engine (zswarm.sim.lanes) against the engine run by run.

Every lane of a block must give, at every step, the bits its run gives alone
(positions, tracking, target positions, neighbour lists), and at the end
every field of the agents and targets and the covered and engaged counts;
the engine itself is held to the reference step by test_engine.py.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from helpers import PARITY_OPTIONS, assert_same_agents, assert_same_targets, parity_id

from zswarm.core.state import World, initial_world
from zswarm.params import ParamError, Params
from zswarm.repro import plan
from zswarm.sim import engine, lanes, runner, sweep

L = lanes.LANES


def assert_lane_equals_run(lane: engine.EngineResult, alone: engine.EngineResult, where: str) -> None:
    assert_same_agents(lane.world.agents, alone.world.agents, where)
    assert_same_targets(lane.world.targets, alone.world.targets, where)
    assert (lane.covered, lane.engaged, lane.world.t) == (alone.covered, alone.engaged, alone.world.t), where


def assert_same_trace(lane: engine.EngineResult, alone: engine.EngineResult, where: str) -> None:
    a, b = lane.trace, alone.trace
    assert a is not None and b is not None
    for t in range(b.x.shape[0]):
        assert a.x[t].tobytes() == b.x[t].tobytes(), f"{where}: agents differ at step {t}"
        assert a.y[t].tobytes() == b.y[t].tobytes(), f"{where}: targets differ at step {t}"
        assert np.array_equal(a.tracking[t], b.tracking[t]), f"{where}: tracking differs at step {t}"
        if b.neighbours is not None:
            assert a.neighbours is not None
            assert np.array_equal(a.neighbours[t], b.neighbours[t]), f"{where}: neighbours differ at step {t}"


def one_by_one(worlds: list[World], params: list[Params], steps: int, **kw: Any) -> list[engine.EngineResult]:
    return [engine.run(w, p, steps, **kw) for w, p in zip(worlds, params, strict=True)]


# The option sets a block compiles (update = sync, no evasive target on
# waypoints before its first contact); the others run alone (test below).
LANE_OPTIONS = [o for o in PARITY_OPTIONS if lanes.fits(Params(**o))]  # type: ignore[arg-type]


@pytest.mark.parametrize("options", LANE_OPTIONS, ids=parity_id)
def test_every_lane_gives_the_bits_of_its_run_alone_at_every_step(options: dict[str, object]) -> None:
    params = [Params(steps=300, seed=100 + s, **options) for s in range(L)]  # type: ignore[arg-type]
    worlds = [initial_world(p) for p in params]
    many = lanes.run(worlds, params, 300, record=True, neighbours=True)
    alone = one_by_one(worlds, params, 300, record=True, neighbours=True)
    for r in range(L):
        assert_same_trace(many[r], alone[r], f"lane {r}")
        assert_lane_equals_run(many[r], alone[r], f"lane {r}")
    assert sum(a.engaged for a in alone) > 0  # targets were seen: steps 5 and 6 ran


def varied(base: Params, r: int) -> Params:
    """Lane r of a block whose runs differ in every parameter a block lets
    differ (all but N)."""
    return base.replace(
        seed=7 + r,
        n_targets=(1, 3, 2)[r % 3],
        policy=("evasive", "nonevasive")[r % 2],
        evasion=("coast", "literal")[r // 2 % 2],
        share=("own", "relay")[r // 4 % 2],
        speed_limit=("clip", "normalise")[r % 3 == 0],
        a_r_rule=("spec", "bounded")[r % 3 == 1],
        placement=("uniform", "centre")[r % 4 == 3],
        v_target=(0.1, 0.2, 0.3)[r % 3],
        memory=(0, 3, 20, 200)[r % 4],
        d=(1, 6, 16)[r % 3],
        omega=(2.0, 1.0)[r % 2],
        c=(2.0, 0.5)[r // 2 % 2],
        turn_limit=(180.0, 30.0)[r // 3 % 2],
        rho=(1.0, 1.3)[r % 2],
        arena=(25.0, 18.0)[r // 2 % 2],
        t_limit=(10, 3)[r % 2],
        t_evade=(30, 0, 5)[r % 3],
        waypoint_period=(200, 40)[r % 2],
        a_r_min=(2.0, 1.0)[r % 2],
        delta_track=(0.75, 0.3)[r // 2 % 2],
    )


@pytest.mark.parametrize("ks", [(1, 2, 3, 5), (5, 20), (49,), (1, 49, 30, 7, 49, 12, 2, 49)])
def test_lanes_may_differ_in_every_parameter_but_n(ks: tuple[int, ...]) -> None:
    params = [varied(Params(k=ks[r % len(ks)], steps=400), r) for r in range(L)]
    worlds = [initial_world(p) for p in params]
    many = lanes.run(worlds, params, 400, record=True, neighbours=True)
    alone = one_by_one(worlds, params, 400, record=True, neighbours=True)
    for r in range(L):
        assert_same_trace(many[r], alone[r], f"lane {r} ({params[r]})")
        assert_lane_equals_run(many[r], alone[r], f"lane {r}")


@pytest.mark.parametrize("k", [1, 2, 7, 20, 28, 49])
def test_the_papers_size_over_long_runs(k: int) -> None:
    """N = 50 with the reproduction's settings, as its blocks run: chunks of
    one call after another, from the start and well into the run."""
    runs = [r.params for r in plan.plan(plan.FULL).runs if r.params.k == 20]
    params = [
        p.replace(k=k, steps=3000) for p in runs[:: len(runs) // L][:L]
    ]  # policies, speeds, memories, J
    worlds = [initial_world(p) for p in params]
    many, alone = worlds, worlds
    for n in (1, 999, 2000):
        res_many = lanes.run(many, params, n)
        res_alone = one_by_one(alone, params, n)
        for r in range(L):
            where = f"k = {k}, lane {r}, after {res_many[r].world.t} steps"
            assert_lane_equals_run(res_many[r], res_alone[r], where)
        many, alone = [x.world for x in res_many], [x.world for x in res_alone]


def test_a_block_of_fewer_runs_and_runs_of_several_blocks() -> None:
    for count in (1, 3, L + 3):
        params = [Params(n_agents=20, k=6, seed=s, steps=200) for s in range(count)]
        worlds = [initial_world(p) for p in params]
        many = lanes.run(worlds, params, 200)
        alone = one_by_one(worlds, params, 200)
        assert len(many) == count
        for r in range(count):
            assert_lane_equals_run(many[r], alone[r], f"{count} runs, run {r}")


def test_calls_in_chunks_equal_one_call() -> None:
    params = [Params(n_agents=30, k=8, seed=s, v_target=0.1, steps=300) for s in range(L)]
    worlds = [initial_world(p) for p in params]
    whole = lanes.run(worlds, params, 300)
    chunked, done = worlds, 0
    for n in itertools.cycle((1, 2, 17, 80)):
        n = min(n, 300 - done)
        chunked = [r.world for r in lanes.run(chunked, params, n)]
        done += n
        if done == 300:
            break
    for r in range(L):
        assert_same_agents(chunked[r].agents, whole[r].world.agents, f"lane {r}")
        assert_same_targets(chunked[r].targets, whole[r].world.targets, f"lane {r}")


def lattice_world(params: Params, shift: float) -> World:
    world = initial_world(params)
    grid = np.array([[5.0 + 2.0 * (i % 5) + shift, 5.0 + 2.0 * (i // 5)] for i in range(params.n_agents)])
    return replace(world, agents=replace(world.agents, x=grid))


@pytest.mark.parametrize("k", [1, 3, 4, 7, 8])
def test_distance_ties_go_to_the_lower_id_in_every_lane(k: int) -> None:
    # Square lattices: every agent has 4 neighbours at one distance, then 4
    # more, so the k-th place is often shared; ids must decide, lane by lane.
    params = [Params(n_agents=25, k=k, seed=8 + r, v_target=0.0, policy="nonevasive") for r in range(L)]
    worlds = [lattice_world(p, 0.25 * r) for r, p in enumerate(params)]
    many = lanes.run(worlds, params, 30, record=True, neighbours=True)
    alone = one_by_one(worlds, params, 30, record=True, neighbours=True)
    for r in range(L):
        assert_same_trace(many[r], alone[r], f"lane {r}")


def test_coincident_and_clustered_agents() -> None:
    g = np.random.Generator(np.random.PCG64(5))
    for n in (2, 3, 9, 33):
        params = [
            Params(n_agents=n, k=int(g.integers(1, n)), arena=10.0, policy="nonevasive", seed=r)
            for r in range(L)
        ]
        params = [p.replace(k=params[0].k) for p in params]
        worlds = []
        for r, p in enumerate(params):
            w = initial_world(p)
            if r % 3 == 0:  # a few sites, several agents on each
                sites = g.uniform(1.0, 9.0, (max(1, n // 4), 2))
                x = sites[g.integers(0, len(sites), n)]
            elif r % 3 == 1:  # a tight cluster, pairs closer than the repulsion floor
                x = 5.0 + g.normal(0.0, 1e-3, (n, 2))
            else:
                x = w.agents.x
            worlds.append(replace(w, agents=replace(w.agents, x=x)))
        many = lanes.run(worlds, params, 12, record=True, neighbours=True)
        alone = one_by_one(worlds, params, 12, record=True, neighbours=True)
        for r in range(L):
            assert_same_trace(many[r], alone[r], f"n = {n}, lane {r}")
            assert_lane_equals_run(many[r], alone[r], f"n = {n}, lane {r}")


def test_run_many_equals_run_one_in_all_but_timing() -> None:
    params = [Params(n_agents=20, k=4, steps=2500, seed=s) for s in range(5)]
    many = runner.run_many(params)
    for p, got in zip(params, many, strict=True):
        want = runner.run_one(p)
        assert (got.params, got.xi, got.theta, got.covered, got.engaged) == (
            want.params, want.xi, want.theta, want.covered, want.engaged,
        )  # fmt: skip
        assert got.wall_s > 0


def test_runs_that_cannot_share_a_block_are_refused_by_name() -> None:
    a, b = Params(n_agents=10, k=3), Params(n_agents=11, k=3)
    with pytest.raises(ValueError, match="share N: n_agents=11 and 10"):
        lanes.run([initial_world(a), initial_world(b)], [a, b], 5)
    late = replace(initial_world(a), t=4)
    with pytest.raises(ValueError, match="start at one step"):
        lanes.run([initial_world(a), late], [a, a], 5)
    with pytest.raises(ValueError, match="2 worlds but 1"):
        lanes.run([initial_world(a)] * 2, [a], 5)
    big = Params(n_agents=lanes.MAX_AGENTS + 1, k=3)
    with pytest.raises(ValueError, match=f"n_agents={big.n_agents}"):
        lanes.run([initial_world(big)], [big], 1)


@pytest.mark.parametrize(
    ("options", "why"),
    [
        ({"update": "sequential"}, "update='sequential'"),
        ({"evasive_start": "waypoints"}, "evasive_start='waypoints'"),
    ],
)
def test_a_step_or_target_a_block_does_not_compile_is_refused_and_runs_alone(
    options: dict[str, object], why: str
) -> None:
    p = Params(n_agents=12, k=4, steps=50, **options)  # type: ignore[arg-type]
    assert not lanes.fits(p) and not lanes.pays(p)
    with pytest.raises(ValueError, match=why):
        lanes.run([initial_world(p)], [p], 5)
    with pytest.raises(ParamError, match=why):
        runner.run_many([p])
    runs = [sweep.Run(params=p.replace(seed=s), point={}, replicate=s) for s in range(2 * L)]
    assert all(len(batch) == 1 for batch in sweep.batches(runs))  # each alone, in engine.run
