"""The fault injector against fake processes: when faults fire, what each does, their undoing."""

from __future__ import annotations

import signal

import pytest

from zswarm.faults import plan
from zswarm.launch import inject as apply
from zswarm.launch.inject import FaultError, Injector, live_fault


class FakeProcs:
    def __init__(self, n: int) -> None:
        self.names = {f"agent{i}" for i in range(n)} | {"world", "monitor", "hub", "router"}
        self.down: set[str] = set()
        self.held: set[str] = set()
        self.log: list[tuple[str, str, object]] = []

    def has(self, name: str) -> bool:
        return name in self.names

    def running(self, name: str) -> bool:
        return name not in self.down

    def signal(self, name: str, sig: int) -> bool:
        if name in self.down:
            return False
        self.log.append(("signal", name, signal.Signals(sig).name))
        if sig in (signal.SIGKILL, signal.SIGTERM):
            self.down.add(name)
        return True

    def hold(self, name: str) -> None:
        self.held.add(name)

    def start_again(self, name: str, reason: str) -> None:
        self.down.discard(name)
        self.log.append(("start", name, reason))

    def restart(self, name: str, reason: str) -> None:
        self.log.append(("restart", name, reason))

    def alive_agents(self) -> list[int]:
        return sorted(int(n[5:]) for n in self.names if n.startswith("agent") and n not in self.down)


def make(entries: list[dict[str, object]], chaos: dict[str, object] | None = None, n: int = 6):  # type: ignore[no-untyped-def]
    data: dict[str, object] = {"seed": 5, "fault": entries}
    if chaos:
        data["chaos"] = chaos
    events: list[tuple[str, str, dict[str, object]]] = []
    procs = FakeProcs(n)
    inj = Injector(procs, lambda k, s, d: events.append((k, s, d)), n, plan.from_dict(data))
    return inj, procs, events


def test_faults_fire_at_their_tick_or_time_and_are_undone() -> None:
    inj, procs, events = make([
        {"at_tick": 10, "action": "kill", "target": "agents:1", "restart_after_s": 2.0},
        {"at_s": 1.0, "action": "freeze", "target": "agents:2", "duration_s": 0.5},
        {"at_tick": 12, "action": "stop", "target": "agents:3"},
        {"at_tick": 12, "action": "restart", "target": "world"},
    ])  # fmt: skip
    inj.step(100.0, -1, None)
    assert events == []
    inj.step(100.1, 10, 100.0)
    assert procs.log == [("signal", "agent1", "SIGKILL")] and "agent1" in procs.held
    inj.step(101.0, 12, 100.0)  # 1 s after the first tick: the freeze, the stop and the restart
    assert ("signal", "agent2", "SIGSTOP") in procs.log and ("signal", "agent3", "SIGTERM") in procs.log
    assert ("restart", "world", "fault[4]") in procs.log
    inj.step(101.6, 13, 100.0)
    assert procs.log[-1] == ("signal", "agent2", "SIGCONT")
    inj.step(102.2, 14, 100.0)
    assert procs.log[-1] == ("start", "agent1", "fault[1]")
    kinds = [(k, s) for k, s, _ in events]
    assert kinds == [
        ("fault_kill", "agent/1"), ("fault_freeze", "agent/2"), ("fault_stop", "agent/3"),
        ("fault_restart", "world"), ("fault_thaw", "agent/2"),
    ]  # fmt: skip
    assert events[0][2] == {"origin": "fault[1]", "at_tick": 10, "restart_after_s": 2.0}
    assert not inj.pending


def test_a_fraction_is_drawn_from_the_agents_alive_when_it_fires() -> None:
    inj, _procs, events = make([
        {"at_tick": 1, "action": "kill", "target": "agents:0,1,2"},
        {"at_tick": 2, "action": "kill", "target": "fraction:0.5"},
    ])  # fmt: skip
    inj.step(0.0, 1, 0.0)
    inj.step(0.1, 2, 0.0)
    group = str(events[1][2]["group"]).split(",")
    assert len(group) == 2 and not {"0", "1", "2"} & set(group)


def test_chaos_fires_its_stream_in_order() -> None:
    inj, _procs, events = make([], chaos={"rate_per_min": 120, "actions": ["freeze"], "duration_s": 0.1})
    expected = plan.from_dict(
        {"seed": 5, "chaos": {"rate_per_min": 120, "actions": ["freeze"], "duration_s": 0.1}}
    ).chaos_faults(6, until_s=30)
    for k in range(300):
        inj.step(k * 0.1, k, 0.0)
    fired = [d["origin"] for kind, _, d in events if kind == "fault_freeze"]
    assert fired == [f.origin for f in expected] and len(fired) > 20


