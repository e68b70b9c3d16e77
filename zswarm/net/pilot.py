"""What an agent in hardware mode does with its body, as pure logic.

This module owns the agent's side of hardware mode around a
`zswarm.body.Body`: the pose it takes part in a tick with (`pose_for`), the
command its decision becomes within the safety rules (`command`), the Pose
reports it publishes instead of Cmds (again every POSE_PERIOD seconds while
it waits, and when a late pose comes: `on_body`), and the stops (geofence,
stale information, `shutdown`). `zswarm.net.agent_logic` calls it; it reads
no clock and touches no network. docs/hardware.md, "One tick in hardware
mode" and "Safety".
"""

from __future__ import annotations

import math

from zswarm import wire
from zswarm.body import Body
from zswarm.body.safety import Geofence
from zswarm.net.transport import LOG, Note, Out
from zswarm.params import Params

POSE_PERIOD = 0.25  # seconds: how often a waiting agent sends its pose again
NOTHING: list[Out] = []  # returned, never changed


class Pilot:
    def __init__(self, agent_id: int, params: Params, keys: wire.Keys, body: Body, now: float, *,
                 tick_hz: float = 1.0, stale_s: float = 1.0,
                 fence: Geofence | None = None) -> None:  # fmt: skip
        if not tick_hz > 0 or not stale_s > 0:
            raise ValueError(f"tick_hz={tick_hz} and stale_s={stale_s} must be > 0")
        self.id, self.params, self.body = agent_id, params, body
        self.tick_hz, self.stale_s = tick_hz, stale_s
        self.fence = fence if fence is not None else Geofence(params.arena)
        self.key = keys.pose(agent_id)
        self.last: wire.Pose | None = None  # the newest Pose sent
        self.due = now  # a waiting agent's next pose report: the first at once
        self.last_obs = now  # when the newest Obs came (the stale stop counts from it)
        self.halted = ""  # why a safety rule holds the body stopped ("" when none)
        self.outside = False  # the body was outside the geofence at the last decision
        self.commanded: tuple[float, float] = (0.0, 0.0)  # the body's last command
        self.where: tuple[float, float] | None = None  # the body's pose of the open tick, as read
        self.lockstep = True  # as the newest Obs says
        self.deferred: tuple[int, bool] | None = None  # a Pose (tick, S) waiting for the body's pose
        self.body_fault = ""  # why the body last said it holds itself stopped
        self._ready = getattr(body, "ready", None)
        self._fault = getattr(body, "fault", None)

    def _time(self, t: int, now: float) -> float:
        return t / self.tick_hz if self.lockstep else now

    def _on_wire(self, x: float, y: float) -> tuple[float, float]:
        """A pose as the wire carries it: inside the arena (a body beyond the
        walls is reported on them; the geofence turns it back)."""
        L = self.params.arena
        return min(max(x, 0.0), L), min(max(y, 0.0), L)

    def _faults(self) -> list[Out]:
        """A log line when the body starts or stops holding itself stopped."""
        fault = self._fault() if self._fault is not None else ""
        if fault == self.body_fault:
            return NOTHING
        self.body_fault = fault
        return [(LOG, Note(f"body stopped: {fault}" if fault else "body: driving again"))]

    def pose_for(self, t: int, lockstep: bool, now: float) -> tuple[tuple[float, float], list[Out]]:
        """At Obs(t): the pose the agent takes part in tick t with, and what to log."""
        self.last_obs, self.lockstep = now, lockstep
        x, y, _ = self.body.pose(self._time(t, now))
        self.where = (x, y)
        out = self._faults()
        if self.halted == "stale":
            self.halted = ""
            out = [*out, (LOG, Note("an Obs again: driving the body again"))]
        return self._on_wire(x, y), out

    def _report(self, t: int, now: float, s: bool) -> Out | None:
        """Pose(t), if the body has its pose for tick t (else None: it comes later)."""
        when = self._time(t, now)
        if self._ready is not None and not self._ready(when):
            return None
        x, y, heading = self.body.pose(when)
        stopped = bool(self.halted) or bool(self.body_fault)
        self.last = pose = wire.Pose(t, self.id, self._on_wire(x, y), heading, self.commanded, s, stopped)
        self.due = now + POSE_PERIOD
        if self.deferred is not None and self.deferred[0] <= t:
            self.deferred = None
        return (self.key, pose)

    def command(self, cmd: wire.Cmd, now: float) -> list[Out]:
        """The decision of tick cmd.t: to the body within the safety rules; Pose(t + 1)."""
        out: list[Out] = []
        v = cmd.v
        if self.where is not None:
            x, y = self.where
            inside = self.fence.inside(x, y)
            if not inside:
                v = self.fence.back(x, y, self.params.v_agent)
                if not self.outside:
                    where = f"({x:.3f}, {y:.3f})"
                    out.append((LOG, Note(f"tick {cmd.t}: outside the geofence at {where}: turning back")))
            elif self.outside:
                out.append((LOG, Note(f"tick {cmd.t}: inside the geofence again")))
            self.outside = not inside
        if not self.halted:
            self.body.command(v[0], v[1], self._time(cmd.t, now))
            self.commanded = v
        out += self._faults()
        report = self._report(cmd.t + 1, now, cmd.s)
        if report is None:
            self.deferred = (cmd.t + 1, cmd.s)
        else:
            out.append(report)
        return out

    def on_body(self, now: float) -> list[Out]:
        """The body says a pose has come: the Pose it waited for, if that is it."""
        out = self._faults()
        if self.deferred is not None:
            report = self._report(self.deferred[0], now, self.deferred[1])
            if report is not None:
                out = [*out, report]
        return out

    def again(self) -> list[Out]:
        """The newest Pose, sent again (the same Obs came again)."""
        return [(self.key, self.last)] if self.last is not None else NOTHING

    def wake_at(self, waiting: bool) -> float:
        due = self.due if waiting else math.inf
        return due if self.halted else min(due, self.last_obs + self.stale_s)

    def on_time(self, now: float, waiting: bool, next_t: int) -> list[Out]:
        """The stale stop; a waiting agent's pose report (for tick `next_t`)."""
        out: list[Out] = []
        if not self.halted and now >= self.last_obs + self.stale_s:
            self.body.stop()
            self.halted = "stale"
            self.commanded = (0.0, 0.0)
            out.append((LOG, Note(f"no Obs for {self.stale_s:g} s: body stopped")))
            self.due = now  # say so at once
        out += self._faults()
        if waiting and now >= self.due:
            last = self.last
            s = last is not None and last.t == next_t and last.s
            if self.deferred is not None:
                s = self.deferred[1]
            report = self._report(next_t, now, s)
            if report is None:
                self.due = now + POSE_PERIOD  # not yet: look again then (or when the body wakes the agent)
            else:
                out.append(report)
        return out

    def shutdown(self) -> list[Out]:
        """The process is leaving: stop the body first, and say so in a last Pose."""
        self.body.stop()
        self.halted = "shutdown"
        self.commanded = (0.0, 0.0)
        out: list[Out] = [(LOG, Note("stopping: body stopped"))]
        last = self.last
        if last is not None:  # where it stands, now commanded nothing
            self.last = final = wire.Pose(last.t, self.id, last.x, last.heading, (0.0, 0.0), last.s, True)
            out.append((self.key, final))
        return out
