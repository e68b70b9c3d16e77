"""`up`'s Events: held back until a monitor can log them, across a router's end."""

from __future__ import annotations

import pytest

from zswarm import wire
from zswarm.launch.session import Events


class Wire:
    def __init__(self) -> None:
        self.sent: list[wire.Event] = []

    def put(self, payload: bytes) -> None:
        self.sent.append(wire.decode_event(payload, "up"))


def events_without_a_session() -> tuple[Events, Wire]:
    """An Events whose publisher is a list: what it would send, and when."""
    events = Events.__new__(Events)
    out = Wire()
    events.out, events._tick, events.monitors, events.held = out, 7, set(), []
    return events, out


MONITOR = "zswarm/s/monitor/alive"


def test_events_wait_for_a_monitor_then_go_in_order() -> None:
    events, out = events_without_a_session()
    events("process_exit", "hub", {"signal": "SIGKILL"})
    events("process_restart", "hub", {"attempt": 1})
    assert out.sent == []
    events._on_monitor(MONITOR, True)
    events.flush()
    assert [(e.kind, e.subject, e.t) for e in out.sent] == [
        ("process_exit", "hub", 7),
        ("process_restart", "hub", 7),
    ]


def test_the_routers_end_holds_events_until_a_monitor_comes_over_the_next_link() -> None:
    # Zenoh has not yet noticed the router's end: the monitor's token still
    # looks alive, but a put now would go down a cut link.
    events, out = events_without_a_session()
    events._on_monitor(MONITOR, True)
    events("process_exit", "router", {"signal": "SIGKILL"})
    events("process_restart", "router", {"attempt": 1})
    events._on_monitor(MONITOR, False)  # Zenoh notices the cut
    events.flush()
    assert out.sent == []
    events._on_monitor(MONITOR, True)  # the monitor's token, over the new router
    events.flush()
    assert [(e.kind, e.subject) for e in out.sent] == [
        ("process_exit", "router"),
        ("process_restart", "router"),
    ]


def test_a_kill_fault_on_the_router_is_held_too() -> None:
    events, out = events_without_a_session()
    events._on_monitor(MONITOR, True)
    events("fault_kill", "router", {"origin": "live"})
    assert out.sent == [] and len(events.held) == 1
    events("process_exit", "hub", {"code": 1})  # anything after it waits behind it
    assert out.sent == []


def test_other_processes_ending_do_not_hold_events() -> None:
    events, out = events_without_a_session()
    events._on_monitor(MONITOR, True)
    events("process_exit", "world", {"signal": "SIGKILL"})
    events("fault_kill", "agent/3", {"origin": "live"})
    assert [e.subject for e in out.sent] == ["world", "agent/3"]


def test_a_normal_exit_is_logged_but_not_said(capsys: pytest.CaptureFixture[str]) -> None:
    events, out = events_without_a_session()
    events._on_monitor(MONITOR, True)
    events("process_exit", "monitor", {"code": 0, "pid": 5})
    events("process_exit", "hub", {"code": 1, "pid": 6})
    assert [(e.kind, e.subject) for e in out.sent] == [("process_exit", "monitor"), ("process_exit", "hub")]
    said = capsys.readouterr()
    assert "process_exit monitor" not in said.out + said.err
    assert "process_exit hub (code=1 pid=6) at tick 7" in said.out + said.err
