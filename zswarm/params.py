"""The parameter set: every default and option of the strategy, typed, frozen, validated.

The strategy and what each field means are in docs/strategy.md; a field's
`spec` metadata names its section there.

This module owns what a run is configured by. Nothing here runs anything: the
core, the simulator and the processes all take a `Params` and trust it, because
`Params.__post_init__` refuses every invalid value before anything starts.

Each field carries metadata (`help`, `spec`) from which the CLI flags, the
TOML loader and the README's parameter table are all derived, so the three
cannot drift apart.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

Policy = Literal["evasive", "nonevasive"]
Evasion = Literal["coast", "literal"]
ShareMode = Literal["own", "relay"]
SpeedLimit = Literal["clip", "normalise"]
Placement = Literal["uniform", "centre"]
ARRule = Literal["spec", "bounded"]
Update = Literal["sync", "sequential"]
EvasiveStart = Literal["coast", "waypoints"]

MAX_STEPS = 10**12  # bound of T and of M

# The strategies zswarm ships (`zswarm.core.strategy` loads them; a test
# keeps the two lists equal). Any other strategy is a plug-in, named
# "module:attr" (docs/strategy.md, "Your own strategy").
STRATEGIES = ("paper", "cmommt", "levy")
_DOTTED = r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*"
_PLUGIN = re.compile(f"{_DOTTED}:{_DOTTED}")


class ParamError(ValueError):
    """A parameter value that is not allowed; the message names it (and
    `field` the parameter, when it is one)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class ConfigError(ParamError):
    """A file named on the command line that cannot be read or is not what it
    should be (missing, a directory, not UTF-8 text, malformed); the message
    names the file and what is wrong with it."""


class StartError(RuntimeError):
    """A process cannot start for a reason outside its command line's syntax
    (a port in use, an address not on this machine); the message names it."""


def read_text_file(path: str | Path, what: str) -> str:
    """The text of a file given as `what` (a flag, say), or a ConfigError naming it."""
    if str(path) == "":
        raise ConfigError(f"{what}: an empty file name")
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{what} {path}: not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{what} {path}: is a directory, not a file") from None
    except OSError as exc:
        raise ConfigError(f"{what} {path}: cannot be read: {exc.strerror or exc}") from None
    if b"\x00" in raw:
        raise ConfigError(f"{what} {path}: a binary file, not text (a NUL byte at offset {raw.index(0)})")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{what} {path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})"
        ) from None


def check_output_file(path: str | Path, what: str) -> Path:
    """A file a process will write (now or at its end), checked before it
    starts: not a directory, in a directory that exists and where a file
    can be made (tried: a probe file is made and removed). ConfigError
    naming the file and what is wrong."""
    import os  # only for the processes that write files

    if str(path) == "":
        raise ConfigError(f"{what}: an empty file name")
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what} {path}: is a directory, not a file")
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise ConfigError(f"{what} {path}: {parent} is a file, not a directory")
    if not parent.is_dir():
        raise ConfigError(f"{what} {path}: the directory {parent} does not exist")
    probe = parent / f".{path.name}.{os.getpid()}.probe"
    try:
        probe.open("xb").close()
        probe.unlink()
    except OSError as exc:
        why = exc.strerror or str(exc)
        raise ConfigError(f"{what} {path}: no file can be written in {parent}: {why}") from None
    if path.exists() and not os.access(path, os.W_OK):
        raise ConfigError(f"{what} {path}: the file exists and cannot be written (permission denied)")
    return path


def _p(default: Any, help: str, spec: str, flag: str | None = None) -> Any:
    return field(default=default, metadata={"help": help, "spec": spec, "flag": flag})


