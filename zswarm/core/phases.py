"""The phases of one step and the one statement of their order (docs/strategy.md, "One step").

Each phase is a function of what it reads; `ORDER` lists them as every
driver runs them. `decide_step` (phases 1 to 8) and `step` (all of them)
are their one composition over a whole swarm: the reference step and the
robot experiment call these, each moving the agents its own way after
`decide_step`. The live swarm splits the phases between its processes
(`zswarm.net.split`) and the agent processes run 2, 3 and 4-8 on one row
with `zswarm.core.one_agent`; tests/unit/test_phases.py holds every driver
to `ORDER`. The numba engine is its own, held to `step` by tests/parity/.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from zswarm.core import agents as rules
from zswarm.core.state import F64, Agents, Targets, World
from zswarm.core.targets import contact_d2, coverage, move_targets
from zswarm.params import ParamError, Params


@dataclass(frozen=True)
class StepFacts:
    """What step t measured: coverage per target and the engaged count."""

    covered: NDArray[np.bool_]  # (J,) cov(m, t)
    engaged: int  # sum of S_i as left by step t-1


def targets_see_and_move(
    targets: Targets, x: F64, t: int, params: Params
) -> tuple[Targets, NDArray[np.bool_]]:
    """Phase 1 (step 1): the targets see the agents at x[t], coverage is
    recorded from that, and each target's policy moves it. Returns the moved
    targets and cov(m, t)."""
    d2 = contact_d2(targets.y, x)
    return move_targets(targets, x, d2, t, params), coverage(d2, params)


def engagement(tracking: NDArray[np.bool_]) -> int:
    """Phase 2 (step 2): the count of S_i as left by step t-1."""
    return int(np.count_nonzero(tracking))


def own_sighting(agents: Agents, target_y: F64, t: int, params: Params) -> Agents:
    """Phase 3 (step 3): each agent within rho of a target (at its new
    position `target_y`) stores the sighting; old ones expire."""
    p_self, t_self = rules.sight(agents.x, agents.p_self, agents.t_self, target_y, t, params)
    return replace(agents, p_self=p_self, t_self=t_self)


def offers(agents: Agents, t: int, params: Params) -> rules.Candidates:
    """The snapshot after phase 3: every agent's position and what it offers."""
    a = agents
    share_p, share_t = rules.shared_memory(a.p_self, a.t_self, a.p_att, a.t_att, t, params)
    return rules.Candidates(ids=a.ids, x=a.x, share_p=share_p, share_t=share_t)


def decision(agents: Agents, t: int, params: Params, cands: rules.Candidates | None = None) -> Agents:
    """Phase 4-8 (steps 4 to 8): every agent decides from the same snapshot
    (what each offers after phase 3), so the result does not depend on
    agent order. Positions are unchanged; velocities, a_R, memory and S new.
    `cands`: the rows to choose neighbours from (default: the snapshot of
    `agents` themselves; `in_turn` passes the swarm as it stands)."""
    return rules.decide(agents, cands if cands is not None else offers(agents, t, params), t, params)


def move(x: F64, v: F64, params: Params) -> F64:
    """Phase 9 (step 9): x + v, clamped to a margin rho/2 inside the walls
    (the stored velocity stays as decided); then t += 1."""
    return rules.move(x, v, params)


# The order of the phases in every driver: the one place it is stated.
ORDER: tuple[Callable[..., Any], ...] = (targets_see_and_move, engagement, own_sighting, decision, move)


@dataclass(frozen=True)
class Decided:
    """Step t up to its move: the agents decided (still at x[t]), the targets moved."""

    t: int
    agents: Agents
    targets: Targets
    facts: StepFacts


def decide_step(world: World, params: Params) -> Decided:
    """Phases 1 to 8 of step `world.t`, in `ORDER`: all but the move, which
    each driver makes its own way (`step`, or a robot's body)."""
    if params.strategy != "paper":  # the array rules are the paper's; core.drive steps any other
        raise ParamError(f"strategy={params.strategy!r}: the reference step runs the paper's strategy only")
    params.require_sync("a driver that moves the agents itself (decide_step)")
    t, a = world.t, world.agents
    targets, covered = targets_see_and_move(world.targets, a.x, t, params)
    engaged = engagement(a.tracking)
    a = own_sighting(a, targets.y, t, params)
    a = decision(a, t, params)
    return Decided(t, a, targets, StepFacts(covered, engaged))


def in_turn(agents: Agents, t: int, params: Params) -> Agents:
    """Phases 4-8 and 9 with the agents updated one after another in place
    (`update = sequential`, the authors' code): in ascending id, each agent
    chooses its neighbours among the agents where they stand, those before
    it already moved, decides, and moves before the next one decides. What
    the agents offer is the snapshot after phase 3, as the authors' code
    computes every agent's sighting before the loop."""
    if len(agents.ids) == 0:  # nobody in the arena (agents absent): nothing decides or moves
        return agents
    snap = offers(agents, t, params)
    x = agents.x.copy()
    rows: dict[int, Agents] = {}
    for i in np.argsort(agents.ids, kind="stable").tolist():
        me = replace(agents.row(i), x=x[i : i + 1].copy())
        d = decision(me, t, params, replace(snap, x=x))
        x[i] = move(d.x, d.v, params)[0]
        rows[i] = d
    out = {
        name: np.concatenate([getattr(rows[i], name) for i in range(len(x))])
        for name in Agents.__dataclass_fields__
    }
    out["x"] = x
    return Agents(**out)


def step(world: World, params: Params) -> tuple[World, StepFacts]:
    """Step `world.t` of the whole world: `decide_step`, then phase 9 (with
    `update = sequential`: phases 1 to 3, then `in_turn`)."""
    if params.update == "sequential":
        t, a = world.t, world.agents
        targets, covered = targets_see_and_move(world.targets, a.x, t, params)
        engaged = engagement(a.tracking)
        a = in_turn(own_sighting(a, targets.y, t, params), t, params)
        return World(t=t + 1, agents=a, targets=targets), StepFacts(covered, engaged)
    d = decide_step(world, params)
    a = replace(d.agents, x=move(d.agents.x, d.agents.v, params))
    return World(t=d.t + 1, agents=a, targets=d.targets), d.facts
