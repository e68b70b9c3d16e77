"""The ROS 2 body without a network: the steering law against the diff-drive
model, the arena-to-map transform, the Twists for poses in real and sim time,
the stale-pose stop, the configuration's refusals."""

from __future__ import annotations

import math
import random
import threading
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from zswarm.body.base import BodySetup
from zswarm.body.diffdrive import DiffDriveBody, DriveState, Limits, command_course, drive_substep
from zswarm.body.ros2 import RosBodySpec, RosDrive, Transform
from zswarm.body.steer import SteerLimits, roll, steer
from zswarm.params import ParamError
from zswarm.repro.robots import RobotSetup

SETUP = replace(RobotSetup(), latency_s=0.0, position_noise_m=0.0)
PARAMS = SETUP.params(memory=True, seed=4)
LIM = Limits.of(SETUP, PARAMS)
STEER = SteerLimits(LIM.v_max, LIM.omega_max, LIM.accel, LIM.turn_accel)
DT = 0.75 / SETUP.substeps  # one substep, seconds


def test_steer_then_roll_is_one_drive_substep_bit_for_bit() -> None:
    rng = random.Random(3)
    inside = (LIM.margin + 0.5, LIM.arena - LIM.margin - 0.5)
    for _ in range(3000):
        x, y = rng.uniform(*inside), rng.uniform(*inside)
        h, v = rng.uniform(-math.pi, math.pi), rng.uniform(0, LIM.v_max)
        w = rng.uniform(-1, 1) * LIM.omega_max
        cmd = np.array([[rng.gauss(0, 0.07), rng.gauss(0, 0.07)]]) if rng.random() > 0.1 else np.zeros((1, 2))
        body = DriveState(np.array([[x, y]]), np.array([h]), np.array([v]), np.array([w]))
        want = drive_substep(body, cmd, LIM)
        s_cmd, direction = (float(a[0]) for a in command_course(cmd))
        v2, w2 = steer(s_cmd, direction, h, v, w, STEER, LIM.dt)
        x2, y2, h2 = roll(x, y, h, v2, w2, LIM.dt)
        assert (x2, y2, h2) == (want.x[0, 0], want.x[0, 1], want.heading[0])
        assert (v2, w2) == (want.speed[0], want.turn[0])


def test_the_transform_maps_the_arena_into_the_map_frame_and_back() -> None:
    tf = Transform(1.5, -2.0, math.radians(30.0), 0.75)
    x, y, h = tf.to_map(2.0, 0.0, 0.0)
    assert (x, y) == pytest.approx((1.5 + 1.5 * math.cos(math.pi / 6), -2.0 + 1.5 * math.sin(math.pi / 6)))
    assert h == pytest.approx(math.pi / 6)
    back = tf.to_arena(x, y, h)
    assert back == pytest.approx((2.0, 0.0, 0.0), abs=1e-12)
    # Odometry that starts at arena pose (3, 4) facing +y: its origin is there, its x the arena's y.
    odom = Transform.of(spec(odom_start=[3.0, 4.0, 90.0]))
    assert odom.to_arena(0.0, 0.0, 0.0) == pytest.approx((3.0, 4.0, math.pi / 2), abs=1e-12)
    assert odom.to_arena(0.75, 0.0, 0.0) == pytest.approx((3.0, 5.0, math.pi / 2), abs=1e-12)


def spec(**over: object) -> RosBodySpec:
    base = {"unit_m": SETUP.unit_m, "tick_hz": SETUP.tick_hz, "control_dt_s": DT}
    return RosBodySpec.from_config({**base, **over}, "test")


