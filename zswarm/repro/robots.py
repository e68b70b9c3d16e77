"""The robot experiment (claim 10): six differential-drive robots, a virtual evasive target.

Strategy and target are the core's pure rules, unchanged (`sight`,
`shared_memory`, `decide`, `move_targets`, `contact_d2`, `coverage`), in the
order of `zswarm.core.step`. What differs is what a real robot adds around
them: the loop through which poses and commands travel, the body that turns
and accelerates at a finite rate, and the noise of self-localisation.

Units. One length unit is rho (0.75 m), so the strategy's length constants
(a_R,min = 2 and a_R,max = 12, the target's waypoint radius 1.5) keep the geometry they
have relative to rho in the simulations; one tick is 1 / tick_hz seconds. At
the default 4/3 Hz a tick is 0.75 s, the robot's 0.1 m/s is exactly the
simulator's v_a = 0.1 rho per step, and M = 15 s is 20 ticks, the paper's
default memory. Another tick rate converts speeds, memory and duration but
keeps the strategy's per-tick constants (delta_track, delta_explore,
t_limit, t_evade, waypoint period), so it is a variant of the strategy.

One tick, in the paper's set-up (its robots self-localise and send their
poses to a central computer that moves the virtual target and tells the
robots within rho where it is):

1. Localisation: every robot's reported position is its true position plus
   Gaussian noise (`report_positions`; a run draws all its ticks' noise at
   once, `report_jitter`). Everything the experiment computes (the target's
   flight, coverage, sightings, neighbours, repulsion) uses the reported
   positions, as the target computer and the robots only ever had those.
   Coverage is therefore counted as the target computer counted it.
2. Steps 1 to 8 of docs/strategy.md with the reported positions.
3. The command each robot decided enters the loop and reaches its wheels
   `latency_s` later (`CommandLine`); until then the previous command drives.
4. The body (`zswarm.body.diffdrive`, shared with the agent processes'
   simulated robots): it turns toward the active command's direction within
   its turn-rate and angular-acceleration limits and drives forward within
   its acceleration limit and v_a, never sideways. The strategy keeps the
   velocity it commanded (as the core keeps it through the wall clamp).

Odometric drift is not modelled: with a virtual target the whole experiment
lives in the robots' own reported frame, so a drift common to a robot's
reports moves nothing the experiment measures; the paper also kept its runs
short so that drift stayed small. What remains is the report's jitter.

Every value is a named constant with its source (below, and the robots' own in
zswarm.body.diffdrive), none fitted to Table 1.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from zswarm.body.diffdrive import (
    ACCEL_M_S2,
    LATENCY_S,
    POSITION_NOISE_M,
    RHO_M,
    ROBOT_SPEED_M_S,
    SUBSTEPS,
    TURN_ACCEL_RAD_S2,
    TURN_RATE_DEG_S,
    CommandLine,
    DriveSpec,
    Limits,
    delay_substeps,
    jitter,
    jittered,
    start_heading,
)
from zswarm.body.diffdrive import DriveState as Body
from zswarm.core import rng
from zswarm.core.agents import Candidates, decide, shared_memory, sight
from zswarm.core.seeds import derive_seed
from zswarm.core.state import F64, Agents, Targets, initial_world
from zswarm.core.targets import contact_d2, coverage, move_targets
from zswarm.params import ParamError, Params
from zswarm.repro.stats import WelchResult, summarise, welch_t_test

if TYPE_CHECKING:
    from zswarm.sim.executors import Executor

# rng purposes of the robot experiment (the core uses 1-8, the robot model 101-103)
TARGET_START_X = 104
TARGET_START_Y = 105
TARGET_START_ANGLE = 106

# The paper's set-up (Kwa, Leong Kit & Bouffanais 2021, "Swarm Robotic Experiments");
# the robots' own figures and their sources are in zswarm.body.diffdrive.
N_ROBOTS = 6
K_ROBOTS = 5  # all-to-all with six robots
TARGET_SPEED_M_S = 0.05  # the target's average speed
MEMORY_S = 15.0
DURATION_S = 120.0  # "approximately 2 minutes"
RUNS = 10


@dataclass(frozen=True)
class RobotSetup:
    """The experiment in physical units (metres, seconds); defaults carry their sources above.

    target_start_m: None starts the target uniformly in the arena but out of
    every robot's reach (the paper's robots had to find it); a distance starts
    it that far from the arena centre, where the robots start, in a uniformly
    random direction.
    """

    n_robots: int = N_ROBOTS
    k: int = K_ROBOTS
    arena_m: float = 5.0
    rho_m: float = RHO_M
    robot_speed: float = ROBOT_SPEED_M_S
    target_speed: float = TARGET_SPEED_M_S
    turn_rate_deg_s: float = TURN_RATE_DEG_S
    tick_hz: float = 4.0 / 3.0
    substeps: int = SUBSTEPS
    memory_s: float = MEMORY_S
    duration_s: float = DURATION_S
    centre_radius_m: float = 0.5
    runs: int = RUNS
    latency_s: float = LATENCY_S
    accel_m_s2: float = ACCEL_M_S2
    turn_accel_rad_s2: float = TURN_ACCEL_RAD_S2
    position_noise_m: float = POSITION_NOISE_M
    target_start_m: float | None = None

    def __post_init__(self) -> None:
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise ParamError(f"robot setup: {what}")

        positive = ("arena_m", "rho_m", "robot_speed", "turn_rate_deg_s", "tick_hz", "duration_s")
        for name in (*positive, "accel_m_s2", "turn_accel_rad_s2"):
            need(getattr(self, name) > 0, f"{name}={getattr(self, name)} must be > 0")
        for name in ("target_speed", "memory_s", "latency_s", "position_noise_m"):
            need(getattr(self, name) >= 0, f"{name}={getattr(self, name)} must be >= 0")
        need(self.substeps >= 1, f"substeps={self.substeps} must be >= 1")
        need(self.runs >= 0, f"runs={self.runs} must be >= 0")
        need(round(self.duration_s * self.tick_hz) >= 1, "duration_s * tick_hz must be at least one tick")
        if self.target_start_m is not None:
            need(
                0 <= self.target_start_m <= self.arena_m / 2,
                f"target_start_m={self.target_start_m} must be in [0, arena_m / 2]",
            )

    @property
    def unit_m(self) -> float:
        """Metres per length unit: rho is one unit, as in the simulator (L/25 at L = 25)."""
        return self.rho_m

    def ticks(self, seconds: float) -> int:
        return round(seconds * self.tick_hz)

    def per_tick(self, metres_per_s: float) -> float:
        return metres_per_s / self.tick_hz / self.unit_m

    def turn_per_tick(self) -> float:
        """Largest heading change in one tick, radians."""
        return math.radians(self.turn_rate_deg_s) / self.tick_hz

    def delay_substeps(self) -> int:
        """The loop latency in body substeps (its resolution)."""
        return delay_substeps(self)

    def drive_spec(self) -> DriveSpec:
        """One robot's body in an agent process, as in this set-up."""
        return DriveSpec(
            unit_m=self.unit_m, tick_hz=self.tick_hz, turn_rate_deg_s=self.turn_rate_deg_s,
            accel_m_s2=self.accel_m_s2, turn_accel_rad_s2=self.turn_accel_rad_s2, latency_s=self.latency_s,
            substeps=self.substeps, position_noise_m=self.position_noise_m,
        )  # fmt: skip

    def params(self, memory: bool, seed: int) -> Params:
        return Params(
            n_agents=self.n_robots,
            k=self.k,
            arena=self.arena_m / self.unit_m,
            rho=self.rho_m / self.unit_m,
            v_agent=self.per_tick(self.robot_speed),
            v_target=self.per_tick(self.target_speed),
            memory=self.ticks(self.memory_s) if memory else 0,
            policy="evasive",
            placement="centre",
            centre_radius=self.centre_radius_m / self.unit_m,
            steps=self.ticks(self.duration_s),
            seed=seed,
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def report_positions(x: F64, setup: RobotSetup, seed: int, t: int) -> F64:
    """What the robots report at tick t: true positions plus localisation jitter."""
    return jittered(x, setup, seed, np.arange(len(x)), t)


def report_jitter(setup: RobotSetup, seed: int, n: int, ticks: int) -> F64 | None:
    """The jitter `report_positions` adds at ticks 0 to ticks - 1, (ticks, n, 2), drawn
    in one pass (a run's worth of six-robot draws costs mostly numpy's per-call
    overhead); None without noise, where a report is the position itself."""
    if setup.position_noise_m == 0:
        return None
    return jitter(setup, seed, np.arange(n)[None, :], np.arange(ticks)[:, None])


def target_start(setup: RobotSetup, params: Params, robots: F64) -> F64:
    """Where the target starts (units), as documented on RobotSetup."""
    seed, centre = params.seed, params.arena / 2
    if setup.target_start_m is not None:
        phi = 2 * math.pi * float(rng.uniform(seed, TARGET_START_ANGLE, 0, 0)[0])
        d = setup.target_start_m / setup.unit_m
        return np.array([centre + d * math.cos(phi), centre + d * math.sin(phi)])
    for attempt in range(100_000):
        y = np.array(
            [
                float(rng.uniform(seed, TARGET_START_X, 0, attempt)[0]) * params.arena,
                float(rng.uniform(seed, TARGET_START_Y, 0, attempt)[0]) * params.arena,
            ]
        )
        if np.all(np.hypot(robots[:, 0] - y[0], robots[:, 1] - y[1]) > params.radius):
            return y
    raise ParamError("robot setup: no target start out of the robots' reach (arena too small)")


@dataclass(frozen=True)
class RobotRun:
    memory: bool
    seed: int
    tracking: float  # Xi in [0, 1]
    engagement: float  # Theta
    target_speed: float  # measured mean speed of the target, m/s
    robot_speed: float  # measured mean speed of the robots, m/s
    path_x: F64 | None = None  # (T + 1, n, 2) true robot positions in metres (if recorded)
    path_y: F64 | None = None  # (T + 1, 2) target positions in metres
    target_start_m: float = math.nan  # distance of the target's start from the arena centre


def run_robots(setup: RobotSetup, memory: bool, seed: int, record: bool = False) -> RobotRun:
    # numba is imported here, not with the module: the hardware launcher reads
    # RobotSetup and its helpers without driving a run.
    from zswarm.body.diffdrive_compiled import drive_substeps

    params = setup.params(memory, seed)
    world = initial_world(params)
    a: Agents = world.agents
    tg: Targets = world.targets
    y0 = target_start(setup, params, a.x)
    tg = replace(tg, y=y0[None, :].copy())
    n = params.n_agents
    lim = Limits.of(setup, params)
    body = Body(
        x=a.x.copy(),
        heading=start_heading(seed, a.ids),
        speed=np.zeros(n),
        turn=np.zeros(n),
    )
    line = CommandLine(n, setup.substeps, setup.delay_substeps())
    noise = report_jitter(setup, seed, n, params.steps)
    covered = engaged = 0
    target_dist = robot_dist = 0.0
    xs, ys = [body.x.copy()], [tg.y[0].copy()]
    for t in range(params.steps):
        # Localisation: the strategy and the target computer see the reports.
        a = replace(a, x=body.x.copy() if noise is None else body.x + noise[t])
        # 1. The target sees the robots, coverage is recorded, it moves.
        d2 = contact_d2(tg.y, a.x)
        covered += int(coverage(d2, params).sum())
        new_tg = move_targets(tg, a.x, d2, t, params)
        target_dist += float(np.hypot(*(new_tg.y[0] - tg.y[0])))
        tg = new_tg
        # 2. Engagement as left by the last tick.
        engaged += int(a.tracking.sum())
        # 3-8. The core's strategy, unchanged.
        p_self, t_self = sight(a.x, a.p_self, a.t_self, tg.y, t, params)
        a = replace(a, p_self=p_self, t_self=t_self)
        share_p, share_t = shared_memory(a.p_self, a.t_self, a.p_att, a.t_att, t, params)
        a = decide(a, Candidates(ids=a.ids, x=a.x, share_p=share_p, share_t=share_t), t, params)
        # 9. The command travels the loop; the bodies follow what reaches their wheels.
        line.issue(a.v)
        before = body.x
        for course, count in line.spans(t * setup.substeps, setup.substeps):
            body = drive_substeps(body, course, count, lim)
        robot_dist += float(np.hypot(body.x[:, 0] - before[:, 0], body.x[:, 1] - before[:, 1]).sum())
        if record:
            xs.append(body.x.copy())
            ys.append(tg.y[0].copy())
    seconds = params.steps / setup.tick_hz
    return RobotRun(
        memory=memory,
        seed=seed,
        tracking=covered / (params.steps * params.n_targets),
        engagement=engaged / (params.steps * params.n_agents),
        target_speed=target_dist * setup.unit_m / seconds,
        robot_speed=robot_dist * setup.unit_m / seconds / params.n_agents,
        path_x=np.array(xs) * setup.unit_m if record else None,
        path_y=np.array(ys) * setup.unit_m if record else None,
        target_start_m=float(np.hypot(*(y0 - params.arena / 2))) * setup.unit_m,
    )


@dataclass(frozen=True)
class RobotExperiment:
    setup: RobotSetup
    with_memory: list[RobotRun]
    without_memory: list[RobotRun]
    welch: WelchResult | None  # None with fewer than 2 runs per condition
    wall_s: float  # the runs' own seconds, summed (they may have run side by side)

    def percent(self, memory: bool) -> list[float]:
        return [100 * r.tracking for r in (self.with_memory if memory else self.without_memory)]


def robot_seed(base_seed: int, memory: bool, run: int) -> int:
    """Distinct recorded seeds: each run of each condition gets its own."""
    return derive_seed(base_seed, {"experiment": "robots", "memory": memory}, run)


# One robot run of a batch: (setup, memory, seed, record).
RobotJob = tuple[RobotSetup, bool, int, bool]


def _timed_run(indexed: tuple[int, RobotJob]) -> tuple[int, RobotRun, float]:
    index, (setup, memory, seed, record) = indexed
    start = time.perf_counter()
    out = run_robots(setup, memory, seed, record)
    return index, out, time.perf_counter() - start


def experiments(
    setups: Sequence[RobotSetup],
    base_seed: int = 0,
    executor: Executor | None = None,
    on_run: Callable[[], None] | None = None,
) -> list[RobotExperiment]:
    """The experiment of each setup, its runs spread over `executor` (default: here, one by one).

    A run depends only on its setup, condition and seed, so where it runs
    changes nothing in the results; `on_run` is called as each ends.
    """
    jobs: list[RobotJob] = [
        (setup, mem, robot_seed(base_seed, mem, i), i == 0)
        for setup in setups
        for mem in (True, False)
        for i in range(setup.runs)
    ]
    done: dict[int, tuple[RobotRun, float]] = {}
    items = list(enumerate(jobs))
    results = executor.imap_unordered(_timed_run, items) if executor is not None else map(_timed_run, items)
    for index, run, seconds in results:
        done[index] = (run, seconds)
        if on_run is not None:
            on_run()
    out, first = [], 0
    for setup in setups:
        mine = [done[first + j] for j in range(2 * setup.runs)]
        first += 2 * setup.runs
        runs = [r for r, _ in mine]
        exp = RobotExperiment(setup, runs[: setup.runs], runs[setup.runs :], None, sum(s for _, s in mine))
        welch = welch_t_test(exp.percent(True), exp.percent(False)) if setup.runs >= 2 else None
        out.append(replace(exp, welch=welch))
    return out


def experiment(setup: RobotSetup, base_seed: int = 0) -> RobotExperiment:
    return experiments([setup], base_seed)[0]


def summary_line(exp: RobotExperiment) -> str:
    w, o = summarise(exp.percent(True)), summarise(exp.percent(False))
    p = f", Welch p = {exp.welch.p:.2g}" if exp.welch else ""
    return f"robots: {o.mean:.1f} +- {o.sd:.1f} % without memory, {w.mean:.1f} +- {w.sd:.1f} % with{p}"
