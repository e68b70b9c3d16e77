"""The robot model (loop latency, body limits, localisation jitter, target start) and its experiment."""

from __future__ import annotations

import math
import pickle
from dataclasses import replace

import numpy as np
import pytest

from zswarm.body.diffdrive import command_course, drive_substep
from zswarm.body.diffdrive_compiled import drive_substeps
from zswarm.params import ParamError
from zswarm.repro import command
from zswarm.repro.robots import (
    Body,
    CommandLine,
    Limits,
    RobotSetup,
    experiment,
    report_jitter,
    report_positions,
    robot_seed,
    run_robots,
    target_start,
)
from zswarm.repro.stats import paired_t_test

SETUP = RobotSetup()
PARAMS = SETUP.params(memory=True, seed=1)
LIM = Limits.of(SETUP, PARAMS)


def test_units_map_the_paper_onto_the_simulator_step() -> None:
    # At 4/3 Hz a tick is 0.75 s: 0.1 m/s is 0.1 rho per tick and 15 s is 20 ticks.
    assert PARAMS.v_agent == pytest.approx(0.1)
    assert PARAMS.v_target == pytest.approx(0.05)
    assert PARAMS.memory == 20
    assert PARAMS.steps == 160
    assert PARAMS.radius == pytest.approx(1.0)
    assert PARAMS.arena == pytest.approx(5.0 / 0.75)
    assert SETUP.params(memory=False, seed=1).memory == 0
    # Spinning on the spot at 0.1 m/s with a 0.16 m track: 1.25 rad/s.
    assert math.radians(SETUP.turn_rate_deg_s) == pytest.approx(1.25)


def rest(x: float, y: float, heading: float) -> Body:
    return Body(np.array([[x, y]]), np.array([heading]), np.zeros(1), np.zeros(1))


def follow(body: Body, cmd: tuple[float, float], substeps: int, lim: Limits = LIM) -> list[Body]:
    out = [body]
    for _ in range(substeps):
        out.append(drive_substep(out[-1], np.array([cmd]), lim))
    return out


def test_the_loop_delays_a_command_by_the_set_latency() -> None:
    setup = replace(SETUP, latency_s=0.3)  # 0.3 s at 0.03 s per substep: 10 substeps
    delay = setup.delay_substeps()
    assert delay == 10
    line = CommandLine(1, setup.substeps, delay)
    go = np.array([[0.1, 0.0]])
    line.issue(go)  # tick 0
    assert all(not line.active(j).any() for j in range(delay))
    assert np.array_equal(line.active(delay), go)
    line.issue(np.zeros((1, 2)))  # tick 1: the stop reaches the wheels D substeps into tick 1
    assert np.array_equal(line.active(setup.substeps + delay - 1), go)
    assert not line.active(setup.substeps + delay).any()
    # And in a whole run: the robots stand still until the first command arrives.
    run = run_robots(replace(setup, latency_s=0.75 * 3), True, 5, record=True)
    assert run.path_x is not None
    assert np.array_equal(run.path_x[0], run.path_x[3])  # three ticks of latency: no motion
    assert not np.array_equal(run.path_x[3], run.path_x[4])


def test_the_spans_of_the_loop_are_its_active_commands_substep_by_substep() -> None:
    rng = np.random.default_rng(11)
    for substeps, delay in [(25, 1), (25, 0), (25, 25), (25, 67), (4, 9), (1, 3)]:
        line = CommandLine(2, substeps, delay)
        for t in range(6):
            line.issue(rng.normal(0.0, 0.05, (2, 2)))
            first = t * substeps
            unrolled = [course for course, count in line.spans(first, substeps) for _ in range(count)]
            assert len(unrolled) == substeps
            for j, course in enumerate(unrolled):
                want = command_course(line.active(first + j))
                assert all(np.array_equal(a, b) for a, b in zip(course, want, strict=True))
    empty = CommandLine(1, 25, 5).spans(0, 60)  # nothing issued: no command all along
    assert sum(n for _, n in empty) == 60 and all(not s.any() for (s, _), _ in empty)


