"""Network faults made real: agents in their own Linux network namespaces.

This module owns the namespaces, veth links and `tc netem` shaping of one
run, and their removal: `Links.destroy` on the way out of `up`, and a
janitor process (`python -m zswarm.launch.netns janitor RUN`), started
before anything is created, that deletes them when its stdin closes, however
`up` dies. Names carry the run id, so only this run's are touched.
docs/faults.md, "Network faults".
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass

BASE = ipaddress.IPv4Network("10.213.0.0/16")
BLOCKS = BASE.num_addresses // 4  # /30 blocks


class NetnsError(RuntimeError):
    """Network namespaces cannot be made here; the message says why."""


def unavailable() -> str | None:
    """Why namespaces cannot be made on this machine, or None if they can."""
    if not sys.platform.startswith("linux"):
        return "network faults need Linux network namespaces"
    if os.geteuid() != 0:
        return "network faults need root (network namespaces, veth links and tc netem)"
    missing = [tool for tool in ("ip", "tc") if shutil.which(tool) is None]
    if missing:
        tools = " and ".join(missing)
        return f"network faults need iproute2 ({tools} not found: apt-get install -y iproute2)"
    return None


NO_NETEM = (
    "this kernel has no netem (CONFIG_NET_SCH_NETEM, module sch_netem): delay and loss cannot be made"
    " here; partitions can"
)


def _run(argv: list[str], check: bool = True) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(argv, capture_output=True, text=True, timeout=15, stdin=subprocess.DEVNULL)
    if check and done.returncode != 0:
        raise NetnsError(f"{' '.join(argv)} failed: {done.stderr.strip() or done.returncode}")
    return done


def _used_addresses() -> set[str]:
    out = _run(["ip", "-o", "-4", "addr", "show"], check=False).stdout
    return {word.split("/")[0] for line in out.splitlines() for word in line.split()[3:4]}


@dataclass
class Shape:
    """What netem does to one agent's link, both ways."""

    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss_pct: float = 0.0
    partitioned: bool = False

    def netem(self) -> list[str]:
        """The netem arguments, or [] when the link is left as it is."""
        args: list[str] = []
        if self.delay_ms > 0:
            args += ["delay", f"{self.delay_ms:g}ms"]
            if self.jitter_ms > 0:
                args.append(f"{self.jitter_ms:g}ms")
        if self.loss_pct > 0:
            args += ["loss", f"{self.loss_pct:g}%"]
        return args


@dataclass(frozen=True)
class Namespaces:
    """The names and addresses of one run's namespaces (no I/O): agent i's
    namespace, its veth pair's ends and their /30, `first_block` blocks of
    10.213.0.0/16 in (`free_block` finds a free run of them)."""

    run_id: str
    ids: tuple[int, ...]
    first_block: int = 0

    def ns(self, i: int) -> str:
        return f"zs-{self.run_id}-{i}"

    def host_if(self, i: int) -> str:
        return f"zs{self.run_id}h{i}"

    def ns_if(self, i: int) -> str:
        return f"zs{self.run_id}n{i}"

    def block(self, i: int) -> tuple[str, str]:
        """Agent i's /30: the host end's address and the agent's."""
        block = (self.first_block + self.ids.index(i)) % BLOCKS
        base = int(BASE.network_address) + 4 * block
        return str(ipaddress.IPv4Address(base + 1)), str(ipaddress.IPv4Address(base + 2))

    def host_address(self, i: int) -> str:
        return self.block(i)[0]

    def prefix(self, i: int) -> tuple[str, ...]:
        """The command prefix that runs a program in agent i's namespace."""
        return ("ip", "netns", "exec", self.ns(i))


def free_block(ids: list[int]) -> int:
    """The first block of a run of free /30 blocks for these agents (another
    run's links keep theirs); NetnsError when none is left."""
    used = _used_addresses()
    first = 0
    while any(a in used for i in ids for a in Namespaces("", tuple(sorted(ids)), first).block(i)):
        first += len(ids)
        if first >= BLOCKS:
            raise NetnsError("no free /30 blocks left in 10.213.0.0/16")
    return first


