"""A message of many batches, sent reliably, crosses `zswarm router` without stalling its links.

Zenoh fragments a message over its 64 KiB batch; sent with
CongestionControl.BLOCK, a router that forwards it on one worker thread
waits for its link's queue on the thread that would empty it, and every
session of the swarm loses the router past its lease. `zswarm router`
sends on a thread of its own for this (zconfig.ROUTER_RUNTIME), also when
it inherits the one-thread runtime from a zswarm process's environment.
"""

from __future__ import annotations

import time

import pytest
import zenoh

from zswarm.net import zconfig

from .conftest import Procs, Router, start_router, wait_for, zenoh_conf

pytestmark = pytest.mark.integration

SIZE = 200_000  # four batches


@pytest.fixture
def router(monkeypatch: pytest.MonkeyPatch, procs: Procs, swarm: str) -> Router:
    """conftest's router, started from a process whose own session set zswarm's
    runtime in its environment (as `up` restarting a router does)."""
    monkeypatch.setenv("ZENOH_RUNTIME", zconfig.ONE_THREAD_RUNTIME)
    return start_router(procs, swarm)


def test_a_large_reliable_message_arrives_and_no_session_loses_the_router(router: Router, swarm: str) -> None:
    key = f"zswarm/{swarm}/agent/3/cmd"
    got: list[int] = []
    left: list[str] = []
    conf = zenoh_conf("client", [router.endpoint])
    conf.insert_json5("transport/link/tx/lease", "1000")  # zswarm's default: a stall past it shows
    with zenoh.open(conf) as reader, zenoh.open(zenoh_conf("client", [router.endpoint])) as writer:
        reader.declare_subscriber(key, lambda s: got.append(len(s.payload.to_bytes())))
        reader.liveliness().declare_subscriber(
            f"zswarm/{swarm}/router/alive",
            lambda s: left.append(str(s.key_expr)) if s.kind == zenoh.SampleKind.DELETE else None,
        )
        pub = writer.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        wait_for(lambda: getattr(pub.matching_status, "matching", False), 10, "the reader's subscription")
        pub.put(bytes(SIZE))
        pub.put(b"after")
        wait_for(lambda: len(got) == 2, 10, f"both messages (got {got})")
        time.sleep(1.5)  # past the lease: a stalled router would have dropped the reader by now
    assert got == [SIZE, 5]
    assert left == [], "the reader lost the router"
