"""Strategies from outside the package, as a researcher writes them: the
example of docs/strategy.md ("Your own strategy"), taken from the page so
that the page stays true, and written as a module into a test's folder."""

from __future__ import annotations

from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs" / "strategy.md"
EXAMPLE_MODULE = "my_strategy"
EXAMPLE = f"{EXAMPLE_MODULE}:Follow"


def example_source() -> str:
    """The first Python block after the heading "### An example"."""
    text = DOCS.read_text()
    section = text[text.index("### An example") :]
    start = section.index("```python\n") + len("```python\n")
    return section[start : section.index("```\n", start)]


def write_example(folder: Path) -> str:
    """The example as `folder/my_strategy.py`; its strategy's name (module:attr)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{EXAMPLE_MODULE}.py").write_text(example_source())
    return EXAMPLE
