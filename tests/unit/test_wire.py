"""The wire module: key grammar, round trips, and every way a message is refused."""

from __future__ import annotations

import math
import struct
from functools import partial
from typing import Any

import msgpack
import pytest

from zswarm import testing, wire

L, N, J = 25.0, 10, 2
EMPTY = wire.NONE_STAMP


# This file's situation: agent 3 at tick 7, with a sighting to offer.
state = partial(testing.state, t=7, id=3, x=(1.0, 2.0), a_r=2.0, s=True, own=(0.0, 0.0, EMPTY),
                offer=(3.0, 4.0, 5))  # fmt: skip
obs = partial(testing.obs, t=7, id=3, x=(1.0, 2.0), targets=((1, 5.0, 6.0),), roster=(0, 3, 4), joined=False,
              lockstep=True, wait=0.5)  # fmt: skip
cmd = partial(testing.cmd, t=7, id=3, v=(0.05, -0.05), s=False)
tick = partial(
    testing.tick, t=4, ids=(0, 2), x=(1.0, 1.0, 2.0, 2.0), s=(True, False), y=(3.0, 3.0, 4.0, 4.0),
    covered=(True, False), engaged=1, covered_sum=3, engaged_sum=5, steps=5, late=(2,),
    duration=0.01, lockstep=True, final=False, dropped={"decode": 1},
)  # fmt: skip


def reason(fn: Any, *args: Any) -> str:
    with pytest.raises(wire.WireError) as info:
        fn(*args)
    return info.value.reason


# ------------------------------------------------------------------- keys


def test_keys_follow_the_grammar_and_agent_keys_share_its_prefix() -> None:
    k = wire.Keys("lab-1")
    assert k.state(3) == "zswarm/lab-1/agent/3/state"
    assert k.cmd(3) == "zswarm/lab-1/agent/3/cmd"
    assert k.obs(3) == "zswarm/lab-1/world/obs/3"
    assert k.tick == "zswarm/lab-1/world/tick"
    prefix = k.agent_prefix(3)
    for key in (k.state(3), k.cmd(3), k.stats(3), k.agent_alive(3)):
        assert key.startswith(prefix)
    assert k.agent_id(k.state(12), "state") == 12
    assert k.obs_id(k.obs(0)) == 0
    assert k.stats_source(k.stats(5)) == "agent/5"


@pytest.mark.parametrize(
    "key",
    [
        "zswarm/other/agent/3/state",  # another swarm
        "zswarm/lab-1/agent/03/state",  # not canonical
        "zswarm/lab-1/agent/x/state",
        "zswarm/lab-1/agent/-1/state",
        "zswarm/lab-1/agent/3/cmd",  # another leaf
        "zswarm/lab-1/agent/3/4/state",
    ],
)
def test_foreign_or_malformed_keys_are_refused(key: str) -> None:
    assert reason(wire.Keys("lab-1").agent_id, key, "state") == "key"


@pytest.mark.parametrize("swarm", ["", "a/b", "a*", "x" * 65, "a b", "$"])
def test_bad_swarm_ids_are_refused(swarm: str) -> None:
    with pytest.raises(ValueError, match="swarm id"):
        wire.Keys(swarm)


# ------------------------------------------------------------- round trips


def test_every_message_round_trips_exactly() -> None:
    s = state(x=(0.1 + 0.2, 1 / 3))
    assert wire.decode_state(s.encode(), 3, L, N) == s
    assert wire.decode_obs(obs().encode(), 3, L, N, J) == obs()
    assert wire.decode_cmd(cmd().encode(), 3, N) == cmd()
    assert wire.decode_tick(tick().encode(), L, N, J) == tick()
    st = wire.Stats("agent/3", 7, {"decode": 2})
    assert wire.decode_stats(st.encode(), "agent/3") == st


