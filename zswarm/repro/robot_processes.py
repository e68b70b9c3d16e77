"""The paper's robot experiment as processes in hardware mode, from a launch file.

This module owns running the experiment of `zswarm.repro.robots` with every
robot's brain in its own process: one router, and for every run a monitor,
the world as a virtual-target server and six agents with simulated
diff-drive bodies, each run a launch plan (`zswarm.launch.plan`) started by
`zswarm.launch.start`. The experiment's file has three tables:
`[experiment]` (runs, base_seed), `[setup]` (fields of `RobotSetup`) and
`[processes]` (router endpoint, the world's deadline, the agents' stale
limit and geofence, the start timeout). docs/hardware.md, "The robot
experiment as processes".
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from zswarm.core.state import initial_world
from zswarm.launch import supervise
from zswarm.launch.plan import LOCAL, Process
from zswarm.launch.plan import Plan as LaunchPlan
from zswarm.launch.start import Launch as Run
from zswarm.launch.start import Options, Silent
from zswarm.net.zconfig import DEFAULT_LEASE_MS
from zswarm.params import ParamError, Params
from zswarm.repro import robots
from zswarm.repro.stats import paired_t_test, welch_t_test

PROCESS_DEFAULTS: dict[str, Any] = {
    "router": "tcp/127.0.0.1:0",
    "deadline": 2.0,
    "stale_s": 5.0,
    "geofence": 0.0,
    "start_timeout": 60.0,
}


@dataclass(frozen=True)
class Plan:
    setup: robots.RobotSetup
    base_seed: int
    processes: dict[str, Any]


def load_plan(
    path: Path, runs: int | None = None, duration_s: float | None = None, base_seed: int | None = None
) -> Plan:
    """The launch file, checked; `runs`, `duration_s` and `base_seed` override it."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ParamError(f"--plan {path}: {exc}") from None
    unknown = sorted(set(data) - {"experiment", "setup", "processes"})
    if unknown:
        raise ParamError(f"--plan {path}: unknown table(s) {', '.join(unknown)}")
    exp = dict(data.get("experiment", {}))
    setup_fields = {f.name for f in fields(robots.RobotSetup)}
    given = dict(data.get("setup", {}))
    for where, table, known in [
        ("[experiment]", exp, {"runs", "base_seed"}),
        ("[setup]", given, setup_fields - {"runs"}),
        ("[processes]", data.get("processes", {}), set(PROCESS_DEFAULTS)),
    ]:
        bad = sorted(set(table) - known)
        if bad:
            raise ParamError(f"--plan {path}: unknown field(s) in {where}: {', '.join(bad)}")
    given["runs"] = runs if runs is not None else exp.get("runs", robots.RUNS)
    if isinstance(given.get("options"), dict):  # a TOML table of strategy options
        given["options"] = tuple(sorted(given["options"].items()))
    if duration_s is not None:
        given["duration_s"] = duration_s
    try:
        setup = robots.RobotSetup(**given)
    except TypeError as exc:
        raise ParamError(f"--plan {path}: [setup] {exc}") from None
    base_seed = base_seed if base_seed is not None else exp.get("base_seed", 0)
    if type(base_seed) is not int:
        raise ParamError(f"--plan {path}: base_seed={base_seed!r} is not an integer")
    return Plan(setup, base_seed, {**PROCESS_DEFAULTS, **data.get("processes", {})})


def body_toml(setup: robots.RobotSetup) -> str:
    spec = setup.drive_spec()
    lines = ["# The diff-drive body of every agent of this run (zswarm agent --body-config)."]
    lines += [f"{f.name} = {getattr(spec, f.name)!r}" for f in fields(spec)]
    return "\n".join(lines) + "\n"


def _local_plan(name: str, params: Params, connect: str | None = None) -> LaunchPlan:
    return LaunchPlan(source="zswarm robots", swarm=name, mode="routed", lease_ms=DEFAULT_LEASE_MS,
                      params=params, params_file=None, params_table={}, hosts={LOCAL.name: LOCAL},
                      connect=connect)  # fmt: skip


