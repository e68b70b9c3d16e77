"""The monitor's logic with a fake clock: which Ticks it trusts, how it fills
a gap from the world's tick history, the Events it logs, and a resume."""

from __future__ import annotations

import json
import math
import threading
from dataclasses import replace
from typing import Any

from zswarm import testing, wire
from zswarm.net.monitor_logic import (
    HISTORY,
    HISTORY_ATTEMPTS,
    HISTORY_RETRY,
    HISTORY_TIMEOUT,
    MAX_PENDING,
    RECORD,
    UNTRUSTED_BURST,
    MonitorLogic,
    Resume,
    Sums,
    read_resume,
)
from zswarm.net.monitor_node import wire_monitor
from zswarm.net.transport import Out
from zswarm.params import Params
from zswarm.testing import MemoryBus

P = Params(n_agents=2, k=1, arena=8.0, n_targets=2, steps=10)
KEYS = wire.Keys("s")
WALL0 = 1000.0  # the wall time at start(); the fake clock starts at 0


def run_ticks(n: int = P.steps) -> list[wire.Tick]:
    """A world's honest ticks 0..n-1: running sums that add up."""
    out, cs, es = [], 0, 0
    for t in range(n):
        covered = (t % 2 == 0, t % 3 == 0)
        s = (t % 4 == 0, True)
        cs, es = cs + sum(covered), es + sum(s)
        tick = testing.tick(t, ids=(0, 1), x=(1.0, 1.0, 2.0, 2.0), s=s, y=(3.0, 3.0, 4.0, 4.0),
                            covered=covered, engaged=sum(s), covered_sum=cs, engaged_sum=es, steps=t + 1,
                            late=(), duration=0.01, lockstep=True, final=t == P.steps - 1,
                            dropped={})  # fmt: skip
        out.append(tick)
    return out


TICKS = run_ticks()


def monitor(**kw: Any) -> MonitorLogic:
    m = MonitorLogic(P, KEYS, 0.0, **kw)
    m.start("s", WALL0)
    return m


def records(out: list[Out]) -> list[dict[str, Any]]:
    return [msg.fields for key, msg in out if key == RECORD]  # type: ignore[attr-defined]


def logged(out: list[Out]) -> list[int]:
    """The ticks logged by these outputs."""
    return [r["t"] for r in records(out) if "event" not in r]


def events(out: list[Out], kind: str | None = None) -> list[dict[str, Any]]:
    return [r for r in records(out) if "event" in r and (kind is None or r["event"] == kind)]


def feed(m: MonitorLogic, ticks: list[wire.Tick], now: float = 1.0) -> list[Out]:
    out: list[Out] = []
    for tk in ticks:
        out += m.on_tick(KEYS.tick, tk.encode(), now)
    return out


def history(first: int, last: int, ticks: list[wire.Tick]) -> bytes:
    return wire.History(first, last, tuple(tk.encode() for tk in ticks)).encode()


def questions(out: list[Out]) -> list[wire.HistoryQuery]:
    return [msg for key, msg in out if key == HISTORY]  # type: ignore[misc]


def test_an_honest_run_is_logged_tick_by_tick_with_the_receipt_time_then_ends() -> None:
    m = monitor()
    out = feed(m, TICKS[:9], now=2.5)
    assert logged(out) == list(range(9)) and records(out)[0]["wall"] == WALL0 + 2.5
    out = feed(m, TICKS[9:], now=3.0)
    end = events(out, "end")[0]
    assert logged(out) == [9] and m.done
    assert end["ticks"] == 10 and end["logged"] == 10 and end["gaps"] == [] and end["missing"] == 0
    assert end["xi"] == TICKS[-1].covered_sum / 20 and end["untrusted"] == {}


