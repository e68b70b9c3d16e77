"""Module docstrings are short headers that name where the explanation lives.

The rule (docs/development.md, "Docstrings"): every module under zswarm/ has
a docstring of at most MAX_LINES lines; one longer than SHORT_LINES names a
docs page (``docs/<page>.md``) that exists; and every section it quotes after
a page (``docs/runtime.md, "The reading model"``) is a heading of that page.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "zswarm"
DOCS = ROOT / "docs"

MAX_LINES = 15
SHORT_LINES = 3

# Modules allowed a longer docstring, each with why. None today.
EXCEPTIONS: dict[str, str] = {}

PAGE = re.compile(r"docs/([\w-]+)\.md")
CITATION = re.compile(r'docs/([\w-]+)\.md((?:(?:,|,? and)\s+"[^"]+")+)')
QUOTED = re.compile(r'"([^"]+)"')


def docstring_lines(doc: str) -> int:
    """Lines from the opening quotes to the closing ones, both included."""
    return doc.count("\n") + 1


def headings(page: Path) -> list[str]:
    return [
        line.lstrip("#").strip().replace("`", "")
        for line in page.read_text().splitlines()
        if line.startswith("#") and not line.startswith("#!")
    ]


def problems(doc: str, docs: Path, max_lines: int = MAX_LINES) -> list[str]:
    """What is wrong with one module docstring: empty when it keeps the rule."""
    found = []
    n = docstring_lines(doc)
    if n > max_lines:
        found.append(f"{n} lines, more than {max_lines}: move the explanation to docs/")
    pages = PAGE.findall(doc)
    if n > SHORT_LINES and not pages:
        found.append(f"{n} lines and no docs/<page>.md named")
    for page in pages:
        if not (docs / f"{page}.md").is_file():
            found.append(f"names docs/{page}.md, which does not exist")
    flat = " ".join(doc.split())
    for page, tail in CITATION.findall(flat):
        path = docs / f"{page}.md"
        if not path.is_file():
            continue
        heads = headings(path)
        for section in QUOTED.findall(tail):
            name = section.replace("`", "")
            if not any(h == name or h.startswith(name + ":") for h in heads):
                found.append(f'quotes "{section}", which is no heading of docs/{page}.md')
    return found


def module_docstrings() -> list[tuple[str, str]]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        doc = ast.get_docstring(ast.parse(path.read_text()), clean=False)
        if doc is not None:
            out.append((path.relative_to(ROOT).as_posix(), doc))
    return out


def test_every_module_docstring_is_a_short_header() -> None:
    bad = {}
    for name, doc in module_docstrings():
        limit = MAX_LINES if name not in EXCEPTIONS else 10**9
        found = problems(doc, DOCS, limit)
        if found:
            bad[name] = found
    assert not bad, "\n".join(f"{name}: {'; '.join(p)}" for name, p in bad.items())


def test_the_exceptions_are_still_needed() -> None:
    docs = dict(module_docstrings())
    for name in EXCEPTIONS:
        assert name in docs, f"{name} is listed as an exception but has no docstring"
        assert docstring_lines(docs[name]) > MAX_LINES, f"{name} no longer needs its exception"


def test_every_module_has_a_docstring() -> None:
    names = {name for name, _ in module_docstrings()}
    missing = [
        path.relative_to(ROOT).as_posix()
        for path in sorted(PACKAGE.rglob("*.py"))
        if path.relative_to(ROOT).as_posix() not in names
        and path.read_text().strip()
    ]
    assert not missing, f"modules without a docstring: {missing}"


@pytest.fixture
def docs(tmp_path: Path) -> Path:
    (tmp_path / "runtime.md").write_text("# The runtime\n\n## The reading model\n\ntext\n")
    return tmp_path


def test_a_short_header_passes(docs: Path) -> None:
    doc = 'One line.\n\nWhat it owns. docs/runtime.md, "The reading model".\n'
    assert problems(doc, docs) == []


def test_a_long_docstring_fails(docs: Path) -> None:
    doc = "One line.\n\n" + "an explanation\n" * 20 + "docs/runtime.md.\n"
    assert problems(doc, docs) == [
        "24 lines, more than 15: move the explanation to docs/"
    ]


def test_a_header_without_a_page_fails(docs: Path) -> None:
    doc = "One line.\n\nWhat it owns,\nand more of it.\n"
    assert problems(doc, docs) == ["5 lines and no docs/<page>.md named"]


def test_a_missing_page_or_section_fails(docs: Path) -> None:
    doc = 'One line.\n\nSee docs/nowhere.md and docs/runtime.md, "The\nreading mode" and "Lost".\n'
    assert problems(doc, docs) == [
        "names docs/nowhere.md, which does not exist",
        'quotes "The reading mode", which is no heading of docs/runtime.md',
        'quotes "Lost", which is no heading of docs/runtime.md',
    ]
