"""One simulator run: parameters in, Xi and Theta out, with the facts to repeat it.

The paper's strategy runs in the numba engine; every other strategy
(`Params.strategy`) in the reference driver (`zswarm.sim.reference`),
docs/strategy.md, "Your own strategy".
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from zswarm.core import NUMERICS_VERSION
from zswarm.core.membership import Membership
from zswarm.core.state import initial_world
from zswarm.faults.plan import FaultPlan, agent_outages, seconds_field
from zswarm.params import ParamError, Params
from zswarm.sim import engine, lanes, reference

# Steps per engine call: small enough for a lively progress line, large
# enough that the call overhead (microseconds) does not show.
CHUNK = 10_000


@dataclass(frozen=True)
class RunResult:
    params: Params
    xi: float  # tracking performance
    theta: float  # engagement ratio
    covered: int  # sum over t, m of cov(m, t)
    engaged: int  # sum over t, i of S_i[t]
    wall_s: float  # wall time of the stepping (excludes compilation)
    faults: dict[str, Any] | None = None  # what the run modelled of a fault plan (`SimFaults.record`)
    engine: str = "numba"  # what stepped it: "numba" (the paper's strategy) or "reference" (any other)

    @property
    def agent_steps_per_s(self) -> float:
        return self.params.n_agents * self.params.steps / self.wall_s if self.wall_s > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "numerics": NUMERICS_VERSION,
            "params": self.params.to_dict(),
            "seed": self.params.seed,
            "xi": self.xi,
            "theta": self.theta,
            "covered": self.covered,
            "engaged": self.engaged,
            "wall_s": self.wall_s,
            "agent_steps_per_s": self.agent_steps_per_s,
            "engine": self.engine,
            **({"faults": self.faults} if self.faults is not None else {}),
        }


@dataclass(frozen=True)
class SimFaults:
    """What the simulator models of a fault plan: agents absent over ticks."""

    members: Membership
    source: str = ""  # the plan's file
    tick_s: float | None = None  # seconds a tick, to convert the plan's times
    ignored: tuple[str, ...] = ()  # entries that change no agent's membership

    @classmethod
    def of_plan(cls, plan: FaultPlan, params: Params, tick_s: float | None = None) -> SimFaults:
        """The plan's outages for this run; a time in seconds needs `tick_s`
        (ParamError naming the entry and field otherwise)."""
        plan.check(params.n_agents)
        if tick_s is None:
            timed = seconds_field(plan)
            if timed:
                raise ParamError(
                    f"{plan.source}: {timed} is in seconds, and a simulator tick has no duration:"
                    " pass --tick-s SECONDS (the length of a tick of the run to compare with), or use at_tick"
                )
        elif not (tick_s > 0 and tick_s < float("inf")):
            raise ParamError(f"tick-s={tick_s} is not allowed: seconds > 0")
        outages = agent_outages(plan, params.n_agents, tick_s or 1.0, ticks=params.steps)
        ignored = tuple(
            f"{e.where()} ({e.action} {e.target.text()})"
            for e in plan.entries
            if e.target.kind == "service" or e.action in ("delay", "loss")
        )
        return cls(Membership.of(params.n_agents, outages), plan.source, tick_s, ignored)

    def record(self) -> dict[str, Any]:
        return {
            "plan": self.source,
            "tick_s": self.tick_s,
            "outages": self.members.to_list(),
            "ignored": list(self.ignored),
        }


def warm_up() -> None:
    """Compile (or load from numba's cache) the engine before timing anything."""
    p = Params(n_agents=3, k=2, steps=2)
    engine.run(initial_world(p), p, 2)


def warm_up_lanes() -> None:
    """Compile (or load) the multi-run engine before timing anything."""
    p = Params(n_agents=3, k=2, steps=2)
    lanes.run([initial_world(p)], [p], 2)


def run_one(
    params: Params,
    progress: Callable[[int, int], None] | None = None,
    neighbour_search: str = "auto",
    faults: SimFaults | None = None,
) -> RunResult:
    """Run params.steps steps of the fast engine from the initial state.

    neighbour_search (engine.NEIGHBOUR_SEARCHES) changes the speed, never
    the result, so it is not part of the run's recorded parameters.
    faults: agents absent over ticks (engine.run_members); without them
    the engine's fault-free path runs.
    A strategy other than the paper's runs in the reference driver
    (`reference.run`), one Python call per agent per step.
    """
    if faults is not None and faults.members.n_agents != params.n_agents:
        raise ParamError(
            f"the fault plan is for {faults.members.n_agents} agents, the run has {params.n_agents}"
        )
    if params.strategy != "paper":
        ref = reference.run(params, progress, None if faults is None else faults.members)
        return RunResult(
            params=params, xi=ref.covered / (params.steps * params.n_targets),
            theta=ref.engaged / (params.steps * params.n_agents), covered=ref.covered, engaged=ref.engaged,
            wall_s=ref.wall_s, faults=None if faults is None else faults.record(), engine="reference",
        )  # fmt: skip
    engine.uses_grid(params.n_agents, neighbour_search)  # a bad name fails before the run
    warm_up()
    world = initial_world(params)
    covered = engaged = 0
    start = time.perf_counter()
    done = 0
    while done < params.steps:
        n = min(CHUNK, params.steps - done)
        if faults is None:
            res = engine.run(world, params, n, neighbour_search=neighbour_search)
        else:
            res = engine.run_members(world, params, n, faults.members, neighbour_search=neighbour_search)
        world, done = res.world, done + n
        covered += res.covered
        engaged += res.engaged
        if progress is not None:
            progress(done, params.steps)
    wall = time.perf_counter() - start
    return RunResult(
        params=params,
        xi=covered / (params.steps * params.n_targets),
        theta=engaged / (params.steps * params.n_agents),
        covered=covered,
        engaged=engaged,
        wall_s=wall,
        faults=None if faults is None else faults.record(),
    )


def run_many(params: Sequence[Params]) -> list[RunResult]:
    """Runs of one N and T, run `lanes.LANES` at a time in one engine call
    (`zswarm.sim.lanes`, which lets every other parameter differ); each
    result equals `run_one`'s but for its timing: a block's wall time is
    shared evenly among its runs, so that the runs' wall times add up to the
    time spent."""
    params = list(params)
    if not params:
        return []
    for p in params:
        if p.strategy != "paper":
            raise ParamError(f"strategy={p.strategy!r} runs in the reference driver, not in blocks")
        why = lanes.refusal(p)
        if why is not None:
            raise ParamError(f"{why} (the multi-run engine); run_one runs it alone")
        if (p.n_agents, p.steps) != (params[0].n_agents, params[0].steps):
            raise ParamError(
                f"runs stepped together share n_agents and steps: {p.n_agents} agents for {p.steps} steps "
                f"and {params[0].n_agents} for {params[0].steps}"
            )
    warm_up_lanes()
    out: list[RunResult] = []
    for first in range(0, len(params), lanes.LANES):
        block = params[first : first + lanes.LANES]
        worlds = [initial_world(p) for p in block]
        covered = [0] * len(block)
        engaged = [0] * len(block)
        steps = block[0].steps
        start = time.perf_counter()
        done = 0
        while done < steps:
            n = min(CHUNK, steps - done)
            results = lanes.run(worlds, block, n)
            worlds = [r.world for r in results]
            for b, r in enumerate(results):
                covered[b] += r.covered
                engaged[b] += r.engaged
            done += n
        share = (time.perf_counter() - start) / len(block)
        for b, p in enumerate(block):
            out.append(
                RunResult(
                    params=p,
                    xi=covered[b] / (p.steps * p.n_targets),
                    theta=engaged[b] / (p.steps * p.n_agents),
                    covered=covered[b],
                    engaged=engaged[b],
                    wall_s=share,
                )
            )
    return out