def test_a_replayed_tick_is_never_logged_and_is_recorded_as_untrusted() -> None:
    m = monitor()
    feed(m, TICKS[:4])
    same = feed(m, [TICKS[1]], now=2.0)  # exactly as logged: a repeat (a resumed world makes them)
    assert same == [] and m.untrusted == {"repeat": 1}
    altered = replace(TICKS[2], covered_sum=TICKS[2].covered_sum + 5)  # follows no tick logged
    out = feed(m, [altered], now=2.0)
    (ev,) = events(out, "untrusted_tick")
    assert logged(out) == [] and ev["detail"]["reason"] == "replay" and ev["t"] == 2
    assert m.drops.as_dict() == {"repeat": 1, "replay": 1}
    assert logged(feed(m, [TICKS[4]])) == [4]  # and the run goes on


def forged_after(real: wire.Tick) -> wire.Tick:
    """A forger's tick after `real`, whose sums add up: everyone engaged, nothing covered."""
    return replace(TICKS[real.t + 1], s=(True, True), engaged=2, covered=(False, False),
                   covered_sum=real.covered_sum, engaged_sum=real.engaged_sum + 2)  # fmt: skip


def test_a_forged_tick_that_comes_first_never_stops_the_real_ones_that_follow() -> None:
    m = monitor()
    feed(m, TICKS[:3])
    forged = forged_after(TICKS[2])
    assert forged != TICKS[3] and logged(feed(m, [forged])) == [3]  # it cannot be told from the real one
    out = feed(m, [TICKS[3]])  # the real one: a conflict, kept as a rival
    (ev,) = events(out, "tick_conflict")
    assert logged(out) == [] and ev["t"] == 3 and ev["detail"]["reason"] == "conflict"
    out = feed(m, TICKS[4:])  # the world's chain goes on from its own tick 3
    assert logged(out) == list(range(4, 10)) and m.done
    assert events(out, "end")[0]["xi"] == TICKS[-1].covered_sum / 20  # the world's own result
    assert m.untrusted == {"conflict": 2}


def test_a_forger_of_every_tick_for_a_while_leaves_the_run_ending_as_the_worlds() -> None:
    m = monitor()
    feed(m, TICKS[:1])
    out: list[Out] = []
    for real in TICKS[:6]:  # each forged tick first, built on the real one before it
        out += feed(m, [forged_after(real), TICKS[real.t + 1]])
    assert events(out, "tick_conflict") and not events(out, "untrusted_tick")
    out = feed(m, TICKS[7:])  # the forger stops
    end = events(out, "end")[0]
    assert logged(out) == [7, 8, 9] and (end["xi"], end["theta"]) == (TICKS[-1].covered_sum / 20,
                                                                       TICKS[-1].engaged_sum / 20)


def test_ticks_forged_far_ahead_never_keep_the_next_real_ones_out() -> None:
    long_run = Params(n_agents=2, k=1, arena=8.0, n_targets=2, steps=10**6)
    m = MonitorLogic(long_run, KEYS, 0.0)
    m.start("s", WALL0)
    real = [replace(tk, final=False) for tk in TICKS]
    feed(m, real[:2])
    # A forger fills what the monitor holds ahead with ticks that could be
    # real (their gap is being asked of the world's history meanwhile).
    feed(m, [replace(real[5], t=t, steps=t + 1) for t in range(1000, 1000 + MAX_PENDING)])
    assert sum(map(len, m.pending.values())) == MAX_PENDING and m.asking
    feed(m, [real[3]])  # the world's own tick, ahead of tick 2: held, the farthest forged one dropped
    assert 3 in m.pending and 1000 + MAX_PENDING - 1 not in m.pending
    out = m.on_history(KEYS.history, history(0, 3, [real[2]]), 2.0)
    assert logged(out) == [2, 3]


def test_impossible_numbers_are_refused_whatever_came_before() -> None:
    m = monitor()
    feed(m, TICKS[:3])
    nxt = TICKS[3]
    bad = {
        "xi below 0": replace(nxt, covered_sum=-1),
        "xi above 1": replace(nxt, covered_sum=99),
        "steps": replace(nxt, steps=7),
        "engaged": replace(nxt, engaged=0),
        "late outside roster": replace(nxt, late=(1,), ids=(0,), x=(1.0, 1.0), s=(True,), engaged=1),
        "final too early": replace(nxt, final=True),
        "inconsistent sums": replace(nxt, engaged_sum=nxt.engaged_sum + 1),
    }
    for name, tk in bad.items():
        out = feed(m, [tk], now=5.0)
        assert logged(out) == [] and not m.done, name
    assert m.untrusted == {"impossible": 6, "inconsistent": 1}
    assert logged(feed(m, [nxt])) == [3]


