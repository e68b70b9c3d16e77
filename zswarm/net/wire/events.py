"""Events: something that happened to the run (an agent left, a fault was
applied, ...), for the monitor's timeline."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from zswarm.net.wire.codec import EVENT, VERSION, WireError, _int, _num, _pack, _unpack

_EVENT_KIND_RE = re.compile(r"[a-z_]{1,32}")
# An Event's detail: a few named scalars, so that a record stays one short line.
EVENT_DETAIL_MAX = 16
EVENT_TEXT_MAX = 200
_EVENT_SUBJECT_MAX = 64


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened to the run, for the monitor's timeline.

    t: the tick it happened at or was noticed at, -1 when unknown; wall: Unix
    time (time.time()) when it happened; source: who reports it ("up",
    "world", "monitor", "hub", "fault", "agent/<id>"), equal to its key's;
    kind: what happened ([a-z_]{1,32}: agent_leave, world_resume, fault_kill,
    ...); subject: what it is about ("agent/3", "world", "router", ...);
    detail: at most 16 named scalars (strings at most 200 characters).
    """

    t: int
    wall: float
    source: str
    kind: str
    subject: str
    detail: dict[str, int | float | str | bool]

    def encode(self) -> bytes:
        return _pack([VERSION, EVENT, self.t, self.wall, self.source, self.kind, self.subject, self.detail])


def _text(v: Any, what: str, limit: int) -> str:
    if type(v) is not str:
        raise WireError("shape", f"{what} is {type(v).__name__}, not a string")
    if not 0 < len(v) <= limit:
        raise WireError("shape", f"{what} is not 1 to {limit} characters long")
    return v


def _detail(v: Any) -> dict[str, int | float | str | bool]:
    if type(v) is not dict or len(v) > EVENT_DETAIL_MAX:
        raise WireError("shape", f"Event detail is not a map of at most {EVENT_DETAIL_MAX} entries")
    out: dict[str, int | float | str | bool] = {}
    for name, value in v.items():
        _text(name, "an Event detail name", 32)
        if type(value) is float:
            out[name] = _num(value, f"detail {name}")
        elif type(value) in (int, bool):
            out[name] = value
        elif type(value) is str:
            if len(value) > EVENT_TEXT_MAX:
                raise WireError("shape", f"detail {name} is longer than {EVENT_TEXT_MAX} characters")
            out[name] = value
        else:
            raise WireError("shape", f"detail {name} is {type(value).__name__}, not a scalar")
    return out


def decode_event(raw: bytes, key_source: str) -> Event:
    """An Event, refused unless its source is the one its key belongs to."""
    m = _unpack(raw, EVENT, 6, "Event")
    t = _int(m[2], "t")
    if not -1 <= t < 2**62:
        raise WireError("time", f"Event t={t} is neither -1 nor a tick number")
    wall = _num(m[3], "wall")
    if wall < 0.0:
        raise WireError("time", f"Event wall={wall} is not a Unix time")
    if m[4] != key_source:
        raise WireError("id", f"Event from {m[4]!r} on the key of {key_source!r}")
    kind = _text(m[5], "Event kind", 32)
    if not _EVENT_KIND_RE.fullmatch(kind):
        raise WireError("shape", f"Event kind {kind!r} is not 1-32 of [a-z_]")
    subject = _text(m[6], "Event subject", _EVENT_SUBJECT_MAX)
    return Event(t, wall, key_source, kind, subject, _detail(m[7]))
