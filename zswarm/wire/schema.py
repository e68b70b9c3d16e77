"""The wire's machine-readable description: every message, field by field (docs/wire.md).

This module owns the one table from which the other views of a message are
made: its JSON Schema as it travels (`wire_schema`, written to
docs/wire.schema.json), its JSON Schema as a named object (`object_schema`:
a recording's ``/wire/`` channels, `zswarm topic echo --format json`), the
exact conversions between the two (`to_object`, `to_array`), and
docs/wire.md's field tables (`markdown`). In the JSON views a msgpack ``bin``
is a base64 string; the decoders stay the authority on what is accepted.
tests/unit/test_wire_schema.py holds the table to the encoders and decoders.
"""

from __future__ import annotations

import base64
import binascii
import json
from dataclasses import dataclass
from typing import Any

import msgpack

from zswarm.wire.codec import MAX_BYTES, NONE_STAMP, VERSION, WireError, _pack

JSON_SCHEMA = "https://json-schema.org/draft/2020-12/schema"
Schema = dict[str, Any]


def _tick(text: str = "a tick") -> Schema:
    return {"type": "integer", "minimum": 0, "maximum": 2**62 - 1, "description": text}


def _id(text: str) -> Schema:
    return {"type": "integer", "minimum": 0, "description": text}


def _num(text: str, **bounds: float) -> Schema:
    return {"type": "number", **bounds, "description": text}


def _bool(text: str) -> Schema:
    return {"type": "boolean", "description": text}


def _str(text: str, **more: Any) -> Schema:
    return {"type": "string", **more, "description": text}


def _stamp(text: str) -> Schema:
    return {"type": "integer", "minimum": NONE_STAMP, "maximum": 2**62 - 1,
            "description": f"{text}; {NONE_STAMP} (-2^62): empty, its point means nothing"}  # fmt: skip


def _bytes(text: str) -> Schema:
    return {"type": "string", "contentEncoding": "base64", "description": f"msgpack bin: {text}"}


def _list(items: Schema, text: str) -> Schema:
    return {"type": "array", "items": items, "description": text}


def _counters(text: str) -> Schema:
    return {"type": "object", "additionalProperties": {"type": "integer"}, "maxProperties": 64,
            "description": text}  # fmt: skip


@dataclass(frozen=True)
class Field:
    name: str
    schema: Schema
    optional: bool = False  # a trailing field sent only with attestation on

    @property
    def text(self) -> str:
        return str(self.schema["description"])


@dataclass(frozen=True)
class Message:
    name: str
    kind: int
    key: str  # the key it travels on (docs/wire.md, key grammar)
    path: str  # writer -> reader
    fields: tuple[Field, ...]
    text: str
    any_version: bool = False  # Info: accepted from any wire version (telling them apart is its use)

    @property
    def required(self) -> tuple[Field, ...]:
        return tuple(f for f in self.fields if not f.optional)


_PROOF = "a 64-byte Ed25519 signature by the world (zswarm.security.attest)"
_TICK_MAP = "the world's refused-message counters by reason (docs/wire.md, refusal counters)"

