"""Hardware mode over real processes: the world as a virtual-target server
and three agents driving simulated diff-drive bodies; the world's Ticks
carry the poses the agents report, and SIGTERM makes an agent stop its body
before it leaves."""

from __future__ import annotations

import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest
import zenoh

from zswarm import wire
from zswarm.params import toml_text
from zswarm.repro import robots
from zswarm.repro.robots import RobotSetup

from .conftest import ROOT, Procs, Router, child_env, read_jsonl, ticks, wait_for, zenoh_conf, zswarm_cmd

pytestmark = pytest.mark.integration

SETUP = RobotSetup(n_robots=3, k=2, duration_s=300.0)  # 400 ticks: longer than the test runs


def test_hardware_mode_ticks_carry_the_reported_poses_and_sigterm_stops_the_body_first(
    procs: Procs, swarm: str, router: Router, tmp_path: Path
) -> None:
    params = SETUP.params(memory=True, seed=3)
    config = tmp_path / "params.toml"
    config.write_text(toml_text(params))
    common = ["--config", str(config), "--swarm", swarm, "--connect", router.endpoint]
    keys = wire.Keys(swarm)
    poses: queue.SimpleQueue[wire.Pose] = queue.SimpleQueue()
    stopped = threading.Event()  # agent 0's last Pose, which says its body stopped, has arrived

    def on_pose(s: zenoh.Sample) -> None:
        i = keys.agent_id(str(s.key_expr), "pose")
        pose = wire.decode_pose(s.payload.to_bytes(), i, params.arena, params.n_agents)
        poses.put(pose)
        if pose.id == 0 and pose.stopped:
            stopped.set()

    log = tmp_path / "monitor.jsonl"
    with zenoh.open(zenoh_conf("client", [router.endpoint])) as session:
        sub = session.declare_subscriber(keys.all_poses, on_pose)
        time.sleep(0.3)
        procs.start("monitor", zswarm_cmd("monitor", "--log", str(log), "--quiet", "--positions", *common))
        procs.start("world", zswarm_cmd("world", "--hardware", "--wait-monitor", "--pace", "20", *common))
        for i in range(params.n_agents):
            procs.start(f"agent{i}", zswarm_cmd("agent", "--id", str(i), "--body", "diffdrive", *common))
        procs.wait_for("world", lambda: len(ticks(read_jsonl(log))) >= 30, 60, "30 ticks in hardware mode")
        procs.kill("agent0", signal.SIGTERM)
        assert procs.wait("agent0", 10) == 128 + signal.SIGTERM  # the shell's SystemExit
        wait_for(stopped.is_set, 10, "agent 0's last pose")
        sub.undeclare()
    seen: dict[tuple[int, int], list[wire.Pose]] = {}
    while not poses.empty():
        p = poses.get()
        seen.setdefault((p.id, p.t), []).append(p)

    # The Tick of tick t holds each agent's Pose(t + 1): the pose it reported
    # after its decision, which the world did not compute.
    tk = ticks(read_jsonl(log))
    checked = 0
    for r in tk[:25]:
        assert r["ids"] == [0, 1, 2] and r["late"] == [], r
        for q, i in enumerate(r["ids"]):
            reported = {tuple(p.x) for p in seen[(i, r["t"] + 1)] if not p.stopped}
            assert reported == {(r["x"][q][0], r["x"][q][1])}, (r["t"], i)
            checked += 1
    assert checked == 75
    moved = {tuple(x) for r in tk[:25] for x in r["x"]}
    assert len(moved) > 30, "the bodies stood still"

    # SIGTERM: the body stopped first (log), and the last Pose says so.
    text = procs.log("agent0")
    assert "stopping: body stopped" in text
    assert text.index("stopping: body stopped") < text.index("stopped after")
    last = max((p for (i, _), ps in seen.items() if i == 0 for p in ps), key=lambda p: (p.t, p.stopped))
    assert last.stopped and last.v == (0.0, 0.0)


# slow: the default run keeps hardware mode's processes (above) and the experiment in process
@pytest.mark.slow
def test_the_robot_experiment_runs_as_processes_from_its_launch_file(tmp_path: Path) -> None:
    """A short run per condition (the full table: docs/hardware.md), equal
    to the in-process experiment's runs of the same seeds."""
    plan = ROOT / "deploy/examples/robots-hardware.toml"
    argv = ["--plan", str(plan), "--runs", "1", "--duration-s", "45", "--base-seed", "5"]
    done = subprocess.run(
        [sys.executable, "-m", "zswarm.repro.robot_processes", *argv, "--compare",
         "--run-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=240, env=child_env(), cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout
    in_process = robots.experiment(replace(RobotSetup(), runs=1, duration_s=45.0), base_seed=5)
    assert min(in_process.percent(True) + in_process.percent(False)) > 0, "too quiet to compare"
    assert robots.summary_line(in_process) in out, out
    assert "every run equals the in-process experiment's" in out
    for name in ("memory-0", "nomemory-0"):
        logs = {p.name for p in (tmp_path / name).iterdir()}
        assert {"world.log", "monitor.jsonl", "summary.json", "agent5.log"} <= logs
        assert "hardware mode" in (tmp_path / name / "world.log").read_text()
