"""Bodies and hardware mode without processes: the holonomic and diff-drive
bodies, the geofence, the pilot's stale stop and shutdown with a fake clock,
the world's hardware mode, and the in-memory swarm in hardware mode against
the simulator and the in-process robot experiment."""

from __future__ import annotations

import math
import pickle
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from zswarm import wire
from zswarm.body import make_body
from zswarm.body.diffdrive import DiffDriveBody, DriveSpec, DriveState, Limits, drive_substep
from zswarm.body.holonomic import HolonomicBody
from zswarm.body.safety import Geofence
from zswarm.core.agents import move
from zswarm.core.state import initial_world
from zswarm.net.pilot import POSE_PERIOD, Pilot
from zswarm.net.transport import LOG
from zswarm.net.world_logic import WorldLogic
from zswarm.params import ParamError, Params
from zswarm.repro.robot_processes import load_plan
from zswarm.repro.robots import RobotSetup, robot_seed, run_robots, target_start
from zswarm.sim import engine
from zswarm.testing import HardwareMemorySwarm

ROOT = Path(__file__).resolve().parents[2]
SETUP = RobotSetup()
ROBOT = SETUP.params(memory=True, seed=1)
SPEC = SETUP.drive_spec()
KEYS = wire.Keys("b")


def body_at(x: float, y: float, heading: float, spec: DriveSpec = SPEC) -> DiffDriveBody:
    return DiffDriveBody(0, ROBOT, spec, (x, y), heading)


def tick(t: int) -> float:
    return t / SPEC.tick_hz


# ------------------------------------------------------------------ bodies


def test_the_holonomic_body_moves_as_the_world_moves_an_agent() -> None:
    p = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0})
    b = HolonomicBody(p, (0.2, 4.0))
    b.command(-0.1, 0.05, 0.0)
    want = move(np.array([[0.2, 4.0]]), np.array([[-0.1, 0.05]]), p)[0]
    assert b.pose(0.0)[:2] == (want[0], want[1]) and want[0] == p.radius / 2  # the wall clamp
    assert b.pose(0.0)[2] == pytest.approx(math.atan2(0.05, -0.1))
    b.stop()
    assert b.pose(99.0)[:2] == (want[0], want[1])  # it moves only when commanded


def test_a_diff_drive_body_follows_the_experiment_model_row_for_row() -> None:
    quiet = replace(SPEC, position_noise_m=0.0)
    b = body_at(3.0, 3.0, 0.5, quiet)
    state = DriveState(np.array([[3.0, 3.0]]), np.array([0.5]), np.zeros(1), np.zeros(1))
    lim = Limits.of(SETUP, ROBOT)
    cmds = [(0.1, 0.0), (0.0, -0.08), (-0.05, 0.05)]
    wheels = np.zeros((1, 2))
    for t, c in enumerate(cmds):
        b.command(*c, tick(t))
        for s in range(SPEC.substeps):
            if s == 1:  # the default latency is one substep
                wheels = np.array([c])
            state = drive_substep(state, wheels, lim)
        assert b.pose(tick(t + 1)) == (state.x[0, 0], state.x[0, 1], state.heading[0])


def test_a_diff_drive_body_keeps_its_limits_and_never_moves_sideways() -> None:
    lim = Limits.of(SPEC, ROBOT)
    b = body_at(3.0, 3.0, 0.0, replace(SPEC, position_noise_m=0.0))
    last = b.state
    rng = np.random.default_rng(2)  # a local generator, never the global one
    for t in range(40):
        vx, vy = rng.normal(0, 0.07, 2).tolist()
        b.command(vx, vy, tick(t))
        b.pose(tick(t + 1))
        st = b.state
        assert abs(st.turn[0]) <= lim.omega_max + 1e-12 and st.speed[0] <= lim.v_max + 1e-12
        moved = st.x[0] - last.x[0]
        assert abs(moved[0] * math.sin(st.heading[0]) - moved[1] * math.cos(st.heading[0])) < 0.02
        last = st


