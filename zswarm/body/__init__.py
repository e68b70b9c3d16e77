"""An agent's body: what it drives in hardware mode.

This package owns the interface between an agent's strategy and the thing
that moves: a `Body` reports where it is (``pose(now)``) and takes velocity
commands (``command(vx, vy, now)``, ``stop()``). Bodies here: `holonomic`,
`diffdrive`, `ros2`; any other is a plug-in (`plugin`). `plugin.make` builds
the body an agent's `--body` flag names (`make_body` the simulated ones);
the safety rules around it are in `safety` and `zswarm.net.pilot`.
docs/hardware.md, "The body interface" and "Bodies".
"""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from zswarm.params import Params

from zswarm.body.base import Body as Body
from zswarm.body.base import Localisation as Localisation
from zswarm.body.plugin import BUILTIN

BODIES = tuple(BUILTIN)  # the kinds zswarm ships


def start_of(agent_id: int, params: Params) -> tuple[float, float]:
    """Where the simulator starts agent `agent_id` (`initial_world`)."""
    from zswarm.core.state import initial_world  # numpy: only for an agent with a body

    x = initial_world(params).agents.x[agent_id]
    return float(x[0]), float(x[1])


def make_body(kind: str, agent_id: int, params: Params, spec: object | None = None) -> Body:
    """The simulated body `kind` of agent `agent_id`, where the simulator would start it;
    `spec` is a diff-drive body's `DriveSpec` (default: the sourced figures; a holonomic
    body has none and ignores it).

    The bodies are imported here, when one is made: this package's interface
    loads no numpy, so an agent without a body does not either.
    """
    from zswarm.body import plugin
    from zswarm.body.diffdrive import DriveSpec

    if kind not in ("holonomic", "diffdrive"):
        raise ValueError(f"body {kind!r} is none of the simulated bodies holonomic, diffdrive")
    if spec is not None and not isinstance(spec, DriveSpec):
        raise TypeError(f"a diff-drive body's spec is a DriveSpec, not {type(spec).__name__}")
    config = asdict(spec) if kind == "diffdrive" and spec is not None else {}
    setup = plugin.BodySetup(agent_id, params, start_of(agent_id, params), config, f"{kind} body")
    return plugin.make(kind, setup)
