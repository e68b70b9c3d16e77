"""`zswarm resilience` on a tiny grid: the conditions' plans, resuming, the
table and plots, and the runtime points equal to the simulator."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import pytest

from zswarm.params import ParamError, Params
from zswarm.repro import resilience
from zswarm.sim.executors import LocalPool


@pytest.fixture(autouse=True)
def no_git(monkeypatch: pytest.MonkeyPatch) -> None:
    """The commit the table names, without starting git (a unit test starts no process)."""
    monkeypatch.setattr(resilience, "code_state", lambda: ("git 0000000", False))


def args_for(tmp: Path, *extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    resilience.configure(parser)
    tiny = ["--agents", "12", "--k", "4", "--arena", "8", "--steps", "400", "--seeds", "3", "--workers", "1"]
    return parser.parse_args(
        [*tiny, "--fractions", "0,0.5", "--rates", "0,20", "--quiet", "--out", str(tmp), *extra]
    )


def test_conditions_become_the_outages_they_say() -> None:
    p = Params(n_agents=10, k=4, steps=1000, seed=3)
    lost = resilience.Condition("lost", 0.3, 100, 50).members(p).outages
    assert len(lost) == 3 and all(s == 100 and e is None for _, s, e in lost)
    back = resilience.Condition("returned", 0.3, 100, 50).members(p).outages
    assert [i for i, *_ in back] == [i for i, *_ in lost] and all(e == 150 for *_, e in back)
    assert resilience.Condition("lost", 0.0, 100, 50).members(p).outages == ()
    chaos = resilience.Condition("chaos", 20.0, 100, 50).members(p).outages
    assert 5 <= len(chaos) <= 30 and all(s >= 100 and e is not None and e - s == 50 for _, s, e in chaos)


def test_the_experiment_writes_its_table_and_plots_and_resumes(tmp_path: Path) -> None:
    args = args_for(tmp_path, "--runtime-seeds", "1", "--runtime-agents", "8", "--runtime-steps", "200")
    assert resilience.run(args) == 0  # 0: every runtime point equals the simulator
    runs = [json.loads(line) for line in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert len(runs) == (1 + 1 + 1 + 1) * 3  # the fault-free point runs once for the three curves
    by = {(r["curve"], r["x"], r["replicate"]): r for r in runs}
    assert all(by[("lost", 0.5, rep)]["faults"]["outages"] for rep in range(3))
    points = {(p["curve"], p["x"]): p for p in json.loads((tmp_path / "points.json").read_text())}
    assert set(points) == {(c, x) for c in ("lost", "returned") for x in (0.0, 0.5)} | {
        ("chaos", 0.0),
        ("chaos", 20.0),
    }
    assert points[("lost", 0.5)]["n"] == 3 and points[("lost", 0.0)]["n"] == 3
    assert points[("lost", 0.0)]["xi"] == points[("chaos", 0.0)]["xi"], "no faults: the same runs"
    mean = sum(by[("lost", 0.5, r)]["theta"] for r in range(3)) / 3
    assert points[("lost", 0.5)]["theta"] == pytest.approx(mean)
    table = (tmp_path / "table.md").read_text()
    assert "| 0.5 | 3 |" in table and "killed at once, never back" in table
    assert "Code: git 0000000." in table, "the table names the code it came from"
    assert table.count("yes, bit for bit") == 3 and "NO" not in table.split("## The runtime")[1]
    for name in ("fraction.png", "chaos.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Started again: nothing to run, the same results.
    before = (tmp_path / "runs.jsonl").read_text()
    done = resilience.run_all(resilience.jobs(Params(n_agents=12, k=4, arena=8.0, steps=400), [], 3),
                              tmp_path / "runs.jsonl", LocalPool(1), progress=False)  # fmt: skip
    assert done == []
    assert resilience.run(args_for(tmp_path, "--runtime-seeds", "0")) == 0
    assert (tmp_path / "runs.jsonl").read_text() == before


def test_bad_lists_are_refused() -> None:
    with pytest.raises(ParamError, match="--fractions='0,2'"):
        resilience.run(args_for(Path("/nonexistent"), "--fractions", "0,2"))


# ------------------------------------------------- real-process points
def test_a_conditions_plan_file_reads_back_as_its_plan(tmp_path: Path) -> None:
    from zswarm.faults import plan as plans
    from zswarm.repro.resilience_processes import toml_of

    for c in (resilience.Condition(curve, x, 40, 25) for curve, x in (("lost", 0.4), ("returned", 0.3),
                                                                     ("chaos", 5.0))):  # fmt: skip
        path = tmp_path / f"{c.curve}.toml"
        path.write_text(toml_of(c.plan_data(9)))
        assert plans.load(path).entries == c.plan(9).entries and plans.load(path).chaos == c.plan(9).chaos


def test_a_monitor_log_gives_a_points_sums_and_when_the_kill_landed(tmp_path: Path) -> None:
    from zswarm.repro.resilience_processes import read_log

    p = Params(n_agents=5, k=2, n_targets=2, steps=4)
    recs = [{"event": "start", "swarm": "s", "params": {}, "time": 1.0}]
    for t, alive in enumerate((5, 5, 3, 3)):
        recs.append(
            {
                "t": t,
                "wall": 1.0 + t,
                "coverage": [1, 0],
                "xi": 0.5,
                "theta": 0.1,
                "alive": alive,
                "engaged": 1,
                "duration_ms": 1.0,
                "late": [2] if t == 1 else [],
                "mode": "lockstep",
            }
        )
        if t == 0:
            recs.append({"event": "fault_kill", "t": 1, "wall": 1.5, "source": "up", "subject": "agents",
                         "detail": {"group": "1,3"}})  # fmt: skip
        if t == 1:
            recs.append({"event": "hold_timeout", "t": 2, "wall": 2.5, "source": "world", "subject": "agents",
                         "detail": {"leaving": "3", "coming": ""}})  # fmt: skip
    recs.append({"event": "end", "ticks": 4, "xi": 3 / 8, "theta": 7 / 20, "late_ticks": 1, "logged": 4,
                 "missing": 0})  # fmt: skip
    log = tmp_path / "monitor.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in recs))
    got = read_log(log, p)
    assert (got["covered"], got["engaged"], got["xi"], got["theta"]) == (3, 7, 3 / 8, 7 / 20)
    assert (got["applied_at"], got["fewer_at"], got["alive_end"], got["late_ticks"]) == (1, 2, 3, 1)
    assert got["reasons"] == [
        "1 late tick(s), the first 1 (closed without 1 agent(s)' command)",
        "hold_timeout at tick 2: agent(s) 3 to leave still awaited",
    ]
    log.write_text("".join(json.dumps(r) + "\n" for r in recs[:-1]))
    with pytest.raises(ValueError, match="no end record"):
        read_log(log, p)


def test_the_real_process_rows_verdict_table_and_plot(tmp_path: Path) -> None:
    """The verdict (equal sums and a clean log), the table format and the
    agreement arithmetic, with the `zswarm up` runs replaced by a stub (the
    integration test runs real processes)."""
    from zswarm.repro import resilience_processes as procs
    small = Params(n_agents=5, k=2, n_targets=2, steps=100, arena=8.0, seed=4)
    sums = {}  # the stub simulator: sums from the seed, so that the spread is known

    def sim(p: Params, members: object) -> tuple[int, int]:
        r = [procs.point_seed(small.seed, i) for i in range(4)].index(p.seed)
        sums[p.seed] = (20 + 10 * r, 100 + 20 * r)
        return sums[p.seed]

    plans: list[str | None] = []

    def up(p: Params, plan: str | None, run_dir: Path, pace: float, deadline: float) -> dict[str, Any]:
        plans.append(plan)
        covered, engaged = sums[p.seed]
        off = 0 if plan is None else 200  # the faulty runs way off the simulator's spread
        late = p.seed == procs.point_seed(small.seed, 1) and plan is None
        return {
            "covered": covered + off,
            "engaged": engaged,
            "xi": (covered + off) / 200,
            "theta": engaged / 500,
            "applied_at": None if plan is None else 21,
            "fewer_at": None if plan is None else 22,
            "alive_end": 5,
            "missing": 0,
            "late_ticks": 1 if late else 0,
            "reasons": ["1 late tick(s), the first 7"] if late else [],
        }

    conds = [resilience.Condition("lost", x, 20, 20) for x in (0.0, 0.4)]
    rows, agreement = procs.process_points(small, conds, 2, 4, tmp_path, up=up, sim=sim)
    assert plans[:2] == [None, None] and plans[2] is not None and "fraction:0.4" in plans[2]
    # a late tick makes a run another than the simulator's even when its sums happen to be equal
    assert [(r["x"], r["equal"]) for r in rows] == [(0.0, True), (0.0, False), (0.4, False), (0.4, False)]
    assert rows[1]["why"] == "1 late tick(s), the first 7"
    assert rows[2]["why"] == "covered, engaged 220, 100; the simulator's 20, 100"
    clean, faulty = agreement
    # the simulator's Xi over 4 seeds: 0.1, 0.15, 0.2, 0.25: mean 0.175, sd 0.0645
    assert clean["xi_sim"] == pytest.approx(0.175) and clean["xi_sd"] == pytest.approx(0.06455, abs=1e-5)
    assert (clean["runs"], clean["sim_runs"], clean["within"]) == (2, 4, True)
    assert faulty["xi_processes"] == pytest.approx((1.1 + 1.15) / 2) and faulty["within"] is False
    lines = procs.table_lines(rows, agreement)
    text = "\n".join(lines)
    assert "| 0.4 | 5, L = 8 | 100 | " in text and "| 20, 21, 22 | 0 |" in text
    assert text.count("| yes, bit for bit |") == 1 and "| NO: 1 late tick(s), the first 7 |" in text
    assert lines[-2].endswith("| NO |") and lines[-3].endswith("| yes |")
    memory = [
        {
            "curve": "lost",
            "x": 0.4,
            "xi_runtime": 0.2,
            "theta_runtime": 0.3,
            "n": 5,
            "arena": 8.0,
            "steps": 100,
        },
        {"curve": "chaos", "x": 50.0, "xi_runtime": 0.1, "theta_runtime": 0.1},
    ]
    png = procs.plot(tmp_path / "runtime.png", rows, agreement, memory)
    assert png is not None and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert procs.plot(tmp_path / "none.png", [], [], memory[1:]) is None


def test_the_runtime_flag_and_bad_process_fractions() -> None:
    parser = argparse.ArgumentParser()
    resilience.configure(parser)
    assert parser.parse_args([]).runtime == "memory"
    assert parser.parse_args(["--runtime", "both"]).runtime == "both"
    with pytest.raises(ParamError, match=r"--process-fractions='0\.5,3'"):
        resilience.run(args_for(Path("/nonexistent"), "--process-fractions", "0.5,3"))


def test_a_real_process_point_not_equal_fails_the_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from zswarm.repro import resilience_processes as procs
    row = {"curve": "lost", "x": 0.4, "n": 8, "arena": 8.0, "steps": 200, "seed": 1, "kill_at": 40,
           "applied_at": 39, "fewer_at": 40, "alive_end": 5, "missing": 0, "late_ticks": 0,
           "xi_processes": 0.1, "xi_sim": 0.1, "theta_processes": 0.2, "theta_sim": 0.2, "equal": False,
           "why": "hold_timeout at tick 40: agent(s) 2 to leave still awaited"}  # fmt: skip
    agreement = {"curve": "lost", "x": 0.4, "runs": 1, "sim_runs": 3, "xi_processes": 0.1,
                 "xi_sim": 0.1, "xi_sd": 0.0, "theta_processes": 0.2, "theta_sim": 0.2, "theta_sd": 0.0,
                 "within": True}  # fmt: skip
    monkeypatch.setattr(procs, "process_points", lambda *a, **k: ([row], [agreement]))
    args = args_for(tmp_path, "--fractions", "0", "--rates", "0", "--runtime", "processes",
                    "--runtime-seeds", "1")  # fmt: skip
    assert resilience.run(args) == 1
    assert "is not the simulator's: hold_timeout at tick 40" in capsys.readouterr().err
    table = (tmp_path / "table.md").read_text()
    assert "| NO: hold_timeout at tick 40: agent(s) 2 to leave still awaited |" in table