MESSAGES: tuple[Message, ...] = (
    Message("Obs", 1, "zswarm/<swarm>/world/obs/<id>", "world -> agent <id>", (
        Field("t", _tick("the tick")),
        Field("id", _id("the agent, equal to the key's <id>")),
        Field("x0", _num("the agent's pose x[t], first coordinate, in [0, L]")),
        Field("x1", _num("the agent's pose x[t], second coordinate, in [0, L]")),
        Field("targets", _list(
            {"type": "array", "prefixItems": [{"type": "integer", "minimum": 0}, {"type": "number"},
                                              {"type": "number"}], "items": False, "minItems": 3},
            "the targets within rho of the agent, each [target index, y0, y1], at most J")),
        Field("roster", _list({"type": "integer", "minimum": 0},
                              "the agents whose State of tick t the world expects")),
        Field("joined", _bool("the agent (re)joins now: it starts from the initial memory")),
        Field("lockstep", _bool("decide only on the states of tick t, waiting at most `wait` for them")),
        Field("wait", _num("seconds to wait for the states (0 in real time)", minimum=0, maximum=60)),
        Field("proofs", _list(_bytes(_PROOF), "one signature per target, in the targets' order"), True),
    ), "what the world tells agent <id> at tick t: its pose and the targets it sees"),
    Message("State", 2, "zswarm/<swarm>/agent/<id>/state", "agent -> agents, hub", (
        Field("t", _tick("the tick")),
        Field("id", _id("the agent, equal to the key's <id>")),
        Field("x0", _num("its pose, first coordinate, in [0, L]")),
        Field("x1", _num("its pose, second coordinate, in [0, L]")),
        Field("a_r", _num("its repulsion strength a_R")),
        Field("s", _bool("its tracking state S, as tick t - 1 left it")),
        Field("own_p0", _num("its own sighting's point, first coordinate")),
        Field("own_p1", _num("its own sighting's point, second coordinate")),
        Field("own_stamp", _stamp("the tick of its own sighting")),
        Field("offer_p0", _num("what it offers its neighbours (step 5), first coordinate")),
        Field("offer_p1", _num("what it offers its neighbours, second coordinate")),
        Field("offer_stamp", _stamp("the tick of what it offers")),
        Field("origin", _id("who sighted what it offers (attested offers only)"), True),
        Field("proof", _bytes(f"the world's signature of that sighting, {_PROOF}"), True),
    ), "what agent <id> tells every agent at tick t"),
    Message("Cmd", 3, "zswarm/<swarm>/agent/<id>/cmd", "agent -> world", (
        Field("t", _tick("the tick it decides for")),
        Field("id", _id("the agent, equal to the key's <id>")),
        Field("v0", _num("its velocity command, first coordinate")),
        Field("v1", _num("its velocity command, second coordinate")),
        Field("s", _bool("the S it reported in State(t)")),
    ), "agent <id>'s velocity command for tick t"),
    Message("Tick", 4, "zswarm/<swarm>/world/tick", "world -> monitor, tools", (
        Field("t", _tick("the tick")),
        Field("ids", _list({"type": "integer", "minimum": 0}, "the agents alive at t, ascending")),
        Field("x", _list({"type": "number"}, "their poses after the tick's move (what they decide from at "
                                             "t + 1), flattened: x0, x1 of ids[0], then of ids[1]")),
        Field("s", _list({"type": "boolean"}, "the S each reported, in the order of ids")),
        Field("y", _list({"type": "number"}, "the targets' positions after their move, flattened pairs")),
        Field("covered", _list({"type": "boolean"}, "cov(m, t) per target: some agent within rho")),
        Field("engaged", {"type": "integer", "minimum": 0, "description": "how many S are set at t"}),
        Field("covered_sum", {"type": "integer", "minimum": 0,
                              "description": "the running sum of cov(m, u) over targets m and ticks u <= t"}),
        Field("engaged_sum", {"type": "integer", "minimum": 0,
                              "description": "the running sum of `engaged` over ticks u <= t"}),
        Field("steps", {"type": "integer", "minimum": 0, "description": "the ticks in those sums (t + 1)"}),
        Field("late", _list({"type": "integer", "minimum": 0},
                            "agents whose command for t was missing when the tick closed")),
        Field("duration", _num("seconds the tick took")),
        Field("lockstep", _bool("the world runs in lockstep")),
        Field("final", _bool("the run's last tick")),
        Field("dropped", _counters(_TICK_MAP)),
        Field("proof", _bytes("the world's signature of the Tick's encoding without this field, "
                              f"{_PROOF}; the monitor logs only ticks it signed"), True),
    ), "the world's facts of tick t"),
    Message("Stats", 5, "zswarm/<swarm>/agent/<id>/stats, .../hub/stats", "agent, hub -> monitor", (
        Field("source", _str("`agent/<id>` or `hub`, its key's")),
        Field("t", {"type": "integer", "description": "the newest tick it has seen"}),
        Field("dropped", _counters("its refused-message counters by reason")),
    ), "a process's refused-message counters, about once a second"),
    Message("Roster", 6, "zswarm/<swarm>/world/roster", "world -> hub", (
        Field("t", _tick("the tick")),
        Field("ids", _list({"type": "integer", "minimum": 0}, "the agents sent Obs(t)")),
        Field("lockstep", _bool("as in their Obs")),
        Field("wait", _num("seconds the hub may wait for their states", minimum=0, maximum=60)),
    ), "the world's opening of tick t, for the hub"),
    Message("Bundle", 7, "zswarm/<swarm>/hub/states", "hub -> agents", (
        Field("t", _tick("the tick")),
        Field("n", {"type": "integer", "minimum": 0, "description": "rows: one per agent, ascending ids"}),
        Field("ints", _bytes("n rows of three little-endian int64: id, the State's t, offer stamp")),
        Field("floats", _bytes("n rows of four little-endian float64: x0, x1, offer p0, offer p1")),
        Field("origins", _bytes("n little-endian int64: the offer's sighter, -1 for none"), True),
        Field("proofs", _bytes("n signatures of 64 bytes, in row order (zeros for origin -1)"), True),
    ), "the hub's republication, at tick t, of the states it gathered"),
    Message("Event", 8, "zswarm/<swarm>/<source>/event", "source -> monitor", (
        Field("t", {"type": "integer", "minimum": -1, "description": "the tick, -1 when unknown"}),
        Field("wall", _num("Unix time when it happened, seconds", minimum=0)),
        Field("source", _str("who reports it: up, world, monitor, hub, fault or agent/<id>, its key's")),
        Field("kind", _str("what happened (agent_leave, fault_kill, ...)", pattern="^[a-z_]{1,32}$")),
        Field("subject", _str("what it is about (agent/3, world, ...)", minLength=1, maxLength=64)),
        Field("detail", {"type": "object", "maxProperties": 16, "description": "named scalars",
                         "additionalProperties": {"type": ["integer", "number", "boolean", "string"]}}),
    ), "something that happened to the run, for the monitor's timeline"),
    Message("HistoryQuery", 9, "zswarm/<swarm>/world/history (query payload)", "monitor -> world", (
        Field("first", _tick("the first tick asked for")),
        Field("last", _tick("the last tick asked for, inclusive")),
    ), "a query for the Ticks first..last"),
    Message("History", 10, "zswarm/<swarm>/world/history (reply)", "world -> monitor", (
        Field("held_first", {"type": "integer", "minimum": -1, "description": "the first tick held, or -1"}),
        Field("held_last", {"type": "integer", "minimum": -1, "description": "the last tick held, or -1"}),
        Field("ticks", _list(_bytes("a Tick, encoded as on the tick key"), "the asked ticks it holds")),
    ), "one reply to a HistoryQuery"),
    Message("Pose", 11, "zswarm/<swarm>/agent/<id>/pose", "agent -> world (hardware mode)", (
        Field("t", _tick("the tick the pose is for")),
        Field("id", _id("the agent, equal to the key's <id>")),
        Field("x0", _num("its body's pose, first coordinate, in [0, L]")),
        Field("x1", _num("its body's pose, second coordinate, in [0, L]")),
        Field("heading", _num("its body's heading, radians")),
        Field("v0", _num("the velocity it last commanded, first coordinate")),
        Field("v1", _num("the velocity it last commanded, second coordinate")),
        Field("s", _bool("the S it reported in State(t - 1)")),
        Field("stopped", _bool("a safety rule holds its body stopped")),
    ), "agent <id>'s body's pose for tick t"),
    Message("Info", 12, "zswarm/<swarm>/<source>/info (reply)", "any process -> zswarm doctor", (
        Field("source", _str("the process: up, world, monitor, hub, router or agent/<id>")),
        Field("zswarm", _str("its zswarm version", maxLength=200)),
        Field("wire", {"type": "integer", "description": "its wire version"}),
        Field("zenoh", _str("its eclipse-zenoh version", maxLength=200)),
        Field("python", _str("its Python version", maxLength=200)),
        Field("host", _str("its host name", maxLength=200)),
        Field("pid", {"type": "integer", "description": "its process id"}),
        Field("wall", _num("its clock when it answered, Unix time in seconds")),
        Field("params", _str("its parameters' digest (Params.digest), empty for the router", maxLength=64)),
        Field("values", {"type": "object", "maxProperties": 128, "description":
                         "its parameters, name: scalar (empty for the router)"}),
    ), "a process's versions, host, clock and parameters, its reply to an empty query on its info key",
        any_version=True),
)  # fmt: skip

