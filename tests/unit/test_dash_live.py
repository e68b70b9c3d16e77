"""The live view: frames from raw messages (Ticks, Stats, Events, a selected
agent's State and the hub's Bundle), late ticks counted on every Tick, a
restarted world, refusals counted, and the attraction point of step 5."""

from __future__ import annotations

from typing import Any

import numpy as np

from zswarm import testing, wire
from zswarm.core import agents as core_agents
from zswarm.dash.frames import nearest
from zswarm.dash.live import MAX_SELECTED, LiveView
from zswarm.params import Params

EMPTY = wire.NONE_STAMP
P = Params(n_agents=4, k=2, arena=25.0, n_targets=1, memory=20)
KEYS = wire.Keys("lv")


def tick(t: int, late: tuple[int, ...] = (), **kw: Any) -> bytes:
    base: dict[str, Any] = dict(
        ids=(0, 1, 2, 3), x=(1.0, 1.0, 2.0, 1.0, 1.0, 3.0, 9.0, 9.0), s=(False, True, False, False),
        y=(5.0, 5.0), covered=(False,), engaged=1, covered_sum=t, engaged_sum=2 * t, steps=t + 1,
        late=late, duration=0.004, lockstep=True, final=False, dropped={},
    )  # fmt: skip
    return testing.tick(t, **{**base, **kw}).encode()


def view() -> LiveView:
    return LiveView(P, KEYS)


def test_no_frame_before_a_tick_and_one_per_new_tick() -> None:
    v = view()
    assert v.frame() is None
    v.on_tick(tick(3), 100.0)
    f = v.frame()
    assert f is not None and f.t == 3 and f.wall == 100.0 and f.alive == 4
    assert f.xi == 3 / 4 and f.theta == 6 / (4 * 4)
    assert f.rho == P.radius and f.arena == 25.0
    assert v.frame() is None  # nothing new


def test_late_ticks_counted_on_every_tick_the_frame_shows_the_newest() -> None:
    v = view()
    for t in range(10):
        v.on_tick(tick(t, late=(2,) if t in (2, 5, 6) else ()), float(t))
    v.on_tick(tick(4, late=(1,)), 11.0)  # an older tick arriving late changes nothing
    f = v.frame()
    assert f is not None and f.t == 9 and f.late == 3


def test_a_restarted_world_starts_the_count_again() -> None:
    v = view()
    v.on_tick(tick(50, late=(1,)), 1.0)
    v.on_tick(tick(0), 2.0)
    f = v.frame()
    assert f is not None and f.t == 0 and f.late == 0


def test_ticks_that_went_by_unseen_are_counted() -> None:
    v = view()
    v.on_tick(tick(1), 1.0)
    v.on_tick(tick(5), 1.0)
    assert v.unseen_ticks == 3


def test_bad_messages_are_counted_as_the_dashboards_refusals() -> None:
    v = view()
    v.on_tick(b"\xc1garbage", 1.0)
    v.on_stats(KEYS.stats(1), b"junk")
    v.on_tick(tick(1), 1.0)
    f = v.frame()
    assert f is not None and f.dropped == {"dashboard": {"decode": 2}}


def test_refusal_counters_of_world_agents_and_hub() -> None:
    v = view()
    v.on_stats(KEYS.stats(1), wire.Stats("agent/1", 5, {"time": 2}).encode())
    v.on_stats(KEYS.stats(2), wire.Stats("agent/2", 5, {"time": 1, "partial": 4}).encode())
    v.on_stats(KEYS.hub_stats, wire.Stats("hub", 5, {"partial": 1}).encode())
    v.on_tick(tick(6, dropped={"late_cmd": 3}), 1.0)
    f = v.frame()
    assert f is not None
    assert f.dropped == {"world": {"late_cmd": 3}, "agents": {"time": 3, "partial": 4}, "hub": {"partial": 1}}


def test_events_become_run_log_records_and_go_with_one_frame() -> None:
    v = view()
    ev = wire.Event(
        t=7, wall=12.5, source="world", kind="agent_leave", subject="agent/3", detail={"code": -9}
    )
    v.on_event(KEYS.event("world"), ev.encode())
    v.on_event(KEYS.event("up"), ev.encode())  # another source's key: refused
    v.on_tick(tick(8), 1.0)
    f = v.frame()
    assert f is not None
    assert f.events == ({"event": "agent_leave", "t": 7, "wall": 12.5, "source": "world",
                         "subject": "agent/3", "detail": {"code": -9}},)  # fmt: skip
    assert f.dropped == {"dashboard": {"id": 1}}
    v.on_tick(tick(9), 1.0)
    f = v.frame()
    assert f is not None and f.events == ()