def test_a_forged_final_tick_ahead_of_the_run_never_ends_the_log() -> None:
    m = monitor()
    feed(m, TICKS[:4])
    forged = replace(TICKS[9], covered_sum=20, engaged_sum=20)  # Xi = Theta = 1
    out = feed(m, [forged], now=2.0)
    assert logged(out) == [] and questions(out) == [wire.HistoryQuery(4, 8)] and not m.done
    out = m.on_history(KEYS.history, history(0, 5, TICKS[4:6]), 2.1)  # the world holds 0..5
    assert logged(out) == [4, 5]
    out = m.on_history_done(2.1)
    assert logged(out) == [] and events(out, "gap") == [
        {"event": "gap", "t": 4, "wall": WALL0 + 2.1, "source": "monitor", "subject": "monitor",
         "detail": {"from": 4, "to": 5, "filled": True}}
    ]  # fmt: skip
    out = feed(m, TICKS[6:], now=3.0)  # the world's own ticks; its final comes in sequence
    assert logged(out) == [6, 7, 8, 9] and m.done
    end = events(out, "end")[0]
    assert end["xi"] == TICKS[9].covered_sum / 20 and end["xi"] != 1.0 and end["gaps"] == []


def test_a_final_tick_after_ticks_nobody_could_give_is_not_trusted() -> None:
    m = monitor()
    feed(m, TICKS[:2])
    out = feed(m, [TICKS[9]], now=1.0)  # the world may be gone: nobody answers
    assert questions(out) == [wire.HistoryQuery(2, 8)] and m.wake_at() == 1.0 + HISTORY_TIMEOUT
    out = m.on_time(1.0 + HISTORY_TIMEOUT)
    (ev,) = events(out, "untrusted_tick")
    assert ev["detail"]["reason"] == "final_after_gap" and logged(out) == [] and not m.done


def test_ticks_out_of_sequence_wait_for_the_history_and_are_logged_in_order() -> None:
    m = monitor()
    feed(m, TICKS[:3])
    out = feed(m, [TICKS[5], TICKS[6]], now=1.0)  # 3 and 4 went missing
    assert logged(out) == [] and questions(out) == [wire.HistoryQuery(3, 4)]
    out = m.on_history(KEYS.history, history(0, 6, TICKS[3:5]), 1.2)
    recs = records(out)
    assert logged(out) == [3, 4, 5, 6]
    assert [r.get("filled", False) for r in recs] == [True, True, False, False]
    gap = events(m.on_history_done(1.2), "gap")[0]
    assert gap["detail"] == {"from": 3, "to": 4, "filled": True}
    assert m.gaps == [] and logged(feed(m, TICKS[7:8])) == [7]


def test_a_gap_the_history_no_longer_holds_is_recorded_and_the_run_goes_on() -> None:
    m = monitor()
    feed(m, TICKS[:2])
    out = feed(m, [TICKS[5]], now=1.0)
    assert questions(out) == [wire.HistoryQuery(2, 4)]
    assert logged(m.on_history(KEYS.history, history(4, 5, [TICKS[4]]), 1.1)) == []  # 2, 3 are gone
    out = m.on_history_done(1.1)
    kinds = [r.get("event", r.get("t")) for r in records(out)]
    assert kinds == ["gap", 4, 5, "gap"]
    assert [e["detail"] for e in events(out, "gap")] == [
        {"from": 2, "to": 3, "filled": False}, {"from": 4, "to": 4, "filled": True}]  # fmt: skip
    end = events(feed(m, TICKS[6:]), "end")[0]
    assert end["gaps"] == [[2, 3]] and end["missing"] == 2 and end["logged"] == 8


