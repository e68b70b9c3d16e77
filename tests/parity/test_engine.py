"""The fast engine against the plain reference step, and determinism."""

from __future__ import annotations

import dataclasses
import itertools
import random
import typing
from dataclasses import replace

import numpy as np
import pytest
from helpers import (
    PARITY_OPTIONS,
    assert_eventful,
    assert_same_agents,
    assert_same_targets,
    one_agent_rows,
    one_agent_step,
    parity_cases,
    parity_id,
    rows_to_agents,
)

from zswarm.core import rng
from zswarm.core.state import initial_world
from zswarm.core.step import Tally, step
from zswarm.params import Params
from zswarm.sim import engine

CHUNKS = (1, 2, 17, 80)  # engine calls of these lengths, repeated, also give the same bits


def literal_options() -> dict[str, tuple[str, ...]]:
    """Every Params field whose type is a Literal, with its values."""
    hints = typing.get_type_hints(Params)
    out = {}
    for f in dataclasses.fields(Params):
        values = typing.get_args(hints[f.name])
        if typing.get_origin(hints[f.name]) is typing.Literal:
            out[f.name] = values
    return out


def test_parity_option_sets_take_every_option_value() -> None:
    options = literal_options()
    assert {"policy", "evasion", "share", "speed_limit", "placement", "a_r_rule"} <= set(options)
    taken = {(name, getattr(Params(**o), name)) for o in PARITY_OPTIONS for name in options}  # type: ignore[arg-type]
    missing = [(name, v) for name, values in options.items() for v in values if (name, v) not in taken]
    assert not missing, f"no parity option set has {missing}: add one to tests/helpers.PARITY_OPTIONS"


def reference_neighbours(x: np.ndarray, k: int) -> np.ndarray:
    """Step 4 by a stable argsort (ties: the lower id), listed in ascending id."""
    dx = x[None, :, 0] - x[:, None, 0]
    dy = x[None, :, 1] - x[:, None, 1]
    d2 = dx * dx + dy * dy
    np.fill_diagonal(d2, np.inf)
    kk = min(k, len(x) - 1)
    return np.sort(np.argsort(d2, axis=1, kind="stable")[:, :kk], axis=1)


@pytest.mark.parametrize(("options", "steps"), parity_cases(500, in_turn=200, large=200))
def test_engine_reference_and_one_agent_path_give_the_same_bits(
    options: dict[str, object], steps: int
) -> None:
    """Every step: positions, velocities, a_R, tracking state and memory of the
    engine (one call, and calls of several lengths), the numpy reference step
    and the one-agent path of the agent processes are equal, not close.
    500 steps; 200 for the 50 agents updated in turn and the 150 agents, 500
    in the slow set (helpers.parity_cases)."""
    params = Params(steps=steps, seed=3, **options)  # type: ignore[arg-type]
    # Agents updated one after another choose their neighbours at their own
    # turn, and no agent process can run that (Params.require_sync): for
    # them the engine and the reference step are compared, every step.
    in_turn = params.update == "sequential"
    world = initial_world(params)
    fast = engine.run(world, params, params.steps, record=True, neighbours=True)
    assert fast.trace is not None and fast.trace.neighbours is not None
    rows = one_agent_rows(world.agents)
    chunked, lengths = world, itertools.cycle(CHUNKS)
    tally = Tally()
    for t in range(params.steps):
        if not in_turn:
            assert np.array_equal(fast.trace.neighbours[t], reference_neighbours(world.agents.x, params.k)), t
        before = world
        world, facts = step(world, params)
        tally.add(facts)
        assert world.agents.x.tobytes() == fast.trace.x[t].tobytes(), f"agents differ at step {t}"
        assert world.targets.y.tobytes() == fast.trace.y[t].tobytes(), f"targets differ at step {t}"
        assert np.array_equal(world.agents.tracking, fast.trace.tracking[t]), t
        if not in_turn:
            rows = one_agent_step(rows, world, before.t, params)
            assert_same_agents(rows_to_agents(rows), world.agents, f"one-agent path, step {t}")
        if chunked.t == t:
            chunked = engine.run(chunked, params, min(next(lengths), params.steps - t)).world
        if chunked.t == world.t:
            assert_same_agents(chunked.agents, world.agents, f"engine in chunks, step {t}")
            assert_same_targets(chunked.targets, world.targets, f"engine in chunks, step {t}")
    assert (tally.covered, tally.engaged) == (fast.covered, fast.engaged)
    assert_same_agents(fast.world.agents, world.agents, "engine, last step")
    assert_same_targets(fast.world.targets, world.targets, "engine, last step")
    assert fast.engaged > 0  # the run was not trivial: somebody saw a target
    if steps < 500:  # cut short (helpers.parity_cases): it still holds what the longer run adds
        assert_eventful(fast.trace.tracking, parity_id(options))


