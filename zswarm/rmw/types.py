"""ROS 2 message and service types from rosbags: CDR bytes and REP-2016 type hashes.

This module owns every ROS 2 type zswarm sends or reads: ROS 2 Jazzy's
definitions as the rosbags package ships them, with their CDR encoding and
RIHS01 hashes, and what rosbags lacks (service types, and ``char`` hashed
as rosidl's ``uint8``). tests/unit/test_rmw_types.py holds each hash to its
published value. rosbags is loaded when the first type is asked for, so a
process that needs none (an agent without a ROS 2 body) never imports it.
docs/ros2.md, "Types".
"""

from __future__ import annotations

import math
from functools import cache
from typing import TYPE_CHECKING, Any

from zswarm.rmw.names import RosType

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

# The services zswarm offers or calls: request and response definitions (.srv halves).
SERVICES = {
    "std_srvs/srv/Trigger": ("", "bool success\nstring message\n"),
}


class MessageError(ValueError):
    """Bytes that are not the CDR of the named type; the message says why."""


def _rename(value: Any) -> Any:
    """rosbags names a parsed type ``pkg/srv/msg/Name``; rosidl's is ``pkg/srv/Name``."""
    if isinstance(value, str):
        return value.replace("/srv/msg/", "/srv/")
    if isinstance(value, tuple):
        return tuple(_rename(v) for v in value)
    if isinstance(value, list):
        return [_rename(v) for v in value]
    return value


def _as_rosidl(desc: Any) -> Any:
    """A field description with every ``char`` base type as the ``uint8`` rosidl makes of it."""
    if isinstance(desc, tuple):
        if len(desc) == 2 and desc[0] == "char" and isinstance(desc[1], int):
            return ("uint8", desc[1])
        return tuple(_as_rosidl(d) for d in desc)
    return desc


def _register(ts: Typestore, text: str, name: str) -> None:
    from rosbags.typesys import get_types_from_msg

    ts.register({_rename(k): _rename(v) for k, v in get_types_from_msg(text, name).items()})


def _register_service(ts: Typestore, name: str, request: str, response: str) -> None:
    _register(ts, request, f"{name}_Request")
    _register(ts, response, f"{name}_Response")
    event = (
        f"service_msgs/msg/ServiceEventInfo info\n{name}_Request[<=1] request\n"
        f"{name}_Response[<=1] response\n"
    )
    _register(ts, event, f"{name}_Event")
    whole = f"{name}_Request request_message\n{name}_Response response_message\n{name}_Event event_message\n"
    _register(ts, whole, name)


@cache
def store() -> Typestore:
    """The process's type store: ROS 2 Jazzy's messages and the services above."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    for name, (consts, fields) in list(ts.fielddefs.items()):
        fixed = [(f, _as_rosidl(d)) for f, d in fields]
        if fixed != fields:
            ts.fielddefs[name] = (consts, fixed)  # this store's copy; char and uint8 encode alike
    for name, (request, response) in SERVICES.items():
        _register_service(ts, name, request, response)
    return ts


def register_service(name: str, request: str, response: str) -> None:
    """Add a service type ``pkg/srv/Name`` to the store from its request and response definitions."""
    if name not in store().fielddefs:
        _register_service(store(), name, request, response)


@cache
def ros_type(name: str) -> RosType:
    """``pkg/msg/Name`` (or ``pkg/srv/Name``) with its RIHS01 hash; KeyError naming it if unknown."""
    ts = store()
    if name not in ts.fielddefs:
        raise KeyError(f"no ROS 2 type {name!r} in zswarm's type store (ROS 2 Jazzy's messages)")
    return RosType(name, ts.hash_rihs01(name))


def encode(name: str, msg: Any) -> bytes:
    """The CDR bytes of message `msg` of type `name`, with its encapsulation header."""
    return bytes(store().serialize_cdr(msg, name))


def decode(name: str, raw: bytes) -> Any:
    """The message of type `name` in `raw`; MessageError if the bytes are not one."""
    try:
        return store().deserialize_cdr(raw, name)
    except Exception as exc:  # rosbags raises whatever its reader hit (struct, index, unicode, ...)
        raise MessageError(f"not a {name}: {type(exc).__name__}: {exc}") from None


_FLOATS = {"float32", "float64"}


def _zero(desc: Any) -> Any:
    import numpy as np

    kind, rest = desc
    if kind == 1:  # BASE
        base = rest[0]
        return "" if base == "string" else False if base == "bool" else 0.0 if base in _FLOATS else 0
    if kind == 2:  # NAME
        return new(rest)
    inner, count = rest
    if inner[0] == 1 and inner[1][0] != "string":
        dtype = {"bool": np.bool_, "char": np.uint8, "byte": np.uint8, "octet": np.uint8}.get(
            inner[1][0], inner[1][0]
        )
        return np.zeros(count if kind == 3 else 0, dtype=dtype)
    return [_zero(inner) for _ in range(count)] if kind == 3 else []


def new(name: str, **fields: Any) -> Any:
    """A message of type `name`: the fields given, every other one zero (empty, False, "")."""
    ts = store()
    defs = ts.fielddefs[name][1]
    unknown = set(fields) - {f for f, _ in defs}
    if unknown:
        raise TypeError(f"{name} has no field(s) {', '.join(sorted(unknown))}")
    values = {f: fields[f] if f in fields else _zero(d) for f, d in defs}
    return ts.types[name](**values)


# --------------------------------------------------------------- helpers


def stamp(ns: int) -> Any:
    """builtin_interfaces/msg/Time of `ns` nanoseconds (since the epoch, or of sim time)."""
    if not 0 <= ns < 2**31 * 1_000_000_000:
        raise ValueError(f"stamp {ns} ns is outside builtin_interfaces/msg/Time's int32 seconds")
    sec, nanosec = divmod(ns, 1_000_000_000)
    return new("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)


def stamp_ns(time_msg: Any) -> int:
    return int(time_msg.sec) * 1_000_000_000 + int(time_msg.nanosec)


def header(ns: int, frame_id: str) -> Any:
    if "\x00" in frame_id:
        raise ValueError(f"a frame id cannot hold a NUL character: {frame_id!r}")
    return new("std_msgs/msg/Header", stamp=stamp(ns), frame_id=frame_id)


def yaw_quaternion(yaw: float) -> Any:
    """geometry_msgs/msg/Quaternion of a rotation by `yaw` about z."""
    return new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def yaw_of(q: Any) -> float:
    """The rotation about z of a quaternion (the heading of a body in the plane)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose(x: float, y: float, yaw: float) -> Any:
    """geometry_msgs/msg/Pose at (x, y, 0) facing `yaw`."""
    return new("geometry_msgs/msg/Pose", position=new("geometry_msgs/msg/Point", x=x, y=y, z=0.0),
               orientation=yaw_quaternion(yaw))  # fmt: skip