def test_without_an_answer_a_live_stream_not_a_lone_tick_follows_the_gap() -> None:
    m = monitor()
    feed(m, TICKS[:2])
    feed(m, [TICKS[5]], now=1.0)
    assert logged(m.on_time(1.0 + HISTORY_TIMEOUT)) == []  # one tick alone: it waits
    out = feed(m, [TICKS[6]], now=8.0)
    assert questions(out) == [wire.HistoryQuery(2, 5)]  # asked again
    now = 8.0
    for _ in range(HISTORY_ATTEMPTS - 1):  # nobody answers, again and again
        out = m.on_history_done(now)
        assert events(out, "gap") == [] and m.wake_at() == now + HISTORY_RETRY
        now += HISTORY_RETRY
        assert questions(m.on_time(now)) == [wire.HistoryQuery(2, 4)]  # what is missing before 5
    out = m.on_history_done(now)  # the last attempt: what it asked for is a gap
    assert [e["detail"] for e in events(out, "gap")] == [{"from": 2, "to": 4, "filled": False}]
    assert logged(out) == [5, 6] and m.gaps == [(2, 4)]


def test_a_question_nobody_answered_is_asked_again_and_the_answer_fills_the_gap() -> None:
    m = monitor()
    feed(m, TICKS[:2])
    assert questions(feed(m, [TICKS[5], TICKS[6]], now=1.0)) == [wire.HistoryQuery(2, 4)]
    out = m.on_history_done(1.0)  # no reply: the route to the world may not be in place yet
    assert events(out, "gap") == [] and logged(out) == [] and m.wake_at() == 1.0 + HISTORY_RETRY
    assert questions(feed(m, [TICKS[7]], now=1.2)) == []  # held: the question is due again
    assert questions(m.on_time(1.0 + HISTORY_RETRY)) == [wire.HistoryQuery(2, 4)]
    m.on_history(KEYS.history, history(0, 7, TICKS[2:5]), 1.6)
    out = m.on_history_done(1.6)
    assert events(out, "gap")[0]["detail"] == {"from": 2, "to": 4, "filled": True}
    assert m.gaps == [] and m.chain.last.t == 7


def test_a_flood_of_untrusted_ticks_records_a_burst_then_one_event_a_second() -> None:
    m = monitor()
    feed(m, TICKS[:4])
    bad = replace(TICKS[4], covered_sum=-5).encode()
    out: list[Out] = []
    for _ in range(3 * UNTRUSTED_BURST):
        out += m.on_tick(KEYS.tick, bad, 10.0)
    assert len(events(out, "untrusted_tick")) == UNTRUSTED_BURST and m.untrusted["impossible"] == 30
    assert m.on_tick(KEYS.tick, bad, 10.5) == []
    (ev,) = events(m.on_tick(KEYS.tick, bad, 11.0), "untrusted_tick")
    assert ev["detail"]["unrecorded"] == 2 * UNTRUSTED_BURST + 1


def test_every_event_is_logged_as_it_comes_between_the_ticks() -> None:
    m = monitor()
    kill = wire.Event(3, 1234.5, "up", "fault_kill", "agent/1", {"signal": 9})
    leave = wire.Event(4, 1234.6, "world", "agent_leave", "agent/1", {})
    out = feed(m, TICKS[:4])
    out += m.on_event(KEYS.event("up"), kill.encode(), 1.0)
    out += feed(m, TICKS[4:5])
    out += m.on_event(KEYS.event("world"), leave.encode(), 1.0)
    seq = [r.get("event", r.get("t")) for r in records(out)]
    assert seq == [0, 1, 2, 3, "fault_kill", 4, "agent_leave"]
    assert events(out, "fault_kill")[0] == {"event": "fault_kill", "t": 3, "wall": 1234.5, "source": "up",
                                            "subject": "agent/1", "detail": {"signal": 9}}  # fmt: skip
    unknown = wire.Event(-1, 1.0, "agent/1", "quarantine", "agent/1", {})
    assert events(m.on_event(KEYS.event("agent/1"), unknown.encode(), 1.0))[0]["t"] is None
    refused = [
        (KEYS.event("world"), wire.Event(1, 1.0, "world", "end", "world", {})),  # poses as the end record
        (KEYS.event("monitor"), wire.Event(1, 1.0, "monitor", "gap", "monitor", {})),  # not the monitor
        (KEYS.event("hub"), wire.Event(1, 1.0, "world", "agent_join", "agent/1", {})),  # another's key
    ]
    for key, ev in refused:
        assert m.on_event(key, ev.encode(), 1.0) == []
    assert m.drops.as_dict() == {"kind": 1, "id": 2}


