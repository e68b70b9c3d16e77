"""`zswarm agent --id I`: one agent as its own process (a robot's brain).

This module owns the agent's loop around `logic.AgentLogic`: on the world's
Obs(t) it runs its own sighting and publishes State(t); it gathers the other
agents' states, decides and publishes Cmd(t). It writes only under
``zswarm/<swarm>/agent/<I>/`` (state, cmd, stats, its liveliness token).

Where the others' states come from:
* directly (default): it subscribes to every agent's state key, N - 1
  messages a tick;
* with ``--hub``: from the hub's one Bundle a tick (`zswarm hub`). While no
  hub is alive (before it starts, after it dies) the agent reads directly,
  so losing the hub slows the swarm down but does not blind it.
Either way the agent picks its k nearest itself, from the same states.

Gathering, per tick t:
* lockstep Obs: wait for State(t) of every roster agent not known to have
  left (liveliness), or for Bundle(t), at most `Obs.wait` seconds; decide on
  the states of tick t only (the synchronous snapshot of the simulator);
* real-time Obs: decide at once, on the newest state of each roster agent
  not known to have left that is already here (normally of tick t - 1, at
  most STALE_TICKS old): each acts on the newest it has. Waiting for the tick's states would put a
  second round trip (agent -> hub -> agent) on every command's path, and on
  a loaded machine that round trip's latency tail is what made ticks late
  (README "Clocks and membership"). Between Obs the agent does not wake for
  states or bundles: they wait in their channel and are taken, newest
  first kept, when the next Obs comes.
If Obs(t+1) arrives before the decision for t, the decision for t is skipped
(the world has moved on) and the agent acts on t+1.
"""

from __future__ import annotations

import argparse
import time

from zswarm.net import node, wire
from zswarm.net.logic import FUTURE_TICKS, STALE_TICKS, AgentLogic, CandidateRows, StateStore
from zswarm.params import ParamError, Params, add_param_arguments, params_from_args


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--id", type=int, required=True, help="this agent's id, 0 <= ID < N")
    parser.add_argument(
        "--hub", action="store_true",
        help="read the others' states from the hub's bundle while a hub is alive (one machine)",
    )  # fmt: skip
    node.add_stats_argument(parser)
    node.add_sched_argument(parser, "batch")
    node.add_zenoh_arguments(parser)
    add_param_arguments(parser)


class AgentNode:
    def __init__(self, agent_id: int, params: Params, keys: wire.Keys, use_hub: bool = False) -> None:
        self.id = agent_id
        self.params = params
        self.keys = keys
        self.use_hub = use_hub
        self.hub_alive = False
        self.logic = AgentLogic(agent_id, params)
        self.drops = wire.Drops()
        self.store = StateStore(skip=agent_id)
        self.bundle: wire.Bundle | None = None  # the newest the hub sent
        self.pending: wire.Obs | None = None
        self.deadline = 0.0
        self.own: wire.State | None = None
        self.cmds = 0

    def reads_directly(self) -> bool:
        return not (self.use_hub and self.hub_alive)

    # ---------------------------------------------------------- handlers
    def on_obs(self, key: str, raw: bytes) -> wire.State | None:
        p = self.params
        obs = wire.decode_obs(raw, self.keys.obs_id(key), p.arena, p.n_agents, p.n_targets)
        if obs.t <= self.logic.t and not obs.joined:
            return None  # a duplicate or an old tick
        if obs.t < self.logic.t:
            self.bundle = None  # a restarted world: the old run's bundles outrank its own
        state = self.logic.observe(obs)
        self.pending, self.own = obs, state
        self.deadline = time.monotonic() + obs.wait
        self.store.begin(obs.t)
        return state

    def on_state(self, key: str, raw: bytes) -> None:
        p = self.params
        self.store.add(wire.decode_state(raw, self.keys.agent_id(key, "state"), p.arena, p.n_agents))

    def on_bundle(self, raw: bytes) -> None:
        b = wire.decode_bundle(raw, self.params.arena, self.params.n_agents)
        if self.logic.t >= 0 and b.t > self.logic.t + FUTURE_TICKS:
            # Kept, it would outrank every honest bundle to come.
            raise wire.WireError("time", f"Bundle of tick {b.t} while this agent is at tick {self.logic.t}")
        if self.bundle is None or b.t >= self.bundle.t:
            self.bundle = b

    # ---------------------------------------------------------- decision
    def bundle_of_tick(self) -> wire.Bundle | None:
        obs, b = self.pending, self.bundle
        assert obs is not None
        return b if b is not None and b.t == obs.t else None

    def ready(self) -> bool:
        obs = self.pending
        assert obs is not None
        return self.bundle_of_tick() is not None or self.store.missing(obs.roster) == 0

    def candidates(self) -> CandidateRows:
        obs, own, b = self.pending, self.own, self.bundle
        assert obs is not None and own is not None
        oldest = obs.t if obs.lockstep else obs.t - STALE_TICKS
        if b is not None and b.t == obs.t:
            return CandidateRows.of_bundle(b, own, oldest)
        if b is not None and not obs.lockstep and not self.reads_directly() and oldest <= b.t < obs.t:
            # Real time: the newest bundle still beats reading directly. Only
            # agents still in the roster and not known to have left, as
            # reading directly would give.
            return CandidateRows.of_bundle(b, own, oldest, set(obs.roster) - self.store.gone)
        return CandidateRows.of_states([own, *self.store.gathered(obs.roster, obs.lockstep)])

    def decide(self) -> wire.Cmd:
        obs = self.pending
        assert obs is not None
        if obs.lockstep and not self.ready():
            missing = self.store.missing(obs.roster)
            self.drops.partial(f"decided tick {obs.t} at the deadline without {missing} state(s)")
        rows = self.candidates()
        t = obs.t
        self.pending = None
        self.cmds += 1
        return self.logic.decide(t, rows)

    def handle(self, item: node.Item) -> wire.State | None:
        tag, key, raw = item
        try:
            if tag == "alive":
                self.store.presence(self.keys.agent_id(key, "alive"), raw is not None)
            elif tag == "hub":
                self.hub_alive = raw is not None
            elif raw is None:
                raise AssertionError(f"a departure event tagged {tag!r}")
            elif tag == "obs":
                return self.on_obs(key, raw)
            elif tag == "bundle":
                self.on_bundle(raw)
            else:
                self.on_state(key, raw)
        except wire.WireError as err:
            self.drops.add(err)
        return None


