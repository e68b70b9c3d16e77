"""The process shells themselves (the `run` of `zswarm world`, `agent`, `hub`
and `monitor`), each in a thread of this process, with a `ThreadedBus` as
their transport factory instead of Zenoh: a lockstep run equals the
simulator bit for bit, and the processes that serve for ever stop when told."""

from __future__ import annotations

import argparse
import json
import threading
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from helpers import param_args

from zswarm import testing
from zswarm.core.state import initial_world
from zswarm.net import agent_node, hub_node, monitor_node, world_node
from zswarm.params import Params
from zswarm.sim import engine

PARITY = {"n_agents": 6, "k": 3, "memory": 20, "arena": 8.0, "steps": 120, "seed": 5}


def parsed(command: ModuleType, *argv: str) -> argparse.Namespace:
    """The flags as `zswarm <command>` parses them."""
    parser = argparse.ArgumentParser()
    command.configure(parser)
    return parser.parse_args(list(argv))


class Shells:
    """Process shells in threads over one bus; each one's return code or what it raised."""

    def __init__(self, bus: testing.ThreadedBus) -> None:
        self.bus = bus
        self.stop = threading.Event()  # for those that serve until stopped: agents and hub
        self.threads: dict[str, threading.Thread] = {}
        self.results: dict[str, Any] = {}

    def factory(self, args: argparse.Namespace, name: str, mode: str | None) -> testing.MemoryTransport:
        assert mode is None, f"{name} asked for a Zenoh mode"
        return self.bus.transport()

    def start(self, name: str, command: ModuleType, argv: list[str], stops: bool = False) -> None:
        args = parsed(command, *argv)

        def run() -> None:
            try:
                self.results[name] = command.run(args, self.factory, self.stop if stops else None)
            except BaseException as exc:
                self.results[name] = exc

        self.threads[name] = thread = threading.Thread(target=run, name=name, daemon=True)
        thread.start()

    def join(self, name: str, timeout: float) -> Any:
        self.threads[name].join(timeout)
        assert not self.threads[name].is_alive(), f"{name} still runs after {timeout} s"
        return self.results[name]


@pytest.mark.parametrize("hub", [False, True], ids=["direct", "hub"])
def test_the_process_shells_over_a_threaded_bus_reproduce_the_simulator(tmp_path: Path, hub: bool) -> None:
    p = Params.from_dict(PARITY)
    ref = engine.run(initial_world(p), p, p.steps, record=True)
    assert ref.trace is not None and ref.covered > 0 and ref.engaged > 0, "too quiet to test parity"
    log, summary = tmp_path / "monitor.jsonl", tmp_path / "summary.json"
    common = ["--swarm", "threads", *param_args(PARITY)]
    shells = Shells(testing.ThreadedBus().start())
    try:
        shells.start("monitor", monitor_node, ["--log", str(log), "--quiet", "--positions", *common])
        if hub:
            shells.start("hub", hub_node, common, stops=True)
        # A patient deadline: on a loaded machine a thread can wait its turn
        # longer than the default's 0.4 s, and a decision without a state
        # would leave the simulator's run (it compares the strategy, not the load).
        world = ["--wait-monitor", "--deadline", "5", "--summary", str(summary), *common]
        shells.start("world", world_node, world)
        for i in range(p.n_agents):
            shells.start(f"agent{i}", agent_node, ["--id", str(i), *(["--hub"] if hub else []), *common],
                         stops=True)  # fmt: skip
        assert shells.join("world", 120) == 0
        assert shells.join("monitor", 10) == 0
    finally:
        shells.stop.set()
        for name in list(shells.threads):
            shells.threads[name].join(10)
        shells.bus.close()
    assert {name: code for name, code in shells.results.items()} == dict.fromkeys(shells.threads, 0)
    assert shells.bus.failure is None
    records = [json.loads(line) for line in log.read_text().splitlines()]
    tk = [r for r in records if "t" in r and "event" not in r]
    assert [r["t"] for r in tk] == list(range(p.steps))
    for r in tk:
        assert r["ids"] == list(range(p.n_agents)) and r["late"] == [], r
        assert np.array_equal(np.array(r["x"]), ref.trace.x[r["t"]]), f"tick {r['t']} differs"
    end = json.loads(summary.read_text())
    assert (end["covered"], end["engaged"]) == (ref.covered, ref.engaged)
    assert records[-1]["event"] == "end"
