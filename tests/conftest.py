"""The test run's order and groups (docs/development.md, "Tests").

Tests run by folder, unit first, then parity, then integration, however
they were named on the command line, so that the fast checks fail first.
Everything under tests/integration/ is marked `integration`. A test outside
it that starts a process or opens a Zenoh session fails, naming what it
started: it belongs in tests/integration/.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import ProcessWatch

HERE = Path(__file__).resolve().parent
ORDER = ("unit", "parity", "integration")  # folders, in the order they run
WATCH = ProcessWatch()


def folder(item: pytest.Item) -> str:
    """The folder of tests/ an item lives in ("" for none of ORDER)."""
    try:
        part = Path(item.path).resolve().relative_to(HERE).parts[0]
    except ValueError:
        return ""
    return part if part in ORDER else ""


def rank(item: pytest.Item) -> int:
    return ORDER.index(folder(item)) if folder(item) else len(ORDER)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if folder(item) == "integration":
            item.add_marker(pytest.mark.integration)
    items.sort(key=rank)  # stable: within a folder, the order of collection


def pytest_configure(config: pytest.Config) -> None:
    # matplotlib builds its font cache on first use by running fc-list: on a
    # fresh machine that would be the first plotting test's "process".
    with contextlib.suppress(ImportError):
        import matplotlib.font_manager  # noqa: F401
    WATCH.install()


@pytest.fixture(autouse=True)
def _starts_no_process(request: pytest.FixtureRequest) -> Iterator[None]:
    if request.node.get_closest_marker("integration") is not None:
        yield
        return
    with WATCH.watching() as started:
        yield
    if started:
        pytest.fail(
            f"{request.node.nodeid} started {'; '.join(started)}: a test that starts a process or opens a "
            "Zenoh session is an integration test (tests/integration/, docs/development.md)",
            pytrace=False,
        )


@pytest.fixture
def unwatched() -> Iterator[None]:
    """For a test of the watch itself: the run's own watch looks away."""
    with WATCH.looking_away():
        yield
