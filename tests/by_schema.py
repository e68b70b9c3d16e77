"""Decode an MCAP message by its channel's declared schema alone, as Foxglove does:
protobuf by the FileDescriptorSet the schema carries, JSON by its JSON Schema
(validated); anything else fails. It uses nothing of zswarm."""

from __future__ import annotations

import json
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.json_format import MessageToDict
from jsonschema import Draft202012Validator

_classes: dict[bytes, Any] = {}
_validators: dict[bytes, Draft202012Validator] = {}


def decode(schema: Any, message_encoding: str, data: bytes) -> Any:
    """The message as plain data (protobuf as its JSON mapping), or AssertionError saying why not."""
    assert schema is not None, "a channel without a schema"
    if schema.encoding == "protobuf" and message_encoding == "protobuf":
        cls = _classes.get(schema.data)
        if cls is None:
            files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
            pool = descriptor_pool.DescriptorPool()
            for f in files.file:
                pool.Add(f)
            cls = _classes[schema.data] = message_factory.GetMessageClass(
                pool.FindMessageTypeByName(schema.name)
            )
        return MessageToDict(cls.FromString(data), preserving_proto_field_name=True)
    if schema.encoding == "jsonschema" and message_encoding == "json":
        validator = _validators.get(schema.data)
        if validator is None:
            declared = json.loads(schema.data)
            Draft202012Validator.check_schema(declared)
            validator = _validators[schema.data] = Draft202012Validator(declared)
        value = json.loads(data)
        validator.validate(value)
        return value
    raise AssertionError(
        f"schema encoding {schema.encoding!r} with messages in {message_encoding!r}: not decodable"
    )
