"""The reference step split between the world and the agents, without I/O.

This module owns how the phases of a step (`zswarm.core.phases`, in its
`ORDER`) are split between processes, per tick t: the world observes
(`WorldStep.observe`: phase 1, then one `Obs` per live agent), each agent
observes and decides (`agent_step.AgentStep`: phases 2 and 3 and its
`State`, then phases 4-8 and its `Cmd`), and the world advances
(`WorldStep.advance`: engagement, every speed clipped to v_a, phase 9). An
absent agent is not in the arena; a live one whose command is missing moves
with zero velocity. docs/runtime.md, "Logic and drivers".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from zswarm.core import agents as rules
from zswarm.core import phases
from zswarm.core.constants import SPEED_TOLERANCE
from zswarm.core.state import initial_world
from zswarm.core.step import StepFacts, Tally
from zswarm.core.targets import visible_targets
from zswarm.net.agent_step import AgentStep, CandidateRows
from zswarm.params import Params
from zswarm.wire import Cmd, Obs

__all__ = ["SPEED_TOLERANCE", "AgentStep", "CandidateRows", "WorldStep"]


class WorldStep:
    """Kinematics and targets; the pose of every agent id, present or not."""

    def __init__(self, params: Params) -> None:
        params.require_sync("the live swarm (zswarm world)")
        self.params = params
        w = initial_world(params)
        self.x = w.agents.x.copy()
        self.targets = w.targets
        self.t = 0
        self.tally = Tally()
        self.previous: frozenset[int] = frozenset()
        self.roster: tuple[int, ...] = ()
        self.covered = np.zeros(params.n_targets, dtype=np.bool_)

    def observe(self, roster: Sequence[int], lockstep: bool, wait: float) -> list[Obs]:
        """Phase 1 (the targets) for tick t and the observation of each live agent."""
        p = self.params
        self.roster = tuple(sorted(roster))
        idx = np.array(self.roster, dtype=np.int64)
        x = self.x[idx].reshape(-1, 2)
        self.targets, self.covered = phases.targets_see_and_move(self.targets, x, self.t, p)
        seen = visible_targets(self.targets.y, x, p)
        # Python floats once for all (indexing numpy per agent costs more).
        xl, yl = x.tolist(), self.targets.y.tolist()
        t, roster, previous = self.t, self.roster, self.previous
        return [
            Obs(t, i, (xl[q][0], xl[q][1]), tuple((m, yl[m][0], yl[m][1]) for m in seen[q]), roster,
                i not in previous, lockstep, wait)
            for q, i in enumerate(roster)
        ]  # fmt: skip

    def advance(self, cmds: Mapping[int, Cmd]) -> tuple[StepFacts, list[bool]]:
        """Phase 9 for the roster with the given commands; t += 1.

        Returns the tick's facts and the S each roster agent reported (False
        for a missing command).
        """
        p = self.params
        idx = np.array(self.roster, dtype=np.int64)
        velocities: list[tuple[float, float]] = []
        s = []
        for i in self.roster:
            c = cmds.get(i)
            velocities.append(c.v if c is not None else (0.0, 0.0))
            s.append(bool(c is not None and c.s))
        v = rules.clip_commands(np.array(velocities, dtype=np.float64).reshape(-1, 2), p)
        if len(idx):
            self.x[idx] = phases.move(self.x[idx], v, p)
        # Phase 2 is the agents': each reported the S it held before its phase 4-8.
        facts = StepFacts(covered=self.covered, engaged=sum(s))
        self.tally.add(facts)
        self.previous = frozenset(self.roster)
        self.t += 1
        return facts, s