def test_the_compiled_body_is_drive_substep_bit_for_bit() -> None:
    # Random bodies and commands, with the cases that take other branches:
    # zero commands, commands along the heading or against it, robots at the walls.
    rng = np.random.default_rng(7)
    n = 64
    hi = LIM.arena - LIM.margin
    for trial in range(40):
        x = rng.uniform(LIM.margin - 0.05, hi + 0.05, (n, 2)).clip(LIM.margin, hi)
        heading = rng.uniform(-math.pi, math.pi, n)
        speed = rng.uniform(0.0, LIM.v_max, n) * (rng.random(n) < 0.7)
        turn = rng.uniform(-LIM.omega_max, LIM.omega_max, n) * (rng.random(n) < 0.7)
        body = Body(x, heading, speed, turn)
        cmd = rng.normal(0.0, 0.07, (n, 2))
        cmd[rng.random(n) < 0.15] = 0.0
        along = rng.random(n) < 0.1
        cmd[along] = 0.1 * np.stack([np.cos(heading[along]), np.sin(heading[along])], axis=1)
        cmd[:4] = [[-0.1, 0.0], [0.0, -1e-300], [1e-3, 0.0], [0.0, 0.0]]
        count = [1, 2, 24, 25, 67][trial % 5]
        want = body
        for _ in range(count):
            want = drive_substep(want, cmd, LIM)
        got = drive_substeps(body, command_course(cmd), count, LIM)
        for name in ("x", "heading", "speed", "turn"):
            assert getattr(got, name).tobytes() == getattr(want, name).tobytes(), (trial, name)
    assert body.x.tobytes() == x.tobytes()  # the state it was given is left alone


def test_turn_rate_and_acceleration_limits_hold() -> None:
    rng = np.random.default_rng(3)  # a local generator: never the global state
    n = 200
    body = Body(rng.uniform(1.0, 5.0, (n, 2)), rng.uniform(-math.pi, math.pi, n), np.zeros(n), np.zeros(n))
    for _ in range(300):
        cmd = rng.normal(0.0, 0.07, (n, 2))
        cmd *= np.minimum(1.0, 0.1 / np.linalg.norm(cmd, axis=1))[:, None]
        new = drive_substep(body, cmd, LIM)
        dt = LIM.dt
        assert np.all(np.abs(new.turn) <= LIM.omega_max + 1e-12)
        assert np.all(np.abs(new.turn - body.turn) <= LIM.turn_accel * dt + 1e-12)
        assert np.all(np.abs(new.speed - body.speed) <= LIM.accel * dt + 1e-12)
        assert np.all(new.speed <= LIM.v_max * (1 - np.abs(new.turn) / LIM.omega_max) + 1e-12)
        turned = np.abs((new.heading - body.heading + math.pi) % (2 * math.pi) - math.pi)
        assert np.all(turned <= LIM.omega_max * dt + 1e-12)
        moved = new.x - body.x
        # Never sideways: every displacement lies along the new heading.
        across = moved[:, 0] * np.sin(new.heading) - moved[:, 1] * np.cos(new.heading)
        assert np.all(np.abs(across) < 1e-12)
        body = new


def test_a_robot_facing_away_turns_on_the_spot_then_drives_at_most_v_a() -> None:
    path = follow(rest(3.0, 3.0, 0.0), (-0.1, 0.0), 6 * SETUP.substeps)
    start = path[0].x[0]
    # Until it faces within 90 degrees of the command it does not move.
    first = next(i for i, b in enumerate(path) if abs(b.heading[0]) > math.pi / 2)
    assert np.array_equal(path[first - 1].x[0], start)
    # Reaching the heading takes at least pi / omega_max, and then it drives straight at v_a.
    assert first * LIM.dt >= (math.pi / 2) / LIM.omega_max
    end = path[-1]
    assert abs(abs(end.heading[0]) - math.pi) < 1e-6
    assert end.speed[0] == pytest.approx(LIM.v_max)
    step = np.hypot(*(path[-1].x[0] - path[-2].x[0]))
    assert step <= LIM.v_max * LIM.dt + 1e-12


def test_zero_command_brakes_and_keeps_heading() -> None:
    moving = Body(np.array([[2.0, 2.0]]), np.array([1.0]), np.array([LIM.v_max]), np.zeros(1))
    path = follow(moving, (0.0, 0.0), SETUP.substeps)
    assert path[1].speed[0] == pytest.approx(LIM.v_max - LIM.accel * LIM.dt)
    assert path[-1].speed[0] == 0.0 and path[-1].heading[0] == 1.0