def _options(run_dir: Path) -> Options:
    """The experiment supervises nothing: a process that dies ends its run."""
    return Options(run_dir, restart="never", restart_agents="never", max_restarts=0, quiet=True)


class Launch:
    """The experiment's processes: one router, and each run's world, monitor and agents."""

    def __init__(self, plan: Plan, run_dir: Path) -> None:
        self.plan, self.run_dir = plan, run_dir
        endpoint = str(plan.processes["router"])
        if endpoint.endswith(":0"):
            endpoint = endpoint[:-1] + str(supervise.free_loopback_port())
        self.endpoint = endpoint
        router = _local_plan("robots", Params())
        router.processes.append(Process("router", "router", LOCAL.name, listen=(endpoint,)))
        self.router = Run(router, LOCAL.name, _options(run_dir))
        try:
            self.router.start(Silent())
        except BaseException:
            self.router.stop()
            raise

    def run_plan(self, memory: bool, index: int) -> tuple[Run, int]:
        """One run's launch (its world, monitor and agents, through this
        experiment's router) and its seed."""
        setup, pr = self.plan.setup, self.plan.processes
        seed = robots.robot_seed(self.plan.base_seed, index)  # paired: the same in both conditions
        params = setup.params(memory, seed)
        name = f"{'memory' if memory else 'nomemory'}-{index}"
        here = self.run_dir / name
        body = here / "body.toml"
        plan = _local_plan(name, params, connect=self.endpoint)
        plan.params_file, plan.files = here / "params.toml", ((body, body_toml(setup)),)
        y0 = robots.target_start(setup, params, initial_world(params).agents.x)
        world = ("--hardware", "--target-at", f"{float(y0[0])!r},{float(y0[1])!r}", "--wait-monitor",
                 "--deadline", str(pr["deadline"]), "--start-timeout", str(pr["start_timeout"]))  # fmt: skip
        agent = ("--body", "diffdrive", "--body-config", str(body), "--stale-s", str(pr["stale_s"]),
                 "--geofence", str(pr["geofence"]))  # fmt: skip
        host, n = LOCAL.name, params.n_agents
        plan.processes += [Process("monitor", "monitor", host), Process("world", "world", host, world)]
        plan.processes += [Process(f"agent{i}", "agent", host, agent, agent_id=i) for i in range(n)]
        return Run(plan, host, _options(here)), seed

    def run(self, memory: bool, index: int) -> robots.RobotRun:
        """One run of the experiment as processes; its Xi and Theta as the world counted them."""
        launch, seed = self.run_plan(memory, index)
        pr, steps = self.plan.processes, launch.plan.params.steps
        launch.check()
        launch.write_files()
        try:
            launch.start(Silent())
            launch.wait(Silent(), float(pr["start_timeout"]) + steps * float(pr["deadline"]) + 30.0)
        except RuntimeError as exc:
            raise RuntimeError(f"run {launch.plan.swarm}: {exc}") from None
        finally:
            launch.stop()
        s = json.loads((launch.run_dir / "summary.json").read_text())
        first, after = first_contact(launch.run_dir / "monitor.jsonl", steps)
        return robots.RobotRun(memory=memory, seed=seed, tracking=s["xi"], engagement=s["theta"],
                               target_speed=math.nan, robot_speed=math.nan, first_contact=first,
                               covered_after=after)  # fmt: skip

    def close(self) -> None:
        self.router.stop()


def first_contact(monitor_log: Path, steps: int) -> tuple[int, float]:
    """The first tick the target was covered (-1: never) and the fraction of
    the ticks from then on that it was, from the monitor's tick records (the
    coverage the world counted), as `robots.run_robots` reports them."""
    covered: dict[int, bool] = {}
    for line in monitor_log.read_text().splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if isinstance(rec, dict) and "event" not in rec and "coverage" in rec and "t" in rec:
            covered[int(rec["t"])] = any(rec["coverage"])
    first = min((t for t, hit in covered.items() if hit), default=-1)
    if first < 0:
        return -1, math.nan
    return first, sum(covered[t] for t in range(first, steps) if t in covered) / (steps - first)


