"""Constants shared by the array rules and the one-agent rules, without numpy.

They live apart from `state` and `agents` (which re-export them) so that an
agent process, stepping one agent in plain floats (`one_agent`), never
loads numpy (docs/development.md, "Layout").
"""

# The time of a memory slot that holds nothing: `NONE + M` cannot overflow
# and is always in the past, so "valid at t" is simply `t <= stamp + M`.
NONE = -(2**62)

# Below this distance a pair's repulsion stops growing and fades linearly to
# zero at r = 0 (coincident agents have no direction to push apart in), so
# every term stays finite: (alpha / R_FLOOR)**d is far below float overflow
# for every allowed alpha and d.
R_FLOOR = 1e-3

# The world clips only clearly excessive commanded speeds (`agents.clip_commands`):
# rescaling a velocity the agent already limited to v_a would change its
# last bit, and parity with the simulator is exact.
SPEED_TOLERANCE = 1e-9
