"""The wire's machine-readable schema (zswarm.wire.schema) against the encoders and decoders:
every message an encoder makes validates against its JSON Schema and converts to its
object view and back byte for byte; every field the schema names is one the decoder
reads (a payload without it, or with a value of another type in it, is refused); and
docs/wire.schema.json and docs/wire.md's tables are what the schema generates."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import pytest

from zswarm import wire
from zswarm.wire import schema

jsonschema = pytest.importorskip("jsonschema")

ROOT = Path(__file__).resolve().parents[2]
L, N, J = 25.0, 10, 2
EMPTY = wire.NONE_STAMP
SIG = bytes(range(64))


def state(i: int, attested: bool = False) -> wire.State:
    return wire.State(7, i, (1.0 + i, 2.0), 2.0, True, (0.0, 0.0, EMPTY), (3.0, 4.0, 5),
                      origin=1 if attested else -1, proof=SIG if attested else b"")  # fmt: skip


def samples() -> list[tuple[str, bytes]]:
    """(message, payload) of every message, made by zswarm's own encoders, attested ones too."""
    tick = wire.Tick(
        t=4, ids=(0, 2), x=(1.0, 1.0, 2.0, 2.0), s=(True, False), y=(3.0, 3.0, 4.0, 4.0),
        covered=(True, False), engaged=1, covered_sum=3, engaged_sum=5, steps=5, late=(2,), duration=0.01,
        lockstep=True, final=False, dropped={"decode": 1},
    )  # fmt: skip
    obs = wire.Obs(7, 3, (1.0, 2.0), ((1, 5.0, 6.0),), (0, 3, 4), False, True, 0.5)
    return [
        ("Obs", obs.encode()),
        ("Obs", wire.Obs(7, 3, (1.0, 2.0), ((1, 5.0, 6.0),), (0, 3), False, True, 0.5, (SIG,)).encode()),
        ("State", state(3).encode()),
        ("State", state(3, attested=True).encode()),
        ("Cmd", wire.Cmd(7, 3, (0.05, -0.05), False).encode()),
        ("Tick", tick.encode()),
        ("Stats", wire.Stats("agent/3", 9, {"time": 2}).encode()),
        ("Roster", wire.Roster(7, (0, 1, 3), True, 0.5).encode()),
        ("Bundle", wire.Bundle.of(7, [state(i) for i in (0, 1, 3)]).encode()),
        ("Bundle", wire.Bundle.of(7, [state(0), state(1, attested=True)]).encode()),
        ("Event", wire.Event(5, 1.7e9, "world", "agent_leave", "agent/2", {"why": "lease", "n": 1}).encode()),
        ("HistoryQuery", wire.HistoryQuery(2, 4).encode()),
        ("History", wire.History(0, 9, (tick.encode(),)).encode()),
        ("Pose", wire.Pose(7, 3, (1.0, 2.0), 0.5, (0.1, 0.0), True, False).encode()),
        ("Info", wire.Info("world", "1.0", wire.VERSION, "1.10.2", "3.11.7", "h", 42, 1.7e9).encode()),
    ]


DECODERS: dict[str, Callable[[bytes], Any]] = {
    "Obs": lambda raw: wire.decode_obs(raw, 3, L, N, J),
    "State": lambda raw: wire.decode_state(raw, 3, L, N),
    "Cmd": lambda raw: wire.decode_cmd(raw, 3, N),
    "Tick": lambda raw: wire.decode_tick(raw, L, N, J),
    "Stats": lambda raw: wire.decode_stats(raw, "agent/3"),
    "Roster": lambda raw: wire.decode_roster(raw, N),
    "Bundle": lambda raw: wire.decode_bundle(raw, L, N),
    "Event": lambda raw: wire.decode_event(raw, "world"),
    "HistoryQuery": wire.decode_history_query,
    "History": lambda raw: wire.decode_history(raw, L, N, J),
    "Pose": lambda raw: wire.decode_pose(raw, 3, L, N),
    "Info": wire.decode_info,
}


def test_the_table_has_every_kind_once() -> None:
    kinds = [m.kind for m in schema.MESSAGES]
    assert kinds == list(range(1, 13)) and {m.name for m in schema.MESSAGES} == set(DECODERS)
    assert wire.INFO == 12 and wire.POSE == 11 and wire.BUNDLE == 7


