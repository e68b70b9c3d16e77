"""`zswarm up --plan` refuses a plan or a host it cannot run before anything
starts, as a process of its own: exit 2, the reason named, no run directory."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

# A routed plan of three robots and a laptop, none of them this machine.
PLAN = """
swarm = "lab"
mode = "routed"
[params]
n_agents = 3
k = 2
[[host]]
name = "laptop"
address = "10.0.0.1"
[[host]]
name = "r0"
address = "10.0.0.10"
[[host]]
name = "r1"
address = "10.0.0.11"
[[host]]
name = "r2"
address = "10.0.0.12"
[router]
host = "laptop"
listen = ["tls/0.0.0.0:7447"]  # secure, as every plan of several hosts

[[process]]
kind = "world"
host = "laptop"
flags = ["--rate", "10"]
[[agents]]
ids = "0-2"
host = "r{id}"

"""


def test_up_refuses_a_bad_plan_or_host_before_anything_starts(tmp_path: Path) -> None:
    path = tmp_path / "plan.toml"
    path.write_text(PLAN)
    run_dir = tmp_path / "run"
    for extra, named in [
        (["--host", "nowhere"], "--host nowhere: the plan"),
        (["--agents", "5"], "--n-agents/--agents does not go with --plan"),
        ([], "none of its hosts"),
    ]:
        argv = [
            sys.executable,
            "-m",
            "zswarm.cli",
            "up",
            "--plan",
            str(path),
            "--run-dir",
            str(run_dir),
            *extra,
        ]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=60)
        assert done.returncode == 2 and named in done.stderr, done.stderr
        assert not run_dir.exists()
