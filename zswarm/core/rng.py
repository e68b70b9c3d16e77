"""Counter-based random numbers: one stream per (seed, purpose, entity).

A draw is a pure function of (seed, purpose, entity id, step), so agent i
draws the same r at step t in the simulator, the fast engine and its own
process, with no stream position to keep in sync, and nothing touches a
global random state; `zswarm.sim.engine` carries a scalar copy of `mix64`
(a test keeps the two equal). The mixer is SplitMix64's finaliser (Steele,
Lea & Flood 2014) chained over the key words, in the style of Random123
(Salmon et al. 2011); a 53-bit mantissa gives U[0, 1). docs/strategy.md,
"Choices where the strategy text is silent".
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

# numpy is imported by the array functions only: an agent process draws with
# `uniform_one` alone and so never loads numpy (docs/scaling.md, "Memory").

MASK64 = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15
MUL1 = 0xBF58476D1CE4E5B9
MUL2 = 0x94D049BB133111EB

# Purposes: each names one independent family of streams.
AGENT_R = 1  # the PSO scalar r of agent i at step t
AGENT_INIT_X = 2
AGENT_INIT_Y = 3
TARGET_INIT_X = 4
TARGET_INIT_Y = 5
TARGET_INIT_HEADING = 6
WAYPOINT_X = 7
WAYPOINT_Y = 8
# A strategy's own draws (`zswarm.core.strategy.View.uniform`): draw j of
# agent i at step t is purpose STRATEGY + j, far above the paper's purposes.
STRATEGY = 1 << 20
STRATEGY_DRAWS = 1 << 16  # j in [0, STRATEGY_DRAWS)


def _mix64(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    import numpy as np

    # uint64 array arithmetic wraps modulo 2**64 without warnings (scalars warn),
    # which is why every input is made an array first.
    z = (z ^ (z >> np.uint64(30))) * np.uint64(MUL1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(MUL2)
    return z ^ (z >> np.uint64(31))


def stream_key(seed: int, purpose: int) -> int:
    """The 64-bit key of a purpose's family of streams for one seed."""
    import numpy as np

    z = np.array([(seed * GOLDEN + purpose) & MASK64], dtype=np.uint64)
    return int(_mix64(_mix64(z))[0])


def uniform(seed: int, purpose: int, entity: ArrayLike, counter: ArrayLike) -> NDArray[np.float64]:
    """U[0, 1) draws for each (entity, counter) pair, broadcast together."""
    import numpy as np

    key = np.uint64(stream_key(seed, purpose))
    ent = np.asarray(entity, dtype=np.int64).astype(np.uint64)
    cnt = np.asarray(counter, dtype=np.int64).astype(np.uint64)
    ent, cnt = np.broadcast_arrays(np.atleast_1d(ent), np.atleast_1d(cnt))
    z = _mix64(key ^ (ent * np.uint64(GOLDEN)))
    z = _mix64(z + cnt * np.uint64(GOLDEN))
    out: NDArray[np.float64] = (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
    return out


@functools.lru_cache(maxsize=4096)
def _entity_state(seed: int, purpose: int, entity: int) -> int:
    """The state of `uniform_one` before its counter: fixed for one agent's stream."""
    # _mix64 written out three times (a loop costs half as much again): two
    # rounds give stream_key, one follows folding in the entity, as in `uniform`.
    z = (seed * GOLDEN + purpose) & MASK64
    z = (z ^ (z >> 30)) * MUL1 & MASK64
    z = (z ^ (z >> 27)) * MUL2 & MASK64
    z ^= z >> 31
    z = (z ^ (z >> 30)) * MUL1 & MASK64
    z = (z ^ (z >> 27)) * MUL2 & MASK64
    z ^= z >> 31
    z ^= entity * GOLDEN & MASK64
    z = (z ^ (z >> 30)) * MUL1 & MASK64
    z = (z ^ (z >> 27)) * MUL2 & MASK64
    z ^= z >> 31
    return z


def uniform_one(seed: int, purpose: int, entity: int, counter: int) -> float:
    """`uniform` for one (entity, counter) pair in plain Python ints: the same bits.

    For a caller that needs one draw per call (an agent process stepping one
    agent), where numpy's per-call overhead dominates. `& MASK64` after every
    product and sum is the uint64 wrap-around of the array version, and
    `entity * GOLDEN & MASK64` equals the wrapped product of the entity's
    two's-complement uint64 with GOLDEN, so negative ids and counters agree too.
    Everything before the counter is the same at every tick of an agent, so
    it is computed once (`_entity_state`).
    """
    z = (_entity_state(seed, purpose, entity) + counter * GOLDEN) & MASK64
    z = (z ^ (z >> 30)) * MUL1 & MASK64
    z = (z ^ (z >> 27)) * MUL2 & MASK64
    z ^= z >> 31
    return (z >> 11) * (1.0 / 9007199254740992.0)
