"""`zswarm ros2-bridge`: the swarm as ROS 2 topics on rmw_zenoh's keys, and faults from ROS 2 services.

This module owns what the bridge publishes and when (poses, tracking states,
targets, /tf, markers and, in lockstep, /clock, from the world's Tick and
the agents' States), and what its services do (kill, freeze and restart
through `up`'s control endpoint). `BridgeLogic` turns a Tick into payloads
and reads no clock; `fault_call` turns a service call into `up`'s reply;
the driver wires them to the swarm's session and a `zswarm.rmw.node.RosNode`.
docs/ros2.md, "The bridge", "What is published", "Time" and "Faults from ROS 2".
"""

from __future__ import annotations

import argparse
import copy
import math
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from zswarm import wire
from zswarm.core import agents as rules
from zswarm.launch import control
from zswarm.net import lifecycle, zconfig
from zswarm.net.agreement import check_world
from zswarm.params import ParamError, Params, add_param_arguments, params_from_args
from zswarm.rmw import names, types
from zswarm.rmw.node import RosNode

POLL = 0.005  # seconds between looks at the queues when they are empty
QUEUE = 1024  # ticks held for the bridge; the oldest go first if it falls behind
KEEP = 8  # ticks of States held for the Tick that comes after them
FAULTS = ("kill", "freeze", "restart")  # the services of each agent

TF_QOS = names.QoS(depth=100)  # tf2's broadcaster
CLOCK_QOS = names.QoS(depth=1)

# Marker colours (r, g, b, a), the dashboard's (zswarm/dash/static/dash.js).
EXPLORING = (0.118, 0.533, 0.898, 1.0)
TRACKING = (0.984, 0.549, 0.0, 1.0)
TARGET = (0.898, 0.224, 0.208, 0.35)
NEIGHBOUR = (0.565, 0.643, 0.682, 0.8)
MEMORY = (0.557, 0.141, 0.667, 1.0)
ATTRACTION = (0.263, 0.627, 0.278, 1.0)
WHITE = (1.0, 1.0, 1.0, 1.0)
SPHERE, CYLINDER, LINE_LIST, CUBE_LIST, SPHERE_LIST, TEXT = 2, 3, 5, 6, 7, 9  # visualization_msgs/Marker
ADD, DELETEALL = 0, 3