def experiment(plan: Plan, run_dir: Path, say: Any = print) -> robots.RobotExperiment:
    start = time.perf_counter()
    launch = Launch(plan, run_dir)
    try:
        runs: dict[bool, list[robots.RobotRun]] = {}
        for mem in (True, False):
            runs[mem] = []
            for i in range(plan.setup.runs):
                r = launch.run(mem, i)
                cond = "with" if mem else "without"
                say(f"  {cond} memory, run {i} (seed {r.seed}): Xi = {100 * r.tracking:.1f} %")
                runs[mem].append(r)
    finally:
        launch.close()
    out = robots.RobotExperiment(plan.setup, runs[True], runs[False], None, 0.0)
    if plan.setup.runs >= 2:
        w, o = out.percent(True), out.percent(False)
        out = replace(out, welch=welch_t_test(w, o), paired=paired_t_test(w, o))
    return replace(out, wall_s=time.perf_counter() - start)


def comparison(processes: robots.RobotExperiment, base_seed: int) -> tuple[list[str], bool]:
    """Each run as processes beside the same run in process; whether all are equal."""
    lines = [
        "memory  run  seed                  Xi processes  Xi in-process  Theta processes  Theta in-process"
    ]
    same = True
    for mem in (True, False):
        for i, r in enumerate(processes.with_memory if mem else processes.without_memory):
            ref = robots.run_robots(processes.setup, mem, r.seed)
            same = same and (ref.tracking, ref.engagement) == (r.tracking, r.engagement)
            lines.append(
                f"{'yes' if mem else 'no':<6}  {i:>3}  {r.seed:<20}  {100 * r.tracking:>12.2f}  "
                f"{100 * ref.tracking:>13.2f}  {r.engagement:>15.4f}  {ref.engagement:>16.4f}"
            )
    return lines, same


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plan", required=True, metavar="FILE", help="the launch file (TOML)")
    parser.add_argument("--runs", type=int, help="runs per condition (overrides the plan)")
    parser.add_argument("--duration-s", type=float, help="seconds of each run (overrides the plan)")
    parser.add_argument("--base-seed", type=int, help="the runs' seeds derive from it (overrides the plan)")
    parser.add_argument(
        "--run-dir", metavar="DIR", help="where each run's files go (default runs/robots-<time>)"
    )
    parser.add_argument(
        "--compare", action="store_true", help="also run the in-process experiment, run for run"
    )


def run(args: argparse.Namespace) -> int:
    plan = load_plan(Path(args.plan), args.runs, args.duration_s, args.base_seed)
    run_dir = Path(args.run_dir or f"runs/robots-{time.strftime('%Y%m%d-%H%M%S')}")
    run_dir.mkdir(parents=True, exist_ok=True)
    s = plan.setup
    print(
        f"robot experiment as processes: {s.runs} runs with and {s.runs} without memory, {s.n_robots} "
        f"agents with diff-drive bodies, {s.ticks(s.duration_s)} ticks each; files in {run_dir}"
    )
    exp = experiment(plan, run_dir)
    print(robots.summary_line(exp))
    print(f"wall time {exp.wall_s:.0f} s")
    (run_dir / "table.json").write_text(json.dumps({
        "with_memory": exp.percent(True), "without_memory": exp.percent(False),
        "seeds": [r.seed for r in exp.with_memory + exp.without_memory],
        "welch_p": exp.welch.p if exp.welch else None, "paired_p": exp.paired.p if exp.paired else None,
        "setup": s.to_dict(), "base_seed": plan.base_seed,
    }, indent=1) + "\n")  # fmt: skip
    if args.compare:
        lines, same = comparison(exp, plan.base_seed)
        print("\n".join(lines))
        print(
            "every run equals the in-process experiment's"
            if same
            else "some runs differ from the in-process ones"
        )
        return 0 if same else 1
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="zswarm robots", description="the robot experiment as processes")
    configure(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except ParamError as exc:
        parser.exit(2, f"zswarm robots: error: {exc}\n")


if __name__ == "__main__":
    sys.exit(main())
