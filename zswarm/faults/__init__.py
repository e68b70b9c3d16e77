"""Fault plans and fault reports: data and analysis, no processes (docs/faults.md).

* `plan`: fault plans (TOML), their validation, seeded targets, the chaos
  stream and what the simulator models of a plan
* `report`: `zswarm report`, a run's timeline and each fault's detection and recovery

Applying faults to the processes of a run is `zswarm.launch` (`inject`,
`netns`, `control`, `fault_command`).
"""
