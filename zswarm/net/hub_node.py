"""`zswarm hub`: gathers each tick's agent states and republishes them as one Bundle.

Why it exists: agents that read each other directly need N^2 deliveries a
tick, and on one machine each costs a Python wake-up and a decode (at
N = 50 about 17 lockstep ticks/s read directly, against 52-73 through
the hub on 2026-12-13; README "How a process reads its messages"). Through the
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
from typing import Any

import zenoh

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


class HubDriver(node.Reactor):
    """The hub's handlers, run on the Zenoh thread that received each message
    (`node.Reactor` says why): the bundle leaves as the last state comes in.
    The main thread keeps the deadline of the tick being gathered."""

    def __init__(self, session: zenoh.Session, hub: HubNode, args: argparse.Namespace) -> None:
        super().__init__()
        self.hub = hub
        keys = hub.keys
        # Publishers first: a callback may publish as soon as it is declared.
        self.pub_bundle = session.declare_publisher(keys.hub_states, **node.RELIABLE)
        pub_stats = session.declare_publisher(keys.hub_stats, **node.STATS)
        self.stats = node.CounterReport("hub", "hub", pub_stats, hub.drops, args.stats_period)
        self.roster_key = keys.roster  # the only key a Roster can carry
        liveliness = session.liveliness()
        self.held: list[Any] = [  # undeclared when collected: keep them
            liveliness.declare_subscriber(keys.all_agent_alive, self.direct(self.on_alive), history=True),
            node.declare_keys(session, (keys.state(i) for i in range(hub.params.n_agents))),
            session.declare_subscriber(keys.all_states, self.direct(self.on_state)),
            session.declare_subscriber(keys.roster, self.direct(self.on_roster)),
        ]
        self.held.append(liveliness.declare_token(keys.hub_alive))

    # ------------------------------------------------ on Zenoh's thread
    def on_state(self, sample: zenoh.Sample) -> None:
        # A state may come before its tick's Roster: the StateStore keeps a
        # few ticks ahead, and the Roster's tick then finds it there.
        raw = sample.payload.to_bytes()
        with self.lock:
            self.hub.handle(("state", str(sample.key_expr), raw))
            self.act()

    def on_roster(self, sample: zenoh.Sample) -> None:
        raw = sample.payload.to_bytes()
        with self.lock:
            self.hub.handle(("roster", self.roster_key, raw))
            self.act()

    def on_alive(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.hub.handle(("alive", str(sample.key_expr), node.presence(sample)))
            self.act()  # a departure may complete the tick

    def act(self) -> None:
        """Under the lock: the bundle as soon as every awaited state is in."""
        hub = self.hub
        if hub.roster is None:
            return
        if hub.missing() == 0:
            self.pub_bundle.put(hub.bundle().encode())
        else:
            self.wake_by(hub.deadline)

    # ------------------------------------------------ on the main thread
    def serve(self, watch: node.ParentWatch) -> None:
        """Keep the deadline until a signal, the parent's death or a callback's failure."""
        hub = self.hub
        while True:
            with self.lock:
                watch.check()
                now = time.monotonic()
                if hub.roster is not None and now >= hub.deadline:
                    self.pub_bundle.put(hub.bundle().encode())
                self.stats.report_if_due(now, hub.store.t)
                until = min(self.stats.due, now + 0.25)
                if hub.roster is not None:
                    until = min(until, hub.deadline)
                self.sleep(now, until)


def run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    node.check_stats_period(args)
    node.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)
    hub = HubNode(params, keys)
    watch = node.ParentWatch(args.exit_with_parent)
    session = node.open_session(args, "hub")
    try:
        driver = HubDriver(session, hub, args)
        print(f"ready hub of swarm {args.swarm}", flush=True)
        node.log("hub", f"up on swarm {args.swarm!r}")
        driver.serve(watch)
    except KeyboardInterrupt:
        return 130
    finally:
        session.close()
        node.log("hub", f"stopped after {hub.bundles} bundle(s)")
    return 0
