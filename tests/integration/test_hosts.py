"""Many machines: network namespaces stand in for a laptop and three robots.

Each namespace is one host with one address (10.213.250.0/24, used only
inside these namespaces), joined to a switch namespace's bridge by a veth
pair; no address, route or link is added outside them. The laptop runs the
world and the monitor (and in routed mode the router), each robot two
agents, all from one launch file (`zswarm up --plan FILE --host NAME` in
each namespace). A robot is then partitioned from the rest (its switch port
down) and healed: its agents leave within the lease, rejoin after the heal,
and the monitor's log shows both. Every namespace carries a unique id and is
deleted at the end, pass or fail, and by a janitor if the test process dies.
"""

from __future__ import annotations

import contextlib
import secrets
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from zswarm.launch import netns

from .conftest import Procs, read_jsonl, ticks, wait_for, zswarm_cmd

pytestmark = pytest.mark.integration

WHY_NOT = netns.unavailable()
SUBNET = "10.213.250"
HOSTS = ("laptop", "robot0", "robot1", "robot2")
LEASE_MS = 1000


def ip(*argv: str) -> None:
    netns._run(["ip", *argv])


class Machines:
    """Namespaces `zs-<id>-<host>` on a bridge in `zs-<id>-sw`; host k is SUBNET.(k+1)."""

    def __init__(self, names: tuple[str, ...]) -> None:
        self.id = secrets.token_hex(3)
        self.names = names
        self.janitor = netns.start_janitor(self.id, "hosts")  # first: cleans up even if we die

    def ns(self, name: str) -> str:
        return f"zs-{self.id}-{name}"

    def port(self, name: str) -> str:
        return f"zs{self.id}h{self.names.index(name)}"  # the host's port on the switch

    def address(self, name: str) -> str:
        return f"{SUBNET}.{self.names.index(name) + 1}"

    def create(self) -> None:
        sw = self.ns("sw")
        ip("netns", "add", sw)
        ip("-n", sw, "link", "add", "br0", "type", "bridge")
        ip("-n", sw, "link", "set", "br0", "up")
        for k, name in enumerate(self.names):
            ns, port, inside = self.ns(name), self.port(name), f"zs{self.id}n{k}"
            ip("netns", "add", ns)
            ip("link", "add", port, "type", "veth", "peer", "name", inside)
            ip("link", "set", port, "netns", sw)
            ip("link", "set", inside, "netns", ns)
            ip("-n", sw, "link", "set", port, "master", "br0")
            ip("-n", sw, "link", "set", port, "up")
            ip("-n", ns, "addr", "add", f"{self.address(name)}/24", "dev", inside)
            ip("-n", ns, "link", "set", inside, "up")
            ip("-n", ns, "link", "set", "lo", "up")

    def cut(self, name: str, down: bool) -> None:
        """Partition a host from every other (its switch port down), or heal it."""
        ip("-n", self.ns("sw"), "link", "set", self.port(name), "down" if down else "up")

    def left(self) -> list[str]:
        out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=15).stdout
        return [w for w in out.split() if w.startswith(f"zs-{self.id}-")]

    def destroy(self) -> None:
        netns.remove_run(self.id)
        if self.janitor.stdin is not None:
            self.janitor.stdin.close()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.janitor.wait(10)


@pytest.fixture
def machines() -> Iterator[Machines]:
    if WHY_NOT is not None:
        pytest.skip(f"network namespaces cannot be made here: {WHY_NOT}")
    m = Machines(HOSTS)
    try:
        try:
            m.create()
        except netns.NetnsError as exc:
            pytest.skip(f"network namespaces cannot be made here: {exc}")
        yield m
    finally:
        m.destroy()
        assert not m.left(), f"namespaces left behind: {m.left()}"