BY_NAME = {m.name: m for m in MESSAGES}
BY_KIND = {m.kind: m for m in MESSAGES}


# ---------------------------------------------------------------- the schemas


def _is_bytes(schema: Schema) -> bool:
    return schema.get("contentEncoding") == "base64"


def array_schema(m: Message) -> Schema:
    """The JSON Schema of message `m` as it travels: the array [VERSION, KIND, field, ...]."""
    version: Schema = {"type": "integer", "description": "the sender's wire version"} if m.any_version else {
        "const": VERSION, "description": "the wire version"}  # fmt: skip
    items = [version, {"const": m.kind, "description": f"the kind: {m.name}"}, *(f.schema for f in m.fields)]
    return {
        "title": m.name, "description": f"{m.text} ({m.path}, on {m.key})", "type": "array",
        "prefixItems": items, "items": False, "minItems": 2 + len(m.required), "maxItems": 2 + len(m.fields),
        "x-kind": m.kind, "x-key": m.key,
    }  # fmt: skip


def _loose(schema: Schema) -> Schema:
    """A field's schema for viewers that read only `items` (Foxglove): a
    fixed-size tuple of numbers becomes an array of numbers."""
    out = dict(schema)
    if "prefixItems" in out:
        out.pop("prefixItems")
        out.pop("minItems", None)
        out["items"] = {"type": "number"}
    if isinstance(out.get("items"), dict):
        out["items"] = _loose(out["items"])
    return out


