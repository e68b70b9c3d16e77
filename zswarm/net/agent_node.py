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
  (README "Clocks and membership"). States and bundles that come between
  Obs are only kept, newest first, for the next one.
If Obs(t+1) arrives before the decision for t, the decision for t is skipped
(the world has moved on) and the agent acts on t+1.

Every message is handled as it arrives, on the Zenoh thread that received
it (`AgentDriver`); the main thread keeps the clock.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import zenoh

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
        if self.bundle_of_tick() is not None:
            return True
        # While it reads the hub no states come, and counting the missing
        # ones (the roster's N ids) at every Obs would be wasted.
        return self.reads_directly() and self.store.missing(obs.roster) == 0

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


class AgentDriver(node.Reactor):
    """The agent's handlers, run on the Zenoh thread that received each
    message (`node.Reactor` says why); the main thread keeps the lockstep
    deadline and switches between the hub and direct reading."""

    def __init__(self, session: zenoh.Session, me: AgentNode, args: argparse.Namespace, name: str) -> None:
        super().__init__()
        self.session, self.me, self.name = session, me, name
        keys, i = me.keys, me.id
        self.switch = False  # the hub came or went: follow_hub() on the main thread
        # Publishers first: a callback may publish as soon as it is declared.
        self.pub_state = session.declare_publisher(keys.state(i), **node.RELIABLE)
        self.pub_cmd = session.declare_publisher(keys.cmd(i), **node.RELIABLE)
        self.stats = node.CounterReport(
            name, f"agent/{i}", session.declare_publisher(keys.stats(i), **node.STATS), me.drops,
            args.stats_period,
        )  # fmt: skip
        self.obs_key = keys.obs(i)  # the only key its Obs can carry
        liveliness = session.liveliness()
        self.held: list[Any] = [  # undeclared when collected: keep them
            liveliness.declare_subscriber(keys.all_agent_alive, self.direct(self.on_alive), history=True),
            session.declare_subscriber(self.obs_key, self.direct(self.on_obs)),
        ]
        if me.use_hub:
            self.held += [
                liveliness.declare_subscriber(keys.hub_alive, self.direct(self.on_hub), history=True),
                session.declare_subscriber(keys.hub_states, self.direct(self.on_bundle)),
            ]
        self.states_sub: Any = None
        self.state_keys: list[zenoh.KeyExpr] = []
        self.follow_hub()
        # Declared last: whoever sees the token can rely on the subscriptions.
        self.held.append(liveliness.declare_token(keys.agent_alive(i)))

    # ------------------------------------------------ on Zenoh's thread
    def on_obs(self, sample: zenoh.Sample) -> None:
        raw = sample.payload.to_bytes()
        with self.lock:
            state = self.me.handle(("obs", self.obs_key, raw))
            if state is not None:
                self.pub_state.put(state.encode())
            self.act()

    def on_bundle(self, sample: zenoh.Sample) -> None:
        raw = sample.payload.to_bytes()
        with self.lock:
            self.me.handle(("bundle", "", raw))
            self.act()

    def on_state(self, sample: zenoh.Sample) -> None:
        raw = sample.payload.to_bytes()
        with self.lock:
            self.me.handle(("state", str(sample.key_expr), raw))
            self.act()

    def on_alive(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.me.handle(("alive", str(sample.key_expr), node.presence(sample)))
            self.act()  # a departure may complete the barrier

    def on_hub(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.me.handle(("hub", str(sample.key_expr), node.presence(sample)))
            self.switch = True
            self.clock.notify()

    def act(self) -> None:
        """Under the lock: decide when the pending tick can be decided.

        Real time decides at once, on what is already here; lockstep once
        every state of the tick (or its bundle) is in. Otherwise the main
        thread is told of a deadline earlier than the one it sleeps towards.
        """
        me = self.me
        obs = me.pending
        if obs is None:
            return
        if not obs.lockstep or me.ready():
            self.pub_cmd.put(me.decide().encode())
        else:
            self.wake_by(me.deadline)

    # ------------------------------------------------ on the main thread
    def follow_hub(self) -> None:
        """Read the states directly exactly while no hub is there to read."""
        with self.lock:
            self.switch = False
            direct = self.me.reads_directly()
        if direct and self.states_sub is None:
            # Remote states only: its own would come back inside its own put,
            # under the lock (the local copy is authoritative anyway).
            keys, others = self.me.keys, (i for i in range(self.me.params.n_agents) if i != self.me.id)
            self.state_keys = node.declare_keys(self.session, map(keys.state, others))
            self.states_sub = self.session.declare_subscriber(
                keys.all_states, self.direct(self.on_state), allowed_origin=zenoh.Locality.REMOTE
            )
            if self.me.use_hub:
                node.log(self.name, "no hub alive: reading the other agents' states directly")
        elif not direct and self.states_sub is not None:
            self.states_sub.undeclare()
            self.states_sub = None
            for k in self.state_keys:
                self.session.undeclare(k)
            self.state_keys = []
            node.log(self.name, "reading the hub's bundles")

    def serve(self, watch: node.ParentWatch) -> None:
        """Keep the clock until a signal, the parent's death or a callback's failure."""
        me = self.me
        while True:
            if self.switch:
                self.follow_hub()
            with self.lock:
                watch.check()
                now = time.monotonic()
                obs = me.pending
                if obs is not None and obs.lockstep and now >= me.deadline:
                    self.pub_cmd.put(me.decide().encode())
                self.stats.report_if_due(now, me.logic.t)
                until = min(self.stats.due, now + 0.25)
                if me.pending is not None and me.pending.lockstep:
                    until = min(until, me.deadline)
                if not self.switch:
                    self.sleep(now, until)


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
    try:
        driver = AgentDriver(session, me, args, name)
        node.log(name, f"up on swarm {args.swarm!r}, prefix {keys.agent_prefix(args.id)}")
        driver.serve(watch)
    except KeyboardInterrupt:
        return 130
    finally:
        session.close()
        node.log(name, f"stopped after {me.cmds} command(s)")
    return 0
