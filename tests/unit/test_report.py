"""`zswarm report` on synthetic monitor logs: the fault measures, exactly."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import pytest

from zswarm.faults import report

WALL0 = 100.0
KILL, NOTICED, REJOIN, END = 60, 62, 110, 200


def wall(t: int) -> float:
    return WALL0 + 0.1 * t


def tick(t: int, alive: int, coverage: list[int], **extra: Any) -> dict[str, Any]:
    return {"t": t, "wall": wall(t), "coverage": coverage, "xi": 0.5, "theta": 0.5, "alive": alive,
            "engaged": 1, "duration_ms": 10.0 + (5.0 if alive < 10 else 0.0), "late": [], "mode": "lockstep",
            **extra}  # fmt: skip


def event(kind: str, t: int | None, w: float, source: str, subject: str, **detail: Any) -> dict[str, Any]:
    return {"event": kind, "t": t, "wall": w, "source": source, "subject": subject, "detail": detail}


def kill_run() -> list[dict[str, Any]]:
    """N = 10, J = 2: agent 3 killed at tick 60, its leave noticed at 62, back at 110;
    both targets covered at every tick but from 60 to 109, when one is."""
    recs: list[dict[str, Any]] = [{"event": "start", "swarm": "s", "params": {}, "time": WALL0}]
    for t in range(END):
        alive = 9 if NOTICED <= t < REJOIN else 10
        recs.append(tick(t, alive, [1, 0] if KILL <= t < REJOIN else [1, 1]))
        if t == KILL - 1:
            recs.append(event("fault_kill", KILL, wall(KILL) - 0.05, "up", "agent/3", signal=9))
        if t == NOTICED:
            recs.append(event("agent_leave", NOTICED, wall(NOTICED), "world", "agent/3"))
        if t == REJOIN:
            recs.append(event("agent_join", REJOIN, wall(REJOIN), "world", "agent/3"))
    recs.append({"event": "end", "ticks": END, "xi": 0.9, "theta": 0.5})
    return recs


def write(run_dir: Path, recs: list[dict[str, Any]]) -> Path:
    run_dir.mkdir(exist_ok=True)
    (run_dir / "monitor.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    return run_dir


def args(run_dir: Path, *more: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    report.configure(parser)
    return parser.parse_args([str(run_dir), *more])


def test_a_kill_is_detected_when_its_leave_is_noticed_and_recovered_when_xi_is_back(tmp_path: Path) -> None:
    run = report.load(write(tmp_path / "run", kill_run()) / "monitor.jsonl")
    (f,) = report.measure(run, window=10, tolerance=0.07)
    assert (f.kind, f.subject, f.tick) == ("fault_kill", "agent/3", KILL)
    assert f.detect_tick == NOTICED and f.detect_ticks == 2 and f.detect_s == pytest.approx(0.25)
    # Alive is back at 110; the window of 10 holds at most one tick of Xi 0.5 from 118 on: 0.95 >= 1 - 0.07
    assert f.recover_tick == 118 and f.recover_ticks == 58 and f.recover_s == pytest.approx(5.85)
    assert f.xi_before == 1.0 and f.xi_during == (50 * 0.5 + 8 * 1.0) / 58 and f.xi_after == 1.0
    wider = report.measure(run, window=10, tolerance=0.12)[0]  # 0.9 is within 0.12 of 1: one tick sooner
    assert wider.recover_tick == 117


def test_the_report_prints_a_table_and_draws_the_timeline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = write(tmp_path / "run", kill_run())
    assert report.run(args(run_dir, "--window", "10", "--tolerance", "0.07")) == 0
    text = capsys.readouterr().out
    assert "200 ticks logged (0..199), ended; 0 missing in 0 gap(s)" in text
    row = next(line for line in text.splitlines() if line.startswith("fault_kill"))
    assert row.split()[:9] == ["fault_kill", "agent/3", "60", "2", "t", "/", "0.25", "s", "58"]
    png = run_dir / "timeline.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_without_matplotlib_the_report_says_so_and_still_measures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib raises ImportError
    run_dir = write(tmp_path / "run", kill_run())
    assert report.run(args(run_dir, "--json", "--window", "10")) == 0
    out = capsys.readouterr()
    assert "matplotlib is not installed" in out.err and not (run_dir / "timeline.png").exists()
    assert json.loads(out.out)["faults"][0]["detect_ticks"] == 2


def test_a_log_with_an_untrusted_tick_and_a_gap_is_reported_as_such(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recs: list[dict[str, Any]] = [{"event": "start", "swarm": "s", "params": {}, "time": WALL0}]
    for t in range(150):
        if 100 <= t < 120:
            continue  # the monitor was down and the world's history no longer held them
        if t == 120:
            recs.append(event("monitor_resume", 100, wall(119), "monitor", "monitor", from_tick=100))
            recs.append(
                event(
                    "gap", 100, wall(120), "monitor", "monitor", **{"from": 100, "to": 119, "filled": False}
                )
            )
        recs.append(tick(t, 10, [1, 1] if t % 2 else [1, 0]))
        if t == 80:
            recs.append(event("untrusted_tick", 80, wall(80), "monitor", "world", reason="replay", tick=12))
    run_dir = write(tmp_path / "run", recs)
    assert report.run(args(run_dir, "--json", "--no-plot", "--window", "4")) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["ticks"] == 130 and (got["first"], got["last"]) == (0, 149) and not got["ended"]
    assert got["gaps"] == [{"from": 100, "to": 119, "filled": False}]
    assert got["untrusted"] == [{"t": 80, "reason": "replay", "tick": 12}] and got["faults"] == []
    assert report.run(args(run_dir, "--no-plot")) == 0
    text = capsys.readouterr().out
    assert "no end record; 20 missing in 1 gap(s); 1 untrusted tick(s) recorded" in text
    # A window over the gap averages the ticks logged only
    series = report.Series(report.load(run_dir / "monitor.jsonl").ticks, window=4)
    assert series.windowed(121) == (0.5 + 1.0) / 2  # ticks 120 and 121 of the window 118..121


def test_a_fault_of_unknown_tick_is_placed_by_its_wall_time_and_bad_run_dirs_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recs = kill_run()
    fault = next(r for r in recs if r.get("event") == "fault_kill")
    fault["t"] = None  # at wall(60) - 0.05: tick 60 is the first logged after it
    run = report.load(write(tmp_path / "run", recs) / "monitor.jsonl")
    assert report.measure(run, window=10, tolerance=0.07)[0].tick == KILL
    assert report.run(args(tmp_path / "none")) == 1
    assert "does not exist" in capsys.readouterr().err
    assert report.run(args(write(tmp_path / "run2", recs[:1]))) == 1
    assert "holds no tick" in capsys.readouterr().err
    assert report.run(args(tmp_path / "run", "--window", "0")) == 2
    for bad in ("nan", "-0.1", "1.5"):
        assert report.run(args(tmp_path / "run", "--tolerance", bad)) == 2
        assert f"--tolerance {float(bad)} is not a fraction of Xi in [0, 1]" in capsys.readouterr().err


# ------------------------------------------------- detection per target kind
def service_run(fault: str, subject: str, stall_s: float, extra: list[tuple[float, dict[str, Any]]],
                late: range = range(0), alive: dict[int, int] | None = None) -> report.Timeline:  # fmt: skip
    """200 ticks 0.1 s apart, the fault at tick 100 (wall 110.0), then no
    tick for `stall_s` seconds; `extra`: event records after a tick (by
    its t as a float: 100.5 is between ticks 100 and 101); ticks in `late`
    have an agent late; `alive`: agents alive at a tick other than 10."""
    recs: list[dict[str, Any]] = [{"event": "start", "swarm": "s", "params": {}, "time": WALL0}]
    recs_after: dict[float, list[dict[str, Any]]] = {}
    for after, rec in extra:
        recs_after.setdefault(after, []).append(rec)
    for t in range(200):
        w = wall(t) + (stall_s if t >= 100 else 0.0)
        recs.append(tick(t, (alive or {}).get(t, 10), [1, 1], wall=w, late=[4] if t in late else []))
        if t == 99:
            recs.append(event(fault, 100, wall(100), "up", subject))
        for after in sorted(a for a in recs_after if t <= a < t + 1):
            recs.extend(recs_after[after])
    return report.load(write_recs(recs))


def write_recs(recs: list[dict[str, Any]]) -> Path:
    import tempfile

    path = Path(tempfile.mkdtemp()) / "monitor.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    return path


def test_a_world_kill_is_detected_at_its_exit_and_recovered_at_the_first_tick_after_its_resume() -> None:
    w = wall(100)
    run = service_run("fault_kill", "world", 2.0, [
        (99.5, event("process_exit", 100, w + 0.1, "up", "world", signal="SIGKILL")),
        (99.5, event("process_restart", 100, w + 0.6, "up", "world", attempt=1)),
        (99.5, event("world_resume", 97, w + 1.9, "world", "world", from_tick=97)),  # its checkpoint's t
    ])  # fmt: skip
    (f,) = report.measure(run, window=10)
    assert (f.detect_tick, f.detect_s) == (100, pytest.approx(0.1))
    # tick 100 arrives at wall(100) + 2.0, after the resume at + 1.9
    assert (f.recover_tick, f.recover_ticks, f.recover_s) == (100, 0, pytest.approx(2.0))
    assert report.target_kind("world") == "world" and report.target_kind("agents") == "agent"


def test_a_world_freeze_is_noticed_by_nobody_and_recovered_after_its_thaw() -> None:
    w = wall(100)
    run = service_run(
        "fault_freeze", "world", 3.0, [(99.5, event("fault_thaw", 100, w + 3.0, "up", "world"))]
    )
    (f,) = report.measure(run, window=10)
    assert f.detect_tick is None and f.detect_s is None
    assert (f.recover_tick, f.recover_s) == (100, pytest.approx(3.0))


def test_a_monitor_kill_is_recovered_at_the_first_live_tick_after_its_resume() -> None:
    w = wall(100)
    recs = [(99.5, event("process_exit", 100, w + 0.05, "up", "monitor", signal="SIGKILL")),
            (99.5, event("monitor_resume", 100, w + 1.0, "monitor", "monitor", from_tick=100))]  # fmt: skip
    run = service_run("fault_kill", "monitor", 0.0, recs)
    for tk in run.ticks:
        if 100 <= tk.t < 120:  # given by the world's history to the restarted monitor
            tk.filled, tk.wall = True, w + 1.1
    (f,) = report.measure(run, window=10)
    assert (f.detect_tick, f.detect_s) == (100, pytest.approx(0.05))
    assert (f.recover_tick, f.recover_ticks) == (120, 20) and f.recover_s == pytest.approx(wall(120) - w)


def test_a_hub_kill_is_detected_by_a_partial_tick_and_recovered_at_a_whole_tick_after_its_restart() -> None:
    # Tick 101 waits 0.5 s for the states the hub no longer sends
    recs = [(101.5, event("partial_tick", 101, wall(101) + 0.5, "world", "agents", missing=1)),
            (101.5, event("process_exit", 102, wall(101) + 0.7, "up", "hub", signal="SIGKILL")),
            (103.5, event("process_restart", 104, wall(103) + 0.55, "up", "hub", attempt=1))]  # fmt: skip
    run = service_run("fault_kill", "hub", 0.5, recs, late=range(101, 107))
    (f,) = report.measure(run, window=10)
    assert (f.detect_tick, f.detect_ticks, f.detect_s) == (101, 1, pytest.approx(0.6))
    assert (f.recover_tick, f.recover_ticks) == (107, 7)  # ticks 104..106 after the restart still late


def test_a_router_kill_is_recovered_once_readmitted_agents_are_all_back() -> None:
    w = wall(100)
    recs = [(99.5, event("process_exit", 100, w + 0.02, "up", "router", signal="SIGKILL")),
            (99.5, event("readmit", 100, w + 1.4, "world", "agents", alive=8))]  # fmt: skip
    run = service_run("fault_kill", "router", 1.5, recs, alive={100: 8, 101: 8, 102: 9})
    (f,) = report.measure(run, window=10)
    # up notices the exit before the world's next tick says fewer are alive
    assert (f.detect_tick, f.detect_s) == (100, pytest.approx(0.02))
    assert (f.recover_tick, f.recover_ticks) == (103, 3) and f.recover_s == pytest.approx(1.5 + 0.3)


def test_an_agent_fault_is_detected_by_its_own_leave_or_a_partial_tick_not_another_agents_leave() -> None:
    recs = [(100.5, event("agent_leave", 100, wall(100) + 0.05, "world", "agent/5")),  # someone else
            (102.5, event("partial_tick", 103, wall(103), "world", "agents", missing=1)),
            (104.5, event("agent_leave", 105, wall(105), "world", "agent/3"))]  # fmt: skip
    run = service_run("fault_freeze", "agent/3", 0.0, recs)
    (f,) = report.measure(run, window=10)
    assert (f.detect_tick, f.detect_ticks) == (103, 3)
    grouped = [(100.5, event("agent_leave", 101, wall(101), "world", "agent/5"))]
    run = service_run("fault_kill", "agents", 0.0, grouped)
    next(ev for ev in run.events if ev.kind == "fault_kill").detail["group"] = "2,5"
    assert report.measure(run, window=10)[0].detect_tick == 101


# ------------------------------------------------- the report at the end of up
def test_up_reports_a_run_with_faults_and_not_one_without_unless_asked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    said: list[str] = []
    faulty = write(tmp_path / "faulty", kill_run())
    report.after_up(faulty, "faults", said.append)
    out = capsys.readouterr().out
    assert said[0].startswith("report (zswarm report") and "fault_kill" in out and "agent/3" in out
    assert (faulty / "timeline.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    clean = write(
        tmp_path / "clean", [r for r in kill_run() if not str(r.get("event", "")).startswith("fault")]
    )
    said.clear()
    report.after_up(clean, "faults", said.append)
    assert said == [] and not (clean / "timeline.png").exists() and capsys.readouterr().out == ""
    report.after_up(clean, "always", said.append)
    assert "no fault in the log" in capsys.readouterr().out and (clean / "timeline.png").exists()
    said.clear()
    report.after_up(faulty, "never", said.append)
    assert said == [] and capsys.readouterr().out == ""


def test_a_report_that_fails_at_the_end_of_up_says_why_and_raises_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    said: list[str] = []
    report.after_up(tmp_path / "nothing", "always", said.append)
    assert len(said) == 1 and said[0].startswith("no report: ReportError") and "does not exist" in said[0]

    def broken(*_: object) -> None:
        raise RuntimeError("the disk is full")

    monkeypatch.setattr(report, "draw", broken)
    said.clear()
    report.after_up(write(tmp_path / "run", kill_run()), "faults", said.append)
    assert said == [
        f"no report: RuntimeError: the disk is full (zswarm report {tmp_path / 'run'} tries again)"
    ]


def test_ups_report_flags() -> None:
    from zswarm.launch import up

    parser = argparse.ArgumentParser()
    up.configure(parser)
    assert parser.parse_args([]).report == "faults"
    assert parser.parse_args(["--report"]).report == "always"
    assert parser.parse_args(["--no-report"]).report == "never"
    with pytest.raises(SystemExit):
        parser.parse_args(["--report", "--no-report"])


def test_the_report_says_from_which_tick_the_run_may_differ_and_why(tmp_path: Path) -> None:
    recs = kill_run()
    why = "down 1.45 s, longer than the 0.40 s the agents wait for states"
    recs.insert(50, event("world_resume", 47, wall(48), "world", "world", from_tick=47, exact=False,
                          may_differ_from=47, why=why))  # fmt: skip
    recs.insert(20, event("world_resume", 18, wall(19), "world", "world", from_tick=18, exact=True))
    readmit_why = "agent(s) 3 did not come back within 5 s of the router: tick 60 goes on without them"
    recs.insert(70, event("readmit", 60, wall(61), "world", "agents", alive=4, exact=False,
                          may_differ_from=60, why=readmit_why))  # fmt: skip
    recs.insert(21, event("readmit", 19, wall(20), "world", "agents", alive=5, exact=True))
    result, text = report.build(write(tmp_path / "run", recs), window=10, tolerance=0.1, figure=None)
    assert result["may_differ"] == [
        {"from": 47, "why": why, "kind": "world_resume", "source": "world"},
        {"from": 60, "why": readmit_why, "kind": "readmit", "source": "world"},
    ]
    assert f"world_resume (world): the run may differ from the simulator from tick 47: {why}" in text
    assert f"readmit (world): the run may differ from the simulator from tick 60: {readmit_why}" in text
    assert text.count("may differ") == 2, "an exact resume or readmit says nothing"


# ------------------------------------------------- each fault its own events
def timeline(
    events: list[tuple[float, dict[str, Any]]], alive: dict[int, int] | None = None
) -> report.Timeline:
    """300 ticks 0.1 s apart, 10 agents alive (but `alive`), with event
    records after a tick (by its t as a float, as in `service_run`)."""
    recs: list[dict[str, Any]] = [{"event": "start", "swarm": "s", "params": {}, "time": WALL0}]
    for t in range(300):
        recs.append(tick(t, (alive or {}).get(t, 10), [1, 1]))
        recs.extend(rec for after, rec in events if t <= after < t + 1)
    return report.load(write_recs(recs))


def test_a_restart_logged_after_its_exit_and_start_takes_them_as_its_own() -> None:
    # up restarts the world, then logs the fault: exit and restart come first in the log.
    w = wall(100)
    run = timeline([
        (100.1, event("process_exit", 100, w + 0.02, "up", "world", code=0, held=True)),
        (100.2, event("process_restart", 100, w + 0.6, "up", "world", attempt=1, by="fault[0]")),
        (100.3, event("fault_restart", 100, w + 0.61, "up", "world", origin="fault[0]")),
        (100.4, event("world_resume", 99, w + 1.5, "world", "world", from_tick=99)),
        (250.5, event("process_exit", 250, wall(250), "up", "world", signal="SIGKILL")),  # unrelated, later
    ])  # fmt: skip
    (f,) = report.measure(run, window=10)
    assert not f.missed and f.tick == 100
    assert (f.detect_tick, f.detect_ticks, f.detect_s) == (100, 0, 0.0), "its own exit, not the later one"
    # recovered at the first tick received from its resume on (wall(115) = w + 1.5), timed from its exit
    assert f.recover_tick == 115 and f.recover_s == pytest.approx(1.5 - 0.02)


def test_an_agents_restart_is_detected_by_its_own_leave_logged_before_the_fault() -> None:
    w = wall(100)
    run = timeline([
        (100.1, event("process_exit", 100, w + 0.02, "up", "agent/3", code=0, held=True)),
        (100.2, event("agent_leave", 101, w + 0.03, "world", "agent/3")),
        (100.3, event("process_restart", 101, w + 0.6, "up", "agent/3", attempt=1, by="live")),
        (100.4, event("fault_restart", 101, w + 0.61, "up", "agent/3", origin="live")),
        (200.5, event("fault_kill", 200, wall(200), "up", "agent/3", origin="live")),
        (200.6, event("agent_leave", 201, wall(201), "world", "agent/3")),  # the later kill's
    ], alive={t: 9 for t in [*range(101, 108), *range(201, 300)]})  # fmt: skip
    restart, kill = report.measure(run, window=10)
    assert (restart.detect_tick, restart.detect_s) == (101, pytest.approx(0.01)), restart
    assert restart.recover_tick is not None and restart.recover_tick < 200
    assert kill.detect_tick == 201


def test_a_missed_fault_has_no_detection_and_a_later_fault_on_it_keeps_its_own() -> None:
    run = timeline([
        (99.5, event("fault_kill", 100, wall(100), "up", "agent/3", origin="fault[0]", missed="agent/3")),
        (149.5, event("fault_freeze", 150, wall(150), "up", "agent/3", origin="fault[1]", duration_s=3.0)),
        (160.5, event("agent_leave", 161, wall(161), "world", "agent/3")),
    ], alive={t: 9 for t in range(161, 200)})  # fmt: skip
    kill, freeze = report.measure(run, window=10)
    assert kill.missed and kill.detect_tick is None and kill.recover_tick is None
    assert freeze.detect_tick == 161 and not freeze.missed
    assert "missed" in report.table([kill, freeze]).splitlines()[1]


def test_a_fault_is_not_detected_by_what_the_next_fault_on_the_same_agent_causes() -> None:
    run = timeline([
        (99.5, event("fault_freeze", 100, wall(100), "up", "agent/3", origin="fault[0]", duration_s=0.5)),
        (104.5, event("fault_thaw", 105, wall(105), "up", "agent/3", origin="fault[0]")),
        (149.5, event("fault_kill", 150, wall(150), "up", "agent/3", origin="fault[1]")),
        (150.5, event("agent_leave", 151, wall(151), "world", "agent/3")),
    ], alive={t: 9 for t in range(151, 300)})  # fmt: skip
    freeze, kill = report.measure(run, window=10)
    assert freeze.detect_tick is None, "the freeze ended before its lease: nobody noticed it"
    assert kill.detect_tick == 151


def test_a_frozen_hub_is_detected_when_the_monitor_sees_its_token_go() -> None:
    w = wall(100)
    run = timeline([
        (99.5, event("fault_freeze", 100, w, "up", "hub", origin="fault[0]", duration_s=3.0)),
        (109.5, event("service_leave", 110, w + 1.0, "monitor", "hub")),
        (129.5, event("fault_thaw", 130, w + 3.0, "up", "hub", origin="fault[0]")),
        (130.5, event("service_join", 131, w + 3.1, "monitor", "hub", down_s=2.1)),
    ])  # fmt: skip
    (f,) = report.measure(run, window=10)
    assert (f.detect_tick, f.detect_s) == (110, pytest.approx(1.0))
    assert f.recover_tick == 130  # the first tick from the thaw with no agent late