def object_schema(m: Message) -> Schema:
    """The JSON Schema of message `m` as a named object (a recording's
    ``/wire/`` channels, `topic echo --format json`)."""
    return {
        "$schema": JSON_SCHEMA, "title": f"zswarm.wire.{m.name}", "description": f"{m.text} ({m.path})",
        "type": "object", "properties": {f.name: _loose(f.schema) for f in m.fields},
        "required": [f.name for f in m.required], "additionalProperties": False,
    }  # fmt: skip


def wire_schema() -> Schema:
    """The whole wire as one JSON Schema document (docs/wire.schema.json)."""
    return {
        "$schema": JSON_SCHEMA,
        "$id": f"https://zswarm.invalid/wire/{VERSION}",
        "title": f"zswarm wire, version {VERSION}",
        "description": (
            "Every zswarm message is a msgpack array [VERSION, KIND, field, ...] (docs/wire.md). A value "
            "whose schema has contentEncoding base64 is a msgpack bin on the wire; every other value is "
            "the msgpack value of the JSON type named. Trailing fields beyond minItems are sent only with "
            "attestation on. x-key is the Zenoh key it travels on."
        ),
        "x-version": VERSION,
        "oneOf": [{"$ref": f"#/$defs/{m.name}"} for m in MESSAGES],
        "$defs": {m.name: array_schema(m) for m in MESSAGES},
    }


def wire_schema_text() -> str:
    return json.dumps(wire_schema(), indent=1) + "\n"


# ---------------------------------------------------------------- the views


def _bins(m: Message) -> tuple[tuple[int, bool], ...]:
    """The positions among a message's fields that hold bin: (index, a list of them)."""
    out = []
    for q, f in enumerate(m.fields):
        items = f.schema.get("items")
        if _is_bytes(f.schema):
            out.append((q, False))
        elif isinstance(items, dict) and _is_bytes(items):
            out.append((q, True))
    return tuple(out)


BINS = {m.name: _bins(m) for m in MESSAGES}


def _b64(v: Any, what: str) -> str:
    if type(v) is not bytes:
        raise WireError("shape", f"{what} is {type(v).__name__}, not bytes")
    return base64.b64encode(v).decode("ascii")


