"""Events: something that happened to the run (an agent left, a fault was
applied, ...), for the monitor's timeline."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from zswarm.wire.codec import EVENT, VERSION, WireError, _int, _num, _pack, _unpack

_EVENT_KIND_RE = re.compile(r"[a-z_]{1,32}")
# An Event's detail: a few named scalars, so that a record stays one short line.
EVENT_DETAIL_MAX = 16
EVENT_TEXT_MAX = 200
_EVENT_SUBJECT_MAX = 64
# An encoded Event at most: 16 details of 32-character names and 200-character
# strings, 4 bytes a character in UTF-8 at worst, come to under 16 KiB;
# anything larger is refused unread (a monitor keeps a tighter bound, its own).
EVENT_MAX_BYTES = 16 * 1024

# Who may report what: an event of these kinds (or prefixes) is about the run
# and its processes, and only the sources that know it may say so (an agent
# cannot report faults of the world, nor a world report a process's exit).
# Other kinds (quarantine, ...) any source may report of what it saw itself.
# The monitor's own records are never on the wire but log_end and log_full.
EVENT_OWNERS: dict[str, frozenset[str]] = {
    "fault_": frozenset({"up", "fault"}),
    "process_": frozenset({"up"}),
    "agent_join": frozenset({"world"}),
    "agent_leave": frozenset({"world"}),
    "agent_refused": frozenset({"world"}),
    "world_": frozenset({"world"}),
    "readmit": frozenset({"world"}),
    "hold_timeout": frozenset({"world"}),
    "partial_tick": frozenset({"world"}),
    "monitor_": frozenset({"monitor"}),
    "service_": frozenset({"monitor"}),
    "gap": frozenset({"monitor"}),
    "untrusted_tick": frozenset({"monitor"}),
    "tick_conflict": frozenset({"monitor"}),
    "events_dropped": frozenset({"monitor"}),
    "log_": frozenset({"monitor"}),  # log_end, log_full: the monitor's, on its own key
}


def event_owners(kind: str) -> frozenset[str] | None:
    """The sources that may report an event of `kind`; None: any source."""
    owners = EVENT_OWNERS.get(kind)
    if owners is None:
        owners = next((v for k, v in EVENT_OWNERS.items() if k.endswith("_") and kind.startswith(k)), None)
    return owners


def may_report(source: str, kind: str) -> bool:
    """Whether `source` ("world", "agent/3", ...) may report an event of `kind`."""
    owners = event_owners(kind)
    return owners is None or source in owners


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
    """An Event, refused unless its source is the one its key belongs to and
    may report its kind (`may_report`)."""
    if len(raw) > EVENT_MAX_BYTES:
        raise WireError("decode", f"Event of {len(raw)} bytes exceeds {EVENT_MAX_BYTES}")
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
    if not may_report(key_source, kind):
        owners = " or ".join(sorted(event_owners(kind) or ()))
        raise WireError("id", f"{key_source} may not report {kind}: only {owners} may")
    subject = _text(m[6], "Event subject", _EVENT_SUBJECT_MAX)
    return Event(t, wall, key_source, kind, subject, _detail(m[7]))
