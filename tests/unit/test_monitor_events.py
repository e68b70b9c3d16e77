"""The monitor's Events bounded (event_gate at the monitor) and its log on a full disk (FileLines)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from test_monitor_logic import KEYS, TICKS, P, events, monitor, records

from zswarm import wire
from zswarm.net.event_gate import EVENT_BYTES, allowance
from zswarm.net.monitor_logic import MonitorLogic
from zswarm.net.monitor_node import FileLines
from zswarm.net.transport import Out


def quarantine(source: str, n: int = 0, why: str = "x") -> bytes:
    return wire.Event(1, 1000.0 + n, source, "quarantine", "agent/0", {"why": why}).encode()


def flood(m: MonitorLogic, source: str, n: int, seconds: float) -> list[Out]:
    out: list[Out] = []
    for i in range(n):
        now = 1.0 + seconds * i / n
        out += m.on_event(KEYS.event(source), quarantine(source, i), now)
        if i % 100 == 0:
            out += m.on_time(now)
    return out


def test_a_flood_of_events_from_one_source_logs_its_bound_and_says_what_was_dropped() -> None:
    m = monitor()
    out = flood(m, "agent/1", 10_000, 10.0)
    logged = events(out, "quarantine")
    bucket = allowance("agent/1", P.n_agents)
    assert int(bucket.burst) <= len(logged) <= int(bucket.burst + bucket.rate * 10.0) + 1
    summaries = events(out, "events_dropped")
    assert 1 <= len(summaries) <= 10.0 / 5.0 + 1, summaries  # at once, then every 5 s at most
    assert summaries[0]["source"] == "monitor" and summaries[0]["subject"] == "events"
    end: list[Out] = []
    for tk in TICKS:
        end += m.on_tick(KEYS.tick, tk.encode(), 12.0)
    final = events(end, "end")[0]
    dropped = final["events_dropped"]["agent/1"]["rate"]
    assert dropped == 10_000 - len(logged)
    told = sum(int(r["detail"]["dropped"]) for r in [*summaries, *events(end, "events_dropped")])
    assert told == dropped  # every Event dropped is in a summary, the last one just before the end


def test_other_sources_pass_while_one_floods() -> None:
    m = monitor()
    flood(m, "agent/1", 2_000, 1.0)
    leave = wire.Event(1, 1000.0, "world", "agent_leave", "agent/1", {}).encode()
    assert events(m.on_event(KEYS.event("world"), leave, 2.0), "agent_leave")


@pytest.mark.parametrize(("source", "raw", "reason"), [
    ("agent/7", quarantine("agent/7"), "id"),  # the swarm has agents 0 and 1
    ("agent/1", wire.Event(1, 1.0, "agent/1", "fault_kill", "world", {}).encode(), "id"),  # not its to say
])  # fmt: skip
def test_an_event_of_no_agent_of_the_swarm_or_not_its_sources_to_say_is_refused(
    source: str, raw: bytes, reason: str
) -> None:
    m = monitor()
    assert records(m.on_event(KEYS.event(source), raw, 1.0)) == []
    assert m.dropped()["monitor"] == {reason: 1}


def test_an_event_over_the_monitors_size_bound_is_refused_unread_and_counted() -> None:
    m = monitor()
    big = quarantine("up", why="y" * 200)
    raw = big + bytes(EVENT_BYTES)  # not even an Event past its bytes: never decoded
    out = m.on_event(KEYS.event("up"), raw, 1.0)
    assert [r["event"] for r in records(out)] == ["events_dropped"]
    assert m.gate.totals() == {"up": {"size": 1}}


def test_a_full_disk_stops_the_log_at_its_last_whole_record_and_says_so_once(tmp_path: Path) -> None:
    told: list[str] = []
    path = tmp_path / "log.jsonl"
    with path.open("ab") as out:
        lines = FileLines(out, told.append)
        lines.put(b'{"t":0}\n')
        real_write = os.write
        calls = [0]

        def full_after_a_few_bytes(fd: int, data: Any) -> int:
            calls[0] += 1
            if calls[0] == 1:
                return real_write(fd, bytes(data[:3]))  # a record cut short...
            raise OSError(28, "No space left on device")  # ...by a full disk

        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(os, "write", full_after_a_few_bytes)
            lines.put(b'{"t":1}\n')
            lines.put(b'{"t":2}\n')
        lines.put(b'{"t":3}\n')  # room again: still stopped (a log with a silent hole would lie)
    assert path.read_bytes() == b'{"t":0}\n'  # cut back to its last whole record
    assert told == ["No space left on device"] and lines.full and lines.lost == 3


def test_the_kernels_full_device_stops_the_log_too(tmp_path: Path) -> None:
    told: list[str] = []
    with open("/dev/full", "ab") as out:  # every write: ENOSPC
        lines = FileLines(out, told.append)
        lines.put(b'{"t":0}\n')
        lines.put(b'{"t":1}\n')
    assert told == ["No space left on device"] and lines.lost == 2


def test_a_write_failing_otherwise_is_not_taken_for_a_full_disk(tmp_path: Path) -> None:
    with (tmp_path / "x").open("ab") as out:
        lines = FileLines(out)
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(os, "write", lambda fd, data: (_ for _ in ()).throw(OSError(5, "Input/output error")))
            with pytest.raises(OSError, match="Input/output"):
                lines.put(b"x\n")