def test_a_fault_this_run_cannot_apply_is_refused_or_logged() -> None:
    inj, procs, events = make([{"at_tick": 1, "action": "partition", "target": "agents:1"}])
    inj.step(0.0, 1, 0.0)
    assert events[0][0] == "fault_failed" and "no network namespace" in str(events[0][2]["error"])
    with pytest.raises(FaultError, match="no network namespace"):
        inj.apply(live_fault({"action": "delay", "target": "agent/2", "ms": 5}, 6, [0, 1], 5), 0.0)
    procs.names.discard("hub")
    with pytest.raises(FaultError, match="no hub"):
        inj.apply(live_fault({"action": "kill", "target": "hub"}, 6, [0, 1], 5), 0.0)
    with pytest.raises(FaultError, match="field ms"):
        live_fault({"action": "delay", "target": "agent/2"}, 6, [], 5)
    with pytest.raises(FaultError, match="agent 9 does not exist"):
        live_fault({"action": "kill", "target": "agent/9"}, 6, [], 5)
    f = live_fault({"action": "freeze", "target": "agent/2", "duration_s": 3}, 6, [], 5)
    assert f.subjects == ("agent/2",) and f.duration_s == 3.0 and f.origin == "live" and f.at_s is None


def test_between_ticks_the_plans_faults_fire_once_the_tick_before_has_closed() -> None:
    from zswarm.params import Params

    data = {"seed": 5, "fault": [
        {"at_tick": 40, "action": "kill", "target": "agents:2,3", "restart_after_s": 1.0},
        {"at_s": 3.0, "action": "kill", "target": "fraction:0.25"},
    ]}  # fmt: skip
    fault_plan = plan.from_dict(data)
    params = Params(n_agents=8, k=3, steps=150)
    found, why_not = apply.between_ticks(fault_plan, params, pace=20.0)
    assert found is not None and why_not == ""
    assert found.outages == plan.agent_outages(fault_plan, 8, 0.05, ticks=150), "the simulator's membership"
    assert [x.at for x in found.faults] == [40, 60]  # 3 s at 20 ticks a second
    assert found.faults[0].back == 60, "restart_after_s = 1 s is 20 ticks of the plan"
    drawn = found.faults[1].fault.agent_ids()
    assert len(drawn) == 2 and (2, 40, 60) in found.outages and (3, 40, 60) in found.outages
    assert found.holds == [] and found.membership()["outages"] == [list(o) for o in found.outages]
    events: list[tuple[str, str, dict[str, object]]] = []
    procs = FakeProcs(8)
    inj = Injector(procs, lambda k, s, d: events.append((k, s, d)), 8, fault_plan, by_tick=found.faults)
    inj.step(0.0, 38, 0.0)
    assert events == []
    inj.step(0.1, 39, 0.0)  # tick 39 closed: the world holds tick 40 for these
    assert procs.log == [("signal", "agent2", "SIGKILL"), ("signal", "agent3", "SIGKILL")]
    inj.step(100.0, 58, 0.0)  # the restart counts ticks of the plan, whatever the wall clock says
    assert [k for k, _, _ in events] == ["fault_kill"] and len(procs.log) == 2
    inj.step(100.1, 59, 0.0)  # tick 59 closed: back for tick 60, before tick 60's own fault
    assert procs.log[2:4] == [("start", "agent2", "fault[1]"), ("start", "agent3", "fault[1]")]
    assert events[-1][2]["group"] == ",".join(map(str, drawn)) and not inj.by_tick
    without_pace, why_not = apply.between_ticks(fault_plan, params, pace=None)
    assert without_pace is None and "[[fault]] number 1, field restart_after_s" in why_not
    assert apply.between_ticks(plan.FaultPlan(), params, None) == (None, "")


def test_between_ticks_overlapping_faults_on_an_agent_mean_what_they_mean_in_the_simulator() -> None:
    """A freeze of 100 ticks, then a kill and a freeze of the frozen agent:
    both missed (the simulator has it out), and the thaw comes at tick 107
    however long the world held any tick."""
    from zswarm.params import Params

    data = {"seed": 1, "fault": [
        {"at_tick": 7, "action": "freeze", "target": "agents:1", "duration_s": 5.0},
        {"at_tick": 60, "action": "kill", "target": "agents:1,2"},
        {"at_tick": 80, "action": "freeze", "target": "agents:1", "duration_s": 1.0},
    ]}  # fmt: skip
    fault_plan = plan.from_dict(data)
    found, _ = apply.between_ticks(fault_plan, Params(n_agents=4, k=2, steps=200), pace=20.0)
    assert found is not None
    assert found.outages == [(1, 7, 107), (2, 60, None)]
    assert [(x.at, x.missed, x.back) for x in found.faults] == [
        (7, (), 107), (60, ("agent/1",), None), (80, ("agent/1",), 100),
    ]  # fmt: skip
    events: list[tuple[str, str, dict[str, object]]] = []
    procs = FakeProcs(4)
    inj = Injector(procs, lambda k, s, d: events.append((k, s, d)), 4, fault_plan, by_tick=found.faults)
    for t in range(6, 110):
        inj.step(1000.0 + t, t, 0.0)  # wall-clock seconds mean nothing here
    assert procs.log == [
        ("signal", "agent1", "SIGSTOP"), ("signal", "agent2", "SIGKILL"), ("signal", "agent1", "SIGCONT"),
    ]  # fmt: skip
    kinds = [(k, s, d.get("missed")) for k, s, d in events]
    assert kinds == [
        ("fault_freeze", "agent/1", None), ("fault_kill", "agents", "agent/1"),
        ("fault_freeze", "agent/1", "agent/1"), ("fault_thaw", "agent/1", None),
    ]  # fmt: skip