def configure(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("ros 2")
    g.add_argument("--domain", type=int, default=0, help="ROS_DOMAIN_ID of the topics (default 0)")
    g.add_argument("--namespace", default="/zswarm", help="ROS namespace of the node and topics")
    g.add_argument("--node-name", default="zswarm_bridge", help="ROS node name (default zswarm_bridge)")
    g.add_argument("--frame", default="map", help="frame_id of every header: the arena's (default map)")
    g.add_argument("--tf-prefix", default="", help="prefix of the agents' and targets' TF frames")
    g.add_argument(
        "--tick-hz", type=float, default=1.0,
        help="ticks per second of sim time: /clock and lockstep stamps are t / HZ (default 1)",
    )  # fmt: skip
    g.add_argument(
        "--wall-stamps", action="store_true", help="stamp with wall time in lockstep too, no /clock"
    )
    g.add_argument("--no-markers", action="store_true", help="no MarkerArray (and no States read)")
    g.add_argument(
        "--max-rate", type=float, default=30.0,
        help="publish at most this many ticks a second, the newest (0: every tick; default 30)",
    )  # fmt: skip
    g.add_argument(
        "--run-dir", metavar="RUN",
        help="a running zswarm up's run directory: serve kill/freeze/restart for every agent",
    )  # fmt: skip
    g.add_argument("--freeze-s", type=float, default=5.0, help="how long a freeze service call freezes (s)")
    g.add_argument(
        "--ros-connect", action="append", metavar="ENDPOINT",
        help="publish to ROS on this Zenoh router instead of the swarm's (repeatable)",
    )  # fmt: skip
    g.add_argument("--ros-zenoh-config", metavar="FILE", help="Zenoh config of the --ros-connect session")
    g.add_argument("--keep-going", action="store_true", help="do not exit after the world's final tick")
    zconfig.add_zenoh_arguments(parser, connect_timeout=zconfig.TOOL_CONNECT_TIMEOUT)
    add_param_arguments(parser)


@dataclass(frozen=True)
class Topics:
    """The fully qualified names of the bridge's topics and services, in `namespace`."""

    namespace: str
    n_agents: int

    def _in(self, relative: str) -> str:
        return names.join_name(self.namespace, relative)

    def pose(self, i: int) -> str:
        return self._in(f"agent{i}/pose")

    def tracking(self, i: int) -> str:
        return self._in(f"agent{i}/tracking")

    def fault(self, i: int, action: str) -> str:
        return self._in(f"agent{i}/{action}")

    @property
    def agents(self) -> str:
        return self._in("agents")

    @property
    def agent_ids(self) -> str:
        return self._in("agent_ids")

    @property
    def targets(self) -> str:
        return self._in("targets")

    @property
    def markers(self) -> str:
        return self._in("markers")

    tf = "/tf"
    clock = "/clock"

    def all(self, markers: bool = True) -> list[tuple[str, str, names.QoS]]:
        """Every topic, its type and QoS, in the order their publishers are declared."""
        out = [
            (self.agents, "geometry_msgs/msg/PoseArray", names.QoS()),
            (self.agent_ids, "std_msgs/msg/UInt32MultiArray", names.QoS()),
            (self.targets, "geometry_msgs/msg/PoseArray", names.QoS()),
            (self.tf, "tf2_msgs/msg/TFMessage", TF_QOS),
            (self.clock, "rosgraph_msgs/msg/Clock", CLOCK_QOS),
        ]
        if markers:
            out.append((self.markers, "visualization_msgs/msg/MarkerArray", names.QoS()))
        for i in range(self.n_agents):
            out += [(self.pose(i), "geometry_msgs/msg/PoseStamped", names.QoS()),
                    (self.tracking(i), "std_msgs/msg/Bool", names.QoS())]  # fmt: skip
        return out


class Headings:
    """The heading of each body's last move (0 until it first moves)."""

    def __init__(self) -> None:
        self._last: dict[int, tuple[float, float]] = {}
        self._yaw: dict[int, float] = {}

    def yaw(self, key: int, x: float, y: float) -> float:
        prev = self._last.get(key)
        if prev is not None and (x, y) != prev:
            self._yaw[key] = math.atan2(y - prev[1], x - prev[0])
        self._last[key] = (x, y)
        return self._yaw.get(key, 0.0)


def _colour(rgba: tuple[float, float, float, float]) -> Any:
    r, g, b, a = rgba
    return types.new("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a)


def _point(x: float, y: float, z: float = 0.0) -> Any:
    return types.new("geometry_msgs/msg/Point", x=x, y=y, z=z)


def _vector(x: float, y: float, z: float) -> Any:
    return types.new("geometry_msgs/msg/Vector3", x=x, y=y, z=z)


class BridgeLogic:
    """A Tick (and the States of its tick) in, the (topic, CDR payload) pairs to publish out."""

    def __init__(self, topics: Topics, params: Params, frame: str, *, tick_hz: float = 1.0,
                 tf_prefix: str = "", wall_stamps: bool = False, markers: bool = True) -> None:  # fmt: skip
        self.topics, self.params, self.frame = topics, params, frame
        self.tick_hz, self.tf_prefix, self.wall_stamps, self.markers = (
            tick_hz,
            tf_prefix,
            wall_stamps,
            markers,
        )
        self._agents, self._targets = Headings(), Headings()
        self.states: dict[int, dict[int, wire.State]] = {}  # tick -> agent id -> State

    def sim_ns(self, t: int) -> int:
        """Tick t in sim time (ns)."""
        return round(t * 1e9 / self.tick_hz)

    def stamp_of(self, tick: wire.Tick, wall_ns: int) -> int:
        return self.sim_ns(tick.t) if tick.lockstep and not self.wall_stamps else wall_ns

    def on_state(self, st: wire.State) -> None:
        self.states.setdefault(st.t, {})[st.id] = st
        while len(self.states) > KEEP:
            del self.states[min(self.states)]

    def clock(self, tick: wire.Tick) -> list[tuple[str, bytes]]:
        """/clock for a lockstep tick (every tick, whatever the rate cap)."""
        if not tick.lockstep or self.wall_stamps:
            return []
        msg = types.new("rosgraph_msgs/msg/Clock", clock=types.stamp(self.sim_ns(tick.t)))
        return [(self.topics.clock, types.encode("rosgraph_msgs/msg/Clock", msg))]

    def on_tick(self, tick: wire.Tick, wall_ns: int) -> list[tuple[str, bytes]]:
        t, frame, enc = self.topics, self.frame, types.encode
        ns = self.stamp_of(tick, wall_ns)
        head = types.header(ns, frame)
        xy = [(tick.x[2 * q], tick.x[2 * q + 1]) for q in range(len(tick.ids))]
        yaws = [self._agents.yaw(i, x, y) for i, (x, y) in zip(tick.ids, xy, strict=True)]
        txy = [(tick.y[2 * j], tick.y[2 * j + 1]) for j in range(len(tick.y) // 2)]
        tyaws = [self._targets.yaw(j, x, y) for j, (x, y) in enumerate(txy)]
        poses = [types.pose(x, y, a) for (x, y), a in zip(xy, yaws, strict=True)]
        tposes = [types.pose(x, y, a) for (x, y), a in zip(txy, tyaws, strict=True)]
        ids = types.new("std_msgs/msg/UInt32MultiArray", data=np.array(tick.ids, dtype=np.uint32))
        out = [
            (t.agents, enc("geometry_msgs/msg/PoseArray", types.new("geometry_msgs/msg/PoseArray",
                                                                     header=head, poses=poses))),
            (t.agent_ids, enc("std_msgs/msg/UInt32MultiArray", ids)),
            (t.targets, enc("geometry_msgs/msg/PoseArray", types.new("geometry_msgs/msg/PoseArray",
                                                                      header=head, poses=tposes))),
            (t.tf, enc("tf2_msgs/msg/TFMessage", self._tf(head, tick.ids, xy, yaws, txy, tyaws))),
        ]  # fmt: skip
        if self.markers:
            out.append((t.markers, enc("visualization_msgs/msg/MarkerArray", self._markers(tick, head, xy))))
        for i, pose, s in zip(tick.ids, poses, tick.s, strict=True):
            stamped = types.new("geometry_msgs/msg/PoseStamped", header=head, pose=pose)
            out.append((t.pose(i), enc("geometry_msgs/msg/PoseStamped", stamped)))
            out.append((t.tracking(i), enc("std_msgs/msg/Bool", types.new("std_msgs/msg/Bool", data=s))))
        return out

    def _tf(self, head: Any, ids: tuple[int, ...], xy: list[tuple[float, float]], yaws: list[float],
            txy: list[tuple[float, float]], tyaws: list[float]) -> Any:  # fmt: skip
        def one(child: str, x: float, y: float, yaw: float) -> Any:
            transform = types.new("geometry_msgs/msg/Transform", translation=_vector(x, y, 0.0),
                                  rotation=types.yaw_quaternion(yaw))  # fmt: skip
            return types.new("geometry_msgs/msg/TransformStamped", header=head,
                             child_frame_id=self.tf_prefix + child, transform=transform)  # fmt: skip

        transforms = [one(f"agent{i}", x, y, a) for i, (x, y), a in zip(ids, xy, yaws, strict=True)]
        transforms += [
            one(f"target{j}", x, y, a) for j, ((x, y), a) in enumerate(zip(txy, tyaws, strict=True))
        ]
        return types.new("tf2_msgs/msg/TFMessage", transforms=transforms)

    def _markers(self, tick: wire.Tick, head: Any, xy: list[tuple[float, float]]) -> Any:
        p = self.params
        rho = p.radius
        size = 0.3 * rho
        out = [types.new("visualization_msgs/msg/Marker", header=head, action=DELETEALL)]

        def add(ns: str, mid: int, kind: int, scale: tuple[float, float, float],
                rgba: tuple[float, float, float, float], **fields: Any) -> None:  # fmt: skip
            fields.setdefault("pose", types.pose(0.0, 0.0, 0.0))
            fields.update(ns=ns, id=mid, type=kind, action=ADD, scale=_vector(*scale), color=_colour(rgba))
            out.append(types.new("visualization_msgs/msg/Marker", header=head, **fields))

        def points(ns: str, kind: int, rgba: tuple[float, float, float, float],
                   where: dict[int, tuple[float, float]]) -> None:  # fmt: skip
            if where:
                half = size / 2
                add(ns, 0, kind, (half, half, half), rgba, points=[_point(x, y) for x, y in where.values()])

        for i, (x, y), s in zip(tick.ids, xy, tick.s, strict=True):
            body, label = types.pose(x, y, 0.0), types.pose(x, y + size, size)
            add("agents", i, SPHERE, (size, size, size), TRACKING if s else EXPLORING, pose=body)
            add("agent_ids", i, TEXT, (0.0, 0.0, size), WHITE, pose=label, text=str(i))
        for j in range(len(tick.y) // 2):
            disc = types.pose(tick.y[2 * j], tick.y[2 * j + 1], 0.0)
            add("targets", j, CYLINDER, (2 * rho, 2 * rho, 0.02 * rho), TARGET, pose=disc)
        links = knn_links(tick.ids, xy, p.k)
        if links:
            ends = [_point(*xy[q]) for pair in links for q in pair]
            add("links", 0, LINE_LIST, (0.03 * rho, 0.0, 0.0), NEIGHBOUR, points=ends)
        states = self.states.get(tick.t, {})
        points("memory", SPHERE_LIST, MEMORY, memory_points(states, tick.t, p))
        points("attraction", CUBE_LIST, ATTRACTION, attraction_points(states, tick.t, p))
        return types.new("visualization_msgs/msg/MarkerArray", markers=out)


def knn_links(ids: tuple[int, ...], xy: list[tuple[float, float]], k: int) -> list[tuple[int, int]]:
    """Each agent's k nearest others among these poses (the strategy's rule, step 4),
    as pairs of positions in `ids`, each pair once."""
    if len(ids) < 2:
        return []
    x = np.array(xy, dtype=np.float64)
    order, _ = rules.neighbours(x, np.array(ids, dtype=np.int64), x, np.array(ids, dtype=np.int64), k)
    pairs = {(min(a, int(b)), max(a, int(b))) for a in range(len(ids)) for b in order[a]}
    return sorted(pairs)


def memory_points(states: dict[int, wire.State], t: int, params: Params) -> dict[int, tuple[float, float]]:
    """Each agent's own remembered sighting still within its memory at tick t (docs/strategy.md, step 3)."""
    out = {}
    for i, st in sorted(states.items()):
        stamp = np.array([st.own[2]], dtype=np.int64)
        if st.own[2] != wire.NONE_STAMP and bool(rules.valid(stamp, t, params.memory)[0]):
            out[i] = (st.own[0], st.own[1])
    return out


def attraction_points(
    states: dict[int, wire.State], t: int, params: Params
) -> dict[int, tuple[float, float]]:
    """Each agent's attraction point at tick t, as it computes it from its own offer and its
    k nearest neighbours' (docs/strategy.md, step 5), from the States of the tick's agents."""
    if not states:
        return {}
    ids = sorted(states)
    sts = [states[i] for i in ids]
    x = np.array([s.x for s in sts], dtype=np.float64)
    ids_a = np.array(ids, dtype=np.int64)
    offer_p = np.array([[s.offer[0], s.offer[1]] for s in sts], dtype=np.float64)
    offer_t = np.array([s.offer[2] for s in sts], dtype=np.int64)
    own_t = np.array([s.own[2] for s in sts], dtype=np.int64)
    order, _ = rules.neighbours(x, ids_a, x, ids_a, params.k)
    att = rules.attraction(offer_p, offer_t, own_t, offer_p[order], offer_t[order], t, params)
    return {
        i: (float(att.p[q, 0]), float(att.p[q, 1]))
        for q, i in enumerate(ids)
        if int(att.stamp[q]) != wire.NONE_STAMP
    }


# ---------------------------------------------------------------- faults

Request = Callable[[Path, dict[str, Any]], dict[str, Any]]


def fault_body(action: str, agent: int, freeze_s: float) -> dict[str, Any]:
    """The `zswarm fault` request of a service call (`zswarm.launch.fault_command.request_body`'s shape)."""
    body: dict[str, Any] = {"action": action, "target": f"agent/{agent}"}
    if action == "freeze":
        body["duration_s"] = freeze_s
    return body


def fault_call(
    action: str, agent: int, run_dir: Path, freeze_s: float, request: Request = control.request
) -> bytes:
    """A Trigger call on agent `agent`'s `action` service: `up`'s reply as a Trigger_Response."""
    try:
        reply = request(run_dir, fault_body(action, agent, freeze_s))
    except control.ControlError as exc:
        ok, message = False, str(exc)
    else:
        ok = bool(reply.get("ok"))
        if ok:
            subjects = ", ".join(reply.get("subjects", [])) or "nothing (no such process running)"
            message = f"{reply.get('action', action)} applied to {subjects}"
        else:
            message = str(reply.get("error", "refused"))
    response = types.new("std_srvs/srv/Trigger_Response", success=ok, message=message)
    return types.encode("std_srvs/srv/Trigger_Response", response)


# ---------------------------------------------------------------- driver


def stamp_of(sample: zenoh.Sample, received_ns: int) -> int:
    """The tick's wall time: its sample's Zenoh timestamp, else when it arrived."""
    ts = sample.timestamp
    if ts is None:
        return received_ns
    return int(ts.get_time_as_ntp64().as_nanos())  # since the Unix epoch


def check_arguments(args: argparse.Namespace) -> None:
    try:
        names.check_domain(args.domain)
        names.check_namespace(args.namespace)
        names.check_node_name(args.node_name)
    except ValueError as exc:
        raise ParamError(str(exc)) from None
    for flag, value in (("--frame", args.frame), ("--tf-prefix", args.tf_prefix)):
        if "\x00" in value:
            raise ParamError(f"{flag} cannot hold a NUL character")
    if not (args.max_rate >= 0 and math.isfinite(args.max_rate)):
        raise ParamError(f"--max-rate={args.max_rate} is not allowed: a rate >= 0 (0: every tick)")
    if not (args.tick_hz > 0 and math.isfinite(args.tick_hz)):
        raise ParamError(f"--tick-hz={args.tick_hz} is not allowed: ticks per second > 0")
    if not (args.freeze_s > 0 and math.isfinite(args.freeze_s)):
        raise ParamError(f"--freeze-s={args.freeze_s} is not allowed: seconds > 0")
    if args.run_dir is not None and not Path(args.run_dir).is_dir():
        raise ParamError(f"--run-dir {args.run_dir} is not a directory (a running zswarm up's run directory)")
    zconfig.check_zenoh_arguments(args)


def ros_arguments(args: argparse.Namespace) -> argparse.Namespace:
    """The flags of the session on the ROS network (`--ros-connect`), as a client."""
    ros = copy.copy(args)
    ros.connect, ros.listen, ros.mode, ros.zenoh_config = (
        args.ros_connect,
        None,
        "client",
        args.ros_zenoh_config,
    )
    return ros


def run(args: argparse.Namespace) -> int:
    params: Params = params_from_args(args)
    check_arguments(args)
    keys = wire.Keys(args.swarm)
    topics = Topics(args.namespace, params.n_agents)
    markers = not args.no_markers

    def body(shell: lifecycle.Shell) -> int:
        transport = shell.open_zenoh()
        check_world(transport, keys, params, "this bridge", "ros2-bridge", watch=shell.watch)
        session = transport.session
        if args.ros_connect:
            ros_session = lifecycle.open_session(ros_arguments(args), "ros2-bridge")
            shell.at_end(ros_session.close)
        else:
            ros_session = session
        node = RosNode(ros_session, args.domain, args.namespace, args.node_name)
        shell.at_end(node.close)
        pubs = {
            p.topic: p for p in (node.publisher(name, kind, qos) for name, kind, qos in topics.all(markers))
        }
        calls: queue.SimpleQueue[tuple[str, int, Callable[[bytes], None]]] = queue.SimpleQueue()
        if args.run_dir is not None:
            for i in range(params.n_agents):
                for action in FAULTS:

                    def on_call(
                        _: bytes, reply: Callable[[bytes], None], action: str = action, i: int = i
                    ) -> None:
                        calls.put((action, i, reply))  # answered on the main thread: up may take a moment

                    node.service(topics.fault(i, action), "std_srvs/srv/Trigger", on_call)
        logic = BridgeLogic(topics, params, args.frame, tick_hz=args.tick_hz, tf_prefix=args.tf_prefix,
                            wall_stamps=args.wall_stamps, markers=markers)  # fmt: skip
        ticks = session.declare_subscriber(keys.tick, zenoh.handlers.RingChannel(QUEUE))
        states = (
            session.declare_subscriber(
                keys.all_states, zenoh.handlers.RingChannel(KEEP * params.n_agents + 16)
            )
            if markers
            else None
        )
        services = f", {len(node.entities)} services" if node.entities else ""
        lifecycle.log(
            "ros2-bridge", f"node {node.token} with {len(pubs)} publishers{services}, domain {args.domain}"
        )
        print("ready " + node.token, flush=True)
        period = 1.0 / args.max_rate if args.max_rate > 0 else 0.0
        pending: tuple[wire.Tick, int] | None = None
        due = 0.0
        refused = 0

        def refuse(exc: Exception) -> None:
            nonlocal refused
            refused += 1
            if refused & (refused - 1) == 0:  # the 1st, 2nd, 4th, ... refusal: a line, not a flood
                lifecycle.log("ros2-bridge", f"refused {refused} message(s): {exc}")

        while True:
            shell.watch.check()
            busy = False
            while states is not None and (s := states.try_recv()) is not None:
                busy = True
                try:
                    i = keys.agent_id(str(s.key_expr), "state")
                    logic.on_state(wire.decode_state(s.payload.to_bytes(), i, params.arena, params.n_agents))
                except wire.WireError as exc:
                    refuse(exc)
            while True:
                try:
                    action, i, reply = calls.get_nowait()
                except queue.Empty:
                    break
                busy = True
                assert args.run_dir is not None
                reply(fault_call(action, i, Path(args.run_dir), args.freeze_s))
            sample = ticks.try_recv()
            if sample is not None:
                busy = True
                try:
                    tick = wire.decode_tick(sample.payload.to_bytes(), params.arena, params.n_agents,
                                            params.n_targets)  # fmt: skip
                except wire.WireError as exc:
                    refuse(exc)
                    continue
                for topic, payload in logic.clock(tick):
                    pubs[topic].put(payload)
                pending = (tick, stamp_of(sample, time.time_ns()))
            now = time.monotonic()
            if pending is not None and (now >= due or pending[0].final or period == 0.0):
                tick, stamp = pending
                pending, due = None, now + period
                for topic, payload in logic.on_tick(tick, stamp):
                    pubs[topic].put(payload)
                if tick.final and not args.keep_going:
                    lifecycle.log("ros2-bridge", f"the world's final tick {tick.t} published: exiting")
                    return 0
            elif not busy:
                time.sleep(POLL)

    return lifecycle.run_process(args, "ros2-bridge", body)