def test_a_diff_drive_command_reaches_the_wheels_after_the_latency() -> None:
    slow = replace(SPEC, latency_s=0.3, position_noise_m=0.0)  # ten substeps of 0.03 s
    b = body_at(3.0, 3.0, 0.0, slow)
    b.command(0.1, 0.0, 0.0)
    assert b.pose(0.27)[:2] == (3.0, 3.0)  # nine substeps: not yet
    b.pose(0.36)
    assert b.true_position()[0] > 3.0


def test_a_stopped_diff_drive_body_brakes_at_once_within_its_limit() -> None:
    b = body_at(3.0, 3.0, 0.0, replace(SPEC, position_noise_m=0.0))
    for t in range(4):
        b.command(0.1, 0.0, tick(t))
    b.pose(tick(4))
    v0 = b.state.speed[0]
    assert v0 > 0
    b.stop()
    b.pose(tick(4) + 1 / (SPEC.tick_hz * SPEC.substeps))
    assert b.state.speed[0] == pytest.approx(
        max(0.0, v0 - Limits.of(SPEC, ROBOT).accel * (1 / SPEC.substeps))
    )
    b.pose(tick(6))
    x = b.true_position()
    b.pose(tick(9))
    assert b.true_position() == x and b.state.speed[0] == 0.0


def test_diff_drive_localisation_noise_is_seeded_per_tick() -> None:
    a, c = body_at(3.0, 3.0, 0.0), body_at(3.0, 3.0, 0.0)
    other = DiffDriveBody(0, SETUP.params(True, 2), SPEC, (3.0, 3.0), 0.0)
    assert a.pose(tick(2)) == c.pose(tick(2)) != other.pose(tick(2))
    assert a.pose(tick(2)) != a.pose(tick(3))
    assert a.true_position() == (3.0, 3.0)
    sd = SPEC.position_noise_m / SPEC.unit_m
    state = pickle.dumps(np.random.get_state())
    errs = np.array([a.pose(tick(t))[:2] for t in range(3, 400)]) - 3.0
    assert pickle.dumps(np.random.get_state()) == state  # global state untouched
    assert np.std(errs) == pytest.approx(sd, rel=0.1) and abs(np.mean(errs)) < 0.1 * sd


def test_bad_body_figures_are_refused_by_name() -> None:
    with pytest.raises(ParamError, match="substeps"):
        DriveSpec.from_dict({"substeps": 2.5})
    with pytest.raises(ParamError, match="wheels"):
        DriveSpec.from_dict({"wheels": 2})
    with pytest.raises(ParamError, match="latency_s"):
        DriveSpec(latency_s=-1.0)
    with pytest.raises(ParamError, match="geofence"):
        Geofence(5.0, 2.5)
    with pytest.raises(ValueError, match="body 'legs'"):
        make_body("legs", 0, ROBOT)


# --------------------------------------------------------------- safety


def test_the_geofence_turns_a_body_back_toward_the_nearest_point_inside() -> None:
    g = Geofence(10.0, 1.0)
    assert g.inside(1.0, 9.0) and not g.inside(0.5, 5.0)
    vx, vy = g.back(0.5, 5.0, 0.1)
    assert (vx, vy) == (0.1, 0.0)
    vx, vy = g.back(0.95, 10.5, 0.1)  # close: not beyond the fence
    assert math.hypot(vx, vy) == pytest.approx(0.1)
    assert g.back(0.99, 5.0, 0.1) == pytest.approx((0.01, 0.0))


class FakeBody:
    def __init__(self, x: float, y: float) -> None:
        self.x, self.y = x, y
        self.calls: list[tuple[str, float, float]] = []

    def pose(self, now: float) -> tuple[float, float, float]:
        return self.x, self.y, 0.0

    def command(self, vx: float, vy: float, now: float) -> None:
        self.calls.append(("command", vx, vy))

    def stop(self) -> None:
        self.calls.append(("stop", 0.0, 0.0))


P = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0})


