"""The world's process logic: membership, the two clock modes, the barrier,
late commands and the per-tick facts, around `split.WorldStep`.

It reads no clock and touches no network (`world_node` wires it): each
method takes the time, and `wake_at` says when `on_time` must run next;
every tick opens and closes in `on_time`, on the main thread. It also owns
the planned membership (`PlannedRoster`), the checkpoints, the router's
loss and hardware mode's virtual-target server. The rules are in
docs/runtime.md, "Membership and clocks", "The reading model" and "Faults
the runtime survives"; docs/faults.md, "What is exact in lockstep" and
"Faults between ticks"; docs/hardware.md, "One tick in hardware mode".
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from zswarm import wire
from zswarm.core.membership import Membership
from zswarm.core.step import StepFacts, Tally
from zswarm.net.checkpoint import CHECKPOINT, Checkpoint
from zswarm.net.gather import overslept
from zswarm.net.split import WorldStep
from zswarm.net.transport import LOG, Encoded, Note, Out
from zswarm.net.writers import SecondWriters
from zswarm.params import Params
from zswarm.security.attest import Signer

# Lockstep: agents wait for each other's states at most this fraction of the
# deadline, so a missing peer still leaves them time to send their command.
AGENT_WAIT_LOCKSTEP = 0.5
# Lockstep: the hub waits at most this fraction of the agents' wait, so that
# a bundle missing a state still leaves agents time to decide.
HUB_WAIT_LOCKSTEP = 0.8
# Real time: the hub waits at most this fraction of a period for the tick's
# states; agents use the bundle at the next tick.
HUB_WAIT_REALTIME = 0.5
END_WAIT = 2.0  # seconds, after the final tick, for the monitor to log it and leave
MONITOR_RETURN_WAIT = 10.0  # seconds, after the final tick, for a monitor to come back (`wait_monitor`)
RESUME_WAIT = 5.0  # seconds a resumed world waits for the agents of its last roster
# Lockstep: the shortest time anyone waits for a tick's states (the hub's),
# as a fraction of the deadline. A world down for longer may have left some
# deciding its tick without them.
STATES_WAIT_LOCKSTEP = HUB_WAIT_LOCKSTEP * AGENT_WAIT_LOCKSTEP
RESUME_MARGIN = 0.05  # seconds, of that wait, left for the resent Obs and the states to travel
READMIT_WAIT = 5.0  # seconds, after the router is back, for the agents alive before the cut to return
# Lockstep: the default --deadline, the freeze timeout. Nobody waits for a
# departure by timer (tokens say it: a killed process within milliseconds,
# a frozen or cut-off one within a lease), so the deadline only bounds a
# tick whose agent is alive by its token but does not answer.
DEFAULT_DEADLINE = 10.0
# Lockstep: an open tick still waiting this long after its Obs went out
# sends them again (to every agent of its roster), doubling up to
# RESEND_MAX: whatever was lost (to a hub that died, a router that
# restarted) comes again. Resending changes nothing but the time.
RESEND_AFTER = 2.0
RESEND_MAX = 8.0
# Lockstep: after the hub's token leaves, the open tick's Obs again this
# soon (then doubling): the agents read each other directly from then on,
# and need the States that went to the hub.
HUB_RESEND = 0.1
HOLD_WAIT = 30.0  # seconds a tick waits for the plan's membership, then opens with an error
# After an agent's token leaves the world acts on it only this much later:
# when the router dies, its token and every agent's leave in one burst, in
# any order, and a departure seen first must not close or open a tick.
SETTLE = 0.03

NOTHING: list[Out] = []  # returned, never changed


def _ids(ids: Sequence[int]) -> str:
    return ",".join(map(str, ids))


def _awaited(leaving: Sequence[int], coming: Sequence[int], faults: Sequence[str] = ()) -> str:
    parts = [f"agent(s) {_ids(leaving)} to leave"] if leaving else []
    parts += [f"agent(s) {_ids(coming)} to come"] if coming else []
    parts += [f"fault(s) {', '.join(faults)} to be applied"] if faults else []
    return " and ".join(parts) or "nothing"


class Schedule:
    """When real-time ticks close: on a fixed schedule of `period` seconds,
    but never sooner than `min_window` of a period after the tick opened.

    Why the floor: on a busy machine the world itself can wake tens of
    milliseconds late, and a tick it opens late would leave its agents only
    what remains of the period. Such a tick is stretched instead, and the
    following ones are shorter (down to `min_window`) until the schedule is
    caught up; more than a period behind, the schedule restarts rather than
    bursting.
    """

    def __init__(self, period: float, start: float, min_window: float = 0.9) -> None:
        self.period = period
        self.min_window = min_window
        self.boundary = start  # the scheduled close of the last tick
        self.stretched = 0  # ticks that closed after their scheduled close

    def close(self, opened: float) -> float:
        """The close of the next tick, which opened at `opened`."""
        self.boundary += self.period
        closes = max(self.boundary, opened + self.min_window * self.period)
        if closes > self.boundary:
            self.stretched += 1
        return closes

    def closed(self, now: float) -> None:
        """After a tick closed (at `now`): restart the schedule if a period behind."""
        if now > self.boundary + self.period:
            self.boundary = now


class HardwareWorldStep(WorldStep):
    """The world's half of the step in hardware mode: agents are where they
    report they are (`reported`, set from their Pose messages), and only the
    targets move. Step 9 is the agents' own: the world only records the S
    they reported."""

    def __init__(self, params: Params, targets_at: Sequence[tuple[float, float]] | None = None) -> None:
        super().__init__(params)
        self.reported: dict[int, tuple[float, float]] = {}
        if targets_at is not None:
            y = np.array(targets_at, dtype=np.float64).reshape(-1, 2)
            if len(y) != params.n_targets:
                raise ValueError(f"{len(y)} target position(s) for J = {params.n_targets} targets")
            self.targets = replace(self.targets, y=y)

    def _place(self, ids: Sequence[int]) -> None:
        for i in ids:
            where = self.reported.get(i)
            if where is not None:
                self.x[i] = where

    def observe(self, roster: Sequence[int], lockstep: bool, wait: float) -> list[wire.Obs]:
        self._place(roster)
        return super().observe(roster, lockstep, wait)

    def advance(self, cmds: Mapping[int, wire.Cmd]) -> tuple[StepFacts, list[bool]]:
        roster = self.roster
        # Zero velocities: the base step then only counts S and t (its clamp
        # of the standing agents is undone by the reported poses).
        still = {i: wire.Cmd(c.t, c.id, (0.0, 0.0), c.s) for i, c in cmds.items()}
        out = super().advance(still)
        self._place(roster)
        return out


class PlannedRoster:
    """Who the plan has in the arena at each tick, and what a tick at which
    that changes waits for (the module's "Planned membership")."""

    def __init__(self, members: Membership) -> None:
        self.members = members
        n = members.n_agents
        # Agents whose token went since they were last in a roster; at the
        # start nobody was in one, and a restarted world has seen no one yet.
        self.gone: set[int] = set(range(n))
        self.changes = {s for _, s, _ in members.outages} | {e for *_, e in members.outages if e is not None}

    def planned(self, t: int) -> set[int]:
        return {int(i) for i in np.flatnonzero(self.members.alive(t))} if t >= 0 else set()

    def roster(self, t: int, present: set[int]) -> list[int]:
        """Tick t's roster: those present whom the plan has in the arena."""
        return sorted(present & self.planned(t))

    def left(self, i: int) -> None:
        self.gone.add(i)

    def admitted(self, roster: Sequence[int]) -> None:
        self.gone.difference_update(roster)

    def awaited(self, t: int, present: set[int], first: bool) -> tuple[list[int], list[int]]:
        """Before tick t opens: the agents still to leave and those still to
        come; none of either and it may open. `first`: the run's first tick
        (nobody was in before it)."""
        if t not in self.changes:  # tick 0 is one when someone is out from it
            return [], []
        now = self.planned(t)
        before = set() if first else self.planned(t - 1)
        leaving = sorted(i for i in before - now if i not in self.gone)
        coming = sorted((now - before) - present)
        return leaving, coming


class Phase(enum.Enum):
    WAITING = "waiting for agents"
    RUNNING = "running"
    ENDING = "ending"
    DONE = "done"


class WorldLogic:
    def __init__(
        self, params: Params, keys: wire.Keys, now: float, *, rate: float | None = None,
        deadline: float = DEFAULT_DEADLINE, pace: float | None = None, wait_agents: int | None = None,
        wait_monitor: bool = False, start_timeout: float = 60.0, wall_offset: float = 0.0,
        checkpoints: bool = False, fingerprint: str = "", resume: Checkpoint | None = None,
        hardware: bool = False, targets_at: Sequence[tuple[float, float]] | None = None,
        signer: Signer | None = None, members: Membership | None = None,
        holds: Sequence[tuple[int, str, str]] = (), lease: float = 1.0, authenticated: bool = False,
    ) -> None:  # fmt: skip
        """`authenticated`: every process logs in (as AgentLogic's); else a
        second writer of an agent's Cmd is named (`writers.SecondWriters`)."""
        self.params = params
        self.signer = signer  # attests every sighting it reports (zswarm.security.attest)
        self.keys = keys
        self.hardware = hardware
        self.step: WorldStep = HardwareWorldStep(params, targets_at) if hardware else WorldStep(params)
        if targets_at is not None and not hardware:
            raise ValueError("target positions at the start are a hardware-mode option")
        self.wall_offset = wall_offset  # Unix time minus the logic's clock, for Event.wall
        self.checkpoints, self.fingerprint = checkpoints, fingerprint
        self.event_key = keys.event("world")
        self.writers = None if authenticated else SecondWriters("world", self.event_key, wall_offset)
        self.rate, self.deadline, self.pace = rate, deadline, pace
        self.lockstep = rate is None
        if members is not None and (not self.lockstep or hardware or members.n_agents != params.n_agents):
            raise ValueError("a planned membership needs a lockstep world of as many agents (not real time)")
        self.planned = PlannedRoster(members) if members is not None else None
        # Planned faults on services, by the tick they land before: the origins
        # of those up has not said are applied yet; and which are on the
        # router or the world itself (a readmit stands for them).
        self.fault_holds: dict[int, set[str]] = {}
        self.cutting: set[str] = set()
        for t, origin, subject in holds:
            if resume is None or t > resume.t:
                self.fault_holds.setdefault(t, set()).add(origin)
            if subject in ("router", "world"):
                self.cutting.add(origin)
        self.faults_applied: set[str] = set()  # origins of the faults up said it applied
        self.lease = lease  # seconds: how long a stopped process's token may outlive it
        self.holding = False  # the next tick waits for the plan's membership
        self.hold_deadline = math.inf
        # A new run's first tick waits for everyone the plan has in; a resumed
        # one waits for its last roster (RESUME_WAIT) and then as any tick.
        self.first_open = resume is None
        self.want_agents = params.n_agents if wait_agents is None else wait_agents
        if members is not None:  # those out at tick 0 may be gone already; tick 0's hold waits for all
            self.want_agents = min(self.want_agents, int(members.alive(0).sum()))
        self.want_monitor = wait_monitor
        self.start_deadline = now + start_timeout
        self.phase = Phase.WAITING
        self.drops = wire.Drops()
        self.alive: set[int] = set()
        self.monitors = 0
        self.late_ticks = 0
        self.late_cmds = 0  # lockstep: commands that missed their tick (discarded)
        self.started = self.ended = math.nan
        self.run_started_wall = math.nan  # Unix time the run's first tick opened, across world restarts
        self.end_deadline = math.inf
        self.monitor_done = False  # a monitor said it logged the end (`log_end`)
        self.final: wire.Tick | None = None  # the final tick's facts, once closed
        self.obs_keys = [keys.obs(i) for i in range(params.n_agents)]
        # The open tick
        self.open = False
        self.began = 0.0  # when it opened
        self.closed_at = math.nan  # when the last tick closed (for the checkpoint's wall time)
        self.cmds: dict[int, wire.Cmd] = {}  # lockstep: the commands of the open tick
        self.waiting: set[int] = set()  # lockstep: roster agents whose command has not come
        self.tick_deadline = math.inf  # lockstep
        self.next_open = -math.inf  # lockstep with pace: the next tick opens then
        self.unsent: wire.Tick | None = None  # lockstep: the closed tick's facts, sent after the next Obs
        self.schedule: Schedule | None = None  # real time
        self.closes = math.inf  # real time: when the open tick closes
        self.newest: dict[int, wire.Cmd] = {}  # real time: each agent's newest command not applied
        self.applied: dict[int, int] = {}  # real time: the tick of each agent's last applied command
        self.fresh: set[int] = set()  # real time: agents whose command of the open tick came
        self.settle_until = -math.inf  # a departure was seen: no tick closes or opens before then
        self.departed: dict[int, float] = {}  # agent -> when its token left, in the open tick
        self.left_at: dict[int, float] = {}  # agent -> when its token last left
        self.expected: tuple[
            int, ...
        ] = ()  # lockstep: the roster of the open tick's Obs (whose states count)
        self.unannounced: set[int] = set()  # lockstep: left the open tick, not yet taken out of its roster
        self.resend_at = math.inf  # lockstep: the open tick's Obs go out again then
        self.resend_gap = RESEND_AFTER
        self.before_cut: set[int] = set()  # the agents alive before the router was lost
        self.router_seen = False  # a router's token was seen: its loss means being cut off
        self.cut_off = False  # the router's token is gone: hold everything
        self.readmit_deadline = math.inf  # the router is back: resend the open tick then at the latest
        self.resumed: Checkpoint | None = resume
        self.roster_msg = wire.Roster(0, (), self.lockstep, 0.0)  # the open tick's, kept for a readmit
        self.sent_obs: list[wire.Obs] = []
        if resume is not None:
            self._restore(resume, now, start_timeout)

    def _restore(self, cp: Checkpoint, now: float, start_timeout: float) -> None:
        step = self.step
        step.t, step.x, step.targets = cp.t, cp.x.copy(), cp.targets.copy()
        step.tally = Tally(steps=cp.steps, covered=cp.covered_sum, engaged=cp.engaged_sum)
        step.previous = frozenset(cp.previous)
        step.roster = cp.previous
        self.late_ticks, self.late_cmds = cp.late_ticks, cp.late_cmds
        self.run_started_wall = cp.started_wall
        self.want_agents = min(self.want_agents, len(cp.previous))
        self.start_deadline = now + min(start_timeout, RESUME_WAIT)

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    @property
    def mode(self) -> str:
        return "lockstep" if self.rate is None else f"real-time {self.rate} Hz"

    # ----------------------------------------------------------- messages
    def on_alive(self, key: str, present: bool, now: float) -> list[Out]:
        try:
            i = self.keys.agent_id(key, "alive")
            if i >= self.params.n_agents:
                raise wire.WireError("id", f"token of agent {i} outside [0, {self.params.n_agents})")
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        if present == (i in self.alive):
            return NOTHING
        if present:
            self.alive.add(i)
        else:
            self.alive.discard(i)
            if self.hardware:  # its pose is news again when it returns
                self._hardware_step().reported.pop(i, None)
            if self.cut_off:
                return NOTHING  # the router's doing: the readmit says who is back
            self.left_at[i] = now
            if self.planned is not None:
                self.planned.left(i)
            if self.phase is Phase.RUNNING:
                if i in self.waiting:
                    self.waiting.discard(i)  # left mid-tick: the barrier lets it go
                    self.departed[i] = now
                    if self.lockstep:
                        self.unannounced.add(i)  # and the roster the others wait on, once settled
                if self.router_seen:  # no router, no burst to wait for
                    self.settle_until = now + SETTLE
        if self.cut_off or self.readmit_deadline < math.inf:
            return NOTHING  # the router's doing, not the agent's: readmit says it
        return [self._event("agent_join" if present else "agent_leave", f"agent/{i}", now)]

    def on_router(self, key: str, present: bool, now: float) -> list[Out]:
        if present:
            was_cut = self.cut_off
            self.router_seen, self.cut_off = True, False
            if was_cut and self.phase is Phase.RUNNING:
                self.readmit_deadline = now + READMIT_WAIT
                return [(LOG, Note("the router is back: waiting for the agents to return"))]
            return NOTHING
        if not self.router_seen or self.phase is not Phase.RUNNING:
            return NOTHING
        self.cut_off = True
        self.readmit_deadline = math.inf
        # Departures of the same burst were the router's: back into the
        # barrier, and among those to come back.
        burst = {i for i, when in self.left_at.items() if when >= now - SETTLE}
        self.waiting |= {i for i in burst if i in self.departed}
        self.unannounced -= burst
        if self.planned is not None:
            self.planned.gone -= burst
        self.before_cut |= self.alive | burst
        return [(LOG, Note(f"the router is gone at tick {self.step.t}: holding the run"))]

    def on_hub(self, key: str, present: bool, now: float) -> list[Out]:
        """The hub's token. A hub that comes mid-tick (restarted) gets the open
        tick's Roster (agents send it their States when its token comes); when
        it leaves, the waiting agents get their Obs again soon, then as
        RESEND_AFTER says: reading each other directly now, they need the
        States that went to the hub."""
        if not (self.lockstep and self.open and self.phase is Phase.RUNNING) or self.cut_off:
            return NOTHING
        if present:
            return [(self.keys.roster, self.roster_msg)]
        if self.waiting:
            self.resend_at, self.resend_gap = min(self.resend_at, now + HUB_RESEND), HUB_RESEND
        return NOTHING

    def on_up_event(self, key: str, raw: bytes, now: float) -> list[Out]:
        """An Event of `up`: a fault it applied (a hold for a planned fault on a service ends)."""
        try:
            ev = wire.decode_event(raw, "up")
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        origin = ev.detail.get("origin")
        if ev.kind.startswith("fault_") and isinstance(origin, str):
            self.faults_applied.add(origin)
        return NOTHING

    def _event(self, kind: str, subject: str, now: float, **detail: int | float | str | bool) -> Out:
        t = self.step.t if self.phase is not Phase.WAITING else -1
        wall = max(now + self.wall_offset, 0.0)
        return (self.event_key, wire.Event(t, wall, "world", kind, subject, detail))

    def on_monitor(self, key: str, present: bool, now: float) -> list[Out]:
        self.monitors += 1 if present else -1
        if present and self.phase is Phase.ENDING and self.final is not None:
            # Back at the end (restarted, or cut off): the final Tick again
            # tells it how far the run went, and it fills its gap from the
            # tick history meanwhile.
            self.end_deadline = max(self.end_deadline, now + 3 * END_WAIT)
            return [(self.keys.tick, self.final)]
        return NOTHING

    def on_monitor_event(self, key: str, raw: bytes, now: float) -> list[Out]:
        """A monitor's Event: `log_end` says it logged the final tick."""
        try:
            ev = wire.decode_event(raw, "monitor")
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        if ev.kind == "log_end":
            self.monitor_done = True
        return NOTHING

    def _awaits_monitor(self) -> bool:
        """At the end: a monitor is still to log the final tick (it is alive, or
        with `wait_monitor` may come back: a token gone at the end may be a
        monitor frozen or cut off, not one that logged the end and left)."""
        if self.monitor_done:
            return False
        return self.want_monitor or self.monitors > 0

    def on_cmd(self, key: str, raw: bytes, now: float) -> list[Out]:
        try:
            c = wire.decode_cmd(raw, self.keys.agent_id(key, "cmd"), self.params.n_agents)
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        said = self.writers.check(f"agent/{c.id}", "Cmd", c.t, (c.v, c.s), now) if self.writers else NOTHING
        if not self.open:
            if self.phase is Phase.RUNNING and self.lockstep and c.t < self.step.t:
                self.late_cmds += 1  # between paced ticks: its tick has closed
            return said
        self._take(c, count_late=True)
        return said

    def on_pose(self, key: str, raw: bytes, now: float) -> list[Out]:
        """Hardware mode: an agent's pose; Pose(t + 1) ends its part of tick t."""
        p = self.params
        try:
            pose = wire.decode_pose(raw, self.keys.agent_id(key, "pose"), p.arena, p.n_agents)
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        # Kept even before its token is seen (the two travel apart); only
        # agents alive take part (`_present`).
        self._hardware_step().reported[pose.id] = pose.x
        if self.open and pose.t >= 1:
            # A pose sent again while the agent waits is no late command.
            self._take(wire.Cmd(pose.t - 1, pose.id, pose.v, pose.s), count_late=False)
        return NOTHING

    def _hardware_step(self) -> HardwareWorldStep:
        assert isinstance(self.step, HardwareWorldStep)
        return self.step

    def _present(self) -> set[int]:
        """The agents in the arena: alive (and in hardware mode, with a known pose)."""
        if not self.hardware:
            return self.alive
        return self.alive & self._hardware_step().reported.keys()

    def _take(self, c: wire.Cmd, count_late: bool) -> None:
        """A command (or what a Pose says of one) for the open tick."""
        t = self.step.t
        if self.lockstep:
            if c.t == t and c.id in self.waiting:
                self.cmds[c.id] = c
                self.waiting.discard(c.id)
            elif c.t < t and count_late:
                self.late_cmds += 1
        elif c.t <= t and c.t > self.applied.get(c.id, -1):
            prev = self.newest.get(c.id)
            if prev is None or c.t > prev.t:
                self.newest[c.id] = c
            if c.t == t:
                self.fresh.add(c.id)

    # ----------------------------------------------------------- the clock
    def ready_to_start(self) -> bool:
        return len(self._present()) >= self.want_agents and (not self.want_monitor or self.monitors >= 1)

    def wake_at(self) -> float:
        phase = self.phase
        if phase is Phase.RUNNING:
            if self.cut_off:
                return math.inf
            if self.readmit_deadline < math.inf:
                return -math.inf if self._readmitted() else self.readmit_deadline
            return max(self._wake_running(), self.settle_until)
        if phase is Phase.WAITING:
            return -math.inf if self.ready_to_start() else self.start_deadline
        if phase is Phase.ENDING:
            return self.end_deadline if self._awaits_monitor() else -math.inf
        return -math.inf

    def _wake_running(self) -> float:
        if not self.lockstep:
            return self.closes
        if self.open:
            if not self.waiting or self.unannounced:
                return -math.inf  # (after SETTLE: on_time waits for it)
            return min(self.tick_deadline, self.resend_at)
        if self.holding:
            return -math.inf if self._hold_over() else self.hold_deadline
        return self.next_open

    def on_time(self, now: float) -> list[Out]:
        phase = self.phase
        if phase is Phase.RUNNING:
            if self.cut_off or now < self.settle_until:
                return NOTHING
            if self.readmit_deadline < math.inf:
                return self._readmit(now) if self._readmitted() or now >= self.readmit_deadline else NOTHING
            if self.lockstep:
                return self._lockstep(now)
            return self._realtime(now) if now >= self.closes else NOTHING
        if phase is Phase.WAITING:
            if self.ready_to_start() or now >= self.start_deadline:
                return self._start(now)
        elif phase is Phase.ENDING and (not self._awaits_monitor() or now >= self.end_deadline):
            self.phase = Phase.DONE
        return NOTHING

    def take_unsent(self) -> list[Out]:
        """At an interruption: the facts of a closed tick not sent yet (a tick
        stepped is a tick logged)."""
        tick, self.unsent = self.unsent, None
        return [(self.keys.tick, tick)] if tick is not None else NOTHING

    # ------------------------------------------------------------- ticks
    def _start(self, now: float) -> list[Out]:
        self.phase = Phase.RUNNING
        self.started = now
        if self.resumed is None:  # a fresh run; a resumed one keeps its first instance's
            self.run_started_wall = now + self.wall_offset
        note = Note(f"start: {len(self.alive)} agent(s) alive, {self.mode}, {self.params.steps} tick(s)")
        if self.rate is not None:
            self.schedule = Schedule(1.0 / self.rate, now)
        cp, self.resumed = self.resumed, None
        if cp is None:
            return [(LOG, note), *self._next(now)]
        parity = self._resumed_parity(cp, now)
        said = f": {parity['why']}" if "why" in parity else ""
        note = Note(f"resumed from the checkpoint of tick {cp.t}: {len(self.alive)} agent(s) alive{said}")
        out: list[Out] = [
            (LOG, note),
            self._event("world_resume", "world", now, from_tick=cp.t, **parity),
        ]
        if cp.unsent_tick:
            out.append((self.keys.tick, Encoded(cp.unsent_tick)))
        return out + self._next(now)

    def _resumed_parity(self, cp: Checkpoint, now: float) -> dict[str, int | float | str | bool]:
        """What a resumed run keeps of the simulator's (lockstep): exact when
        the world was down for less than anyone waits for a tick's states;
        else it may differ from the checkpoint's tick on. Down is counted
        from that tick's close, which is before its Obs went out."""
        down = now + self.wall_offset - cp.wall  # NaN when the checkpoint does not say
        if down == down:
            down = round(down, 3)  # the detail and the sentence say the same number
        out: dict[str, int | float | str | bool] = {"down_s": down if down == down else -1.0}
        if not self.lockstep:
            return out
        wait = STATES_WAIT_LOCKSTEP * self.deadline
        # The hub and agents stop their waits once the world's token is gone:
        # they waited at most as long as the world was down, or a lease.
        blind = self.lease if down != down else min(down, self.lease)
        out["wait_s"] = wait
        out["exact"] = bool(blind <= wait - RESUME_MARGIN)
        if not out["exact"]:
            gone = f"down {down:.2f} s" if down == down else "down for an unknown time"
            out["may_differ_from"] = cp.t
            out["why"] = (
                f"{gone}, its token may outlive it by a lease ({self.lease:g} s), more than the {wait:g} s"
                f" the hub and agents wait for states: some may have decided tick {cp.t} without them"
            )[: wire.EVENT_TEXT_MAX]
        return out

    def _readmitted(self) -> bool:
        return self.alive.issuperset(self.before_cut)

    def _readmit(self, now: float) -> list[Out]:
        """After the router came back: the open tick's Obs again, or the next tick."""
        self.readmit_deadline = math.inf
        lost, self.before_cut = sorted(self.before_cut - self.alive), set()
        if self.planned is not None:
            self.planned.gone.update(lost)
            due = self.planned.planned(self.step.t)
            lost = [i for i in lost if i in due]  # one the plan has out meanwhile left as planned
        detail: dict[str, int | float | str | bool] = {"alive": len(self.alive), "exact": not lost}
        if lost:
            detail["may_differ_from"] = self.step.t
            detail["why"] = (
                f"agent(s) {_ids(lost)} did not come back within {READMIT_WAIT:g} s of the router:"
                f" tick {self.step.t} goes on without them"
            )[: wire.EVENT_TEXT_MAX]
        # A fault on the router, or on the world, that this tick held for has landed.
        self.faults_applied |= self.cutting & self.fault_holds.get(self.step.t, set())
        out: list[Out] = [self._event("readmit", "agents", now, **detail)]
        if not self.open:
            return out
        if self.lockstep:
            # As a resumed world: the same tick's Obs again, to whoever is back;
            # those that had sent their command send it again.
            self.waiting &= self.alive
            self.expected = tuple(i for i in self.expected if i in self.alive)
            self.tick_deadline = now + self.deadline
            self.resend_at, self.resend_gap = now + RESEND_AFTER, RESEND_AFTER
            out += self._resend(self.alive)
        return out

    def _resend(self, ids: set[int]) -> list[Out]:
        """Lockstep: the open tick's Roster and the Obs of `ids`, with the
        roster whose states count now (`expected`)."""
        expected = self.expected
        if self.roster_msg.ids != expected:
            self.roster_msg = replace(self.roster_msg, ids=expected)
            self.sent_obs = [
                o if o.roster == expected else replace(o, roster=expected) for o in self.sent_obs
            ]
        keys = self.obs_keys
        return [(self.keys.roster, self.roster_msg), *[(keys[o.id], o) for o in self.sent_obs if o.id in ids]]

    def _open(self, now: float) -> list[Out]:
        """Obs(t) for every live agent, the hub's Roster(t) first (it then
        knows whose states to expect)."""
        self.open = True
        self.began = now
        self.departed = {}
        step = self.step
        self.first_open = False
        if self.lockstep:
            wait = AGENT_WAIT_LOCKSTEP * self.deadline
            present = self._present()
            roster = self.planned.roster(step.t, present) if self.planned is not None else sorted(present)
            obs = step.observe(roster, lockstep=True, wait=wait)
            if self.planned is not None:
                self.planned.admitted(step.roster)
            msg = wire.Roster(step.t, step.roster, True, HUB_WAIT_LOCKSTEP * wait)
            self.waiting = set(step.roster)
            self.expected = step.roster
            self.unannounced = set()
            self.cmds = {}
            self.tick_deadline = now + self.deadline
            self.resend_at, self.resend_gap = now + RESEND_AFTER, RESEND_AFTER
        else:
            assert self.schedule is not None
            obs = step.observe(sorted(self._present()), lockstep=False, wait=0.0)
            msg = wire.Roster(step.t, step.roster, False, HUB_WAIT_REALTIME * self.schedule.period)
            self.fresh = set()
            self.closes = self.schedule.close(now)
        if self.signer is not None:
            obs = [self.signer.attest(o) for o in obs]
        keys = self.obs_keys
        self.roster_msg, self.sent_obs = msg, obs
        return [(self.keys.roster, msg), *[(keys[o.id], o) for o in obs]]

    def _lockstep(self, now: float) -> list[Out]:
        out: list[Out] = []
        if self.holding:
            return self._next(now)
        if self.open:
            if self.unannounced:
                out += self._announce(now)
            if self.waiting and now >= self.resend_at:
                # To every agent of the roster: one that decided may hold the
                # State the others still lack (it went to a hub that died).
                self.resend_gap = min(2 * self.resend_gap, RESEND_MAX)
                self.resend_at = now + self.resend_gap
                out += self._resend(set(self.expected))
            if self.waiting and now < self.tick_deadline:
                return out
            if self.waiting and overslept(now, self.tick_deadline):
                self.tick_deadline = now + self.deadline  # the world was stopped: its queue first
                return out
            tick = self._close(self.cmds, sorted(self.waiting), now)
            out = self._after_close(tick, now)
            if tick.final:
                self.final = tick
                return [*out, (self.keys.tick, tick)]
            self.unsent = tick
            if self.checkpoints:
                out.append((CHECKPOINT, self.checkpoint()))
            self.next_open = self.began + 1.0 / self.pace if self.pace else -math.inf
        if now >= self.next_open:
            out += self._next(now)
        return out

    def _announce(self, now: float) -> list[Out]:
        """Agents that left the open tick before their command: out of its
        roster, for those still waiting for their states."""
        left, self.unannounced = sorted(self.unannounced), set()
        if not self.waiting:
            return NOTHING  # everyone else decided: nobody waits for them
        gone = set(left)
        self.expected = tuple(i for i in self.expected if i not in gone)
        t = self.step.t
        why = (
            f"agent(s) {_ids(left)} left during tick {t} before their command: an agent that had their"
            " state decided on it, the others without"
        )[: wire.EVENT_TEXT_MAX]
        subject = f"agent/{left[0]}" if len(left) == 1 else "agents"
        detail: dict[str, int | float | str | bool] = {
            "left": _ids(left)[: wire.EVENT_TEXT_MAX], "exact": False, "may_differ_from": t, "why": why,
        }  # fmt: skip
        return [*self._resend(self.waiting), self._event("left_mid_tick", subject, now, **detail)]

    def _next(self, now: float) -> list[Out]:
        """Open the next tick, unless it holds for the plan's membership; then
        the closed tick's facts (at once, when holding: they tell `up` to
        fire the faults the hold waits for)."""
        out: list[Out] = []
        leaving, coming, faults = self._awaited()
        if leaving or coming or faults:
            if not self.holding:
                self.holding, self.hold_deadline = True, now + HOLD_WAIT
                say = f"tick {self.step.t}: holding for the fault plan's membership"
                note = Note(f"{say}: {_awaited(leaving, coming, faults)} (at most {HOLD_WAIT:g} s)")
                return [(LOG, note), *self.take_unsent()]
            if now < self.hold_deadline:
                return NOTHING
            t = self.step.t
            say = f"error: tick {t} opens after {HOLD_WAIT:g} s without the fault plan's membership"
            awaited = _awaited(leaving, coming, faults)
            cut = wire.EVENT_TEXT_MAX
            why = f"tick {t} opened after {HOLD_WAIT:g} s without the plan's membership: {awaited}"[:cut]
            detail: dict[str, int | float | str | bool] = {
                "leaving": _ids(leaving)[:cut], "coming": _ids(coming)[:cut],
                "faults": ",".join(faults)[:cut], "exact": False, "may_differ_from": t, "why": why,
            }  # fmt: skip
            for t_hold in [u for u in self.fault_holds if u <= t]:
                del self.fault_holds[t_hold]  # given up: a later tick does not wait for them again
            out += [
                (LOG, Note(f"{say}: {awaited}; the run is no longer the plan's")),
                self._event("hold_timeout", "agents", now, **detail),
            ]
        self.holding, self.hold_deadline = False, math.inf
        out += self._open(now)
        return out + self.take_unsent()

    def _awaited(self) -> tuple[list[int], list[int], list[str]]:
        """What the next tick still waits for: agents to leave, agents to
        come, and planned faults on services up has not said it applied."""
        t = self.step.t
        faults = sorted(self.fault_holds.get(t, set()) - self.faults_applied)
        if self.planned is None:
            return [], [], faults
        return (*self.planned.awaited(t, self._present(), self.first_open), faults)

    def _hold_over(self) -> bool:
        return not any(self._awaited())

    def _realtime(self, now: float) -> list[Out]:
        roster = self.step.roster
        cmds = {i: self.newest.pop(i) for i in roster if i in self.newest}
        for i, c in cmds.items():
            self.applied[i] = c.t
        tick = self._close(cmds, [i for i in roster if i not in self.fresh], now)
        out: list[Out] = [(self.keys.tick, tick), *self._after_close(tick, now)]
        if tick.final:
            self.final = tick
        if self.checkpoints and not tick.final:
            out.append((CHECKPOINT, self.checkpoint()))
        if not tick.final:
            assert self.schedule is not None
            self.schedule.closed(now)
            out += self._open(now)
        return out

    def _close(self, cmds: dict[int, wire.Cmd], late: list[int], now: float) -> wire.Tick:
        """Step 9 with these commands; the tick's facts."""
        self.open = False
        self.closed_at = now
        step = self.step
        roster = step.roster
        facts, s = step.advance(cmds)
        if late:
            self.late_ticks += 1
        tally = step.tally
        dropped = {**self.drops.as_dict(), **({"late_cmd": self.late_cmds} if self.late_cmds else {})}
        final = step.t == self.params.steps
        if final:
            self.phase = Phase.ENDING
            self.ended = now
            self.end_deadline = now + (MONITOR_RETURN_WAIT if self.want_monitor else END_WAIT)
        tick = wire.Tick(
            t=step.t - 1, ids=roster, x=tuple(step.x[list(roster)].reshape(-1).tolist() if roster else ()),
            s=tuple(s), y=tuple(step.targets.y.reshape(-1).tolist()), covered=tuple(facts.covered.tolist()),
            engaged=facts.engaged, covered_sum=tally.covered, engaged_sum=tally.engaged, steps=tally.steps,
            late=tuple(late), duration=now - self.began, lockstep=self.lockstep, final=final, dropped=dropped,
        )  # fmt: skip
        # Signed, the monitor logs only the world's own ticks (attest.Signer.sign_tick).
        return self.signer.sign_tick(tick) if self.signer is not None else tick

    def _after_close(self, tick: wire.Tick, now: float) -> list[Out]:
        if not tick.late:
            return []
        if not self.lockstep:  # real time: a command that comes late is the rule, not a departure
            return [self._event("partial_tick", "agents", now, missing=len(tick.late))]
        why = (
            f"tick {tick.t} closed at the freeze timeout ({self.deadline:g} s) without the command of"
            f" agent(s) {_ids(tick.late)}, alive by their tokens: they did not move"
        )[: wire.EVENT_TEXT_MAX]
        return [
            self._event("partial_tick", "agents", now, missing=len(tick.late), exact=False,
                        may_differ_from=tick.t, why=why)
        ]  # fmt: skip

    def checkpoint(self, unsent: wire.Tick | None = None) -> Checkpoint:
        """The world between two ticks: the one closed and the one to open."""
        step, tally, unsent = self.step, self.step.tally, unsent or self.unsent
        return Checkpoint(
            fingerprint=self.fingerprint, t=step.t, x=step.x.copy(), targets=step.targets.copy(),
            covered_sum=tally.covered, engaged_sum=tally.engaged, steps=tally.steps,
            previous=tuple(sorted(step.previous)), late_ticks=self.late_ticks, late_cmds=self.late_cmds,
            unsent_tick=unsent.encode() if unsent is not None else b"",
            wall=self.closed_at + self.wall_offset, started_wall=self.run_started_wall,
        )  # fmt: skip

    def seconds(self) -> float:
        """The run's wall time from its first tick to its end: across world
        restarts (down time included) when the checkpoint said when it began."""
        whole = self.ended + self.wall_offset - self.run_started_wall
        own = self.ended - self.started
        return whole if math.isfinite(whole) else own if math.isfinite(own) else 0.0

    def summary(self) -> dict[str, Any]:
        p, tally = self.params, self.step.tally
        return {
            "ticks": tally.steps,
            "xi": tally.xi(p.n_targets),
            "theta": tally.theta(p.n_agents),
            "covered": tally.covered,
            "engaged": tally.engaged,
            "late_ticks": self.late_ticks,
            "late_pct": 100.0 * self.late_ticks / tally.steps if tally.steps else 0.0,
            **({"stretched_ticks": self.schedule.stretched} if self.schedule is not None else {}),
            "dropped": self.drops.as_dict(),
            "seconds": self.seconds(),
            "mode": self.mode,
        }