def test_a_pose_is_answered_by_a_twist_within_the_robots_limits() -> None:
    drive = RosDrive(spec(max_speed_m_s=0.08), PARAMS, (3.0, 3.0), 0.0)
    assert drive.on_pose(2.25, 2.25, 0.0, 0, "odom", 0.0) == ([], True), "no command yet: no Twist"
    assert drive.ready(0.0) and drive.pose(0.0) == (3.0, 3.0, 0.0)
    drive.command(0.1, 0.0, 0.0, 0.0)  # straight ahead
    top_m_s = 0.0
    for k in range(1, 60):
        (tw,), _ = drive.on_pose(2.25 + 0.001 * k, 2.25, 0.0, k * 30_000_000, "odom", k * 0.03)
        top_m_s = max(top_m_s, tw.linear)
        assert tw.angular == 0.0
    assert top_m_s == pytest.approx(0.08), "the robot's top speed, below the strategy's 0.1 m/s"
    drive.command(-0.1, 0.0, 2.0, 1.8)  # behind it: it turns on the spot first
    (tw,), _ = drive.on_pose(2.4, 2.25, 0.0, 61 * 30_000_000, "odom", 1.83)
    assert tw.angular != 0 and tw.linear < top_m_s
    turns = [drive.on_pose(2.4, 2.25, 0.0, k * 30_000_000, "odom", k * 0.03)[0][0].angular
             for k in range(62, 90)]  # fmt: skip
    assert max(abs(w) for w in turns) == pytest.approx(math.radians(SETUP.turn_rate_deg_s))
    (tw,) = drive.stop()
    assert (tw.linear, tw.angular) == (0.0, 0.0)
    assert drive.on_pose(2.4, 2.25, 0.0, 91 * 30_000_000, "odom", 2.8) == ([], False), "stopped: nothing more"


def test_a_stale_pose_stops_the_robot_once_and_says_why() -> None:
    drive = RosDrive(spec(frame="map", pose_timeout_s=0.5), PARAMS, (3.0, 3.0), 0.0)
    drive.on_pose(2.0, 2.0, 0.0, 0, "map", 0.0)
    drive.command(0.05, 0.0, 0.0, 0.0)
    assert drive.watch(0.4) == []
    drive.on_pose(2.0, 2.0, 0.0, 30_000_000, "odom", 0.45)  # the wrong frame: refused
    (tw,) = drive.watch(0.51)
    assert (tw.linear, tw.angular) == (0.0, 0.0)
    assert drive.stale == "no pose on /odom for 0.5 s (1 refused in frame 'odom', not 'map')"
    assert drive.watch(0.9) == [], "once"
    twists, wake = drive.on_pose(2.0, 2.0, 0.0, 1_000_000_000, "map", 1.0)  # taken after the stop
    assert drive.stale == "" and wake and len(twists) == 1


def test_a_pose_taken_before_a_stale_stop_does_not_drive_the_robot_again() -> None:
    # A real robot, its poses stamped by its clock every 30 ms, and answered with the time between them.
    drive = RosDrive(replace(spec(pose_timeout_s=0.5), control_dt_s=None), PARAMS, (3.0, 3.0), 0.0)
    drive.command(0.1, 0.0, 0.0, 0.0)
    for k in range(11):
        twists, _ = drive.on_pose(2.0 + 0.001 * k, 2.0, 0.0, 5_000_000_000 + k * 30_000_000, "odom", k * 0.03)
        assert k == 0 or twists[0].linear > 0
    (tw,) = drive.watch(0.81)  # no pose for 0.51 s: the stop's zero
    assert (tw.linear, tw.angular) == (0.0, 0.0) and drive.stale
    # The pose after the last one, taken 30 ms after it but come only now (it waited in a queue):
    # the robot is not driven on it, and stays stopped on the zero.
    assert drive.on_pose(2.011, 2.0, 0.0, 5_330_000_000, "odom", 0.85) == ([], False)
    assert drive.stale and drive.refused == {"taken before the stale stop": 1}
    assert drive.watch(0.9) == [] and drive.pose(0.9)[0] == pytest.approx(2.011 / SETUP.unit_m)
    # Nor on one taken just before the stop (5.81 s by the robot's clock); one taken after it
    # drives again.
    assert drive.on_pose(2.011, 2.0, 0.0, 5_800_000_000, "odom", 0.95) == ([], False)
    (tw,), wake = drive.on_pose(2.011, 2.0, 0.0, 5_950_000_000, "odom", 0.96)
    assert tw.linear > 0 and wake and drive.stale == ""


def test_without_stamps_that_advance_a_pose_that_arrives_after_a_stale_stop_drives_again() -> None:
    drive = RosDrive(spec(pose_timeout_s=0.5), PARAMS, (3.0, 3.0), 0.0)
    drive.command(0.1, 0.0, 0.0, 0.0)
    for k in range(3):
        drive.on_pose(2.0, 2.0, 0.0, 0, "odom", k * 0.03)  # a robot that leaves its stamps zero
    assert len(drive.watch(0.7)) == 1 and drive.stale
    (tw,), wake = drive.on_pose(2.0, 2.0, 0.0, 0, "odom", 0.8)
    assert tw.linear > 0 and wake and drive.stale == ""


