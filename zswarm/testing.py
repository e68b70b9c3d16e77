"""What a test (zswarm's own, or one of a project built on it) needs to run
zswarm without a network: the in-memory transport, a whole swarm in one
process, a fake clock, builders of every message with sensible defaults,
and a free port.

This module owns the public face of those helpers (docs/api.md); the bus
and the swarm are the runtime's own (`zswarm.net.transport`,
`zswarm.net.memory_swarm`), exported here unchanged.
"""

from __future__ import annotations

import socket
from collections.abc import Iterable, Mapping

from zswarm import wire
from zswarm.net.hardware_swarm import HardwareMemorySwarm
from zswarm.net.memory_swarm import FakeClock, MemorySwarm
from zswarm.net.transport import MemoryBus, MemoryTransport, ThreadedBus

__all__ = [
    "EMPTY",
    "FakeClock",
    "HardwareMemorySwarm",
    "MemoryBus",
    "MemorySwarm",
    "MemoryTransport",
    "ThreadedBus",
    "bundle",
    "cmd",
    "event",
    "free_port",
    "obs",
    "roster",
    "state",
    "tick",
]

Pair = tuple[float, float]
Memory = tuple[float, float, int]  # a sighting: its point and its stamp (the tick it was made at)

EMPTY: Memory = (0.0, 0.0, wire.NONE_STAMP)  # an empty memory slot (its point means nothing)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nothing listens on now (the system's choice; it may be
    taken again before it is used, which on loopback does not happen in practice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


# ------------------------------------------------------------------ messages
#
# The defaults describe tick `t` of a small lockstep swarm: agents 0 and 1,
# agent j at (1 + j, 1 + j), nothing remembered, two targets at (3, 3) and
# (4, 4). Every field can be given; `.encode()` gives the bytes a process
# receives.


def state(id: int = 0, t: int = 0, x: Pair = (1.0, 1.0), *, a_r: float = 2.0, s: bool = False,
          own: Memory = EMPTY, offer: Memory | None = None, origin: int = -1,
          proof: bytes = b"") -> wire.State:  # fmt: skip
    """Agent `id`'s State of tick `t`; its offer is its own sighting unless given (share=own)."""
    return wire.State(t, id, x, a_r, s, own, own if offer is None else offer, origin, proof)


def obs(id: int = 0, t: int = 0, *, x: Pair = (1.0, 1.0), targets: tuple[tuple[int, float, float], ...] = (),
        roster: tuple[int, ...] = (0, 1), joined: bool = False, lockstep: bool = True, wait: float = 0.5,
        proofs: tuple[bytes, ...] = ()) -> wire.Obs:  # fmt: skip
    """The world's Obs of tick `t` for agent `id`: no target in reach unless given."""
    return wire.Obs(t, id, x, targets, roster, joined, lockstep, wait, proofs)


def cmd(id: int = 0, t: int = 0, v: Pair = (0.0, 0.0), *, s: bool = False) -> wire.Cmd:
    """Agent `id`'s command answering the Obs of tick `t`."""
    return wire.Cmd(t, id, v, s)


def roster(
    t: int = 0, ids: tuple[int, ...] = (0, 1), *, lockstep: bool = True, wait: float = 0.5
) -> wire.Roster:
    """The world's roster of tick `t` (the agents it sent an Obs)."""
    return wire.Roster(t, ids, lockstep, wait)


def bundle(
    t: int = 0, states: Iterable[wire.State] | None = None, *, ids: tuple[int, ...] = (0, 1)
) -> wire.Bundle:
    """The hub's Bundle of tick `t`: of `states`, or of a default State of each of `ids`."""
    rows = list(states) if states is not None else [state(i, t) for i in ids]
    return wire.Bundle.of(t, rows)


def tick(t: int = 0, *, ids: tuple[int, ...] = (0, 1), x: tuple[float, ...] | None = None,
         s: tuple[bool, ...] | None = None, y: tuple[float, ...] = (3.0, 3.0, 4.0, 4.0),
         covered: tuple[bool, ...] | None = None, engaged: int | None = None, covered_sum: int | None = None,
         engaged_sum: int | None = None, steps: int | None = None, late: tuple[int, ...] = (),
         duration: float = 0.01, lockstep: bool = True, final: bool = False,
         dropped: Mapping[str, int] | None = None) -> wire.Tick:  # fmt: skip
    """The world's Tick of `t`. Left out: agent j at (1 + j, 1 + j), the
    first one tracking; the first target covered; `engaged` the agents
    tracking; the running sums those of a run where every tick was this one
    (`steps` = t + 1)."""
    x = tuple(v for j in range(len(ids)) for v in (1.0 + j, 1.0 + j)) if x is None else x
    s = tuple(j == 0 for j in range(len(ids))) if s is None else s
    covered = tuple(j == 0 for j in range(len(y) // 2)) if covered is None else covered
    engaged = sum(s) if engaged is None else engaged
    steps = t + 1 if steps is None else steps
    covered_sum = steps * sum(covered) if covered_sum is None else covered_sum
    engaged_sum = steps * engaged if engaged_sum is None else engaged_sum
    return wire.Tick(t, ids, x, s, y, covered, engaged, covered_sum, engaged_sum, steps, late, duration,
                     lockstep, final, dict(dropped or {}))  # fmt: skip


Detail = Mapping[str, int | float | str | bool]


def event(kind: str = "agent_leave", t: int = 0, *, wall: float = 1.7e9, source: str = "world",
          subject: str = "agent/0", detail: Detail | None = None) -> wire.Event:  # fmt: skip
    """An Event `source` reports: what happened (`kind`), at tick `t`, to `subject`."""
    return wire.Event(t, wall, source, kind, subject, dict(detail or {}))
