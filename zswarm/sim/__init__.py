"""The simulator. Importing it adds the engine's kernel of agents updated
one after another (zswarm.sim.in_turn) to `engine.KERNELS`."""

from zswarm.sim import in_turn as _in_turn  # noqa: F401
