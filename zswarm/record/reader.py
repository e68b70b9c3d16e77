"""Reading a recording: its parameters, its wire payloads, its frames.

This module owns what is read back from an MCAP file `zswarm record`
wrote (with the `mcap` library): the metadata record ``zswarm`` (swarm id,
parameters, wire version) and the raw wire channels, in the order they
were received. Frames are rebuilt from those payloads by the same
`FrameBuilder` the live tools use, so a replay is the recorded run
(docs/monitoring.md, "Recording and replay").
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Schema

from zswarm import wire
from zswarm.dash.frames import Frame
from zswarm.params import ParamError, Params
from zswarm.record.builder import FrameBuilder
from zswarm.record.scene import METADATA, PRESENCE, UNPARSED, WIRE_PREFIX
from zswarm.wire import schema as wire_schema


class RecordingError(ParamError):
    """A file that is not a zswarm recording; the message says what is wrong."""


@dataclass(frozen=True)
class Timed:
    """A frame and when it was received (Unix time, ns)."""

    ns: int
    frame: Frame


class Recording:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(f"recording {self.path} does not exist")
        meta: dict[str, str] | None = None
        try:
            with self.path.open("rb") as f:
                for record in make_reader(f).iter_metadata():
                    if record.name == METADATA:
                        meta = dict(record.metadata)
        except (McapError, ValueError, EOFError, struct.error) as exc:
            raise RecordingError(f"{self.path} is not a readable MCAP file: {exc}") from None
        if meta is None:
            raise RecordingError(f"{self.path} has no {METADATA!r} metadata: not made by zswarm record")
        if meta.get("wire_version") != str(wire.VERSION):
            raise RecordingError(
                f"{self.path} holds wire version {meta.get('wire_version')}, this zswarm reads {wire.VERSION}"
            )
        self.swarm = meta["swarm"]
        self.params = Params.from_dict(json.loads(meta["params"]), source=f"{self.path} metadata")

    def payloads(self) -> Iterator[tuple[str, bytes, int]]:
        """(key, payload, receipt ns) of every recorded wire message, in receipt
        order, byte for byte as it came: a /wire/ channel's object view packed
        again (`zswarm.wire.schema`), an /unparsed payload as it was kept."""
        for key, raw, _, ns in self.samples(presence=False):
            assert raw is not None
            yield key, raw, ns

    def samples(self, presence: bool = True) -> Iterator[tuple[str, bytes | None, bool, int]]:
        """(key, payload, present, receipt ns) of every wire message and, with
        `presence`, every liveliness change (payload None), in receipt order."""
        with self.path.open("rb") as f:
            reader = make_reader(f)
            try:
                for schema, channel, message in reader.iter_messages():
                    if presence and channel.topic == PRESENCE:
                        token = json.loads(message.data)
                        yield token["key"], None, bool(token["present"]), message.log_time
                    elif channel.topic.startswith(WIRE_PREFIX):
                        key = channel.topic[len(WIRE_PREFIX) :]
                        raw = self._wire_payload(schema, channel.message_encoding, message.data)
                        yield key, raw, True, message.log_time
                    elif channel.topic == UNPARSED:
                        kept = json.loads(message.data)
                        yield kept["key"], base64.b64decode(kept["payload"]), True, message.log_time
            except (McapError, EOFError, struct.error) as exc:  # truncated: what came before stands
                raise RecordingError(f"{self.path} is damaged after what was read: {exc}") from None

    def _wire_payload(self, schema: Schema | None, encoding: str, data: bytes) -> bytes:
        if encoding == "msgpack":  # a recording of a zswarm that kept the bytes themselves
            return data
        name = schema.name.removeprefix("zswarm.wire.") if schema is not None else ""
        try:
            return wire_schema.from_object(name, json.loads(data))
        except (ValueError, wire.WireError) as exc:
            raise RecordingError(
                f"{self.path}: a {name or 'wire'} message that is not its schema's: {exc}"
            ) from None

    def frames(self) -> Iterator[Timed]:
        """Every tick's frame, built as the live tools build them."""
        builder = FrameBuilder(self.params, self.swarm)
        for key, raw, ns in self.payloads():
            frame = builder.feed(key, raw, ns / 1e9)
            if frame is not None:
                yield Timed(ns, frame)