def test_walls_clamp_the_body() -> None:
    path = follow(rest(0.55, 3.0, math.pi), (-0.1, 0.0), SETUP.substeps)
    assert path[-1].x[0, 0] == pytest.approx(PARAMS.radius / 2)


def test_localisation_noise_is_seeded_reproducible_and_sized() -> None:
    x = np.full((6, 2), 3.0)
    a = report_positions(x, SETUP, 7, 4)
    assert np.array_equal(a, report_positions(x, SETUP, 7, 4))
    assert not np.array_equal(a, report_positions(x, SETUP, 8, 4))
    assert not np.array_equal(a, report_positions(x, SETUP, 7, 5))
    quiet = replace(SETUP, position_noise_m=0.0)
    assert np.array_equal(report_positions(x, quiet, 7, 4), x)
    many = np.concatenate([report_positions(x, SETUP, 7, t) - x for t in range(400)])
    sd = SETUP.position_noise_m / SETUP.unit_m
    assert np.mean(many) == pytest.approx(0.0, abs=0.1 * sd)
    assert np.std(many) == pytest.approx(sd, rel=0.1)
    state = pickle.dumps(np.random.get_state())
    report_positions(x, SETUP, 7, 4)
    assert pickle.dumps(np.random.get_state()) == state  # global state untouched


def test_a_runs_jitter_drawn_at_once_is_every_ticks_report_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    x = rng.uniform(0.5, 6.0, (6, 2))
    for seed in (0, 7, 2**40 + 3):
        table = report_jitter(SETUP, seed, 6, 300)
        assert table is not None and table.shape == (300, 6, 2)
        for t in range(300):
            assert (x + table[t]).tobytes() == report_positions(x, SETUP, seed, t).tobytes(), (seed, t)
    assert report_jitter(replace(SETUP, position_noise_m=0.0), 0, 6, 10) is None


def test_target_start_is_out_of_reach_or_at_the_set_distance() -> None:
    for seed in range(20):
        p = SETUP.params(False, seed)
        x = np.full((6, 2), p.arena / 2) + np.linspace(-0.5, 0.5, 12).reshape(6, 2)
        y = target_start(SETUP, p, x)
        assert np.all(np.hypot(*(x - y).T) > p.radius)
        assert np.all((y >= 0) & (y <= p.arena))
        at = target_start(replace(SETUP, target_start_m=1.5), p, x)
        assert np.hypot(*(at - p.arena / 2)) * SETUP.unit_m == pytest.approx(1.5)
    run = run_robots(replace(SETUP, target_start_m=2.0, duration_s=3.0), False, 2, record=True)
    assert run.target_start_m == pytest.approx(2.0)
    assert run.path_y is not None and np.hypot(*(run.path_y[0] - SETUP.arena_m / 2)) == pytest.approx(2.0)


def test_runs_are_reproducible_from_their_seed() -> None:
    a = run_robots(SETUP, True, 11, record=True)
    b = run_robots(SETUP, True, 11, record=True)
    c = run_robots(SETUP, True, 12)
    assert (a.tracking, a.engagement, a.robot_speed) == (b.tracking, b.engagement, b.robot_speed)
    assert a.path_x is not None and b.path_x is not None and np.array_equal(a.path_x, b.path_x)
    assert (a.tracking, a.engagement, a.robot_speed) != (c.tracking, c.engagement, c.robot_speed)
    assert 0.0 <= a.tracking <= 1.0
    assert a.target_speed == pytest.approx(0.05, abs=0.005)  # the evasive policy moves at v_o
    assert a.robot_speed <= SETUP.robot_speed


def test_experiment_pairs_the_conditions_by_seed() -> None:
    exp = experiment(replace(SETUP, runs=2, duration_s=15.0), base_seed=4)
    w, o = [r.seed for r in exp.with_memory], [r.seed for r in exp.without_memory]
    assert w == o == [robot_seed(4, 0), robot_seed(4, 1)] and w[0] != w[1]
    # Paired: the same target start in both conditions of a run.
    assert [r.target_start_m for r in exp.with_memory] == [r.target_start_m for r in exp.without_memory]
    assert exp.welch is not None and exp.paired is not None
    assert exp.paired == paired_t_test(exp.percent(True), exp.percent(False))
    assert exp.with_memory[0].path_x is not None and exp.with_memory[1].path_x is None


