"""One writer per log: a second monitor on a log another monitor writes is
refused, naming the holder; a standby waits and takes the log over when the
holder dies, every tick still logged exactly once."""

from __future__ import annotations

import os
import signal
import socket

import pytest

from .conftest import Swarm, wait_for, zswarm_cmd

pytestmark = pytest.mark.integration

SMALL = {"n_agents": 4, "k": 2, "arena": 8.0, "seed": 3}


def test_a_second_monitor_on_the_same_log_is_refused_naming_the_holder(make_swarm) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm({**SMALL, "steps": 400})
    sw.start(world_args=["--pace", "100"])
    wait_for(lambda: sw.last_t() >= 20, 30, "tick 20")
    holder = sw.procs.procs["monitor"].pid
    link = sw.procs.dir / "other-name.jsonl"
    os.symlink(sw.log_path, link)  # another path to the same file is the same log
    for name, log in (("second", sw.log_path), ("by-link", link)):
        proc = sw.procs.start(name, zswarm_cmd("monitor", "--log", str(log), "--quiet", *sw.common()))
        assert proc.wait(30) == 1, sw.procs.log(name)
        err = sw.procs.log(name)
        assert f"zswarm monitor: error: the log {log} is being written by another monitor: pid {holder} on " \
               f"host {socket.gethostname()} (since " in err, err  # fmt: skip
        assert "connecting" not in err  # refused before its session opened
    sw.wait_end(timeout=60)
    assert [r["t"] for r in sw.ticks()] == list(range(400)), "every tick exactly once, by the one writer"
    assert sum(1 for r in sw.records() if r.get("event") == "start") == 1


@pytest.mark.slow  # the slow set's; the default run keeps the refused second monitor (one writer a log)
def test_a_standby_monitor_takes_the_log_over_when_the_holder_dies(make_swarm) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm({**SMALL, "steps": 600})
    sw.start(world_args=["--pace", "100"])
    wait_for(lambda: sw.last_t() >= 20, 30, "tick 20")
    standby = sw.procs.start(
        "standby", zswarm_cmd("monitor", "--log", str(sw.log_path), "--quiet", "--standby", *sw.common())
    )
    wait_for(lambda: "standby: the log" in sw.procs.log("standby"), 30, "the standby to wait")
    assert f"pid {sw.procs.procs['monitor'].pid}" in sw.procs.log("standby")
    wait_for(lambda: sw.last_t() >= 150, 30, "tick 150")
    sw.procs.kill("monitor", signal.SIGKILL)
    sw.procs.wait("monitor", 5)
    code = sw.procs.wait("world", 60)
    assert code == 0, sw.procs.log("world")
    assert standby.wait(30) == 0, sw.procs.log("standby")
    assert "took over the log" in sw.procs.log("standby")
    records = sw.records()
    assert [r["t"] for r in sw.ticks()] == list(range(600)), "every tick exactly once across the two"
    assert sum(1 for r in records if r.get("event") == "start") == 1
    resumes = [r for r in records if r.get("event") == "monitor_resume"]
    assert len(resumes) == 1 and records[-1]["event"] == "end", records[-1]
