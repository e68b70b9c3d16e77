"""Faults and supervision over real processes: `zswarm up --faults`, `zswarm fault`,
restarts of the runtime's own processes, and nothing left after `up` is killed."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from zswarm import wire
from zswarm.launch import netns
from zswarm.net.zenoh_transport import ZenohTransport

from .conftest import (
    Procs,
    child_env,
    free_port,
    pid_alive,
    read_jsonl,
    ticks,
    wait_for,
    zenoh_conf,
    zswarm_cmd,
)

pytestmark = pytest.mark.integration

SMALL = ["--agents", "5", "--arena", "8", "--seed", "5"]
NO_NETNS = netns.unavailable()


class EventLog:
    """Every Event of one swarm, seen by the test's own session."""

    def __init__(self, endpoint: str, swarm: str) -> None:
        self.keys = wire.Keys(swarm)
        self.events: list[wire.Event] = []
        self.lock = threading.Lock()
        self.session = zenoh.open(zenoh_conf("client", [endpoint]))
        self.sub = self.session.declare_subscriber(self.keys.all_events, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with contextlib.suppress(wire.WireError):
            event = wire.decode_event(sample.payload.to_bytes(), self.keys.event_source(key))
            with self.lock:
                self.events.append(event)

    def find(self, kind: str, subject: str, **detail: Any) -> wire.Event | None:
        with self.lock:
            for e in self.events:
                if (
                    e.kind == kind
                    and e.subject == subject
                    and all(e.detail.get(k) == v for k, v in detail.items())
                ):
                    return e
        return None

    def wait(self, kind: str, subject: str, timeout: float = 30.0, **detail: Any) -> wire.Event:
        found = wait_for(
            lambda: self.find(kind, subject, **detail), timeout, f"event {kind} {subject} {detail}"
        )
        assert isinstance(found, wire.Event)
        return found

    def close(self) -> None:
        self.session.close()


@pytest.fixture
def event_log(swarm: str) -> Iterator[tuple[str, Callable[[], EventLog]]]:
    """The endpoint up is to listen on, and what opens the test's session once it does."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    opened: list[EventLog] = []

    def open_log() -> EventLog:
        opened.append(EventLog(endpoint, swarm))
        return opened[-1]

    try:
        yield endpoint, open_log
    finally:
        for log in opened:
            log.close()


def logged(run_dir: Path, kind: str, subject: str, timeout: float = 30.0, **detail: Any) -> dict[str, Any]:
    """The first Event of that kind, subject and detail in the run's log.

    The log, not a session of the test's own: a session misses what is
    published while it is cut off (a router restart cuts every session, and
    the test's may reconnect after up has sent what it held back), while up
    holds its Events back until a monitor is there to log them."""

    def find() -> dict[str, Any] | None:
        for r in read_jsonl(run_dir / "monitor.jsonl"):
            if r.get("event") == kind and r.get("subject") == subject and \
                    all(r["detail"].get(k) == v for k, v in detail.items()):  # fmt: skip
                return r
        return None

    found = wait_for(find, timeout, f"event {kind} {subject} {detail} in the log", poll=0.1)
    assert isinstance(found, dict)
    return found


def pids_of(run_dir: Path) -> dict[str, int]:
    path = run_dir / "processes.json"
    if not path.exists():
        return {}
    return {p["name"]: int(p["pid"]) for p in json.loads(path.read_text())}


def state(pid: int) -> str:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0]


def fault(run_dir: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "zswarm.launch.fault_command", str(run_dir), *argv]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=child_env())


def ip(*argv: str) -> str:
    return subprocess.run(["ip", *argv], capture_output=True, text=True, timeout=15).stdout


def up_cmd(run_dir: Path, swarm: str, endpoint: str, *extra: str) -> list[str]:
    return zswarm_cmd("up", *SMALL, "--ticks", "100000", "--run-dir", str(run_dir), "--quiet",
                      "--swarm", swarm, "--listen", endpoint, *extra)  # fmt: skip


def test_process_faults_supervision_and_live_faults_on_one_swarm(
    procs: Procs, tmp_path: Path, swarm: str, event_log: tuple[str, Callable[[], EventLog]]
) -> None:
    endpoint, open_log = event_log
    run_dir = tmp_path / "run"
    plan = tmp_path / "plan.toml"
    plan.write_text(
        "seed = 3\n"
        '[[fault]]\nat_tick = 100\naction = "kill"\ntarget = "agents:1"\nrestart_after_s = 1.0\n'
        '[[fault]]\nat_tick = 100\naction = "stop"\ntarget = "agents:2"\n'
        '[[fault]]\nat_tick = 100\naction = "freeze"\ntarget = "agents:3"\nduration_s = 2.0\n'
        '[[fault]]\nat_tick = 100\naction = "restart"\ntarget = "agents:4"\n'
    )
    up = procs.start(
        "up", up_cmd(run_dir, swarm, endpoint, "--pace", "40", "--faults", str(plan)), stdout=True
    )
    procs.wait_for("up", lambda: len(ticks(read_jsonl(run_dir / "monitor.jsonl"))) >= 10, 60, "10 ticks")
    log = open_log()  # before tick 100, when the plan's faults begin
    first = pids_of(run_dir)

    # the plan: kill with a restart after 1 s, a clean stop, a 2 s freeze, a restart
    log.wait("fault_kill", "agent/1", origin="fault[1]")
    log.wait("process_exit", "agent/1", signal="SIGKILL")
    log.wait("fault_stop", "agent/2")
    log.wait("process_exit", "agent/2", held=True)
    log.wait("fault_freeze", "agent/3")
    assert state(first["agent3"]) == "T"
    log.wait("fault_restart", "agent/4")
    back = log.wait("process_restart", "agent/4", by="fault[4]")
    assert back.detail["pid"] != first["agent4"] and pid_alive(int(back.detail["pid"]))
    back = log.wait("process_restart", "agent/1", by="fault[1]")
    assert pid_alive(int(back.detail["pid"]))
    log.wait("fault_thaw", "agent/3")
    assert state(first["agent3"]) != "T"
    assert not pid_alive(first["agent2"]) and log.find("process_restart", "agent/2") is None

    # supervision: the runtime's own processes, killed from outside, come back,
    # and the log has every exit and restart (the router's too, sent once up
    # and a monitor have reconnected)
    for name in ("monitor", "hub", "world", "router"):
        pid = pids_of(run_dir)[name]
        os.kill(pid, signal.SIGKILL)
        logged(run_dir, "process_exit", name, signal="SIGKILL", pid=pid)
        back = logged(run_dir, "process_restart", name, by="supervision")
        assert back["detail"]["pid"] == pids_of(run_dir)[name] != pid
        assert pid_alive(int(back["detail"]["pid"]))

    # a live fault goes through up, and is logged as one
    done = fault(run_dir, "kill", "agent/0")
    assert done.returncode == 0 and "kill applied to agent/0" in done.stdout, done.stderr
    logged(run_dir, "fault_kill", "agent/0", origin="live")
    refused = fault(run_dir, "delay", "agent/0", "--ms", "5")
    assert refused.returncode == 2 and "no network namespace" in refused.stderr
    refused = fault(run_dir, "freeze", "agent/9")
    assert refused.returncode == 2 and "agent 9 does not exist" in refused.stderr

    up.send_signal(signal.SIGTERM)
    out, _ = up.communicate(timeout=10)
    assert "k = 4 (N - 1" in out.decode()
    every = {pid for p in [first, pids_of(run_dir)] for pid in p.values()}
    wait_for(lambda: not any(pid_alive(p) for p in every), 3, "every process to end")
    assert not (run_dir / "control.json").exists()


def run_processes(swarm: str, run_dir: Path) -> set[int]:
    """Live processes of a run: its recorded pids, and any whose command line names its swarm."""
    found = {p for p in pids_of(run_dir).values() if pid_alive(p)}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and int(entry) != os.getpid():
            with contextlib.suppress(OSError):
                cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
                if swarm.encode() in cmdline and pid_alive(int(entry)):
                    found.add(int(entry))
    return found


@pytest.mark.parametrize("when", [0.5, 2.0, "mid-run"])
def test_a_killed_up_leaves_no_process_behind(procs: Procs, tmp_path: Path, swarm: str, when: object) -> None:
    run_dir = tmp_path / "run"
    extra = ["--netns", "all"] if when == "mid-run" and NO_NETNS is None else []
    before = set(subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split()) \
        if extra else set()  # fmt: skip
    up = procs.start("up", up_cmd(run_dir, swarm, f"tcp/127.0.0.1:{free_port()}", "--pace", "40", *extra))
    if when == "mid-run":
        procs.wait_for("up", lambda: len(ticks(read_jsonl(run_dir / "monitor.jsonl"))) >= 20, 60, "20 ticks")
    else:
        assert isinstance(when, float)
        time.sleep(when)
    assert run_processes(swarm, run_dir), "the run started nothing"
    up.send_signal(signal.SIGKILL)
    up.wait(5)
    try:
        wait_for(lambda: not run_processes(swarm, run_dir), 5.0, "every process of the run to end")
    finally:
        for pid in run_processes(swarm, run_dir):  # only this run's, found by its pids and swarm id
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    if extra:

        def left() -> set[str]:
            now = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split()
            return {n for n in now if n.startswith("zs-")} - before

        wait_for(lambda: not left(), 10, "the run's network namespaces to be removed")


LEASE_S = 1.0  # the run's --lease-ms: how soon an unreachable node is declared gone
DEADLINE_S = 0.5  # the run's lockstep --deadline


def lingering() -> list[int]:
    """This process's sockets with SO_LINGER set."""
    found = []
    for name in os.listdir("/proc/self/fd"):
        with contextlib.suppress(OSError):
            if os.readlink(f"/proc/self/fd/{name}").startswith("socket:"):
                with socket.fromfd(int(name), socket.AF_INET, socket.SOCK_STREAM) as s:
                    onoff, _ = struct.unpack("ii", s.getsockopt(socket.SOL_SOCKET, socket.SO_LINGER, 8))
                if onoff:
                    found.append(int(name))
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the guard reads /proc/self/fd")
def test_a_transport_clears_the_linger_zenoh_sets_on_its_links() -> None:
    # Zenoh lingers 10 s on closing a TCP link: to an unreachable peer that
    # close blocks the thread that makes it, and a router's blocked threads
    # route nothing for anyone.
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh_conf("router")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    router = zenoh.open(conf)
    bare = zenoh.open(zenoh_conf("client", [endpoint]))
    transport: ZenohTransport | None = None
    try:
        assert wait_for(lingering, 5, "zenoh's links, with SO_LINGER set")
        # a link the transport's session adds clears the linger of every socket of the process
        transport = ZenohTransport(zenoh.open(zenoh_conf("client", [endpoint])))
        wait_for(lambda: not lingering(), 5, "every linger cleared")
        assert transport.linger_guard.cleared >= 4  # both ends of both links
    finally:
        if transport is not None:
            transport.close()
        bare.close()
        router.close()


# slow: the default run keeps network namespaces in test_hosts.py
@pytest.mark.slow
@pytest.mark.skipif(NO_NETNS is not None, reason=str(NO_NETNS))
def test_network_faults_on_agents_in_namespaces(
    procs: Procs, tmp_path: Path, swarm: str, event_log: tuple[str, Callable[[], EventLog]]
) -> None:
    endpoint, open_log = event_log
    run_dir = tmp_path / "run"
    plan = tmp_path / "plan.toml"
    plan.write_text(
        '[[fault]]\nat_tick = 30\naction = "partition"\ntarget = "agents:0,1"\n'
        '[[fault]]\nat_s = 6.0\naction = "heal"\ntarget = "agents:0,1"\n'
    )
    up = procs.start("up", up_cmd(run_dir, swarm, endpoint, "--pace", "20", "--netns", "all", "--faults",
                                  str(plan), "--deadline", str(DEADLINE_S), "--lease-ms",
                                  str(int(LEASE_S * 1000))), stdout=True)  # fmt: skip
    procs.wait_for("up", lambda: (run_dir / "control.json").exists(), 60, "up to start")
    log = open_log()
    log.wait("fault_partition", "agents", timeout=60, group="0,1")
    # cut off for real: both ends of their links lose the carrier, and the agents lose the swarm
    run_id = json.loads((run_dir / "processes.json").read_text())[-1]["args"][3].split("-")[1]
    for i in (0, 1):
        shown = subprocess.run(
            ["ip", "-o", "link", "show", f"zs{run_id}h{i}"], capture_output=True, text=True
        )
        assert "state DOWN" in shown.stdout, shown.stdout
    wait_for(lambda: "no hub alive" in (run_dir / "agent0.log").read_text(), 20, "agent 0 to lose the hub")
    log.wait("fault_heal", "agents", timeout=20)
    healed_at = len(ticks(read_jsonl(run_dir / "monitor.jsonl")))
    wait_for(lambda: [r["alive"] for r in ticks(read_jsonl(run_dir / "monitor.jsonl"))[healed_at:]][-20:]
             == [5] * 20, 30, "20 ticks with all 5 agents after the heal")  # fmt: skip
    links = ip("-o", "link")
    assert f"zs{run_id}h0" in links and "state UP" in links.split(f"zs{run_id}h0")[1].split("\n")[0]
    delay = fault(run_dir, "delay", "agent/2", "--ms", "100", "--for", "3")
    loss = fault(run_dir, "loss", "agent/3", "--pct", "20", "--for", "3")
    if "no netem" in delay.stderr:
        assert delay.returncode == 2 and loss.returncode == 2 and "no netem" in loss.stderr
    else:
        assert delay.returncode == 0 and loss.returncode == 0, delay.stderr + loss.stderr
        log.wait("fault_delay", "agent/2", ms=100.0)
        log.wait("fault_loss", "agent/3", pct=20.0)
        start = len(ticks(read_jsonl(run_dir / "monitor.jsonl")))

        # lockstep: each tick now waits for agent 2's reply, 100 ms away each way
        def slow() -> bool:
            return any(r["duration_ms"] >= 200 for r in ticks(read_jsonl(run_dir / "monitor.jsonl"))[start:])

        wait_for(slow, 20, "a tick of at least 200 ms")
        log.wait("fault_heal", "agent/2", of="delay")
        log.wait("fault_heal", "agent/3", of="loss")
    up.send_signal(signal.SIGTERM)
    up.communicate(timeout=15)
    assert f"zs{run_id}" not in subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout
    assert (
        f"zs-{run_id}-" not in subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    )
    check_partition_log(read_jsonl(run_dir / "monitor.jsonl"), cut=(0, 1), n_agents=5)


def check_partition_log(records: list[dict[str, Any]], cut: tuple[int, ...], n_agents: int) -> None:
    """What the log of a run with one partition and its heal must show."""
    events = [r for r in records if r.get("event") not in (None, "start", "end")]

    def first(kind: str, subject: str, after: float) -> dict[str, Any]:
        found = [e for e in events if e["event"] == kind and e["subject"] == subject and e["wall"] >= after]
        assert found, f"no {kind} event for {subject} in the log"
        return found[0]

    cut_at = first("fault_partition", "agents", 0.0)
    healed = first("fault_heal", "agents", cut_at["wall"])
    leaves = [first("agent_leave", f"agent/{i}", cut_at["wall"]) for i in cut]
    joins = [first("agent_join", f"agent/{i}", healed["wall"]) for i in cut]
    # the cut-off agents leave within the lease (plus a margin for a busy machine) ...
    for leave in leaves:
        assert leave["wall"] - cut_at["wall"] <= LEASE_S + 1.0, (leave, cut_at)
    # ... and come back soon after the heal (clients retry at least once a second)
    for join in joins:
        assert join["wall"] - healed["wall"] <= 3.0, (join, healed)
    tk = ticks(records)
    # the others carry on meanwhile: ticks advance, with the cut agents out of the roster
    left_t = max(e["t"] for e in leaves)
    during = [r for r in tk if r["t"] > left_t and r["wall"] < healed["wall"]]
    assert len(during) >= 20, f"only {len(during)} ticks between the agents' leave and the heal"
    assert {r["alive"] for r in during} == {n_agents - len(cut)}
    window = [r for r in tk if cut_at["wall"] <= r["wall"] <= healed["wall"]]
    assert max(r["duration_ms"] for r in window) <= 1000 * (DEADLINE_S + 0.5)
    assert not any(e["event"] == "readmit" for e in events), "the world lost the router"
    # every tick exactly once, and no gap left unfilled
    assert [r["t"] for r in tk] == list(range(len(tk)))
    assert not [e for e in events if e["event"] == "gap" and not e["detail"]["filled"]]


@pytest.mark.parametrize(
    ("plan_text", "named"),
    [
        (
            '[[fault]]\nat_tick = 5\naction = "explode"\ntarget = "world"\n',
            "[[fault]] number 1, field action",
        ),
        ('[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "agents:7"\n', "agent 7 does not exist"),
        ('[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "hub"\n', "no hub"),
        ("[[fault]\n", "not valid TOML"),
    ],
)
def test_a_bad_fault_plan_is_refused_before_anything_starts(
    tmp_path: Path, plan_text: str, named: str
) -> None:
    plan = tmp_path / "plan.toml"
    plan.write_text(plan_text)
    run_dir = tmp_path / "run"
    argv = zswarm_cmd("up", *SMALL, "--no-hub", "--faults", str(plan), "--run-dir", str(run_dir))
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60, env=child_env())
    assert done.returncode == 2 and named in done.stderr, done.stderr
    assert not run_dir.exists()
