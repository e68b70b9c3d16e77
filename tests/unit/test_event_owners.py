"""Who may report what: an Event's kind is checked against its source (zswarm.wire.events)."""

from __future__ import annotations

import pytest

from zswarm import wire


def event(source: str, kind: str, detail: dict[str, int | float | str | bool] | None = None) -> bytes:
    return wire.Event(5, 1.0e9, source, kind, "world", detail or {}).encode()


@pytest.mark.parametrize(("source", "kind"), [
    ("agent/3", "fault_kill"), ("agent/3", "process_exit"), ("agent/3", "agent_leave"),
    ("agent/3", "world_resume"), ("hub", "partial_tick"), ("world", "fault_kill"), ("world", "process_exit"),
    ("agent/3", "gap"), ("world", "untrusted_tick"), ("up", "readmit"), ("agent/0", "monitor_resume"),
])  # fmt: skip
def test_a_source_may_not_report_what_only_another_knows(source: str, kind: str) -> None:
    assert not wire.may_report(source, kind)
    with pytest.raises(wire.WireError, match=f"{source} may not report {kind}") as err:
        wire.decode_event(event(source, kind), source)
    assert err.value.reason == "id"


@pytest.mark.parametrize(("source", "kind"), [
    ("up", "fault_kill"), ("fault", "fault_freeze"), ("up", "process_restart"), ("world", "agent_leave"),
    ("world", "partial_tick"), ("world", "world_resume"), ("agent/3", "quarantine"), ("hub", "quarantine"),
    ("world", "quarantine"), ("agent/2", "something_new"),
])  # fmt: skip
def test_each_source_reports_its_own_kinds_and_any_source_the_free_ones(source: str, kind: str) -> None:
    assert wire.decode_event(event(source, kind), source).kind == kind


def test_the_largest_event_the_decoder_takes_fits_the_size_bound_and_one_byte_more_is_refused_unread() -> (
    None
):
    big = "\U0001f600" * wire.EVENT_TEXT_MAX  # 4 bytes a character in UTF-8
    detail: dict[str, int | float | str | bool] = {
        f"{i:02d}" + "\u00e9" * 30: big for i in range(wire.EVENT_DETAIL_MAX)
    }
    raw = wire.Event(2**61, 1.0e9, "world", "x" * 32, "\U0001f600" * 64, detail).encode()
    assert len(raw) <= wire.EVENT_MAX_BYTES
    assert wire.decode_event(raw, "world").detail == detail
    with pytest.raises(wire.WireError, match="exceeds") as err:
        wire.decode_event(bytes(wire.EVENT_MAX_BYTES + 1), "world")
    assert err.value.reason == "decode"


def test_the_report_counts_each_kind_from_the_sources_the_wire_lets_report_it() -> None:
    from zswarm.faults import report

    kinds = {"fault_kill", "fault_thaw", "process_exit", "process_restart", "agent_leave", "agent_join",
             "world_resume", "readmit", "partial_tick", "monitor_resume", "monitor_stall", "service_leave",
             "gap", "untrusted_tick", "quarantine"}  # fmt: skip
    for kind in kinds:
        for source in ("up", "fault", "world", "hub", "monitor", "agent/3"):
            assert report.reported_by(source, kind) == wire.may_report(source, kind), (source, kind)
