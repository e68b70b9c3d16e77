"""The wire's decoders on the messages of a full swarm (every agent, every row
of the tick), which they check by shortcuts: the same messages pass, and
every defect is refused with the same reason as in any other message."""

from __future__ import annotations

import math
from typing import Any

import msgpack
import pytest

from zswarm import testing, wire

L, N, T = 25.0, 10, 7
EMPTY = wire.NONE_STAMP


def row(i: int, **kw: Any) -> wire.State:
    base: dict[str, Any] = dict(
        t=T, id=i, x=(1.0 + i, 2.0), a_r=2.0, s=False, own=(0.0, 0.0, EMPTY),
        offer=(3.0, 4.0, 5) if i % 2 else (0.0, 0.0, EMPTY),
    )  # fmt: skip
    return testing.state(**{**base, **kw})


def full(i: int | None = None, **kw: Any) -> bytes:
    """A bundle of agents 0..N-1 at tick T, row i changed by kw."""
    return testing.bundle(T, [row(j, **kw) if j == i else row(j) for j in range(N)]).encode()


def reason(fn: Any, *args: Any) -> str:
    with pytest.raises(wire.WireError) as info:
        fn(*args)
    return info.value.reason


def test_a_full_bundle_round_trips_exactly() -> None:
    b = wire.Bundle.of(T, [row(j) for j in range(N)])
    assert wire.decode_bundle(b.encode(), L, N) == b
    # -0.0 is not below 0: accepted, as in any bundle.
    zero = wire.decode_bundle(full(4, x=(-0.0, 2.0)), L, N)
    assert math.copysign(1.0, zero.rows[16]) == -1.0


@pytest.mark.parametrize(
    ("change", "why"),
    [
        (dict(x=(-0.5, 2.0)), "arena"),
        (dict(x=(1.0, L + 0.5)), "arena"),
        (dict(offer=(-1.0, 4.0, 5)), "arena"),
        (dict(x=(math.nan, 2.0)), "nonfinite"),
        (dict(x=(-math.nan, 2.0)), "nonfinite"),
        (dict(offer=(3.0, -math.inf, 5)), "nonfinite"),
        (dict(offer=(3.0, 4.0, T + 1)), "time"),
        (dict(offer=(3.0, 4.0, -3)), "time"),
        (dict(t=T + 1), "time"),
        (dict(id=N), "id"),
    ],
)
def test_each_defect_in_a_full_bundle_is_refused(change: dict[str, Any], why: str) -> None:
    for i in (0, 5, N - 1):
        assert reason(wire.decode_bundle, full(i, **change), L, N) == why, (change, i)


def test_a_full_bundle_with_older_rows_is_checked_row_by_row() -> None:
    ok = wire.decode_bundle(full(3, t=T - 2, offer=(3.0, 4.0, T - 2)), L, N)
    assert ok.ticks[3] == T - 2
    assert reason(wire.decode_bundle, full(3, t=T - 2, offer=(3.0, 4.0, T - 1)), L, N) == "time"


def raw_obs(roster: list[Any], n_agents: int = N) -> wire.Obs:
    fields = [wire.VERSION, wire.OBS, T, 3, 1.0, 2.0, [], roster, False, True, 0.5]
    return wire.decode_obs(bytes(msgpack.packb(fields)), 3, L, n_agents, 2)


def test_a_full_roster_passes_and_a_look_alike_does_not() -> None:
    assert raw_obs(list(range(N))).roster == tuple(range(N))
    assert raw_obs(list(range(300)), 300).roster == tuple(range(300))  # beyond the shared small ints
    with pytest.raises(wire.WireError) as info:
        raw_obs(list(range(N + 1)))
    assert info.value.reason == "id"
    for look_alike in ([0, 1, True], [0, 1.0, 2]):
        with pytest.raises(wire.WireError) as info:
            raw_obs(look_alike)
        assert info.value.reason == "shape", look_alike