def test_agents_updated_in_turn_see_those_before_them_moved() -> None:
    """update = sequential differs from the synchronous step, and agent 1's
    step sees agent 0 where it has just moved: stepped in turn by hand (one
    agent's decision on the swarm as it stands, then its move), the rows are
    the reference's and the engine's."""
    from zswarm.core import phases

    params = Params(n_agents=6, k=2, arena=4.0, rho=0.5, seed=2, update="sequential", steps=30)
    sync = replace(params, update="sync")
    world = initial_world(params)
    for _ in range(20):
        world, _ = step(world, params)
    a, t = world.agents, world.t
    targets, _ = phases.targets_see_and_move(world.targets, a.x, t, params)
    seen = phases.own_sighting(a, targets.y, t, params)
    snap = phases.offers(seen, t, params)  # what each offers: taken once, before anyone moves
    x = a.x.copy()
    for i in range(params.n_agents):
        d = phases.decision(replace(seen.row(i), x=x[i : i + 1].copy()), t, params, replace(snap, x=x))
        x[i] = phases.move(d.x, d.v, params)[0]
    moved, _ = step(world, params)
    assert moved.agents.x.tobytes() == x.tobytes()
    assert engine.run(world, params, 1).world.agents.x.tobytes() == x.tobytes()
    assert not np.array_equal(step(world, sync)[0].agents.x, x)


def test_drivers_that_move_agents_themselves_refuse_the_sequential_update() -> None:
    from zswarm.core import phases
    from zswarm.net.agent_step import AgentStep
    from zswarm.net.split import WorldStep
    from zswarm.params import ParamError

    params = Params(update="sequential")
    with pytest.raises(ParamError, match="update='sequential' is not allowed"):
        phases.decide_step(initial_world(params), params)
    with pytest.raises(ParamError, match="update"):
        WorldStep(params)
    with pytest.raises(ParamError, match="update"):
        AgentStep(0, params)


def test_engine_in_chunks_equals_one_call() -> None:
    params = Params(steps=600, seed=5)
    world = initial_world(params)
    whole = engine.run(world, params, 600)
    first = engine.run(world, params, 250)
    second = engine.run(first.world, params, 350)
    assert np.array_equal(whole.world.agents.x, second.world.agents.x)
    assert whole.covered == first.covered + second.covered


def test_engine_random_numbers_equal_the_core_stream() -> None:
    key = np.uint64(rng.stream_key(11, rng.AGENT_R))
    ids = np.array([0, 1, 7, 49])
    for t in (0, 1, 12345):
        core = rng.uniform(11, rng.AGENT_R, ids, t)
        fast = [engine.uniform(key, int(i), t) for i in ids]
        assert core.tolist() == fast
    draws = rng.uniform(0, rng.AGENT_R, np.arange(10_000), 0)
    assert draws.min() >= 0.0 and draws.max() < 1.0
    assert abs(draws.mean() - 0.5) < 0.01


def test_same_seed_same_trajectory_and_different_seeds_differ() -> None:
    a = engine.run(initial_world(Params(seed=1)), Params(seed=1), 300, record=True).trace
    b = engine.run(initial_world(Params(seed=1)), Params(seed=1), 300, record=True).trace
    c = engine.run(initial_world(Params(seed=2)), Params(seed=2), 300, record=True).trace
    assert a is not None and b is not None and c is not None
    assert np.array_equal(a.x, b.x) and np.array_equal(a.y, b.y)
    assert not np.allclose(a.x, c.x)


def test_result_does_not_depend_on_agent_order() -> None:
    # Permute the rows (each agent keeps its id, hence its random stream):
    # the synchronous update must give every agent the same motion.
    params = Params(seed=4, n_agents=20, k=6)
    world = initial_world(params)
    for _ in range(50):
        world, _ = step(world, params)
    order = np.random.default_rng(0).permutation(params.n_agents)
    shuffled = replace(world, agents=world.agents.take(order))
    a, _ = step(world, params)
    b, _ = step(shuffled, params)
    assert np.allclose(a.agents.x[order], b.agents.x, atol=1e-12, rtol=0)
    assert np.array_equal(a.agents.tracking[order], b.agents.tracking)


def test_one_row_stepped_alone_equals_that_row_of_the_batch() -> None:
    from zswarm.core import agents as rules

    params = Params(seed=6, n_agents=15, k=4)
    world = initial_world(params)
    for _ in range(40):
        world, _ = step(world, params)
    a, t = world.agents, world.t
    share_p, share_t = rules.shared_memory(a.p_self, a.t_self, a.p_att, a.t_att, t, params)
    cands = rules.Candidates(ids=a.ids, x=a.x, share_p=share_p, share_t=share_t)
    batch = rules.decide(a, cands, t, params)
    for i in range(params.n_agents):
        alone = rules.decide(a.row(i), cands, t, params)
        assert np.array_equal(alone.v[0], batch.v[i])
        assert alone.t_att[0] == batch.t_att[i]


