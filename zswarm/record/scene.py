"""Foxglove's view of a swarm: the channels a recording and a live server write.

This module owns what Foxglove shows of a run, the same in an MCAP file
(`zswarm record`) and over its WebSocket protocol (`zswarm foxglove`):
``/scene``, ``/tf``, ``/metrics``, ``/events``, ``/presence``, ``/wire/<key>``
and ``/unparsed``, each self-describing in an encoding of the MCAP registry
(the table of docs/monitoring.md, "Recording and replay"). Channels live in
one `foxglove.Context`; the caller attaches the sink (an MCAP writer or a
WebSocket server).
"""

from __future__ import annotations

import base64
import functools
import json
from collections.abc import Iterable
from typing import Any

import foxglove
from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from zswarm import wire
from zswarm.dash.frames import Frame
from zswarm.inspect.decode import message_name
from zswarm.wire import schema as wire_schema

FRAME_ID = "arena"  # the scene's coordinate frame: the arena's, origin at its corner
SCENE, TF, METRICS, EVENTS, PRESENCE, UNPARSED = (
    "/scene",
    "/tf",
    "/metrics",
    "/events",
    "/presence",
    "/unparsed",
)
WIRE_PREFIX = "/wire/"  # + the Zenoh key
WIRE_ENCODING = "json"  # the message encoding of the /wire/ channels (schema encoding jsonschema)
METADATA = "zswarm"  # the file's metadata record: swarm id, parameters, wire version

# Searching agents blue, tracking ones orange, targets red (a colour-blind-safe pair for the agents).
SEARCHING = Color(r=0.12, g=0.47, b=0.71, a=1.0)
TRACKING = Color(r=1.0, g=0.5, b=0.05, a=1.0)
TARGET = Color(r=0.84, g=0.15, b=0.16, a=1.0)
TARGET_DISC = Color(r=0.84, g=0.15, b=0.16, a=0.2)
BORDER = Color(r=0.5, g=0.5, b=0.5, a=1.0)

METRICS_SCHEMA: dict[str, Any] = {
    "title": "zswarm.Metrics",
    "type": "object",
    "properties": {
        "t": {"type": "integer", "description": "tick"},
        "xi": {"type": "number", "description": "running Xi: fraction of target-ticks covered"},
        "theta": {"type": "number", "description": "running Theta: fraction of agent-ticks tracking"},
        "alive": {"type": "integer", "description": "agents alive at the tick"},
        "tracking": {"type": "integer", "description": "agents tracking at the tick"},
        "duration_ms": {"type": "number", "description": "how long the tick took"},
        "late": {"type": "integer", "description": "late ticks so far"},
        "refused": {"type": "integer", "description": "refused messages so far, all processes"},
    },
}
PRESENCE_SCHEMA: dict[str, Any] = {
    "title": "zswarm.Presence",
    "type": "object",
    "properties": {"key": {"type": "string"}, "present": {"type": "boolean"}},
}
UNPARSED_SCHEMA: dict[str, Any] = {
    "title": "zswarm.Unparsed",
    "type": "object",
    "properties": {
        "key": {"type": "string", "description": "the Zenoh key it came on"},
        "reason": {"type": "string", "description": "why it is not its key's message (a refusal counter)"},
        "why": {"type": "string", "description": "what is wrong, in words"},
        "payload": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "the payload, byte for byte",
        },
    },
}
IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def stamp(ns: int) -> Timestamp:
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _at(x: float, y: float, z: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z))


def agent_entity(i: int) -> str:
    return f"agent/{i}"


def target_entity(j: int) -> str:
    return f"target/{j}"


def _label(a: float, b: float, z: float, color: Color, text: str) -> TextPrimitive:
    return TextPrimitive(pose=_at(a, b, z), billboard=True, font_size=12.0, scale_invariant=True, color=color,
                         text=text)  # fmt: skip


