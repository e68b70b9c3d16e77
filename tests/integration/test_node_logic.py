"""The node logic seam, in-process (no Zenoh): the world's and the agents'
halves of a tick, with every message through the wire, equal the simulator;
and membership changes behave as documented."""

from __future__ import annotations

import numpy as np
import pytest

from zswarm.core.state import initial_agents, initial_world
from zswarm.net import wire
from zswarm.net.logic import AgentLogic, CandidateRows, WorldLogic
from zswarm.params import Params
from zswarm.sim import engine

P = Params(n_agents=8, k=4, arena=8.0, steps=200, seed=5)


def one_tick(world: WorldLogic, agents: dict[int, AgentLogic], roster: list[int], hub: bool = False) -> None:
    """One lockstep tick; with `hub`, the states travel as one Bundle."""
    p = world.params
    states = {}
    for o in world.observe(roster, lockstep=True, wait=0.5):
        o = wire.decode_obs(o.encode(), o.id, p.arena, p.n_agents, p.n_targets)
        st = agents[o.id].observe(o)
        states[st.id] = wire.decode_state(st.encode(), st.id, p.arena, p.n_agents)
    bundle = wire.decode_bundle(wire.Bundle.of(world.t, list(states.values())).encode(), p.arena, p.n_agents)
    cmds = {}
    for i in roster:
        others = [st for j, st in states.items() if j != i]
        if hub:
            rows = CandidateRows.of_bundle(bundle, states[i], oldest=world.t)
        else:
            rows = CandidateRows.of_states([states[i], *others])
        cmds[i] = wire.decode_cmd(agents[i].decide(world.t, rows).encode(), i, p.n_agents)
    world.advance(cmds)


@pytest.mark.parametrize("hub", [False, True], ids=["direct", "hub"])
def test_split_step_equals_the_simulator_bit_for_bit(hub: bool) -> None:
    ref = engine.run(initial_world(P), P, P.steps, record=True)
    assert ref.trace is not None and ref.engaged > 0
    world = WorldLogic(P)
    agents = {i: AgentLogic(i, P) for i in range(P.n_agents)}
    for t in range(P.steps):
        one_tick(world, agents, list(range(P.n_agents)), hub)
        assert np.array_equal(world.x, ref.trace.x[t])
    assert (world.tally.covered, world.tally.engaged) == (ref.covered, ref.engaged)


def test_an_absent_agent_keeps_its_pose_and_rejoins_with_initial_memory() -> None:
    world = WorldLogic(P)
    agents = {i: AgentLogic(i, P) for i in range(P.n_agents)}
    everyone = list(range(P.n_agents))
    for _ in range(30):
        one_tick(world, agents, everyone)
    kept = world.x[3].copy()
    for _ in range(10):
        one_tick(world, agents, [i for i in everyone if i != 3])
    assert np.array_equal(world.x[3], kept)
    agents[3] = AgentLogic(3, P)  # a restarted process
    obs = {o.id: o for o in world.observe(everyone, lockstep=True, wait=0.5)}
    assert obs[3].joined and not obs[2].joined
    assert obs[3].x == (kept[0], kept[1])
    fresh = AgentLogic(3, P).fresh(obs[3].x).to_agents()
    row = initial_agents(P).row(3)
    for name in ("v", "a_r", "p_self", "t_self", "p_att", "t_att", "tracking"):
        assert np.array_equal(getattr(fresh, name), getattr(row, name)), name


def test_the_world_clips_excessive_speeds_and_moves_silent_agents_by_zero() -> None:
    world = WorldLogic(P)
    start = world.x.copy()
    world.observe([0, 1], lockstep=True, wait=0.5)
    world.advance({0: wire.Cmd(0, 0, (10.0, 0.0), False)})  # 1 sent nonsense speed, 2 nothing
    assert (
        np.isclose(np.hypot(*(world.x[0] - start[0])), P.v_agent) or world.x[0, 0] == P.arena - P.radius / 2
    )
    assert np.array_equal(world.x[1], start[1])