def test_global_random_state_is_left_alone() -> None:
    np_state = np.random.get_state()
    py_state = random.getstate()
    params = Params(steps=100)
    engine.run(initial_world(params), params, 100)
    world = initial_world(params)
    step(world, params)
    assert random.getstate() == py_state
    after = np.random.get_state()
    assert np_state[0] == after[0] and np.array_equal(np_state[1], after[1])  # type: ignore[index]


@pytest.mark.parametrize("k", [1, 3, 4, 7, 8])
def test_engine_breaks_distance_ties_like_the_reference(k: int) -> None:
    # A square lattice: every agent has 4 neighbours at the same distance,
    # then 4 more, so the k-th place is often shared; ids must decide.
    params = Params(n_agents=25, k=k, seed=8, v_target=0.0, policy="nonevasive")
    lattice = np.array([[5.0 + 2.0 * (i % 5), 5.0 + 2.0 * (i // 5)] for i in range(25)])
    world = initial_world(params)
    world = replace(world, agents=replace(world.agents, x=lattice))
    fast = engine.run(world, params, 30, record=True, neighbours=True)
    assert fast.trace is not None and fast.trace.neighbours is not None
    for t in range(30):
        assert np.array_equal(fast.trace.neighbours[t], reference_neighbours(world.agents.x, k)), t
        world, _ = step(world, params)
        assert world.agents.x.tobytes() == fast.trace.x[t].tobytes(), f"step {t}"


def random_layout(g: np.random.Generator, n: int, arena: float) -> np.ndarray:
    """Agent positions with many exact distance ties and coincident agents."""
    kind = int(g.integers(4))
    if kind == 0:
        return g.uniform(1.0, arena - 1.0, (n, 2))
    if kind == 1:  # a lattice: equal distances everywhere
        return arena / 2 + g.integers(-4, 5, (n, 2)) * 0.5
    if kind == 2:  # a few sites, several agents on each
        sites = g.uniform(1.0, arena - 1.0, (max(1, n // 5), 2))
        return sites[g.integers(0, len(sites), n)]
    # a tight cluster, pairs closer than the repulsion floor
    return arena / 2 + g.normal(0.0, 1e-3, (n, 2))


def test_engine_neighbour_choice_is_a_stable_argsort_over_random_configurations() -> None:
    """Step 4 of the compiled loop (its reuse of last step's set included)
    against the reference's rule at every step of many short runs."""
    g = np.random.Generator(np.random.PCG64(4))
    ties = reused = 0
    for run in range(60):
        n = int(g.integers(2, 40))
        params = Params(
            n_agents=n,
            k=int(g.integers(1, n)),
            arena=10.0,
            v_agent=float(g.choice([0.1, 0.01, 0.5])),
            policy="nonevasive",
            seed=run,
        )
        world = initial_world(params)
        world = replace(world, agents=replace(world.agents, x=random_layout(g, n, params.arena)))
        steps = 12
        fast = engine.run(world, params, steps, record=True, neighbours=True)
        assert fast.trace is not None and fast.trace.neighbours is not None
        frames = np.concatenate([world.agents.x[None], fast.trace.x[:-1]])
        previous = None
        for t in range(steps):
            want = reference_neighbours(frames[t], params.k)
            assert np.array_equal(fast.trace.neighbours[t], want), (run, t, params)
            d2 = ((frames[t][None] - frames[t][:, None]) ** 2).sum(axis=2)
            np.fill_diagonal(d2, np.inf)
            kk = min(params.k, n - 1)
            cut = np.sort(d2, axis=1)
            ties += int((cut[:, kk - 1] == cut[:, kk]).sum()) if kk < n - 1 else 0
            reused += previous is not None and bool(np.array_equal(previous, want))
            previous = want
    assert ties > 100 and reused > 100, (ties, reused)


def test_a_r_rule_decides_whether_tracking_agents_end_below_a_r_min() -> None:
    # Targets no faster than the agents: much of the swarm tracks much of the time.
    base = Params(v_target=0.1, policy="nonevasive", k=5, steps=3000, seed=2)
    spec = engine.run(initial_world(base), base, base.steps).world.agents
    low = spec.a_r < base.a_r_min
    assert low.sum() >= 5, spec.a_r
    assert (spec.a_r[low] > base.a_r_min - base.delta_track).all()
    bounded_params = base.replace(a_r_rule="bounded")
    bounded = engine.run(initial_world(bounded_params), bounded_params, base.steps).world.agents
    assert bounded.tracking.sum() >= 5
    assert ((bounded.a_r >= base.a_r_min) & (bounded.a_r <= base.a_r_max)).all()
