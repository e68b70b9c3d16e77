"""Step 4's one-agent selection (one_agent.nearest_one: decide_one's and the
dashboard's) against the array rule (agents.neighbours), index for index.

Configurations come from seeded numpy Generators and take in what makes a
selection hard: exact ties (also at the k-th place), coincident agents, the
agent's own row repeated or absent, k above the candidates there are, and
distances that are infinite or NaN.
"""

from __future__ import annotations

import numpy as np
import pytest

from zswarm.core import agents as rules
from zswarm.core.one_agent import nearest_one


def config(seed: int) -> tuple[float, float, int, list[int], np.ndarray, int]:
    g = np.random.default_rng(seed)
    m = int(g.integers(0, 40))
    ids = np.sort(g.choice(200, size=m, replace=False)).astype(np.int64)
    layout = int(g.integers(4))
    if layout == 0:
        x = g.uniform(0.0, 25.0, (m, 2))
    elif layout == 1:  # a lattice: exact ties
        x = 10.0 + g.integers(0, 4, (m, 2)) * 0.5
    elif layout == 2:  # coincident agents
        base = g.uniform(0.0, 25.0, (max(1, m // 4), 2))
        x = base[g.integers(0, len(base), m)] if m else np.zeros((0, 2))
    else:  # far-out and not-a-number coordinates
        x = g.uniform(0.0, 25.0, (m, 2))
        if m:
            x[g.integers(0, m, 3)] = g.choice([np.nan, np.inf, 1e300], size=(3, 2))
    me = int(g.choice(ids)) if m and g.uniform() < 0.8 else 1000
    if m > 1 and g.uniform() < 0.2:  # the agent's own row twice
        q = int(np.searchsorted(ids, me)) if me in ids else 0
        ids = np.insert(ids, q, ids[q])
        x = np.insert(x, q, x[q], axis=0)
        me = int(ids[q])
    if me in ids and g.uniform() < 0.7:  # its own pose is its candidate's
        x0, x1 = x[int(np.searchsorted(ids, me))]
    else:
        x0, x1 = g.uniform(0.0, 25.0, 2)
    k = int(g.integers(1, len(ids) + 6))
    return float(x0), float(x1), me, ids.tolist(), x, k


@pytest.mark.parametrize("block", range(4))
def test_nearest_one_is_the_array_rule(block: int) -> None:
    for seed in range(1000 * block, 1000 * (block + 1)):
        x0, x1, me, ids, x, k = config(seed)
        with np.errstate(over="ignore", invalid="ignore"):  # inf - inf and 1e300**2, as in Python
            order, _ = rules.neighbours(np.array([[x0, x1]]), np.array([me]), x, np.array(ids), k)
        got = nearest_one(x0, x1, me, ids, x[:, 0].tolist(), x[:, 1].tolist(), k)
        assert got == order[0].tolist(), f"seed {seed}"
        assert all(type(j) is int for j in got)
