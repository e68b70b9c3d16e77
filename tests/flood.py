"""An Event flood, as an attacker on loopback would send it (tests/integration/test_event_flood.py).

`flood` puts Events on a swarm's event keys as fast as one Zenoh session
can for `seconds`: forged fault reports under `up`'s name (a fault of the
world in the log, if nobody checks), fault reports under an agent's name
(which may not report one), an agent's own kind of report (quarantine, at
the rate limit), and Events too large to be one. It speaks only the
documented wire (zswarm.wire) to the session it is given.
"""

from __future__ import annotations

import time
from collections import Counter

import zenoh

from zswarm import wire


def flood(session: zenoh.Session, keys: wire.Keys, agent: int, seconds: float,
          as_up: bool = True) -> Counter[str]:  # fmt: skip
    """Events sent, by what they are ("up fault_kill", "agent/3 fault_kill", ...)."""
    me = f"agent/{agent}"
    kinds: list[tuple[str, str, str]] = [(me, "fault_kill", "world"), (me, "quarantine", "agent/0")]
    if as_up:
        kinds.append(("up", "fault_kill", "world"))
    pubs = {source: session.declare_publisher(keys.event(source)) for source, _, _ in kinds}
    sent: Counter[str] = Counter()
    big = {f"f{i}": "x" * wire.EVENT_TEXT_MAX for i in range(wire.EVENT_DETAIL_MAX)}  # about 3.5 KB
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        for source, kind, subject in kinds:
            pubs[source].put(wire.Event(-1, time.time(), source, kind, subject, {"n": n}).encode())
            sent[f"{source} {kind}"] += 1
        if n % 10 == 0:
            pubs[me].put(wire.Event(-1, time.time(), me, "quarantine", "agent/0", big).encode())
            sent[f"{me} large"] += 1
        n += 1
    for pub in pubs.values():
        pub.undeclare()
    return sent