@dataclass(frozen=True)
class Params:
    """One run's configuration. Units: lengths in arena units, time in steps."""

    n_agents: int = _p(50, "number of agents N", "World", "agents")
    arena: float = _p(25.0, "side L of the square arena", "World")
    rho: float | None = _p(None, "target radius; default L/25", "World")
    n_targets: int = _p(1, "number of targets J", "World", "targets")
    v_agent: float = _p(0.1, "agent speed limit v_a per step", "World")
    v_target: float = _p(0.2, "target speed v_o per step", "World")
    k: int = _p(20, "neighbours in the dynamic k-NN network, 1..N-1", "Step 4")
    memory: int = _p(20, "memory length M in steps (t_mem)", "Step 3, 5", "memory")
    omega: float = _p(2.0, "inertial weight (Algorithm 1 uses 1)", "Step 6")
    c: float = _p(2.0, "social weight (Algorithm 1 uses 0.5)", "Step 6")
    a_r_min: float = _p(2.0, "a_R,min: tracking lowers the repulsion strength a_R while above it", "Step 7")
    a_r_max: float = _p(12.0, "a_R,max: exploring raises a_R while below it", "Step 7")
    delta_track: float = _p(0.75, "a_R decrease per step while tracking", "Step 7")
    delta_explore: float = _p(0.1, "a_R increase per step while exploring", "Step 7")
    d: int = _p(6, "repulsion exponent d (an integer)", "Step 7")
    a_r_rule: ARRule = _p(
        "spec",
        "a_R update: spec (may end below a_r_min while tracking) or bounded to [a_r_min, a_r_max]",
        "Step 7",
    )
    policy: Policy = _p("evasive", "target policy", "Target policies")
    evasion: Evasion = _p(
        "coast", "evasive variant: coast (lineage) or literal (paper text)", "Target policies"
    )
    evasive_start: EvasiveStart = _p(
        "coast",
        "evasive target before its first contact: coast (lineage) or waypoints (paper text)",
        "Target policies",
    )
    t_limit: int = _p(10, "contact count that triggers a dash", "Target policies")
    t_evade: int = _p(30, "length of a dash in steps", "Target policies")
    waypoint_radius: float = _p(1.5, "a waypoint closer than this is redrawn", "Target policies")
    waypoint_period: int = _p(200, "a waypoint is redrawn after this many steps", "Target policies")
    turn_limit: float = _p(180.0, "target turn limit in degrees per step (180 = instant)", "Target policies")
    share: ShareMode = _p("own", "own: share own sightings; relay: multi-hop", "Step 5")
    speed_limit: SpeedLimit = _p("clip", "clip the speed to v_a, or normalise it to v_a", "Step 8")
    update: Update = _p(
        "sync",
        "sync: all decide from one snapshot, then move; sequential: one after another in id order, "
        "each moved before the next decides (the authors' code)",
        "One step",
    )
    placement: Placement = _p("uniform", "initial agent placement", "World")
    centre_radius: float | None = _p(
        None, "radius of the centre cluster (placement=centre); default L/10", "World"
    )
    strategy: str = _p(
        "paper",
        f"the agents' decision (steps 4-8): {', '.join(STRATEGIES)}, or module:attr of a plug-in",
        "Your own strategy",
    )
    steps: int = _p(100_000, "number of steps T", "World", "steps")
    seed: int = _p(0, "seed of every random stream", "Metrics")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            _check_type(f, value)
            # TOML and flags give 25 for 25.0: store floats as floats, so a
            # recorded run reads back equal to the one that ran.
            if isinstance(value, int) and _field_type(f) in (float, float | None):
                object.__setattr__(self, f.name, float(value))
        if self.rho is None:
            object.__setattr__(self, "rho", self.arena / 25.0)
        if self.centre_radius is None:
            object.__setattr__(self, "centre_radius", self.arena / 10.0)
        self._check_ranges()

    # Ranges are checked after types, so every comparison below is on a number.
    def _check_ranges(self) -> None:
        def need(ok: bool, name: str, allowed: str) -> None:
            if not ok:
                raise ParamError(f"{name}={getattr(self, name)!r} is not allowed: {allowed}", name)

        need(self.n_agents >= 2, "n_agents", "at least 2")
        need(1 <= self.k <= self.n_agents - 1, "k", f"an integer in [1, N-1] = [1, {self.n_agents - 1}]")
        need(self.arena > 0, "arena", "a positive length")
        rho = self.radius
        need(0 < rho < self.arena / 2, "rho", f"in (0, L/2) = (0, {self.arena / 2})")
        need(1 <= self.n_targets <= 16, "n_targets", "an integer in [1, 16]")
        # Targets must fit 2*rho apart when placed (docs/strategy.md, World).
        need(
            self.n_targets * math.pi * rho**2 < 0.25 * self.arena**2,
            "n_targets",
            "few enough targets to place 2*rho apart",
        )
        need(self.v_agent > 0, "v_agent", "a positive speed")
        need(self.v_target >= 0, "v_target", "a speed >= 0")
        # Far beyond any run, and it keeps stamp + M exact in int64 with an
        # empty memory slot (stamp NONE = -2**62) never counting as valid.
        need(0 <= self.memory <= MAX_STEPS, "memory", f"an integer number of steps in [0, {MAX_STEPS:.0e}]")
        need(self.c >= 0, "c", "a weight >= 0")
        need(0 < self.a_r_min <= self.a_r_max, "a_r_min", "in (0, a_r_max]")
        # Bounds that keep (alpha / R_FLOOR)**d finite (agents.R_FLOOR).
        need(self.a_r_max <= 1000, "a_r_max", "at most 1000")
        need(self.delta_track >= 0, "delta_track", "a step >= 0")
        need(self.delta_explore >= 0, "delta_explore", "a step >= 0")
        need(1 <= self.d <= 16, "d", "an integer in [1, 16]")
        need(self.t_limit >= 1, "t_limit", "an integer >= 1")
        need(self.t_evade >= 0, "t_evade", "an integer >= 0")
        need(self.waypoint_radius >= 0, "waypoint_radius", "a distance >= 0")
        need(self.waypoint_period >= 1, "waypoint_period", "an integer >= 1")
        need(0 < self.turn_limit <= 180, "turn_limit", "degrees in (0, 180]")
        need(
            self.centre_radius is not None and 0 < self.centre_radius <= self.arena / 2,
            "centre_radius",
            "in (0, L/2]",
        )
        need(1 <= self.steps <= MAX_STEPS, "steps", f"an integer in [1, {MAX_STEPS:.0e}]")
        need(0 <= self.seed < 2**63, "seed", "an integer in [0, 2**63)")
        need(
            self.update == "sync" or self.strategy == "paper",
            "update",
            "sync with a strategy other than the paper's (its driver decides every agent from one snapshot)",
        )

    def require_sync(self, driver: str) -> None:
        """Refuse `update = sequential` in a driver that moves the agents its
        own way (a robot's body, the live swarm): there every agent decides
        before any moves, and a sequential step would need N rounds a tick."""
        if self.update != "sync":
            raise ParamError(
                f"update={self.update!r} is not allowed in {driver}: agents updated one after another "
                'run in the simulator only (zswarm sim, sweep, reproduce); use update = "sync"',
                "update",
            )

    @property
    def radius(self) -> float:
        """rho as a float (it is never None after construction)."""
        assert self.rho is not None
        return self.rho

    def replace(self, **changes: Any) -> Params:
        """A copy with some fields changed, validated again."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Every parameter, resolved, JSON- and TOML-friendly."""
        # Every field is a scalar (str, int, float or None): a plain copy is
        # what dataclasses.asdict gives, without its deep copy of each value
        # (a reproduction's plan keys tens of thousands of runs by it).
        return {f.name: getattr(self, f.name) for f in _FIELDS}

    def digest(self) -> str:
        """A short digest of every parameter (16 hex digits of a BLAKE2b of
        them as sorted JSON): equal for equal parameters, so processes
        started apart can tell whether they run the same ones."""
        try:  # the built-in module: hashlib would load OpenSSL, 3.5 MiB more in every agent
            from _blake2 import blake2b
        except ImportError:  # pragma: no cover - a Python built without it
            from hashlib import blake2b
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return blake2b(text.encode(), digest_size=8).hexdigest()

    @classmethod
    def from_dict(cls, values: dict[str, Any], source: str = "parameters") -> Params:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            import difflib  # only to suggest a name: a process that starts never needs it

            close = [m for u in unknown for m in difflib.get_close_matches(u, names, n=1)]
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ParamError(
                f"unknown key(s) in {source}: {', '.join(unknown)}{hint}; allowed: {', '.join(sorted(names))}"
            )
        return cls(**values)

    @classmethod
    def from_toml(cls, path: str | Path, **overrides: Any) -> Params:
        """Load a TOML file (flat keys, or under a [params] table); overrides win."""
        text = read_text_file(path, "config file")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
        if set(data) == {"params"} and isinstance(data["params"], dict):
            data = data["params"]
        return cls.from_dict({**data, **overrides}, source=str(path))


