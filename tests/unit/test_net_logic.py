"""The processes' logic without Zenoh, threads or a real clock: every rule of
when to act (barriers, deadlines, late commands, the real-time schedule, the
hub switch, the monitor's log) driven message by message with the time
passed in."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from zswarm import testing, wire
from zswarm.core import agents as rules
from zswarm.core.state import initial_agents, initial_world
from zswarm.net.agent_logic import AgentLogic
from zswarm.net.gather import StateStore
from zswarm.net.hub_logic import HubLogic
from zswarm.net.monitor_logic import RECORD, STATUS, MonitorLogic
from zswarm.net.split import AgentStep, CandidateRows, WorldStep
from zswarm.net.transport import LOG, Out
from zswarm.net.world_logic import END_WAIT, HOLD_WAIT, MONITOR_RETURN_WAIT, Schedule, WorldLogic
from zswarm.params import Params
from zswarm.sim import engine

P = Params(n_agents=8, k=4, arena=8.0, steps=200, seed=5)
KEYS = wire.Keys("s")
NONE3 = (0.0, 0.0, wire.NONE_STAMP)


def state(i: int, t: int, x: tuple[float, float] = (2.0, 2.0)) -> wire.State:
    return testing.state(i, t, x)


def obs(i: int, t: int, *, roster: tuple[int, ...] = (0, 1), joined: bool = False, lockstep: bool = True,
        wait: float = 0.5) -> bytes:  # fmt: skip
    return testing.obs(i, t, roster=roster, joined=joined, lockstep=lockstep, wait=wait).encode()


def bundle(t: int, ids: tuple[int, ...] = (1,)) -> bytes:
    return testing.bundle(t, [state(i, t) for i in ids]).encode()


def kinds(out: list[Out]) -> list[str]:
    return [type(m).__name__ for _, m in out]


# ------------------------------------------------------------ the split step


def one_tick(world: WorldStep, agents: dict[int, AgentStep], roster: list[int], hub: bool = False) -> None:
    """One lockstep tick; with `hub`, the states travel as one Bundle."""
    p = world.params
    states = {}
    for o in world.observe(roster, lockstep=True, wait=0.5):
        o = wire.decode_obs(o.encode(), o.id, p.arena, p.n_agents, p.n_targets)
        st = agents[o.id].observe(o)
        states[st.id] = wire.decode_state(st.encode(), st.id, p.arena, p.n_agents)
    b = wire.decode_bundle(wire.Bundle.of(world.t, list(states.values())).encode(), p.arena, p.n_agents)
    cmds = {}
    for i in roster:
        others = [st for j, st in states.items() if j != i]
        if hub:
            rows = CandidateRows.of_bundle(b, states[i], oldest=world.t)
        else:
            rows = CandidateRows.of_states([states[i], *others])
        cmds[i] = wire.decode_cmd(agents[i].decide(world.t, rows).encode(), i, p.n_agents)
    world.advance(cmds)


@pytest.mark.parametrize("hub", [False, True], ids=["direct", "hub"])
def test_split_step_equals_the_simulator_bit_for_bit(hub: bool) -> None:
    ref = engine.run(initial_world(P), P, P.steps, record=True)
    assert ref.trace is not None and ref.engaged > 0
    world = WorldStep(P)
    agents = {i: AgentStep(i, P) for i in range(P.n_agents)}
    for t in range(P.steps):
        one_tick(world, agents, list(range(P.n_agents)), hub)
        assert np.array_equal(world.x, ref.trace.x[t])
    assert (world.tally.covered, world.tally.engaged) == (ref.covered, ref.engaged)


def test_an_absent_agent_keeps_its_pose_and_rejoins_with_initial_memory() -> None:
    world = WorldStep(P)
    agents = {i: AgentStep(i, P) for i in range(P.n_agents)}
    everyone = list(range(P.n_agents))
    for _ in range(30):
        one_tick(world, agents, everyone)
    kept = world.x[3].copy()
    for _ in range(10):
        one_tick(world, agents, [i for i in everyone if i != 3])
    assert np.array_equal(world.x[3], kept)
    o = {o.id: o for o in world.observe(everyone, lockstep=True, wait=0.5)}
    assert o[3].joined and not o[2].joined
    assert o[3].x == (kept[0], kept[1])
    fresh = AgentStep(3, P).fresh(o[3].x).to_agents()
    row = initial_agents(P).row(3)
    for name in ("v", "a_r", "p_self", "t_self", "p_att", "t_att", "tracking"):
        assert np.array_equal(getattr(fresh, name), getattr(row, name)), name


def test_the_world_clips_excessive_speeds_and_moves_silent_agents_by_zero() -> None:
    world = WorldStep(P)
    centre = P.arena / 2
    world.x[0] = world.x[2] = (centre, centre)  # far from every wall: nothing is clamped
    world.x[3] = (1.0, 1.0)
    start = world.x.copy()
    world.observe([0, 1, 2], lockstep=True, wait=0.5)
    within = (0.6 * P.v_agent, 0.8 * P.v_agent)  # exactly v_a: left as the agent sent it
    world.advance({0: wire.Cmd(0, 0, (10.0, 0.0), False), 2: wire.Cmd(0, 2, within, False)})  # 1 sent nothing
    step = world.x[0] - start[0]
    assert np.isclose(step[0], P.v_agent, rtol=1e-12, atol=0) and step[1] == 0.0, "clipped to v_a"
    assert np.array_equal(world.x[2], rules.move(start[2:3], np.array([within]), P)[0])
    assert np.array_equal(world.x[1], start[1]), "a silent agent moves by zero"
    assert np.array_equal(world.x[3], start[3]), "an absent agent does not move"


def test_realtime_ticks_close_on_schedule_but_give_agents_a_window_after_a_late_opening() -> None:
    # Binary fractions, so that every close is exact.
    sch = Schedule(period=1.0, start=0.0, min_window=0.875)
    assert [sch.close(opened=k + 0.001) for k in range(3)] == [1.0, 2.0, 3.0]
    assert sch.stretched == 0
    # Tick 3 should open at 3.0 but the world woke 0.375 late: the tick closes
    # 0.875 after it opened, and the next ones catch up by 0.125 each.
    closes = [sch.close(opened=3.375)]
    for _ in range(3):
        sch.closed(closes[-1])
        closes.append(sch.close(opened=closes[-1]))
    assert closes == [4.25, 5.125, 6.0, 7.0]
    assert sch.stretched == 2
    # More than a period behind, the schedule restarts from there instead of bursting.
    sch.closed(9.5)
    assert sch.close(opened=9.5) == 10.5


def neighbours_rows(rows: CandidateRows, me: int) -> list[tuple[Any, ...]]:
    """The candidates other than `me`, row by row: all that a decision reads of them."""
    assert list(rows.ids).count(me) == 1, "the agent holds its own place"
    assert len(rows.rows) == 4 * len(rows.ids) == 4 * len(rows.share_t)
    return [(i, *rows.rows[4 * q : 4 * q + 4], rows.share_t[q]) for q, i in enumerate(rows.ids) if i != me]


def test_candidates_from_a_real_time_bundle_are_its_recent_rows_and_the_agent_itself() -> None:
    def st(i: int, t: int) -> wire.State:
        return wire.State(t, i, (1.0 + i, 2.0), 2.0, False, (0.0, 0.0, -(2**62)), (3.0, 1.0 + i, t - 1))

    b = wire.Bundle.of(9, [st(0, 9), st(2, 3), st(4, 8), st(5, 9)])
    for me in (4, 3):  # in the bundle or not (its place is inserted)
        own = st(me, 10)
        rows = CandidateRows.of_bundle(b, own, oldest=5)  # agent 2's row is too old
        want = CandidateRows.of_states([st(0, 9), st(5, 9), own] + ([] if me == 4 else [st(4, 8)]))
        assert neighbours_rows(rows, me) == neighbours_rows(want, me)
        assert list(rows.ids) == list(want.ids)
        only = CandidateRows.of_bundle(b, own, oldest=0, allowed={0, 2})  # and itself
        want = CandidateRows.of_states([st(0, 9), st(2, 3), own])
        assert neighbours_rows(only, me) == neighbours_rows(want, me) and list(only.ids) == list(want.ids)
        everything = CandidateRows.of_bundle(b, own, oldest=0)
        assert list(everything.ids) == sorted({0, 2, 4, 5, me})
    inserted = CandidateRows.of_bundle(b, st(3, 10), oldest=0)
    q = list(inserted.ids).index(3)
    assert (*inserted.rows[4 * q : 4 * q + 4], inserted.share_t[q]) == (4.0, 2.0, 3.0, 4.0, 9)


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
                store.add(state(i, t + int(rng.integers(0, 2)), (1.0, 1.0)))
            assert store.missing(roster) == fresh_count(store, roster), trial
            if step % 10 == 9:  # not a tuple: counted afresh (and the next tuple call too)
                assert store.missing(list(roster)) == fresh_count(store, roster), trial


# ------------------------------------------------------------------- agents

P2 = Params(n_agents=2, k=1, arena=8.0, steps=10**6)


def agent(use_hub: bool = False, now: float = 0.0, params: Params = P2) -> AgentLogic:
    a = AgentLogic(0, params, KEYS, now, use_hub=use_hub, stats_period=1.0)
    a.reading_directly(a.reads_directly())  # as its driver does at start
    return a


def test_a_lockstep_agent_decides_once_every_state_is_in_or_at_its_deadline() -> None:
    a = agent()
    a.counters.due = math.inf  # counters aside
    out = a.on_obs(KEYS.obs(0), obs(0, 3, joined=True), now=10.0)
    assert kinds(out) == ["State"] and out[0][0] == KEYS.state(0)
    assert a.wake_at() == 10.5  # Obs.wait after the Obs came
    out = a.on_state(KEYS.state(1), state(1, 3).encode(), now=10.1)
    assert kinds(out) == ["Cmd"] and out[0][1].t == 3 and a.drops.total() == 0  # type: ignore[attr-defined]
    # The next tick, without agent 1's state: nothing until the deadline.
    a.on_obs(KEYS.obs(0), obs(0, 4), now=11.0)
    assert a.on_time(11.49) == [] and a.wake_at() == 11.5
    out = a.on_time(11.5)
    assert kinds(out) == ["Cmd", "Event"] and out[0][1].t == 4  # type: ignore[attr-defined]
    assert a.drops.as_dict() == {"partial": 1}
    event = out[1][1]
    assert out[1][0] == KEYS.event("agent/0") and event.kind == "partial_decision"  # type: ignore[attr-defined]
    assert event.detail["exact"] is False and event.detail["may_differ_from"] == 4  # type: ignore[attr-defined]
    assert event.detail["missing"] == 1  # type: ignore[attr-defined]
    assert a.on_state(KEYS.state(1), state(1, 4).encode(), now=11.6) == []  # decided already


def test_a_lockstep_agents_wait_stops_while_the_worlds_token_is_gone() -> None:
    """The world (or the router carrying it) is down: nothing can come, and
    no decision is made for want of it; the wait starts again when it is back."""
    a = agent()
    a.counters.due = math.inf
    a.on_world(KEYS.world_alive, True, now=0.0)
    a.on_obs(KEYS.obs(0), obs(0, 3, joined=True), now=10.0)
    assert a.wake_at() == 10.5
    a.on_world(KEYS.world_alive, False, now=10.1)
    assert a.wake_at() == math.inf and a.on_time(100.0) == []
    a.on_world(KEYS.world_alive, True, now=100.0)
    assert a.wake_at() == 100.5
    assert (
        kinds(a.on_state(KEYS.state(1), state(1, 3).encode(), now=100.1)) == ["Cmd"] and a.drops.total() == 0
    )


def test_in_lockstep_only_the_worlds_smaller_roster_completes_an_agents_barrier() -> None:
    """A token's departure may be the router's (everyone's goes with it): the
    agent waits on, and the world takes the agent out with the same Obs and
    a smaller roster."""
    a = agent()
    a.on_obs(KEYS.obs(0), obs(0, 0, joined=True), now=0.0)
    assert a.on_alive(KEYS.agent_alive(1), False, now=0.1) == []
    out = a.on_obs(KEYS.obs(0), obs(0, 0, roster=(0,)), now=0.2)
    assert kinds(out) == ["State", "Cmd"] and a.drops.total() == 0


def test_an_agent_sends_its_state_again_to_a_process_whose_token_comes() -> None:
    # Peer mode: the link to agent 1 opened after both had sent State(3), so
    # each missed the other's. The token's arrival is the cue to send it again.
    a = agent()
    a.counters.due = math.inf  # counters aside
    assert a.on_alive(KEYS.agent_alive(1), True, now=0.0) == []  # no tick yet: nothing to send
    first = a.on_obs(KEYS.obs(0), obs(0, 3, joined=True), now=1.0)
    assert kinds(first) == ["State"]
    assert a.on_alive(KEYS.agent_alive(1), True, now=1.1) == first  # still waiting: no Cmd
    out = a.on_state(KEYS.state(1), state(1, 3).encode(), now=1.2)
    assert kinds(out) == ["Cmd"]
    # Decided already, it sends the State anyway: the other may still lack it.
    assert a.on_alive(KEYS.agent_alive(1), True, now=1.3) == first and a.cmds == 1
    assert a.on_alive(KEYS.agent_alive(1), False, now=1.4) == []  # a departure needs nothing
    assert a.on_hub(KEYS.hub_alive, True, now=1.5) == first  # a (re)started hub, likewise
    assert a.on_hub(KEYS.hub_alive, True, now=1.6) == []  # the same hub's token again
    assert a.drops.total() == 0
    # In real time the next tick's State comes soon anyway: nothing again.
    a.on_obs(KEYS.obs(0), obs(0, 4, lockstep=False, wait=0.0), now=2.0)
    assert a.on_alive(KEYS.agent_alive(1), True, now=2.1) == []


def test_a_real_time_agent_decides_at_once_on_the_newest_states() -> None:
    a = agent()
    a.on_state(KEYS.state(1), state(1, 6, (5.0, 5.0)).encode(), now=0.0)
    out = a.on_obs(KEYS.obs(0), obs(0, 7, joined=True, lockstep=False, wait=0.0), now=0.0)
    assert kinds(out) == ["State", "Cmd"]
    assert a.wake_at() == 1.0  # only the counters are due


def test_an_agent_skips_a_tick_the_world_has_moved_past_and_answers_a_repeated_obs_again() -> None:
    a = agent()
    a.on_obs(KEYS.obs(0), obs(0, 3, joined=True), now=0.0)
    first = a.on_obs(KEYS.obs(0), obs(0, 4), now=0.2)
    assert kinds(first) == ["State"]  # tick 3 is never decided
    # The same Obs again (a resumed world): the same State, nothing decided yet.
    assert a.on_obs(KEYS.obs(0), obs(0, 4), now=0.3) == first
    out = a.on_state(KEYS.state(1), state(1, 4).encode(), now=0.3)
    assert [m.t for _, m in out] == [4] and a.cmds == 1  # type: ignore[attr-defined]
    # Decided: the same State and Cmd again, with no second decision.
    assert a.on_obs(KEYS.obs(0), obs(0, 4), now=0.4) == first + out and a.cmds == 1
    assert a.on_obs(KEYS.obs(0), obs(0, 3), now=0.5) == []  # an old tick


def test_an_agent_reads_the_hub_while_one_is_alive_and_directly_otherwise() -> None:
    a = agent(use_hub=True)
    assert a.reads_directly() and not a.switch_due()
    a.on_hub(KEYS.hub_alive, True, now=0.0)
    assert a.switch_due() and a.wake_at() == -math.inf  # the main thread must switch at once
    a.reading_directly(False)
    assert not a.switch_due() and a.wake_at() == 1.0
    a.on_obs(KEYS.obs(0), obs(0, 5, joined=True), now=0.0)
    assert not a.ready()  # through the hub it waits for the bundle, not for states
    assert kinds(a.on_bundle(KEYS.hub_states, bundle(5), now=0.1)) == ["Cmd"]
    a.on_hub(KEYS.hub_alive, False, now=0.2)  # the hub died
    assert a.reads_directly() and a.switch_due()
    a.reading_directly(True)
    a.on_obs(KEYS.obs(0), obs(0, 6), now=0.3)
    assert kinds(a.on_state(KEYS.state(1), state(1, 6).encode(), now=0.4)) == ["Cmd"]


def test_far_future_states_and_bundles_are_refused_and_a_restarted_world_starts_clean() -> None:
    a = agent(use_hub=True)
    a.on_hub(KEYS.hub_alive, True, now=0.0)
    a.on_obs(KEYS.obs(0), obs(0, 10, joined=True), now=0.0)
    # A valid-looking bundle of tick 10**6 would outrank every honest one.
    assert a.on_bundle(KEYS.hub_states, bundle(10**6), now=0.0) == []
    assert a.drops.as_dict() == {"time": 1} and a.bundle is None
    assert kinds(a.on_bundle(KEYS.hub_states, bundle(10), now=0.0)) == ["Cmd"]
    store = StateStore()
    store.begin(10)
    with pytest.raises(wire.WireError, match="time"):
        store.add(state(1, 10**6))
    store.add(state(1, 12))
    # A restarted world (tick 0 again): the old run's states and bundles go.
    store.begin(0)
    assert store.newest == {} and store.by_tick == {}
    a.on_obs(KEYS.obs(0), obs(0, 0, joined=True), now=1.0)
    assert a.bundle is None
    assert kinds(a.on_bundle(KEYS.hub_states, bundle(0), now=1.0)) == ["Cmd"]


def test_in_real_time_a_departed_agent_is_no_candidate_through_the_hub_either() -> None:
    p = Params.from_dict({"n_agents": 4, "k": 2, "arena": 8.0, "seed": 5, "steps": 10})

    def st(i: int, t: int) -> wire.State:
        return wire.State(t, i, (1.0 + i, 2.0), 2.0, False, NONE3, (3.0, 1.0 + i, t - 1))

    # Agent 2 has left (liveliness) and is not in Obs(5)'s roster; agent 3 is, but has left since.
    o = wire.Obs(t=5, id=0, x=(1.0, 2.0), targets=(), roster=(0, 1, 3), joined=True, lockstep=True, wait=0.5)
    via_hub, direct = agent(use_hub=True, params=p), agent(params=p)
    via_hub.on_hub(KEYS.hub_alive, True, now=0.0)
    via_hub.reading_directly(False)
    for a in (via_hub, direct):
        a.on_alive(KEYS.agent_alive(3), False, now=0.0)
        a.on_obs(KEYS.obs(0), replace(o, lockstep=False, wait=0.0).encode(), now=0.0)
    via_hub.on_bundle(KEYS.hub_states, wire.Bundle.of(4, [st(i, 4) for i in range(4)]).encode(), now=0.0)
    for i in (1, 2, 3):
        direct.on_state(KEYS.state(i), st(i, 4).encode(), now=0.0)
    # Both decided at once on Obs(5) (nothing yet); what each would decide on now:
    for a in (via_hub, direct):
        a.pending, a.own = (
            wire.decode_obs(replace(o, lockstep=False, wait=0.0).encode(), 0, p.arena, 4, 2),
            state(0, 5),
        )
    assert neighbours_rows(via_hub.candidates(), 0) == neighbours_rows(direct.candidates(), 0)
    assert list(via_hub.candidates().ids) == list(direct.candidates().ids) == [0, 1]


def test_an_agent_counts_refusals_and_reports_them_on_its_period() -> None:
    a = agent(now=100.0)
    assert a.on_state(KEYS.state(1), b"\xc1 garbage", now=100.0) == []
    assert a.on_alive("zswarm/s/agent/one/alive", True, now=100.0) == []
    assert a.on_time(100.9) == [] and a.wake_at() == 101.0
    out = a.on_time(101.0)
    assert [k for k, _ in out] == [KEYS.stats(0), LOG]
    assert out[0][1] == wire.Stats("agent/0", -1, {"decode": 1, "key": 1})
    assert a.on_time(102.0)[1:] == []  # no growth: the report, and no log line


# ---------------------------------------------------------------------- hub


def roster(t: int, lockstep: bool = True, wait: float = 0.5) -> bytes:
    return testing.roster(t, lockstep=lockstep, wait=wait).encode()


def test_the_hub_publishes_a_bundle_on_the_last_state_or_at_its_deadline() -> None:
    hub = HubLogic(P2, KEYS, now=0.0)
    assert hub.on_roster(KEYS.roster, roster(5), now=1.0) == []
    assert hub.wake_at() == 1.0  # the counters first (then the deadline, 1.5)
    assert hub.on_state(KEYS.state(0), state(0, 5).encode(), now=1.1) == []
    out = hub.on_state(KEYS.state(1), state(1, 5).encode(), now=1.2)
    assert [k for k, _ in out] == [KEYS.hub_states] and out[0][1].ids == (0, 1)  # type: ignore[attr-defined]
    hub.on_roster(KEYS.roster, roster(6), now=2.0)
    hub.on_state(KEYS.state(1), state(1, 6).encode(), now=2.0)
    hub.counters.due = math.inf
    assert hub.on_time(2.49) == [] and hub.wake_at() == 2.5
    out = hub.on_time(2.5)
    assert out[0][1].ids == (1,) and hub.drops.as_dict() == {"partial": 1}  # type: ignore[attr-defined]
    # Real time: acting on what there is is the rule, not a shortfall.
    hub.on_roster(KEYS.roster, roster(7, lockstep=False, wait=0.04), now=3.0)
    # (agent 0's state of tick 5 is recent enough)
    assert hub.on_time(3.04)[0][1].ids == (0, 1) and hub.drops.as_dict() == {"partial": 1}  # type: ignore[attr-defined]
    # In lockstep a departure does not complete the tick (it may be the
    # router's); the world's Roster again without the agent does.
    hub.on_roster(KEYS.roster, roster(8), now=4.0)
    hub.on_state(KEYS.state(0), state(0, 8).encode(), now=4.0)
    assert hub.on_alive(KEYS.agent_alive(1), False, now=4.1) == []
    again = wire.Roster(8, (0,), True, 0.5).encode()
    assert [m.ids for _, m in hub.on_roster(KEYS.roster, again, now=4.2)] == [(0,)]  # type: ignore[attr-defined]
    # The same Roster once more (the world resends the tick): the bundle again.
    assert [m.ids for _, m in hub.on_roster(KEYS.roster, again, now=4.3)] == [(0,)]  # type: ignore[attr-defined]
    # Real time: a departure completes the tick.
    hub.on_alive(KEYS.agent_alive(1), True, now=4.9)
    hub.on_roster(KEYS.roster, roster(9, lockstep=False, wait=0.04), now=5.0)
    hub.on_state(KEYS.state(0), state(0, 9).encode(), now=5.0)
    assert [m.ids for _, m in hub.on_alive(KEYS.agent_alive(1), False, now=5.01)] == [(0,)]  # type: ignore[attr-defined]


def test_the_hub_and_an_agent_report_their_counters_with_the_runs_last_tick() -> None:
    """The monitor's end record takes the newest report: with the run's last
    tick it comes at once, not up to a period later (after the end)."""
    p = replace(P2, steps=10)
    hub, a = HubLogic(p, KEYS, now=0.0), agent(params=p)
    for logic in (hub, a):
        logic.drops.add(wire.WireError("sighting", "a sighting beyond rho"))
    hub.on_roster(KEYS.roster, roster(8), now=0.1)
    hub.on_state(KEYS.state(0), state(0, 8).encode(), now=0.1)
    assert kinds(hub.on_state(KEYS.state(1), state(1, 8).encode(), now=0.1)) == ["Bundle"]
    hub.on_roster(KEYS.roster, roster(9), now=0.2)
    hub.on_state(KEYS.state(0), state(0, 9).encode(), now=0.2)
    out = hub.on_state(KEYS.state(1), state(1, 9).encode(), now=0.2)
    assert kinds(out)[:2] == ["Bundle", "Stats"] and out[1][1] == wire.Stats("hub", 9, {"sighting": 1})
    a.on_obs(KEYS.obs(0), obs(0, 8, joined=True), now=0.1)
    assert kinds(a.on_state(KEYS.state(1), state(1, 8).encode(), now=0.1)) == ["Cmd"]
    a.on_obs(KEYS.obs(0), obs(0, 9), now=0.2)
    out = a.on_state(KEYS.state(1), state(1, 9).encode(), now=0.2)
    assert kinds(out)[:2] == ["Cmd", "Stats"] and out[1][1] == wire.Stats("agent/0", 9, {"sighting": 1})


def test_the_hub_follows_the_worlds_rosters_even_after_a_forged_or_restarted_one() -> None:
    hub = HubLogic(P2, KEYS, now=0.0)
    hub.on_roster(KEYS.roster, roster(5), now=0.0)
    hub.on_state(KEYS.state(0), state(0, 5).encode(), now=0.0)
    assert len(hub.on_state(KEYS.state(1), state(1, 5).encode(), now=0.0)) == 1
    hub.on_roster(KEYS.roster, roster(10**6), now=0.0)  # forged: nothing will match it...
    hub.on_roster(KEYS.roster, roster(6), now=0.0)  # ...until the world's next Roster replaces it
    hub.on_state(KEYS.state(0), state(0, 6).encode(), now=0.0)
    assert hub.roster is not None and hub.roster.t == 6 and hub.missing() == 1
    hub.on_roster(KEYS.roster, roster(0), now=0.0)  # a restarted world
    hub.on_state(KEYS.state(0), state(0, 0).encode(), now=0.0)
    out = hub.on_state(KEYS.state(1), state(1, 0).encode(), now=0.0)
    assert out[0][1].t == 0 and hub.drops.total() == 0  # type: ignore[attr-defined]


# -------------------------------------------------------------------- world


def world(n: int = 2, **kw: Any) -> WorldLogic:
    p = Params(n_agents=n, k=1, arena=8.0, steps=kw.pop("steps", 5), seed=5)
    return WorldLogic(p, KEYS, 0.0, wait_monitor=kw.pop("wait_monitor", True), **kw)


def cmd(i: int, t: int, v: tuple[float, float] = (0.0, 0.0)) -> bytes:
    return testing.cmd(i, t, v).encode()


def started(w: WorldLogic, now: float = 0.0) -> list[Out]:
    for i in range(w.params.n_agents):
        w.on_alive(KEYS.agent_alive(i), True, now)
    w.on_monitor(KEYS.monitor_alive, True, now)
    assert w.wake_at() == -math.inf
    return w.on_time(now)


def test_the_world_starts_when_every_agent_and_the_monitor_are_alive_or_at_its_timeout() -> None:
    w = world()
    w.on_alive(KEYS.agent_alive(0), True, 0.0)
    w.on_alive(KEYS.agent_alive(1), True, 0.0)
    assert w.on_time(1.0) == [] and w.wake_at() == 60.0  # no monitor yet
    out = started(w, 1.0)
    assert kinds(out) == ["Note", "Roster", "Obs", "Obs"] and [k for k, _ in out[2:]] == [
        KEYS.obs(0),
        KEYS.obs(1),
    ]
    late = world(start_timeout=5.0)
    late.on_alive(KEYS.agent_alive(1), True, 0.0)
    assert late.on_time(4.99) == []
    out = late.on_time(5.0)
    assert kinds(out) == ["Note", "Roster", "Obs"] and out[1][1].ids == (1,)  # type: ignore[attr-defined]


def test_lockstep_the_barrier_opens_the_next_tick_at_once_with_the_last_ticks_facts_after() -> None:
    w = world(deadline=1.0)
    started(w)
    assert w.on_cmd(KEYS.cmd(0), cmd(0, 0), 0.1) == [] and w.wake_at() == 1.0  # the deadline
    w.on_cmd(KEYS.cmd(1), cmd(1, 0), 0.2)
    assert w.wake_at() == -math.inf  # the barrier is complete: wake the main thread
    out = w.on_time(0.2)
    assert kinds(out) == ["Roster", "Obs", "Obs", "Tick"]
    tick = out[-1][1]
    assert tick.t == 0 and tick.late == () and math.isclose(tick.duration, 0.2)  # type: ignore[attr-defined]
    assert out[0][1].t == 1 and w.tick_deadline == 1.2  # type: ignore[attr-defined]


def test_lockstep_a_missing_command_closes_its_tick_at_the_deadline_and_comes_late() -> None:
    w = world(deadline=1.0)
    started(w)
    w.on_cmd(KEYS.cmd(0), cmd(0, 0, (0.05, 0.0)), 0.1)
    assert w.on_time(0.99) == []
    out = w.on_time(1.0)
    tick = out[-1][1]
    assert tick.late == (1,) and w.late_ticks == 1  # type: ignore[attr-defined]
    x1 = w.step.x[1].copy()
    w.on_cmd(KEYS.cmd(1), cmd(1, 0, (0.05, 0.0)), 1.1)  # tick 0's, during tick 1: discarded
    assert w.late_cmds == 1 and 1 in w.waiting
    for i in (0, 1):
        w.on_cmd(KEYS.cmd(i), cmd(i, 1), 1.2)
    out = w.on_time(1.2)
    assert np.array_equal(w.step.x[1], x1), "the late command moved nothing"
    assert out[-1][1].dropped == {"late_cmd": 1}  # type: ignore[attr-defined]


def test_lockstep_an_agent_leaving_mid_tick_leaves_the_barrier_and_the_next_roster() -> None:
    w = world()
    started(w)
    w.on_cmd(KEYS.cmd(0), cmd(0, 0), 0.1)
    w.on_alive(KEYS.agent_alive(1), False, 0.1)
    assert w.wake_at() == -math.inf
    out = w.on_time(0.1)
    assert out[0][1].ids == (0,) and out[-1][1].late == ()  # type: ignore[attr-defined]
    w.on_alive(KEYS.agent_alive(1), True, 0.2)  # back: it joins at the next tick
    w.on_cmd(KEYS.cmd(0), cmd(0, 1), 0.2)
    out = w.on_time(0.2)
    assert out[0][1].ids == (0, 1) and out[2][1].joined  # type: ignore[attr-defined]


def test_lockstep_pace_caps_the_tick_rate() -> None:
    w = world(pace=10.0)
    started(w)
    for i in (0, 1):
        w.on_cmd(KEYS.cmd(i), cmd(i, 0), 0.01)
    assert w.on_time(0.01) == []  # closed, but the next tick opens 0.1 s after this one did
    assert w.wake_at() == 0.1 and w.step.t == 1
    assert kinds(w.on_time(0.1)) == ["Roster", "Obs", "Obs", "Tick"]


def test_after_its_final_tick_the_world_waits_for_the_monitor_to_leave_or_at_most_END_WAIT() -> None:
    for leaves in (True, False):
        w = world(steps=1, wait_monitor=False)
        w.on_monitor(KEYS.monitor_alive, True, 0.0)
        for i in (0, 1):
            w.on_alive(KEYS.agent_alive(i), True, 0.0)
        w.on_time(0.0)
        for i in (0, 1):
            w.on_cmd(KEYS.cmd(i), cmd(i, 0), 0.5)
        out = w.on_time(0.5)
        assert kinds(out) == ["Tick"] and out[0][1].final and not w.done  # type: ignore[attr-defined]
        assert w.wake_at() == 0.5 + END_WAIT
        if leaves:
            w.on_monitor(KEYS.monitor_alive, False, 0.6)
            assert w.wake_at() == -math.inf
            w.on_time(0.6)
        else:
            w.on_time(0.5 + END_WAIT)
        assert w.done and w.summary()["ticks"] == 1 and w.summary()["seconds"] == 0.5


def test_a_world_that_waited_for_a_monitor_ends_once_one_says_it_logged_the_end() -> None:
    """A monitor's token gone at the end may be one frozen or cut off: the
    world waits for one to say `log_end` (a monitor back gets the final Tick
    again), at most MONITOR_RETURN_WAIT."""
    for said in (True, False):
        w = world(steps=1)
        started(w)
        for i in (0, 1):
            w.on_cmd(KEYS.cmd(i), cmd(i, 0), 0.5)
        (final,) = w.on_time(0.5)
        assert w.wake_at() == 0.5 + MONITOR_RETURN_WAIT
        w.on_monitor(KEYS.monitor_alive, False, 0.6)
        assert w.on_time(0.6) == [] and not w.done, "a token gone is no logged end"
        assert w.on_monitor(KEYS.monitor_alive, True, 1.0) == [final], "one back gets the final Tick again"
        if said:
            end = wire.Event(0, 1.0, "monitor", "log_end", "monitor", {"ticks": 1, "logged": 1}).encode()
            w.on_monitor_event(KEYS.event("monitor"), end, 1.5)
            assert w.wake_at() == -math.inf
            w.on_time(1.5)
        else:
            w.on_time(0.5 + MONITOR_RETURN_WAIT)
        assert w.done


def test_real_time_a_late_command_applies_at_the_next_tick_and_an_older_one_never() -> None:
    w = world(n=2, rate=4.0, wait_agents=1, wait_monitor=False, steps=7)
    w.on_alive(KEYS.agent_alive(0), True, 0.0)
    out = w.on_time(0.0)
    assert out[2][1].wait == 0.0 and not out[2][1].lockstep and w.wake_at() == 0.25  # type: ignore[attr-defined]
    v = {"fresh": (0.03, 0.02), "late": (0.05, 0.04), "old": (-0.07, -0.07), "again": (0.04, 0.03)}
    sent = {  # tick -> commands the agent sends during it, as (for tick, velocity)
        0: [(0, (0.0, 0.0))], 1: [(1, v["fresh"])], 3: [(2, v["late"])],
        4: [(1, v["old"]), (2, v["old"])], 5: [(5, v["again"])], 6: [(6, (0.0, 0.0))],
    }  # fmt: skip
    ticks: list[wire.Tick] = []
    poses = [w.step.x[0].copy()]
    for t in range(7):
        for for_tick, vel in sent.get(t, []):
            w.on_cmd(KEYS.cmd(0), cmd(0, for_tick, vel), 0.25 * t + 0.1)
        assert w.on_time(0.25 * t + 0.2) == []
        out = w.on_time(0.25 * (t + 1))
        ticks.append(out[0][1])  # type: ignore[arg-type]
        poses.append(w.step.x[0].copy())
    assert [tk.late for tk in ticks] == [(), (), (0,), (0,), (0,), (), ()]
    moved = [tuple(poses[t + 1] - poses[t]) for t in range(7)]
    want = [(0.0, 0.0), v["fresh"], (0.0, 0.0), v["late"], (0.0, 0.0), v["again"], (0.0, 0.0)]
    assert np.allclose(moved, want, rtol=0, atol=1e-15), moved
    assert ticks[-1].final and w.summary()["late_ticks"] == 3


def test_real_time_a_late_opening_is_stretched() -> None:
    w = world(rate=10.0, wait_monitor=False)
    started(w)
    w.on_time(0.1)  # tick 0 closes on time, tick 1 opens
    w.on_time(0.25)  # tick 1 closes late (the world woke 0.05 late)
    assert math.isclose(w.closes, 0.25 + 0.9 * 0.1) and w.schedule is not None and w.schedule.stretched == 1


def test_the_world_refuses_tokens_and_commands_it_cannot_trust() -> None:
    w = world()
    w.on_alive(KEYS.agent_alive(7), True, 0.0)  # no agent 7 in a swarm of 2
    started(w)
    w.on_cmd(KEYS.cmd(0), wire.Cmd(0, 0, (math.inf, 0.0), False).encode(), 0.1)
    w.on_cmd(KEYS.cmd(1), cmd(0, 0), 0.1)  # agent 0's command on agent 1's key
    assert w.drops.as_dict() == {"id": 2, "nonfinite": 1} and w.waiting == {0, 1}


# ------------------------------------------------------------------ monitor


def tick_raw(t: int, final: bool = False, late: tuple[int, ...] = ()) -> bytes:
    return testing.tick(t, late=late, final=final).encode()  # agents 0 and 1, two targets


def test_the_monitor_logs_each_tick_then_the_end_and_is_done() -> None:
    p = Params(n_agents=2, k=1, arena=8.0, n_targets=2, steps=2)  # the final tick is t = steps - 1
    m = MonitorLogic(p, KEYS, 0.0, positions=True, status_period=2.0)
    assert [r.fields["event"] for _, r in m.start("s", 1234.5)] == ["start"]  # type: ignore[attr-defined]
    out = m.on_tick(KEYS.tick, tick_raw(0, late=(1,)), 0.1)
    rec = out[0][1].fields  # type: ignore[attr-defined]
    assert rec["t"] == 0 and rec["late"] == [1] and rec["x"] == [[1.0, 1.0], [2.0, 2.0]] and rec["xi"] == 0.5
    m.on_stats(KEYS.stats(1), wire.Stats("agent/1", 0, {"decode": 2}).encode(), 0.2)
    m.on_stats(KEYS.hub_stats, wire.Stats("hub", 0, {"id": 1}).encode(), 0.2)
    m.on_stats(KEYS.hub_stats, wire.Stats("agent/1", 0, {}).encode(), 0.2)  # not the hub's: refused
    m.on_tick(KEYS.tick, b"{}", 0.3)
    out = m.on_tick(KEYS.tick, tick_raw(1, final=True), 0.4)
    assert [k for k, _ in out] == [RECORD, RECORD, KEYS.event("monitor"), STATUS] and m.done
    assert out[2][1].kind == "log_end" and out[2][1].detail == {"ticks": 2, "logged": 2}  # type: ignore[attr-defined]
    end = out[1][1].fields  # type: ignore[attr-defined]
    assert end["event"] == "end" and end["late_ticks"] == 1 and end["late_pct"] == 50.0
    assert end["dropped"] == {"agents": {"decode": 2}, "hub": {"id": 1}, "monitor": {"id": 1, "decode": 1}}
    assert m.on_tick(KEYS.tick, tick_raw(2), 0.5) == [] and m.wake_at() == -math.inf


def test_the_monitors_status_line_comes_on_its_period() -> None:
    m = MonitorLogic(Params(n_agents=2, k=1), KEYS, 10.0, status_period=2.0)
    assert [k for k, _ in m.on_time(10.0)] == [STATUS] and m.wake_at() == 12.0
    assert m.on_time(11.9) == []
    assert m.on_time(12.0)[0][1].text == "waiting for the world..."  # type: ignore[attr-defined]
    quiet = MonitorLogic(Params(n_agents=2, k=1), KEYS, 10.0)
    assert quiet.on_time(100.0) == [] and quiet.wake_at() == math.inf


# ------------------------------------------- the world under a fault plan's membership


def planned(outages: list[tuple[int, int, int | None]], n: int = 4, **kw: Any) -> WorldLogic:
    from zswarm.core.membership import Membership

    return world(n=n, steps=kw.pop("steps", 8), members=Membership.of(n, outages), **kw)


def close_tick(w: WorldLogic, now: float) -> list[Out]:
    """Every roster agent's command for the open tick, then the main thread's turn."""
    for i in w.step.roster:
        w.on_cmd(KEYS.cmd(i), cmd(i, w.step.t), now)
    assert w.wake_at() == -math.inf
    return w.on_time(now)


def test_a_planned_tick_holds_until_its_leavers_are_gone_and_admits_none_before_its_return() -> None:
    w = planned([(1, 2, 4)])
    started(w)
    close_tick(w, 0.1)  # tick 1 opens: nobody leaves or comes at 1
    assert w.step.roster == (0, 1, 2, 3)
    out = close_tick(w, 0.2)  # tick 1 closes; agent 1 is out from tick 2 and still here
    assert kinds(out) == ["Note", "Tick"] and "agent(s) 1 to leave" in out[0][1].text  # type: ignore[attr-defined]
    assert out[1][1].t == 1 and not w.open and w.holding, "the closed tick's facts go out at once"  # type: ignore[attr-defined]
    assert w.wake_at() == 0.2 + HOLD_WAIT and w.on_time(5.0) == [], "no deadline: it holds"
    w.on_alive(KEYS.agent_alive(1), False, 5.1)
    assert w.wake_at() == -math.inf
    out = w.on_time(5.1)
    assert kinds(out) == ["Roster", "Obs", "Obs", "Obs"] and w.step.roster == (0, 2, 3)
    w.on_alive(KEYS.agent_alive(1), True, 5.2)  # back early: it waits for tick 4
    close_tick(w, 5.3)
    assert w.step.t == 3 and w.step.roster == (0, 2, 3) and not w.holding
    out = close_tick(w, 5.4)  # tick 4: it is alive, so no hold, and it rejoins with the initial memory
    joined = [o.joined for _, o in out[1:5]]
    assert w.step.roster == (0, 1, 2, 3) and joined == [False, True, False, False]


def test_a_planned_tick_holds_until_a_returning_agent_is_alive() -> None:
    w = planned([(1, 1, 3), (2, 1, None)])
    started(w)
    for i in (1, 2):
        w.on_alive(KEYS.agent_alive(i), False, 0.05)
    close_tick(w, 0.1)
    close_tick(w, 0.2)
    assert w.step.roster == (0, 3)
    out = close_tick(w, 0.3)  # tick 3 wants agent 1 back; agent 2 is gone for good
    assert kinds(out) == ["Note", "Tick"] and "agent(s) 1 to come" in out[0][1].text  # type: ignore[attr-defined]
    w.on_alive(KEYS.agent_alive(2), True, 0.4)  # not due: it changes nothing
    assert w.wake_at() == 0.3 + HOLD_WAIT
    w.on_alive(KEYS.agent_alive(1), True, 0.5)
    out = w.on_time(0.5)
    assert w.step.roster == (0, 1, 3) and out[2][1].joined  # type: ignore[attr-defined]


def test_a_token_gone_and_back_before_the_tick_counts_as_a_leave() -> None:
    w = planned([(1, 2, 3)])  # a restart: out for one tick
    started(w)
    close_tick(w, 0.1)
    w.on_alive(KEYS.agent_alive(1), False, 0.15)  # its token goes mid-tick 1 and comes back
    w.on_alive(KEYS.agent_alive(1), True, 0.16)
    close_tick(w, 0.2)
    assert w.open and not w.holding and w.step.roster == (0, 2, 3)


def test_a_hold_that_lasts_HOLD_WAIT_ends_with_an_error_and_the_tick_opens_with_those_present() -> None:
    w = planned([(1, 1, None)])
    started(w)
    close_tick(w, 0.1)
    assert w.holding
    out = w.on_time(0.1 + HOLD_WAIT)
    assert kinds(out)[:2] == ["Note", "Event"] and "error: tick 1" in out[0][1].text  # type: ignore[attr-defined]
    event = out[1][1]
    assert event.kind == "hold_timeout" and event.detail == {  # type: ignore[attr-defined]
        "leaving": "1", "coming": "", "faults": "", "exact": False, "may_differ_from": 1,
        "why": "tick 1 opened after 30 s without the plan's membership: agent(s) 1 to leave",
    }  # fmt: skip
    assert w.open and w.step.roster == (0, 2, 3), "the agent that did not leave is still out of the roster"


def test_agents_out_from_tick_0_need_not_be_alive_for_the_start_and_the_rest_are_waited_for() -> None:
    w = planned([(3, 0, 2)])
    assert w.want_agents == 3
    for i in (0, 1, 3):
        w.on_alive(KEYS.agent_alive(i), True, 0.0)
    w.on_monitor(KEYS.monitor_alive, True, 0.0)
    out = w.on_time(0.0)  # three alive, but not the three the plan has in at tick 0
    assert kinds(out) == ["Note", "Note"] and "agent(s) 2 to come" in out[1][1].text  # type: ignore[attr-defined]
    w.on_alive(KEYS.agent_alive(2), True, 0.1)
    w.on_time(0.1)
    assert w.step.roster == (0, 1, 2)


def test_a_planned_membership_is_for_lockstep_only() -> None:
    from zswarm.core.membership import Membership

    with pytest.raises(ValueError, match="lockstep"):
        world(rate=10.0, members=Membership.of(2, [(1, 1, 2)]))


def test_a_resumed_planned_world_waits_only_for_those_the_plan_brings_back_at_its_tick() -> None:
    from zswarm.core.membership import Membership

    members = Membership.of(4, [(1, 1, 3), (2, 2, None)])
    w = planned([(1, 1, 3), (2, 2, None)])
    started(w)
    w.on_alive(KEYS.agent_alive(1), False, 0.05)
    close_tick(w, 0.1)
    for i in (2, 3):  # agent 3 leaves too, unplanned: a crash
        w.on_alive(KEYS.agent_alive(i), False, 0.15)
    close_tick(w, 0.2)
    close_tick(w, 0.3)  # tick 2 closes; tick 3 waits for agent 1
    assert w.holding and w.step.t == 3 and w.step.roster == (0,)
    again = world(n=4, steps=8, members=members, resume=w.checkpoint())
    again.on_alive(KEYS.agent_alive(0), True, 1.0)
    again.on_monitor(KEYS.monitor_alive, True, 1.0)
    out = again.on_time(1.0)  # its last roster is back: it starts, and tick 3 holds for agent 1 only
    assert out[-1][1].text.endswith("agent(s) 1 to come (at most 30 s)")  # type: ignore[attr-defined]
    again.on_alive(KEYS.agent_alive(1), True, 1.1)
    again.on_time(1.1)
    assert again.open and again.step.roster == (0, 1)


def test_a_freeze_timeout_seen_late_means_the_process_was_stopped_and_its_wait_starts_again() -> None:
    """SIGSTOPped past its timeout, a process first reads what came meanwhile."""
    a = agent()
    a.counters.due = math.inf
    a.on_obs(KEYS.obs(0), obs(0, 3, joined=True), now=10.0)  # the wait ends at 10.5
    assert a.on_time(12.0) == [] and a.wake_at() == 12.5 and a.drops.total() == 0
    assert kinds(a.on_state(KEYS.state(1), state(1, 3).encode(), now=12.1)) == ["Cmd"]
    hub = HubLogic(P2, KEYS, now=0.0)
    hub.counters.due = math.inf
    hub.on_roster(KEYS.roster, roster(5), now=1.0)  # the wait ends at 1.5
    assert hub.on_time(3.0) == [] and hub.wake_at() == 3.5
    out = hub.on_time(3.5)  # on time this once: the bundle, partial, and its Event
    assert [k for k, _ in out] == [KEYS.hub_states, KEYS.event("hub")]
    assert hub.drops.as_dict() == {"partial": 1}
    w = world(deadline=1.0)
    started(w)
    out = w.on_time(2.0)  # the tick's Obs again (RESEND_AFTER), and no close: the wait starts again
    assert kinds(out) == ["Roster", "Obs", "Obs"] and w.tick_deadline == 3.0 and w.open


def test_an_agent_that_leaves_mid_tick_is_taken_out_of_its_roster_once_the_burst_is_over() -> None:
    from zswarm.net.world_logic import SETTLE

    w = world(n=3)
    w.on_router(KEYS.router_alive, True, 0.0)
    started(w)
    w.on_cmd(KEYS.cmd(2), cmd(2, 0), 0.05)
    w.on_alive(KEYS.agent_alive(1), False, 0.1)
    assert w.wake_at() == 0.1 + SETTLE and w.on_time(0.11) == []
    out = w.on_time(0.1 + SETTLE)
    assert kinds(out) == ["Roster", "Obs", "Event"], "agent 0 waits: its Obs again, agent 2 decided"
    assert out[0][1].ids == (0, 2) and out[1][0] == KEYS.obs(0) and out[1][1].roster == (0, 2)  # type: ignore[attr-defined]
    event = out[2][1]
    assert event.kind == "left_mid_tick" and event.detail["may_differ_from"] == 0  # type: ignore[attr-defined]
    # The router's loss in the same burst: the departure was its doing, nobody is taken out.
    w2 = world(n=3)
    w2.on_router(KEYS.router_alive, True, 0.0)
    started(w2)
    w2.on_alive(KEYS.agent_alive(1), False, 0.1)
    w2.on_router(KEYS.router_alive, False, 0.12)
    assert w2.on_time(1.0) == [] and w2.wake_at() == math.inf and 1 in w2.waiting


def test_a_hub_coming_mid_tick_gets_its_roster_and_one_leaving_makes_the_tick_go_out_again() -> None:
    w = world(n=2)
    started(w)
    (roster_again,) = w.on_hub(KEYS.hub_alive, True, 0.1)
    assert roster_again == (KEYS.roster, w.roster_msg)
    assert w.on_hub(KEYS.hub_alive, False, 0.2) == [] and w.wake_at() == pytest.approx(0.3)
    out = w.on_time(w.wake_at())
    assert kinds(out) == ["Roster", "Obs", "Obs"] and w.wake_at() == pytest.approx(0.5), "then doubling"


def test_a_tick_with_a_planned_fault_on_a_service_holds_until_up_says_it_was_applied() -> None:
    w = planned([], holds=[(1, "fault[1]", "hub"), (2, "fault[2]", "router")])
    w.on_router(KEYS.router_alive, True, 0.0)
    started(w)
    out = close_tick(w, 0.1)
    assert kinds(out) == ["Note", "Tick"] and "fault(s) fault[1] to be applied" in out[0][1].text  # type: ignore[attr-defined]
    assert w.holding and w.wake_at() == 0.1 + HOLD_WAIT
    other = wire.Event(0, 1.0, "up", "fault_kill", "agent/1", {"origin": "fault[9]"}).encode()
    assert w.on_up_event(KEYS.event("up"), other, 0.2) == [] and w.wake_at() > 0.2
    said = wire.Event(0, 1.0, "up", "fault_kill", "hub", {"origin": "fault[1]"}).encode()
    w.on_up_event(KEYS.event("up"), said, 0.3)
    assert w.wake_at() == -math.inf and kinds(w.on_time(0.3))[:1] == ["Roster"] and w.step.t == 1
    close_tick(w, 0.4)  # tick 2 holds for the router's fault: a readmit stands for it
    assert w.holding
    w.on_router(KEYS.router_alive, False, 0.5)
    w.on_router(KEYS.router_alive, True, 0.6)
    out = w.on_time(0.6)
    assert [m.kind for _, m in out if isinstance(m, wire.Event)] == ["readmit"]  # type: ignore[attr-defined]
    assert kinds(w.on_time(0.6))[:1] == ["Roster"] and w.step.t == 2
    resumed = planned([], holds=[(1, "fault[1]", "world")], resume=w.checkpoint())
    assert resumed.fault_holds == {}, "a world resumed at tick 2 takes the faults before as applied"
