"""Hypothesis strategies of hostile payloads for every message kind of the wire.

Each kind has a template (a valid message's fields for the given swarm
parameters); a payload is then one of: the template with boundary values in
its fields (0, the arena's edge, -0.0, NaN, infinities, huge and negative
ids and ticks, the empty stamp), the template mutated (a field replaced by
any msgpack value, fields dropped or added, another version or kind), a
truncated or garbled encoding, or arbitrary bytes. Bundles also get columns
that are empty, short, long or mismatched. Used by tests/unit/test_fuzz.py
(in process, many cases) and tests/integration/test_fuzz.py (over real
processes).
"""

from __future__ import annotations

import struct
from dataclasses import replace
from typing import Any

import msgpack
from hypothesis import strategies as st

from zswarm import wire

NAN, INF = float("nan"), float("inf")
BIG = 2**63 - 1

# Any msgpack value, small: what a forger can put in a field.
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12), st.binary(max_size=80),
)  # fmt: skip
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12,
)


def numbers(arena: float) -> st.SearchStrategy[Any]:
    """Boundary numbers for a coordinate, a tick, an id or a stamp."""
    return st.sampled_from([0, 0.0, -0.0, arena, arena + 1e-9, -1e-9, NAN, INF, -INF, 1.0, 2**62, 2**62 - 1,
                            wire.NONE_STAMP, -1, BIG, -(2**63), 7, True, 1e308]) | st.floats()  # fmt: skip


def _bundle_fields(n: int, t: int, arena: float, attested: bool) -> list[Any]:
    ints = struct.pack(f"<{3 * n}q", *[v for i in range(n) for v in (i, t, wire.NONE_STAMP)])
    floats = struct.pack(f"<{4 * n}d", *[arena / 2] * (4 * n))
    out: list[Any] = [wire.VERSION, wire.BUNDLE, t, n, ints, floats]
    if attested:
        out += [struct.pack(f"<{n}q", *[-1] * n), bytes(64 * n)]
    return out


def templates(n_agents: int, n_targets: int, arena: float, t: int = 5) -> dict[str, list[Any]]:
    """A valid message of every kind, as its list of fields."""
    x = (arena / 2, arena / 2)
    none = (0.0, 0.0, wire.NONE_STAMP)
    ids = list(range(n_agents))
    tick = wire.Tick(t=t, ids=tuple(ids), x=(arena / 2,) * 2 * n_agents, s=(False,) * n_agents,
                     y=(arena / 3,) * 2 * n_targets, covered=(False,) * n_targets, engaged=0, covered_sum=0,
                     engaged_sum=0, steps=t + 1, late=(), duration=0.01, lockstep=True, final=False,
                     dropped={})  # fmt: skip
    msgs: dict[str, bytes] = {
        "obs": wire.Obs(t, 0, x, ((0, *x),), tuple(ids), False, True, 0.5).encode(),
        "state": wire.State(t, 0, x, 2.0, True, (*x, t), (*x, t)).encode(),
        "state_attested": wire.State(t, 0, x, 2.0, True, (*x, t), (*x, t), 0, bytes(64)).encode(),
        "cmd": wire.Cmd(t, 0, (0.1, 0.0), False).encode(),
        "pose": wire.Pose(t, 0, x, 0.0, (0.0, 0.0), False, False).encode(),
        "roster": wire.Roster(t, tuple(ids), True, 0.4).encode(),
        "tick": tick.encode(),
        "tick_signed": replace(tick, proof=bytes(64)).encode(),
        "stats": wire.Stats("agent/0", t, {"decode": 1}).encode(),
        "event": wire.Event(t, 1.0, "agent/0", "fuzz", "agent/0", {"n": 1}).encode(),
        "history_query": wire.HistoryQuery(0, t).encode(),
        "history": wire.History(0, t, (tick.encode(),)).encode(),
        "state_none": wire.State(t, 0, x, 2.0, False, none, none).encode(),
    }
    out = {kind: msgpack.unpackb(raw) for kind, raw in msgs.items()}
    out["bundle"] = _bundle_fields(n_agents, t, arena, False)
    out["bundle_attested"] = _bundle_fields(n_agents, t, arena, True)
    return out