@pytest.mark.parametrize(("name", "raw"), samples(), ids=lambda v: v if isinstance(v, str) else "")
def test_every_encoded_message_follows_its_schema_and_converts_exactly(name: str, raw: bytes) -> None:
    DECODERS[name](raw)  # a valid message to begin with
    msg, obj = schema.exact_object(raw, name)
    assert msg.name == name
    # The array form validates against the whole wire's schema, and against its own message only.
    view = [wire.VERSION, msg.kind, *obj.values()]
    document = schema.wire_schema()
    jsonschema.Draft202012Validator(document).validate(view)
    for other in schema.MESSAGES:
        own = {**document, "oneOf": [{"$ref": f"#/$defs/{other.name}"}]}
        assert jsonschema.Draft202012Validator(own).is_valid(view) == (other.name == name), other.name
    # The object form validates against its object schema, as JSON, and packs back to the same bytes.
    jsonschema.Draft202012Validator(schema.object_schema(msg)).validate(json.loads(json.dumps(obj)))
    assert schema.from_object(name, json.loads(json.dumps(obj))) == raw


@pytest.mark.parametrize(("name", "raw"), samples(), ids=lambda v: v if isinstance(v, str) else "")
def test_every_field_of_the_schema_is_read_by_the_decoder(name: str, raw: bytes) -> None:
    m = msgpack.unpackb(raw)
    msg = schema.BY_NAME[name]
    decode = DECODERS[name]
    for q, f in enumerate(msg.fields[: len(m) - 2], start=2):
        # Without the field the message is refused.
        if not f.optional:
            with pytest.raises(wire.WireError):
                decode(msgpack.packb(m[:q] + m[q + 1 :], use_bin_type=True))
        # With a value of a type its schema does not allow, too.
        text = f.schema.get("type") == "string"
        wrong = 7 if text and not schema._is_bytes(f.schema) else "x"  # str where bin belongs, too
        with pytest.raises(wire.WireError):
            decode(msgpack.packb([*m[:q], wrong, *m[q + 1 :]], use_bin_type=True))
        spoilt = schema.exact_object(raw, name)[1] | {f.name: 7 if text else "x"}
        assert not jsonschema.Draft202012Validator(schema.object_schema(msg)).is_valid(spoilt), f.name
    # One more field than the schema has is refused by both.
    with pytest.raises(wire.WireError):
        decode(msgpack.packb([*m, 0] if len(m) - 2 == len(msg.fields) else [*m, 0, 0, 0], use_bin_type=True))


def test_what_is_not_of_the_table_is_refused_by_name() -> None:
    tick_raw = dict(samples())["Tick"]
    with pytest.raises(wire.WireError, match=r"a Tick \(kind 4\) where a State belongs"):
        schema.to_object(tick_raw, "State")
    with pytest.raises(wire.WireError, match="not msgpack"):
        schema.to_object(b"\xc1")
    with pytest.raises(wire.WireError, match="schema version 1"):
        schema.to_object(msgpack.packb([1, wire.CMD, 7, 3, 0.0, 0.0, False]))
    with pytest.raises(wire.WireError, match="JSON has no such number"):
        schema.to_object(msgpack.packb([wire.VERSION, wire.CMD, 7, 3, float("nan"), 0.0, False]))
    with pytest.raises(wire.WireError, match="not packed as zswarm packs it"):  # a single float
        single = msgpack.packb([wire.VERSION, wire.CMD, 7, 3, 0.5, 0.0, False], use_single_float=True)
        schema.exact_object(single)
    with pytest.raises(wire.WireError, match="Cmd lacks v1, s"):
        schema.from_object("Cmd", {"t": 1, "id": 0, "v0": 0.0})
    with pytest.raises(wire.WireError, match="no field speed"):
        schema.from_object("Cmd", {"t": 1, "id": 0, "v0": 0.0, "v1": 0.0, "s": False, "speed": 1})
    with pytest.raises(wire.WireError, match="all or none"):
        schema.from_object("State", schema.exact_object(state(3).encode())[1] | {"origin": 1})


def test_the_committed_schema_and_the_docs_tables_are_the_generated_ones() -> None:
    committed = (ROOT / "docs" / "wire.schema.json").read_text()
    assert committed == schema.wire_schema_text(), "run: python -m zswarm.wire.schema > docs/wire.schema.json"
    jsonschema.Draft202012Validator.check_schema(schema.wire_schema())
    for m in schema.MESSAGES:
        jsonschema.Draft202012Validator.check_schema(schema.object_schema(m))
    doc = (ROOT / "docs" / "wire.md").read_text()
    begin, end = "<!-- wire tables: begin (python tools/wire_docs.py) -->\n", "<!-- wire tables: end -->"
    assert begin in doc and end in doc
    assert doc.split(begin, 1)[1].split(end, 1)[0] == schema.markdown(), "run: python tools/wire_docs.py"


def test_the_example_client_speaks_this_wire() -> None:
    # examples/wire_client.py is written from the docs alone (no zswarm import):
    # a version bump must reach it too.
    text = (Path(__file__).resolve().parents[2] / "examples" / "wire_client.py").read_text()
    (line,) = [ln for ln in text.splitlines() if ln.startswith("VERSION, TICK, BUNDLE = ")]
    assert line.split("=")[1].split(",")[0].strip() == str(wire.VERSION)
