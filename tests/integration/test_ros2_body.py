"""Agents that drive ROS 2 robots (`zswarm agent --body ros2`) over real processes and real Zenoh.

The robots are the stand-in of tests/ros2_robot.py, which shares no code
with zswarm: a differential drive on rmw_zenoh's documented keys and
rosbags' CDR. Six of them in sim time, each driven by its agent, with the
world as the virtual-target server in lockstep, track the target as the
in-process robot experiment does for the same seed; in real time, a robot
whose odometry stops is stopped by its agent, and an agent ended by SIGTERM
stops its robot with a zero Twist before it leaves.
"""

from __future__ import annotations

import json
import math
import re
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from zswarm.body.diffdrive import start_heading
from zswarm.core.state import initial_world
from zswarm.params import toml_text
from zswarm.repro import robots
from zswarm.repro.robots import RobotSetup

from .conftest import ROOT, Procs, Router, read_jsonl, ticks, wait_for, zenoh_conf, zswarm_cmd

pytestmark = pytest.mark.integration
pytest.importorskip("rosbags.typesys")
pytest.importorskip("xxhash")

STAND_IN = ROOT / "tests" / "ros2_robot.py"
ORIGIN, YAW_DEG = (1.5, -2.0), 30.0  # where the arena lies in the robots' map frame


def to_map(x: float, y: float, heading: float, unit_m: float) -> tuple[float, float, float]:
    """Arena units to the map frame, written here again (the body's own is under test)."""
    c, s = math.cos(math.radians(YAW_DEG)), math.sin(math.radians(YAW_DEG))
    u, v = x * unit_m, y * unit_m
    return ORIGIN[0] + c * u - s * v, ORIGIN[1] + s * u + c * v, heading + math.radians(YAW_DEG)


def body_toml(setup: RobotSetup, *, sim: bool, stamped: tuple[int, ...]) -> str:
    lines = [
        'cmd_vel = "/robot{id}/cmd_vel"', 'pose_topic = "/robot{id}/odom"', 'frame = "map"',
        f"origin = [{ORIGIN[0]!r}, {ORIGIN[1]!r}]", f"yaw_deg = {YAW_DEG!r}", f"unit_m = {setup.unit_m!r}",
        f"tick_hz = {setup.tick_hz!r}", f"max_speed_m_s = {setup.robot_speed!r}",
        f"max_turn_rate_deg_s = {setup.turn_rate_deg_s!r}", f"accel_m_s2 = {setup.accel_m_s2!r}",
        f"turn_accel_rad_s2 = {setup.turn_accel_rad_s2!r}",
    ]  # fmt: skip
    if sim:
        lines += ["sim_time = true", f"control_dt_s = {1 / (setup.tick_hz * setup.substeps)!r}"]
    for i in stamped:
        lines += [f"[agents.{i}]", "stamped = true"]
    return "\n".join(lines) + "\n"


def start_robots(procs: Procs, router: Router, setup: RobotSetup, seed: int, clock: list[str],
                 stamped: tuple[int, ...]) -> None:  # fmt: skip
    params = setup.params(memory=True, seed=seed)
    x0 = initial_world(params).agents.x
    h0 = start_heading(seed, np.arange(params.n_agents))
    margin, side = params.radius / 2 * setup.unit_m, params.arena * setup.unit_m
    pen = f"{ORIGIN[0]!r},{ORIGIN[1]!r},{YAW_DEG!r},{margin!r},{side - margin!r}"
    for i in range(params.n_agents):
        mx, my, myaw = to_map(float(x0[i, 0]), float(x0[i, 1]), float(h0[i]), setup.unit_m)
        argv = [sys.executable, str(STAND_IN), "--connect", router.endpoint, "--node", f"robot{i}",
                "--cmd-vel", f"/robot{i}/cmd_vel", "--odom", f"/robot{i}/odom", "--frame", "map",
                "--x", repr(mx), "--y", repr(my), "--yaw", repr(myaw), "--pen", pen, *clock,
                *(["--stamped"] if i in stamped else [])]  # fmt: skip
        procs.start(f"robot{i}", argv)
    for i in range(params.n_agents):
        wait_for(lambda i=i: robot_log(procs, i, "ready"), 30, f"robot {i} ready")  # type: ignore[misc]


def start_agents(procs: Procs, n: int, body: Path, stale_s: str, common: list[str]) -> None:
    for i in range(n):
        procs.start(f"agent{i}", zswarm_cmd("agent", "--id", str(i), "--body", "ros2", "--body-config",
                                            str(body), "--stale-s", stale_s, *common))  # fmt: skip


