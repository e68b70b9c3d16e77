"""A ROS 2 robot stand-in for the tests: a differential-drive robot on rmw_zenoh, without ROS 2.

It is what a TurtleBot-class robot shows an agent, and nothing of zswarm
is in it: it is one ROS 2 node (`--node`, in `--namespace`) that subscribes
to `--cmd-vel` (geometry_msgs/Twist, or TwistStamped with `--stamped`),
integrates a differential drive (the unicycle: turn rate first, then the
move along the new heading; a square pen's walls stop it) and publishes
nav_msgs/Odometry on `--odom` in `--frame`. Its keys, liveliness tokens,
GIDs and attachments are written here from rmw_zenoh's design document
(ros2/rmw_zenoh docs/design.md, "Topic and Service name mapping to Zenoh
key expressions", "Graph Cache", "Publishers"), its payloads and type
hashes come from rosbags. So a test that drives it through zswarm checks
zswarm's rmw_zenoh naming against an independent reading of the document.

Two clocks:

* ``--sync --dt S``: a synchronous simulator. It publishes its odometry
  stamped with sim time k S, waits for one Twist (a TwistStamped must
  carry that stamp), drives S seconds with it and publishes step k + 1.
  While it waits it publishes the same odometry again every 0.25 s, for a
  subscriber that came late. Nothing else moves it: its path is a
  function of the Twists alone.
* ``--rate HZ``: real time. Every 1 / HZ seconds it drives with the newest
  Twist and publishes its odometry, stamped with the wall clock.

SIGUSR1 mutes (and unmutes) its odometry, as a robot whose localisation
stopped would, while it keeps driving and listening. Every Twist received
and every mute is a JSON line on stdout, after a first line
``ready <node token>``; SIGTERM ends it with an ``end`` line.

    python tests/ros2_robot.py --connect tcp/127.0.0.1:7447 --cmd-vel /robot0/cmd_vel \\
        --odom /robot0/odom --x 1.0 --y 2.0 --yaw 0.5 --sync --dt 0.03
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import signal
import struct
import sys
import time
from typing import Any

import numpy as np
import xxhash
import zenoh
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)
ODOMETRY = "nav_msgs/msg/Odometry"
REPUBLISH_S = 0.25


# --- rmw_zenoh's names, from its design document -------------------------------------------


def dds(type_name: str) -> str:
    """``pkg/msg/Name`` as DDS names it in a key: ``pkg::msg::dds_::Name_``."""
    pkg, kind, name = type_name.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def data_key(domain: int, topic: str, type_name: str) -> str:
    """``<domain_id>/<fully_qualified_name>/<type_name>/<type_hash>`` (the name without its slashes)."""
    return f"{domain}/{topic.strip('/')}/{dds(type_name)}/{STORE.hash_rihs01(type_name)}"


def mangled(name: str) -> str:
    return name.replace("/", "%")


def node_token(domain: int, zid: str, namespace: str, node: str) -> str:
    return f"@ros2_lv/{domain}/{zid}/0/0/NN/%/{mangled(namespace)}/{node}"


def entity_token(domain: int, zid: str, entity: int, kind: str, namespace: str, node: str, topic: str,
                 type_name: str, depth: int) -> str:  # fmt: skip
    # QoS: reliable, volatile, keep last `depth`, every other field the default (left empty)
    qos = f"::,{depth}:,:,:,,"
    return (f"@ros2_lv/{domain}/{zid}/0/{entity}/{kind}/%/{mangled(namespace)}/{node}/{mangled(topic)}/"
            f"{dds(type_name)}/{STORE.hash_rihs01(type_name)}/{qos}")  # fmt: skip


def gid(token: str) -> bytes:
    """The publisher's GID: XXH3-128 of its token, as 16 bytes, little-endian."""
    return int(xxhash.xxh3_128_intdigest(token.encode())).to_bytes(16, "little")


def attachment(sequence: int, gid16: bytes) -> bytes:
    """int64 sequence number, int64 source timestamp (ns since the epoch), GID length, GID."""
    return struct.pack("<qqB", sequence, time.time_ns(), 16) + gid16


# --- the robot --------------------------------------------------------------------------------


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class Pen:
    """A square pen [lo, hi]^2 in a frame at (ox, oy) turned by yaw: the robot's centre stays inside."""

    def __init__(self, ox: float, oy: float, yaw_deg: float, lo: float, hi: float) -> None:
        self.ox, self.oy, self.lo, self.hi = ox, oy, lo, hi
        self.c, self.s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))

    def keep(self, x: float, y: float) -> tuple[float, float]:
        dx, dy = x - self.ox, y - self.oy
        u, v = self.c * dx + self.s * dy, -self.s * dx + self.c * dy
        if self.lo <= u <= self.hi and self.lo <= v <= self.hi:
            return x, y  # inside: untouched
        u, v = min(max(u, self.lo), self.hi), min(max(v, self.lo), self.hi)
        return self.ox + self.c * u - self.s * v, self.oy + self.s * u + self.c * v


class Robot:
    def __init__(self, x: float, y: float, yaw: float, pen: Pen | None) -> None:
        self.x, self.y, self.yaw, self.pen = x, y, yaw, pen
        self.v = self.w = 0.0  # the Twist it follows: forward m/s, turn rad/s

    def drive(self, dt: float) -> None:
        self.yaw = wrap(self.yaw + self.w * dt)
        travel = self.v * dt
        x, y = travel * math.cos(self.yaw) + self.x, travel * math.sin(self.yaw) + self.y
        self.x, self.y = self.pen.keep(x, y) if self.pen is not None else (x, y)


