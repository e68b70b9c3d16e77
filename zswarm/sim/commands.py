"""`zswarm sim` and `zswarm sweep`: thin command-line drivers of the simulator."""

from __future__ import annotations

import argparse
import json
import sys
from contextlib import closing
from pathlib import Path

from zswarm.faults import plan as plans
from zswarm.params import ParamError, add_param_arguments, params_from_args
from zswarm.sim import executors
from zswarm.sim import sweep as sweeping
from zswarm.sim.engine import NEIGHBOUR_SEARCHES
from zswarm.sim.runner import SimFaults, run_one
from zswarm.sim.trace import MAX_TRACE_STEPS, write_trace

# What `zswarm sim` says stepped a run (RunResult.engine).
ENGINES = {
    "numba": "the numba engine",
    "reference": "the reference driver: one Python call per agent per step, slower than the engine",
}


class sim:
    @staticmethod
    def configure(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--json", action="store_true", help="print a machine-readable result")
        parser.add_argument(
            "--trace",
            metavar="FILE",
            help=f"write per-step agent positions, states and targets (.jsonl or .npz; "
            f"at most {MAX_TRACE_STEPS} steps)",
        )
        parser.add_argument(
            "--neighbour-search",
            choices=NEIGHBOUR_SEARCHES,
            default="auto",
            help="step 4 by a grid of cells or all N^2 distances (default: by N); "
            "the result is the same, only the speed differs",
        )
        parser.add_argument(
            "--faults",
            metavar="FILE",
            help="a fault plan (docs/faults.md): its agents' kills, stops, freezes and restarts as agents "
            "absent from ticks; faults on services, delay and loss are listed as ignored",
        )
        parser.add_argument(
            "--tick-s",
            type=float,
            metavar="SECONDS",
            help="with --faults: the length of a tick, to turn the plan's times in seconds into ticks",
        )
        add_param_arguments(parser)

    @staticmethod
    def run(args: argparse.Namespace) -> int:
        params = params_from_args(args)
        faults = None
        if args.faults:
            faults = SimFaults.of_plan(plans.load(args.faults), params, args.tick_s)
            for what in faults.ignored:
                print(f"ignored by the simulator: {what}", file=sys.stderr)
        elif args.tick_s is not None:
            raise ParamError("--tick-s converts a fault plan's times: it needs --faults FILE")
        if args.trace and faults is not None:
            raise ParamError("--trace with --faults is not supported: trace the run without faults")
        if args.trace:
            write_trace(Path(args.trace), params)
            if not args.json:
                print(f"trace of {params.steps} steps written to {args.trace}", file=sys.stderr)

        def show(done: int, total: int) -> None:
            if sys.stderr.isatty():
                sys.stderr.write(f"\rstep {done}/{total}")
                sys.stderr.flush()

        result = run_one(params, progress=None if args.json else show, neighbour_search=args.neighbour_search,
                        faults=faults)  # fmt: skip
        if sys.stderr.isatty() and not args.json:
            sys.stderr.write("\n")
        if args.json:
            print(json.dumps(result.to_dict(), sort_keys=True))
        else:
            print(f"strategy                  = {params.strategy} ({ENGINES[result.engine]})")
            print(f"Xi (tracking performance) = {result.xi:.4f}")
            print(f"Theta (engagement ratio)  = {result.theta:.4f}")
            print(f"wall time                 = {result.wall_s:.2f} s")
            print(f"agent-steps/s             = {result.agent_steps_per_s:,.0f}")
            print(f"seed                      = {params.seed}")
            if faults is not None:
                print(f"outages                   = {len(faults.members.outages)} (agents absent over ticks)")
        return 0


class sweep:
    @staticmethod
    def configure(parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "--grid",
            action="append",
            default=[],
            metavar="NAME=VALUES",
            help="an axis of the grid: name=v1,v2,... or name=a:b[:step] (integers, inclusive); repeatable",
        )
        parser.add_argument("--seeds", type=int, default=1, help="replicates per grid point (default 1)")
        parser.add_argument(
            "--out", required=True, metavar="FILE", help="results file (JSON Lines); resumed if it exists"
        )
        parser.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
        parser.add_argument(
            "--dask",
            metavar="ADDRESS",
            help="run on the Dask cluster whose scheduler is at ADDRESS (tcp://host:8786; docs/cluster.md)",
        )
        parser.add_argument("--quiet", action="store_true", help="no progress bar")
        add_param_arguments(parser)

    @staticmethod
    def run(args: argparse.Namespace) -> int:
        axes = [sweeping.parse_axis(spec) for spec in args.grid]
        # The base takes each axis's first value, so that e.g. --agents 10
        # with --grid k=2:9 is not refused for the default k = 20.
        base = params_from_args(args, **{name: values[0] for name, values in axes})
        if args.workers is not None and args.workers < 1:
            raise ParamError(f"workers={args.workers} is not allowed: at least 1")
        runs = sweeping.expand(base, axes, args.seeds)
        out = Path(args.out)
        with closing(executors.connect(args.dask, args.workers)) as executor:
            results = sweeping.run_sweep(runs, out, progress=not args.quiet, executor=executor)
        print(f"{len(results)} runs in {out}")
        return 0
