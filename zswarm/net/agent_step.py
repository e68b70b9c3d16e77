"""One agent's half of the reference step, without I/O and without numpy.

This module owns the agent's part of the split described in `split`: its
memory, its phases 2 and 3 (its S, its own sighting) and the State it
publishes (`AgentStep.observe`), and phase 4-8 from the candidates' rows
(`AgentStep.decide`), in the order of `zswarm.core.phases.ORDER`. Phase
4-8 is the strategy's that the parameter `strategy` names
(`zswarm.core.strategy`: the paper's by default, loaded once at start-up).
It touches plain Python floats only (`zswarm.core.one_agent`), so an agent
of the paper's strategy never loads numpy. docs/runtime.md, "Logic and drivers".
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from zswarm.core import one_agent as one
from zswarm.core import strategy
from zswarm.core.constants import NONE
from zswarm.params import Params
from zswarm.wire import Bundle, Cmd, Obs, State


class AgentStep:
    """One agent's memory and its half of the step.

    It steps its single row with `zswarm.core.one_agent` (plain floats,
    bit-identical to the array rules, and much faster on one row than numpy),
    and decides with its strategy (`zswarm.core.strategy.decide`), whose own
    state it keeps beside the row.
    """

    def __init__(self, agent_id: int, params: Params) -> None:
        params.require_sync("the live swarm (zswarm agent)")
        self.id = agent_id
        self.params = params
        self.rule = strategy.load(params.strategy)
        self.mem: one.Row | None = None
        self.t = -1
        self.reported = False  # phase 2: the S its Cmd of tick t reports
        self.state: Any = None  # the strategy's own, after its last decision
        self.before: Any = None  # and before this tick's: a decision made again starts from it
        self.seen: list[tuple[int, float, float]] = []  # the targets within rho this tick

    def fresh(self, x: tuple[float, float]) -> one.Row:
        """The initial memory (as `initial_agents` gives it) at pose x."""
        return one.Row(
            id=self.id, x=x, v=(0.0, 0.0), a_r=self.params.a_r_min, p_self=(0.0, 0.0), t_self=NONE,
            p_att=(0.0, 0.0), t_att=NONE, tracking=False,
        )  # fmt: skip

    def observe(self, obs: Obs) -> State:
        """Phases 2 and 3 on the world's observation; returns what to publish."""
        p, t = self.params, obs.t
        m = self.mem
        if m is None or obs.joined:
            mem = self.fresh(obs.x)
            self.state = self.rule.start(self.id, p)
        else:  # as dataclasses.replace(m, x=obs.x), which costs ten times more
            mem = one.Row(m.id, obs.x, m.v, m.a_r, m.p_self, m.t_self, m.p_att, m.t_att, m.tracking)
        self.reported = one.engagement_one(mem)
        self.seen = seen = sorted(obs.targets)
        self.before = self.state
        mem = one.sight_one(mem, [(a, b) for _, a, b in seen], t, p)
        share_p, share_t = one.shared_memory_one(mem, t, p)
        self.mem = mem
        self.t = t
        return State(
            t=t, id=self.id, x=obs.x, a_r=mem.a_r, s=mem.tracking,
            own=(mem.p_self[0], mem.p_self[1], mem.t_self), offer=(share_p[0], share_p[1], share_t),
        )  # fmt: skip

    def decide(self, t: int, cands: CandidateRows) -> Cmd:
        """Phase 4-8 from the candidates' rows (this agent's included)."""
        assert self.mem is not None and t == self.t, "decide() follows observe() of the same tick"
        view = strategy.View(t, self.params, self.mem, cands.ids, cands.rows, cands.share_t, self.seen)
        self.mem, self.state = strategy.decide(self.rule, view, self.before)
        return Cmd(t=t, id=self.id, v=self.mem.v, s=self.reported)


@dataclass(slots=True)
class CandidateRows:
    """The rows an agent picks its neighbours from, sorted by id, the agent among them.

    `rows` is flat, four numbers per candidate (x0, x1, offered p0, p1), and
    `share_t` the offered stamps: the layout of a Bundle, so that an agent
    deciding on the hub's bundle reads its columns as they were decoded.
    Python sequences, not arrays: one agent's step runs on Python floats.
    """

    ids: Sequence[int]
    rows: Sequence[float]
    share_t: Sequence[int]

    def with_share_t(self, share_t: Sequence[int]) -> CandidateRows:
        """The same rows with these offered stamps."""
        return CandidateRows(self.ids, self.rows, share_t)

    @classmethod
    def of_states(cls, states: Iterable[State]) -> CandidateRows:
        ordered = sorted(states, key=lambda st: st.id)
        rows: list[float] = []
        for st in ordered:
            rows += (st.x[0], st.x[1], st.offer[0], st.offer[1])
        return cls([st.id for st in ordered], rows, [st.offer[2] for st in ordered])

    @classmethod
    def of_bundle(
        cls, bundle: Bundle, own: State, oldest: int, allowed: set[int] | None = None
    ) -> CandidateRows:
        """The bundle's rows of tick `oldest` or newer (and, given `allowed`, of
        those ids only), and the agent itself.

        The agent's own row is taken from `own` when the bundle leaves it out
        and otherwise left as the hub sent it: `decide_one` needs its place
        among the candidates but never reads it (an agent is not its own
        neighbour, and it offers itself its local memory).
        """
        me = own.id
        b = bundle
        every = (not b.ticks or min(b.ticks) >= oldest) and (allowed is None or allowed.issuperset(b.ids))
        if every:  # always so in lockstep: the bundle's own columns
            q = bisect.bisect_left(b.ids, me)
            if q < len(b.ids) and b.ids[q] == me:
                return cls(b.ids, b.rows, b.offer_t)
            ids, rows, share_t = list(b.ids), list(b.rows), list(b.offer_t)
        else:
            ids, rows, share_t = [], [], []
            for q, (i, tk, st) in enumerate(zip(b.ids, b.ticks, b.offer_t, strict=True)):
                if i == me or (tk >= oldest and (allowed is None or i in allowed)):
                    ids.append(i)
                    rows += b.rows[4 * q : 4 * q + 4]
                    share_t.append(st)
            q = bisect.bisect_left(ids, me)
            if q < len(ids) and ids[q] == me:
                return cls(ids, rows, share_t)
        ids.insert(q, me)
        rows[4 * q : 4 * q] = (own.x[0], own.x[1], own.offer[0], own.offer[1])
        share_t.insert(q, own.offer[2])
        return cls(ids, rows, share_t)
