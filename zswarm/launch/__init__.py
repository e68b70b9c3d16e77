"""Starting a swarm: `zswarm up`, launch plans and supervision (docs/runtime.md, docs/deployment.md).

`plan` is a launch plan (read from a launch file, with its checks, and each
process's command line); `from_flags` makes one from `zswarm up`'s flags;
`start` runs one host's share of a plan, the one way processes are started;
`up` is ``zswarm up`` and `session` its own session beside the plan (events,
faults, `zswarm fault`); `node` applies a plan to a process started by hand
with ``--plan FILE``; `supervise` starts, restarts and stops the children by
pid; `capacity` checks the agents against the machine; `inject`, `netns`,
`control` and `fault_command` apply faults to a running swarm.
"""
