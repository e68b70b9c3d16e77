"""What every message shares: the schema version and kinds, the size limit,
`WireError` and the refused-message counters (`Drops`), the msgpack
encoding, and the checks the decoders build on."""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import msgpack

# The schema version: every message carries it, and a message of another is refused.
VERSION = 3

# Message kinds: the second array element, so a message published on the
# wrong key (a State on a cmd key) is refused, not misread.
OBS, STATE, CMD, TICK, STATS, ROSTER, BUNDLE, EVENT, HISTORY_QUERY, HISTORY = 1, 2, 3, 4, 5, 6, 7, 8, 9, 10
POSE = 11
INFO = 12  # what a process says of itself when asked (zswarm doctor)

# No honest message comes near this (a Tick of 1000 agents is ~40 KB); the
# limit stops a foreign publisher from making a process unpack megabytes.
MAX_BYTES = 1 << 20

# A memory slot holding nothing (zswarm.core.state.NONE), repeated here so
# the wire has no dependency on the core.
NONE_STAMP = -(2**62)


class WireError(ValueError):
    """An incoming message or key that is refused; `reason` names the counter."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(f"{reason}: {message}")
        self.reason = reason


class Drops:
    """Counts of refused messages by reason (what the monitor shows).

    One more counter rides along, `partial`: lockstep decisions (agents) and
    bundles (hub) made at their deadline without every roster state. Such a
    tick still runs, but it is no longer the simulator's synchronous step.
    """

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self.last: str = ""

    def add(self, err: WireError) -> None:
        self.counts[err.reason] += 1
        self.last = str(err)

    def partial(self, what: str) -> None:
        self.counts["partial"] += 1
        self.last = what

    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, int]:
        return dict(self.counts)


# ---------------------------------------------------------------- validation


def _num(v: Any, what: str) -> float:
    # bool is an int subclass; a True where a coordinate belongs is malformed.
    if type(v) is float:
        if not math.isfinite(v):
            raise WireError("nonfinite", f"{what} is {v!r}")
        return v
    if type(v) is int:
        return float(v)
    raise WireError("shape", f"{what} is {type(v).__name__}, not a number")


def _int(v: Any, what: str) -> int:
    if type(v) is not int:
        raise WireError("shape", f"{what} is {type(v).__name__}, not an integer")
    return v


def _bool(v: Any, what: str) -> bool:
    if type(v) is not bool:
        raise WireError("shape", f"{what} is {type(v).__name__}, not a boolean")
    return v


def _tick(v: Any, what: str = "t") -> int:
    t = _int(v, what)
    if not 0 <= t < 2**62:
        raise WireError("time", f"{what}={t} is not a tick number")
    return t


def _stamp(v: Any, t: int, what: str) -> int:
    s = _int(v, what)
    if s != NONE_STAMP and not 0 <= s <= t:
        raise WireError("time", f"{what}={s} is neither empty nor a tick in [0, t={t}]")
    return s


def _inside(x: float, y: float, arena: float, what: str) -> tuple[float, float]:
    if not (0.0 <= x <= arena and 0.0 <= y <= arena):
        raise WireError("arena", f"{what}=({x!r}, {y!r}) is outside the arena [0, {arena}]^2")
    return x, y


def _point(a: Any, b: Any, arena: float, what: str) -> tuple[float, float]:
    return _inside(_num(a, what), _num(b, what), arena, what)


def _ids(v: Any, n_agents: int, what: str) -> tuple[int, ...]:
    if type(v) is not list:
        raise WireError("shape", f"{what} is not a list")
    if not all(type(i) is int for i in v):  # every Obs holds one: checks stay C-level where they can
        raise WireError("shape", f"{what} holds something that is not an integer")
    if v and (min(v) < 0 or max(v) >= n_agents):
        raise WireError("id", f"{what} holds an id outside [0, {n_agents})")
    return tuple(v)


def _unpack(raw: bytes, kind: int, n_fields: int, name: str, optional: int = 0) -> list[Any]:
    """The message's fields: `n_fields`, or `n_fields + optional` (trailing optional fields)."""
    if len(raw) > MAX_BYTES:
        raise WireError("decode", f"{name} of {len(raw)} bytes exceeds {MAX_BYTES}")
    try:
        msg = msgpack.unpackb(raw, use_list=True, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise WireError("decode", f"{name} is not msgpack ({type(exc).__name__})") from None
    if type(msg) is not list or len(msg) < 2:
        raise WireError("decode", f"{name} is not a zswarm message array")
    if msg[0] != VERSION or type(msg[0]) is not int:
        raise WireError("version", f"{name} has schema version {msg[0]!r}, expected {VERSION}")
    if msg[1] != kind or type(msg[1]) is not int:
        raise WireError("kind", f"message kind {msg[1]!r} where a {name} (kind {kind}) belongs")
    if len(msg) != n_fields + 2 and not (optional and len(msg) == n_fields + optional + 2):
        also = f" or {n_fields + optional}" if optional else ""
        raise WireError("shape", f"{name} has {len(msg) - 2} fields, expected {n_fields}{also}")
    return msg


def _unpack_fast(raw: bytes) -> Any:
    """The fast paths' unpack: the message, or None for anything that is not
    msgpack of a sane size (the checked decoder then says what is wrong)."""
    try:
        return msgpack.unpackb(raw) if len(raw) <= MAX_BYTES else None
    except Exception:  # msgpack raises several unrelated types on garbage
        return None


def _check_id(got: int, key_id: int, n_agents: int, name: str) -> int:
    if got != key_id:
        raise WireError("id", f"{name} carries agent id {got} on the key of agent {key_id}")
    if not 0 <= got < n_agents:
        raise WireError("id", f"{name} agent id {got} is outside [0, {n_agents})")
    return got


# One Packer for the process: `packb` builds a Packer, with a 256 KiB
# buffer, at every call (half of a State's encoding time). `pack` holds the
# GIL from start to end (no Python hooks are set), so threads cannot interleave.
# Its buffer starts small and grows to the largest message packed: a 256 KiB
# one, made while imports free their compiler's garbage, can land on heap
# pages that start-up dirtied and keep them resident (an agent's messages
# are a few hundred bytes).
_packer = msgpack.Packer(use_bin_type=True, autoreset=True, buf_size=4096)


def _pack(fields: list[Any]) -> bytes:
    out: bytes = _packer.pack(fields)
    return out


def _counters(v: Any) -> dict[str, int]:
    if type(v) is not dict or len(v) > 64:
        raise WireError("shape", "counters are not a small map")
    out = {}
    for name, n in v.items():
        if type(name) is not str or len(name) > 32:
            raise WireError("shape", "a counter name is not a short string")
        out[name] = _int(n, f"counter {name}")
    return out
