"""A ROS 2 robot as a body: geometry_msgs/Twist on its cmd_vel, its pose from Odometry or PoseStamped.

This module owns how an agent drives a robot over rmw_zenoh with no ROS 2
installed: the agent is one more ROS 2 node (``zswarm_agent<id>``) that
turns the robot's poses into arena units, answers each with a Twist from
`steer`, and stops it on `stop` or a stale pose. `RosDrive` is that logic
(poses and commands in, Twists out, no clock, no network); `RosBody` wires
it to a `zswarm.rmw.node.RosNode`, with one thread that sends the Twists and
watches for a stale pose. docs/hardware.md, "A ROS 2 robot".
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from zswarm.body.base import BodySetup, Localisation, refuse_unknown
from zswarm.body.diffdrive import ACCEL_M_S2, RHO_M, TICK_HZ, TURN_ACCEL_RAD_S2, TURN_RATE_DEG_S
from zswarm.body.steer import SteerLimits, course, steer, wrap
from zswarm.params import ParamError, Params
from zswarm.rmw import names

POSE_TYPES = {"odometry": "nav_msgs/msg/Odometry", "pose_stamped": "geometry_msgs/msg/PoseStamped"}
TOLERANCE_NS = 1_000  # sim-time stamps within this are the same time
MAX_DT_S = 0.5  # a gap between poses longer than this is not a control period (start, a stall)
CMD_QOS = names.QoS(history=names.KEEP_ALL)  # reliable and blocking: a stop is never dropped


@dataclass(frozen=True)
class RosBodySpec:
    """One ROS 2 robot: its topics, frames, the arena-to-map transform, its limits, its clock."""

    domain: int = 0
    namespace: str = "/"  # the agent's node's namespace
    node_name: str = "zswarm_agent{id}"
    cmd_vel: str = "/cmd_vel"
    stamped: bool = False  # geometry_msgs/TwistStamped instead of Twist
    base_frame: str = "base_link"  # a TwistStamped's frame_id
    pose_topic: str = "/odom"
    pose_type: str = "odometry"  # odometry | pose_stamped
    frame: str = ""  # the poses' frame_id ("" takes any)
    origin: tuple[float, ...] = (0.0, 0.0)  # the arena's (0, 0) in the map frame, metres
    yaw_deg: float = 0.0  # the arena's x axis in the map frame
    odom_start: tuple[float, ...] = ()  # or: the pose frame starts at this arena pose [x, y, heading_deg]
    unit_m: float = RHO_M  # metres per arena unit
    tick_hz: float = TICK_HZ
    max_speed_m_s: float | None = None  # None: the strategy's v_a
    max_turn_rate_deg_s: float = TURN_RATE_DEG_S
    accel_m_s2: float = ACCEL_M_S2
    turn_accel_rad_s2: float = TURN_ACCEL_RAD_S2
    control_dt_s: float | None = None  # how long a Twist drives (None: the time between poses)
    pose_timeout_s: float = 0.5
    sim_time: bool = False
    connect: tuple[str, ...] = ()  # the robot's Zenoh router(s); () uses the agent's session
    zenoh_config: str = ""  # a Zenoh config file for that session

    @classmethod
    def from_config(
        cls, config: Mapping[str, Any], source: str = "ros2 body", agent_id: int = 0
    ) -> RosBodySpec:
        """A spec from a configuration table (TOML values); a clear error for a bad field."""
        refuse_unknown(config, [f.name for f in fields(cls)], source)
        clean: dict[str, Any] = {}
        for name, value in config.items():
            default = getattr(cls, name)
            number = type(value) is not bool and isinstance(value, int | float)
            if isinstance(default, tuple):
                ok = isinstance(value, list)
                value = tuple(value) if ok else value
            elif isinstance(default, bool):
                ok = isinstance(value, bool)
            elif isinstance(default, int):
                ok = type(value) is int
            elif isinstance(default, float) or default is None:
                ok, value = number, float(value) if number else value
            else:
                ok = isinstance(value, str)
            if not ok:
                kind = type(default).__name__ if default is not None else "number"
                raise ParamError(f"{source}: {name}={value!r} is not a {kind}")
            clean[name] = value
        spec = cls(**clean)
        spec.check(source, agent_id)
        return spec

    def check(self, source: str, agent_id: int = 0) -> None:
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise ParamError(f"{source}: {what}")

        try:
            names.check_domain(self.domain)
            names.check_namespace(self.namespace)
            names.check_node_name(self.node_name.replace("{id}", str(agent_id)))
            names.check_topic(self.cmd_vel, "cmd_vel")
            names.check_topic(self.pose_topic, "pose_topic")
        except ValueError as exc:
            raise ParamError(f"{source}: {exc}") from None
        need(self.pose_type in POSE_TYPES, f"pose_type={self.pose_type!r} is none of {', '.join(POSE_TYPES)}")
        finite = all(isinstance(v, int | float) and math.isfinite(v) for v in self.origin)
        need(len(self.origin) == 2 and finite, f"origin={list(self.origin)!r} is not [x, y] in metres")
        start_ok = all(isinstance(v, int | float) and math.isfinite(v) for v in self.odom_start)
        need(len(self.odom_start) in (0, 3) and start_ok,
             f"odom_start={list(self.odom_start)!r} is not [x, y, heading_deg] in arena units")  # fmt: skip
        need(not self.odom_start or (self.origin == (0.0, 0.0) and self.yaw_deg == 0.0),
             "give odom_start or origin and yaw_deg, not both")  # fmt: skip
        for name in ("unit_m", "tick_hz", "max_turn_rate_deg_s", "accel_m_s2", "turn_accel_rad_s2",
                     "pose_timeout_s"):  # fmt: skip
            value = getattr(self, name)
            need(value > 0 and math.isfinite(value), f"{name}={value} must be > 0")
        for name in ("max_speed_m_s", "control_dt_s"):
            value = getattr(self, name)
            need(value is None or (value > 0 and math.isfinite(value)), f"{name}={value} must be > 0")
        need(math.isfinite(self.yaw_deg), f"yaw_deg={self.yaw_deg} must be finite")
        need(not self.sim_time or self.control_dt_s is not None,
             "sim_time needs control_dt_s, the simulator's step (how long each Twist drives)")  # fmt: skip
        need(all(isinstance(e, str) for e in self.connect), "connect is a list of Zenoh endpoints")
        for name in ("base_frame", "frame"):
            need("\x00" not in getattr(self, name), f"{name} cannot hold a NUL character")

    def limits(self, params: Params) -> SteerLimits:
        """The steering limits per tick: the strategy's v_a, or the robot's top speed if lower."""
        per_tick2 = self.tick_hz**2
        v_max = params.v_agent
        if self.max_speed_m_s is not None:
            v_max = min(v_max, self.max_speed_m_s / self.unit_m / self.tick_hz)
        return SteerLimits(
            v_max=v_max,
            omega_max=math.radians(self.max_turn_rate_deg_s) / self.tick_hz,
            accel=self.accel_m_s2 / self.unit_m / per_tick2,
            turn_accel=self.turn_accel_rad_s2 / per_tick2,
        )


@dataclass(frozen=True)
class Transform:
    """Arena units to the map frame: p_map = origin + R(yaw) (unit_m p_arena)."""

    ox: float
    oy: float
    yaw: float
    unit_m: float

    @classmethod
    def of(cls, spec: RosBodySpec) -> Transform:
        if spec.odom_start:
            # The pose frame is the robot's odometry, which starts at (0, 0) facing x wherever the
            # robot was switched on: at arena pose (x0, y0, h0). The arena's origin is then at
            # -R(-h0) unit (x0, y0) in it, and its x axis at -h0.
            x0, y0, h0 = (
                float(spec.odom_start[0]),
                float(spec.odom_start[1]),
                math.radians(spec.odom_start[2]),
            )
            c, s = math.cos(-h0), math.sin(-h0)
            u, v = x0 * spec.unit_m, y0 * spec.unit_m
            return cls(-(c * u - s * v), -(s * u + c * v), -h0, spec.unit_m)
        return cls(float(spec.origin[0]), float(spec.origin[1]), math.radians(spec.yaw_deg), spec.unit_m)

    def to_arena(self, x: float, y: float, yaw: float) -> Localisation:
        dx, dy = x - self.ox, y - self.oy
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (c * dx + s * dy) / self.unit_m, (-s * dx + c * dy) / self.unit_m, wrap(yaw - self.yaw)

    def to_map(self, x: float, y: float, heading: float) -> tuple[float, float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        u, v = x * self.unit_m, y * self.unit_m
        return self.ox + c * u - s * v, self.oy + s * u + c * v, wrap(heading + self.yaw)


@dataclass(frozen=True)
class Twist:
    """What the body tells the robot: forward speed (m/s), turn rate (rad/s), and the stamp to carry."""

    linear: float
    angular: float
    stamp_ns: int


ZERO = 0.0


@dataclass
class RosDrive:
    """The ROS 2 body's logic: poses and commands in, Twists out (no clock, no network).

    Times: `now` is the agent's time for the body (tick time in lockstep,
    its monotonic clock in real time); `rx` the monotonic time a pose was
    received; stamps are the poses' header stamps (sim time with sim_time).
    """

    spec: RosBodySpec
    params: Params
    start: tuple[float, float]  # where the agent starts: its pose until the robot's first comes
    rx: float  # when the newest pose came (when the body came up, before the first)

    def __post_init__(self) -> None:
        self.lim = self.spec.limits(self.params)
        self.tf = Transform.of(self.spec)
        self.tick_ns = round(1e9 / self.spec.tick_hz)
        self.where: Localisation | None = None  # the newest pose, arena units
        self.stamp = -1  # its stamp, ns
        self.answered = -1  # the stamp of the newest pose answered
        self.held = False  # sim time: the newest pose waits for a command (it is at the horizon)
        self.horizon = 0  # sim time: commands drive the robot up to this time (ns)
        self.courses: list[tuple[int, tuple[float, float]]] = []  # (from ns, course), in order
        self.speed = self.turn = 0.0  # what the robot was told last, units and radians per tick
        self.stopped = True  # no command yet, or stop()
        self.stale = ""  # why the body holds itself stopped ("" when it does not)
        self.advanced = False  # the poses' stamps have advanced: a clock the body can judge them by
        self.resume_ns: int | None = None  # stale: a pose stamped before this was taken before the stop
        self.refused: dict[str, int] = {}  # poses refused, by reason

    # -------------------------------------------------------------- poses
    def refuse(self, reason: str) -> None:
        self.refused[reason] = self.refused.get(reason, 0) + 1

    def on_pose(self, x: float, y: float, yaw: float, stamp: int, frame: str,
                rx: float) -> tuple[list[Twist], bool]:  # fmt: skip
        """A pose in the map frame (metres, radians) stamped `stamp`: the Twists to send, and
        whether the agent should look at the body again (a pose it may wait for has come)."""
        if self.spec.frame and frame != self.spec.frame:
            self.refuse(f"in frame {frame!r}, not {self.spec.frame!r}")
            return [], False
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            self.refuse("not finite")
            return [], False
        sim = self.spec.sim_time
        if stamp < self.stamp or (sim and stamp == self.stamp):
            return [], False  # an older pose overtaken, or (sim time) one sent again
        first, was_stale = self.where is None, bool(self.stale)
        prev, prev_rx = self.stamp, self.rx
        self.advanced = self.advanced or stamp > prev >= 0
        self.where, self.stamp, self.rx = self.tf.to_arena(x, y, yaw), stamp, rx
        if was_stale and not sim and self.resume_ns is not None and stamp < self.resume_ns:
            # Late: taken before the stale stop (queued, or delayed past pose_timeout_s). The
            # robot stays stopped on the stop's zero until a pose taken after the stop comes.
            self.refuse("taken before the stale stop")
            return [], False
        self.stale, self.resume_ns = "", None
        if sim:
            self.held = stamp >= self.horizon - TOLERANCE_NS
            return (
                [] if self.held else self._answer(self.spec.control_dt_s)
            ), first or self.held or was_stale
        gap = (
            (stamp - prev) / 1e9 if stamp > prev >= 0 else rx - prev_rx
        )  # stamps that do not advance: arrivals
        dt = self.spec.control_dt_s or (gap if not first and 0 < gap <= MAX_DT_S else None)
        return self._answer(dt), first or was_stale

    def _answer(self, dt_s: float | None) -> list[Twist]:
        """The Twist for the newest pose, to drive for `dt_s` seconds: toward the active course,
        or (sim time) zero while stopped, since a simulator waits for one Twist a pose."""
        assert self.where is not None
        self.answered = self.stamp
        if self.spec.sim_time:
            active = None
            for since, c in self.courses:
                if since <= self.stamp + TOLERANCE_NS:
                    active = c
        else:
            active = self.courses[-1][1] if self.courses else None
        if self.stopped or active is None or dt_s is None:
            if not self.spec.sim_time:
                return []  # a real robot keeps what it was told last: the stop's zero
            self.speed = self.turn = ZERO
        else:
            s_cmd, want = active
            dt = dt_s * self.spec.tick_hz
            self.speed, self.turn = steer(s_cmd, want, self.where[2], self.speed, self.turn, self.lim, dt)
        return [self._twist(self.speed, self.turn)]

    def _twist(self, speed: float, turn: float) -> Twist:
        hz = self.spec.tick_hz
        return Twist(speed * self.spec.unit_m * hz, turn * hz, max(self.stamp, 0))

    # ----------------------------------------------------------- commands
    def command(self, vx: float, vy: float, now: float, rx: float) -> list[Twist]:
        """Drive with (vx, vy) from `now` on (given at monotonic time `rx`); in sim time up to one
        tick later, answering a held pose."""
        at = round(now * 1e9)
        self.stopped = False
        if not self.spec.sim_time:
            self.courses = [(at, course(vx, vy))]
            return []
        before = [c for c in self.courses if c[0] < at][-1:]  # a held pose may still need it
        self.courses = [*before, (at, course(vx, vy))]
        self.horizon = max(self.horizon, at + self.tick_ns)
        if self.held and self.where is not None and self.stamp < self.horizon - TOLERANCE_NS:
            self.held = False
            self.rx = rx  # the simulator waited for this: its next pose is due from now
            return self._answer(self.spec.control_dt_s)
        return []

    def stop(self) -> list[Twist]:
        """Stop at once: a zero Twist; the next command drives again."""
        self.stopped = True
        self.courses = []
        self.speed = self.turn = ZERO
        return [self._twist(ZERO, ZERO)]

    def watch(self, rx: float) -> list[Twist]:
        """At monotonic time `rx`: on a pose older than pose_timeout_s, a zero Twist (once) and why;
        the robot stays stopped until a pose taken after this (`on_pose`)."""
        if self.stale or rx - self.rx <= self.spec.pose_timeout_s:
            return []
        if self.spec.sim_time and self.where is not None and (self.held or self.stopped):
            return []  # the simulator waits for the agent, as it should: not stale
        refused = "; ".join(f"{n} refused {why}" for why, n in sorted(self.refused.items()))
        self.stale = f"no pose on {self.spec.pose_topic} for {self.spec.pose_timeout_s:g} s" + (
            f" ({refused})" if refused else ""
        )
        if self.spec.sim_time:
            return []  # a simulator moves only on a Twist, and would take a zero one as its next step's
        # The robot's time of the stop, by its stamps (the newest pose taken as arriving at once,
        # so a late one only lowers it): a pose stamped before it does not drive again. Without
        # stamps that advance, a pose that arrives after the stop does.
        self.resume_ns = self.stamp + round((rx - self.rx) * 1e9) if self.advanced else None
        self.speed = self.turn = ZERO
        return [self._twist(ZERO, ZERO)]

    # ------------------------------------------------------------- reading
    def pose(self, now: float) -> Localisation:
        """The newest pose (the start, heading 0, before the robot's first)."""
        return self.where if self.where is not None else (*self.start, 0.0)

    def ready(self, now: float) -> bool:
        """Whether the pose for `now` is here (any pose, in real time)."""
        if self.where is None:
            return False
        return not self.spec.sim_time or self.stamp >= round(now * 1e9) - TOLERANCE_NS


class RosBody:
    """A ROS 2 robot driven over rmw_zenoh (the module's docstring says how)."""

    def __init__(self, setup: BodySetup, spec: RosBodySpec, session: Any, own_session: bool) -> None:
        from zswarm.rmw import types
        from zswarm.rmw.node import RosNode

        self.spec, self.id = spec, setup.agent_id
        self._types = types
        self.drive = RosDrive(spec, setup.params, setup.start, time.monotonic())
        self._wake = setup.wake
        self._lock = threading.Lock()
        self._queue: queue.SimpleQueue[Twist | None] = queue.SimpleQueue()
        self._session, self._own = session, own_session
        self.node = RosNode(
            session, spec.domain, spec.namespace, spec.node_name.replace("{id}", str(self.id))
        )
        self.cmd_type = "geometry_msgs/msg/TwistStamped" if spec.stamped else "geometry_msgs/msg/Twist"
        self.pose_type = POSE_TYPES[spec.pose_type]
        self._cmd = self.node.publisher(spec.cmd_vel, self.cmd_type, CMD_QOS)
        self._sender = threading.Thread(target=self._send_loop, name=f"ros2-body-{self.id}", daemon=True)
        self._sender.start()
        self.node.subscription(spec.pose_topic, self.pose_type, self._on_pose)

    @classmethod
    def check(cls, setup: BodySetup) -> None:
        from zswarm.rmw import types  # rosbags: loaded with the flags' check, before the session opens

        spec = RosBodySpec.from_config(setup.config, setup.source, setup.agent_id)
        spec.limits(setup.params)
        for name in (POSE_TYPES[spec.pose_type], "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"):
            types.ros_type(name)

    @classmethod
    def from_setup(cls, setup: BodySetup) -> RosBody:
        spec = RosBodySpec.from_config(setup.config, setup.source, setup.agent_id)
        if spec.connect:
            return cls(setup, spec, open_session(spec), own_session=True)
        if setup.session is None:
            raise ParamError(f"{setup.source}: no Zenoh session to reach the robot on (give connect)")
        return cls(setup, spec, setup.session, own_session=False)

    @property
    def tick_hz(self) -> float:
        return self.spec.tick_hz

    # -- the Body calls, from the agent's logic (under its lock)
    def pose(self, now: float) -> Localisation:
        with self._lock:
            return self.drive.pose(now)

    def ready(self, now: float) -> bool:
        with self._lock:
            return self.drive.ready(now)

    def fault(self) -> str:
        with self._lock:
            return self.drive.stale

    def command(self, vx: float, vy: float, now: float) -> None:
        with self._lock:
            self._send(self.drive.command(vx, vy, now, time.monotonic()))

    def stop(self) -> None:
        with self._lock:
            self._send(self.drive.stop())

    def close(self) -> None:
        """Send what is queued (the last stop), then leave the ROS graph."""
        self._queue.put(None)
        self._sender.join(2.0)
        with contextlib.suppress(Exception):  # a session already closing under it
            self.node.close()
        if self._own:
            with contextlib.suppress(Exception):
                self._session.close()

    # -- Zenoh's thread and the sender's
    def _on_pose(self, payload: bytes, attachment: bytes | None) -> None:
        try:
            msg = self._types.decode(self.pose_type, payload)
        except ValueError as exc:
            with self._lock:
                self.drive.refuse(str(exc).split(":")[0])
            return
        pose = msg.pose.pose if self.spec.pose_type == "odometry" else msg.pose
        p = pose.position
        stamp = self._types.stamp_ns(msg.header.stamp)
        with self._lock:
            out, wake = self.drive.on_pose(p.x, p.y, self._types.yaw_of(pose.orientation), stamp,
                                           msg.header.frame_id, time.monotonic())  # fmt: skip
            self._send(out)
        if wake:
            self._wake()  # no lock of the body held: the agent's logic will ask it

    def _send(self, out: list[Twist]) -> None:
        """Queue Twists for the sender, under the lock they were made under: they go out in the
        order the drive made them (a pose's answer made before a stop is sent before its zero)."""
        for twist in out:
            self._queue.put(twist)

    def _send_loop(self) -> None:
        """Send the Twists in order; between them, stop the robot on a stale pose. The None that
        `close` queues after the last stop ends it, everything before it sent."""
        period = min(self.spec.pose_timeout_s / 4, 0.05)
        while True:
            try:
                twist = self._queue.get(timeout=period)
            except queue.Empty:
                pass
            else:
                if twist is None:
                    return
                self._put(twist)
            with self._lock:
                was = self.drive.stale
                self._send(self.drive.watch(time.monotonic()))  # sent next, after what was queued
                now_stale = self.drive.stale
            if now_stale != was:
                self._wake()  # the agent says so in its log and its Pose

    def _put(self, twist: Twist) -> None:
        with contextlib.suppress(Exception):  # a session closing under it: nothing to send to
            self._cmd.put(self._encode(twist))

    def _encode(self, twist: Twist) -> bytes:
        t = self._types
        body = t.new("geometry_msgs/msg/Twist",
                     linear=t.new("geometry_msgs/msg/Vector3", x=twist.linear, y=0.0, z=0.0),
                     angular=t.new("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=twist.angular))  # fmt: skip
        if not self.spec.stamped:
            return bytes(t.encode("geometry_msgs/msg/Twist", body))
        stamp = twist.stamp_ns if self.spec.sim_time else time.time_ns()
        msg = t.new(
            "geometry_msgs/msg/TwistStamped", header=t.header(stamp, self.spec.base_frame), twist=body
        )
        return bytes(t.encode("geometry_msgs/msg/TwistStamped", msg))


def open_session(spec: RosBodySpec) -> Any:
    """A Zenoh session of the body's own, a client of the robot's router(s)."""
    import zenoh

    try:
        conf = zenoh.Config.from_file(spec.zenoh_config) if spec.zenoh_config else zenoh.Config()
        conf.insert_json5("mode", json.dumps("client"))
        conf.insert_json5("connect/endpoints", json.dumps(list(spec.connect)))
        conf.insert_json5("connect/timeout_ms", "-1")  # the robot may come up later: keep trying
        conf.insert_json5("connect/exit_on_failure", "false")
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/shared_memory/enabled", "false")
        return zenoh.open(conf)
    except (zenoh.ZError, OSError) as exc:
        raise ParamError(f"ros2 body: cannot open a session to {', '.join(spec.connect)}: {exc}") from None
