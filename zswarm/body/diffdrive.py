"""The differential-drive robot model: its sourced figures, its limits, the
delay line of its command loop, its localisation jitter, and one robot of it
as a `Body`.

The vectorised parts (`DriveState`, `Limits`, `drive_substep`, `CommandLine`,
`standard_normal`; a leading robot axis) step every robot of the in-process
robot experiment (`zswarm.repro.robots`, through the compiled twin in
`zswarm.body.diffdrive_compiled`); `DiffDriveBody` steps one robot of an
agent process with the same functions on a one-row axis. Lengths are arena
units (`unit_m` metres each), velocities units per tick, times seconds.
Every figure below is a named constant with its source; what the model does
is docs/hardware.md, "Bodies".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from zswarm.body.base import BodySetup
from zswarm.core import rng
from zswarm.core.state import F64
from zswarm.params import ParamError, Params

# rng purposes of the robot model (the core uses 1-8, the robot experiment 104-106)
ROBOT_HEADING = 101
NOISE_U1 = 102  # Box-Muller pair of the localisation noise, x and y
NOISE_U2 = 103

# The paper's robots (Kwa, Leong Kit & Bouffanais 2021, "Swarm Robotic Experiments").
RHO_M = 0.75  # the target radius, one length unit
ROBOT_SPEED_M_S = 0.10  # the robots' maximum speed
TICK_HZ = 4.0 / 3.0  # one tick of 0.75 s: 0.1 m/s is 0.1 rho per tick, the simulator's v_a

# The paper does not describe its robots' drive beyond "differential-drive"
# with a 10 cm/s top speed (its reference for the ORION unit, Kit et al. 2019,
# gives no drive figures in what we could read), so the body follows a
# well-documented robot of the same class, ROBOTIS's TurtleBot3 Burger:
# - wheel track 0.160 m (wheel joints at y = +-0.080 m in ROBOTIS's
#   turtlebot3_burger model.sdf, turtlebot3_simulations). Spinning on the spot
#   at the paper's 0.10 m/s wheel speed then turns at 2 v / b = 1.25 rad/s,
#   71.6 deg/s (the Burger's own e-Manual ratio, 2.84 rad/s at 0.22 m/s,
#   gives the same 13 rad per metre of wheel travel);
WHEEL_TRACK_M = 0.160
TURN_RATE_DEG_S = math.degrees(2 * ROBOT_SPEED_M_S / WHEEL_TRACK_M)
# - acceleration limits of ROBOTIS's Nav2 parameters for the Burger
#   (turtlebot3_navigation2/param/burger.yaml): decel_lim_x = -2.5 m/s^2 (its
#   acc_lim_x is raised to 3.0 for a simulator issue, so the braking figure is
#   taken for both ways) and acc_lim_theta = 3.2 rad/s^2.
ACCEL_M_S2 = 2.5
TURN_ACCEL_RAD_S2 = 3.2
# - localisation jitter: the Burger's laser range noise, Gaussian with
#   sd 0.01 m (model.sdf above), as the jitter of a LIDAR-aided pose report.
POSITION_NOISE_M = 0.01
# The loop from localisation through the central computer back to the
# wheels: the paper gives no figure. The Robotarium, a testbed of small
# differential-drive robots whose poses also go through a central computer
# (Pickem et al. 2017), runs that loop every 0.033 s (time_step of its
# simulator, robotarium_python_simulator/rps/robotarium_abc.py).
LATENCY_S = 0.033
# Body integration: 25 parts of a 0.75 s tick are 0.03 s, the Robotarium loop.
SUBSTEPS = 25


class DriveFigures(Protocol):
    """The physical figures a drive's limits are derived from (a `DriveSpec`
    or the robot experiment's `RobotSetup`)."""

    @property
    def unit_m(self) -> float: ...
    @property
    def tick_hz(self) -> float: ...
    @property
    def turn_rate_deg_s(self) -> float: ...
    @property
    def accel_m_s2(self) -> float: ...
    @property
    def turn_accel_rad_s2(self) -> float: ...
    @property
    def substeps(self) -> int: ...
    @property
    def latency_s(self) -> float: ...
    @property
    def position_noise_m(self) -> float: ...