def test_sensitivity_has_the_rows_it_claims() -> None:
    small = replace(SETUP, runs=2, duration_s=6.0)
    exp, sens = command.robot_experiments(small, 0, sensitive=True, big=False, workers=1, progress=False)
    assert sens is not None and sens.rows[0][2] is exp  # the chosen setup's runs, run once
    labels = [label for label, _, _ in sens.rows]
    assert labels[0] == "chosen setup" and sens.rows[0][1] == small
    assert [st.latency_s for label, st, _ in sens.rows if label.startswith("latency")] == list(
        command.SENSITIVITY_LATENCY_S
    )
    assert [st.turn_rate_deg_s for label, st, _ in sens.rows if label.startswith("turn")] == list(
        command.SENSITIVITY_TURN_DEG_S
    )
    assert [st.target_start_m for label, st, _ in sens.rows if label.startswith("target")] == list(
        command.SENSITIVITY_START_M
    )
    assert [st.arena_m for label, st, _ in sens.rows if label.startswith("arena")] == [
        a for a in command.SENSITIVITY_ARENA_M if a != small.arena_m
    ]
    assert (
        len(sens.rows) == 1 + 3 * 4 + len([a for a in command.SENSITIVITY_ARENA_M if a != small.arena_m]) + 2
    )
    for label, st, ex in sens.rows:
        assert ex.setup == st and len(ex.with_memory) == len(ex.without_memory) == 2, label
        # Each row changes one thing from the chosen setup.
        changed = {k for k, v in st.to_dict().items() if v != small.to_dict()[k]}
        assert len(changed) <= 1, label
    _, big = command.robot_experiments(replace(small, duration_s=1.5), 0, True, True, 1, False)
    assert big is not None
    hundred = [(label, st) for label, st, _ in big.rows if st.runs == 100]
    assert hundred[0][0] == "chosen setup, 100 runs" and len(hundred) == 1 + len(command.BIG_ARENA_M)


def test_bad_setups_are_refused() -> None:
    for field, value in [
        ("turn_rate_deg_s", 0.0),
        ("substeps", 0),
        ("latency_s", -0.1),
        ("accel_m_s2", 0.0),
        ("turn_accel_rad_s2", -1.0),
        ("position_noise_m", -0.01),
        ("target_start_m", 3.0),
    ]:
        with pytest.raises(ParamError, match=field):
            RobotSetup(**{field: value})  # type: ignore[arg-type]


def test_the_strategys_lengths_follow_the_arena_and_the_target_waits_for_contact() -> None:
    p = SETUP.params(True, 0)
    # a_R,max = 12 of an arena of 25 is 0.48 L: 2.4 m in 5 m, in units of rho = 0.75 m.
    assert p.a_r_max * SETUP.unit_m == pytest.approx(0.48 * SETUP.arena_m)
    assert p.a_r_min * SETUP.unit_m == pytest.approx(2 / 25 * SETUP.arena_m)
    assert p.evasive_start == "waypoints" and p.update == "sync"
    assert replace(SETUP, length_scale="rho").params(True, 0).a_r_max == pytest.approx(12.0)
    assert replace(SETUP, target_before_contact="coast").params(True, 0).evasive_start == "coast"
    with pytest.raises(ParamError, match="may not set arena"):
        RobotSetup(options=(("arena", 3.0),))
    assert RobotSetup(options=(("evasion", "literal"),)).params(True, 0).evasion == "literal"


def test_a_run_records_its_first_contact_and_whether_the_swarm_follows() -> None:
    run = run_robots(replace(SETUP, duration_s=30.0, target_start_m=1.0), memory=True, seed=5)
    if run.first_contact >= 0:
        assert 0.0 <= run.covered_after <= 1.0
        assert run.follows == (run.covered_after >= 0.5)
        assert run.tracking <= run.covered_after + 1e-12  # covered only after the first contact
    else:
        assert math.isnan(run.covered_after) and not run.follows
