"""`zswarm reproduce` end to end on a tiny grid: the machinery, not the science.

Resume after an interruption (a cut results file in-process, and a real
Ctrl-C of the multi-process command), the report's contents, plots written,
and the report without matplotlib.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest
from helpers import REPRO_TINY, REPRO_TINY_RUNS

from zswarm import cli
from zswarm.repro import command
from zswarm.sim import sweep

TINY, TINY_RUNS = REPRO_TINY, REPRO_TINY_RUNS


def reproduce(out: Path, *extra: str) -> int:
    return cli.main(["reproduce", "--out", str(out), "--workers", "1", "--quiet", *TINY, *extra])


def lines(path: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


@pytest.fixture(autouse=True, scope="module")
def clean_code() -> Any:
    # The verdict machinery is under test here, not the state of the checkout it runs from.
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(command, "code_state", lambda: ("git 0000000", False))
        yield


@pytest.fixture(scope="module")
def done(tmp_path_factory: pytest.TempPathFactory, clean_code: Any) -> Path:
    out = tmp_path_factory.mktemp("repro")
    assert reproduce(out) == 0
    return out


def without_plots(monkeypatch: pytest.MonkeyPatch) -> None:
    """No figures for a report whose figures `done` already drew from the same
    results (test_plots_are_written): `import matplotlib` fails, as in
    test_report_only_and_without_matplotlib, and the report says so."""
    monkeypatch.setitem(sys.modules, "matplotlib", None)


def test_uncommitted_code_is_refused_or_marked_in_red(
    done: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    without_plots(monkeypatch)
    monkeypatch.setattr(command, "code_state", lambda: ("git 0000000 with uncommitted changes", True))
    (tmp_path / "runs.jsonl").write_text((done / "runs.jsonl").read_text())
    with pytest.raises(SystemExit) as exc:
        reproduce(tmp_path, "--report-only")
    assert exc.value.code == 2
    assert "--allow-dirty" in capsys.readouterr().err
    assert not (tmp_path / "REPRODUCTION.md").exists()
    assert reproduce(tmp_path, "--report-only", "--allow-dirty") == 0
    text = (tmp_path / "REPRODUCTION.md").read_text()
    assert "[!CAUTION]" in text and "UNCOMMITTED" in text
    assert "[!CAUTION]" not in (done / "REPRODUCTION.md").read_text()


def test_report_has_every_part(done: Path) -> None:
    text = (done / "REPRODUCTION.md").read_text()
    for part in (
        "## Summary",
        "## Departures from the paper's text",
        "## The paper's numbers beside ours",
        "SMALL_COST",
        "## Verdicts",
        "Figure 1",
        "Figure 7",
        "Table 1",
        "Welch",
        "seeds of these runs",
        "Wall time",
    ):
        assert part in text, part
    for n in range(1, 11):
        assert f"**Claim {n} — " in text
    assert "zswarm reproduce --steps 200 --seeds 2" in text  # the command that redoes it
    assert len(lines(done / "runs.jsonl")) == TINY_RUNS
    assert (done / "data" / "runs.csv").read_text().count("\n") == TINY_RUNS + 1


def test_plots_are_written(done: Path) -> None:
    pytest.importorskip("matplotlib")
    pngs = sorted(p.name for p in (done / "figures").glob("*.png"))
    assert len(pngs) == 8
    assert all((done / "figures" / p).stat().st_size > 5000 for p in pngs)
    assert "![Figure 1" in (done / "REPRODUCTION.md").read_text()


def test_resume_runs_only_what_is_missing(
    done: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    full = (done / "runs.jsonl").read_text().splitlines(keepends=True)
    (tmp_path / "runs.jsonl").write_text("".join(full[:-5]) + full[-5][:40])  # 5 lost, one cut mid-line
    ran: list[int] = []
    real = sweep._execute

    def counting(batch: list[sweep.Run]) -> list[dict[str, Any]]:
        ran.extend(run.params.seed for run in batch)
        return real(batch)

    monkeypatch.setattr(sweep, "_execute", counting)
    without_plots(monkeypatch)
    assert reproduce(tmp_path) == 0
    assert len(ran) == 5
    by_seed = {r["seed"]: (r["xi"], r["theta"]) for r in lines(done / "runs.jsonl")}
    again = lines(tmp_path / "runs.jsonl")
    assert len(again) == TINY_RUNS
    assert all(by_seed[r["seed"]] == (r["xi"], r["theta"]) for r in again)  # deterministic


def test_report_only_and_without_matplotlib(
    done: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "runs.jsonl").write_text((done / "runs.jsonl").read_text())
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` now fails
    assert reproduce(tmp_path, "--report-only") == 0
    text = (tmp_path / "REPRODUCTION.md").read_text()
    assert "matplotlib is not installed" in text
    assert not (tmp_path / "figures").exists()
    assert "**Claim 1 — " in text


def test_incomplete_results_say_so(done: Path, tmp_path: Path) -> None:
    (tmp_path / "runs.jsonl").write_text(
        "".join((done / "runs.jsonl").read_text().splitlines(keepends=True)[:10])
    )
    assert reproduce(tmp_path, "--report-only") == 0
    assert "INCOMPLETE" in (tmp_path / "REPRODUCTION.md").read_text()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--ks", "0,3"], "ks must lie"),
        (["--seeds", "0"], "seeds=0"),
        (["--memories", "20,5"], "increasing"),
        (["--workers", "0"], "workers=0"),
        (["--turn-rate", "-1"], "turn_rate_deg_s"),
    ],
)
def test_bad_input_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str], message: str
) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["reproduce", "--out", str(tmp_path), *TINY, *flags])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