@dataclass(frozen=True)
class DriveSpec:
    """One simulated differential-drive robot in physical units; defaults carry their sources above.

    Its top speed is the strategy's v_a (`Params.v_agent`, units per tick).
    """

    unit_m: float = RHO_M
    tick_hz: float = TICK_HZ
    turn_rate_deg_s: float = TURN_RATE_DEG_S
    accel_m_s2: float = ACCEL_M_S2
    turn_accel_rad_s2: float = TURN_ACCEL_RAD_S2
    latency_s: float = LATENCY_S
    substeps: int = SUBSTEPS
    position_noise_m: float = POSITION_NOISE_M

    def __post_init__(self) -> None:
        for name in ("unit_m", "tick_hz", "turn_rate_deg_s", "accel_m_s2", "turn_accel_rad_s2"):
            if not getattr(self, name) > 0:
                raise ParamError(f"diff-drive body: {name}={getattr(self, name)} must be > 0")
        for name in ("latency_s", "position_noise_m"):
            if not getattr(self, name) >= 0:
                raise ParamError(f"diff-drive body: {name}={getattr(self, name)} must be >= 0")
        if type(self.substeps) is not int or self.substeps < 1:
            raise ParamError(f"diff-drive body: substeps={self.substeps} must be an integer >= 1")

    @classmethod
    def from_dict(cls, values: dict[str, object], source: str = "diff-drive body") -> DriveSpec:
        """A spec from a table of its fields (a TOML file's, say); a clear error for a bad one."""
        known = cls.__dataclass_fields__
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ParamError(f"{source}: unknown field(s) {', '.join(unknown)}; known: {', '.join(known)}")
        clean: dict[str, float | int] = {}
        for name, v in values.items():
            want_int = name == "substeps"
            if type(v) is bool or not isinstance(v, int if want_int else (int, float)):
                raise ParamError(f"{source}: {name}={v!r} is not {'an integer' if want_int else 'a number'}")
            clean[name] = v if want_int else float(v)
        return cls(**clean)  # type: ignore[arg-type]


def delay_substeps(figures: DriveFigures) -> int:
    """The loop latency in body substeps (its resolution)."""
    return round(figures.latency_s * figures.tick_hz * figures.substeps)


def _wrap(a: F64) -> F64:
    out: F64 = (a + math.pi) % (2 * math.pi) - math.pi
    return out


@dataclass(frozen=True)
class DriveState:
    """The robots' physical state (leading robot axis), in units and ticks."""

    x: F64  # (n, 2) true positions
    heading: F64  # (n,) radians
    speed: F64  # (n,) forward speed, units per tick
    turn: F64  # (n,) turn rate, radians per tick


@dataclass(frozen=True)
class Limits:
    """The body's limits per tick (derived once from the figures and the strategy's v_a)."""

    v_max: float  # units per tick
    omega_max: float  # radians per tick
    accel: float  # units per tick^2
    turn_accel: float  # radians per tick^2
    dt: float  # one substep, in ticks
    margin: float
    arena: float

    @classmethod
    def of(cls, figures: DriveFigures, params: Params) -> Limits:
        per_tick2 = figures.tick_hz**2
        return cls(
            v_max=params.v_agent,
            omega_max=math.radians(figures.turn_rate_deg_s) / figures.tick_hz,
            accel=figures.accel_m_s2 / figures.unit_m / per_tick2,
            turn_accel=figures.turn_accel_rad_s2 / per_tick2,
            dt=1.0 / figures.substeps,
            margin=params.radius / 2,
            arena=params.arena,
        )


def command_course(v_cmd: F64) -> tuple[F64, F64]:
    """The commands' speeds and directions (radians): all a body needs of a command."""
    vx, vy = v_cmd[:, 0], v_cmd[:, 1]
    return np.sqrt(vx * vx + vy * vy), np.arctan2(vy, vx)