def _pack(fields: Any) -> bytes:
    try:
        return bytes(msgpack.packb(fields, use_bin_type=True))
    except (OverflowError, ValueError, TypeError):
        return b"\xc1"  # never msgpack


@st.composite
def payload(draw: st.DrawFn, template: list[Any], arena: float) -> bytes:
    """A hostile payload built from a valid message's fields."""
    fields = list(template)
    how = draw(st.sampled_from(["valid", "boundary", "replace", "resize", "header", "columns", "bytes"]))
    if how == "boundary" and len(fields) > 2:
        for _ in range(draw(st.integers(1, 3))):
            fields[draw(st.integers(2, len(fields) - 1))] = draw(numbers(arena))
    elif how == "replace" and len(fields) > 2:
        fields[draw(st.integers(2, len(fields) - 1))] = draw(values)
    elif how == "resize":
        cut = draw(st.integers(0, len(fields) + 2))
        fields = fields[:cut] + draw(st.lists(values, max_size=3))
    elif how == "header":
        fields[0] = draw(st.sampled_from([0, 1, 2, wire.VERSION + 1, -1, BIG, "3", None, 3.0]))
        if draw(st.booleans()):
            fields[1] = draw(st.integers(-2, 40))
    elif how == "columns":  # byte fields (Bundle columns, proofs) empty, short, long or garbage
        where = [q for q, v in enumerate(fields) if type(v) is bytes]
        if where:
            q = draw(st.sampled_from(where))
            fields[q] = draw(st.sampled_from([b"", fields[q][:-1], fields[q] + b"\x00", fields[q][:8]])
                             | st.binary(max_size=200))  # fmt: skip
            if draw(st.booleans()) and len(fields) > 3 and type(fields[3]) is int:
                fields[3] = draw(st.sampled_from([0, 1, fields[3] + 1, -1, 10**6]))  # the row count
    raw = _pack(fields)
    if how == "bytes":
        raw = draw(st.sampled_from([raw[: draw(st.integers(0, len(raw)))], raw + draw(st.binary(max_size=8))])
                   | st.binary(max_size=64))  # fmt: skip
    return raw


def payloads(n_agents: int, n_targets: int, arena: float,
             only: tuple[str, ...] = ()) -> st.SearchStrategy[tuple[str, bytes]]:  # fmt: skip
    """(kind of the template, hostile payload) for every message kind, or
    those whose names start with one of `only`."""
    kinds = templates(n_agents, n_targets, arena)
    names = sorted(k for k in kinds if not only or k.startswith(only))
    return st.sampled_from(names).flatmap(lambda k: st.tuples(st.just(k), payload(kinds[k], arena)))


# The message kinds each key's leaf carries, for payloads that get past the kind check.
LEAF_KINDS = {leaf: (leaf,) for leaf in ("state", "cmd", "stats", "pose", "obs", "event", "roster", "tick")}
LEAF_KINDS["states"] = ("bundle",)


def keyed(keys: list[str], n_agents: int, n_targets: int,
          arena: float) -> st.SearchStrategy[tuple[str, bytes]]:  # fmt: skip
    """(key, hostile payload): mostly of the kind the key carries, sometimes of any."""

    def of(key: str) -> st.SearchStrategy[tuple[str, bytes]]:
        leaf = key.rsplit("/", 1)[-1] if "/obs/" not in key else "obs"
        fitting = payloads(n_agents, n_targets, arena, LEAF_KINDS.get(leaf, ()))
        anything = payloads(n_agents, n_targets, arena)
        return st.tuples(st.just(key), st.one_of(fitting, fitting, fitting, anything).map(lambda kr: kr[1]))

    return st.sampled_from(keys).flatmap(of)