def plan_text(m: Machines, swarm: str, mode: str) -> str:
    hosts = "".join(f'[[host]]\nname = "{h}"\naddress = "{m.address(h)}"\n' for h in HOSTS)
    router = '[router]\nhost = "laptop"\nport = 7447\n' if mode == "routed" else ""
    agents = "".join(f'[[agents]]\nids = "{2 * r}-{2 * r + 1}"\nhost = "robot{r}"\n' for r in range(3))
    return f"""
swarm = "{swarm}"
mode = "{mode}"
secure = false
lease_ms = {LEASE_MS}
[params]
n_agents = 6
k = 5
arena = 8.0
seed = 3
steps = 100000
{hosts}{router}
[[process]]
kind = "world"
host = "laptop"
flags = ["--wait-monitor", "--pace", "20", "--deadline", "0.5"]
[[process]]
kind = "monitor"
host = "laptop"
{agents}"""


def events(log: Path, kind: str, subjects: set[str], after: str | None = None) -> list[dict[str, Any]]:
    """The log's events of a kind for some subjects (those after the last `after` event of them)."""
    records = read_jsonl(log)
    if after is not None:
        last = [n for n, r in enumerate(records) if r.get("event") == after and r.get("subject") in subjects]
        records = records[last[-1] + 1 :] if last else []
    return [r for r in records if r.get("event") == kind and r.get("subject") in subjects]


# peer: the slow set's (the default run keeps the routed robot cut off)
@pytest.mark.parametrize("mode", ["routed", pytest.param("peer", marks=pytest.mark.slow)])
def test_a_robot_cut_off_leaves_within_the_lease_and_rejoins_when_healed(
    procs: Procs, tmp_path: Path, swarm: str, machines: Machines, mode: str
) -> None:
    plan = tmp_path / "plan.toml"
    plan.write_text(plan_text(machines, swarm, mode))
    for host in HOSTS:
        argv = zswarm_cmd(
            "up", "--plan", str(plan), "--host", host, "--run-dir", str(tmp_path / host), "--quiet"
        )
        procs.start(host, ["ip", "netns", "exec", machines.ns(host), *argv])
    log = tmp_path / "laptop" / "monitor.jsonl"

    def alive_run(count: int, since: int, length: int) -> bool:
        tail = [r["alive"] for r in ticks(read_jsonl(log))[since:]][-length:]
        return len(tail) == length and tail == [count] * length

    wait_for(lambda: alive_run(6, 0, 20), 90, "20 ticks with all 6 agents, across the namespaces")
    cut = {"agent/4", "agent/5"}  # robot2's
    machines.cut("robot2", True)
    cut_at = time.monotonic()
    wait_for(lambda: len(events(log, "agent_leave", cut)) == 2, 10, "robot2's agents to leave")
    left_after = time.monotonic() - cut_at
    # Within the lease (Zenoh: 0.75-1.0 x the lease of the node that goes), plus
    # a tick's deadline and the monitor's record on the way.
    assert left_after <= LEASE_MS / 1000 + 1.5, f"the cut agents left only after {left_after:.1f} s"
    at = len(ticks(read_jsonl(log)))
    wait_for(lambda: alive_run(4, at, 20), 30, "20 ticks with the other 4 agents while robot2 is cut")
    machines.cut("robot2", False)
    wait_for(
        lambda: len(events(log, "agent_join", cut, after="agent_leave")) == 2, 30, "robot2's agents to rejoin"
    )
    at = len(ticks(read_jsonl(log)))
    wait_for(lambda: alive_run(6, at, 20), 30, "20 ticks with all 6 agents after the heal")
    tk = [r["t"] for r in ticks(read_jsonl(log))]
    assert tk == list(range(len(tk))), "a tick was lost or logged twice"
    leave = {r["subject"]: r["t"] for r in events(log, "agent_leave", cut)}
    join = {r["subject"]: r["t"] for r in events(log, "agent_join", cut, after="agent_leave")}
    assert leave.keys() == join.keys() == cut and all(join[a] > leave[a] for a in cut), (leave, join)
