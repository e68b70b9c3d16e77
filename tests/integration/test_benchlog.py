"""The benchmarks' results files: what a reader and a program find in them, and what is refused."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import benchlog


def test_a_run_writes_the_table_and_its_provenance(tmp_path: Path) -> None:
    rows = [["N", "rate"], [50, "5.5 M"], [200, "a|b"]]
    md, js = benchlog.write_results(
        "demo", rows, {"rate": [5.5e6]}, ["tools/x.py", "--n", "3"], title="Demo", out_dir=tmp_path
    )
    record = json.loads(js.read_text())
    assert record["name"] == "demo" and record["data"] == {"rate": [5.5e6]}
    assert record["command"] == "python tools/x.py --n 3"
    assert record["machine"]["cores"] >= 1 and record["machine"]["python"]
    assert set(record["git"]) == {"commit", "dirty"}
    text = md.read_text()
    assert text.startswith("# Demo\n")
    assert "| N | rate |" in text and "| 200 | a\\|b |" in text  # a pipe in a cell is escaped
    assert "python tools/x.py --n 3" in text


def test_a_second_run_replaces_the_first(tmp_path: Path) -> None:
    benchlog.write_results("demo", "| a |\n|---|\n| 1 |", {"v": 1}, [], out_dir=tmp_path)
    benchlog.write_results("demo", "| a |\n|---|\n| 2 |", {"v": 2}, [], out_dir=tmp_path)
    assert json.loads((tmp_path / "demo.json").read_text())["data"] == {"v": 2}
    assert "| 1 |" not in (tmp_path / "demo.md").read_text()


@pytest.mark.parametrize("name", ["", "../up", "a b", "x/y"])
def test_a_name_that_is_not_a_plain_word_is_refused(tmp_path: Path, name: str) -> None:
    with pytest.raises(ValueError, match="benchmark name"):
        benchlog.write_results(name, [["a"]], {}, [], out_dir=tmp_path)


def test_ragged_rows_are_refused_with_the_row_named() -> None:
    with pytest.raises(ValueError, match="row 2 has 1 cells"):
        benchlog.markdown_table([["a", "b"], [1, 2], [3]])
