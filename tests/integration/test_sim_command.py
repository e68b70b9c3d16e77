"""`zswarm sim` and `zswarm sweep` as a user runs them: the command in a
process of its own, its output, its errors, a sweep over a pool of
processes, and Ctrl-C in the middle of one."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from zswarm.cli import main
from zswarm.params import Params
from zswarm.sim import sweep as sweeping


def zswarm(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "zswarm.cli", *args], capture_output=True, text=True, check=check, timeout=300
    )


def test_sim_json_carries_every_parameter_and_the_seed() -> None:
    out = zswarm("sim", "--steps", "2000", "--k", "7", "--seed", "42", "--json")
    rec = json.loads(out.stdout)
    assert rec["seed"] == 42
    assert rec["params"] == Params(steps=2000, k=7, seed=42).to_dict()
    assert 0 <= rec["xi"] <= 1 and 0 <= rec["theta"] <= 1
    assert rec["agent_steps_per_s"] > 0
    # the recorded parameters repeat the run exactly
    flags = [part for k, v in rec["params"].items() for part in ("--" + k.replace("_", "-"), str(v))]
    again = zswarm("sim", "--json", *flags)
    assert json.loads(again.stdout)["covered"] == rec["covered"]


def test_sim_prints_xi_theta_time_and_rate() -> None:
    out = zswarm("sim", "--steps", "1000").stdout
    for word in ("Xi", "Theta", "wall time", "agent-steps/s"):
        assert word in out


def test_sim_refuses_bad_input_with_a_clear_message() -> None:
    bad = zswarm("sim", "--k", "50", check=False)
    assert bad.returncode == 2
    assert "k=50 is not allowed" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_trace_files(tmp_path: Path) -> None:
    jl = tmp_path / "t.jsonl"
    npz = tmp_path / "t.npz"
    assert main(["sim", "--steps", "50", "--agents", "5", "--k", "2", "--trace", str(jl), "--json"]) == 0
    assert main(["sim", "--steps", "50", "--agents", "5", "--k", "2", "--trace", str(npz), "--json"]) == 0
    lines = jl.read_text().splitlines()
    assert len(lines) == 51
    last = json.loads(lines[-1])
    data = np.load(npz)
    assert data["x"].shape == (50, 5, 2) and data["y"].shape == (50, 1, 2)
    assert np.array_equal(np.array([a[:2] for a in last["agents"]]), data["x"][-1])
    too_long = zswarm("sim", "--steps", "30000", "--trace", str(jl), check=False)
    assert too_long.returncode == 2 and "too long for --trace" in too_long.stderr


def test_sweep_resumes_where_it_stopped(tmp_path: Path) -> None:
    out = tmp_path / "results.jsonl"
    args = ["sweep", "--grid", "k=2:4", "--seeds", "2", "--steps", "300", "--agents", "10", "--out", str(out)]
    assert main([*args, "--workers", "2", "--quiet"]) == 0
    full = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(full) == 6
    # Simulate an interruption: keep 2 finished runs and half of a third line.
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:2]) + lines[2][: len(lines[2]) // 2])
    done = sweeping.load_done(out)
    assert len(done) == 2 and out.read_text().endswith("\n")
    assert main([*args, "--workers", "1", "--quiet"]) == 0
    resumed = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(resumed) == 6
    by_seed = {r["seed"]: r["xi"] for r in full}
    assert {r["seed"]: r["xi"] for r in resumed} == by_seed  # same runs, same results


def test_sweep_interrupted_by_ctrl_c_keeps_its_results_and_resumes(tmp_path: Path) -> None:
    import os
    import signal
    import time

    out = tmp_path / "results.jsonl"
    cmd = [sys.executable, "-m", "zswarm.cli", "sweep", "--grid", "k=2:41", "--steps", "20000",
           "--agents", "42", "--out", str(out), "--workers", "2", "--quiet"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and (not out.exists() or out.read_text().count("\n") < 2):
            time.sleep(0.2)
        assert out.exists() and out.read_text().count("\n") >= 2, "no result arrived"
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=15)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130
    kept = sweeping.load_done(out)
    assert 2 <= len(kept) < 40
    finish = zswarm(*cmd[3:])
    assert "40 runs" in finish.stdout
    assert len(out.read_text().splitlines()) == 40
