"""rmw_zenoh's names: topic and service keys, liveliness tokens, QoS strings, GIDs, attachments.

This module owns how a ROS 2 entity appears on Zenoh under rmw_zenoh
(ros2/rmw_zenoh's design document at commit 2feea92b2e42, and the code it
names: liveliness_utils.cpp, qos.cpp, attachment_helpers.cpp,
rmw_service_data.cpp). It knows nothing of zswarm's swarm, of message
contents (`types`) or of Zenoh sessions (`node`). The formats are
docs/ros2.md, "Keys, tokens and attachments" and "QoS".
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

ADMIN_SPACE = "@ros2_lv"
ENCLAVE = "/"  # no SROS enclave


@dataclass(frozen=True)
class RosType:
    """A message or service type: ``pkg/msg/Name`` (or ``pkg/srv/Name``) and its REP-2016 hash (RIHS01)."""

    name: str
    type_hash: str

    @property
    def dds_name(self) -> str:
        """As DDS names it: ``pkg::msg::dds_::Name_``."""
        pkg, kind, name = self.name.split("/")
        return f"{pkg}::{kind}::dds_::{name}_"


# A ROS name token: letters, digits and '_', not starting with a digit.
_TOKEN_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_LATER_TOKEN_RE = re.compile(r"[A-Za-z0-9_]+")  # a name's later tokens may start with a digit
MAX_DOMAIN_ID = 232  # ROS_DOMAIN_ID's range


def mangle(name: str) -> str:
    return name.replace("/", "%")


def demangle(name: str) -> str:
    return name.replace("%", "/")


def check_namespace(ns: str) -> str:
    """A ROS namespace: ``/`` or ``/tok/tok...`` of ROS name tokens."""
    if ns != "/" and not (ns.startswith("/") and all(_TOKEN_RE.fullmatch(t) for t in ns[1:].split("/"))):
        raise ValueError(
            f"namespace {ns!r} is not a ROS namespace: '/' or '/name[/name...]' of letters, digits, '_'"
        )
    return ns


def check_node_name(name: str) -> str:
    if not _TOKEN_RE.fullmatch(name):
        raise ValueError(f"node name {name!r} is not a ROS name: letters, digits and '_', not first a digit")
    return name


def check_topic(name: str, what: str = "topic") -> str:
    """A fully qualified topic or service name: ``/tok[/tok...]``, the first not starting with a digit."""
    tokens = name[1:].split("/") if name.startswith("/") else []
    if not (tokens and _TOKEN_RE.fullmatch(tokens[0]) and all(_LATER_TOKEN_RE.fullmatch(t) for t in tokens)):
        raise ValueError(
            f"{what} {name!r} is not a fully qualified ROS name: '/name[/name...]' of letters, digits, '_'"
        )
    if "__" in name:
        raise ValueError(f"{what} {name!r} is not a ROS name: '__' is reserved")
    return name


def check_domain(domain: int) -> int:
    if not 0 <= domain <= MAX_DOMAIN_ID:
        raise ValueError(f"domain id {domain} is outside ROS_DOMAIN_ID's range [0, {MAX_DOMAIN_ID}]")
    return domain


def join_name(ns: str, relative: str) -> str:
    """The fully qualified name of `relative` (``a/b``) in namespace `ns`."""
    return f"/{relative}" if ns == "/" else f"{ns}/{relative}"


RELIABLE, BEST_EFFORT = 1, 2  # rmw's reliability values
TRANSIENT_LOCAL, VOLATILE = 1, 2  # durability
KEEP_LAST, KEEP_ALL = 1, 2  # history


@dataclass(frozen=True)
class QoS:
    """An entity's QoS, as far as the token encodes it (durations: infinite), in rmw's enum values."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 10


# rmw_zenoh's default profile (qos.cpp): a token leaves out whatever equals it.
DEFAULT_QOS = QoS(reliability=RELIABLE, durability=VOLATILE, history=KEEP_LAST, depth=42)


def qos_keyexpr(qos: QoS) -> str:
    """rmw_zenoh's compact QoS string (`qos_to_keyexpr`): each field that
    differs from the default, ``reliability:durability:history,depth:deadline:lifespan:liveliness``;
    the durations are infinite (the default) and so always empty."""

    def differs(value: int, default: int) -> str:
        return "" if value == default else str(value)

    d = DEFAULT_QOS
    return (
        f"{differs(qos.reliability, d.reliability)}:{differs(qos.durability, d.durability)}:"
        f"{differs(qos.history, d.history)},{differs(qos.depth, d.depth)}:,:,:,,"
    )


def topic_key(domain: int, topic: str, ros_type: RosType) -> str:
    """The data key of a topic or service (its fully qualified name)."""
    return f"{domain}/{topic.strip('/')}/{ros_type.dds_name}/{ros_type.type_hash}"


def node_token(domain: int, session_id: str, node_id: int, namespace: str, name: str) -> str:
    return (
        f"{ADMIN_SPACE}/{domain}/{session_id}/{node_id}/{node_id}/NN/{mangle(ENCLAVE)}/"
        f"{mangle(namespace)}/{name}"
    )


PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT = "MP", "MS", "SS", "SC"
ENTITY_KINDS = (PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT)


def entity_token(domain: int, session_id: str, node_id: int, entity_id: int, namespace: str, name: str,
                 topic: str, ros_type: RosType, qos: QoS, kind: str = PUBLISHER) -> str:  # fmt: skip
    """The token of a node's publisher (or other entity) on a topic (its fully qualified name)."""
    if kind not in ENTITY_KINDS:
        raise ValueError(f"entity kind {kind!r} is none of {', '.join(ENTITY_KINDS)}")
    return (
        f"{ADMIN_SPACE}/{domain}/{session_id}/{node_id}/{entity_id}/{kind}/{mangle(ENCLAVE)}/"
        f"{mangle(namespace)}/{name}/{mangle(topic)}/{ros_type.dds_name}/{ros_type.type_hash}/"
        f"{qos_keyexpr(qos)}"
    )


def gid(token: str) -> bytes:
    """An entity's GID: XXH3-128 of its token key, low 64 bits first, little-endian."""
    import xxhash  # the ros2 extra's

    return int(xxhash.xxh3_128_intdigest(token.encode())).to_bytes(16, "little")


_ATTACHMENT = struct.Struct("<qqB16s")


def attachment(sequence: int, stamp_ns: int, source_gid: bytes) -> bytes:
    """What rides with every publication, request and reply: sequence number, source timestamp, GID."""
    if len(source_gid) != 16:
        raise ValueError(f"a GID is 16 bytes, not {len(source_gid)}")
    return _ATTACHMENT.pack(sequence, stamp_ns, 16, source_gid)


def parse_attachment(raw: bytes) -> tuple[int, int, bytes]:
    """(sequence, stamp_ns, gid) of an attachment; ValueError if it is not one."""
    if len(raw) != _ATTACHMENT.size:
        raise ValueError(f"an attachment is {_ATTACHMENT.size} bytes, not {len(raw)}")
    sequence, stamp, length, source_gid = _ATTACHMENT.unpack(raw)
    if length != 16:
        raise ValueError(f"attachment GID length {length}, not 16")
    return sequence, stamp, source_gid
