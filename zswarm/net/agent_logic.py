"""One agent's process logic: messages and the time in, what to publish out.

This module owns when an agent acts, around its half of the step
(`agent_step.AgentStep`): on the world's Obs(t) it runs its own sighting and
publishes State(t); it gathers the others' states (directly, or the hub's
Bundle while a hub is alive: `reads_directly()`), decides and publishes
Cmd(t); given an Obs again, it sends again what it sent. In hardware mode
`zswarm.net.pilot.Pilot` drives its body, and it publishes Poses instead.
It reads no clock and touches no network (`agent_node` wires it).
docs/runtime.md, "Membership and clocks" and "The hub"; docs/faults.md,
"What is exact in lockstep"; docs/hardware.md, "One tick in hardware mode".
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

from zswarm import wire
from zswarm.net.agent_step import AgentStep, CandidateRows
from zswarm.net.counters import CounterReport
from zswarm.net.gather import FUTURE_TICKS, STALE_TICKS, StateStore, overslept
from zswarm.net.quarantine import Refusals
from zswarm.net.transport import LOG, Note, Out
from zswarm.params import Params
from zswarm.security.attest import AttestedDecision, Proofs, Verifier
from zswarm.security.plausible import Plausibility

if TYPE_CHECKING:  # a body's pilot is handed in: an agent without one never loads it
    from zswarm.net.pilot import Pilot

NOTHING: list[Out] = []  # returned, never changed: most messages cause no output
# Obs of this many consecutive ticks, all before the agent's own, make it
# follow them: the tick it is at came from a forged Obs far ahead.
BEHIND_TICKS = 3


class AgentLogic:
    def __init__(self, agent_id: int, params: Params, keys: wire.Keys, now: float, *,
                 use_hub: bool = False, stats_period: float = 1.0, pilot: Pilot | None = None,
                 verifier: Verifier | None = None, plausible: bool = True,
                 hub_grace: float = 0.0, wall_offset: float = 0.0,
                 authenticated: bool = False) -> None:  # fmt: skip
        """`authenticated`: every process logs in and the router's access
        control binds agent i's keys to agent i (quarantine.Refusals)."""
        self.id = agent_id
        self.wall_offset = wall_offset  # Unix time minus the logic's clock, for Event.wall
        self.event_key = keys.event(f"agent/{agent_id}")
        self.params = params
        self.keys = keys
        self.use_hub = use_hub
        # docs/deployment.md, Security: plausibility checks, and with the
        # world's key, only attested sightings adopted.
        self.plausible = Plausibility(params, poses=pilot is None) if plausible else None
        self.proofs = Proofs(agent_id, params.memory) if verifier is not None else None
        self.attested = (
            AttestedDecision(verifier, self.proofs, params.share, params.memory)
            if verifier is not None and self.proofs is not None else None
        )  # fmt: skip
        self.hub_alive = False
        # Until then (or its first Obs) a new hub-reading agent waits for the hub's token.
        self.hub_wait: float | None = now + hub_grace if use_hub and hub_grace > 0 else None
        self.subscribed_direct = False  # the driver reads the states directly now
        self.step = AgentStep(agent_id, params)
        self.drops = wire.Drops()
        self.store = StateStore(skip=agent_id)
        self.bundle: wire.Bundle | None = None  # the newest the hub sent
        self.from_bundle: wire.Bundle | None = None  # the bundle the candidates came from, if one
        self.pending: wire.Obs | None = None  # the tick not decided yet
        self.deadline = math.inf  # lockstep: decide at this time at the latest (the freeze timeout)
        self.world_gone = False  # the world's token left (it, or the router, is down): no deadline runs
        self.own: wire.State | None = None
        self.lockstep = True  # the clock of the newest Obs
        self.last_cmd: wire.Cmd | None = None  # sent again if the same Obs comes again
        self.cmds = 0
        self.counters = CounterReport(
            f"agent/{agent_id}", keys.stats(agent_id), self.drops, stats_period, now, params.steps - 1
        )
        self.refusals = Refusals(self.drops, self.store, keys.event(f"agent/{agent_id}"), wall_offset,
                                 lambda: self.step.t, authenticated=authenticated)  # fmt: skip
        self.state_key, self.cmd_key = keys.state(agent_id), keys.cmd(agent_id)
        self.done = False  # an agent serves until it is stopped
        self.pilot = pilot  # hardware mode: the agent's body
        self.behind, self.behind_t = 0, -2  # consecutive Obs older than its tick (`_behind`)

    # ------------------------------------------------------------ reading
    def reads_directly(self) -> bool:
        """Whether the agent wants the others' states directly (no hub to read)."""
        return not (self.use_hub and (self.hub_alive or self.hub_wait is not None))

    def switch_due(self) -> bool:
        return self.reads_directly() != self.subscribed_direct

    def reading_directly(self, direct: bool) -> list[Out]:
        """The driver's subscription to the states now is (or is not) in place;
        what to publish: starting to read directly in a lockstep tick, the
        agent's State once more (what it sent went to a hub that is gone, and
        the others, reading directly now too, need it)."""
        switched = direct and not self.subscribed_direct
        self.subscribed_direct = direct
        if switched and self.use_hub and self.own is not None and self.own.t == self.step.t:
            return self._own_again()
        return NOTHING

    # ----------------------------------------------------------- messages
    def on_obs(self, key: str, raw: bytes, now: float) -> list[Out]:
        p = self.params
        try:
            obs = wire.decode_obs(raw, self.keys.obs_id(key), p.arena, p.n_agents, p.n_targets)
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        w = self.refusals.writers  # open swarm: a second writer of the world's Obs is named
        said = w.check("world", "Obs", obs.t, (obs.x, obs.targets), now) if w is not None else NOTHING
        if said:
            return [*said, *self._obs(obs, now)]
        return self._obs(obs, now)

    def _obs(self, obs: wire.Obs, now: float) -> list[Out]:
        self.hub_wait = None  # the run is on: the states are needed now, from wherever they come
        if obs.t == self.step.t and self.own is not None and self.own.t == obs.t:
            return self._again(obs, now)
        if obs.t <= self.step.t and not obs.joined:
            if not self._behind(obs.t):
                return NOTHING  # an old tick
            # A stream of ticks behind this agent's: the tick it is at was no
            # world's (a forged Obs from far ahead); it follows its world again.
            why = f"the Obs of tick {self.step.t} was not the world's: back at tick {obs.t}"
            self.drops.add(wire.WireError("time", why))
        if obs.t < self.step.t:
            self.bundle = None  # a restarted world: the old run's bundles outrank its own
            if self.plausible is not None:
                self.plausible.forget()  # and its poses judge nobody's new ones
        out: list[Out] = []
        if self.pilot is not None:  # the body's pose, not the world's
            x, out = self.pilot.pose_for(obs.t, obs.lockstep, now)
            obs = wire.Obs(
                obs.t, obs.id, x, obs.targets, obs.roster, obs.joined, obs.lockstep, obs.wait, obs.proofs
            )
        state = self.step.observe(obs)
        if self.proofs is not None:
            self.proofs.observed(obs, state)
        self.pending, self.own, self.lockstep = obs, state, obs.lockstep
        self.deadline = math.inf if obs.lockstep and self.world_gone else now + obs.wait
        self.store.begin(obs.t)
        self.refusals.refresh(now)
        out = [*out, (self.state_key, state)]
        self._act(out, now)
        return out

    def _behind(self, t: int) -> bool:
        """Whether Obs(t), older than this agent's tick, is the BEHIND_TICKS-th
        of consecutive ticks so (a live world's, not a lone message)."""
        self.behind = self.behind + 1 if t == self.behind_t + 1 else 1
        self.behind_t = t
        return self.behind >= BEHIND_TICKS

    def _again(self, obs: wire.Obs, now: float) -> list[Out]:
        """The Obs of this tick came again: its State, and Cmd if decided, sent
        again; not decided yet, the Obs's roster is the one to wait for, and
        the wait starts again."""
        assert self.own is not None
        out: list[Out] = [(self.state_key, self.own)]
        pending = self.pending
        if pending is not None:
            if pending.lockstep:
                if obs.roster != pending.roster:
                    self.pending = replace(pending, roster=obs.roster)
                self.deadline = math.inf if self.world_gone else now + obs.wait
                self._act(out, now)
            return out
        last = self.last_cmd
        if last is not None and last.t == self.own.t:
            out += [(self.cmd_key, last)] if self.pilot is None else self.pilot.again()
        return out

    def on_state(self, key: str, raw: bytes, now: float) -> list[Out]:
        try:
            sender = self.keys.agent_id(key, "state")
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        return self.refusals.take(sender, now, lambda: self._state(raw, sender, now), self._decided)

    def _state(self, raw: bytes, sender: int, now: float) -> None:
        p = self.params
        st = wire.decode_state(raw, sender, p.arena, p.n_agents)
        if st.id == self.id:  # its own States never come back (remote only): another wrote it
            raise wire.WireError("id", f"a State in agent {self.id}'s name, not from it")
        self.refusals.accept(st, self.plausible, now)

    def on_bundle(self, key: str, raw: bytes, now: float) -> list[Out]:
        try:
            b = wire.decode_bundle(raw, self.params.arena, self.params.n_agents)
            if self.step.t >= 0 and b.t > self.step.t + FUTURE_TICKS:
                # Kept, it would outrank every honest bundle to come.
                raise wire.WireError(
                    "time", f"Bundle of tick {b.t} while this agent is at tick {self.step.t}"
                )
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        if self.bundle is None or b.t >= self.bundle.t:
            self.bundle = b
        return self._decided(now)

    def on_alive(self, key: str, present: bool, now: float) -> list[Out]:
        try:
            self.store.presence(self.keys.agent_id(key, "alive"), present)
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        out = self._own_again() if present else []
        self._act(out, now)  # a departure may complete the barrier
        return out

    def on_world(self, key: str, present: bool, now: float) -> list[Out]:
        """The world's token: while it is gone (the world or the router is
        down) the freeze timeout does not run; when it is back, it starts again."""
        self.world_gone = not present
        pending = self.pending
        if pending is not None and pending.lockstep:
            self.deadline = now + pending.wait if present else math.inf
        return NOTHING

    def on_hub(self, key: str, present: bool, now: float) -> list[Out]:
        came = present and not self.hub_alive
        self.hub_alive = present
        out = self._own_again() if came else []
        if came and self.use_hub and not self.subscribed_direct:
            # Said here, when the token comes: an agent that never read directly
            # has no switch for its driver to report.
            out.append((LOG, Note("reading the hub's bundles")))
        return out

    def _own_again(self) -> list[Out]:
        """This tick's State once more, for a process whose token just came.

        Its token is declared after its subscriptions, so it gets this copy. It
        may have missed the first: in peer mode the link between two agents can
        open after the world's Obs(t) reached both (the world starts once it sees
        every token, not once every pair of agents is linked), and a State sent
        before it is lost. A hub restarted mid-tick is in the same place. Only
        in lockstep, where a decision waits for this tick's states; in real
        time the next tick's State comes soon enough, and N agents answering
        every join would cost N^2 deliveries.
        """
        own = self.own
        return [(self.state_key, own)] if own is not None and self.lockstep else []

    # ----------------------------------------------------------- the clock
    def wake_at(self) -> float:
        if self.switch_due():
            return -math.inf
        obs = self.pending
        due = self.counters.due if self.hub_wait is None else min(self.counters.due, self.hub_wait)
        if self.pilot is not None:
            due = min(due, self.pilot.wake_at(obs is None))
        return min(due, self.deadline) if obs is not None and obs.lockstep else due

    def on_time(self, now: float) -> list[Out]:
        if self.hub_wait is not None and now >= self.hub_wait:
            self.hub_wait = None  # no hub came: read directly (the driver switches)
        out: list[Out] = []
        obs = self.pending
        if obs is not None and obs.lockstep and now >= self.deadline and overslept(now, self.deadline):
            self.deadline = now + obs.wait  # the agent was stopped: its queue first
        elif obs is not None and obs.lockstep and now >= self.deadline:
            missing = 0 if self.ready() else self.store.missing(obs.roster, excuse_gone=False)
            out += self._command(self.decide(), now)
            if missing:
                out.append(self._partial_event(obs, missing, now))
        if self.pilot is not None:
            out += self.pilot.on_time(now, self.pending is None, self.step.t + 1)
        report = self.counters.report(now, self.step.t)
        return out + report if report else out

    # ------------------------------------------------------------ decision
    def _decided(self, now: float) -> list[Out]:
        if self.pending is None:
            return NOTHING
        out: list[Out] = []
        self._act(out, now)
        return out

    def _act(self, out: list[Out], now: float) -> None:
        """Decide the pending tick if it can be decided now: real time at
        once, on what is here; lockstep once every state of the tick (or its
        bundle) is in."""
        obs = self.pending
        if obs is not None and (not obs.lockstep or self.ready()):
            out += self._command(self.decide(), now)

    def _command(self, cmd: wire.Cmd, now: float) -> list[Out]:
        """A decision for the world (Cmd), or in hardware mode for the body;
        with the run's last, the counters (`CounterReport.at_tick`)."""
        out: list[Out] = [(self.cmd_key, cmd)] if self.pilot is None else self.pilot.command(cmd, now)
        return out + self.counters.at_tick(now, cmd.t)

    def on_body(self, key: str, raw: bytes, now: float) -> list[Out]:
        """Hardware mode: the body has news (a pose it was waiting for, a fault)."""
        if self.pilot is None:
            return NOTHING
        return self.pilot.on_body(now)

    def _partial_event(self, obs: wire.Obs, missing: int, now: float) -> Out:
        """A lockstep tick decided at the freeze timeout: from it on the run may
        differ from the simulator's."""
        why = (
            f"agent {self.id} decided tick {obs.t} at its freeze timeout ({obs.wait:g} s) without"
            f" {missing} roster state(s)"
        )
        detail: dict[str, int | float | str | bool] = {
            "missing": missing, "exact": False, "may_differ_from": obs.t, "why": why,
        }  # fmt: skip
        wall = max(now + self.wall_offset, 0.0)
        return (
            self.event_key,
            wire.Event(obs.t, wall, f"agent/{self.id}", "partial_decision", f"agent/{self.id}", detail),
        )

    def shutdown(self) -> list[Out]:
        """The process is leaving: in hardware mode, stop the body first."""
        return self.pilot.shutdown() if self.pilot is not None else NOTHING

    def bundle_of_tick(self) -> wire.Bundle | None:
        obs, b = self.pending, self.bundle
        assert obs is not None
        return b if b is not None and b.t == obs.t else None

    def ready(self) -> bool:
        obs = self.pending
        assert obs is not None
        if self.bundle_of_tick() is not None:
            return True
        # While it reads the hub no states come, and counting the missing
        # ones (the roster's N ids) at every Obs would be wasted.
        return self.reads_directly() and self.store.missing(obs.roster, excuse_gone=False) == 0

    def candidates(self) -> CandidateRows:
        obs, own, b = self.pending, self.own, self.bundle
        assert obs is not None and own is not None
        oldest = obs.t if obs.lockstep else obs.t - STALE_TICKS
        self.from_bundle = b
        if b is not None and b.t == obs.t:
            return CandidateRows.of_bundle(b, own, oldest)
        if b is not None and not obs.lockstep and not self.reads_directly() and oldest <= b.t < obs.t:
            # Real time: the newest bundle still beats reading directly. Only
            # agents still in the roster and not known to have left, as
            # reading directly would give.
            return CandidateRows.of_bundle(b, own, oldest, set(obs.roster) - self.store.gone)
        self.from_bundle = None
        return CandidateRows.of_states([own, *self.store.gathered(obs.roster, obs.lockstep)])

    def decide(self) -> wire.Cmd:
        """The command of the pending tick, on what is here now."""
        obs = self.pending
        assert obs is not None
        if obs.lockstep and not self.ready():
            missing = self.store.missing(obs.roster, excuse_gone=False)
            self.drops.partial(f"decided tick {obs.t} at the freeze timeout without {missing} state(s)")
        rows = self.candidates()
        self.pending = None
        self.deadline = math.inf
        self.cmds += 1
        if self.attested is None:
            self.last_cmd = cmd = self.step.decide(obs.t, rows)
            return cmd
        step, before = self.step, self.step.mem

        def decide(cands: CandidateRows) -> tuple[wire.Cmd, object]:
            step.mem = before
            return step.decide(obs.t, cands), step.mem

        def refuse(what: str) -> None:
            self.drops.add(wire.WireError("attest", what))

        def vouchers() -> dict[int, tuple[int, bytes]]:  # asked only when an adopted offer is checked
            if self.from_bundle is not None:  # the hub's copy of each State's attestation
                return self.from_bundle.vouchers()
            return {st.id: (st.origin, st.proof) for st in self.store.gathered(obs.roster, obs.lockstep)}

        self.last_cmd = cmd = self.attested.decide(decide, before, rows, obs.t, vouchers, refuse)
        return cmd
