"""`zswarm sim` and `zswarm sweep` in this process: seeds, grids, resuming, results files
(the commands run as a user runs them are in tests/integration/test_sim_command.py)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TypeVar

import pytest

from zswarm.cli import main
from zswarm.core import NUMERICS_VERSION
from zswarm.params import ParamError, Params
from zswarm.sim import sweep as sweeping


def test_sweep_seeds_are_distinct_and_recorded() -> None:
    runs = sweeping.expand(Params(steps=10), [("k", [2, 3]), ("policy", ["evasive", "nonevasive"])], seeds=3)
    seeds = [r.params.seed for r in runs]
    assert len(runs) == 12 and len(set(seeds)) == 12
    again = sweeping.expand(Params(steps=10), [("k", [2, 3]), ("policy", ["evasive", "nonevasive"])], seeds=3)
    assert [r.params.seed for r in again] == seeds  # reproducible from the base seed
    other = sweeping.expand(Params(steps=10, seed=1), [("k", [2, 3])], seeds=1)
    assert not {r.params.seed for r in other} & set(seeds)


def test_grid_axis_syntax_and_errors() -> None:
    assert sweeping.parse_axis("k=2:6:2") == ("k", [2, 4, 6])
    assert sweeping.parse_axis("v-target=0.1,0.2") == ("v_target", [0.1, 0.2])
    assert sweeping.parse_axis("policy=evasive,nonevasive") == ("policy", ["evasive", "nonevasive"])
    for bad in ("k", "nope=1,2", "k=1:x", "seed=1,2"):
        with pytest.raises(Exception, match="grid axis"):
            sweeping.parse_axis(bad)
    with pytest.raises(Exception, match="k=60"):
        sweeping.expand(Params(), [("k", [10, 60])], seeds=1)


T = TypeVar("T")
R = TypeVar("R")


class Backwards:
    """An executor whose runs finish in the reverse of their order."""

    def imap_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[R]:
        return iter([fn(item) for item in reversed(items)])

    def describe(self) -> str:
        return "backwards"

    def close(self) -> None:
        pass


def test_a_sweep_returns_its_runs_in_their_order_however_they_finish_or_resume(tmp_path: Path) -> None:
    runs = sweeping.expand(Params(steps=30, n_agents=5, k=2), [("k", [1, 2, 3, 4])], seeds=1)
    want = [r.params.k for r in runs]
    at_once = sweeping.run_sweep(runs, tmp_path / "a.jsonl", progress=False, executor=Backwards())
    assert [r["params"]["k"] for r in at_once] == want
    resumed = tmp_path / "b.jsonl"
    sweeping.run_sweep(runs[2:], resumed, progress=False, executor=Backwards())  # the last two first
    again = sweeping.run_sweep(runs, resumed, progress=False, executor=Backwards())
    assert [r["params"]["k"] for r in again] == want
    timing = {"wall_s", "agent_steps_per_s"}  # the only fields two runs of a seed may differ in
    assert [{f: v for f, v in r.items() if f not in timing} for r in again] == [
        {f: v for f, v in r.items() if f not in timing} for r in at_once
    ]


def test_results_of_other_numerics_are_not_reused(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    runs = sweeping.expand(Params(steps=50, n_agents=5, k=2), [("k", [1, 2])], seeds=1)
    sweeping.run_sweep(runs, out, workers=1, progress=False)
    assert len(sweeping.load_done(out)) == 2
    old = [json.loads(line) for line in out.read_text().splitlines()]
    for rec in old:  # records of numerics version 1, which carry no a_r_rule
        rec["numerics"] = 1
        del rec["params"]["a_r_rule"]
    out.write_text("".join(json.dumps(r) + "\n" for r in old))
    again = sweeping.run_sweep(runs, out, workers=1, progress=False)
    assert NUMERICS_VERSION > 1 and all(r["numerics"] == NUMERICS_VERSION for r in again)
    assert len(out.read_text().splitlines()) == 4


def test_sim_a_r_rule_flag_is_recorded_and_changes_the_run(capsys: pytest.CaptureFixture[str]) -> None:
    got = {}
    for rule in ("spec", "bounded"):
        flags = ["--steps", "3000", "--policy", "nonevasive", "--v-target", "0.15", "--k", "5"]
        assert main(["sim", *flags, "--memory", "0", "--a-r-rule", rule, "--json"]) == 0
        rec = json.loads(capsys.readouterr().out)
        assert rec["params"]["a_r_rule"] == rule
        got[rule] = rec["covered"], rec["engaged"]
    assert got["spec"] != got["bounded"]


def test_derive_seed_lives_in_the_core_and_the_sweep_uses_it() -> None:
    from zswarm.core.seeds import derive_seed

    assert sweeping.derive_seed is derive_seed
    point = {"k": 3, "policy": "evasive"}
    seed = derive_seed(7, point, 2)
    assert 0 <= seed < 2**63 and seed == derive_seed(7, dict(reversed(point.items())), 2)
    assert len({derive_seed(7, point, r) for r in range(100)}) == 100
    run = sweeping.expand(Params(seed=7), [("k", [3])], seeds=1)[0]
    assert run.params.seed == derive_seed(7, {"k": 3}, 0)


def test_a_file_that_is_not_a_results_file_is_refused_and_left_untouched(tmp_path: Path) -> None:
    out = tmp_path / "victim.bin"
    for content in (b"\x00\x01binary with no newline", b"notes\nmore notes, no newline", b"\xff\xfe\n{"):
        out.write_bytes(content)
        with pytest.raises(ParamError, match="zswarm result"):
            sweeping.load_done(out)
        assert out.read_bytes() == content


def test_a_cut_off_last_result_is_dropped_and_the_rest_kept(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    runs = sweeping.expand(Params(steps=50, n_agents=5, k=2), [("k", [1, 2])], seeds=1)
    sweeping.run_sweep(runs, out, workers=1, progress=False)
    whole = out.read_bytes()
    out.write_bytes(whole + b'{"numerics": 2, "par')
    assert len(sweeping.load_done(out)) == 2
    assert out.read_bytes() == whole