def drive_substep(body: DriveState, v_cmd: F64, lim: Limits) -> DriveState:
    """One substep of the bodies following their active commands within their limits.

    The robot experiment calls this millions of times on a handful of robots,
    so numpy's per-call cost dominates: clips are written as the maximum and
    minimum ufuncs they are made of (the same values), and the position
    update fills one array instead of stacking two.
    """
    dt = lim.dt
    s_cmd, want = command_course(v_cmd)
    moving = s_cmd > 0  # a zero command has no direction: brake, keep the heading
    err = np.where(moving, _wrap(want - body.heading), 0.0)
    abs_err = np.abs(err)
    # The fastest turn that can still stop on the commanded heading.
    mag = np.minimum(np.minimum(lim.omega_max, np.sqrt(2 * lim.turn_accel * abs_err)), abs_err / dt)
    turn_step = lim.turn_accel * dt
    turn = np.minimum(np.maximum(np.sign(err) * mag, body.turn - turn_step), body.turn + turn_step)
    turn = np.minimum(np.maximum(turn, -lim.omega_max), lim.omega_max)
    heading = _wrap(body.heading + turn * dt)
    aligned = np.where(moving, s_cmd * np.maximum(0.0, np.cos(_wrap(want - heading))), 0.0)
    budget = lim.v_max * (1.0 - np.abs(turn) / lim.omega_max)  # wheel speed the turn leaves
    speed_step = lim.accel * dt
    speed = np.minimum(np.maximum(aligned, body.speed - speed_step), body.speed + speed_step)
    speed = np.minimum(np.maximum(speed, 0.0), budget)
    travel = speed * dt
    x = np.empty_like(body.x)
    x[:, 0] = travel * np.cos(heading)
    x[:, 1] = travel * np.sin(heading)
    x += body.x
    np.maximum(x, lim.margin, out=x)
    np.minimum(x, lim.arena - lim.margin, out=x)
    return DriveState(x=x, heading=heading, speed=speed, turn=turn)


class CommandLine:
    """The loop's delay line: a command issued at tick t drives from substep t*S + D on.

    Before the first command arrives the robots have none (a zero command).
    """

    def __init__(self, n: int, substeps: int, delay: int) -> None:
        self.substeps, self.delay = substeps, delay
        self.issued: list[F64] = []
        self.courses: list[tuple[F64, F64]] = []  # command_course of each issued command
        self.zero = np.zeros((n, 2))
        self.zero_course = command_course(self.zero)

    def issue(self, v_cmd: F64) -> None:
        self.issued.append(v_cmd.copy())
        self.courses.append(command_course(self.issued[-1]))

    def _index(self, substep: int) -> int:
        """Which issued command is at the wheels during global substep `substep` (-1: none yet)."""
        idx = (substep - self.delay) // self.substeps
        return min(idx, len(self.issued) - 1) if idx >= 0 else -1

    def active(self, substep: int) -> F64:
        """The command at the wheels during global substep `substep`."""
        idx = self._index(substep)
        return self.issued[idx] if idx >= 0 else self.zero

    def spans(self, first: int, count: int) -> list[tuple[tuple[F64, F64], int]]:
        """Substeps `first` to `first + count - 1` as runs of one active command:
        (its command_course, the run's substeps), in order."""
        out: list[tuple[tuple[F64, F64], int]] = []
        k, end = first, first + count
        while k < end:
            idx = self._index(k)
            if idx < 0:  # none yet: until the first arrives (or to the end if none was issued)
                change = self.delay if k < self.delay else end
            elif idx < len(self.issued) - 1:
                change = (idx + 1) * self.substeps + self.delay  # the next one arrives
            else:
                change = end  # the newest drives until another is issued
            n = min(change, end) - k
            out.append((self.courses[idx] if idx >= 0 else self.zero_course, n))
            k += n
        return out


def standard_normal(seed: int, ids: object, t: object) -> F64:
    """(..., 2) independent N(0, 1) draws for robots `ids` at ticks `t`, broadcast
    together ((n, 2) for one tick); Box-Muller, counter-based."""
    u1 = rng.uniform(seed, NOISE_U1, ids, t)  # type: ignore[arg-type]
    u2 = rng.uniform(seed, NOISE_U2, ids, t)  # type: ignore[arg-type]
    r = np.sqrt(-2.0 * np.log1p(-u1))  # 1 - u1 is in (0, 1]: no log(0)
    return np.stack([r * np.cos(2 * math.pi * u2), r * np.sin(2 * math.pi * u2)], axis=-1)


def jitter(figures: DriveFigures, seed: int, ids: object, t: object) -> F64:
    """The localisation jitter (units) of robots `ids` at ticks `t`, broadcast together, (..., 2)."""
    out: F64 = standard_normal(seed, ids, t) * (figures.position_noise_m / figures.unit_m)
    return out