def robot_log(procs: Procs, i: int, what: str = "") -> list[dict[str, Any]] | bool:
    path = procs.dir / f"robot{i}.out"
    if not path.exists():
        return False
    lines = path.read_text().splitlines()
    if what == "ready":
        return bool(lines) and lines[0].startswith("ready ")
    return [json.loads(line) for line in lines[1:] if line.endswith("}")]


def test_six_agents_drive_six_ros_2_robots_and_track_as_the_robot_experiment(
    procs: Procs, swarm: str, router: Router, tmp_path: Path
) -> None:
    # No latency or jitter of the experiment's own: the stand-ins are the robots.
    setup = replace(RobotSetup(), runs=1, duration_s=45.0, latency_s=0.0, position_noise_m=0.0)
    seed = robots.robot_seed(5, 0)
    params = setup.params(memory=True, seed=seed)
    config, body = tmp_path / "params.toml", tmp_path / "robot.toml"
    config.write_text(toml_text(params))
    stamped = (1, 3, 5)  # half of them take TwistStamped
    body.write_text(body_toml(setup, sim=True, stamped=stamped))
    dt = 1 / (setup.tick_hz * setup.substeps)
    start_robots(procs, router, setup, seed, ["--sync", "--dt", repr(dt)], stamped)

    y0 = robots.target_start(setup, params, initial_world(params).agents.x)
    common = ["--config", str(config), "--swarm", swarm, "--connect", router.endpoint]
    log, summary = tmp_path / "monitor.jsonl", tmp_path / "summary.json"
    procs.start("monitor", zswarm_cmd("monitor", "--log", str(log), "--quiet", "--positions", *common))
    target = f"{float(y0[0])!r},{float(y0[1])!r}"
    procs.start("world", zswarm_cmd("world", "--hardware", "--target-at", target, "--wait-monitor",
                                    "--deadline", "20", "--summary", str(summary), *common))  # fmt: skip
    start_agents(procs, params.n_agents, body, "60", common)
    with zenoh.open(zenoh_conf("client", [router.endpoint])) as session:
        graph = wait_for(lambda: agent_graph(session, params.n_agents), 30, "the agents in the ROS graph")
    assert procs.wait("world", 300) == 0, procs.log("world") + procs.log("agent0")
    got = json.loads(summary.read_text())

    ref = robots.run_robots(setup, memory=True, seed=seed, record=True)
    assert ref.tracking > 0 and ref.engagement > 0, "too quiet to compare"
    assert (got["xi"], got["theta"]) == (ref.tracking, ref.engagement)
    # Each tick's poses, as the agents reported them from their robots' odometry, are the
    # experiment's robots' (to rounding: metres, a turned frame and quaternions in between).
    assert ref.path_x is not None
    tk = ticks(read_jsonl(log))
    assert [r["t"] for r in tk] == list(range(params.steps))
    worst = 0.0
    for r in tk:
        assert r["ids"] == list(range(params.n_agents))
        want = ref.path_x[r["t"] + 1] / setup.unit_m  # the Tick of t holds Pose(t + 1)
        worst = max(worst, float(np.abs(np.array(r["x"]) - want).max()))
    assert worst < 1e-9, worst
    moved = np.abs(ref.path_x[-1] - ref.path_x[0]).max() / setup.unit_m
    assert moved > 0.5, "the robots went somewhere"
    # every Twist a robot took was for its own step: none ignored, none missing
    steps = params.steps * setup.substeps
    for i in range(params.n_agents):
        events = robot_log(procs, i)
        assert isinstance(events, list)
        assert [e["k"] for e in events if e["event"] == "cmd"][:steps] == list(range(steps))
        assert not [e for e in events if e["event"] == "ignored"]
    assert graph


TOKEN = re.compile(
    r"@ros2_lv/0/(?P<zid>[0-9a-f]+)/0/(?P<entity>\d+)/(?P<kind>NN|MP|MS)/%/%/zswarm_agent(?P<id>\d+)"
    r"(?:/(?P<topic>[^/]+)/(?P<type>[^/]+)/(?P<hash>RIHS01_[0-9a-f]{64})/(?P<qos>[^/]+))?"
)


def agent_graph(session: zenoh.Session, n: int) -> dict[int, set[tuple[str, str, str]]] | None:
    """Each agent's node and entities as the ROS 2 graph shows them (read from the tokens here)."""
    found: dict[int, set[tuple[str, str, str]]] = {}
    for reply in session.liveliness().get("@ros2_lv/**", timeout=2):
        if reply.ok is None:
            continue
        m = TOKEN.fullmatch(str(reply.ok.key_expr))
        if m:
            found.setdefault(int(m["id"]), set()).add((m["kind"], m["topic"] or "", m["type"] or ""))
    if len(found) < n:
        return None
    for i, entities in found.items():
        want = {("NN", "", ""), ("MS", f"%robot{i}%odom", "nav_msgs::msg::dds_::Odometry_")}
        twist = "geometry_msgs::msg::dds_::TwistStamped_" if i % 2 else "geometry_msgs::msg::dds_::Twist_"
        want.add(("MP", f"%robot{i}%cmd_vel", twist))
        if entities != want:
            return None
    return found