def scene_update(frame: Frame, ns: int, gone: Iterable[str] = ()) -> SceneUpdate:
    """The scene of one frame: the border, an entity per agent and per
    target (each replaced at every tick), and the deletion of the entities
    in `gone` (agents shown before that are no longer alive)."""
    ts = stamp(ns)
    size = frame.arena / 100.0 + 0.1  # agents visible at any arena size, yet small beside rho
    ball = Vector3(x=size, y=size, z=size)
    L = frame.arena
    border = LinePrimitive(
        type=LinePrimitiveLineType.LineLoop, pose=_at(0.0, 0.0), thickness=2.0, scale_invariant=True,
        points=[Point3(x=0, y=0, z=0), Point3(x=L, y=0, z=0), Point3(x=L, y=L, z=0), Point3(x=0, y=L, z=0)],
        color=BORDER,
    )  # fmt: skip
    entities = [SceneEntity(timestamp=ts, frame_id=FRAME_ID, id="arena", lines=[border])]
    for i, (a, b), s in zip(frame.ids, frame.x, frame.tracking, strict=True):
        entities.append(SceneEntity(
            timestamp=ts, frame_id=FRAME_ID, id=agent_entity(i),
            metadata=[KeyValuePair(key="label", value=f"agent {i}"),
                      KeyValuePair(key="tracking", value="yes" if s else "no")],
            spheres=[SpherePrimitive(pose=_at(a, b, size / 2), size=ball,
                                     color=TRACKING if s else SEARCHING)],
            texts=[_label(a, b, 1.5 * size, BORDER, str(i))],
        ))  # fmt: skip
    disc = Vector3(x=2 * frame.rho, y=2 * frame.rho, z=0.01)
    cube = Vector3(x=1.5 * size, y=1.5 * size, z=1.5 * size)
    for j, (a, b) in enumerate(frame.targets):
        entities.append(SceneEntity(
            timestamp=ts, frame_id=FRAME_ID, id=target_entity(j),
            metadata=[KeyValuePair(key="label", value=f"target {j}"),
                      KeyValuePair(key="rho", value=repr(frame.rho))],
            cylinders=[CylinderPrimitive(pose=_at(a, b), size=disc, bottom_scale=1.0, top_scale=1.0,
                                         color=TARGET_DISC)],
            cubes=[CubePrimitive(pose=_at(a, b, size), size=cube, color=TARGET)],
            texts=[_label(a, b, 2.5 * size, TARGET, f"target {j}")],
        ))  # fmt: skip
    deletions = [
        SceneEntityDeletion(timestamp=ts, type=SceneEntityDeletionType.MatchingId, id=e) for e in gone
    ]
    return SceneUpdate(deletions=deletions, entities=entities)


def transforms(frame: Frame, ns: int) -> FrameTransforms:
    """A frame per agent and per target, placed in the arena's frame at its position."""
    ts = stamp(ns)

    def at(child: str, a: float, b: float) -> FrameTransform:
        return FrameTransform(timestamp=ts, parent_frame_id=FRAME_ID, child_frame_id=child,
                              translation=Vector3(x=a, y=b, z=0.0), rotation=IDENTITY)  # fmt: skip

    return FrameTransforms(transforms=[
        *(at(agent_entity(i), a, b) for i, (a, b) in zip(frame.ids, frame.x, strict=True)),
        *(at(target_entity(j), a, b) for j, (a, b) in enumerate(frame.targets)),
    ])  # fmt: skip


class Scene:
    """The scene of each frame in turn: it deletes the agents that left since the previous one."""

    def __init__(self) -> None:
        self.shown: set[str] = set()

    def update(self, frame: Frame, ns: int) -> SceneUpdate:
        now = {agent_entity(i) for i in frame.ids} | {target_entity(j) for j in range(len(frame.targets))}
        gone, self.shown = sorted(self.shown - now), now
        return scene_update(frame, ns, gone)


def metrics(frame: Frame) -> dict[str, Any]:
    """The numbers of one frame, for Foxglove's plots."""
    return {
        "t": frame.t, "xi": frame.xi, "theta": frame.theta, "alive": frame.alive,
        "tracking": sum(frame.tracking), "duration_ms": frame.duration_ms, "late": frame.late,
        "refused": sum(sum(c.values()) for c in frame.dropped.values()),
    }  # fmt: skip