def _allowed_values(tp: Any) -> tuple[str, ...] | None:
    args = get_args(tp)
    if args and all(isinstance(a, str) for a in args):
        return args
    return None


_FIELDS = dataclasses.fields(Params)
_FIELD_TYPES: dict[str, Any] = {}


def _field_type(f: dataclasses.Field[Any]) -> Any:
    if not _FIELD_TYPES:
        import typing

        _FIELD_TYPES.update(typing.get_type_hints(Params))
    return _FIELD_TYPES[f.name]


_KINDS: dict[str, tuple[Any, tuple[str, ...] | None, bool]] = {}  # a field's type, choices, optional


def _check_type(f: dataclasses.Field[Any], value: Any) -> None:
    known = _KINDS.get(f.name)
    if known is None:  # worked out once a field: every Params checks every field
        tp = _field_type(f)
        known = _KINDS[f.name] = (tp, _allowed_values(tp), type(None) in get_args(tp))
    tp, choices, optional = known
    if value is None and optional:
        return
    if choices is not None:
        if value not in choices:
            raise ParamError(f"{f.name}={value!r} is not allowed: one of {', '.join(choices)}")
        return
    if tp is str:
        if not isinstance(value, str):
            raise ParamError(f"{f.name}={value!r} is not allowed: a string is needed", f.name)
        if f.name == "strategy" and value not in STRATEGIES and not _PLUGIN.fullmatch(value):
            raise ParamError(
                f"strategy={value!r} is not allowed: one of {', '.join(STRATEGIES)}, or module:attr"
                " naming a plug-in (a module every process can import, and an object in it)",
                f.name,
            )
        return
    base = int if tp is int else float
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an integer" if base is int else "a number"
        raise ParamError(f"{f.name}={value!r} is not allowed: {kind} is needed")
    if base is int and not isinstance(value, int):
        raise ParamError(f"{f.name}={value!r} is not allowed: an integer is needed")
    if isinstance(value, float) and not math.isfinite(value):
        raise ParamError(f"{f.name}={value!r} is not allowed: a finite number is needed")