@pytest.mark.slow  # the slow set's; the default run keeps the stale stop's unit tests (test_ros2_body)
def test_a_robot_with_a_stale_pose_is_stopped_and_sigterm_stops_it_with_a_zero_twist(
    procs: Procs, swarm: str, router: Router, tmp_path: Path
) -> None:
    setup = replace(RobotSetup(), n_robots=2, k=1, tick_hz=4.0, duration_s=600.0, latency_s=0.0,
                    position_noise_m=0.0)  # fmt: skip
    params = setup.params(memory=True, seed=3)
    config, body = tmp_path / "params.toml", tmp_path / "robot.toml"
    config.write_text(toml_text(params))
    body.write_text(body_toml(setup, sim=False, stamped=(1,)))
    start_robots(procs, router, setup, 3, ["--rate", "30"], (1,))
    common = ["--config", str(config), "--swarm", swarm, "--connect", router.endpoint]
    procs.start("world", zswarm_cmd("world", "--hardware", "--rate", "4", *common))
    start_agents(procs, 2, body, "5", common)

    def cmds(i: int, after: int = 0) -> list[dict[str, Any]]:
        log = robot_log(procs, i)
        assert isinstance(log, list)
        return [e for e in log[after:] if e["event"] == "cmd"]

    def driving(i: int, after: int = 0) -> bool:
        return any(e["v"] > 0 for e in cmds(i, after))

    wait_for(lambda: driving(0) and driving(1), 60, "both robots driving")

    # Robot 0's odometry stops: its agent stops it (a zero Twist) and says why.
    def said(text: str) -> int:
        return procs.log("agent0").count(text)

    def past_zero(i: int, after: int) -> int:
        """Where robot i's log goes on after its first zero Twist past `after` (0: none yet)."""
        log = robot_log(procs, i)
        assert isinstance(log, list)
        zeros = [k for k, e in enumerate(log[after:], after) if e["event"] == "cmd" and e["v"] == e["w"] == 0]
        return zeros[0] + 1 if zeros else 0

    stale, again = "body stopped: no pose on /robot0/odom for 0.5 s", "body: driving again"
    stops, drives = said(stale), said(again)
    procs.kill("robot0", signal.SIGUSR1)
    muted_at = len(robot_log(procs, 0))  # type: ignore[arg-type]
    wait_for(lambda: said(stale) > stops, 20, "a stale-pose stop")
    zero = wait_for(lambda: past_zero(0, muted_at), 10, "a zero")
    time.sleep(1.0)  # still muted: a second of the robot listening after the stop
    assert all((e["v"], e["w"]) == (0.0, 0.0) for e in cmds(0, zero)), "nothing but zero while stale"
    assert said(again) == drives, "no pose came: not driving again"
    stopped_at = len(robot_log(procs, 0))  # type: ignore[arg-type]
    procs.kill("robot0", signal.SIGUSR1)  # odometry again: it drives again
    wait_for(lambda: said(again) > drives, 20, "driving again")
    wait_for(lambda: driving(0, stopped_at), 20, "robot 0 moving again")

    # SIGTERM: agent 1 stops its robot first, then leaves.
    before = len(robot_log(procs, 1))  # type: ignore[arg-type]
    procs.kill("agent1", signal.SIGTERM)
    assert procs.wait("agent1", 10) == 128 + signal.SIGTERM
    text = procs.log("agent1")
    assert text.index("stopping: body stopped") < text.index("stopped after")
    # The zero may reach the robot after Twists that answered its poses before the stop; none may
    # follow it. The robot, ended, says what it drives with last.
    zero = wait_for(lambda: past_zero(1, before), 10, "robot 1's zero Twist")
    time.sleep(0.3)
    procs.kill("robot1", signal.SIGTERM)
    assert procs.wait("robot1", 10) == 0
    log = robot_log(procs, 1)
    assert isinstance(log, list) and log[-1]["event"] == "end"
    assert all((e["v"], e["w"]) == (0.0, 0.0) for e in cmds(1, zero)), cmds(1, before)
    assert (log[-1]["v"], log[-1]["w"]) == (0.0, 0.0), log[-3:]
