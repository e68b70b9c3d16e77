"""Parameter sweeps: a grid of runs on every core or a cluster, each result saved as it ends.

The results file is JSON Lines, one finished run per line, appended and
flushed at once; a run is identified by its full parameter set (seed
included), so a sweep started again skips what is done (a line cut short by
the interruption is removed first). Every run gets its own derived, recorded
seed (`zswarm.core.seeds.derive_seed`). Runs that share N and T go to the
executor (`zswarm.sim.executors`) a block at a time, for the multi-run
engine (`zswarm.sim.lanes`) where that pays; only this process writes the
file. docs/cluster.md, "Resuming"; docs/performance.md, "The multi-run engine".
"""

from __future__ import annotations

import itertools
import json
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, TextIO

from zswarm.core import NUMERICS_VERSION
from zswarm.core.seeds import derive_seed
from zswarm.params import ParamError, Params
from zswarm.sim.executors import Executor, LocalPool


def run_key(params: Params, numerics: int = NUMERICS_VERSION) -> str:
    """The identity of a run: its full, resolved parameter set and the version
    of the numerics that computed it."""
    return json.dumps({"numerics": numerics, "params": params.to_dict()}, sort_keys=True)


def result_key(rec: dict[str, Any]) -> str:
    """The run key of a result record (one written before versions were recorded is version 1)."""
    return run_key(Params.from_dict(rec["params"]), rec.get("numerics", 1))


def parse_axis(spec: str) -> tuple[str, list[Any]]:
    """`name=v1,v2,...` or `name=a:b` / `name=a:b:step` (integers, b inclusive)."""
    name, sep, values = spec.partition("=")
    name = name.strip().replace("-", "_")
    known = {f.name for f in fields(Params)}
    if not sep or not values:
        raise ParamError(f"grid axis {spec!r} is not of the form name=v1,v2 or name=a:b")
    if name not in known or name == "seed":
        raise ParamError(
            f"grid axis {name!r} is not a parameter; allowed: {', '.join(sorted(known - {'seed'}))}"
        )
    if name == "strategy":  # names, a plug-in's with a colon (module:attr): never a range
        return name, [v.strip() for v in values.split(",")]
    if ":" in values:
        parts = values.split(":")
        try:
            nums = [int(p) for p in parts]
        except ValueError:
            raise ParamError(f"grid axis {spec!r}: a range a:b[:step] takes integers") from None
        if len(nums) not in (2, 3) or (len(nums) == 3 and nums[2] <= 0):
            raise ParamError(f"grid axis {spec!r}: a range is a:b or a:b:step with step > 0")
        step = nums[2] if len(nums) == 3 else 1
        if nums[0] > nums[1]:
            raise ParamError(f"grid axis {spec!r}: the range is empty ({nums[0]} > {nums[1]}); a <= b needed")
        return name, list(range(nums[0], nums[1] + 1, step))
    return name, [_number(v.strip()) for v in values.split(",")]


def _number(text: str) -> Any:
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


@dataclass(frozen=True)
class Run:
    params: Params
    point: dict[str, Any]  # the grid values of this run
    replicate: int


def expand(base: Params, axes: Sequence[tuple[str, list[Any]]], seeds: int) -> list[Run]:
    """Every combination of the axes, `seeds` replicates each, validated now."""
    if seeds < 1:
        raise ParamError(f"seeds={seeds} is not allowed: at least 1")
    names = [a for a, _ in axes]
    if len(set(names)) != len(names):
        raise ParamError(f"a grid axis is given twice: {', '.join(names)}")
    runs = []
    for values in itertools.product(*(v for _, v in axes)):
        point = dict(zip(names, values, strict=True))
        for rep in range(seeds):
            seed = derive_seed(base.seed, point, rep)
            runs.append(Run(base.replace(**point, seed=seed), point, rep))
    return runs


def load_done(path: Path) -> dict[str, dict[str, Any]]:
    """Finished runs in a results file, by run key; drops a cut-off last line.

    Every complete line must be a result, and a cut-off tail must look like
    the start of one, before anything is truncated: a file that is not a
    results file is refused whole, never cut.
    """
    done: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return done
    raw = path.read_bytes()
    cut = raw.rfind(b"\n") + 1
    good, tail = raw[:cut], raw[cut:]
    try:
        text = good.decode()
    except UnicodeDecodeError:
        raise ParamError(f"{path} is not a zswarm results file (not UTF-8 text)") from None
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            done[result_key(rec)] = rec
        except (ValueError, KeyError, TypeError) as exc:
            raise ParamError(f"{path} holds a line that is not a zswarm result: {exc}") from None
    if tail:
        if not tail.lstrip().startswith(b"{"):
            raise ParamError(f"{path} ends in {len(tail)} bytes that are not the start of a zswarm result")
        with path.open("r+b") as fh:
            fh.truncate(len(good))
    return done


