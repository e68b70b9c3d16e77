"""A sweep's runs stepped a block at a time by the multi-run engine: how they
are grouped (by N and T), and that the results are those of the runs one by
one, fresh or resumed."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from zswarm.params import Params
from zswarm.sim import lanes
from zswarm.sim import sweep as sweeping
from zswarm.sim.runner import run_one


def test_batches_hold_each_run_once_and_share_n_and_t() -> None:
    base = Params(n_agents=20, k=2, steps=40)
    runs = sweeping.expand(base, [("k", [2, 5]), ("n_targets", [1, 2]), ("memory", [0, 9])], seeds=5)
    runs += sweeping.expand(base.replace(n_agents=lanes.PAYS_UP_TO_N + 1, k=3), [], seeds=2)
    runs += sweeping.expand(base.replace(n_agents=30, k=7), [], seeds=lanes.MIN_RUNS - 1)
    runs += sweeping.expand(base.replace(steps=50), [], seeds=lanes.LANES + lanes.MIN_RUNS)
    runs += sweeping.expand(
        base.replace(n_agents=lanes.PAYS_UP_TO_N, k=9), [], seeds=lanes.LANES + lanes.MIN_RUNS
    )
    got = sweeping.batches(runs)
    assert Counter(id(r) for b in got for r in b) == Counter(id(r) for r in runs)
    for b in got:
        assert len({(r.params.n_agents, r.params.steps) for r in b}) == 1
        assert 1 <= len(b) <= lanes.LANES
        assert len(b) == 1 or len(b) >= lanes.fewest(b[0].params.n_agents)
        assert len(b) == 1 or all(lanes.pays(r.params) for r in b)
    sizes = Counter(len(b) for b in got)
    assert sizes[lanes.LANES] == 40 // lanes.LANES + 2  # every k, J and M of N = 20 and T = 40 shares blocks
    assert sizes[lanes.MIN_RUNS] == 1  # T = 50: a full block and a short one
    big = [b for b in got if b[0].params.n_agents > lanes.PAYS_UP_TO_N]
    assert len(big) == 2 and all(len(b) == 1 for b in big)  # where a block does not pay: one by one
    few = [b for b in got if b[0].params.n_agents == 30]
    assert len(few) == lanes.MIN_RUNS - 1 and all(len(b) == 1 for b in few)
    large = [len(b) for b in got if b[0].params.n_agents == lanes.PAYS_UP_TO_N]
    assert sorted(large) == [1] * lanes.MIN_RUNS + [
        lanes.LANES
    ]  # past SHORT_BLOCKS_UP_TO_N: full blocks only


def strip_timing(rec: dict[str, object]) -> dict[str, object]:
    return {f: v for f, v in rec.items() if f not in ("wall_s", "agent_steps_per_s")}


def test_a_sweep_in_blocks_gives_each_runs_result_alone_fresh_and_resumed(tmp_path: Path) -> None:
    runs = sweeping.expand(
        Params(n_agents=16, k=4, steps=600), [("k", [1, 4, 15]), ("n_targets", [1, 2])], seeds=2
    )
    out = tmp_path / "r.jsonl"
    fresh = sweeping.run_sweep(runs, out, workers=1, progress=False)
    assert max(len(b) for b in sweeping.batches(runs)) > 1  # some runs did share a block
    for run, rec in zip(runs, fresh, strict=True):
        alone = run_one(run.params).to_dict()
        assert strip_timing(rec) == {**strip_timing(alone), "point": run.point, "replicate": run.replicate}
    lines = out.read_text().splitlines(keepends=True)
    assert len(lines) == len(runs)
    (tmp_path / "cut.jsonl").write_text("".join(lines[:5]) + lines[5][:30])  # an interrupted block
    resumed = sweeping.run_sweep(runs, tmp_path / "cut.jsonl", workers=1, progress=False)
    assert [strip_timing(r) for r in resumed] == [strip_timing(r) for r in fresh]
    assert len((tmp_path / "cut.jsonl").read_text().splitlines()) == len(runs)
    walls = [json.loads(line)["wall_s"] for line in lines]
    assert all(w > 0 for w in walls)
