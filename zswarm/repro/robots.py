"""The robot experiment (claim 10): six differential-drive robots, a virtual evasive target.

Strategy and target are the core's phases 1 to 8, unchanged and in their
order (`zswarm.core.phases.decide_step`); phase 9 is the robots' own: the
command loop's latency (`CommandLine`), the body (`zswarm.body.diffdrive`)
and the noise of self-localisation (`report_positions`). The strategy's
lengths are scaled to the arena (`length_scale`), the target follows
waypoints until its first contact, and runs are paired by seed across the
two conditions. Every value is a named constant with its source (below, and
the robots' own in zswarm.body.diffdrive), none fitted to Table 1. Its units
and one tick are docs/reproduction.md, "The robot experiment".
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any, Literal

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
from zswarm.core.phases import decide_step
from zswarm.core.seeds import derive_seed
from zswarm.core.state import F64, Agents, Targets, World, initial_world
from zswarm.params import ParamError, Params
from zswarm.repro.stats import WelchResult, paired_t_test, summarise, welch_t_test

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
# Not in the paper: an indoor open area; the sensitivity table varies it.
ARENA_M = 5.0
# The simulations' arena in their own units: the strategy's lengths are fractions of it.
SIM_ARENA = 25.0
# A run in which the swarm "follows" the target: after its first contact the
# target is covered at least this fraction of the time. The paper's
# memoryless robots "tended to remain in place even when the target had
# been encountered": they would not.
FOLLOW_FRACTION = 0.5
# What a strategy option may not set in the robot experiment: the set-up decides it.
SETUP_DECIDES = frozenset(
    {"n_agents", "k", "arena", "rho", "v_agent", "v_target", "memory", "policy", "centre_radius", "steps",
     "seed", "a_r_min", "a_r_max", "waypoint_radius", "placement", "evasive_start"}
)  # fmt: skip


@dataclass(frozen=True)
class RobotSetup:
    """The experiment in physical units (metres, seconds); defaults carry their sources above.

    target_start_m: None starts the target uniformly in the arena but out of
    every robot's reach (the paper's robots had to find it); a distance starts
    it that far from the arena centre, where the robots start, in a uniformly
    random direction. length_scale: how the strategy's lengths follow the
    arena (module docstring). target_before_contact: the evasive target's
    motion before its first contact (Params.evasive_start). options: other
    strategy options every run sets (a variant's), not what the set-up
    decides (SETUP_DECIDES).
    """

    n_robots: int = N_ROBOTS
    k: int = K_ROBOTS
    arena_m: float = ARENA_M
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
    length_scale: Literal["arena", "rho"] = "arena"
    target_before_contact: Literal["waypoints", "coast"] = "waypoints"
    options: tuple[tuple[str, Any], ...] = ()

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
        need(self.length_scale in ("arena", "rho"), f"length_scale={self.length_scale!r}: arena or rho")
        need(
            self.target_before_contact in ("waypoints", "coast"),
            f"target_before_contact={self.target_before_contact!r}: waypoints or coast",
        )
        taken = sorted({name for name, _ in self.options} & SETUP_DECIDES)
        need(not taken, f"options may not set {', '.join(taken)}: the set-up decides it")
        self.params(True, 0)  # every derived parameter (and option) valid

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

    def length_factor(self) -> float:
        """The strategy's lengths (a_R, waypoint radius) in units per simulation length unit."""
        if self.length_scale == "rho":
            return 1.0
        return self.arena_m / SIM_ARENA / self.unit_m

    def params(self, memory: bool, seed: int) -> Params:
        sim, f = Params(), self.length_factor()
        try:
            return Params(
                n_agents=self.n_robots,
                k=self.k,
                arena=self.arena_m / self.unit_m,
                rho=self.rho_m / self.unit_m,
                v_agent=self.per_tick(self.robot_speed),
                v_target=self.per_tick(self.target_speed),
                memory=self.ticks(self.memory_s) if memory else 0,
                a_r_min=sim.a_r_min * f,
                a_r_max=sim.a_r_max * f,
                waypoint_radius=sim.waypoint_radius * f,
                policy="evasive",
                evasive_start=self.target_before_contact,
                placement="centre",
                centre_radius=self.centre_radius_m / self.unit_m,
                steps=self.ticks(self.duration_s),
                seed=seed,
                **dict(self.options),
            )
        except (ParamError, TypeError) as exc:
            raise ParamError(f"robot setup: {exc}") from None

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
    first_contact: int = -1  # the first tick the target was covered (-1: never)
    covered_after: float = math.nan  # fraction of the ticks from the first contact on that were covered
    robot_speed_after: float = math.nan  # mean robot speed from the first contact on, m/s

    @property
    def follows(self) -> bool:
        """The swarm followed the target once it had met it (FOLLOW_FRACTION)."""
        return self.first_contact >= 0 and self.covered_after >= FOLLOW_FRACTION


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
    first, covered_from_first = -1, 0
    target_dist = robot_dist = robot_dist_after = 0.0
    xs, ys = [body.x.copy()], [tg.y[0].copy()]
    for t in range(params.steps):
        # Localisation: the strategy and the target computer see the reports.
        a = replace(a, x=body.x.copy() if noise is None else body.x + noise[t])
        # 1-8. The core's phases, unchanged.
        d = decide_step(World(t, a, tg), params)
        hit = int(d.facts.covered.sum())
        covered += hit
        if first < 0 and hit:
            first = t
        if first >= 0:
            covered_from_first += hit
        engaged += d.facts.engaged
        target_dist += float(np.hypot(*(d.targets.y[0] - tg.y[0])))
        a, tg = d.agents, d.targets
        # 9. The command travels the loop; the bodies follow what reaches their wheels.
        line.issue(a.v)
        before = body.x
        for course, count in line.spans(t * setup.substeps, setup.substeps):
            body = drive_substeps(body, course, count, lim)
        moved = float(np.hypot(body.x[:, 0] - before[:, 0], body.x[:, 1] - before[:, 1]).sum())
        robot_dist += moved
        if first >= 0:
            robot_dist_after += moved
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
        first_contact=first,
        covered_after=covered_from_first / (params.steps - first) if first >= 0 else math.nan,
        robot_speed_after=(
            robot_dist_after * setup.unit_m * setup.tick_hz / (params.steps - first) / params.n_agents
            if first >= 0
            else math.nan
        ),
    )


