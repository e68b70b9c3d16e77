"""A client written from docs/wire.md alone (examples/wire_client.py: plain Python, eclipse-zenoh
and msgpack) against a live lockstep swarm with a hub: it runs with zswarm made unimportable, and
its Xi and Theta, computed from the Ticks' running sums as the page says, are the monitor's tick
for tick; its Bundles hold the roster's agents, sorted, at their poses of the Tick before."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from typing import Any

import pytest

from tests.integration.conftest import ROOT, Procs, Router, Swarm

pytestmark = pytest.mark.integration

CLIENT = ROOT / "examples" / "wire_client.py"
PARAMS = {"n_agents": 5, "k": 2, "memory": 20, "arena": 8.0, "policy": "evasive", "steps": 120, "seed": 2}
# Runs the client with every zswarm import refused: it must stand on the page alone.
WITHOUT_ZSWARM = (
    "import runpy, sys; sys.modules['zswarm'] = None; sys.argv = sys.argv[1:]; "
    "runpy.run_path(sys.argv[0], run_name='__main__')"
)


def test_the_client_uses_nothing_of_zswarm() -> None:
    tree = ast.parse(CLIENT.read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert imported <= {"argparse", "json", "queue", "struct", "msgpack", "zenoh"}, imported
    text = CLIENT.read_text().splitlines()
    assert len([line for line in text if line.strip() and not line.lstrip().startswith("#")]) <= 70


def test_the_independent_client_follows_a_live_swarm(procs: Procs, swarm: str, router: Router) -> None:
    client = subprocess.Popen(
        [sys.executable, "-c", WITHOUT_ZSWARM, str(CLIENT), "--connect", router.endpoint, "--swarm", swarm,
         "--agents", str(PARAMS["n_agents"])],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=procs.dir,
    )  # fmt: skip
    procs.started.append(client)  # type: ignore[arg-type]  # ended at teardown whatever happens
    assert client.stdout is not None
    assert client.stdout.readline().strip() == "ready", client.stderr.read() if client.stderr else ""
    sw = Swarm(procs, swarm, router.endpoint, PARAMS)
    sw.start(world_args=["--pace", "40"], hub=True)
    out, err = client.communicate(timeout=120)
    assert client.returncode == 0, err
    sw.wait_end(timeout=60)
    records: list[dict[str, Any]] = [json.loads(line) for line in out.splitlines()]
    ticks = {r["t"]: r for r in records if r["message"] == "Tick"}
    logged = {r["t"]: r for r in sw.ticks()}
    assert sorted(ticks) == sorted(logged) == list(range(PARAMS["steps"]))
    for t, r in ticks.items():
        log = logged[t]
        assert (r["xi"], r["theta"], r["alive"]) == (log["xi"], log["theta"], log["alive"]), t
    assert ticks[PARAMS["steps"] - 1]["final"] and all(r["targets"] == 1 for r in ticks.values())
    bundles = [r for r in records if r["message"] == "Bundle"]
    assert len(bundles) >= PARAMS["steps"] // 2
    for b in bundles:
        assert b["ids"] == sorted(b["ids"]) and set(b["ids"]) <= set(range(PARAMS["n_agents"]))
        assert b["ticks"] == [b["t"]] * len(b["ids"])  # lockstep: every row of tick t
        assert all(0.0 <= c <= PARAMS["arena"] for pose in b["poses"] for c in pose)
    # A Bundle of tick t holds the poses the agents decide from at t: those the Tick of t - 1 ends on.
    full = [b for b in bundles if b["t"] - 1 in ticks and len(b["ids"]) == PARAMS["n_agents"]]
    assert len(full) >= 10
    for b in full:
        assert b["poses"][0] == ticks[b["t"] - 1]["first_pose"], b["t"]
