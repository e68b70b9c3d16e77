"""The reference driver of any strategy: one decision per agent per step, over one snapshot.

This module owns stepping a whole world with a strategy loaded by
`zswarm.core.strategy` (docs/strategy.md, "Your own strategy"): the phases
of `zswarm.core.phases.ORDER`, with phase 4-8 the strategy's, called once
per agent present, each agent's rows and inputs exactly as its own process
builds them (`zswarm.net.agent_step`), and the world's side exactly as the
world process runs it (`zswarm.net.split.WorldStep`): the targets see the
agents present, each agent is told the targets within rho of it, every
commanded speed is clipped (`agents.clip_commands`) and the agents move.
A lockstep live run of a strategy therefore equals this driver bit for
bit. It is plain Python per agent: slower than the numba engine, which
runs the paper's strategy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from zswarm.core import agents as rules
from zswarm.core import one_agent as one
from zswarm.core import phases, strategy
from zswarm.core.constants import NONE
from zswarm.core.phases import StepFacts
from zswarm.core.state import F64, Targets, initial_agents, initial_targets
from zswarm.core.targets import visible_targets
from zswarm.params import Params


@dataclass
class RuleWorld:
    """Everything that changes in a run of a strategy, at the start of step t."""

    t: int
    x: F64  # (N, 2) positions, of every agent id, present or not
    rows: list[one.Row]  # each agent's memory (its x as it last took part)
    states: list[Any]  # each agent's strategy state
    targets: Targets


def fresh_row(agent_id: int, x: tuple[float, float], params: Params) -> one.Row:
    """An agent's initial memory at x, as an agent process starts it (`AgentStep.fresh`)."""
    return one.Row(agent_id, x, (0.0, 0.0), params.a_r_min, (0.0, 0.0), NONE, (0.0, 0.0), NONE, False)


def initial(params: Params, rule: strategy.Rule) -> RuleWorld:
    """The initial world: `initial_agents`' positions, fresh memories, each
    agent's `start` state, `initial_targets`. The driver decides every agent
    over one snapshot, so `update = sequential` is refused here."""
    params.require_sync("the driver of a strategy (zswarm.core.drive)")
    x = initial_agents(params).x
    xl = x.tolist()
    rows = [fresh_row(i, (a, b), params) for i, (a, b) in enumerate(xl)]
    states = [rule.start(i, params) for i in range(params.n_agents)]
    return RuleWorld(0, x, rows, states, initial_targets(params))


def step(
    world: RuleWorld,
    rule: strategy.Rule,
    params: Params,
    alive: NDArray[np.bool_] | None = None,
    joined: NDArray[np.bool_] | None = None,
) -> tuple[RuleWorld, StepFacts]:
    """Step `world.t` with the agents `alive` says are in the arena (default
    all); those in `joined` start again from the initial memory and state, at
    their position (as an agent process that joins a tick does).

    The arrays and lists of `world` are not changed: the new world has its own.
    """
    t = world.t
    ids = list(range(params.n_agents)) if alive is None else np.flatnonzero(alive).tolist()
    idx = np.array(ids, dtype=np.int64)
    x = world.x[idx].reshape(-1, 2)
    # Phase 1, as WorldStep.observe: the targets see the agents present; each is told what is within rho.
    targets, covered = phases.targets_see_and_move(world.targets, x, t, params)
    seen = visible_targets(targets.y, x, params)
    xl, yl = x.tolist(), targets.y.tolist()
    rows, states = list(world.rows), list(world.states)
    told: list[list[tuple[int, float, float]]] = []
    flat: list[float] = []
    share_t: list[int] = []
    engaged = 0
    for q, i in enumerate(ids):
        pose = (xl[q][0], xl[q][1])
        m = rows[i]
        if joined is not None and joined[i]:
            m = fresh_row(i, pose, params)
            states[i] = rule.start(i, params)
        else:
            m = one.Row(m.id, pose, m.v, m.a_r, m.p_self, m.t_self, m.p_att, m.t_att, m.tracking)
        engaged += one.engagement_one(m)  # phase 2: S as the last step left it
        targets_q = [(j, yl[j][0], yl[j][1]) for j in seen[q]]
        m = one.sight_one(m, [(a, b) for _, a, b in targets_q], t, params)  # phase 3
        offer_p, offer_t = one.shared_memory_one(m, t, params)
        rows[i] = m
        told.append(targets_q)
        flat += (pose[0], pose[1], offer_p[0], offer_p[1])
        share_t.append(offer_t)
    # Phase 4-8: every agent decides from this one snapshot.
    for q, i in enumerate(ids):
        view = strategy.View(t, params, rows[i], ids, flat, share_t, told[q])
        rows[i], states[i] = strategy.decide(rule, view, states[i])
    # Phase 9, as WorldStep.advance: clip what is clearly too fast, move, clamp.
    new_x = world.x.copy()
    if ids:
        v = np.array([rows[i].v for i in ids], dtype=np.float64).reshape(-1, 2)
        new_x[idx] = phases.move(x, rules.clip_commands(v, params), params)
    facts = StepFacts(covered=covered, engaged=engaged)
    return RuleWorld(t + 1, new_x, rows, states, targets), facts
