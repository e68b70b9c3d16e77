"""Reproduction of the paper: experiments, claims, plots, robots and the report.

`zswarm reproduce` (module `command`) runs the grid of `plan` through the
simulator's sweep runner, aggregates the results (`data`), judges each of
the paper's claims from them (`claims`), runs the robot experiment (`robots`),
draws the figures (`plots`, needs matplotlib) and writes REPRODUCTION.md
(`report`). The resilience experiment (`resilience`, `resilience_processes`)
and the robot experiment as processes (`robot_processes`) live here too.
Nothing here changes the strategy. docs/reproduction.md.
"""