def test_the_checked_path_accepts_what_the_fast_path_does_not_expect() -> None:
    # Integer coordinates are valid numbers: the slow path accepts them.
    raw = msgpack.packb([wire.VERSION, wire.STATE, 7, 3, 1, 2, 2.0, True, 0.0, 0.0, EMPTY, 3.0, 4.0, 5])
    assert wire.decode_state(raw, 3, L, N).x == (1.0, 2.0)


# ---------------------------------------------------------------- refusals


def packed(fields: Any) -> bytes:
    out: bytes = msgpack.packb(fields)
    return out


STATE_FIELDS = [wire.VERSION, wire.STATE, 7, 3, 1.0, 2.0, 2.0, True, 0.0, 0.0, EMPTY, 3.0, 4.0, 5]


def with_field(i: int, value: Any) -> bytes:
    f = list(STATE_FIELDS)
    f[i] = value
    return packed(f)


@pytest.mark.parametrize(
    ("raw", "why"),
    [
        (b"\xc1\xff garbage", "decode"),
        (b"", "decode"),
        (packed({"a": 1}), "decode"),
        (packed([1]), "decode"),
        (b"\x00" * (wire.MAX_BYTES + 1), "decode"),
        (with_field(0, wire.VERSION + 1), "version"),
        (with_field(0, "1"), "version"),
        (with_field(1, wire.CMD), "kind"),
        (packed([*STATE_FIELDS, 1]), "shape"),
        (with_field(4, "1.0"), "shape"),
        (with_field(7, 1), "shape"),
        (with_field(4, math.nan), "nonfinite"),
        (with_field(5, math.inf), "nonfinite"),
        (with_field(6, -math.inf), "nonfinite"),
        (with_field(8, math.nan), "nonfinite"),
        (with_field(4, 25.5), "arena"),
        (with_field(5, -0.1), "arena"),
        (with_field(11, 99.0), "arena"),
        (with_field(3, 4), "id"),  # another agent's id on agent 3's key
        (with_field(2, -1), "time"),
        (with_field(13, 8), "time"),  # a sighting from the future
    ],
)
def test_bad_states_are_refused_with_a_reason(raw: bytes, why: str) -> None:
    assert reason(wire.decode_state, raw, 3, L, N) == why


def test_an_id_outside_the_swarm_is_refused_even_on_its_own_key() -> None:
    assert reason(wire.decode_state, state(id=50).encode(), 50, L, N) == "id"


def test_error_messages_name_what_was_wrong() -> None:
    with pytest.raises(wire.WireError, match=r"pose=\(30.0, 2.0\) is outside the arena"):
        wire.decode_state(state(x=(30.0, 2.0)).encode(), 3, L, N)
    with pytest.raises(wire.WireError, match="agent id 4 on the key of agent 3"):
        wire.decode_cmd(cmd(id=4).encode(), 3, N)


@pytest.mark.parametrize(
    ("msg", "why"),
    [
        (obs(x=(1.0, 26.0)), "arena"),
        (obs(targets=((5, 1.0, 1.0),)), "id"),
        (obs(targets=((0, math.nan, 1.0),)), "nonfinite"),
        (obs(roster=(0, 99)), "id"),
        (obs(wait=-1.0), "time"),
        (obs(id=4), "id"),
    ],
)
def test_bad_observations_are_refused(msg: wire.Obs, why: str) -> None:
    assert reason(wire.decode_obs, msg.encode(), 3, L, N, J) == why


@pytest.mark.parametrize(
    ("msg", "why"),
    [(cmd(v=(math.nan, 0.0)), "nonfinite"), (cmd(v=(0.0, math.inf)), "nonfinite"), (cmd(id=4), "id")],
)
def test_bad_commands_are_refused(msg: wire.Cmd, why: str) -> None:
    assert reason(wire.decode_cmd, msg.encode(), 3, N) == why


def test_a_message_of_one_kind_on_another_kinds_key_is_refused() -> None:
    assert reason(wire.decode_cmd, state().encode(), 3, N) == "kind"
    assert reason(wire.decode_state, cmd().encode(), 3, L, N) == "kind"


