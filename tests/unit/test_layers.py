"""The import layers of pyproject's [tool.zswarm.layers]: every import points down, no circles."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import layers

ROOT = Path(__file__).resolve().parents[2]


def test_the_package_keeps_its_layers_with_no_upward_import_and_no_circle() -> None:
    assert layers.check(ROOT) == []


def test_every_package_of_zswarm_is_in_the_contract() -> None:
    contract = layers.contract(ROOT / "pyproject.toml")
    named = {entry for layer in contract for entry in layer}
    packages = {f"zswarm.{p.name}" for p in (ROOT / "zswarm").iterdir() if (p / "__init__.py").exists()}
    modules = {f"zswarm.{p.stem}" for p in (ROOT / "zswarm").glob("*.py") if p.stem != "__init__"}
    assert packages | modules | {"zswarm"} == named


TOY_LAYERS = [["zswarm"], ["zswarm.top"], ["zswarm.mid_a", "zswarm.mid_b"], ["zswarm.low"]]


def toy(tmp_path: Path, files: dict[str, str]) -> list[str]:
    """The contract's violations in a small package written from `files`."""
    pkg = tmp_path / "zswarm"
    for name in ("__init__", "top", "mid_a/__init__", "mid_b/__init__", "low/__init__", "low/deep"):
        path = pkg / f"{name}.py"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(files.get(name, '"""A module."""\n'))
    return layers.violations(layers.graph(pkg), TOY_LAYERS)


def test_downward_imports_of_every_form_pass(tmp_path: Path) -> None:
    assert toy(tmp_path, {
        "top": "import zswarm.mid_a\nfrom zswarm import low\nfrom zswarm.low.deep import x\n",
        "mid_a/__init__": "def f():\n    from zswarm.low import deep\n",
        "low/__init__": "from zswarm.low import deep\n",
    }) == []  # fmt: skip


@pytest.mark.parametrize(
    ("module", "source", "found"),
    [
        ("low/deep", "from zswarm import top\n", "zswarm.low.deep imports zswarm.top: upward"),
        ("low/deep", "def later():\n    import zswarm.mid_b\n",
         "zswarm.low.deep imports zswarm.mid_b: upward"),
        ("low/deep", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from zswarm.top import T\n",
         "zswarm.low.deep imports zswarm.top: upward"),
        ("low/deep", 'import importlib\nimportlib.import_module("zswarm.mid_a")\n',
         "zswarm.low.deep imports zswarm.mid_a: upward"),
        ("low/deep", 'REGISTRY = {"x": "zswarm.top:run"}\n', "zswarm.low.deep imports zswarm.top: upward"),
        ("mid_a/__init__", "from zswarm import mid_b\n", "zswarm.mid_a imports zswarm.mid_b: sideways"),
        ("low/deep", "from zswarm import version_of\n", "zswarm.low.deep imports zswarm: upward"),
    ],
    ids=["plain", "lazy", "type-checking", "import_module", "registry", "sideways", "the-public-names"],
)
def test_an_upward_or_sideways_import_of_any_form_fails(
    tmp_path: Path, module: str, source: str, found: str
) -> None:
    assert next(v for v in toy(tmp_path, {module: source}) if not v.startswith("circle")).startswith(found)


def test_a_circle_inside_one_layer_fails(tmp_path: Path) -> None:
    got = toy(tmp_path, {"low/__init__": "from zswarm.low import deep\n", "low/deep": "import zswarm.low\n"})
    assert got == ["circle: zswarm.low <-> zswarm.low.deep"]


def test_prose_and_child_command_lines_are_not_imports(tmp_path: Path) -> None:
    assert toy(tmp_path, {
        "low/deep": '"""Started by zswarm.top."""\n\n'
                    'def argv():\n    return ["python", "-m", "zswarm.top"]\n',
    }) == []  # fmt: skip


def test_a_module_outside_the_contract_fails(tmp_path: Path) -> None:
    (tmp_path / "zswarm" / "stray.py").parent.mkdir(parents=True)
    (tmp_path / "zswarm" / "stray.py").write_text("")
    assert "zswarm.stray is in no layer of the contract" in toy(tmp_path, {})