def run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    if not 0 <= args.id < params.n_agents:
        raise ParamError(f"--id={args.id} is not allowed: an agent id in [0, N) = [0, {params.n_agents})")
    node.check_stats_period(args)
    node.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)
    me = AgentNode(args.id, params, keys, use_hub=args.hub)
    watch = node.ParentWatch(args.exit_with_parent)
    name = f"agent {args.id}"
    session = node.open_session(args, name)
    waker = node.Waker()
    try:
        events = node.Inbox(waker)
        held: list[object] = [events.follow(session, keys.all_agent_alive, "alive")]  # keep them
        obs_in = node.Channel(session, keys.obs(args.id), waker, 4)
        bundles_in = node.Channel(session, keys.hub_states, waker, 4) if args.hub else None
        if args.hub:
            held.append(events.follow(session, keys.hub_alive, "hub"))
        states_in: node.Channel | None = None

        def follow_hub() -> None:
            """Read the states directly exactly while no hub is there to read."""
            nonlocal states_in
            if me.reads_directly() and states_in is None:
                # Its own state loops back too; the StateStore skips it (the
                # local copy is authoritative).
                states_in = node.Channel(session, keys.all_states, waker, 4 * params.n_agents + 16)
                if args.hub:
                    node.log(name, "no hub alive: reading the other agents' states directly")
            elif not me.reads_directly() and states_in is not None:
                states_in.close()
                states_in = None
                node.log(name, "reading the hub's bundles")

        follow_hub()
        pub_state = session.declare_publisher(keys.state(args.id), **node.RELIABLE)
        pub_cmd = session.declare_publisher(keys.cmd(args.id), **node.RELIABLE)
        stats = node.CounterReport(
            name, f"agent/{args.id}", session.declare_publisher(keys.stats(args.id), **node.STATS), me.drops,
            args.stats_period,
        )  # fmt: skip
        # Declared last: whoever sees the token can rely on the subscriptions.
        held.append(session.liveliness().declare_token(keys.agent_alive(args.id)))
        node.log(name, f"up on swarm {args.swarm!r}, prefix {keys.agent_prefix(args.id)}")
        while True:
            watch.check()
            for item in events.drain():
                me.handle(item)
            follow_hub()
            now = time.monotonic()
            stats.report_if_due(now, me.logic.t)
            # A newer Obs replaces a pending one (the world has moved on).
            got = obs_in.poll() if me.pending is not None else obs_in.recv(min(stats.due, now + 0.25))
            if got is not None:
                state = me.handle(("obs", *got))
                if state is not None:
                    pub_state.put(state.encode())
            if me.pending is None:
                continue
            source = bundles_in if states_in is None else states_in
            assert source is not None
            tag = "bundle" if source is bundles_in else "state"
            if not me.pending.lockstep:
                # Real time: decide now, on what is already here.
                while (got := source.poll()) is not None:
                    me.handle((tag, *got))
                pub_cmd.put(me.decide().encode())
                continue
            if me.ready() or time.monotonic() >= me.deadline:
                pub_cmd.put(me.decide().encode())
                continue
            got = source.recv(min(me.deadline, stats.due))
            if got is not None:
                me.handle((tag, *got))
    except KeyboardInterrupt:
        return 130
    finally:
        waker.stop()
        session.close()
        node.log(name, f"stopped after {me.cmds} command(s)")