def log_lines(*recs: dict[str, Any]) -> list[str]:
    return [json.dumps(r) for r in recs]


def tick_record(tk: wire.Tick, **extra: Any) -> dict[str, Any]:
    return {"t": tk.t, "xi": tk.covered_sum / ((tk.t + 1) * 2), "theta": tk.engaged_sum / ((tk.t + 1) * 2),
            "late": [], **extra}  # fmt: skip


START = {"event": "start", "swarm": "s", "params": P.to_dict(), "time": 1.0}


def test_a_resume_point_is_the_last_tick_of_a_run_that_has_not_ended() -> None:
    gap = {"event": "gap", "t": 1, "detail": {"from": 1, "to": 1, "filled": False}}
    lines = log_lines(
        START, tick_record(TICKS[0]), gap, tick_record(TICKS[2], late=[1]), tick_record(TICKS[3])
    )
    r = read_resume([*lines, '{"t": 4, "xi'], "s", P)  # a record torn by a kill
    assert r is not None and r.last == Sums(3, TICKS[3].covered_sum, TICKS[3].engaged_sum)
    assert r.logged == 3 and r.late_ticks == 1 and r.gaps == [(1, 1)]
    assert read_resume([*lines, json.dumps({"event": "end"})], "s", P) is None  # that run ended
    assert read_resume(lines, "other", P) is None
    assert read_resume(lines, "s", replace(P, seed=P.seed + 1)) is None
    assert read_resume([*lines, json.dumps(START)], "s", P) == Resume(Sums(-1, 0, 0))  # a new run began


def test_a_resumed_monitor_records_it_and_asks_the_history_for_every_tick_after_its_last() -> None:
    lines = log_lines(START, *(tick_record(tk) for tk in TICKS[:4]))
    m = MonitorLogic(P, KEYS, 0.0, resume=read_resume(lines, "s", P))
    out = m.start("s", WALL0)
    assert events(out) == [{"event": "monitor_resume", "t": 4, "wall": WALL0, "source": "monitor",
                            "subject": "monitor", "detail": {"from_tick": 4}}]  # fmt: skip
    assert m.wake_at() == -math.inf and questions(m.on_time(0.0)) == [wire.HistoryQuery(4, 9)]
    assert logged(feed(m, TICKS[7:8])) == []  # live meanwhile: it waits
    assert logged(feed(m, TICKS[2:3])) == [] and m.untrusted == {"repeat": 1}  # logged before the restart
    out = m.on_history(KEYS.history, history(0, 7, TICKS[4:8]), 1.0)
    assert logged(out) == [4, 5, 6, 7]
    out = m.on_history_done(1.0) + feed(m, TICKS[8:])
    end = events(out, "end")[0]
    assert end["logged"] == 10 and end["missing"] == 0 and end["xi"] == TICKS[9].covered_sum / 20


def test_the_driver_asks_the_worlds_history_over_the_transport() -> None:
    bus = MemoryBus()
    world = bus.transport()
    asked: list[wire.HistoryQuery] = []

    def answer(payload: bytes) -> list[bytes]:
        q = wire.decode_history_query(payload)
        asked.append(q)
        return [history(0, 6, TICKS[q.first : min(q.last, 6) + 1])]

    world.queryable(KEYS.history, answer)
    lines = log_lines(START, *(tick_record(tk) for tk in TICKS[:3]))
    m = MonitorLogic(P, KEYS, 0.0, resume=read_resume(lines, "s", P))

    class Keep:
        def __init__(self) -> None:
            self.got: list[dict[str, Any]] = []

        def put(self, payload: bytes) -> None:
            self.got.append(json.loads(payload))

    log, recs, status = Keep(), Keep(), Keep()
    r = wire_monitor(m, bus.transport(), log, recs, status, "s", lambda: 0.0)
    r.turn()
    bus.pump()
    assert asked == [wire.HistoryQuery(3, 9)]
    assert [x.get("event", x.get("t")) for x in recs.got] == ["monitor_resume", 3, 4, 5, 6, "gap"]
    pub = world.publisher(KEYS.tick, None)  # type: ignore[arg-type]
    pub.put(TICKS[7].encode())
    bus.pump()
    assert recs.got[-1]["t"] == 7