def test_bad_ticks_and_stats_are_refused() -> None:
    assert reason(wire.decode_tick, tick(x=(1.0, 1.0)).encode(), L, N, J) == "shape"
    assert reason(wire.decode_tick, tick(y=(3.0, 30.0, 4.0, 4.0)).encode(), L, N, J) == "arena"
    assert reason(wire.decode_stats, wire.Stats("agent/4", 1, {}).encode(), "agent/3") == "id"


def test_drops_count_by_reason() -> None:
    drops = wire.Drops()
    for raw in (b"\xc1", with_field(4, math.nan), with_field(4, math.nan)):
        try:
            wire.decode_state(raw, 3, L, N)
        except wire.WireError as err:
            drops.add(err)
    assert drops.as_dict() == {"decode": 1, "nonfinite": 2}
    assert drops.total() == 3


# ------------------------------------------------------ hub: Roster, Bundle


def bundle(states: list[wire.State] | None = None, t: int = 7) -> wire.Bundle:
    rows = states if states is not None else [state(id=i, x=(1.0 + i, 2.0)) for i in (4, 0, 3)]
    return testing.bundle(t, rows)


def bundle_raw(b: wire.Bundle, **columns: bytes) -> bytes:
    """b's encoding with some of its raw columns ("ints", "floats") replaced."""
    m = msgpack.unpackb(b.encode())
    for name, raw in columns.items():
        m[{"ints": 4, "floats": 5}[name]] = raw
    return bytes(msgpack.packb(m, use_bin_type=True))


def test_roster_and_bundle_round_trip_exactly_with_rows_by_id() -> None:
    r = wire.Roster(t=7, ids=(0, 3, 4), lockstep=False, wait=0.04)
    assert wire.decode_roster(r.encode(), N) == r
    b = bundle()
    assert b.ids == (0, 3, 4) and b.rows[:2] == (1.0, 2.0) and len(b) == 3
    assert wire.decode_bundle(b.encode(), L, N) == b
    assert wire.decode_bundle(wire.Bundle.of(7, []).encode(), L, N) == wire.Bundle.of(7, [])
    older = [state(id=1, t=5, offer=(3.0, 4.0, 2)), state(id=2)]  # real time: rows of older ticks
    assert wire.decode_bundle(bundle(older).encode(), L, N).ticks == (5, 7)


def test_bad_rosters_are_refused() -> None:
    assert reason(wire.decode_roster, wire.Roster(7, (0, 10), True, 0.5).encode(), N) == "id"
    assert reason(wire.decode_roster, wire.Roster(7, (0,), True, -1.0).encode(), N) == "time"
    assert reason(wire.decode_roster, state().encode(), N) == "kind"


def test_bad_bundles_are_refused_whole_with_a_reason() -> None:
    b = bundle()
    floats = msgpack.unpackb(b.encode())[5]
    too_many = bytes(msgpack.packb([wire.VERSION, wire.BUNDLE, 7, N + 1, b"", b""]))
    descending = struct.pack("<6q", 3, 7, 6, 1, 7, 6)  # rows (id, tick, stamp)
    empty_slot = bundle([state(offer=(0.0, 0.0, EMPTY))])
    empty_outside = struct.pack("<4d", 1.0, 2.0, 0.0, L + 1)  # the empty slot's point beyond L
    cases = {
        "rows beyond N": (too_many, "shape"),
        "short column": (bundle_raw(b, floats=floats[:-8]), "shape"),
        "ints not bytes": (bundle_raw(b, ints="abc"), "shape"),  # type: ignore[arg-type]
        "ids not ascending": (bundle([state(id=3), state(id=3)]).encode(), "id"),
        "ids descending": (bundle_raw(bundle([state(id=3), state(id=1)]), ints=descending), "id"),
        "id outside N": (bundle([state(id=N)]).encode(), "id"),
        "row tick after t": (bundle([state(t=8)]).encode(), "time"),
        "NaN": (bundle([state(offer=(math.nan, 4.0, 6))]).encode(), "nonfinite"),
        "infinity": (bundle([state(x=(math.inf, 1.0))]).encode(), "nonfinite"),
        "pose outside": (bundle([state(x=(1.0, L + 1))]).encode(), "arena"),
        "pose below 0": (bundle([state(x=(-0.5, 1.0))]).encode(), "arena"),
        "stamp after its tick": (bundle([state(offer=(3.0, 4.0, 8))]).encode(), "time"),
        "stamp negative": (bundle([state(offer=(3.0, 4.0, -3))]).encode(), "time"),
        "memory outside": (bundle([state(offer=(-1.0, 4.0, 6))]).encode(), "arena"),
        "empty slot's point outside": (bundle_raw(empty_slot, floats=empty_outside), "arena"),
        "another kind": (state().encode(), "kind"),
    }
    for what, (raw, why) in cases.items():
        assert reason(wire.decode_bundle, raw, L, N) == why, what
    # The hub sends an empty slot's point (meaningless, so any finite one in a State) as (0, 0).
    empty = wire.decode_bundle(bundle([state(offer=(-5.0, 99.0, EMPTY))]).encode(), L, N)
    assert empty.offer_t == (EMPTY,) and empty.rows[2:] == (0.0, 0.0)