def test_a_body_outside_the_geofence_gets_the_way_back_not_the_strategy() -> None:
    body = FakeBody(0.2, 4.0)
    pilot = Pilot(0, P, KEYS, body, 0.0, fence=Geofence(P.arena, 0.5))
    x, _ = pilot.pose_for(0, True, 0.0)
    assert x == (0.2, 4.0)
    out = pilot.command(wire.Cmd(0, 0, (-0.1, 0.0), False), 0.0)
    assert body.calls == [("command", pytest.approx(0.1), 0.0)]
    assert any(k == LOG and "outside the geofence" in m.encode().decode() for k, m in out)
    body.x = 3.0
    pilot.pose_for(1, True, 0.1)
    out = pilot.command(wire.Cmd(1, 0, (-0.1, 0.0), True), 0.1)
    assert body.calls[-1] == ("command", -0.1, 0.0)
    pose = out[-1][1]
    assert isinstance(pose, wire.Pose) and (pose.t, pose.s, pose.v, pose.stopped) == (
        2,
        True,
        (-0.1, 0.0),
        False,
    )


def test_the_body_stops_when_obs_are_stale_and_drives_again_when_they_come() -> None:
    body = FakeBody(3.0, 3.0)
    pilot = Pilot(0, P, KEYS, body, 0.0, stale_s=1.0)
    assert pilot.wake_at(True) == 0.0  # the first pose report at once
    assert [k for k, _ in pilot.on_time(0.0, True, 0)] == [KEYS.pose(0)]
    pilot.pose_for(0, True, 0.1)
    pilot.command(wire.Cmd(0, 0, (0.1, 0.0), False), 0.1)
    assert pilot.wake_at(True) == pytest.approx(0.1 + POSE_PERIOD)
    assert not any(c[0] == "stop" for c in body.calls)
    assert pilot.on_time(1.0, True, 1)[-1][0] == KEYS.pose(0)  # a waiting report, not stale yet
    out = pilot.on_time(1.1, True, 1)
    assert body.calls[-1][0] == "stop" and pilot.halted == "stale"
    report = out[-1][1]
    assert isinstance(report, wire.Pose) and report.stopped and report.v == (0.0, 0.0)
    pilot.command(wire.Cmd(1, 0, (0.1, 0.0), False), 1.2)  # a late decision does not drive a stopped body
    assert body.calls[-1][0] == "stop"
    _, note = pilot.pose_for(1, True, 1.3)
    assert pilot.halted == "" and "driving the body again" in note[0][1].encode().decode()
    pilot.command(wire.Cmd(1, 0, (0.1, 0.0), False), 1.3)
    assert body.calls[-1] == ("command", 0.1, 0.0)


def test_shutdown_stops_the_body_and_says_so_last() -> None:
    body = FakeBody(3.0, 3.0)
    pilot = Pilot(0, P, KEYS, body, 0.0)
    pilot.pose_for(0, True, 0.0)
    pilot.command(wire.Cmd(0, 0, (0.1, 0.0), False), 0.0)
    out = pilot.shutdown()
    assert body.calls[-1][0] == "stop"
    final = out[-1][1]
    assert isinstance(final, wire.Pose) and final.stopped and final.v == (0.0, 0.0) and final.t == 1
    assert wire.decode_pose(final.encode(), 0, P.arena, P.n_agents) == final


def test_a_pose_is_refused_by_name_when_it_is_wrong() -> None:
    good = wire.Pose(3, 1, (2.0, 2.0), 0.5, (0.1, 0.0), True, False)
    assert wire.decode_pose(good.encode(), 1, 8.0, 3) == good
    with pytest.raises(wire.WireError, match="id"):
        wire.decode_pose(good.encode(), 2, 8.0, 3)
    with pytest.raises(wire.WireError, match="arena"):
        wire.decode_pose(replace(good, x=(9.0, 2.0)).encode(), 1, 8.0, 3)
    with pytest.raises(wire.WireError, match="nonfinite"):
        wire.decode_pose(replace(good, heading=math.nan).encode(), 1, 8.0, 3)
    with pytest.raises(wire.WireError, match="kind"):
        wire.decode_pose(wire.Cmd(3, 1, (0.1, 0.0), True).encode(), 1, 8.0, 3)


# ------------------------------------------------------- world, swarm


