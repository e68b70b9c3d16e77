"""`zswarm hub`: gathers each tick's agent states and republishes them as one Bundle.

Why it exists: agents that read each other directly need N^2 deliveries a
tick, and on one machine each costs a Python wake-up and a decode (at
N = 50 about 20 lockstep ticks/s read directly, against about 40-56
through the hub; README "How a process reads its messages"). Through the
hub a tick is N States in and one Bundle out, which the router fans out in
Rust. The hub runs no
strategy: each agent still picks its k nearest from the bundle, exactly
the states it would have read directly, so decisions and parity are
unchanged. It stands in for a shared broadcast medium; on real robots leave
it out (it would be a single point of failure). Agents started with
``--hub`` read directly whenever no hub is alive.

Per tick t the world's Roster(t) names the agents; the hub waits for State(t)
of each not known to have left (liveliness), at most Roster.wait seconds
(the world sets it: in lockstep less than the agents wait for the bundle,
in real time half a period), then publishes Bundle(t):

* lockstep: the roster's states of tick t, which agents decide tick t on;
* real time: the newest state of each roster agent, at most STALE_TICKS old,
  which agents decide tick t + 1 on.

Every State is validated like an agent would (`wire.decode_state`, the id
must match the key); refused ones are counted and published on
``hub/stats`` for the monitor. The hub writes only under
``zswarm/<swarm>/hub/``.
"""

from __future__ import annotations

import argparse
import time

from zswarm.net import node, wire
from zswarm.net.logic import StateStore
from zswarm.params import Params, add_param_arguments, params_from_args


def configure(parser: argparse.ArgumentParser) -> None:
    node.add_stats_argument(parser)
    node.add_zenoh_arguments(parser)
    add_param_arguments(parser)


class HubNode:
    """The hub's gathering, without Zenoh (the run loop feeds it)."""

    def __init__(self, params: Params, keys: wire.Keys) -> None:
        self.params = params
        self.keys = keys
        self.drops = wire.Drops()
        self.store = StateStore()
        self.roster: wire.Roster | None = None  # the tick being gathered, until its bundle is out
        self.deadline = 0.0
        self.bundles = 0

    def handle(self, item: node.Item) -> None:
        tag, key, raw = item
        p = self.params
        try:
            if tag == "alive":
                self.store.presence(self.keys.agent_id(key, "alive"), raw is not None)
            elif raw is None:
                raise AssertionError(f"a departure event tagged {tag!r}")
            elif tag == "roster":
                roster = wire.decode_roster(raw, p.n_agents)
                # Any other tick than the one being gathered: the next tick, or
                # a restarted world's first. (A forged one costs one tick: the
                # world's next Roster replaces it.)
                if roster.t != self.store.t:
                    self.roster = roster
                    self.store.begin(roster.t)
                    self.deadline = time.monotonic() + roster.wait
            else:
                self.store.add(wire.decode_state(raw, self.keys.agent_id(key, "state"), p.arena, p.n_agents))
        except wire.WireError as err:
            self.drops.add(err)

    def missing(self) -> int:
        assert self.roster is not None
        return self.store.missing(self.roster.ids)

    def bundle(self) -> wire.Bundle:
        """Bundle of the tick being gathered; the hub then waits for the next Roster."""
        roster = self.roster
        assert roster is not None
        self.roster = None
        self.bundles += 1
        if roster.lockstep and self.store.missing(roster.ids):
            self.drops.partial(f"bundle of tick {roster.t} without {self.store.missing(roster.ids)} state(s)")
        return wire.Bundle.of(roster.t, self.store.gathered(roster.ids, roster.lockstep))


def run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    node.check_stats_period(args)
    node.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)
    hub = HubNode(params, keys)
    watch = node.ParentWatch(args.exit_with_parent)
    session = node.open_session(args, "hub")
    waker = node.Waker()
    try:
        events = node.Inbox(waker)
        held: list[object] = [events.follow(session, keys.all_agent_alive, "alive")]  # keep them
        states_in = node.Channel(session, keys.all_states, waker, 4 * params.n_agents + 16)
        rosters_in = node.Channel(session, keys.roster, waker, 4)
        pub_bundle = session.declare_publisher(keys.hub_states, **node.RELIABLE)
        pub_stats = session.declare_publisher(keys.hub_stats, **node.STATS)
        stats = node.CounterReport("hub", "hub", pub_stats, hub.drops, args.stats_period)
        held.append(session.liveliness().declare_token(keys.hub_alive))
        print(f"ready hub of swarm {args.swarm}", flush=True)
        node.log("hub", f"up on swarm {args.swarm!r}")
        while True:
            watch.check()
            for item in events.drain():
                hub.handle(item)
            now = time.monotonic()
            stats.report_if_due(now, hub.store.t)
            if hub.roster is None:
                # States that come before their tick's Roster wait in their channel.
                got = rosters_in.recv(min(stats.due, now + 0.25))
                if got is not None:
                    hub.handle(("roster", *got))
                continue
            if hub.missing() == 0 or now >= hub.deadline:
                pub_bundle.put(hub.bundle().encode())
                continue
            got = states_in.recv(min(hub.deadline, stats.due))
            if got is not None:
                hub.handle(("state", *got))
    except KeyboardInterrupt:
        return 130
    finally:
        waker.stop()
        session.close()
        node.log("hub", f"stopped after {hub.bundles} bundle(s)")