def event_record(event: wire.Event) -> dict[str, Any]:
    """An Event as a record of the run's log (the monitor's shape)."""
    return {"event": event.kind, "t": None if event.t < 0 else event.t, "wall": event.wall,
            "source": event.source, "subject": event.subject, "detail": dict(event.detail)}  # fmt: skip


def event_log(event: wire.Event, ns: int) -> Log:
    detail = " ".join(f"{k}={v}" for k, v in event.detail.items())
    at = f"t={event.t} " if event.t >= 0 else ""
    level = LogLevel.Warning if event.kind.startswith(("fault_", "process_", "gap")) else LogLevel.Info
    return Log(timestamp=stamp(ns), level=level, name=event.source,
               message=f"{at}{event.kind} {event.subject} {detail}".rstrip())  # fmt: skip


class Channels:
    """The channels of one run in a Foxglove context; `raw` adds the wire channels."""

    def __init__(self, context: foxglove.Context, raw: bool) -> None:
        self.context = context
        self.raw = raw
        self.scene = SceneUpdateChannel(SCENE, context=context)
        self.tf = FrameTransformsChannel(TF, context=context)
        self.metrics = foxglove.Channel(METRICS, schema=METRICS_SCHEMA, context=context)
        self.events = LogChannel(EVENTS, context=context)
        self.presence = foxglove.Channel(PRESENCE, schema=PRESENCE_SCHEMA, context=context)
        self._scene = Scene()
        self._wire: dict[str, foxglove.Channel] = {}
        self._unparsed: foxglove.Channel | None = None

    def frame(self, frame: Frame, ns: int) -> None:
        self.scene.log(self._scene.update(frame, ns), log_time=ns)
        self.tf.log(transforms(frame, ns), log_time=ns)
        self.metrics.log(metrics(frame), log_time=ns)

    def event(self, event: wire.Event, ns: int) -> None:
        self.events.log(event_log(event, ns), log_time=ns)

    def token(self, key: str, present: bool, ns: int) -> None:
        self.presence.log({"key": key, "present": present}, log_time=ns)

    def payload(self, key: str, raw: bytes, ns: int) -> None:
        """A wire payload, on the channel of its key as its object view, or
        on /unparsed as it came when it is not of its key's message."""
        if not self.raw:
            return
        name = message_name(key)
        try:
            if name == "Unknown":
                raise wire.WireError("key", f"{key!r} carries no message of the swarm's grammar")
            msg, text = wire_schema.json_text(raw, name)
        except wire.WireError as err:
            self._unparsed_channel().log(json.dumps({
                "key": key, "reason": err.reason, "why": str(err), "payload": base64.b64encode(raw).decode(),
            }).encode(), log_time=ns)  # fmt: skip
            return
        channel = self._wire.get(key)
        if channel is None:
            channel = self._wire[key] = foxglove.Channel(
                WIRE_PREFIX + key, schema=_object_schema(msg.name), message_encoding=WIRE_ENCODING,
                context=self.context,
                metadata={"key": key, "message": msg.name, "wire_version": str(wire.VERSION)},
            )  # fmt: skip
        channel.log(text.encode(), log_time=ns)

    def _unparsed_channel(self) -> foxglove.Channel:
        if self._unparsed is None:
            self._unparsed = foxglove.Channel(UNPARSED, schema=UNPARSED_SCHEMA, context=self.context)
        return self._unparsed


@functools.cache
def _object_schema(name: str) -> foxglove.Schema:
    """The JSON Schema of a wire message's object view, as a Foxglove schema (built once a message)."""
    m = wire_schema.BY_NAME[name]
    return foxglove.Schema(name=f"zswarm.wire.{name}", encoding="jsonschema",
                           data=json.dumps(wire_schema.object_schema(m)).encode())  # fmt: skip