def test_in_sim_time_a_command_drives_the_robot_one_tick_and_no_further() -> None:
    sim = spec(sim_time=True)
    drive = RosDrive(sim, PARAMS, (3.0, 3.0), 0.0)
    tick_ns, step_ns = 750_000_000, 30_000_000
    assert drive.on_pose(2.25, 2.25, 0.0, 0, "odom", 0.0) == ([], True), "held: no command for time 0 yet"
    assert drive.ready(0.0) and not drive.ready(0.75)
    (tw,) = drive.command(0.1, 0.0, 0.0, 5.0)  # answers the held pose, long after it came
    assert tw.stamp_ns == 0 and tw.linear > 0
    assert drive.watch(5.3) == [] and drive.stale == "", "the next pose is due from the command on"
    for k in range(1, 25):
        twists, wake = drive.on_pose(2.25, 2.25, 0.0, k * step_ns, "odom", 5.0 + k * 0.03)
        assert len(twists) == 1 and not wake
    assert drive.on_pose(2.25, 2.25, 0.0, 25 * step_ns, "odom", 5.8) == ([], True), "the next tick: held"
    assert drive.on_pose(2.25, 2.25, 0.0, 25 * step_ns, "odom", 6.0) == ([], False), "sent again: ignored"
    assert drive.ready(0.75) and drive.watch(9.0) == [], "waiting for the agent is not stale"
    (tw,) = drive.command(0.0, 0.1, tick_ns / 1e9, 9.0)
    assert tw.stamp_ns == tick_ns and tw.angular > 0
    turn = drive.turn
    assert drive.watch(9.4) == [] and drive.stale == ""
    assert drive.watch(9.6) == [] and drive.stale.startswith("no pose on /odom"), "the simulator stalled"
    assert drive.turn == turn, "no Twist went: what the robot does is unchanged"


def test_a_sim_time_body_follows_the_experiments_robot() -> None:
    # A robot that does what the Twists say (the unicycle, in metres and seconds, its
    # heading read back through a quaternion), driven by the body in sim time, against
    # the experiment's body under the same commands: equal to rounding.
    start, heading = (3.0, 3.1), 0.4
    ref = DiffDriveBody(0, PARAMS, SETUP.drive_spec(), start, heading)
    drive = RosDrive(spec(sim_time=True, origin=[1.0, -0.5], yaw_deg=20.0), PARAMS, start, 0.0)
    mx, my, myaw = drive.tf.to_map(*start, heading)
    rng = np.random.default_rng(5)
    k = 0
    for t in range(40):
        vx, vy = rng.normal(0, 0.07, 2).tolist()
        ref.command(vx, vy, t / SETUP.tick_hz)
        quat = (math.sin(myaw / 2), math.cos(myaw / 2))
        twists, _ = drive.on_pose(mx, my, 2 * math.atan2(*quat), k * 30_000_000, "odom", 0.0)
        twists += drive.command(vx, vy, t / SETUP.tick_hz, 0.0)
        while True:
            (tw,) = twists
            myaw = (myaw + tw.angular * DT + math.pi) % (2 * math.pi) - math.pi
            mx, my = mx + tw.linear * DT * math.cos(myaw), my + tw.linear * DT * math.sin(myaw)
            k += 1
            quat = (math.sin(myaw / 2), math.cos(myaw / 2))
            twists, held = drive.on_pose(mx, my, 2 * math.atan2(*quat), k * 30_000_000, "odom", 0.0)
            if held:
                break
        assert drive.pose(0.0) == pytest.approx(ref.pose((t + 1) / SETUP.tick_hz), abs=1e-9)
    assert ref.true_position() != start


@pytest.mark.parametrize(("over", "words"), [
    ({"wheels": 2}, "unknown field"), ({"cmd_vel": "cmd_vel"}, "cmd_vel 'cmd_vel'"),
    ({"pose_type": "gps"}, "pose_type='gps'"), ({"origin": [1.0]}, "origin"),
    ({"sim_time": True, "control_dt_s": None}, "sim_time needs control_dt_s"),
    ({"stamped": "yes"}, "stamped='yes' is not a bool"), ({"unit_m": 0}, "unit_m=0.0 must be > 0"),
    ({"domain": 1.5}, "domain=1.5 is not a int"), ({"max_speed_m_s": -1}, "max_speed_m_s"),
    ({"odom_start": [1.0, 2.0]}, "odom_start"), ({"odom_start": [1.0, 2.0, 0.0], "yaw_deg": 5.0}, "not both"),
])  # fmt: skip
def test_a_bad_configuration_is_refused_in_words(over: dict[str, object], words: str) -> None:
    config = {"control_dt_s": DT, **over}
    config = {k: v for k, v in config.items() if v is not None}
    with pytest.raises(ParamError, match=words):
        RosBodySpec.from_config(config, "test")


