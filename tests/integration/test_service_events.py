"""A frozen service is logged like a frozen agent: the monitor records the
hub's token going (past its lease) and coming back, and its own stall."""

from __future__ import annotations

import signal
import time
from typing import Any

import pytest

from .conftest import Swarm, wait_for

pytestmark = pytest.mark.integration

SMALL = {"n_agents": 3, "k": 2, "arena": 8.0, "seed": 2, "steps": 100000}


def events(sw: Swarm, kind: str) -> list[dict[str, Any]]:
    return [r for r in sw.records() if r.get("event") == kind]


def test_a_frozen_hub_and_a_frozen_monitor_are_logged(make_swarm) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm(SMALL)
    sw.start(world_args=["--pace", "50"], hub=True)
    sw.wait_tick(20, 30)
    sw.procs.kill("hub", signal.SIGSTOP)
    stopped = time.time()
    wait_for(lambda: events(sw, "service_leave"), 30, "the hub's leave (its lease is 1 s)")
    sw.procs.kill("hub", signal.SIGCONT)
    wait_for(lambda: events(sw, "service_join"), 30, "the hub's return")
    (leave,) = events(sw, "service_leave")
    (join,) = events(sw, "service_join")
    assert (leave["subject"], leave["source"], join["subject"]) == ("hub", "monitor", "hub")
    assert leave["wall"] > stopped and join["detail"]["down_s"] > 0
    t = sw.last_t()
    sw.procs.kill("monitor", signal.SIGSTOP)
    time.sleep(3.0)  # past the monitor's stall threshold (2 s); the world's history keeps the ticks
    sw.procs.kill("monitor", signal.SIGCONT)
    wait_for(lambda: events(sw, "monitor_stall"), 30, "the monitor's stall")
    (stall,) = events(sw, "monitor_stall")
    assert stall["detail"]["seconds"] >= 2.0 and stall["t"] > t
    wait_for(lambda: sw.last_t() >= stall["t"] + 20, 30, "ticks after the stall")
    logged = [r["t"] for r in sw.ticks()]
    assert logged == list(range(logged[-1] + 1)), "every tick once, through both freezes"
