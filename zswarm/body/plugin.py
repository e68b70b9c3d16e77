"""The body plug-in point: what `zswarm agent --body KIND` names, and how a body is made.

This module owns how a kind becomes a body: a name zswarm ships (`BUILTIN`),
an entry point of the group ``zswarm.bodies`` or a ``module:attribute`` path,
naming a class with ``from_setup(setup)`` (or a factory) and optionally
``check(setup)``, configured by `--body-config` and `--body-option`. Nothing
here imports a body's module until its kind is asked for. docs/hardware.md,
"Bodies".
"""

from __future__ import annotations

import importlib
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from zswarm.body.base import Body, BodySetup
from zswarm.params import ParamError

BUILTIN = {
    "holonomic": "zswarm.body.holonomic:HolonomicBody",
    "diffdrive": "zswarm.body.diffdrive:DiffDriveBody",
    "ros2": "zswarm.body.ros2:RosBody",
}
AGENTS_TABLE = "agents"  # [agents.<id>]: one agent's overrides


def known() -> dict[str, str]:
    """Every kind by name: the shipped ones, then those of installed packages' entry points."""
    import importlib.metadata  # only when a kind is not shipped: it costs a few MiB

    out = dict(BUILTIN)
    for ep in importlib.metadata.entry_points(group="zswarm.bodies"):
        out.setdefault(ep.name, ep.value)
    return out


def target(kind: str) -> str:
    """The ``module:attribute`` that `kind` names."""
    if kind in BUILTIN:
        return BUILTIN[kind]
    if ":" in kind:
        return kind
    kinds = known()
    if kind not in kinds:
        raise ParamError(
            f"--body {kind!r} is no known body ({', '.join(sorted(kinds))}) and no module:Class path"
        )
    return kinds[kind]


def resolve(kind: str) -> Any:
    """The class (or factory) `kind` names, its module imported."""
    path = target(kind)
    module_name, _, attr = path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ParamError(f"--body {kind}: cannot import {module_name}: {exc}") from None
    try:
        obj = getattr(module, attr)
    except AttributeError:
        raise ParamError(f"--body {kind}: {module_name} has no {attr!r}") from None
    if not (hasattr(obj, "from_setup") or callable(obj)):
        raise ParamError(f"--body {kind}: {path} is neither a class with from_setup nor a factory")
    return obj


def check(kind: str, setup: BodySetup) -> None:
    """Refuse a bad configuration of `kind` before anything opens (if the kind can tell)."""
    obj = resolve(kind)
    checker = getattr(obj, "check", None)
    if checker is not None:
        checker(setup)


def make(kind: str, setup: BodySetup) -> Body:
    obj = resolve(kind)
    factory = getattr(obj, "from_setup", obj)
    body: Body = factory(setup)
    return body


def _with_id(value: Any, agent_id: int) -> Any:
    if isinstance(value, str):
        return value.replace("{id}", str(agent_id))
    if isinstance(value, list):
        return [_with_id(v, agent_id) for v in value]
    if isinstance(value, dict):
        return {k: _with_id(v, agent_id) for k, v in value.items()}
    return value


def option_value(text: str) -> Any:
    """A `--body-option` value: a TOML value (``true``, ``0.5``, ``"a"``, ``[1, 2]``), else the text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def load_config(path: str | None, agent_id: int, options: Sequence[str] = ()) -> tuple[dict[str, Any], str]:
    """This agent's body table: the file's, its ``[agents.<id>]`` over it, the options over
    both, ``{id}`` filled in; and a name for it in messages."""
    data: dict[str, Any] = {}
    source = "--body-option" if options else "the body's configuration"
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ParamError(f"--body-config {path}: {exc}") from None
        source = f"--body-config {path}"
    per_agent = data.pop(AGENTS_TABLE, {})
    if not isinstance(per_agent, dict) or not all(isinstance(v, dict) for v in per_agent.values()):
        raise ParamError(f"{source}: [{AGENTS_TABLE}] holds one table per agent id, [{AGENTS_TABLE}.<id>]")
    bad = sorted(k for k in per_agent if not k.isdigit())
    if bad:
        raise ParamError(f"{source}: [{AGENTS_TABLE}.{bad[0]}] is not an agent id")
    data.update(per_agent.get(str(agent_id), {}))
    for opt in options:
        key, eq, value = opt.partition("=")
        if not eq or not key.strip():
            raise ParamError(f"--body-option {opt!r} is not KEY=VALUE")
        data[key.strip()] = option_value(value.strip())
    return _with_id(data, agent_id), source