def state(i: int, t: int, own: tuple[float, float, int], offer: tuple[float, float, int]) -> bytes:
    x = {0: (1.0, 1.0), 1: (2.0, 1.0), 2: (1.0, 3.0), 3: (9.0, 9.0)}[i]
    return testing.state(i, t, x, a_r=3.5, s=False, own=own, offer=offer).encode()


def bundle(t: int, offers: dict[int, tuple[float, float, int]]) -> bytes:
    states = [wire.decode_state(state(i, t, o, o), i, 25.0, 4) for i, o in offers.items()]
    return testing.bundle(t, states).encode()


def test_only_selected_agents_get_detail_and_at_most_a_few() -> None:
    v = view()
    assert v.select(range(100)) == tuple(range(4))  # ids beyond N are not agents
    assert len(LiveView(Params(n_agents=50, k=20), KEYS).select(range(50))) == MAX_SELECTED
    v.select([1])
    v.on_state(KEYS.state(2), state(2, 5, (0.0, 0.0, EMPTY), (0.0, 0.0, EMPTY)))
    v.on_state(KEYS.state(1), state(1, 5, (4.0, 4.0, 3), (4.0, 4.0, 3)))
    v.on_tick(tick(5), 1.0)
    f = v.frame()
    assert f is not None and set(f.agents) == {1}
    assert f.agents[1] == {"t": 5, "a_r": 3.5, "own": [4.0, 4.0, 3], "offer": [4.0, 4.0, 3]}


def test_detail_is_of_the_frames_tick_though_newer_states_came_first() -> None:
    v = view()
    v.select([0])
    v.on_state(KEYS.state(0), state(0, 5, (4.0, 4.0, 3), (4.0, 4.0, 3)))
    v.on_state(KEYS.state(0), state(0, 6, (0.0, 0.0, EMPTY), (0.0, 0.0, EMPTY)))
    v.on_tick(tick(5), 1.0)
    f = v.frame()
    assert f is not None and f.agents[0]["t"] == 5 and f.agents[0]["own"] == [4.0, 4.0, 3]


def test_attraction_point_is_step_5_over_the_neighbours_offers() -> None:
    # Agent 0 at (1, 1), k = 2: its neighbours are 1 (distance 1) and 2 (distance 2), not 3.
    # Its own sighting is of tick 10; agent 2 offers one of tick 12, agent 3 (no neighbour) of 14.
    v = view()
    v.select([0])
    offers = {0: (4.0, 4.0, 10), 1: (0.0, 0.0, EMPTY), 2: (6.0, 6.0, 12), 3: (8.0, 8.0, 14)}
    v.on_bundle(bundle(15, offers))
    v.on_state(KEYS.state(0), state(0, 15, (4.0, 4.0, 10), (4.0, 4.0, 10)))
    v.on_tick(tick(15), 1.0)
    f = v.frame()
    assert f is not None
    d = f.agents[0]
    assert d["neighbours"] == [1, 2]
    assert d["attraction"] == [6.0, 6.0, 12]
    # The same through the core's step 5 directly.
    nbr_p, nbr_t = np.array([[[0.0, 0.0], [6.0, 6.0]]]), np.array([[EMPTY, 12]])
    att = core_agents.attraction(np.array([[4.0, 4.0]]), np.array([10]), np.array([10]), nbr_p, nbr_t, 15, P)
    assert list(att.p[0]) == [6.0, 6.0] and int(att.stamp[0]) == 12
    assert nearest((0, 1, 2, 3), ((1.0, 1.0), (2.0, 1.0), (1.0, 3.0), (9.0, 9.0)), 0, 2) == (1, 2)


def test_an_expired_memory_gives_no_attraction_point() -> None:
    v = view()
    v.select([0])
    offers = {0: (4.0, 4.0, 1), 1: (0.0, 0.0, EMPTY), 2: (6.0, 6.0, 2), 3: (0.0, 0.0, EMPTY)}
    v.on_bundle(bundle(40, offers))  # M = 20: both sightings are too old at t = 40
    v.on_state(KEYS.state(0), state(0, 40, (4.0, 4.0, 1), (4.0, 4.0, 1)))
    v.on_tick(tick(40), 1.0)
    f = v.frame()
    assert f is not None and f.agents[0]["attraction"] is None


def test_deselecting_forgets_the_detail() -> None:
    v = view()
    v.select([0])
    v.on_state(KEYS.state(0), state(0, 5, (4.0, 4.0, 3), (4.0, 4.0, 3)))
    v.select([])
    v.on_tick(tick(5), 1.0)
    f = v.frame()
    assert f is not None and f.agents == {}
