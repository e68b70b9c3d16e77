"""How many agent processes this machine can take (docs/scaling.md, "Memory").

This module owns the check `zswarm up` makes before it starts anything: the
agents it would start here against the bound MAX_AGENTS and against the
memory the system says is available, at AGENT_MIB each (an agent's resident
set, measured). `--skip-agent-check` leaves the check out.
"""

from __future__ import annotations

from pathlib import Path

from zswarm.params import ParamError

AGENT_MIB = 31.0  # an agent process's resident set at N <= 200 (docs/scaling.md), rounded up
MAX_AGENTS = 1000  # agent processes on one machine at most: past it, a plan of several hosts
MEMINFO = Path("/proc/meminfo")


def available_mib(meminfo: Path = MEMINFO) -> float | None:
    """The memory the system can give new processes without swapping
    (MemAvailable), or None where it does not say (not Linux)."""
    try:
        text = meminfo.read_text()
    except OSError:
        return None
    for line in text.splitlines():
        name, _, value = line.partition(":")
        if name == "MemAvailable" and value.split() and value.split()[0].isdigit():
            return int(value.split()[0]) / 1024.0  # kB
    return None


def check_agents(agents: int, available: float | None, source: str) -> None:
    """ParamError, naming `source` (what asks for them), the figures and the
    override, when `agents` processes exceed the bound or the memory
    available (MiB; None: unknown)."""
    override = "--skip-agent-check starts them anyway"
    if agents > MAX_AGENTS:
        raise ParamError(f"{source}: more than {MAX_AGENTS} agent processes on one machine (a launch file "
                         f"spreads them over hosts; {override}); nothing was started")  # fmt: skip
    need = agents * AGENT_MIB
    if available is not None and need > available:
        raise ParamError(f"{source}: {agents} agent processes need about {need:.0f} MiB "
                         f"({AGENT_MIB:g} MiB each) and this machine has {available:.0f} MiB available "
                         f"({override}); nothing was started")  # fmt: skip
