"""The README's Python example runs as written and says what it claims."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", text, flags=re.MULTILINE | re.DOTALL)


def test_the_python_example_runs_verbatim_and_the_swarm_equals_the_simulator() -> None:
    (example,) = python_blocks(README.read_text())
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(example, str(README), "exec"), {"__name__": "readme"})  # its own assert must hold
    said = printed.getvalue()
    assert re.fullmatch(r"Xi = 0\.\d{3} and Theta = 0\.\d{3}, in both\n", said), said