# ------------------------------------------------------------------ Event


event = partial(
    testing.event, t=12, wall=1700000000.25, source="world", kind="agent_leave", subject="agent/3",
    detail={"missing": 2, "ratio": 0.5, "why": "token", "clean": True},
)  # fmt: skip


def test_event_keys_lie_under_their_sources_prefix() -> None:
    k = wire.Keys("lab")
    assert k.event("world") == "zswarm/lab/world/event"
    assert k.event("up") == "zswarm/lab/up/event"
    assert k.event("agent/3") == "zswarm/lab/agent/3/event"
    assert k.event("agent/3").startswith(k.agent_prefix(3))
    assert k.all_events == "zswarm/lab/**/event"
    for source in ("up", "world", "monitor", "hub", "fault", "agent/0", "agent/12"):
        assert k.event_source(k.event(source)) == source
    for bad in ("router", "agent/03", "agent/x", "agent/", "", "world/x"):
        with pytest.raises(ValueError, match="event source"):
            k.event(bad)
    for key in ("zswarm/lab/router/event", "zswarm/other/world/event", "zswarm/lab/agent/01/event",
                "zswarm/lab/world/tick", "zswarm/lab/agent/3/x/event"):  # fmt: skip
        assert reason(k.event_source, key) == "key"


def test_events_round_trip_exactly() -> None:
    e = event()
    assert wire.decode_event(e.encode(), "world") == e
    unknown = event(t=-1, source="agent/4", kind="quarantine", subject="agents", detail={})
    assert wire.decode_event(unknown.encode(), "agent/4") == unknown


def test_an_event_from_another_source_than_its_key_is_refused() -> None:
    with pytest.raises(wire.WireError, match="Event from 'agent/4' on the key of 'world'"):
        wire.decode_event(event(source="agent/4").encode(), "world")


@pytest.mark.parametrize(
    ("msg", "why"),
    [
        (event(t=-2), "time"),
        (event(wall=-1.0), "time"),
        (event(wall=math.nan), "nonfinite"),
        (event(kind="Agent-Leave"), "shape"),
        (event(kind="k" * 33), "shape"),
        (event(kind=""), "shape"),
        (event(subject=""), "shape"),
        (event(subject="s" * 65), "shape"),
        (event(detail={f"k{i}": i for i in range(17)}), "shape"),
        (event(detail={"why": "x" * 201}), "shape"),
        (event(detail={"x": math.inf}), "nonfinite"),
        (event(detail={"x": [1, 2]}), "shape"),
        (event(detail={"x": None}), "shape"),
        (event(detail={"": 1}), "shape"),
    ],
)
def test_bad_events_are_refused(msg: wire.Event, why: str) -> None:
    assert reason(wire.decode_event, msg.encode(), msg.source) == why


