"""Every driver of the strategy runs the phases of a step in `zswarm.core.phases.ORDER`.

Each phase function (and the one-agent twin that an agent process runs
instead) is wrapped so that a call records its phase; then a step of each
driver must record the phases in ORDER: the reference step, the robot
experiment (whose phase 9 is its bodies), and the live swarm's split, where
each agent's own calls and the world's interleave and, seen from any one
agent, must still come in ORDER.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from helpers import PARITY_OPTIONS

from zswarm.core import one_agent, phases
from zswarm.core.state import initial_world
from zswarm.core.step import step
from zswarm.net.split import AgentStep, CandidateRows, WorldStep
from zswarm.params import Params
from zswarm.repro.robots import RobotSetup, run_robots

NAMES = [f.__name__ for f in phases.ORDER]
# The one-agent path's phases: what an agent process runs instead of the array phase.
TWINS: dict[Callable[..., Any], Callable[..., Any]] = {
    one_agent.engagement_one: phases.engagement,
    one_agent.sight_one: phases.own_sighting,
    one_agent.decide_one: phases.decision,
}

Calls = list[tuple[str, Any]]  # (phase, who: an agent id for the one-agent phases, else None)


def recording(monkeypatch: pytest.MonkeyPatch) -> Calls:
    """Wrap every phase and one-agent twin; the list their calls append to."""
    calls: Calls = []

    def wrap(module: Any, fn: Callable[..., Any], phase: str, who: Callable[..., Any]) -> None:
        def recorded(*args: Any, **kw: Any) -> Any:
            calls.append((phase, who(*args)))
            return fn(*args, **kw)

        monkeypatch.setattr(module, fn.__name__, recorded)

    for fn in phases.ORDER:
        wrap(phases, fn, fn.__name__, lambda *a: None)
    for fn, phase in TWINS.items():
        wrap(one_agent, fn, phase.__name__, lambda row, *a: row.id)
    return calls


def test_order_is_the_spec_steps_once_each() -> None:
    # docs/strategy.md's nine steps, 4 to 8 being one agent's decision.
    assert NAMES == ["targets_see_and_move", "engagement", "own_sighting", "decision", "move"]
    labels = [(f.__doc__ or "").split(" (")[0] for f in phases.ORDER]
    assert labels == ["Phase 1", "Phase 2", "Phase 3", "Phase 4-8", "Phase 9"]


@pytest.mark.parametrize("options", PARITY_OPTIONS)
def test_the_reference_step_runs_the_phases_in_order(monkeypatch: pytest.MonkeyPatch, options: Any) -> None:
    calls = recording(monkeypatch)
    params = Params.from_dict({"n_agents": 50, "k": 4, "seed": 5, **options})

    def order(n: int) -> list[str]:
        # Agents updated one after another: each decides, then moves, in turn.
        return NAMES[:3] + NAMES[3:] * n if params.update == "sequential" else NAMES

    world = initial_world(params)
    for _ in range(3):
        del calls[:]
        world, _ = step(world, params)
        assert [p for p, _ in calls] == order(params.n_agents)
    del calls[:]  # with agents absent too
    alive = np.ones(params.n_agents, dtype=np.bool_)
    alive[[2, 7]] = False
    step(world, params, alive)
    assert [p for p, _ in calls] == order(params.n_agents - 2)


def test_the_robot_experiment_runs_phases_1_to_8_then_its_bodies(monkeypatch: pytest.MonkeyPatch) -> None:
    setup = RobotSetup(duration_s=6.0, runs=1)  # 8 ticks
    calls = recording(monkeypatch)
    run_robots(setup, True, 3)
    ticks = setup.ticks(setup.duration_s)
    assert [p for p, _ in calls] == NAMES[:-1] * ticks


def lockstep_tick(world: WorldStep, agents: dict[int, AgentStep], roster: list[int]) -> None:
    obs = world.observe(roster, True, 1.0)
    states = [agents[o.id].observe(o) for o in obs]
    cands = CandidateRows.of_states(states)
    world.advance({i: agents[i].decide(world.t, cands) for i in roster})


def test_the_live_split_runs_the_phases_in_order_for_every_agent(monkeypatch: pytest.MonkeyPatch) -> None:
    params = Params(n_agents=6, k=3, arena=6.0, seed=3)
    world = WorldStep(params)
    agents = {i: AgentStep(i, params) for i in range(params.n_agents)}
    calls = recording(monkeypatch)
    for roster in ([0, 1, 2, 3, 4, 5], [0, 2, 3, 5], [0, 1, 2, 3, 4, 5]):
        del calls[:]
        lockstep_tick(world, agents, roster)
        # The world runs phases 1 and 9; the agents' phases run one-agent twins, one call each.
        assert {who for _, who in calls} == {None, *roster}
        assert all(phase in ("targets_see_and_move", "move") for phase, who in calls if who is None)
        for i in roster:
            assert [p for p, who in calls if who in (None, i)] == NAMES, f"agent {i}"


def test_the_split_reports_the_engagement_of_phase_2() -> None:
    # Each Cmd carries the S its agent held before its phase 4-8; the world counts them.
    params = Params(n_agents=8, k=3, arena=5.0, seed=2, memory=50)
    world = WorldStep(params)
    agents = {i: AgentStep(i, params) for i in range(params.n_agents)}
    roster = list(range(params.n_agents))
    reference = initial_world(params)
    for _ in range(60):
        obs = world.observe(roster, True, 1.0)
        states = [agents[o.id].observe(o) for o in obs]
        before = [agents[i].mem.tracking for i in roster]  # type: ignore[union-attr]
        cands = CandidateRows.of_states(states)
        facts, reported = world.advance({i: agents[i].decide(world.t, cands) for i in roster})
        reference, want = step(reference, params)
        assert reported == before and facts.engaged == sum(before) == want.engaged
    assert world.tally.engaged > 0  # the swarm did track


def test_decide_step_leaves_the_agents_where_they_were() -> None:
    params = Params(n_agents=10, k=3, seed=9)
    world = initial_world(params)
    world = replace(world, agents=replace(world.agents, v=np.full((10, 2), 0.05)))
    d = phases.decide_step(world, params)
    assert np.array_equal(d.agents.x, world.agents.x) and d.t == world.t
    stepped, facts = phases.step(world, params)
    assert np.array_equal(stepped.agents.x, phases.move(d.agents.x, d.agents.v, params))
    assert stepped.t == world.t + 1 and facts == d.facts
