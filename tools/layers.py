"""Check zswarm's import layers: every import points down, and no module is in a circle.

The contract is `[tool.zswarm.layers]` in pyproject.toml: a list of layers from
the top (front ends) to the bottom (the parameters), each a list of packages or
modules that must not import each other ("zswarm" is the package's own
`__init__`, the public names, alone). A module may import its own package,
anything in a lower layer and nothing above. Every import counts: at the top of
a module, inside a function (lazy), under TYPE_CHECKING, and a string that
names a zswarm module where it is imported by name (given to
`import_module`, or held in a module-level registry such as cli.COMMANDS). Circles are
looked for among modules, whatever their layers.

    python tools/layers.py          # prints each violation; exit 1 if any
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path

MODULE_STRING = re.compile(r"^zswarm(\.[a-z_][a-z0-9_]*)+(:[A-Za-z_][A-Za-z0-9_]*)?$")


def module_files(package_dir: Path) -> dict[str, Path]:
    """Every module of the package under `package_dir`, by dotted name."""
    root = package_dir.parent
    out: dict[str, Path] = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _named_modules(tree: ast.Module) -> list[str]:
    """The module names given as strings to import_module, or held in a
    module-level registry (a constant such as cli.COMMANDS): imports by name.
    A string elsewhere (prose, a child's ``python -m`` command line) is not one."""
    found: list[ast.AST] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            called = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if called == "import_module":
                found += node.args
    for stmt in tree.body:
        if isinstance(stmt, ast.Assign | ast.AnnAssign) and stmt.value is not None:
            found.append(stmt.value)
    out = []
    for root in found:
        for node in ast.walk(root):
            text = node.value if isinstance(node, ast.Constant) else None
            if isinstance(text, str) and MODULE_STRING.match(text):
                out.append(text.partition(":")[0])
    return out


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The zswarm modules that module `name` imports, in any way."""
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"
    found: set[str] = set()

    def known(dotted: str) -> str | None:
        while dotted and dotted not in modules:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    for node in [*ast.walk(tree), *_named_modules(tree)]:
        targets: list[str] = []
        if isinstance(node, str):
            targets = [node]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                where = ".".join([*base, *([node.module] if node.module else [])])
            else:
                where = node.module or ""
            subs = [f"{where}.{a.name}" for a in node.names if f"{where}.{a.name}" in modules]
            # `from zswarm import wire` imports the submodule, not the package's own names
            targets = subs if len(subs) == len(node.names) else [where, *subs]
        for target in targets:
            if target == "zswarm" or target.startswith("zswarm."):
                hit = known(target)
                if hit is not None and hit != name:
                    found.add(hit)
    return found


def graph(package_dir: Path) -> dict[str, set[str]]:
    modules = module_files(package_dir)
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def layer_of(module: str, layers: Sequence[Sequence[str]]) -> tuple[int, str] | None:
    """(layer index from the top, the entry of that layer) a module belongs to."""
    best: tuple[int, str] | None = None
    for i, layer in enumerate(layers):
        for entry in layer:
            inside = module == entry or (entry != "zswarm" and module.startswith(entry + "."))
            if inside and (
                best is None or len(entry) > len(best[1])
            ):
                best = (i, entry)
    return best


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def violations(edges: dict[str, set[str]], layers: Sequence[Sequence[str]]) -> list[str]:
    """Every upward or sideways import between layers, every module outside
    the contract, and every circle, as sentences."""
    out: list[str] = []
    for module in sorted(edges):
        mine = layer_of(module, layers)
        if mine is None:
            out.append(f"{module} is in no layer of the contract")
            continue
        for target in sorted(edges[module]):
            theirs = layer_of(target, layers)
            if theirs is None or theirs[1] == mine[1]:
                continue
            if theirs[0] < mine[0]:
                out.append(f"{module} imports {target}: upward ({theirs[1]} is above {mine[1]})")
            elif theirs[0] == mine[0]:
                out.append(f"{module} imports {target}: sideways ({mine[1]} and {theirs[1]} are independent)")
    for comp in circles(edges):
        out.append("circle: " + " <-> ".join(comp))
    return out


def contract(pyproject: Path) -> list[list[str]]:
    data = tomllib.loads(pyproject.read_text())
    layers: list[list[str]] = data["tool"]["zswarm"]["layers"]["order"]
    return layers


def check(root: Path) -> list[str]:
    return violations(graph(root / "zswarm"), contract(root / "pyproject.toml"))


def main(argv: Iterable[str] = ()) -> int:
    root = Path(__file__).resolve().parents[1]
    found = check(root)
    for line in found:
        print(line)
    print(f"{len(found)} violation(s) of the layers in {root / 'pyproject.toml'}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
