"""The node logic seam, in-process (no Zenoh): the world's and the agents'
halves of a tick, with every message through the wire, equal the simulator;
and membership changes behave as documented."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from zswarm.core.state import initial_agents, initial_world
from zswarm.net import wire
from zswarm.net.agent_node import AgentNode
from zswarm.net.hub_node import HubNode
from zswarm.net.logic import AgentLogic, CandidateRows, StateStore, WorldLogic
from zswarm.net.world_node import Schedule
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


def obs_for(i: int, t: int, joined: bool = False) -> tuple[str, str, bytes]:
    o = wire.Obs(t=t, id=i, x=(1.0, 1.0), targets=(), roster=(0, 1), joined=joined, lockstep=True, wait=0.5)
    return ("obs", wire.Keys("s").obs(i), o.encode())


def bundle_item(t: int, ids: tuple[int, ...] = (1,)) -> tuple[str, str, bytes]:
    none = (0.0, 0.0, wire.NONE_STAMP)
    rows = [wire.State(t, i, (2.0, 2.0), 2.0, False, none, none) for i in ids]
    return ("bundle", wire.Keys("s").hub_states, wire.Bundle.of(t, rows).encode())


def test_far_future_states_and_bundles_are_refused_and_a_restarted_world_starts_clean() -> None:
    p = Params(n_agents=2, k=1, arena=8.0, steps=10**6)
    me = AgentNode(0, p, wire.Keys("s"), use_hub=True)
    me.hub_alive = True
    me.handle(obs_for(0, 10, joined=True))
    # A valid-looking bundle of tick 10**6 would outrank every honest one.
    me.handle(bundle_item(10**6))
    assert me.drops.as_dict() == {"time": 1} and me.bundle is None
    me.handle(bundle_item(10))
    assert me.ready() and me.decide().t == 10
    # Likewise a state from far ahead, read directly.
    store = StateStore()
    store.begin(10)
    none = (0.0, 0.0, wire.NONE_STAMP)
    with pytest.raises(wire.WireError, match="time"):
        store.add(wire.State(10**6, 1, (2.0, 2.0), 2.0, False, none, none))
    store.add(wire.State(12, 1, (2.0, 2.0), 2.0, False, none, none))
    # A restarted world (tick 0 again): the old run's states and bundles go.
    store.begin(0)
    assert store.newest == {} and store.by_tick == {}
    me.handle(obs_for(0, 0, joined=True))
    assert me.bundle is None
    me.handle(bundle_item(0))
    assert me.ready()


def test_the_hub_follows_the_worlds_rosters_even_after_a_forged_or_restarted_one() -> None:
    p = Params(n_agents=2, k=1, arena=8.0, steps=10**6)
    hub = HubNode(p, wire.Keys("s"))
    keys = wire.Keys("s")
    none = (0.0, 0.0, wire.NONE_STAMP)

    def roster(t: int) -> tuple[str, str, bytes]:
        return ("roster", keys.roster, wire.Roster(t, (0, 1), True, 0.5).encode())

    def state(i: int, t: int) -> tuple[str, str, bytes]:
        return ("state", keys.state(i), wire.State(t, i, (2.0, 2.0), 2.0, False, none, none).encode())

    for item in (roster(5), state(0, 5), state(1, 5)):
        hub.handle(item)
    assert hub.missing() == 0 and hub.bundle().ids == (0, 1)
    hub.handle(roster(10**6))  # forged: nothing will match it...
    hub.handle(roster(6))  # ...until the world's next Roster replaces it
    hub.handle(state(0, 6))
    assert hub.roster is not None and hub.roster.t == 6 and hub.missing() == 1
    hub.handle(roster(0))  # a restarted world
    for item in (state(0, 0), state(1, 0)):
        hub.handle(item)
    assert hub.missing() == 0 and hub.bundle().t == 0 and hub.drops.total() == 0


def test_lockstep_decisions_and_bundles_without_every_state_are_counted_partial() -> None:
    p = Params(n_agents=2, k=1, arena=8.0, steps=100)
    me = AgentNode(0, p, wire.Keys("s"))
    me.handle(obs_for(0, 3, joined=True))
    assert not me.ready()  # agent 1's State(3) never came: the deadline passed
    me.decide()
    assert me.drops.as_dict() == {"partial": 1}
    hub = HubNode(p, wire.Keys("s"))
    hub.handle(("roster", wire.Keys("s").roster, wire.Roster(3, (0, 1), True, 0.5).encode()))
    assert hub.bundle().ids == () and hub.drops.as_dict() == {"partial": 1}
    hub.handle(("roster", wire.Keys("s").roster, wire.Roster(4, (0, 1), False, 0.04).encode()))
    hub.bundle()  # real time: acting on what there is is the rule, not a shortfall
    assert hub.drops.as_dict() == {"partial": 1}


def test_realtime_ticks_close_on_schedule_but_give_agents_a_window_after_a_late_opening() -> None:
    # Binary fractions, so that every close is exact.
    sch = Schedule(period=1.0, start=0.0, min_window=0.875)
    # On time: the Obs go out just after each scheduled opening.
    assert [sch.close(obs_sent=k + 0.001) for k in range(3)] == [1.0, 2.0, 3.0]
    assert sch.stretched == 0
    # Tick 3 should open at 3.0 but the world woke 0.375 late: the tick closes
    # 0.875 after its Obs went out, and the next ones catch up by 0.125 each.
    closes = [sch.close(obs_sent=3.375)]
    for _ in range(3):
        sch.closed(closes[-1])
        closes.append(sch.close(obs_sent=closes[-1]))
    assert closes == [4.25, 5.125, 6.0, 7.0]
    assert sch.stretched == 2
    # More than a period behind, the schedule restarts from there instead of bursting.
    sch.closed(9.5)
    assert sch.close(obs_sent=9.5) == 10.5


def neighbours_rows(rows: CandidateRows, me: int) -> list[tuple[Any, ...]]:
    """The candidates other than `me`, row by row: all that a decision reads of them."""
    assert list(rows.ids).count(me) == 1, "the agent holds its own place"
    assert len(rows.rows) == 4 * len(rows.ids) == 4 * len(rows.share_t)
    return [(i, *rows.rows[4 * q : 4 * q + 4], rows.share_t[q]) for q, i in enumerate(rows.ids) if i != me]


def test_candidates_from_a_real_time_bundle_are_its_recent_rows_and_the_agent_itself() -> None:
    def st(i: int, t: int) -> wire.State:
        return wire.State(t, i, (1.0 + i, 2.0), 2.0, False, (0.0, 0.0, -(2**62)), (3.0, 1.0 + i, t - 1))

    bundle = wire.Bundle.of(9, [st(0, 9), st(2, 3), st(4, 8), st(5, 9)])
    for me in (4, 3):  # in the bundle or not (its place is inserted)
        own = st(me, 10)
        rows = CandidateRows.of_bundle(bundle, own, oldest=5)  # agent 2's row is too old
        want = CandidateRows.of_states([st(0, 9), st(5, 9), own] + ([] if me == 4 else [st(4, 8)]))
        assert neighbours_rows(rows, me) == neighbours_rows(want, me)
        assert list(rows.ids) == list(want.ids)
        only = CandidateRows.of_bundle(bundle, own, oldest=0, allowed={0, 2})  # and itself
        want = CandidateRows.of_states([st(0, 9), st(2, 3), own])
        assert neighbours_rows(only, me) == neighbours_rows(want, me) and list(only.ids) == list(want.ids)
        everything = CandidateRows.of_bundle(bundle, own, oldest=0)
        assert list(everything.ids) == sorted({0, 2, 4, 5, me})
    # Inserted, its place holds its own state (never read, but well defined).
    inserted = CandidateRows.of_bundle(bundle, st(3, 10), oldest=0)
    q = list(inserted.ids).index(3)
    assert (*inserted.rows[4 * q : 4 * q + 4], inserted.share_t[q]) == (4.0, 2.0, 3.0, 4.0, 9)


def test_in_real_time_a_departed_agent_is_no_candidate_through_the_hub_either() -> None:
    p = Params.from_dict({"n_agents": 4, "k": 2, "arena": 8.0, "seed": 5, "steps": 10})
    keys = wire.Keys("s")

    def st(i: int, t: int) -> wire.State:
        return wire.State(
            t, i, (1.0 + i, 2.0), 2.0, False, (0.0, 0.0, wire.NONE_STAMP), (3.0, 1.0 + i, t - 1)
        )

    # Agent 2 has left (liveliness) and is not in Obs(5)'s roster; agent 3 is, but has left since.
    obs = wire.Obs(
        t=5, id=0, x=(1.0, 2.0), targets=(), roster=(0, 1, 2, 3), joined=True, lockstep=False, wait=0.0
    )
    via_hub, direct = AgentNode(0, p, keys, use_hub=True), AgentNode(0, p, keys, use_hub=False)
    via_hub.handle(("hub", keys.hub_alive, b""))
    for me in (via_hub, direct):
        me.handle(("alive", keys.agent_alive(3), None))
        me.handle(("obs", keys.obs(0), replace(obs, roster=(0, 1, 3)).encode()))
    via_hub.handle(("bundle", keys.hub_states, wire.Bundle.of(4, [st(i, 4) for i in range(4)]).encode()))
    for i in (1, 2, 3):
        direct.handle(("state", keys.state(i), st(i, 4).encode()))
    assert neighbours_rows(via_hub.candidates(), 0) == neighbours_rows(direct.candidates(), 0)
    assert list(via_hub.candidates().ids) == list(direct.candidates().ids) == [0, 1]


def test_missing_states_kept_up_to_date_equal_a_fresh_count_after_any_events() -> None:
    """StateStore.missing caches its answer per roster tuple and updates it as
    states, departures and returns come; a fresh count must always agree."""
    rng = np.random.default_rng(11)

    def fresh_count(store: StateStore, roster: tuple[int, ...]) -> int:
        have = store.by_tick.get(store.t, {})
        return sum(1 for i in roster if i != store.skip and i not in have and i not in store.gone)

    for trial in range(200):
        store = StateStore(skip=int(rng.integers(0, 8)) if trial % 2 else None)
        t = 0
        store.begin(t)
        roster = tuple(sorted(set(rng.integers(0, 8, 6).tolist())))
        for step in range(40):
            event = rng.integers(0, 6)
            i = int(rng.integers(0, 8))
            if event == 0:
                t += 1
                store.begin(t)
                roster = tuple(sorted(set(rng.integers(0, 8, 6).tolist())))
            elif event == 1:
                store.presence(i, bool(rng.integers(0, 2)))
            else:  # a state of this tick or one ahead
                state = wire.State(t + int(rng.integers(0, 2)), i, (1.0, 1.0), 2.0, False,
                                   (0.0, 0.0, wire.NONE_STAMP), (0.0, 0.0, wire.NONE_STAMP))  # fmt: skip
                store.add(state)
            assert store.missing(roster) == fresh_count(store, roster), trial
            if step % 10 == 9:  # not a tuple: counted afresh (and the next tuple call too)
                assert store.missing(list(roster)) == fresh_count(store, roster), trial