def odometry(robot: Robot, stamp_ns: int, frame: str) -> bytes:
    t = STORE.types
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                      frame_id=frame)  # fmt: skip
    half = robot.yaw / 2
    turn = t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))
    pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=robot.x, y=robot.y, z=0.0),
                                       orientation=turn)  # fmt: skip
    zero36 = np.zeros(36)
    vec = t["geometry_msgs/msg/Vector3"]
    twist = t["geometry_msgs/msg/Twist"](linear=vec(x=robot.v, y=0.0, z=0.0),
                                         angular=vec(x=0.0, y=0.0, z=robot.w))  # fmt: skip
    msg = t[ODOMETRY](
        header=header, child_frame_id="base_footprint",
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=zero36),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=zero36),
    )  # fmt: skip
    return bytes(STORE.serialize_cdr(msg, ODOMETRY))


def say(record: dict[str, Any]) -> None:
    print(json.dumps(record), flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--connect", required=True, help="the Zenoh router (a client of it)")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--namespace", default="/")
    ap.add_argument("--node", default="robot")
    ap.add_argument("--cmd-vel", default="/cmd_vel")
    ap.add_argument("--stamped", action="store_true", help="geometry_msgs/TwistStamped on cmd_vel")
    ap.add_argument("--odom", default="/odom")
    ap.add_argument("--frame", default="odom", help="the odometry's frame_id")
    ap.add_argument("--x", type=float, default=0.0)
    ap.add_argument("--y", type=float, default=0.0)
    ap.add_argument("--yaw", type=float, default=0.0)
    ap.add_argument("--pen", help="ox,oy,yaw_deg,lo,hi: a square pen [lo, hi]^2 in a turned frame (metres)")
    clock = ap.add_mutually_exclusive_group(required=True)
    clock.add_argument("--sync", action="store_true", help="step on each Twist (needs --dt)")
    clock.add_argument("--rate", type=float, help="real time at this many steps a second")
    ap.add_argument("--dt", type=float, help="--sync: seconds of sim time a Twist drives")
    args = ap.parse_args(argv)
    if args.sync and not (args.dt and args.dt > 0):
        ap.error("--sync needs --dt > 0")
    pen = Pen(*(float(v) for v in args.pen.split(","))) if args.pen else None
    robot = Robot(args.x, args.y, args.yaw, pen)
    cmd_type = "geometry_msgs/msg/TwistStamped" if args.stamped else "geometry_msgs/msg/Twist"

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    twists: queue.SimpleQueue[tuple[float, float, int | None]] = queue.SimpleQueue()
    muted = [False]
    stop = [False]

    def on_cmd(sample: zenoh.Sample) -> None:
        msg: Any = STORE.deserialize_cdr(sample.payload.to_bytes(), cmd_type)
        stamp = None
        if args.stamped:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            msg = msg.twist
        twists.put((float(msg.linear.x), float(msg.angular.z), stamp))

    def on_signal(sig: int, _: Any) -> None:
        if sig == signal.SIGUSR1:
            muted[0] = not muted[0]
            say({"event": "mute", "on": muted[0]})
        else:
            stop[0] = True

    signal.signal(signal.SIGUSR1, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    with zenoh.open(conf) as session:
        zid, d, ns, node = str(session.zid()), args.domain, args.namespace, args.node
        tokens = [session.liveliness().declare_token(node_token(d, zid, ns, node))]
        pub = session.declare_publisher(data_key(d, args.odom, ODOMETRY))
        odom_token = entity_token(d, zid, 1, "MP", ns, node, args.odom, ODOMETRY, 10)
        tokens.append(session.liveliness().declare_token(odom_token))
        odom_gid = gid(odom_token)
        sub = session.declare_subscriber(data_key(d, args.cmd_vel, cmd_type), on_cmd)
        tokens.append(session.liveliness().declare_token(
            entity_token(d, zid, 2, "MS", ns, node, args.cmd_vel, cmd_type, 10)))  # fmt: skip
        sequence = 0

        def publish(stamp_ns: int) -> None:
            nonlocal sequence
            if muted[0]:
                return
            sequence += 1
            pub.put(odometry(robot, stamp_ns, args.frame), attachment=attachment(sequence, odom_gid))

        print("ready " + node_token(d, zid, ns, node), flush=True)
        k = 0
        if args.sync:
            dt_ns = round(args.dt * 1e9)
            while not stop[0]:
                publish(k * dt_ns)
                while not stop[0]:
                    try:
                        v, w, stamp = twists.get(timeout=REPUBLISH_S)
                    except queue.Empty:
                        publish(k * dt_ns)  # for a subscriber that came late
                        continue
                    if stamp is not None and stamp != k * dt_ns:
                        say({"event": "ignored", "k": k, "stamp": stamp})
                        continue
                    robot.v, robot.w = v, w
                    say({"event": "cmd", "k": k, "v": v, "w": w})
                    robot.drive(args.dt)
                    k += 1
                    break
        else:
            period = 1.0 / args.rate
            due = time.monotonic()
            while not stop[0]:
                while True:
                    try:
                        v, w, _ = twists.get_nowait()
                    except queue.Empty:
                        break
                    robot.v, robot.w = v, w
                    say({"event": "cmd", "k": k, "v": v, "w": w})
                robot.drive(period)
                k += 1
                publish(time.time_ns())
                due += period
                time.sleep(max(0.0, due - time.monotonic()))
        sub.undeclare()
        for tok in reversed(tokens):
            tok.undeclare()
        pub.undeclare()
    say({"event": "end", "k": k, "x": robot.x, "y": robot.y, "yaw": robot.yaw, "v": robot.v, "w": robot.w})
    return 0


if __name__ == "__main__":
    sys.exit(main())
