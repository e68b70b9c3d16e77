"""`zswarm world`: kinematics, targets and the clock of a distributed swarm.

This module owns the world's loop around `logic.WorldLogic`: membership from
the agents' liveliness tokens, the two clock modes, and the per-tick facts
for the monitor. It tells each agent only its own pose and the targets within
rho of it.

Membership: the roster of tick t is the set of agents whose token is alive
when the tick opens. An agent whose token appears joins at the next tick
(with the initial memory, at the pose the world kept for its id); one whose
token disappears leaves the roster and, mid-tick, the barrier.

Clock modes:
* lockstep (default): send Obs(t) to the roster, wait until every roster
  agent still alive has sent Cmd(t) or `--deadline` passes, then step. A
  command that misses the deadline is late: its agent moves with zero
  velocity this tick, and the late command is discarded. `--pace HZ`
  optionally caps the tick rate.
* real-time (`--rate HZ`): ticks open on a fixed schedule. Obs(t) carries
  wait 0: each agent decides at once, on the newest states it holds
  (normally those of tick t - 1), so a command's path is one message to the
  agent and one back. At each tick the newest command of each agent not
  applied yet is applied (a command for t that arrives after tick t closed
  applies at the next tick); an agent with none moves with zero velocity. A
  tick at which some roster agent's Cmd(t) had not arrived is late; the Tick
  facts list those agents. A tick the world opened late is stretched
  (`Schedule`) and counted in the summary.

Roster(t).wait is how long the hub may wait for the tick's states before it
publishes the bundle: in lockstep 0.8 of the agents' wait (they still need
time to decide), in real time half a period (the bundle must be out before
the next tick's Obs, when agents use it).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from zswarm.net import node, wire
from zswarm.net.logic import WorldLogic
from zswarm.params import ParamError, Params, add_param_arguments, params_from_args

# Lockstep: the hub waits at most this fraction of the agents' wait, so that
# a bundle missing a state still leaves agents time to decide.
HUB_WAIT_LOCKSTEP = 0.8
# Real time: the hub waits at most this fraction of a period for the tick's
# states; agents use the bundle at the next tick.
HUB_WAIT_REALTIME = 0.5


class Schedule:
    """When real-time ticks close: on a fixed schedule of `period` seconds,
    but never sooner than `min_window` of a period after the tick's Obs went out.

    Why the floor: on a busy machine the world itself can wake tens of
    milliseconds late (scheduling tails; README "Clocks and membership"), and
    a tick it opens late would leave its agents only what remains of the
    period. Such a tick is stretched instead, and the following ones are
    shorter (down to `min_window`) until the schedule is caught up; more
    than a period behind, the schedule restarts rather than bursting.
    """

    def __init__(self, period: float, start: float, min_window: float = 0.9) -> None:
        self.period = period
        self.min_window = min_window
        self.boundary = start  # the scheduled close of the last tick
        self.stretched = 0  # ticks that closed after their scheduled close

    def close(self, obs_sent: float) -> float:
        """The close of the next tick, whose Obs went out at `obs_sent`."""
        self.boundary += self.period
        closes = max(self.boundary, obs_sent + self.min_window * self.period)
        if closes > self.boundary:
            self.stretched += 1
        return closes

    def closed(self, now: float) -> None:
        """After a tick closed (at `now`): restart the schedule if a period behind."""
        if now > self.boundary + self.period:
            self.boundary = now


def configure(parser: argparse.ArgumentParser) -> None:
    clock = parser.add_argument_group("clock")
    mode = clock.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="wait for every live agent each tick (default)")
    mode.add_argument("--rate", type=float, metavar="HZ", help="real-time: a fixed tick rate")
    clock.add_argument(
        "--deadline", type=float, default=1.0,
        help="lockstep: seconds to wait for the commands of a tick (default 1.0)",
    )  # fmt: skip
    clock.add_argument("--pace", type=float, metavar="HZ", help="lockstep: cap the tick rate")
    start = parser.add_argument_group("start and end")
    start.add_argument(
        "--wait-agents", type=int, metavar="N",
        help="start when this many agents are alive (default: all N)",
    )  # fmt: skip
    start.add_argument(
        "--start-timeout", type=float, default=60.0,
        help="seconds to wait for them; then start with those present (default 60)",
    )  # fmt: skip
    start.add_argument("--wait-monitor", action="store_true", help="also wait for a monitor before tick 0")
    start.add_argument("--summary", metavar="FILE", help="write Xi, Theta and late ticks as JSON at the end")
    node.add_zenoh_arguments(parser)
    add_param_arguments(parser)


def check_clock(args: argparse.Namespace, params: Params) -> None:
    if args.rate is not None and not 0.1 <= args.rate <= 1000:
        raise ParamError(f"--rate={args.rate} is not allowed: a tick rate in [0.1, 1000] Hz")
    if not 0.01 <= args.deadline <= 60:
        raise ParamError(f"--deadline={args.deadline} is not allowed: seconds in [0.01, 60]")
    if args.pace is not None and not 0.1 <= args.pace <= 10000:
        raise ParamError(f"--pace={args.pace} is not allowed: a tick rate in [0.1, 10000] Hz")
    if args.wait_agents is not None and not 0 <= args.wait_agents <= params.n_agents:
        raise ParamError(f"--wait-agents={args.wait_agents} is not allowed: in [0, N={params.n_agents}]")
    if not 0 <= args.start_timeout <= 3600:
        raise ParamError(f"--start-timeout={args.start_timeout} is not allowed: seconds in [0, 3600]")


class WorldNode:
    def __init__(self, params: Params, keys: wire.Keys, session: zenoh.Session) -> None:
        self.params = params
        self.keys = keys
        self.session = session
        self.logic = WorldLogic(params)
        self.waker = node.Waker()
        self.inbox = node.Inbox(self.waker)
        self.cmd_keys = node.declare_keys(session, (keys.cmd(i) for i in range(params.n_agents)))
        self.cmds_in = node.Channel(session, keys.all_cmds, self.waker, 4 * params.n_agents + 16)
        self.drops = wire.Drops()
        self.alive: set[int] = set()
        self.monitors = 0
        self.late_ticks = 0
        self.late_cmds = 0  # lockstep: commands that missed their tick's deadline (discarded)
        self.schedule: Schedule | None = None  # real time only
        self._obs_pubs: dict[int, zenoh.Publisher] = {}
        self.tick_pub = session.declare_publisher(keys.tick, **node.MONITOR)
        self.roster_pub = session.declare_publisher(keys.roster, **node.RELIABLE)

    def next_item(self, until: float) -> node.Item | None:
        """The next membership event or command before `until`, or None."""
        while True:
            item = self.inbox.get_nowait()
            if item is not None:
                return item
            got = self.cmds_in.recv(until)
            if got is not None:
                return ("cmd", *got)
            if time.monotonic() >= until:
                return self.inbox.get_nowait()

    def publish_obs(self, obs: list[wire.Obs], lockstep: bool, hub_wait: float) -> None:
        """Roster(t) for the hub first (it then knows whose states to expect), then each Obs."""
        self.roster_pub.put(wire.Roster(self.logic.t, self.logic.roster, lockstep, hub_wait).encode())
        for o in obs:
            pub = self._obs_pubs.get(o.id)
            if pub is None:
                pub = self._obs_pubs[o.id] = self.session.declare_publisher(
                    self.keys.obs(o.id), **node.RELIABLE
                )
            pub.put(o.encode())

    def handle(self, item: node.Item) -> wire.Cmd | int | None:
        """A command, or the id of an agent that left, or None."""
        tag, key, raw = item
        try:
            if tag == "alive":
                i = self.keys.agent_id(key, "alive")
                if i >= self.params.n_agents:
                    raise wire.WireError("id", f"token of agent {i} outside [0, {self.params.n_agents})")
                if raw is None:
                    self.alive.discard(i)
                    return i
                self.alive.add(i)
            elif tag == "monitor":
                self.monitors += 1 if raw is not None else -1
            elif raw is not None:
                return wire.decode_cmd(raw, self.keys.agent_id(key, "cmd"), self.params.n_agents)
        except wire.WireError as err:
            self.drops.add(err)
        return None

    def wait_for_start(self, agents: int, monitor: bool, timeout: float, watch: node.ParentWatch) -> None:
        end = time.monotonic() + timeout
        while (len(self.alive) < agents or (monitor and self.monitors < 1)) and time.monotonic() < end:
            watch.check()
            item = self.inbox.get(min(0.1, end - time.monotonic()))
            if item is not None:
                self.handle(item)
        while (item := self.inbox.get_nowait()) is not None:
            self.handle(item)

    def close_tick(self, cmds: dict[int, wire.Cmd], late: list[int], began: float, lockstep: bool,
                   final: bool) -> Callable[[], None]:  # fmt: skip
        """Step 9 with these commands; returns what publishes the tick's facts.

        The facts are taken now and encoded when the caller publishes them: in
        lockstep after the next tick's Obs are out, so that building the
        monitor's record (a third of the world's CPU per tick) overlaps the
        agents' work instead of keeping them waiting.
        """
        roster = self.logic.roster
        facts, s = self.logic.advance(cmds)
        if late:
            self.late_ticks += 1
        x = self.logic.x[list(roster)].reshape(-1).tolist() if roster else []
        y = self.logic.targets.y.reshape(-1).tolist()
        covered = facts.covered.tolist()
        tally = self.logic.tally
        t, sums = self.logic.t - 1, (tally.covered, tally.engaged, tally.steps)
        duration = time.monotonic() - began
        dropped = {**self.drops.as_dict(), **({"late_cmd": self.late_cmds} if self.late_cmds else {})}

        def publish() -> None:
            tick = wire.Tick(
                t=t, ids=roster, x=tuple(x), s=tuple(s), y=tuple(y), covered=tuple(covered),
                engaged=facts.engaged, covered_sum=sums[0], engaged_sum=sums[1], steps=sums[2],
                late=tuple(late), duration=duration, lockstep=lockstep, final=final, dropped=dropped,
            )  # fmt: skip
            self.tick_pub.put(tick.encode())

        return publish

    # ------------------------------------------------------------ lockstep
    def run_lockstep(self, deadline: float, pace: float | None, watch: node.ParentWatch) -> None:
        steps = self.params.steps
        # Agents wait for each other's states at most half the deadline, so a
        # missing peer still leaves them time to send their command.
        wait = deadline / 2
        publish_facts: Callable[[], None] | None = None  # the previous tick's
        try:
            for t in range(steps):
                began = time.monotonic()
                watch.check()
                obs = self.logic.observe(sorted(self.alive), lockstep=True, wait=wait)
                self.publish_obs(obs, True, HUB_WAIT_LOCKSTEP * wait)
                if publish_facts is not None:
                    publish_facts()
                    publish_facts = None
                waiting = set(self.logic.roster)
                cmds: dict[int, wire.Cmd] = {}
                end = began + deadline
                while waiting:
                    item = self.next_item(end)
                    if item is None:
                        break
                    got = self.handle(item)
                    if isinstance(got, wire.Cmd):
                        if got.t == t and got.id in waiting:
                            cmds[got.id] = got
                            waiting.discard(got.id)
                        elif got.t < t:
                            self.late_cmds += 1
                    elif isinstance(got, int):
                        waiting.discard(got)  # left mid-tick: the barrier lets it go
                publish_facts = self.close_tick(cmds, sorted(waiting), began, True, t == steps - 1)
                if pace:
                    rest = began + 1.0 / pace - time.monotonic()
                    if rest > 0:
                        time.sleep(rest)
        finally:  # also on a signal: a tick stepped is a tick logged
            if publish_facts is not None:
                publish_facts()

    # ----------------------------------------------------------- real-time
    def run_realtime(self, rate: float, watch: node.ParentWatch) -> None:
        steps = self.params.steps
        period = 1.0 / rate
        newest: dict[int, wire.Cmd] = {}
        applied: dict[int, int] = {}
        self.schedule = schedule = Schedule(period, time.monotonic())
        for t in range(steps):
            began = time.monotonic()
            watch.check()
            obs = self.logic.observe(sorted(self.alive), lockstep=False, wait=0.0)
            self.publish_obs(obs, False, HUB_WAIT_REALTIME * period)
            closes = schedule.close(time.monotonic())
            fresh: set[int] = set()
            while True:
                item = self.next_item(closes)
                if item is None:
                    break
                got = self.handle(item)
                if isinstance(got, wire.Cmd) and got.t <= t and got.t > applied.get(got.id, -1):
                    prev = newest.get(got.id)
                    if prev is None or got.t > prev.t:
                        newest[got.id] = got
                    if got.t == t:
                        fresh.add(got.id)
            roster = self.logic.roster
            cmds = {i: newest.pop(i) for i in roster if i in newest}
            for i, c in cmds.items():
                applied[i] = c.t
            late = [i for i in roster if i not in fresh]
            self.close_tick(cmds, late, began, False, t == steps - 1)()
            schedule.closed(time.monotonic())

    def summary(self) -> dict[str, Any]:
        p, tally = self.params, self.logic.tally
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
        }


def run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    check_clock(args, params)
    node.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)
    watch = node.ParentWatch(args.exit_with_parent)
    session = node.open_session(args, "world")
    world: WorldNode | None = None
    try:
        world = WorldNode(params, keys, session)
        inbox = world.inbox
        held: list[object] = [  # undeclared when garbage-collected: keep them
            inbox.follow(session, keys.all_agent_alive, "alive"),
            inbox.follow(session, keys.monitor_alive, "monitor"),
            session.liveliness().declare_token(keys.world_alive),
        ]
        want = params.n_agents if args.wait_agents is None else args.wait_agents
        node.log("world", f"waiting for {want} agent(s){' and a monitor' if args.wait_monitor else ''}")
        world.wait_for_start(want, args.wait_monitor, args.start_timeout, watch)
        mode = f"real-time {args.rate} Hz" if args.rate else "lockstep"
        node.log("world", f"start: {len(world.alive)} agent(s) alive, {mode}, {params.steps} tick(s)")
        began = time.monotonic()
        if args.rate:
            world.run_realtime(args.rate, watch)
        else:
            world.run_lockstep(args.deadline, args.pace, watch)
        summary = world.summary()
        summary["seconds"] = time.monotonic() - began
        summary["mode"] = mode
        node.log("world", "end: " + json.dumps(summary))
        if args.summary:
            path = Path(args.summary)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(summary, indent=2) + "\n")
            os.replace(tmp, path)
        # Let the final Tick leave before the session closes.
        time.sleep(0.2)
        del held
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        if world is not None:
            world.waker.stop()
        session.close()
