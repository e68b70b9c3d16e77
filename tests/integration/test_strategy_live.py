"""A strategy from outside the package, live: `zswarm up --strategy` over real
processes equals `zswarm sim --strategy` (the reference driver) bit for bit
(docs/strategy.md, "Your own strategy")."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from strategy_plugins import write_example

from zswarm.params import Params
from zswarm.sim import reference

from .conftest import Procs, child_env, free_port, read_jsonl, ticks, zswarm_cmd

pytestmark = pytest.mark.integration

# A small arena, so that in 200 ticks targets are found, sightings are
# adopted and tracking states change.
SMALL = ["--agents", "8", "--k", "3", "--arena", "8", "--memory", "20", "--seed", "5"]


@pytest.mark.parametrize(
    "hub", [[], pytest.param(["--no-hub"], marks=pytest.mark.slow)], ids=["hub", "direct"]
)  # direct: the slow set's
def test_up_runs_an_outside_strategy_and_equals_the_simulator_bit_for_bit(
    procs: Procs, tmp_path: Path, swarm: str, monkeypatch: pytest.MonkeyPatch, hub: list[str]
) -> None:
    folder = tmp_path / "plugins"
    name = write_example(folder)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(folder), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.syspath_prepend(str(folder))  # the reference driver, here, imports it too
    run_dir = tmp_path / "run"
    up = procs.start("up", zswarm_cmd(
        "up", *SMALL, "--strategy", name, "--ticks", "200", "--positions", "--quiet", "--no-report", *hub,
        "--run-dir", str(run_dir), "--swarm", swarm, "--listen", f"tcp/127.0.0.1:{free_port()}",
    ), stdout=True)  # fmt: skip
    out, _ = up.communicate(timeout=120)
    text = out.decode()
    assert up.returncode == 0, text + procs.log("up")
    assert f"strategy {name}: every agent decides with it" in text
    params = Params.from_toml(run_dir / "params.toml")
    assert params.strategy == name and params.steps == 200
    ref = reference.run(params, record=True)
    assert ref.trace is not None and ref.covered > 0 and ref.engaged > 0, "too quiet to test parity"
    tk = ticks(read_jsonl(run_dir / "monitor.jsonl"))
    assert [r["t"] for r in tk] == list(range(params.steps))
    for r in tk:
        assert r["ids"] == list(range(params.n_agents)) and r["late"] == [], r
        assert np.array(r["x"]).tobytes() == ref.trace.x[r["t"]].tobytes(), f"tick {r['t']} differs"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert (summary["covered"], summary["engaged"]) == (ref.covered, ref.engaged)
    # And `zswarm sim --strategy`, as a user runs it, says the same.
    argv = ["sim", *SMALL, "--strategy", name, "--steps", "200", "--json"]
    sim = subprocess.run(zswarm_cmd(*argv), capture_output=True, text=True, timeout=120, env=child_env())
    assert sim.returncode == 0, sim.stderr
    rec = json.loads(sim.stdout)
    assert rec["params"] == params.to_dict()
    assert rec["engine"] == "reference" and (rec["covered"], rec["engaged"]) == (ref.covered, ref.engaged)
    assert (rec["xi"], rec["theta"]) == (summary["xi"], summary["theta"])


ROOT = Path(__file__).resolve().parents[2]


def env_with(path: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(path)])}


def zswarm(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "zswarm.cli", *args], capture_output=True, text=True,
                          timeout=300, env=env)  # fmt: skip


@pytest.fixture
def example(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """The example of docs/strategy.md as a module outside the package, importable here."""
    name = write_example(tmp_path / "plugins")
    monkeypatch.syspath_prepend(str(tmp_path / "plugins"))
    return name


def test_sim_runs_a_strategy_from_outside_the_package(tmp_path: Path, example: str) -> None:
    env = env_with(tmp_path / "plugins")
    flags = ["--agents", "10", "--k", "5", "--arena", "8", "--steps", "200", "--seed", "5"]
    text = zswarm("sim", *flags, "--strategy", example, env=env)
    assert text.returncode == 0, text.stderr
    assert f"strategy                  = {example} (the reference driver" in text.stdout
    done = zswarm("sim", *flags, "--strategy", example, "--json", env=env)
    rec = json.loads(done.stdout)
    ref = reference.run(Params.from_dict(rec["params"]))
    assert rec["engine"] == "reference" and (rec["covered"], rec["engaged"]) == (ref.covered, ref.engaged)
    assert rec["params"]["strategy"] == example
    paper = json.loads(zswarm("sim", *flags, "--json").stdout)
    assert paper["engine"] == "numba"


def test_sim_and_up_refuse_a_strategy_their_agents_cannot_import(tmp_path: Path) -> None:
    write_example(tmp_path / "plugins")  # but not on the path
    for argv in (["sim", "--steps", "10"], ["up", "--agents", "4", "--k", "2", "--dry-run"]):
        done = zswarm(*argv, "--strategy", "my_strategy:Follow")
        assert done.returncode == 2, done.stderr
        assert "no module named 'my_strategy'" in done.stderr and "PYTHONPATH" in done.stderr
        assert "Traceback" not in done.stderr
    up = zswarm("up", "--agents", "4", "--k", "2", "--dry-run", "--strategy", "my_strategy:Follow",
                env=env_with(tmp_path / "plugins"))  # fmt: skip
    assert up.returncode == 0, up.stderr
    assert "strategy my_strategy:Follow: every agent decides with it" in up.stdout