def flag_name(f: dataclasses.Field[Any]) -> str:
    return f.name.replace("_", "-")


def add_param_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per parameter (--n-agents, with short aliases like --agents)."""
    group = parser.add_argument_group("strategy parameters (defaults of docs/strategy.md)")
    group.add_argument("--config", metavar="FILE", help="TOML file of parameters; flags override it")
    for f in dataclasses.fields(Params):
        tp = _field_type(f)
        names = [f"--{flag_name(f)}"]
        alias = f.metadata.get("flag")
        if alias and alias != flag_name(f):
            names.append(f"--{alias}")
        choices = _allowed_values(tp)
        kind: Any = str if choices or tp is str else (int if tp is int else float)
        group.add_argument(
            *names,
            dest=f.name,
            type=kind,
            choices=choices,
            default=None,
            metavar=None if choices else ("NAME" if tp is str else f.name.upper()),
            help=f"{f.metadata['help']} (default {_default_text(f)})",
        )


def _default_text(f: dataclasses.Field[Any]) -> str:
    derived = {"rho": "L/25", "centre_radius": "L/10"}
    return derived.get(f.name, str(f.default))


def parameter_table() -> str:
    """The README's parameter table (a test keeps the README equal to it)."""
    rows = ["| parameter | flag | default | meaning | docs/strategy.md |", "|---|---|---|---|---|"]
    for f in dataclasses.fields(Params):
        alias = f.metadata.get("flag")
        flags = f"`--{flag_name(f)}`" + (f" / `--{alias}`" if alias and alias != flag_name(f) else "")
        rows.append(
            f"| `{f.name}` | {flags} | `{_default_text(f)}` | {f.metadata['help']} | {f.metadata['spec']} |"
        )
    return "\n".join(rows)


def params_from_args(args: argparse.Namespace, **fixed: Any) -> Params:
    """Params from parsed flags: TOML file first, then explicit flags, then `fixed`."""
    given = {
        f.name: getattr(args, f.name)
        for f in dataclasses.fields(Params)
        if getattr(args, f.name, None) is not None
    }
    given.update(fixed)
    config = getattr(args, "config", None)
    try:
        if config is not None:  # an empty name is refused, not taken for "no file"
            return Params.from_toml(config, **given)
        return Params.from_dict(given)
    except ParamError as exc:
        if exc.field == "k" and "k" not in given:  # k = 20 by default: N <= 20 needs the flag
            raise ParamError(f"{exc}; set it with --k", "k") from None
        raise


def toml_text(params: Params) -> str:
    """Params as flat TOML (every value is a finite number or a plain string)."""
    lines = ["# Resolved parameters of this run; every process loads this file (--config)."]
    for name, value in params.to_dict().items():
        lines.append(f"{name} = {json.dumps(value) if isinstance(value, str) else repr(value)}")
    return "\n".join(lines) + "\n"