def test_an_event_is_not_any_other_message() -> None:
    assert reason(wire.decode_event, tick().encode(), "world") == "kind"
    assert reason(wire.decode_tick, event().encode(), L, N, J) == "kind"
    raw = packed([wire.VERSION, wire.EVENT, 1, 2.0, "world", "x", "world", {1: 2}])
    assert reason(wire.decode_event, raw, "world") == "decode"  # msgpack refuses a non-string map key


# ------------------------------------------------------------ tick history


def test_history_queries_round_trip_and_bad_ones_are_refused() -> None:
    q = wire.HistoryQuery(10, 20)
    assert wire.decode_history_query(q.encode()) == q
    assert wire.Keys("lab").history == "zswarm/lab/world/history"
    assert reason(wire.decode_history_query, wire.HistoryQuery(5, 4).encode()) == "time"
    assert reason(wire.decode_history_query, wire.HistoryQuery(-1, 4).encode()) == "time"
    assert reason(wire.decode_history_query, tick().encode()) == "kind"


def test_history_replies_carry_validated_ticks_in_chunks() -> None:
    raws = [tick(t=t).encode() for t in range(3, 8)]
    assert [wire.tick_number(r) for r in raws] == [3, 4, 5, 6, 7]
    (one,) = wire.history_replies(0, 9, raws)
    got, ticks = wire.decode_history(one.encode(), L, N, J)
    assert got == one and [tk.t for tk in ticks] == [3, 4, 5, 6, 7] and ticks[0] == tick(t=3)
    (empty,) = wire.history_replies(-1, -1, [])
    assert wire.decode_history(empty.encode(), L, N, J) == (empty, [])
    big = [tick(t=t, ids=tuple(range(N)), x=(1.0,) * 2 * N, s=(False,) * N).encode() for t in range(2000)]
    parts = wire.history_replies(0, 1999, big)
    # Each reply fits in one Zenoh batch (64 KiB): a fragmented reply stalls a
    # one-thread Zenoh runtime (wire/world.py, HISTORY_REPLY_BYTES).
    assert len(parts) > 1 and all(len(p.encode()) <= 64 * 1024 - 1024 for p in parts)
    assert [t for p in parts for t in map(wire.tick_number, p.ticks)] == list(range(2000))


def test_bad_history_replies_are_refused_whole() -> None:
    def raw(first: int, last: int, ticks: list[bytes]) -> bytes:
        return wire.History(first, last, tuple(ticks)).encode()

    ok = [tick(t=t).encode() for t in (4, 5)]
    assert reason(wire.decode_history, raw(0, 9, ok[::-1]), L, N, J) == "time"  # not ascending
    assert reason(wire.decode_history, raw(5, 9, ok), L, N, J) == "time"  # outside the held range
    assert reason(wire.decode_history, raw(-1, 3, []), L, N, J) == "time"
    outside = tick(t=6, y=(99.0, 0.0, 0.0, 0.0)).encode()
    assert reason(wire.decode_history, raw(0, 9, [ok[0], outside]), L, N, J) == "arena"
    assert reason(wire.decode_history, raw(0, 9, [event().encode()]), L, N, J) == "kind"
    assert reason(wire.decode_history, packed([wire.VERSION, wire.HISTORY, 0, 9, [1]]), L, N, J) == "shape"


def test_info_keys_and_replies() -> None:
    k = wire.Keys("lab")
    assert k.info("router") == "zswarm/lab/router/info" and k.info("agent/3") == "zswarm/lab/agent/3/info"
    assert k.all_info == "zswarm/lab/**/info"
    with pytest.raises(ValueError):
        k.info("../x")
    info = wire.Info("world", "0.1.0", wire.VERSION, "1.10.2", "3.11.7", "laptop", 12, 1.5)
    assert wire.decode_info(info.encode()) == info
    for bad in (b"\xc1", info.encode()[:-2], wire.Event(1, 1.0, "up", "x", "y", {}).encode()):
        with pytest.raises(wire.WireError):
            wire.decode_info(bad)