def jittered(x: F64, figures: DriveFigures, seed: int, ids: object, t: int) -> F64:
    """Positions `x` of robots `ids` as reported at tick t: plus localisation jitter."""
    if figures.position_noise_m == 0:
        return x.copy()
    return x + jitter(figures, seed, ids, t)


def start_heading(seed: int, ids: object) -> F64:
    """The robots' headings at the start: uniform, one draw per robot."""
    out: F64 = 2 * math.pi * rng.uniform(seed, ROBOT_HEADING, ids, 0)  # type: ignore[arg-type]
    return out


class DiffDriveBody:
    """One simulated differential-drive robot as a `zswarm.body.Body`.

    It integrates `drive_substep` on a grid of substeps of 1 / (tick_hz *
    substeps) seconds: `pose(now)` and `command(vx, vy, now)` first drive it
    up to the substep nearest `now`, with the command then at its wheels. A
    command reaches the wheels `latency_s` after it is issued; `stop()`
    acts at once (a robot's own stop, not through the loop) and the body
    brakes within its acceleration limit. Its pose report is the true
    position plus jitter drawn for (seed, id, tick), as in the robot
    experiment; the heading is reported as it is.

    With `now` = t / tick_hz at tick t (an agent in lockstep), robot `id`
    follows, bit for bit, row `id` of the robot experiment's bodies.
    """

    def __init__(self, agent_id: int, params: Params, spec: DriveSpec, start: tuple[float, float],
                 heading: float | None = None) -> None:  # fmt: skip
        self.id, self.spec, self.seed = agent_id, spec, params.seed
        self.lim = Limits.of(spec, params)
        self.delay = delay_substeps(spec)
        self.per_s = spec.tick_hz * spec.substeps  # substeps per second
        ids = np.array([agent_id])
        self.ids = ids
        h = start_heading(params.seed, ids) if heading is None else np.array([heading])
        self.state = DriveState(np.array([start], dtype=np.float64), h, np.zeros(1), np.zeros(1))
        self.k = 0  # substeps driven
        # Issued commands (the substep they reach the wheels at, the command),
        # in issue order; the newest whose time has come drives.
        self.pending: list[tuple[int, F64]] = []
        self.wheels: F64 = np.zeros((1, 2))
        self.stopped = False

    @classmethod
    def check(cls, setup: BodySetup) -> None:
        DriveSpec.from_dict(dict(setup.config), setup.source)

    @classmethod
    def from_setup(cls, setup: BodySetup) -> DiffDriveBody:
        """A robot of the figures in `setup.config` (`DriveSpec` fields; the sourced ones by default)."""
        spec = DriveSpec.from_dict(dict(setup.config), setup.source)
        return cls(setup.agent_id, setup.params, spec, setup.start)

    @property
    def tick_hz(self) -> float:
        return self.spec.tick_hz

    def _substep(self, now: float) -> int:
        return round(now * self.per_s)

    def _drive_to(self, k: int) -> None:
        lim, state = self.lim, self.state
        while self.k < k:
            due = [i for i, (at, _) in enumerate(self.pending) if at <= self.k]
            if due:
                self.wheels = self.pending[due[-1]][1]
                del self.pending[: due[-1] + 1]
            state = drive_substep(state, self.wheels, lim)
            self.k += 1
        self.state = state

    def pose(self, now: float) -> tuple[float, float, float]:
        self._drive_to(self._substep(now))
        x = jittered(self.state.x, self.spec, self.seed, self.ids, self.k // self.spec.substeps)
        return float(x[0, 0]), float(x[0, 1]), float(self.state.heading[0])

    def command(self, vx: float, vy: float, now: float) -> None:
        k = max(self._substep(now), self.k)
        self._drive_to(k)
        self.pending.append((k + self.delay, np.array([[vx, vy]], dtype=np.float64)))
        self.stopped = False

    def stop(self) -> None:
        self.pending.clear()
        self.wheels = np.zeros((1, 2))
        self.stopped = True

    def true_position(self) -> tuple[float, float]:
        """Where the robot is (not what it reports): for tests and the experiment's record."""
        return float(self.state.x[0, 0]), float(self.state.x[0, 1])
