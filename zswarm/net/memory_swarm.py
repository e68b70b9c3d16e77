"""A whole swarm in one Python process: the world, N agents, the hub and the
monitor, each its own logic and reactor, wired through a `MemoryBus`.

This module owns running the processes' real code without Zenoh, threads or
a real clock: one thread delivers every message in order, turns each
process's main thread (`Reactor.turn`) and, when nothing is left to do,
moves a fake clock to the earliest wake-up asked for. A lockstep run equals
the simulator bit for bit. Faults of the runtime's own processes land at any
message (`deliver(n)`, and `cut` and `mend` over a `LinkedBus`).
docs/api.md, "zswarm.testing".
"""

from __future__ import annotations

import json
import math
import random
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from zswarm import wire
from zswarm.net import checkpoint
from zswarm.net.agent_logic import AgentLogic
from zswarm.net.agent_node import AgentWiring
from zswarm.net.hub_logic import HubLogic
from zswarm.net.hub_node import wire_hub
from zswarm.net.monitor_logic import MonitorLogic, read_resume
from zswarm.net.monitor_node import wire_monitor
from zswarm.net.reactor import Reactor
from zswarm.net.transport import (
    Answer,
    Closeable,
    Handler,
    MemoryBus,
    MemoryTransport,
    PresenceHandler,
    _Closer,
    key_matcher,
)
from zswarm.net.world_logic import DEFAULT_DEADLINE, WorldLogic
from zswarm.net.world_node import wire_world
from zswarm.params import Params


class LinkedTransport(MemoryTransport):
    """A process's connection to a `LinkedBus`: what it declares is its own."""

    bus: LinkedBus

    def follow(self, key_expr: str, handler: PresenceHandler) -> Closeable:
        return self._hold(self.bus.follow_as(self, key_expr, handler))

    def token(self, key: str) -> Closeable:
        return self._hold(self.bus.token_as(self, key))

    def queryable(self, key: str, answer: Answer) -> Closeable:
        return self._hold(self.bus.queryable_as(self, key, answer))

    def get(self, key: str, payload: bytes, timeout: float) -> list[bytes]:
        if self.closed:
            raise RuntimeError(f"get on {key!r} after its transport closed")
        return self.bus.get_as(self, key, payload)


class LinkedBus(MemoryBus):
    """A `MemoryBus` whose processes reach each other through a router: each
    has a link that `cut` takes down and `mend` brings back.

    Two processes hear each other (samples, tokens, queries) only while both
    links are up; a process always hears itself. A sample queued on a link
    that goes down before it is delivered is lost. When links change, every
    follower hears the tokens it stops or starts seeing, as Zenoh says them
    to a client; those that come again come in an order drawn from `seed`.
    `budget`, when set, is how many more deliveries `pump` makes.
    """

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        self.down: set[MemoryTransport] = set()
        self.rng = random.Random(seed)
        self.budget: int | None = None
        self._holders: dict[str, list[MemoryTransport]] = {}
        self._watchers: list[tuple[MemoryTransport, Callable[[str], bool], PresenceHandler]] = []
        self._answers: list[tuple[MemoryTransport, str, Answer]] = []

    def transport(self) -> LinkedTransport:
        return LinkedTransport(self)

    def linked(self, a: MemoryTransport, b: MemoryTransport) -> bool:
        return a is b or (a not in self.down and b not in self.down)

    def pump(self, limit: int = 10_000_000) -> int:
        done = 0
        while self._queue and self.budget != 0:
            if done >= limit:
                raise RuntimeError(f"more than {limit} deliveries in one pump: a message loop?")
            handler, key, payload = self._queue.popleft()
            handler(key, payload)
            done += 1
            if self.budget is not None:
                self.budget -= 1
        return done

    def _put(self, origin: MemoryTransport, key: str, payload: bytes) -> None:
        for owner, matches, handler, remote_only in self._subs:
            if matches(key) and not (remote_only and owner is origin) and self.linked(origin, owner):
                self._queue.append((self._carry(origin, owner, handler), key, payload))

    def _carry(self, origin: MemoryTransport, owner: MemoryTransport, handler: Handler) -> Handler:
        """Delivered only if the link still holds when its turn comes."""

        def deliver(key: str, payload: bytes) -> None:
            if self.linked(origin, owner) and not owner.closed:
                handler(key, payload)

        return deliver

    def _seen(self, watcher: MemoryTransport) -> set[str]:
        return {k for k, owners in self._holders.items() if any(self.linked(o, watcher) for o in owners)}

    def _views(self) -> list[set[str]]:
        return [self._seen(w) for w, _, _ in self._watchers]

    def _announce(self, before: list[set[str]], shuffle: bool = False) -> None:
        """What each follower now sees differently, as liveliness events."""
        events: list[tuple[PresenceHandler, str, bool]] = []
        for (watcher, matches, handler), was in zip(list(self._watchers), before, strict=True):
            now = self._seen(watcher)
            events += [(handler, k, False) for k in sorted(was - now) if matches(k)]
            events += [(handler, k, True) for k in sorted(now - was) if matches(k)]
        if shuffle:
            self.rng.shuffle(events)
        self._queue.extend(events)

    def follow_as(self, owner: MemoryTransport, key_expr: str, handler: PresenceHandler) -> _Closer:
        entry = (owner, key_matcher(key_expr), handler)
        self._watchers.append(entry)
        self._queue.extend((handler, k, True) for k in sorted(self._seen(owner)) if entry[1](k))
        return _Closer(lambda: self._watchers.remove(entry))

    def token_as(self, owner: MemoryTransport, key: str) -> _Closer:
        before = self._views()
        self._holders.setdefault(key, []).append(owner)
        self._announce(before)

        def undeclare() -> None:
            before = self._views()
            self._holders[key].remove(owner)
            if not self._holders[key]:
                del self._holders[key]
            self._announce(before)

        return _Closer(undeclare)

    def queryable_as(self, owner: MemoryTransport, key: str, answer: Answer) -> _Closer:
        entry = (owner, key, answer)
        self._answers.append(entry)
        return _Closer(lambda: self._answers.remove(entry))

    def get_as(self, asker: MemoryTransport, key: str, payload: bytes) -> list[bytes]:
        return [
            reply for owner, qkey, answer in list(self._answers)
            if qkey == key and self.linked(owner, asker) for reply in answer(payload)
        ]  # fmt: skip

    def cut(self, transports: Iterable[MemoryTransport]) -> None:
        before = self._views()
        self.down.update(transports)
        self._announce(before)

    def mend(self, transports: Iterable[MemoryTransport]) -> None:
        before = self._views()
        self.down.difference_update(transports)
        self._announce(before, shuffle=True)


