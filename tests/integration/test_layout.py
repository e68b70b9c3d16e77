"""The test run's layout (tests/conftest.py, docs/development.md): unit
tests, then parity, then integration, whatever the order of the command
line; the integration marker is exactly the tests under tests/integration/.
Each collection runs pytest in a process of its own. (That the slow set the
README promises holds tests, .ci/run shows: pytest fails a run that selects
none.)"""

from __future__ import annotations

import subprocess
import sys

import pytest

from .conftest import ROOT, child_env


def collected(*args: str) -> list[str]:
    """The ids pytest collects for these arguments, in the order it would run them."""
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *args],
        cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return [line for line in done.stdout.splitlines() if "::" in line]


def folder(test_id: str) -> str:
    return test_id.split("/")[1]


def test_unit_then_parity_then_integration_whatever_the_command_line_says() -> None:
    backwards = ("tests/integration/test_parity.py", "tests/parity/test_engine.py", "tests/unit/test_wire.py")
    ids = collected(*backwards)
    order = [folder(i) for i in ids]
    assert set(order) == {"unit", "parity", "integration"}
    assert order == sorted(order, key=("unit", "parity", "integration").index), order


@pytest.mark.slow  # collects the whole suite twice
def test_the_integration_marker_is_the_integration_folder() -> None:
    marked = collected("tests", "-m", "integration")
    unmarked = collected("tests", "-m", "not integration")
    assert marked and unmarked
    assert {folder(i) for i in marked} == {"integration"}
    assert "integration" not in {folder(i) for i in unmarked}
