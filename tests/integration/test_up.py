"""`zswarm up` end to end, its shutdown, and parameters refused at start."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import Procs, free_port, pid_alive, read_jsonl, ticks, wait_for, zswarm_cmd

pytestmark = pytest.mark.integration

SMALL = ["--agents", "5", "--k", "3", "--arena", "8", "--seed", "5"]


def children(run_dir: Path) -> list[int]:
    return [int(p["pid"]) for p in json.loads((run_dir / "processes.json").read_text())]


@pytest.mark.parametrize("clock", [["--lockstep"], ["--rate", "25"]], ids=["lockstep", "realtime"])
def test_up_runs_a_small_swarm_end_to_end(procs: Procs, tmp_path: Path, swarm: str, clock: list[str]) -> None:
    run_dir = tmp_path / "run"
    up = procs.start("up", zswarm_cmd("up", *SMALL, "--ticks", "60", *clock, "--run-dir", str(run_dir),
                                      "--quiet", "--swarm", swarm), stdout=True)  # fmt: skip
    out, _ = up.communicate(timeout=60)
    text = out.decode()
    assert up.returncode == 0, text + procs.log("up")
    assert "Xi = " in text and "Theta = " in text and f"log: {run_dir / 'monitor.jsonl'}" in text
    records = read_jsonl(run_dir / "monitor.jsonl")
    assert records[0]["event"] == "start" and records[0]["params"]["n_agents"] == 5
    assert [r["t"] for r in ticks(records)] == list(range(60))
    assert records[-1]["event"] == "end"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert f"Xi = {summary['xi']:.6f}" in text
    assert (run_dir / "params.toml").read_text().count("n_agents = 5") == 1
    for name in ("router", "world", "monitor", "agent0"):
        assert (run_dir / f"{name}.log").exists()
    for pid in children(run_dir):
        assert not pid_alive(pid), f"process {pid} left behind"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_up_stops_every_process_within_2s_on_a_signal(
    procs: Procs, tmp_path: Path, swarm: str, sig: int
) -> None:
    run_dir = tmp_path / "run"
    up = procs.start("up", zswarm_cmd("up", *SMALL, "--ticks", "100000", "--pace", "100", "--run-dir",
                                      str(run_dir), "--quiet", "--swarm", swarm))  # fmt: skip
    procs.wait_for("up", lambda: len(ticks(read_jsonl(run_dir / "monitor.jsonl"))) >= 20, 30, "20 ticks")
    pids = children(run_dir)
    assert len(pids) == 5 + 4  # agents; router, hub, world, monitor
    # Agents and the monitor run SCHED_BATCH, every thread (Zenoh's inherit it);
    # the router, hub and world, on each tick's critical path, run normal.
    for p in json.loads((run_dir / "processes.json").read_text()):
        want = os.SCHED_BATCH if p["name"].startswith("agent") or p["name"] == "monitor" else os.SCHED_OTHER
        threads = [int(tid) for tid in os.listdir(f"/proc/{p['pid']}/task")]
        assert len(threads) > 1 and {os.sched_getscheduler(tid) for tid in threads} == {want}, p["name"]
    began = time.monotonic()
    up.send_signal(sig)
    up.wait(5)
    wait_for(lambda: not any(pid_alive(p) for p in pids), 2.5, "every process to end")
    assert time.monotonic() - began < 2.0
    assert up.returncode in (130, 128 + signal.SIGTERM)


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["up", "--agents", "5", "--k", "10"], "k=10"),
        (["up", "--agents", "5", "--k", "2", "--rate", "0"], "--rate=0"),
        (["up", "--agents", "5", "--k", "2", "--swarm", "a/b"], "swarm id"),
        (["agent", "--id", "7", "--agents", "5", "--k", "2"], "--id=7"),
        (["world", "--agents", "5", "--k", "2", "--lease-ms", "5"], "--lease-ms=5"),
        (["world", "--agents", "5", "--k", "2", "--policy", "sneaky"], "sneaky"),
    ],
)
def test_invalid_parameters_are_refused_at_start(argv: list[str], named: str) -> None:
    done = subprocess.run(zswarm_cmd(*argv), capture_output=True, timeout=30)
    assert done.returncode == 2
    assert named in done.stderr.decode()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_each_process_closes_its_session_and_exits_within_2s(make_swarm, sig: int) -> None:  # type: ignore[no-untyped-def]
    sw = make_swarm({"n_agents": 3, "k": 2, "steps": 100000})
    sw.start(world_args=["--pace", "100"], hub=True)
    sw.wait_tick(10, 30)
    names = ["agent0", "hub", "world", "monitor", "router"]
    for name in names:
        began = time.monotonic()
        sw.procs.kill(name, sig)
        code = sw.procs.wait(name, 2.0)
        assert time.monotonic() - began < 2.0, name
        assert code in (0, 130, 128 + signal.SIGTERM), f"{name} exited {code}: {sw.procs.log(name)}"
        assert "Traceback" not in sw.procs.log(name), sw.procs.log(name)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_process_still_waiting_for_its_router_ends_on_a_signal(procs: Procs, swarm: str, sig: int) -> None:
    # Nothing listens on this port: zenoh.open keeps retrying, and Python
    # signal handlers cannot run inside it, so until the session is open the
    # default action must stand.
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = procs.start("agent0", zswarm_cmd("agent", "--id", "0", "--agents", "2", "--k", "1",
                                            "--connect", endpoint, "--swarm", swarm))  # fmt: skip
    wait_for(lambda: "connecting to" in procs.log("agent0"), 30, "the agent to try its router")
    time.sleep(0.5)
    began = time.monotonic()
    proc.send_signal(sig)
    assert procs.wait("agent0", 2.0) == -sig
    assert time.monotonic() - began < 2.0


def test_up_serves_a_dashboard_and_records_a_run_that_replays_to_the_same_figures(
    procs: Procs, tmp_path: Path, swarm: str
) -> None:
    run_dir, mcap = tmp_path / "run", tmp_path / "run.mcap"
    argv = zswarm_cmd("up", *SMALL, "--ticks", "120", "--run-dir", str(run_dir), "--quiet", "--swarm", swarm,
                      "--dash", "--record", str(mcap))  # fmt: skip
    up = procs.start("up", argv, stdout=True)
    out, _ = up.communicate(timeout=90)
    text = out.decode()
    assert up.returncode == 0, text + procs.log("up")
    assert "dashboard http://127.0.0.1:" in text and f"recording into {mcap}" in text
    summary = json.loads((run_dir / "summary.json").read_text())
    replay = subprocess.run(zswarm_cmd("replay", str(mcap), "--print", "--speed", "1000"),
                            capture_output=True, text=True, timeout=60, check=True)  # fmt: skip
    last = replay.stdout.strip().splitlines()[-1].split()
    assert last[0] == "t=119"
    assert float(last[1].removeprefix("xi=")) == pytest.approx(summary["xi"], abs=1e-12)
    assert float(last[2].removeprefix("theta=")) == pytest.approx(summary["theta"], abs=1e-12)
    for pid in children(run_dir):
        assert not pid_alive(pid), f"process {pid} left behind"


def test_up_from_a_directory_holding_a_zswarm_folder_starts_the_installed_package(
    procs: Procs, tmp_path: Path, swarm: str
) -> None:
    """Run from the folder that holds a checkout, `python -m` would put that
    folder first on every child's path, where its zswarm/ shadows the package."""
    shadow = tmp_path / "zswarm"
    shadow.mkdir()
    (shadow / "__init__.py").write_text('raise ImportError("the zswarm folder of the working directory")\n')
    run_dir = tmp_path / "run"
    # `-P` for up itself, as the `zswarm` script starts it: its folder, not the working one, comes first.
    flags = [*SMALL, "--ticks", "30", "--run-dir", str(run_dir), "--quiet", "--swarm", swarm]
    argv = [sys.executable, "-P", "-m", "zswarm.cli", "up", *flags]
    up = procs.start("up", argv, stdout=True)  # in tmp_path, the test's working directory
    out, _ = up.communicate(timeout=90)
    assert up.returncode == 0, out.decode() + procs.log("up")
    assert [r["t"] for r in ticks(read_jsonl(run_dir / "monitor.jsonl"))] == list(range(30))
    assert all(p["args"][:4] == [sys.executable, "-P", "-m", "zswarm.cli"]
               for p in json.loads((run_dir / "processes.json").read_text()))  # fmt: skip
