"""What a process reports of itself: its refused-message counters (`Stats`,
about once a second) and its versions, host and clock (`Info`, when
`zswarm doctor` asks)."""

from __future__ import annotations

from dataclasses import dataclass, field

import msgpack

from zswarm.wire.codec import INFO, STATS, VERSION, WireError, _counters, _int, _pack, _unpack


@dataclass(frozen=True, slots=True)
class Stats:
    """An agent's refused-message counters, published about once a second."""

    source: str  # "agent/<id>": must match the key
    t: int  # the newest tick it has seen
    dropped: dict[str, int]

    def encode(self) -> bytes:
        return _pack([VERSION, STATS, self.source, self.t, self.dropped])


def decode_stats(raw: bytes, key_source: str) -> Stats:
    m = _unpack(raw, STATS, 3, "Stats")
    if m[2] != key_source:
        raise WireError("id", f"Stats from {m[2]!r} on the key of {key_source!r}")
    t = _int(m[3], "t")
    return Stats(key_source, t, _counters(m[4]))


INFO_FIELDS = ("source", "zswarm", "wire", "zenoh", "python", "host", "pid", "wall", "params", "values")
# An Info of wire 2 ended at `wall`: it is still decoded, so that `zswarm
# doctor` and the parameter check can say which processes speak an older wire.
_INFO_V2 = 8
_INFO_BYTES = 8192
_Scalar = str | int | float | bool | None


@dataclass(frozen=True, slots=True)
class Info:
    """A process's versions, host and clock, and its parameters: its reply
    on its info key. `params` is the digest of its parameters
    (`Params.digest`, "" for a process without any, the router) and
    `values` the parameters themselves, so that a process that disagrees
    can say which ones differ."""

    source: str
    zswarm: str
    wire: int
    zenoh: str
    python: str
    host: str
    pid: int
    wall: float
    params: str = ""
    values: dict[str, _Scalar] = field(default_factory=dict)

    def encode(self) -> bytes:
        return _pack([VERSION, INFO, *(getattr(self, f) for f in INFO_FIELDS)])


def decode_info(raw: bytes) -> Info:
    """An Info reply, or WireError naming what is wrong. Any wire version is
    accepted, an older one's shorter Info too: telling versions apart is
    what the reply is for."""
    if len(raw) > _INFO_BYTES:
        raise WireError("decode", f"an Info reply is over {_INFO_BYTES // 1024} KiB")
    try:
        m = msgpack.unpackb(raw)
    except Exception:  # msgpack raises several unrelated types on garbage
        raise WireError("decode", "an Info reply is not msgpack") from None
    if type(m) is not list or len(m) not in (2 + _INFO_V2, 2 + len(INFO_FIELDS)) or m[1] != INFO:
        raise WireError("shape", "not an Info reply")
    source, zswarm, wire_version, zenoh, python, host, pid, wall = m[2 : 2 + _INFO_V2]
    strings = (source, zswarm, zenoh, python, host)
    if not all(type(s) is str and len(s) <= 200 for s in strings) or type(wire_version) is not int:
        raise WireError("shape", "an Info field is of the wrong type")
    if type(pid) is not int or type(wall) is not float:
        raise WireError("shape", "an Info pid or wall is of the wrong type")
    digest, values = ("", {}) if len(m) == 2 + _INFO_V2 else m[2 + _INFO_V2 :]
    if type(digest) is not str or len(digest) > 64 or type(values) is not dict or len(values) > 128:
        raise WireError("shape", "an Info params digest or values are of the wrong type")
    for name, value in values.items():
        if type(name) is not str or len(name) > 64 or type(value) not in (str, int, float, bool, type(None)):
            raise WireError("shape", "an Info parameter is not a name and a scalar")
        if type(value) is str and len(value) > 200:
            raise WireError("shape", f"an Info parameter {name} is over 200 characters")
    return Info(source, zswarm, wire_version, zenoh, python, host, pid, wall, digest, values)
