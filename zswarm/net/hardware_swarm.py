"""A whole swarm in hardware mode in one Python process: the in-memory
swarm (`zswarm.net.memory_swarm`) with a virtual-target world and agents
that drive their own simulated bodies.

This module owns nothing but that wiring: the world and the agents are
the processes' real logic, wiring and reactor, over the in-memory bus, with
the fake clock. It shows that hardware mode with holonomic bodies is the
simulated mode, and with diff-drive bodies the in-process robot experiment
(tests/unit/test_body.py; docs/hardware.md, "One tick in hardware mode").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from zswarm.body import Body, make_body
from zswarm.body.diffdrive import DriveSpec
from zswarm.net import checkpoint
from zswarm.net.agent_logic import AgentLogic
from zswarm.net.agent_node import AgentWiring
from zswarm.net.memory_swarm import Lines, MemorySwarm, Process
from zswarm.net.pilot import Pilot
from zswarm.net.world_logic import WorldLogic
from zswarm.net.world_node import wire_world


@dataclass
class HardwareMemorySwarm(MemorySwarm):
    body: str = "holonomic"  # a simulated body: holonomic or diffdrive (zswarm.body.make_body)
    spec: DriveSpec = field(default_factory=DriveSpec)
    targets_at: Sequence[tuple[float, float]] | None = None
    stale_s: float = 1.0

    def __post_init__(self) -> None:
        self.bodies: dict[int, Body] = {}
        self.pilots: dict[int, Pilot] = {}
        super().__post_init__()

    def start_world(self, resume: checkpoint.Checkpoint | None = None) -> None:
        self.world = WorldLogic(
            self.params, self.keys, self.clock.now, rate=self.rate, deadline=self.deadline,
            wait_monitor=True, checkpoints=self.checkpoints,
            fingerprint=checkpoint.fingerprint(self.params, self.swarm), resume=resume,
            hardware=True, targets_at=self.targets_at,
        )  # fmt: skip
        t, log = self.bus.transport(), Lines()
        r = wire_world(self.world, t, log, self.clock, checkpoint_file=self.saved)
        self.processes["world"] = Process("world", r, t, log)

    def start_agent(self, i: int) -> None:
        body = self.bodies[i] = make_body(self.body, i, self.params, self.spec)
        now = self.clock.now
        pilot = self.pilots[i] = Pilot(
            i, self.params, self.keys, body, now, tick_hz=self.spec.tick_hz, stale_s=self.stale_s
        )
        logic = self.agents[i] = AgentLogic(i, self.params, self.keys, now, use_hub=self.hub, pilot=pilot)
        t, log = self.bus.transport(), Lines()
        wiring = AgentWiring(logic, t, log, self.clock)
        self.processes[f"agent{i}"] = Process(f"agent{i}", wiring.reactor, t, log, wiring.maintain)