def test_between_ticks_faults_on_services_are_held_for_and_the_worlds_own_fires_last() -> None:
    from zswarm.params import Params

    data = {"seed": 1, "fault": [
        {"at_tick": 30, "action": "kill", "target": "world", "restart_after_s": 0.5},
        {"at_tick": 30, "action": "freeze", "target": "hub", "duration_s": 1.0},
        {"at_tick": 50, "action": "restart", "target": "router"},
    ]}  # fmt: skip
    fault_plan = plan.from_dict(data)
    found, _ = apply.between_ticks(fault_plan, Params(n_agents=4, k=2, steps=200), pace=20.0)
    assert found is not None and found.outages == []
    assert found.holds == [(30, "fault[1]", "world"), (30, "fault[2]", "hub"), (50, "fault[3]", "router")]
    assert [(x.fault.origin, x.back) for x in found.faults] == [
        ("fault[1]", None), ("fault[2]", 50), ("fault[3]", None),
    ]  # the world's and the router's durations stay in seconds  # fmt: skip
    events: list[tuple[str, str, dict[str, object]]] = []
    procs = FakeProcs(4)
    inj = Injector(procs, lambda k, s, d: events.append((k, s, d)), 4, fault_plan, by_tick=found.faults)
    inj.step(0.0, 29, 0.0)
    assert procs.log == [("signal", "hub", "SIGSTOP"), ("signal", "world", "SIGKILL")], "the world's last"
    inj.step(0.6, 29, 0.0)
    assert procs.log[-1] == ("start", "world", "fault[1]")
    inj.step(0.7, 49, 0.0)  # the hub thaws before tick 50, then the router's restart
    assert procs.log[-2:] == [("signal", "hub", "SIGCONT"), ("restart", "router", "fault[3]")]
    assert all("origin" in d for k, _, d in events if k.startswith("fault_"))


def test_a_planned_fault_that_fails_names_its_origin() -> None:
    inj, _procs, events = make([{"at_tick": 1, "action": "partition", "target": "agents:1"}])
    inj.step(0.0, 1, 0.0)
    assert events[0][0] == "fault_failed" and events[0][2]["origin"] == "fault[1]"


def test_between_ticks_a_fault_undone_after_the_runs_end_is_undone_at_its_end() -> None:
    from zswarm.params import Params

    data = {"fault": [{"at_tick": 100, "action": "freeze", "target": "monitor", "duration_s": 10.0}]}
    found, _ = apply.between_ticks(plan.from_dict(data), Params(n_agents=4, k=2, steps=150), pace=20.0)
    assert found is not None and [x.back for x in found.faults] == [150]
    procs = FakeProcs(4)
    inj = Injector(procs, lambda k, s, d: None, 4, plan.from_dict(data), by_tick=found.faults)
    inj.step(0.0, 99, 0.0)
    inj.step(1.0, 149, 0.0)  # the final tick closed
    assert procs.log == [("signal", "monitor", "SIGSTOP"), ("signal", "monitor", "SIGCONT")]


def test_a_stopped_process_still_ending_when_due_again_starts_once_it_has_ended() -> None:
    # A stop's SIGTERM may take seconds to end a process (its session's close
    # while the router is frozen): the restart waits for the end, and the
    # process counts as restarting meanwhile (up does not take it for lost).
    inj, procs, _ = make([{"at_s": 1.0, "action": "stop", "target": "world", "restart_after_s": 0.5}])
    ending = {"world"}
    procs.running = lambda name: name in ending or name not in procs.down  # type: ignore[method-assign]
    inj.step(100.0, 0, 100.0)
    inj.step(101.0, 50, 100.0)
    assert ("signal", "world", "SIGTERM") in procs.log and "world" in inj.restarting
    inj.step(101.6, 50, 100.0)
    inj.step(103.0, 50, 100.0)
    assert ("start", "world", "fault[1]") not in procs.log and "world" in inj.restarting
    ending.clear()  # it has ended
    inj.step(103.1, 50, 100.0)
    assert procs.log[-1] == ("start", "world", "fault[1]") and "world" not in inj.restarting