def _wire_value(v: Any, schema: Schema, what: str) -> Any:
    if _is_bytes(schema):
        if type(v) is not str:
            raise WireError("shape", f"{what} is {type(v).__name__}, not a base64 string")
        try:
            return base64.b64decode(v, validate=True)
        except (binascii.Error, ValueError):
            raise WireError("shape", f"{what} is not base64") from None
    if type(v) is list:
        items = schema.get("items")
        sub = items if isinstance(items, dict) else {}
        return [_wire_value(x, sub, what) for x in v]
    return v


def unpack(raw: bytes) -> list[Any]:
    """The message array of a payload, not yet checked beyond msgpack."""
    if len(raw) > MAX_BYTES:
        raise WireError("decode", f"a payload of {len(raw)} bytes exceeds {MAX_BYTES}")
    try:
        m = msgpack.unpackb(raw, use_list=True, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise WireError("decode", f"not msgpack ({type(exc).__name__})") from None
    if type(m) is not list or len(m) < 2 or type(m[0]) is not int or type(m[1]) is not int:
        raise WireError("decode", "not a zswarm message array")
    return m


def _header(raw: bytes, name: str | None) -> tuple[Message, list[Any]]:
    """The message (of `name`, when given) and its array, its version, kind and field count checked."""
    m = unpack(raw)
    msg = BY_KIND.get(m[1])
    if msg is None:
        raise WireError("kind", f"message kind {m[1]} is none of the wire's")
    if name is not None and msg.name != name:
        raise WireError("kind", f"a {msg.name} (kind {msg.kind}) where a {name} belongs")
    if m[0] != VERSION and not msg.any_version:
        raise WireError("version", f"{msg.name} has schema version {m[0]}, expected {VERSION}")
    n = len(m) - 2
    if n not in (len(msg.required), len(msg.fields)):
        expected = f"{len(msg.required)} or {len(msg.fields)}"
        raise WireError("shape", f"{msg.name} has {n} fields, expected {expected}")
    return msg, m


def _object(msg: Message, m: list[Any]) -> dict[str, Any]:
    """The named fields of the array (changed in place: bin becomes base64)."""
    values = m[2:]
    for q, many in BINS[msg.name]:
        if q < len(values):
            what = f"{msg.name} {msg.fields[q].name}"
            v = values[q]
            if many and type(v) is not list:
                raise WireError("shape", f"{what} is {type(v).__name__}, not a list")
            values[q] = [_b64(x, what) for x in v] if many else _b64(v, what)
    return dict(zip((f.name for f in msg.fields), values, strict=False))


def _text(msg: Message, obj: dict[str, Any]) -> str:
    """The object as JSON, one C-level pass that also refuses what JSON cannot hold."""
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except ValueError:
        raise WireError("nonfinite", f"{msg.name} holds NaN or infinity: JSON has no such number") from None
    except TypeError:
        raise WireError("shape", f"{msg.name} holds bytes where none belong") from None


def to_object(raw: bytes, name: str | None = None) -> tuple[Message, dict[str, Any]]:
    """The message and its named-object view; WireError if it is not of the
    table's shape (of message `name`, when given). Exact: `to_array` of the
    object packs to `raw` again for any payload zswarm's encoders made
    (`exact_object` checks it for any other)."""
    msg, m = _header(raw, name)
    obj = _object(msg, m)
    _text(msg, obj)
    return msg, obj


def json_text(raw: bytes, name: str | None = None) -> tuple[Message, str]:
    """The object view as JSON text, refused unless it packs back to `raw`
    byte for byte (`exact_object`): what a recording's /wire/ channels hold."""
    msg, m = _header(raw, name)
    if _pack(m) != raw:  # the object is this array with bin as base64: it packs back iff the array does
        raise WireError("shape", f"{msg.name} is not packed as zswarm packs it")
    return msg, _text(msg, _object(msg, m))


def to_array(name: str, obj: dict[str, Any], version: int = VERSION) -> list[Any]:
    """The message array of message `name`'s object view (fields by name,
    the optional ones all or none); WireError naming what is missing."""
    msg = BY_NAME.get(name)
    if msg is None:
        raise WireError("kind", f"{name!r} is no message of the wire")
    if type(obj) is not dict:
        raise WireError("shape", f"a {name} is a JSON object of its fields")
    unknown = sorted(set(obj) - {f.name for f in msg.fields})
    if unknown:
        raise WireError("shape", f"{name} has no field {', '.join(unknown)}")
    missing = [f.name for f in msg.required if f.name not in obj]
    if missing:
        raise WireError("shape", f"{name} lacks {', '.join(missing)}")
    extra = [f for f in msg.fields if f.optional]
    given = [f.name in obj for f in extra]
    if any(given) and not all(given):
        names = ", ".join(f.name for f in extra)
        raise WireError("shape", f"{name} takes its optional fields ({names}) all or none")
    fields = msg.fields if all(given) and extra else msg.required
    return [version, msg.kind, *(_wire_value(obj[f.name], f.schema, f"{name} {f.name}") for f in fields)]


def from_object(name: str, obj: dict[str, Any]) -> bytes:
    """The payload of an object view (fields checked for presence, not value)."""
    return _pack(to_array(name, obj))


def exact_object(raw: bytes, name: str | None = None) -> tuple[Message, dict[str, Any]]:
    """`to_object`, refused unless the object packs back to `raw` byte for
    byte (a foreign encoder's single floats or oversized integers would not)."""
    msg, m = _header(raw, name)
    if _pack(m) != raw:
        raise WireError("shape", f"{msg.name} is not packed as zswarm packs it")
    obj = _object(msg, m)
    _text(msg, obj)
    return msg, obj


# ---------------------------------------------------------------- the docs


def _type_text(schema: Schema) -> str:
    if _is_bytes(schema):
        return "bin"
    if "const" in schema:
        return f"int = {schema['const']}"
    kind = schema.get("type")
    if kind == "array":
        items = schema.get("items")
        if "prefixItems" in schema:
            return "[" + ", ".join(_type_text(s) for s in schema["prefixItems"]) + "]"
        return f"array of {_type_text(items) if isinstance(items, dict) else 'any'}"
    if kind == "object":
        counts = schema.get("additionalProperties") == {"type": "integer"}
        return "map str -> int" if counts else "map str -> scalar"
    names = {"integer": "int", "number": "float", "boolean": "bool", "string": "str"}
    if isinstance(kind, list):
        return " or ".join(names.get(str(k), str(k)) for k in kind)
    text = names.get(str(kind), str(kind))
    lo, hi = schema.get("minimum"), schema.get("maximum")
    if kind in ("integer", "number") and lo is not None and hi is not None and hi - lo < 1000:
        text += f" in [{lo:g}, {hi:g}]"
    elif kind in ("integer", "number") and lo == 0:
        text += " >= 0"
    return text


def _md(text: str) -> str:
    """Prose for a Markdown table: `<id>` would be read as an HTML tag."""
    return text.replace("<", "&lt;").replace(">", "&gt;")


def markdown() -> str:
    """docs/wire.md's message tables: the summary, then each message's fields by position."""
    lines = ["| kind | message | key | writer -> reader |", "|---|---|---|---|"]
    lines += [f"| {m.kind} | {m.name} | `{m.key}` | {_md(m.path)} |" for m in MESSAGES]
    for m in MESSAGES:
        lines += ["", f"**{m.name}** (kind {m.kind}): {_md(m.text)}.", "",
                  "| # | field | type | meaning |", "|---|---|---|---|"]  # fmt: skip
        version = "the sender's wire version (any)" if m.any_version else f"the wire version, {VERSION}"
        lines += [f"| 0 | version | int | {version} |", f"| 1 | kind | int = {m.kind} | {m.name} |"]
        for q, f in enumerate(m.fields, start=2):
            more = " (attestation only)" if f.optional else ""
            lines.append(f"| {q} | `{f.name}` | {_type_text(f.schema)} | {_md(f.text)}{more} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # python -m zswarm.wire.schema > docs/wire.schema.json
    print(wire_schema_text(), end="")
