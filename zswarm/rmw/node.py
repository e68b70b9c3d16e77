"""A ROS 2 node as rmw_zenoh shows one on a Zenoh session: its tokens, publishers, subscriptions, services.

This module owns the Zenoh side of being a ROS 2 node (`names` spells the
keys and tokens, `types` the payloads): the node's token; each publisher's
Zenoh publisher, then its token, and each publication's attachment; each
subscription's subscriber and token; each service server's queryable and
token, whose reply carries the request's sequence number and client GID
back. Callbacks run on Zenoh's thread: keep them short, and never wait in
one for another sample of the same session. docs/ros2.md, "Keys, tokens and
attachments" and "QoS".
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from zswarm.rmw import names, types
from zswarm.rmw.names import QoS

DEFAULT = QoS()  # reliable, volatile, keep last 10: rclcpp's default profile

# (payload, attachment or None) of each sample, on Zenoh's thread.
SampleHandler = Callable[[bytes, bytes | None], None]
# A request's payload and the function that replies to it (once, from any thread, now or later).
Reply = Callable[[bytes], None]
ServiceHandler = Callable[[bytes, Reply], None]


@dataclass
class RosPublisher:
    topic: str  # fully qualified name
    ros_type: names.RosType
    key: str
    token: str
    gid: bytes
    pub: Any
    sequence: int = 0
    held: list[Any] = field(default_factory=list)  # the token: undeclared when collected

    def put(self, payload: bytes, now_ns: int | None = None) -> None:
        """Publish CDR bytes (the caller's thread; a KEEP_ALL publisher may wait for the network)."""
        self.sequence += 1
        stamp = time.time_ns() if now_ns is None else now_ns
        self.pub.put(payload, attachment=names.attachment(self.sequence, stamp, self.gid))

    def publish(self, msg: Any) -> None:
        self.put(types.encode(self.ros_type.name, msg))


@dataclass
class RosEntity:
    """A subscription or a service server: its key, its token, what to undeclare."""

    name: str
    ros_type: names.RosType
    key: str
    token: str
    held: list[Any] = field(default_factory=list)


class RosNode:
    """One node (`name` in `namespace`, node id 0) in ROS domain `domain` on a Zenoh session."""

    def __init__(self, session: zenoh.Session, domain: int, namespace: str, name: str) -> None:
        self.session = session
        self.domain = names.check_domain(domain)
        self.namespace = names.check_namespace(namespace)
        self.name = names.check_node_name(name)
        self.session_id = str(session.zid())
        self.node_id = 0
        self.token = names.node_token(domain, self.session_id, self.node_id, namespace, name)
        self._held: list[Any] = [session.liveliness().declare_token(self.token)]
        self.publishers: list[RosPublisher] = []
        self.entities: list[RosEntity] = []
        self._next_id = 1

    def _entity_id(self) -> int:
        out, self._next_id = self._next_id, self._next_id + 1
        return out

    def _token(self, entity_id: int, topic: str, ros_type: names.RosType, qos: QoS, kind: str) -> str:
        return names.entity_token(self.domain, self.session_id, self.node_id, entity_id, self.namespace,
                                  self.name, topic, ros_type, qos, kind)  # fmt: skip

    def publisher(self, topic: str, type_name: str, qos: QoS = DEFAULT) -> RosPublisher:
        """A publisher on the fully qualified `topic`; its entity id counts from 1."""
        if qos.durability != names.VOLATILE:
            raise ValueError(f"publisher {topic}: only volatile durability is supported")
        ros_type = types.ros_type(type_name)
        entity_id = self._entity_id()
        key = names.topic_key(self.domain, names.check_topic(topic), ros_type)
        block = qos.history == names.KEEP_ALL and qos.reliability == names.RELIABLE
        pub = self.session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.RELIABLE
            if qos.reliability == names.RELIABLE
            else zenoh.Reliability.BEST_EFFORT,
        )
        token = self._token(entity_id, topic, ros_type, qos, names.PUBLISHER)
        out = RosPublisher(topic, ros_type, key, token, names.gid(token), pub)
        out.held.append(self.session.liveliness().declare_token(token))
        self.publishers.append(out)
        return out

    def subscription(
        self, topic: str, type_name: str, handler: SampleHandler, qos: QoS = DEFAULT
    ) -> RosEntity:
        """A subscription on the fully qualified `topic`: `handler(payload, attachment)` on Zenoh's thread."""
        ros_type = types.ros_type(type_name)
        entity_id = self._entity_id()
        key = names.topic_key(self.domain, names.check_topic(topic), ros_type)

        def on_sample(sample: zenoh.Sample) -> None:
            att = sample.attachment
            handler(sample.payload.to_bytes(), att.to_bytes() if att is not None else None)

        sub = self.session.declare_subscriber(key, on_sample)
        token = self._token(entity_id, topic, ros_type, qos, names.SUBSCRIPTION)
        out = RosEntity(topic, ros_type, key, token, [sub])
        out.held.append(self.session.liveliness().declare_token(token))
        self.entities.append(out)
        return out

    def service(self, service: str, type_name: str, handler: ServiceHandler, qos: QoS = DEFAULT) -> RosEntity:
        """A service server on the fully qualified name `service` (`pkg/srv/Name` type):
        `handler(request CDR, reply)` on Zenoh's thread, and `reply(response CDR)` answers,
        there or later from another thread (the query stays open until then)."""
        ros_type = types.ros_type(type_name)
        entity_id = self._entity_id()
        key = names.topic_key(self.domain, names.check_topic(service, "service"), ros_type)

        def on_query(query: zenoh.Query) -> None:
            att = query.attachment
            payload = query.payload
            if att is None or payload is None:
                return  # not a ROS 2 request: rmw_zenoh's servers ignore it too
            try:
                sequence, _, client_gid = names.parse_attachment(att.to_bytes())
            except ValueError:
                return

            def reply(response: bytes) -> None:
                stamp = time.time_ns()
                query.reply(key, response, attachment=names.attachment(sequence, stamp, client_gid))
                query.drop()  # the final answer: the client's get ends here

            handler(payload.to_bytes(), reply)

        queryable = self.session.declare_queryable(key, on_query, complete=True)
        token = self._token(entity_id, service, ros_type, qos, names.SERVICE)
        out = RosEntity(service, ros_type, key, token, [queryable])
        out.held.append(self.session.liveliness().declare_token(token))
        self.entities.append(out)
        return out

    def close(self) -> None:
        """Undeclare every entity's token and Zenoh entity, then the node's token."""
        for e in reversed(self.entities):
            for declared in reversed(e.held):
                declared.undeclare()
        for p in reversed(self.publishers):
            for declared in (*p.held, p.pub):
                declared.undeclare()
        for declared in self._held:
            declared.undeclare()
        self.entities.clear()
        self.publishers.clear()
        self._held.clear()
