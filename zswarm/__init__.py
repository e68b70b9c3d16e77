"""zswarm: decentralised swarms that search for and track fast, evasive targets.

The public API, importable from the top level: `Params`, `ParamError`,
`run_one`, `RunResult`, `NUMERICS_VERSION`, and the transport seam
(`Transport`, `TransportFactory`, `QoS`, `Publisher`, `Closeable`);
`zswarm.testing` holds the in-memory bus and swarm, a fake clock and message
builders (docs/api.md). Names are loaded on first use, so `import zswarm`
costs nothing: an agent process never imports the simulator's compiler.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from zswarm.version import __version__

_PUBLIC = {
    "Params": "zswarm.params",
    "ParamError": "zswarm.params",
    "run_one": "zswarm.sim.runner",
    "RunResult": "zswarm.sim.runner",
    "NUMERICS_VERSION": "zswarm.core",
    "Transport": "zswarm.net.transport",
    "TransportFactory": "zswarm.net.transport",
    "QoS": "zswarm.net.transport",
    "Publisher": "zswarm.net.transport",
    "Closeable": "zswarm.net.transport",
}

__all__ = [
    "NUMERICS_VERSION",
    "Closeable",
    "ParamError",
    "Params",
    "Publisher",
    "QoS",
    "RunResult",
    "Transport",
    "TransportFactory",
    "__version__",
    "run_one",
]

if TYPE_CHECKING:
    from zswarm.core import NUMERICS_VERSION
    from zswarm.net.transport import Closeable, Publisher, QoS, Transport, TransportFactory
    from zswarm.params import ParamError, Params
    from zswarm.sim.runner import RunResult, run_one


def __getattr__(name: str) -> Any:
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'zswarm' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
