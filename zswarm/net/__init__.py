"""The distributed runtime: every agent its own process, over Zenoh.

Modules, one job each: `transport`, `zenoh_transport` and `zconfig` (the
network), `lifecycle` (a process's life), `reactor` (the reading model),
`split`, `agent_step`, `gather` and `counters` (the step and its states),
each process's pure logic (`*_logic`) and thin driver (`*_node`), `router`,
`pilot` (hardware mode), and `memory_swarm` and `hardware_swarm` (every
process in one Python process). The strategy stays in `zswarm.core`, the
wire in `zswarm.wire`, starting a swarm in `zswarm.launch`. docs/runtime.md
explains how they fit; docs/development.md, "Layout".
"""
