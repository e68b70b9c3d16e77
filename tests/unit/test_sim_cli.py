"""`zswarm sim` and `zswarm sweep` from the command line, as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest

from zswarm.cli import main
from zswarm.core import NUMERICS_VERSION
from zswarm.params import ParamError, Params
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


def test_sweep_seeds_are_distinct_and_recorded() -> None:
    runs = sweeping.expand(Params(steps=10), [("k", [2, 3]), ("policy", ["evasive", "nonevasive"])], seeds=3)
    seeds = [r.params.seed for r in runs]
    assert len(runs) == 12 and len(set(seeds)) == 12
    again = sweeping.expand(Params(steps=10), [("k", [2, 3]), ("policy", ["evasive", "nonevasive"])], seeds=3)
    assert [r.params.seed for r in again] == seeds  # reproducible from the base seed
    other = sweeping.expand(Params(steps=10, seed=1), [("k", [2, 3])], seeds=1)
    assert not {r.params.seed for r in other} & set(seeds)


def test_grid_axis_syntax_and_errors() -> None:
    assert sweeping.parse_axis("k=2:6:2") == ("k", [2, 4, 6])
    assert sweeping.parse_axis("v-target=0.1,0.2") == ("v_target", [0.1, 0.2])
    assert sweeping.parse_axis("policy=evasive,nonevasive") == ("policy", ["evasive", "nonevasive"])
    for bad in ("k", "nope=1,2", "k=1:x", "seed=1,2"):
        with pytest.raises(Exception, match="grid axis"):
            sweeping.parse_axis(bad)
    with pytest.raises(Exception, match="k=60"):
        sweeping.expand(Params(), [("k", [10, 60])], seeds=1)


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


T = TypeVar("T")
R = TypeVar("R")


class Backwards:
    """An executor whose runs finish in the reverse of their order."""

    def imap_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[R]:
        return iter([fn(item) for item in reversed(items)])

    def describe(self) -> str:
        return "backwards"

    def close(self) -> None:
        pass


def test_a_sweep_returns_its_runs_in_their_order_however_they_finish_or_resume(tmp_path: Path) -> None:
    runs = sweeping.expand(Params(steps=30, n_agents=5, k=2), [("k", [1, 2, 3, 4])], seeds=1)
    want = [r.params.k for r in runs]
    at_once = sweeping.run_sweep(runs, tmp_path / "a.jsonl", progress=False, executor=Backwards())
    assert [r["params"]["k"] for r in at_once] == want
    resumed = tmp_path / "b.jsonl"
    sweeping.run_sweep(runs[2:], resumed, progress=False, executor=Backwards())  # the last two first
    again = sweeping.run_sweep(runs, resumed, progress=False, executor=Backwards())
    assert [r["params"]["k"] for r in again] == want
    timing = {"wall_s", "agent_steps_per_s"}  # the only fields two runs of a seed may differ in
    assert [{f: v for f, v in r.items() if f not in timing} for r in again] == [
        {f: v for f, v in r.items() if f not in timing} for r in at_once
    ]


def test_results_of_other_numerics_are_not_reused(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    runs = sweeping.expand(Params(steps=50, n_agents=5, k=2), [("k", [1, 2])], seeds=1)
    sweeping.run_sweep(runs, out, workers=1, progress=False)
    assert len(sweeping.load_done(out)) == 2
    old = [json.loads(line) for line in out.read_text().splitlines()]
    for rec in old:  # records of numerics version 1, which carry no a_r_rule
        rec["numerics"] = 1
        del rec["params"]["a_r_rule"]
    out.write_text("".join(json.dumps(r) + "\n" for r in old))
    again = sweeping.run_sweep(runs, out, workers=1, progress=False)
    assert NUMERICS_VERSION > 1 and all(r["numerics"] == NUMERICS_VERSION for r in again)
    assert len(out.read_text().splitlines()) == 4


def test_sim_a_r_rule_flag_is_recorded_and_changes_the_run(capsys: pytest.CaptureFixture[str]) -> None:
    got = {}
    for rule in ("spec", "bounded"):
        flags = ["--steps", "3000", "--policy", "nonevasive", "--v-target", "0.15", "--k", "5"]
        assert main(["sim", *flags, "--memory", "0", "--a-r-rule", rule, "--json"]) == 0
        rec = json.loads(capsys.readouterr().out)
        assert rec["params"]["a_r_rule"] == rule
        got[rule] = rec["covered"], rec["engaged"]
    assert got["spec"] != got["bounded"]


def test_derive_seed_lives_in_the_core_and_the_sweep_uses_it() -> None:
    from zswarm.core.seeds import derive_seed

    assert sweeping.derive_seed is derive_seed
    point = {"k": 3, "policy": "evasive"}
    seed = derive_seed(7, point, 2)
    assert 0 <= seed < 2**63 and seed == derive_seed(7, dict(reversed(point.items())), 2)
    assert len({derive_seed(7, point, r) for r in range(100)}) == 100
    run = sweeping.expand(Params(seed=7), [("k", [3])], seeds=1)[0]
    assert run.params.seed == derive_seed(7, {"k": 3}, 0)


def test_a_file_that_is_not_a_results_file_is_refused_and_left_untouched(tmp_path: Path) -> None:
    out = tmp_path / "victim.bin"
    for content in (b"\x00\x01binary with no newline", b"notes\nmore notes, no newline", b"\xff\xfe\n{"):
        out.write_bytes(content)
        with pytest.raises(ParamError, match="zswarm result"):
            sweeping.load_done(out)
        assert out.read_bytes() == content


def test_a_cut_off_last_result_is_dropped_and_the_rest_kept(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    runs = sweeping.expand(Params(steps=50, n_agents=5, k=2), [("k", [1, 2])], seeds=1)
    sweeping.run_sweep(runs, out, workers=1, progress=False)
    whole = out.read_bytes()
    out.write_bytes(whole + b'{"numerics": 2, "par')
    assert len(sweeping.load_done(out)) == 2
    assert out.read_bytes() == whole
