"""`zswarm reproduce` as a user runs it, on two worker processes: Ctrl-C to
its process group stops it cleanly, and the same command resumes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from helpers import REPRO_TINY as TINY
from helpers import REPRO_TINY_RUNS as TINY_RUNS


def lines(path: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def test_ctrl_c_stops_cleanly_and_the_same_command_resumes(tmp_path: Path) -> None:
    # The real thing: the multi-process command, Ctrl-C to its process group.
    args = [sys.executable, "-m", "zswarm.cli", "reproduce", "--out", str(tmp_path), "--workers", "2", *TINY]
    args.append("--allow-dirty")  # a subprocess: the checkout's state is not what is tested
    args[args.index("--steps") + 1] = "3000"  # long enough to be interrupted midway
    proc = subprocess.Popen(args, stderr=subprocess.PIPE, text=True, start_new_session=True)
    results = tmp_path / "runs.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not results.exists() or len(lines(results)) < 3):
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "run the same command again to resume" in err
    saved = len(lines(results))
    assert 3 <= saved < TINY_RUNS
    again = subprocess.run(args, stderr=subprocess.PIPE, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert f"resuming: {saved} of {TINY_RUNS}" in again.stderr
    assert len(lines(results)) == TINY_RUNS
    assert "2 session(s)" in (tmp_path / "REPRODUCTION.md").read_text()
