"""Per-step traces of short runs: agent positions and states, target positions.

Two formats, chosen by the file name: `.npz` (arrays x (T, N, 2), tracking
(T, N), y (T, J, 2), plus the parameters as JSON) for analysis, and JSON
Lines (one object per step) for reading by eye or by other tools. Each
record is the state after step t. docs/monitoring.md, "Video" draws them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from zswarm.core.state import initial_world
from zswarm.params import ParamError, Params
from zswarm.sim import engine, reference

MAX_TRACE_STEPS = 20_000


def write_trace(path: Path, params: Params) -> engine.Trace:
    if params.steps > MAX_TRACE_STEPS:
        raise ParamError(
            f"steps={params.steps} is too long for --trace: at most {MAX_TRACE_STEPS} (pass --steps)"
        )
    if params.strategy == "paper":
        tr = engine.run(initial_world(params), params, params.steps, record=True).trace
    else:  # any other strategy: the reference driver
        tr = reference.run(params, record=True).trace
    assert tr is not None
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        np.savez_compressed(
            path, x=tr.x, tracking=tr.tracking, y=tr.y, params=json.dumps(params.to_dict(), sort_keys=True)
        )
        return tr
    with path.open("w") as fh:
        fh.write(json.dumps({"params": params.to_dict()}, sort_keys=True) + "\n")
        for t in range(params.steps):
            rec = {
                "t": t + 1,
                "agents": [
                    [float(a), float(b), bool(s)] for (a, b), s in zip(tr.x[t], tr.tracking[t], strict=True)
                ],
                "targets": tr.y[t].tolist(),
            }
            fh.write(json.dumps(rec) + "\n")
    return tr
