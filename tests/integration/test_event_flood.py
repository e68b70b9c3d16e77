"""An Event flood is bounded at the monitor, attributed to its source, and ends no run.

A swarm started by `zswarm up` (N = 4) takes, for FLOOD_S seconds, every
Event one loopback session can send (tests/flood.py): on an open swarm from
an outsider who writes as `up` and as agent 3, on a `--secure` one from the
insider agent 3 with its own credentials (the router lets it write its own
event key only). Then: the run ends normally in bounded time; the log
holds at most each source's burst and rate of Events (event_gate); what
was dropped is said in events_dropped events and in the end record; no
agent's fault report is logged, and `zswarm report` counts as faults only
what `up`'s key carried. The figures (sent, logged, bytes, report's time)
are printed, not asserted against a clock.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest
import zenoh
from flood import flood

from zswarm import wire
from zswarm.net.event_gate import allowance

from .conftest import Procs, free_port, read_jsonl, zenoh_conf, zswarm_cmd
from .test_secure import tls_conf

pytestmark = pytest.mark.integration

# TICKS at 60 a second: 8 s, the flood's FLOOD_S from about tick 20 and some
# seconds of run after it (asserted: the run is still going when the flood ends).
N, TICKS, FLOOD_S = 4, 480, 3.0
INSIDER = N - 1


@pytest.mark.slow  # the slow set's; the default run keeps the gate's unit tests (unit/test_event_gate.py)
@pytest.mark.parametrize("secure", [False, True], ids=["open", "secure"])
def test_an_event_flood_is_bounded_attributed_and_ends_no_run(
    procs: Procs, swarm: str, tmp_path: Path, secure: bool
) -> None:
    run_dir = tmp_path / "run"
    endpoint = f"{'tls' if secure else 'tcp'}/127.0.0.1:{free_port()}"
    argv = ["--agents", str(N), "--k", str(N - 1), "--ticks", str(TICKS), "--pace", "60", "--run-dir",
            str(run_dir), "--listen", endpoint, "--swarm", swarm, "--quiet",
            *["--secure"] * secure]  # fmt: skip
    up = procs.start("up", zswarm_cmd("up", *argv), stdout=True)
    log = run_dir / "monitor.jsonl"
    procs.wait_for("up", lambda: any("event" not in r and r["t"] >= 20 for r in read_jsonl(log)), 60,
                   "tick 20")  # fmt: skip
    conf = tls_conf(endpoint, run_dir / "secure" / f"agent{INSIDER}.json5") if secure else zenoh_conf(
        "client", [endpoint])  # fmt: skip
    with zenoh.open(conf) as s:
        began = time.monotonic()
        sent = flood(s, wire.Keys(swarm), INSIDER, FLOOD_S, as_up=not secure)
        flooded = time.monotonic() - began
    assert up.poll() is None, "the run ended before the flood did: TICKS too few to show it ends no run"
    out, _ = up.communicate(timeout=180)
    text = out.decode()
    assert up.returncode == 0 and "done:" in text, text + procs.log("up")
    records = read_jsonl(log)
    end = next(r for r in records if r.get("event") == "end")
    assert end["ticks"] == TICKS
    by_source: dict[str, int] = {}
    for r in records:
        if "event" in r and r["event"] not in ("start", "end"):
            key = f"{r['source']} {r['event']}"
            by_source[key] = by_source.get(key, 0) + 1
    # No agent's fault report is in the log, however many it sent.
    assert f"agent/{INSIDER} fault_kill" not in by_source, by_source
    # Refused for it, counted (Zenoh drops part of a flood before it arrives: fewer than were sent).
    assert 0 < end["dropped"]["monitor"].get("id", 0) <= sent[f"agent/{INSIDER} fault_kill"], end["dropped"]
    # Each source's Events logged are within its bucket over the flood.
    for source in [f"agent/{INSIDER}"] + ([] if secure else ["up"]):
        bucket = allowance(source, N)
        logged = sum(n for k, n in by_source.items() if k.startswith(source + " "))
        assert logged <= bucket.burst + bucket.rate * (flooded + 5.0) + 50, (source, logged, by_source)
    totals = end["events_dropped"]
    assert totals[f"agent/{INSIDER}"].get("rate", 0) > 0 and totals[f"agent/{INSIDER}"].get("size", 0) > 0
    summaries = [r for r in records if r.get("event") == "events_dropped"]
    assert summaries and sum(int(r["detail"]["dropped"]) for r in summaries) == sum(
        sum(c.values()) for c in totals.values())  # fmt: skip
    began = time.monotonic()
    report = subprocess.run(zswarm_cmd("report", str(run_dir), "--no-plot", "--json"), capture_output=True,
                            text=True, timeout=120)  # fmt: skip
    report_s = time.monotonic() - began
    assert report.returncode == 0, report.stderr
    result = json.loads(report.stdout)
    assert {f["subject"] for f in result["faults"]} <= {"world"}  # only up's key's, forged or not
    assert all(f["kind"] == "fault_kill" for f in result["faults"])
    if secure:
        assert result["faults"] == []
    figures = {"mode": "secure" if secure else "open", "sent": dict(sent), "flood_s": round(flooded, 1),
               "logged": by_source, "log_bytes": log.stat().st_size, "events_dropped": totals,
               "refused_id": end["dropped"]["monitor"].get("id", 0),
               "faults_in_report": len(result["faults"]), "report_s": round(report_s, 2)}  # fmt: skip
    print(json.dumps(figures))