def test_the_turtlebot_deployment_files_are_accepted() -> None:
    # deploy/launch/turtlebots.toml and the body it names (docs/hardware.md's step by step)
    from pathlib import Path

    from zswarm.body import plugin, start_of
    from zswarm.launch.node import check_flags
    from zswarm.launch.plan import load

    root = Path(__file__).resolve().parents[2]
    plan = load(root / "deploy/launch/turtlebots.toml")
    check_flags(plan)
    params = plan.params
    assert [p.agent_id for p in plan.processes if p.kind == "agent"] == list(range(params.n_agents))
    starts = set()
    for i in range(params.n_agents):
        config, source = plugin.load_config(str(root / "deploy/robots/turtlebot3.toml"), i)
        setup = plugin.BodySetup(i, params, start_of(i, params), config, source)
        plugin.check("ros2", setup)
        body = RosBodySpec.from_config(config, source, i)
        assert body.tick_hz == 4 / 3 and body.stamped and body.odom_start
        x, y, _ = Transform.of(body).to_arena(0.0, 0.0, 0.0)
        assert 0 < x < params.arena and 0 < y < params.arena, "each robot starts inside the arena"
        starts.add((round(x, 3), round(y, 3)))
    assert len(starts) == params.n_agents, "each on a spot of its own"


class FakeNode:
    """A RosNode that keeps what the body publishes (no Zenoh)."""

    def __init__(self, *_: object) -> None:
        self.sent: list[bytes] = []
        self.on_pose: Callable[[bytes, bytes | None], None] | None = None

    def publisher(self, *_: object) -> FakeNode:
        return self

    def put(self, payload: bytes) -> None:
        self.sent.append(payload)

    def subscription(self, _topic: str, _type: str, callback: Callable[[bytes, bytes | None], None]) -> None:
        self.on_pose = callback

    def close(self) -> None:
        pass


class SteppedLock:
    """The body's lock, which runs `then` (once, in the thread that armed it) just after a release:
    another thread's turn at exactly that point."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.then: Callable[[], object] | None = None
        self.thread: threading.Thread | None = None

    def __enter__(self) -> None:
        self.lock.acquire()

    def __exit__(self, *_: object) -> None:
        self.lock.release()
        then, self.then = self.then, None
        if then is not None and threading.current_thread() is self.thread:
            then()
        elif then is not None:
            self.then = then


def test_a_stop_between_a_poses_answer_and_its_sending_still_goes_out_last(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from zswarm.body.ros2 import RosBody
    from zswarm.rmw import types

    monkeypatch.setattr("zswarm.rmw.node.RosNode", FakeNode)
    body = RosBody(BodySetup(0, PARAMS, (3.0, 3.0)), spec(pose_timeout_s=60.0), None, own_session=False)
    lock = body._lock = SteppedLock()  # type: ignore[assignment]
    node = body.node
    assert isinstance(node, FakeNode) and node.on_pose is not None

    def odometry(k: int) -> bytes:
        pose = types.new("geometry_msgs/msg/PoseWithCovariance", pose=types.pose(2.0 + 0.001 * k, 2.0, 0.0))
        return types.encode(
            "nav_msgs/msg/Odometry",
            types.new("nav_msgs/msg/Odometry", header=types.header(k * 30_000_000, "odom"), pose=pose),
        )

    node.on_pose(odometry(0), None)
    body.command(0.1, 0.0, 0.0)
    node.on_pose(odometry(1), None)
    # The agent stops the body (SIGTERM) just as Zenoh's thread has its answer to the next pose.
    lock.thread, lock.then = threading.current_thread(), body.stop
    node.on_pose(odometry(2), None)
    body.close()
    sent = [types.decode("geometry_msgs/msg/Twist", raw) for raw in node.sent]
    assert [tw.linear.x > 0 for tw in sent] == [True, True, False], "two answers, then the stop"
    assert (sent[-1].linear.x, sent[-1].angular.z) == (0.0, 0.0)