def batches(runs: Sequence[Run]) -> list[list[Run]]:
    """The runs as the executor gets them: runs of one N and T (`lanes.group`),
    `lanes.LANES` at a time, where the multi-run engine pays (`lanes.pays`);
    a group's last few (fewer than `lanes.fewest(N)`) and the rest one by one.
    Each run is in exactly one batch; a full batch goes as soon as its group
    fills one, the rest follow in the runs' order."""
    from zswarm.sim import lanes  # numba: loaded where runs are, not where results are read

    out: list[list[Run]] = []
    open_: dict[tuple[Any, ...], list[Run]] = {}
    for run in runs:
        p = run.params
        if not lanes.pays(p):
            out.append([run])
            continue
        batch = open_.setdefault((lanes.group(p), p.steps), [])
        batch.append(run)
        if len(batch) == lanes.LANES:
            out.append(batch)
            open_[(lanes.group(p), p.steps)] = []
    for batch in open_.values():
        if batch and len(batch) >= lanes.fewest(batch[0].params.n_agents):
            out.append(batch)
        else:
            out.extend([run] for run in batch)
    return out


def _execute(batch: list[Run]) -> list[dict[str, Any]]:
    from zswarm.sim.runner import run_many, run_one

    results = run_many([r.params for r in batch]) if len(batch) > 1 else [run_one(batch[0].params)]
    recs = []
    for run, res in zip(batch, results, strict=True):
        rec = res.to_dict()
        rec["point"] = run.point
        rec["replicate"] = run.replicate
        recs.append(rec)
    return recs


class Progress:
    """A one-line progress bar with rate and ETA on a stream (stderr)."""

    def __init__(self, total: int, stream: TextIO | None = None, label: str = "runs") -> None:
        self.total = total
        self.done = 0
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.monotonic()
        self.tty = self.stream.isatty()
        self._last = 0.0

    def advance(self, n: int = 1) -> None:
        self.done += n
        now = time.monotonic()
        if self.tty or now - self._last >= 5.0 or self.done == self.total:
            self._last = now
            self.stream.write(self.line(now) + ("\r" if self.tty and self.done < self.total else "\n"))
            self.stream.flush()

    def line(self, now: float) -> str:
        elapsed = now - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        width = 30
        filled = int(width * self.done / self.total) if self.total else width
        bar = "=" * filled + ">" * (filled < width) + " " * (width - filled - 1)
        return (
            f"[{bar[:width]}] {self.done}/{self.total} {self.label}  {rate:.2f}/s  "
            f"elapsed {_clock(elapsed)}  ETA {_clock(eta)}"
        )


def _clock(seconds: float) -> str:
    if seconds == float("inf"):
        return "--:--"
    s = int(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def run_sweep(
    runs: Iterable[Run],
    out: Path,
    workers: int | None = None,
    progress: bool = True,
    on_result: Callable[[dict[str, Any]], None] | None = None,
    executor: Executor | None = None,
) -> list[dict[str, Any]]:
    """Run what is not yet in `out`; return every result of these runs, in
    the order of `runs`.

    The runs execute on `executor` (default: `workers` local processes), in
    `batches`. Results are appended to `out` as their batch finishes, one
    whole line each, written and flushed by this process alone (an
    interrupted batch is run again on resuming). The returned order is the
    runs' whatever finished when, so that a report made from a resumed
    sweep equals one made from a sweep run at once.
    """
    runs = list(runs)
    keys = [run_key(r.params) for r in runs]
    out.parent.mkdir(parents=True, exist_ok=True)
    done = load_done(out)
    todo = [r for r, key in zip(runs, keys, strict=True) if key not in done]
    if progress and done:
        sys.stderr.write(f"resuming: {len(runs) - len(todo)} of {len(runs)} runs already in {out}\n")
    bar = Progress(len(todo)) if progress and todo else None
    executor = executor if executor is not None else LocalPool(workers)
    with out.open("a") as fh:
        for recs in executor.imap_unordered(_execute, batches(todo)):
            for rec in recs:
                fh.write(json.dumps(rec, sort_keys=True) + "\n")
                fh.flush()
                done[result_key(rec)] = rec
                if on_result is not None:
                    on_result(rec)
                if bar is not None:
                    bar.advance()
    return [done[key] for key in keys]