class FakeClock:
    """A clock that moves only when told to."""

    def __init__(self, now: float = 0.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


class Lines:
    """A publisher that keeps what it is given (a log, the status line)."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def put(self, payload: bytes) -> None:
        self.lines.append(payload.decode())


class Records:
    """The monitor's log, kept as the records a reader of the file would get."""

    def __init__(self) -> None:
        self.records: list[dict[str, Any]] = []

    def put(self, payload: bytes) -> None:
        self.records.append(json.loads(payload))


@dataclass
class Process:
    """One process of the swarm: its reactor, its transport, its log."""

    name: str
    reactor: Reactor
    transport: MemoryTransport
    log: Lines
    maintain: Callable[[], None] | None = None
    stopped: bool = False

    def stop(self) -> None:
        """As the process exits: its subscriptions end and its tokens leave."""
        if not self.stopped:
            self.stopped = True
            self.transport.close()


class LatestBytes:
    """A publisher that keeps only the newest payload (the world's checkpoint file)."""

    def __init__(self) -> None:
        self.latest = b""

    def put(self, payload: bytes) -> None:
        self.latest = payload


@dataclass
class MemorySwarm:
    params: Params
    swarm: str = "memory"
    hub: bool = True
    rate: float | None = None  # None: lockstep
    deadline: float = DEFAULT_DEADLINE
    checkpoints: bool = False  # the world checkpoints every tick (`restart_world` resumes from it)
    clock: FakeClock = field(default_factory=FakeClock)
    seed: int = 0  # the order in which tokens come again after `mend`

    def __post_init__(self) -> None:
        self.bus = LinkedBus(self.seed)
        self.keys = wire.Keys(self.swarm)
        self.records = Records()
        self.status = Lines()
        self.processes: dict[str, Process] = {}
        self.router = self.bus.transport()  # the router's token: the world follows it
        self.router.token(self.keys.router_alive)
        self.start_monitor()
        if self.hub:
            self.start_hub()
        self.saved = LatestBytes()
        self.start_world()
        self.agents: dict[int, AgentLogic] = {}
        for i in range(self.params.n_agents):
            self.start_agent(i)

    def start_monitor(self, restart: bool = False) -> None:
        """The monitor's process (again, on the same log, after `stop("monitor")`)."""
        resume = None
        if restart:
            lines = [json.dumps(r) for r in self.records.records]
            resume = read_resume(lines, self.swarm, self.params)
        self.monitor = MonitorLogic(self.params, self.keys, self.clock.now, positions=True, resume=resume)
        t, log = self.bus.transport(), Lines()
        r = wire_monitor(self.monitor, t, log, self.records, self.status, self.swarm, self.clock)
        self.processes["monitor"] = Process("monitor", r, t, log)

    def restart_monitor(self) -> None:
        self.stop("monitor")
        self.start_monitor(restart=True)

    def start_hub(self) -> None:
        """The hub's process (again, after `stop("hub")`)."""
        self.hub_logic = HubLogic(self.params, self.keys, self.clock.now)
        t, log = self.bus.transport(), Lines()
        self.processes["hub"] = Process("hub", wire_hub(self.hub_logic, t, log, self.clock), t, log)

    def cut(self, names: Iterable[str] | None = None) -> None:
        """Links down: these processes' (None: every one, the router's token
        too, as when the router dies)."""
        chosen = self._links(names)
        self.bus.cut(chosen)

    def mend(self, names: Iterable[str] | None = None) -> None:
        """Links up again (None: every one, the router's too)."""
        self.bus.mend(self._links(names))

    def _links(self, names: Iterable[str] | None) -> list[MemoryTransport]:
        if names is None:
            return [self.router, *(p.transport for p in self.processes.values())]
        return [self.processes[n].transport for n in names]

    def deliver(self, n: int) -> None:
        """Exactly n more deliveries (fewer if the run ends first), moving the
        clock only when nothing else is left: a fault then lands there."""
        self.bus.budget = n
        try:
            self.run(until=lambda: self.bus.budget == 0 or self.processes["world"].stopped)
        finally:
            self.bus.budget = None

    def advance(self, seconds: float) -> None:
        """Run for `seconds` of the fake clock (however little happens)."""
        end = self.clock.now + seconds
        while not self.processes["world"].stopped:
            if self.turn():
                continue
            wake = min(
                (p.reactor.logic.wake_at() for p in self.processes.values() if not p.stopped),
                default=math.inf,
            )
            if wake > end:
                break
            self.clock.now = max(self.clock.now, wake)
        self.clock.now = max(self.clock.now, end)

    def start_world(self, resume: checkpoint.Checkpoint | None = None) -> None:
        """The world's process (again, from a checkpoint, after `stop("world")`)."""
        self.world = WorldLogic(
            self.params, self.keys, self.clock.now, rate=self.rate, deadline=self.deadline,
            wait_monitor=True, checkpoints=self.checkpoints,
            fingerprint=checkpoint.fingerprint(self.params, self.swarm), resume=resume,
        )  # fmt: skip
        t, log = self.bus.transport(), Lines()
        r = wire_world(self.world, t, log, self.clock, checkpoint_file=self.saved)
        self.processes["world"] = Process("world", r, t, log)

    def restart_world(self) -> None:
        """Stop the world (as a kill: nothing more leaves it) and start it
        again from its newest checkpoint."""
        self.stop("world")
        self.bus.pump()
        self.start_world(checkpoint.decode(self.saved.latest, self.params, self.swarm))

    def start_agent(self, i: int) -> None:
        """Agent i's process (again, after `stop(f"agent{i}")`: a restart)."""
        logic = self.agents[i] = AgentLogic(i, self.params, self.keys, self.clock.now, use_hub=self.hub)
        t, log = self.bus.transport(), Lines()
        wiring = AgentWiring(logic, t, log, self.clock)
        self.processes[f"agent{i}"] = Process(f"agent{i}", wiring.reactor, t, log, wiring.maintain)

    def stop(self, name: str) -> None:
        self.processes[name].stop()

    def turn(self) -> bool:
        """Deliver everything, then one turn of every process; whether anything happened."""
        busy = self.bus.pump() > 0
        for proc in list(self.processes.values()):
            if proc.stopped:
                continue
            busy = proc.reactor.turn() or busy
            if proc.maintain is not None:
                proc.maintain()
            if proc.reactor.failure is not None:
                raise proc.reactor.failure
            if proc.reactor.finished():
                proc.stop()
                busy = True
        return self.bus.pump() > 0 or busy

    def run(self, until: Callable[[], bool] | None = None, max_seconds: float = 3600.0) -> None:
        """Until the world is done (or `until()`), moving the clock only when idle."""
        end = self.clock.now + max_seconds
        while not (until() if until is not None else self.processes["world"].stopped):
            if self.turn():
                continue
            wake = min(
                (p.reactor.logic.wake_at() for p in self.processes.values() if not p.stopped),
                default=math.inf,
            )
            if wake > end:
                raise RuntimeError(f"the in-memory swarm is stuck at t={self.world.step.t}")
            self.clock.now = max(self.clock.now, wake)

    def ticks(self) -> list[dict[str, Any]]:
        return [r for r in self.records.records if "t" in r and "event" not in r]