class Links:
    """The namespaces and veth links of one run's agents, made and shaped."""

    def __init__(self, spaces: Namespaces) -> None:
        self.spaces = spaces
        self.ids = sorted(spaces.ids)
        self.shapes: dict[int, Shape] = {i: Shape() for i in self.ids}
        self.made: list[int] = []
        self.netem = False  # whether tc can add netem here (tried by `create`)

    def ns(self, i: int) -> str:
        return self.spaces.ns(i)

    def host_if(self, i: int) -> str:
        return self.spaces.host_if(i)

    def ns_if(self, i: int) -> str:
        return self.spaces.ns_if(i)

    def host_address(self, i: int) -> str:
        return self.spaces.host_address(i)

    def create(self) -> None:
        """Make every namespace and link at the addresses planned; NetnsError
        (after removing what was made) if one fails."""
        reason = unavailable()
        if reason:
            raise NetnsError(reason)
        used = _used_addresses()
        taken = sorted({a for i in self.ids for a in self.spaces.block(i)} & used)
        if taken:
            raise NetnsError(f"{taken[0]} is in use since the run was planned (another run?); start again")
        try:
            for i in self.ids:
                self._create_one(i)
        except NetnsError:
            self.destroy()
            raise
        if self.ids:
            dev = self.host_if(self.ids[0])
            probe = _run(["tc", "qdisc", "add", "dev", dev, "root", "netem", "delay", "1ms"], check=False)
            self.netem = probe.returncode == 0
            _run(["tc", "qdisc", "del", "dev", dev, "root"], check=False)

    def _create_one(self, i: int) -> None:
        ns, h, n = self.ns(i), self.host_if(i), self.ns_if(i)
        host, agent = self.spaces.block(i)
        _run(["ip", "netns", "add", ns])
        self.made.append(i)
        _run(["ip", "link", "add", h, "type", "veth", "peer", "name", n])
        _run(["ip", "link", "set", n, "netns", ns])
        _run(["ip", "addr", "add", f"{host}/30", "dev", h])
        _run(["ip", "link", "set", h, "up"])
        _run(["ip", "-n", ns, "addr", "add", f"{agent}/30", "dev", n])
        _run(["ip", "-n", ns, "link", "set", n, "up"])
        _run(["ip", "-n", ns, "link", "set", "lo", "up"])

    def has(self, i: int) -> bool:
        return i in self.made

    def shape(self, i: int, shape: Shape) -> None:
        """Give agent i's link this shape (netem both ways, the link down while
        partitioned), replacing the one it had; NetnsError says why it cannot."""
        if not self.has(i):
            raise NetnsError(f"agent {i} has no network namespace (start up with --netns all)")
        args = shape.netem()
        if args and not self.netem:
            raise NetnsError(NO_NETEM)
        old = self.shapes[i]
        if args or old.netem():
            for where, dev in ((["tc"], self.host_if(i)), (["tc", "-n", self.ns(i)], self.ns_if(i))):
                if args:
                    _run([*where, "qdisc", "replace", "dev", dev, "root", "netem", *args])
                else:
                    _run([*where, "qdisc", "del", "dev", dev, "root"], check=False)
        if shape.partitioned != old.partitioned:
            _run(["ip", "link", "set", self.host_if(i), "down" if shape.partitioned else "up"])
        self.shapes[i] = shape

    def destroy(self) -> None:
        """Delete every namespace made (their veth pairs go with them)."""
        for i in self.made:
            _run(["ip", "netns", "del", self.ns(i)], check=False)
            _run(["ip", "link", "del", self.host_if(i)], check=False)
        self.made = []


def remove_run(run_id: str) -> None:
    """Delete whatever namespaces and host links carry this run's id."""
    names = _run(["ip", "netns", "list"], check=False).stdout.split()
    for name in names:
        if name.startswith(f"zs-{run_id}-"):
            _run(["ip", "netns", "del", name], check=False)
    links = _run(["ip", "-o", "link", "show"], check=False).stdout
    for line in links.splitlines():
        parts = line.split(":")
        if len(parts) > 1 and parts[1].strip().split("@")[0].startswith(f"zs{run_id}h"):
            _run(["ip", "link", "del", parts[1].strip().split("@")[0]], check=False)


def start_janitor(run_id: str, tag: str) -> subprocess.Popen[bytes]:
    """A process that removes the run's namespaces once `up` (its stdin's writer) is gone.

    `tag` (the swarm id) is on its command line so that the run's processes
    can be found by it.
    """
    from zswarm.launch.supervise import child_env

    return subprocess.Popen(
        [sys.executable, "-P", "-m", "zswarm.launch.netns", "janitor", run_id, tag], env=child_env(),
        stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        process_group=0,  # a terminal's Ctrl-C goes to `up`, not here
    )  # fmt: skip


def _leave(signum: int, frame: object) -> None:
    raise InterruptedError


def janitor(run_id: str) -> int:
    # A signal only ends the wait: the cleanup runs however the wait ends.
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _leave)
    try:
        with contextlib.suppress(OSError):
            while os.read(0, 4096):
                pass
    finally:
        remove_run(run_id)
    return 0


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "janitor":
        sys.exit(janitor(sys.argv[2]))
    sys.exit("usage: python -m zswarm.launch.netns janitor RUN_ID [TAG]")
