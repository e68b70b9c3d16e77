"""Launch files over real processes: the one-machine example runs to the end, and
a swarm in Zenoh peer mode runs with no router at all, matches the simulator,
and carries on when the router it started with is killed."""

from __future__ import annotations

import json
import os
import random
import signal
import socket
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from zswarm.core.state import initial_world
from zswarm.params import Params
from zswarm.sim import engine

from .conftest import ROOT, Procs, free_port, read_jsonl, ticks, zswarm_cmd

pytestmark = pytest.mark.integration

PARITY: dict[str, Any] = {
    "n_agents": 10,
    "k": 5,
    "memory": 20,
    "arena": 8.0,
    "policy": "evasive",
    "steps": 300,
    "seed": 5,
}


def free_ports(count: int) -> int:
    """The first of `count` consecutive free ports of 127.0.0.1."""
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(20000, 60000 - count)
        try:
            for port in range(base, base + count):
                with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                    s.bind(("127.0.0.1", port))
        except OSError:
            continue
        return base
    raise AssertionError("no run of free ports")


# Agents wait 0.4 x the deadline for the states of a tick, then decide with
# what they have: on a loaded machine a state can come later than the
# default 0.4 s, and a decision without it leaves the simulator's run. A
# parity run waits longer, so that it compares the strategy, not the load.
PATIENT = ["--deadline", "5"]


def peer_plan(swarm: str, router_port: int | None, world_flags: list[str]) -> str:
    params = "\n".join(f"{k} = {json.dumps(v)}" for k, v in PARITY.items())
    router = f'[router]\nhost = "here"\nport = {router_port}\n' if router_port else ""
    return f"""
swarm = "{swarm}"
mode = "peer"
lease_ms = 1000
[params]
{params}
[peer]
port = {free_ports(3 + int(PARITY["n_agents"]))}
[[host]]
name = "here"
address = "127.0.0.1"
{router}
[[process]]
kind = "world"
host = "here"
flags = {json.dumps(["--wait-monitor", *world_flags])}
[[process]]
kind = "monitor"
host = "here"
flags = ["--positions"]
[[agents]]
ids = "0-{int(PARITY["n_agents"]) - 1}"
host = "here"
"""


def assert_parity(run_dir: Path) -> dict[str, Any]:
    params = Params.from_dict(PARITY)
    ref = engine.run(initial_world(params), params, params.steps, record=True)
    assert ref.trace is not None and ref.covered > 0 and ref.engaged > 0
    tk = ticks(read_jsonl(run_dir / "monitor.jsonl"))
    assert [r["t"] for r in tk] == list(range(params.steps))
    for r in tk:
        assert r["ids"] == list(range(params.n_agents)) and r["late"] == [], f"tick {r['t']}"
        err = np.abs(np.array(r["x"]) - ref.trace.x[r["t"]]).max()
        assert err == 0.0, f"tick {r['t']}: positions differ by {err}"
    summary: dict[str, Any] = json.loads((run_dir / "summary.json").read_text())
    assert (summary["covered"], summary["engaged"]) == (ref.covered, ref.engaged)
    return summary


def test_up_plan_runs_the_one_machine_example_to_the_end(procs: Procs, tmp_path: Path, swarm: str) -> None:
    text = (ROOT / "deploy/launch/one-machine.toml").read_text()
    assert 'swarm = "demo"' in text and "port = 7447" in text
    plan = tmp_path / "one-machine.toml"  # the example, on a free port and a swarm of its own
    plan.write_text(
        text.replace('swarm = "demo"', f'swarm = "{swarm}"').replace("port = 7447", f"port = {free_port()}")
    )
    run_dir = tmp_path / "run"
    up = procs.start(
        "up", zswarm_cmd("up", "--plan", str(plan), "--run-dir", str(run_dir), "--quiet"), stdout=True
    )
    out, _ = up.communicate(timeout=90)
    assert up.returncode == 0, out.decode() + procs.log("up")
    steps = Params.from_toml(run_dir / "params.toml").steps
    records = read_jsonl(run_dir / "monitor.jsonl")
    assert [r["t"] for r in ticks(records)] == list(range(steps))
    assert records[-1]["event"] == "end" and "done: " in out.decode()
    started = {p["name"] for p in json.loads((run_dir / "processes.json").read_text())}
    assert started == {"router", "hub", "monitor", "world", *(f"agent{i}" for i in range(6))}


def test_a_peer_swarm_with_no_router_matches_the_simulator(procs: Procs, tmp_path: Path, swarm: str) -> None:
    plan = tmp_path / "peer.toml"
    plan.write_text(peer_plan(swarm, None, PATIENT))
    run_dir = tmp_path / "run"
    up = procs.start(
        "up", zswarm_cmd("up", "--plan", str(plan), "--run-dir", str(run_dir), "--quiet"), stdout=True
    )
    out, _ = up.communicate(timeout=120)
    assert up.returncode == 0, out.decode() + procs.log("up")
    names = {p["name"] for p in json.loads((run_dir / "processes.json").read_text())}
    assert "router" not in names
    assert_parity(run_dir)


# slow: the default run keeps a peer swarm's parity (above)
@pytest.mark.slow
def test_a_peer_swarm_carries_on_when_its_router_is_killed(procs: Procs, tmp_path: Path, swarm: str) -> None:
    plan = tmp_path / "peer.toml"
    plan.write_text(peer_plan(swarm, free_port(), ["--pace", "40", *PATIENT]))
    run_dir = tmp_path / "run"
    argv = zswarm_cmd("up", "--plan", str(plan), "--run-dir", str(run_dir), "--quiet", "--restart", "never")
    up = procs.start("up", argv, stdout=True)
    procs.wait_for("up", lambda: len(ticks(read_jsonl(run_dir / "monitor.jsonl"))) >= 60, 90, "60 ticks")
    pid = next(
        p["pid"] for p in json.loads((run_dir / "processes.json").read_text()) if p["name"] == "router"
    )
    os.kill(int(pid), signal.SIGKILL)  # by its pid: a process of this test's up
    killed_at = len(ticks(read_jsonl(run_dir / "monitor.jsonl")))
    out, _ = up.communicate(timeout=120)
    assert up.returncode == 0, out.decode() + procs.log("up")
    assert "process_exit router" in out.decode()
    assert killed_at < PARITY["steps"] - 50, (
        "the run ended too soon after the router's death to show anything"
    )
    assert_parity(run_dir)  # every tick, every agent, bit for bit: the router was never on the path