def test_the_hardware_world_takes_poses_and_moves_only_the_targets() -> None:
    w = WorldLogic(P, KEYS, 0.0, hardware=True, targets_at=[(4.0, 4.0)])
    for i in range(3):
        w.on_alive(KEYS.agent_alive(i), True, 0.0)
    assert not w.ready_to_start()  # no pose yet: not in the arena
    for i in range(3):
        w.on_pose(KEYS.pose(i), wire.Pose(0, i, (1.0 + i, 2.0), 0.0, (0.0, 0.0), False, False).encode(), 0.0)
    out = w.on_time(0.0)
    obs = [m for k, m in out if isinstance(m, wire.Obs)]
    assert [o.x for o in obs] == [(1.0, 2.0), (2.0, 2.0), (3.0, 2.0)]
    for i in range(3):  # the poses after the decision, which no command could give
        w.on_pose(
            KEYS.pose(i), wire.Pose(1, i, (1.5, 6.0 + i * 0.01), 0.0, (9.0, 9.0), i == 0, False).encode(), 0.0
        )
    out = w.on_time(0.0)
    tick = w.unsent if w.unsent is not None else next(m for _, m in out if isinstance(m, wire.Tick))
    assert tick.x == (1.5, 6.0, 1.5, 6.01, 1.5, 6.02) and tick.s == (True, False, False)
    assert w.late_cmds == 0 and w.drops.total() == 0
    with pytest.raises(ValueError, match="hardware"):
        WorldLogic(P, KEYS, 0.0, targets_at=[(4.0, 4.0)])


PARITY = Params.from_dict(
    {"n_agents": 10, "k": 5, "memory": 20, "arena": 8.0, "policy": "evasive", "steps": 300, "seed": 5}
)


@pytest.mark.parametrize("hub", [False, True], ids=["direct", "hub"])
def test_hardware_mode_with_holonomic_bodies_is_the_simulator_bit_for_bit(hub: bool) -> None:
    p = PARITY
    ref = engine.run(initial_world(p), p, p.steps, record=True)
    assert ref.trace is not None and ref.covered > 0 and ref.engaged > 0
    sw = HardwareMemorySwarm(p, hub=hub)
    sw.run()
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(p.steps))
    for r in tk:
        assert r["late"] == [] and np.array_equal(np.array(r["x"]), ref.trace.x[r["t"]]), r["t"]
    s = sw.world.summary()
    assert (s["covered"], s["engaged"], s["dropped"]) == (ref.covered, ref.engaged, {})
    assert sw.clock.now == 0.0


def test_hardware_mode_with_diff_drive_bodies_is_the_robot_experiment_bit_for_bit() -> None:
    setup = replace(SETUP, duration_s=45.0)
    tracked = []
    for memory in (True, False):
        seed = robot_seed(5, 0)  # paired: one seed; both conditions find the target within 45 s
        p = setup.params(memory, seed)
        ref = run_robots(setup, memory, seed, record=True)
        y0 = target_start(setup, p, initial_world(p).agents.x)
        sw = HardwareMemorySwarm(
            p, hub=False, body="diffdrive", spec=setup.drive_spec(), targets_at=[tuple(y0)]
        )
        sw.run()
        s = sw.world.summary()
        assert ref.path_x is not None
        assert (s["xi"], s["theta"]) == (ref.tracking, ref.engagement)
        tracked.append(ref.tracking)
        true = np.array([sw.bodies[i].true_position() for i in range(p.n_agents)])  # type: ignore[attr-defined]
        assert np.array_equal(true * setup.unit_m, ref.path_x[-1])
    assert min(tracked) > 0, "too quiet to compare"


def test_the_launch_file_loads_and_a_bad_one_is_refused(tmp_path: Path) -> None:
    plan = load_plan(ROOT / "deploy/examples/robots-hardware.toml")
    assert plan.setup.runs == 10 and plan.setup.n_robots == 6 and plan.setup == RobotSetup()
    short = load_plan(ROOT / "deploy/examples/robots-hardware.toml", runs=1, duration_s=15.0)
    assert (short.setup.runs, short.setup.duration_s) == (1, 15.0)
    bad = tmp_path / "bad.toml"
    bad.write_text("[setup]\nwheels = 3\n")
    with pytest.raises(ParamError, match="wheels"):
        load_plan(bad)
