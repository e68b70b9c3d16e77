"""Seeds of whole runs: one distinct, reproducible seed per replicate of a grid point.

Every run of a sweep or an experiment gets its own seed, derived from a base
seed, the grid point and the replicate number, so no two replicates share
their random streams (`zswarm.core.rng` keys every stream by this seed;
docs/reproduction.md, "The grid").
"""

from __future__ import annotations

import hashlib
import json
from typing import Any


def derive_seed(base_seed: int, point: dict[str, Any], replicate: int) -> int:
    """A distinct, reproducible seed in [0, 2**63) for one replicate of one grid point.

    The point is hashed as canonical JSON (sorted keys), so the seed does not
    depend on the order the axes were given in.
    """
    text = json.dumps({"base": base_seed, "point": point, "rep": replicate}, sort_keys=True)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1