def test_a_live_tick_logged_while_a_fills_records_are_written_is_written_after_them() -> None:
    """The reactor publishes a callback's outputs after its lock is released:
    a live tick that follows the fill can be logged on Zenoh's thread while
    the history thread is still writing the fill's records. The log keeps
    the logic's order all the same."""
    bus = MemoryBus()
    world = bus.transport()
    world.queryable(KEYS.history, lambda payload: [history(0, 6, TICKS[3:7])])
    pub = world.publisher(KEYS.tick, None)  # type: ignore[arg-type]
    lines = log_lines(START, *(tick_record(tk) for tk in TICKS[:3]))
    m = MonitorLogic(P, KEYS, 0.0, resume=read_resume(lines, "s", P))

    def live_tick() -> None:  # Zenoh's thread, meanwhile: the live tick after the fill
        pub.put(TICKS[7].encode())
        bus.pump()

    class Slow:
        """The log file, written to when the first filled tick is: the live tick comes then."""

        def __init__(self) -> None:
            self.got: list[dict[str, Any]] = []

        def put(self, payload: bytes) -> None:
            rec = json.loads(payload)
            self.got.append(rec)
            if rec.get("t") == 3 and "event" not in rec:
                other = threading.Thread(target=live_tick)
                other.start()
                other.join(5.0)

    class Keep:
        def put(self, payload: bytes) -> None:
            pass

    recs = Slow()
    r = wire_monitor(m, bus.transport(), Keep(), recs, Keep(), "s", lambda: 0.0)
    r.turn()  # asks; the in-memory bus answers in this thread
    bus.pump()
    assert [x.get("event", x.get("t")) for x in recs.got] == ["monitor_resume", 3, 4, 5, 6, 7, "gap"]


def test_a_service_whose_token_goes_and_comes_back_is_logged_like_an_agent() -> None:
    m = monitor()
    hub = KEYS.hub_alive
    assert m.on_service(hub, True, 1.0) == [], "seen for the first time: nothing to say"
    m.on_tick(KEYS.tick, TICKS[0].encode(), 1.5)
    (leave,) = records(m.on_service(hub, False, 2.0))
    assert (leave["event"], leave["subject"], leave["t"], leave["source"]) == (
        "service_leave",
        "hub",
        1,
        "monitor",
    )
    assert leave["wall"] == WALL0 + 2.0
    assert m.on_service(hub, False, 2.5) == [], "gone already"
    (join,) = records(m.on_service(hub, True, 5.25))
    assert (join["event"], join["subject"], join["detail"]) == ("service_join", "hub", {"down_s": 3.25})
    assert m.on_service(KEYS.world_alive, False, 6.0) == [], "a world never seen up has not left"
    assert m.on_service(KEYS.monitor_alive, False, 6.0) == [], "only the world, the hub and the router"


def test_a_monitor_that_was_stopped_logs_its_stall_once_it_runs_again() -> None:
    m = monitor(stall=2.0)
    assert records(m.on_time(0.25)) == [] and records(m.on_time(1.9)) == []
    (stall,) = records(m.on_time(5.0))
    assert (stall["event"], stall["subject"], stall["detail"]) == (
        "monitor_stall",
        "monitor",
        {"seconds": 3.1},
    )
    assert records(m.on_time(5.2)) == []
    assert records(monitor().on_time(100.0)) == [], "without `stall` (a fake clock) never"
