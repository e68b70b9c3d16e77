"""No message crashes a process, over real processes (tests/fuzz.py's payloads).

A swarm started by `zswarm up` (router, monitor, world, agents, and the hub
unless direct), open or `--secure`, no process restarted on failure, is
fuzzed while it runs: hypothesis draws bursts of hostile payloads of every
kind and puts them on every key of the swarm (and asks the world's history
with them), from an outsider's session on an open swarm and from an
insider's (agent 3's credentials) on a secure one, where the router lets
through only what agent 3 may write. Then the run must end normally: `up`
exits 0, no log holds a traceback, and every refusal is counted under a
known reason (in the monitor's end record). Bounded: about 20 s a mode.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from fuzz import keyed
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from zswarm import wire

from .conftest import Procs, free_port, read_jsonl, wait_for, zenoh_conf, zswarm_cmd
from .test_secure import tls_conf

pytestmark = pytest.mark.integration

N, ARENA, TICKS = 4, 8.0, 800
INSIDER = N - 1
BURSTS = 60  # hypothesis examples a mode, each a burst of up to 20 messages
REASONS = {"decode", "version", "kind", "shape", "nonfinite", "arena", "time", "id", "key", "pose",
           "sighting", "attest", "partial", "late_cmd", "quarantined", "repeat", "replay", "conflict",
           "inconsistent", "impossible", "ahead", "final_after_gap", "signature"}  # fmt: skip


def every_key(keys: wire.Keys) -> list[str]:
    out = [keys.roster, keys.tick, keys.hub_states, keys.hub_stats, f"{keys.root}/agent/99/state",
           *(keys.event(source) for source in ("world", "hub", "up", "fault", "monitor"))]  # fmt: skip
    for i in range(N):
        out += [keys.state(i), keys.cmd(i), keys.stats(i), keys.pose(i), keys.obs(i)]
        out.append(keys.event(f"agent/{i}"))
    return out


def subscriber_known(s: zenoh.Session, key: str) -> None:
    """Wait until the router has told the session that `key` has a subscriber.
    A session sends only where it knows one, and learns of them after it
    opens: under load that can take seconds, in which every put goes nowhere."""
    pub = s.declare_publisher(key)
    try:  # (the stub types matching_status as a bool: it is a MatchingStatus)
        wait_for(lambda: getattr(pub.matching_status, "matching", False), 30, f"a subscriber of {key} known")
    finally:
        pub.undeclare()


# The slow set's, every swarm (CI runs it); the default run keeps the unit
# fuzz tests of every process's logic (tests/unit/test_fuzz.py).
@pytest.mark.slow
@pytest.mark.parametrize(
    ("secure", "hub"),
    [
        pytest.param(False, False, id="direct-open"),
        pytest.param(False, True, id="hub-open"),
        pytest.param(True, False, id="direct-secure"),
        pytest.param(True, True, id="hub-secure"),
    ],
)
def test_a_fuzzed_swarm_ends_normally_with_every_refusal_counted(
    procs: Procs, swarm: str, tmp_path: Path, secure: bool, hub: bool
) -> None:
    run_dir = tmp_path / "run"
    endpoint = f"{'tls' if secure else 'tcp'}/127.0.0.1:{free_port()}"
    argv = ["--agents", str(N), "--k", str(N - 1), "--arena", str(ARENA), "--ticks", str(TICKS),
            "--pace", "80", "--run-dir", str(run_dir), "--listen", endpoint, "--swarm", swarm, "--quiet",
            "--restart", "never", "--restart-agents", "never", *["--secure"] * secure,
            *["--no-hub"] * (not hub)]  # fmt: skip
    up = procs.start("up", zswarm_cmd("up", *argv), stdout=True)
    log = run_dir / "monitor.jsonl"
    wait_for(lambda: any("event" not in r and r["t"] >= 20 for r in read_jsonl(log)), 60, "tick 20")
    keys = wire.Keys(swarm)
    conf = tls_conf(endpoint, run_dir / "secure" / f"agent{INSIDER}.json5") if secure else zenoh_conf(
        "client", [endpoint])  # fmt: skip
    hostile = st.lists(keyed(every_key(keys), N, 1, ARENA), min_size=1, max_size=20)
    sent = [0]
    with zenoh.open(conf) as s:
        too_big = bytes(wire.MAX_BYTES + 1)  # refused unread, whatever it is

        # derandomize: the same bursts every run, so a failure is reproducible.
        @settings(max_examples=BURSTS, deadline=None, database=None, phases=[Phase.generate],
                  derandomize=True, suppress_health_check=list(HealthCheck))  # fmt: skip
        @given(hostile, st.booleans())
        def burst(batch: list[tuple[str, bytes]], ask: bool) -> None:
            for key, raw in batch:
                s.put(key, raw, congestion_control=zenoh.CongestionControl.BLOCK)
                sent[0] += 1
            if ask:  # the world's history, asked with the last payload
                list(s.get(keys.history, payload=batch[-1][1], timeout=0.2))
            time.sleep(0.02)

        # One sure refusal at every reader of a key the insider may write (its
        # State: the agents or the hub, and the monitor; its Cmd: the world),
        # whatever the draws reach.
        for key in (keys.state(INSIDER), keys.cmd(INSIDER)):
            subscriber_known(s, key)
        s.put(keys.state(INSIDER), too_big)
        s.put(keys.cmd(INSIDER), too_big)
        burst()
    out, _ = up.communicate(timeout=120)
    text = out.decode()
    assert up.returncode == 0 and "done:" in text, text + procs.log("up")
    for path in run_dir.glob("*.log"):
        assert "Traceback" not in path.read_text(), path.read_text()
    records = read_jsonl(log)
    end = next(r for r in records if r.get("event") == "end")
    assert end["ticks"] == TICKS, end
    dropped: dict[str, dict[str, Any]] = end["dropped"]
    for who, counts in dropped.items():
        assert set(counts) <= REASONS, (who, counts)
    processes = json.loads((run_dir / "processes.json").read_text())
    assert {p["name"] for p in processes} >= {"world", "monitor", *[f"agent{i}" for i in range(N)]}
    # Refusals were counted where the payloads could reach: every process on an
    # open swarm; under access control only the readers of what agent 3 may
    # write (its own keys): the world and the monitor, and the hub, or without
    # it the agents (through the hub, the agents read only the hub's Bundles).
    expected = {"world", "monitor"} | ({"hub"} if hub else set())
    if not secure or not hub:
        expected.add("agents")
    assert expected <= set(dropped), (expected, dropped, sent[0])
    print(json.dumps({"sent": sent[0], "dropped": dropped}))