@dataclass(frozen=True)
class RobotExperiment:
    """Runs of both conditions, paired: with_memory[i] and without_memory[i] share a seed."""

    setup: RobotSetup
    with_memory: list[RobotRun]
    without_memory: list[RobotRun]
    welch: WelchResult | None  # None with fewer than 2 runs per condition
    wall_s: float  # the runs' own seconds, summed (they may have run side by side)
    paired: WelchResult | None = None  # the paired t-test (the claim's), None below 2 runs

    def percent(self, memory: bool) -> list[float]:
        return [100 * r.tracking for r in (self.with_memory if memory else self.without_memory)]

    def following(self, memory: bool) -> float:
        """The fraction of runs in which the swarm followed the target (RobotRun.follows)."""
        runs = self.with_memory if memory else self.without_memory
        return sum(r.follows for r in runs) / len(runs) if runs else math.nan

    def speed_after(self, memory: bool) -> float:
        """Mean robot speed after the first contact, m/s, over the runs with one."""
        runs = [r for r in (self.with_memory if memory else self.without_memory) if r.first_contact >= 0]
        return summarise([r.robot_speed_after for r in runs]).mean if runs else math.nan

    def met(self, memory: bool) -> int:
        """Runs in which the robots met the target at all."""
        return sum(r.first_contact >= 0 for r in (self.with_memory if memory else self.without_memory))


def robot_seed(base_seed: int, run: int) -> int:
    """Run `run`'s seed, the same in both conditions (the runs are paired)."""
    return derive_seed(base_seed, {"experiment": "robots"}, run)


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
        (setup, mem, robot_seed(base_seed, i), i == 0)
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
        if setup.runs >= 2:
            w, o = exp.percent(True), exp.percent(False)
            exp = replace(exp, welch=welch_t_test(w, o), paired=paired_t_test(w, o))
        out.append(exp)
    return out


def experiment(setup: RobotSetup, base_seed: int = 0) -> RobotExperiment:
    return experiments([setup], base_seed)[0]


def summary_line(exp: RobotExperiment) -> str:
    w, o = summarise(exp.percent(True)), summarise(exp.percent(False))
    p = f", paired p = {exp.paired.p:.2g}" if exp.paired else ""
    follow = (
        f"; the swarm follows the target in {100 * exp.following(False):.0f} % of runs without memory, "
        f"{100 * exp.following(True):.0f} % with"
        if exp.with_memory
        else ""
    )
    return (
        f"robots: {o.mean:.1f} +- {o.sd:.1f} % without memory, {w.mean:.1f} +- {w.sd:.1f} % with{p}{follow}"
    )
