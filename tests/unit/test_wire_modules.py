"""The wire is one package whose every name is importable from
`zswarm.wire`, while `world` and `events`, which an agent never uses,
are loaded only when one of their names is first used (docs/scaling.md,
"Memory")."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

from zswarm import wire

ROOT = Path(__file__).resolve().parents[2]
MODULES = ("codec", "keys", "step", "reports", "world", "events")
def public_names(module_name: str) -> set[str]:
    """The names a wire module defines at its top level (not those it imports), no leading underscore."""
    tree = ast.parse((ROOT / "zswarm" / "wire" / f"{module_name}.py").read_text())
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.ClassDef | ast.FunctionDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                elts = target.elts if isinstance(target, ast.Tuple) else [target]
                names.update(e.id for e in elts if isinstance(e, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return {name for name in names if not name.startswith("_")}


@pytest.mark.parametrize("module_name", MODULES)
def test_every_public_name_is_the_packages(module_name: str) -> None:
    module = importlib.import_module(f"zswarm.wire.{module_name}")
    names = public_names(module_name)
    assert names, module_name
    for name in names:
        assert getattr(wire, name) is getattr(module, name), name
    assert names <= set(dir(wire))


def test_a_name_it_does_not_have_is_refused() -> None:
    with pytest.raises(AttributeError, match="no attribute 'Tock'"):
        _ = wire.Tock  # type: ignore[attr-defined]


