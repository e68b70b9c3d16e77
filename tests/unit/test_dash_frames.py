"""Dashboard frames: the JSON round trip, refusals naming the field, frames
of a world Tick, and the neighbour rule of the page."""

from __future__ import annotations

import json
import random
from typing import Any

import pytest

from zswarm import wire
from zswarm.dash.frames import Frame, FrameError, frame_from_json, frame_of_tick, frame_to_json, neighbours


def frame(**kw: Any) -> Frame:
    base: dict[str, Any] = dict(
        t=12, wall=1700000000.25, arena=25.0, rho=1.0, ids=(0, 2, 5),
        x=((1.0, 2.0), (3.5, 4.0), (10.0, 0.0)), tracking=(True, False, True),
        targets=((5.0, 5.0),), xi=0.25, theta=0.5, alive=3, duration_ms=3.125, late=1,
        dropped={"agents": {"time": 2}}, events=({"event": "agent_leave", "t": 11, "wall": 1.0,
                                                   "source": "world", "subject": "agent/1", "detail": {}},),
        agents={2: {"own": [1.0, 2.0, 10], "offer": [1.0, 2.0, 10], "a_r": 2.0}},
    )  # fmt: skip
    base.update(kw)
    return Frame(**base)


def test_round_trip_through_json_text() -> None:
    f = frame()
    assert frame_from_json(json.loads(json.dumps(frame_to_json(f)))) == f


def test_agent_ids_are_string_keys_in_json() -> None:
    assert list(frame_to_json(frame())["agents"]) == ["2"]


def test_lengths_must_agree() -> None:
    with pytest.raises(FrameError, match="ids, x and tracking"):
        frame(tracking=(True,))


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("t", 1.5, "t is float"),
        ("xi", "x", "xi is str"),
        ("xi", True, "xi is bool"),
        ("theta", float("nan"), "theta is nan"),
        ("x", [[1.0]], r"x\[0\] is not a pair"),
        ("tracking", [1, 0, 1], "tracking holds"),
        ("dropped", {"world": {"time": 1.0}}, "dropped.world.time"),
        ("agents", {"02": {}}, "agents has key '02'"),
        ("events", [3], r"events\[0\]"),
    ],
)
def test_bad_field_is_named(field: str, value: Any, message: str) -> None:
    d = frame_to_json(frame())
    d[field] = value
    with pytest.raises(FrameError, match=message):
        frame_from_json(d)


def test_missing_field_is_named() -> None:
    d = frame_to_json(frame())
    del d["rho"]
    with pytest.raises(FrameError, match="no field 'rho'"):
        frame_from_json(d)


def test_frame_of_tick_computes_running_metrics_as_the_monitor() -> None:
    tick = wire.Tick(
        t=9, ids=(0, 3), x=(1.0, 2.0, 3.0, 4.0), s=(False, True), y=(5.0, 6.0, 7.0, 8.0),
        covered=(True, False), engaged=1, covered_sum=6, engaged_sum=5, steps=10, late=(3,),
        duration=0.0021, lockstep=True, final=False, dropped={"late_cmd": 1},
    )  # fmt: skip
    f = frame_of_tick(tick, arena=25.0, rho=1.0, n_agents=4, n_targets=2, wall=3.0, late=2)
    assert f.x == ((1.0, 2.0), (3.0, 4.0))
    assert f.targets == ((5.0, 6.0), (7.0, 8.0))
    assert f.xi == 6 / (10 * 2) and f.theta == 5 / (10 * 4)
    assert f.alive == 2 and f.late == 2 and f.duration_ms == 2.1
    assert f.dropped == {"world": {"late_cmd": 1}}


def test_neighbours_nearest_first_ties_to_the_lower_id() -> None:
    # Agents 1 and 4 are both at distance 1 from agent 0: 1 comes first.
    f = frame(ids=(0, 1, 4, 7), x=((5.0, 5.0), (6.0, 5.0), (5.0, 4.0), (5.0, 5.5)),
              tracking=(False,) * 4, agents={})  # fmt: skip
    assert neighbours(f, 0, 1) == (7,)
    assert neighbours(f, 0, 2) == (7, 1)
    assert neighbours(f, 0, 3) == (7, 1, 4)
    assert neighbours(f, 0, 10) == (7, 1, 4)  # fewer alive than k


def test_neighbours_match_a_stable_sort_on_random_frames() -> None:
    rng = random.Random(3)
    for _ in range(50):
        n = rng.randint(2, 30)
        ids = tuple(sorted(rng.sample(range(60), n)))
        # Coarse grid: many exact ties.
        x = tuple((float(rng.randint(0, 4)), float(rng.randint(0, 4))) for _ in ids)
        f = frame(ids=ids, x=x, tracking=(False,) * n, agents={})
        me = rng.choice(ids)
        k = rng.randint(1, n)
        q = ids.index(me)
        d2 = [(a - x[q][0]) ** 2 + (b - x[q][1]) ** 2 for a, b in x]
        order = sorted((j for j in range(n) if j != q), key=lambda j: d2[j])  # stable: by id on ties
        assert neighbours(f, me, k) == tuple(ids[j] for j in order[:k])


def test_neighbours_of_an_absent_agent_is_refused() -> None:
    with pytest.raises(ValueError, match="agent 3 is not alive"):
        neighbours(frame(), 3, 2)
