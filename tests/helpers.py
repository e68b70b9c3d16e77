"""What several test folders share and no user of zswarm needs: hand-made
situations of the core, the option sets of the parity tests, a parameter
set as command-line flags (the public helpers are in `zswarm.testing`)."""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from zswarm.core import agents as rules
from zswarm.core.one_agent import Row, decide_one, shared_memory_one, sight_one
from zswarm.core.state import NONE, Agents, Targets, World
from zswarm.params import Params

if TYPE_CHECKING:
    from zswarm import doctor


def agents_at(positions: list[tuple[float, float]], params: Params) -> Agents:
    """Fresh agents (no memory, zero velocity) at the given positions."""
    n = len(positions)
    return Agents(
        ids=np.arange(n, dtype=np.int64),
        x=np.array(positions, dtype=np.float64),
        v=np.zeros((n, 2)),
        a_r=np.full(n, params.a_r_min),
        p_self=np.zeros((n, 2)),
        t_self=np.full(n, NONE, dtype=np.int64),
        p_att=np.zeros((n, 2)),
        t_att=np.full(n, NONE, dtype=np.int64),
        tracking=np.zeros(n, dtype=np.bool_),
    )


def targets_at(positions: list[tuple[float, float]], heading: tuple[float, float] = (1.0, 0.0)) -> Targets:
    J = len(positions)
    return Targets(
        y=np.array(positions, dtype=np.float64),
        heading=np.tile(np.array(heading, dtype=np.float64), (J, 1)),
        waypoint=np.array(positions, dtype=np.float64) + 5.0,
        waypoint_age=np.zeros(J, dtype=np.int64),
        contacts=np.zeros(J, dtype=np.int64),
        dash=np.zeros(J, dtype=np.int64),
    )


def world_of(agents: Agents, targets: Targets, t: int = 0) -> World:
    return World(t=t, agents=agents, targets=targets)


def decide_all(a: Agents, t: int, params: Params) -> Agents:
    """Steps 4 to 8 for every agent from one snapshot, as core.step does."""
    share_p, share_t = rules.shared_memory(a.p_self, a.t_self, a.p_att, a.t_att, t, params)
    cands = rules.Candidates(ids=a.ids, x=a.x, share_p=share_p, share_t=share_t)
    return rules.decide(a, cands, t, params)


def with_sighting(a: Agents, i: int, where: tuple[float, float], t: int) -> Agents:
    p_self = a.p_self.copy()
    t_self = a.t_self.copy()
    p_self[i] = where
    t_self[i] = t
    return Agents(**{**a.__dict__, "p_self": p_self, "t_self": t_self})


# Option sets under which every engine must give the same bits: together they
# take every value of every option of Params (test_engine checks that), and
# each is busy enough that targets are found and sightings shared.
PARITY_OPTIONS: list[dict[str, object]] = [
    {},
    {"policy": "nonevasive", "v_target": 0.1},
    {"evasion": "literal", "v_target": 0.3},
    {"share": "relay", "speed_limit": "normalise", "n_targets": 3, "turn_limit": 30.0},
    {"omega": 1.0, "c": 0.5, "memory": 0, "placement": "centre", "k": 1, "n_agents": 12},
    {"k": 49, "memory": 200, "n_targets": 2, "policy": "nonevasive", "a_r_rule": "bounded"},
    {"n_agents": 12, "k": 4, "arena": 6.0, "rho": 0.8, "share": "relay", "memory": 3, "a_r_rule": "bounded"},
    {"n_agents": 12, "k": 11, "arena": 6.0, "rho": 0.8, "d": 16, "policy": "nonevasive", "memory": 200},
    {"n_agents": 150, "k": 12, "arena": 40.0},
    {"evasive_start": "waypoints", "n_agents": 12, "k": 4, "arena": 6.0, "rho": 0.8, "v_target": 0.3},
    {"update": "sequential", "memory": 50, "share": "relay", "n_targets": 2},
    {"update": "sequential", "n_agents": 12, "k": 11, "arena": 6.0, "rho": 0.8, "evasion": "literal"},
]


def assert_eventful(tracking: np.ndarray, what: str) -> None:
    """Over the steps of `tracking` (steps x agents), some agent stops
    tracking (the sighting it holds expires) and some starts (a target
    found, or found again): a run cut short still holds both."""
    stops = tracking[:-1] & ~tracking[1:]
    starts = ~tracking[:-1] & tracking[1:]
    assert stops.any() and starts.any(), f"{what}: too short to see a memory expire and a target found"


def parity_id(options: dict[str, object]) -> str:
    return ",".join(f"{k}={v}" for k, v in options.items()) or "defaults"


def parity_cases(steps: int, in_turn: int, large: int) -> list[Any]:
    """PARITY_OPTIONS as pytest cases of (options, steps), `steps` each but
    the two whose reference path costs most a step: the default run compares
    the first `in_turn` steps of 50 agents updated in turn (`update =
    sequential` at the default N: 50 one-row decisions a step) and the first
    `large` of the 150 agents (150 one-agent paths a step), and the slow set
    (pytest -m slow) all `steps` of both. Every step of every agent goes
    through the in-turn loop or the one-agent path, and the shorter run
    already holds what the longer one adds, agents' memories expiring and
    targets found again (a test that runs fewer steps checks it with
    `assert_eventful`), so a departure shows within it."""
    import pytest

    cases = []
    for options in PARITY_OPTIONS:
        n = int(options.get("n_agents", 50))  # type: ignore[call-overload]
        short = in_turn if options.get("update") == "sequential" and n == 50 else large if n >= 150 else None
        if short is None or short >= steps:
            cases.append(pytest.param(options, steps, id=parity_id(options)))
            continue
        cases.append(pytest.param(options, short, id=parity_id(options)))
        cases.append(
            pytest.param(options, steps, id=f"{parity_id(options)},steps={steps}", marks=pytest.mark.slow)
        )
    return cases


def one_agent_rows(agents: Agents) -> list[Row]:
    return [Row.from_agents(agents, i) for i in range(len(agents.ids))]


def one_agent_step(rows: list[Row], after: World, t: int, params: Params) -> list[Row]:
    """Steps 3 to 9 as the agent processes run them: each agent steps its own
    Row with `core.one_agent`, from the targets' new positions (after.targets)
    and the other rows; the world then moves it to after.agents.x."""
    seen = [(a, b) for a, b in after.targets.y.tolist()]
    rows = [sight_one(r, seen, t, params) for r in rows]
    offers = [shared_memory_one(r, t, params) for r in rows]
    ids = [r.id for r in rows]
    flat = [v for r, o in zip(rows, offers, strict=True) for v in (*r.x, *o[0])]
    share_t = [o[1] for o in offers]
    rows = [decide_one(r, ids, flat, share_t, t, params) for r in rows]
    new_x = after.agents.x.tolist()
    return [
        Row(r.id, (a, b), r.v, r.a_r, r.p_self, r.t_self, r.p_att, r.t_att, r.tracking)
        for r, (a, b) in zip(rows, new_x, strict=True)
    ]


def assert_same_agents(a: Agents, b: Agents, where: str) -> None:
    """Every field equal, bit for bit (0.0 and -0.0 told apart)."""
    for name in Agents.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        same = x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
        assert same, f"{where}: agents.{name} differs"


def assert_same_targets(a: Targets, b: Targets, where: str) -> None:
    for name in Targets.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        same = x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
        assert same, f"{where}: targets.{name} differs"


def rows_to_agents(rows: list[Row]) -> Agents:
    parts = [r.to_agents() for r in rows]
    return Agents(**{n: np.concatenate([getattr(p, n) for p in parts]) for n in Agents.__dataclass_fields__})


def param_args(params: dict[str, Any]) -> list[str]:
    """Parameters as the flags of a command (`{"n_agents": 5}` -> `["--n-agents", "5"]`)."""
    out = []
    for name, value in params.items():
        out += [f"--{name.replace('_', '-')}", str(value)]
    return out


def args_for(*argv: str) -> argparse.Namespace:
    """`zswarm doctor`'s flags, parsed and checked as the command does."""
    from zswarm import doctor

    parser = argparse.ArgumentParser()
    doctor.configure(parser)
    args = parser.parse_args(list(argv))
    doctor.check_arguments(args)
    return args


def by_status(checks: list[doctor.Check]) -> dict[str, list[str]]:
    """The doctor's lines by their status ("OK", "WARN", "FAIL", ...)."""
    out: dict[str, list[str]] = {}
    for c in checks:
        out.setdefault(c.status.value, []).append(c.line())
    return out


# `zswarm reproduce` at its smallest: every experiment, in seconds.
REPRO_TINY = [
    "--steps", "200",
    "--seeds", "2",
    "--ks", "1,3,5",
    "--speeds", "0.1,0.2",
    "--targets", "1,2",
    "--memories", "0,5,20",
    "--memories-mk", "0,20",
    "--robot-runs", "2",
    "--no-sensitivity",
]  # fmt: skip
REPRO_TINY_RUNS = 60  # distinct simulations of REPRO_TINY (shared points counted once)


class ProcessWatch:
    """Notes what the code it watches starts: a process (Python's audit events
    of subprocess, fork, spawn and exec, and multiprocessing's own spawn) or a
    Zenoh session. tests/conftest.py watches every test outside
    tests/integration/ with one."""

    EVENTS = frozenset(
        {"subprocess.Popen", "os.fork", "os.forkpty", "os.posix_spawn", "os.spawn", "os.exec", "os.system"}
    )

    def __init__(self) -> None:
        self.started: list[str] | None = None  # while watching: what was started
        self._installed = False

    def install(self) -> None:
        """Hook in, once per process (an audit hook cannot be removed; it does
        nothing while no test is watched)."""
        if self._installed:
            return
        self._installed = True
        sys.addaudithook(self._audit)
        import _posixsubprocess  # multiprocessing's spawn and forkserver start here, unaudited

        import zenoh

        fork_exec, zenoh_open = _posixsubprocess.fork_exec, zenoh.open

        def watched_fork_exec(*args: Any, **kwargs: Any) -> Any:
            self._note(f"a process ({_command(args[0])})")
            return fork_exec(*args, **kwargs)

        def watched_open(*args: Any, **kwargs: Any) -> Any:
            self._note("a Zenoh session")
            return zenoh_open(*args, **kwargs)

        _posixsubprocess.fork_exec = watched_fork_exec
        zenoh.open = watched_open

    def _note(self, what: str) -> None:
        if self.started is not None and what not in self.started:
            self.started.append(what)

    def _audit(self, event: str, args: tuple[Any, ...]) -> None:
        if event in self.EVENTS and self.started is not None:
            argv = args[1] if event in ("subprocess.Popen", "os.posix_spawn") and len(args) > 1 else None
            self._note(f"a process ({_command(argv) if argv is not None else event})")

    @contextlib.contextmanager
    def watching(self) -> Iterator[list[str]]:
        self.started = []
        try:
            yield self.started
        finally:
            self.started = None

    @contextlib.contextmanager
    def looking_away(self) -> Iterator[None]:
        """Note nothing meanwhile (for a test of a watch itself)."""
        started, self.started = self.started, None
        try:
            yield
        finally:
            self.started = started


def _command(argv: Any) -> str:
    if isinstance(argv, str | bytes):
        return argv if isinstance(argv, str) else argv.decode(errors="replace")
    try:
        words = [w.decode(errors="replace") if isinstance(w, bytes) else str(w) for w in argv]
    except TypeError:
        return repr(argv)
    shown = " ".join(w if len(w) <= 60 else w[:57] + "..." for w in words[:4])
    return shown + (" ..." if len(words) > 4 else "")


# A team's own body, outside zswarm: a holonomic body that counts its commands.
TEAM_BODY = """
from zswarm.body.holonomic import HolonomicBody


class CountingBody(HolonomicBody):
    tick_hz = 2.0

    @classmethod
    def check(cls, setup):
        if "gain" not in setup.config:
            raise ValueError(f"{setup.source}: a counting body needs a gain")

    @classmethod
    def from_setup(cls, setup):
        body = cls(setup.params, setup.start)
        body.gain, body.name, body.commands = setup.config["gain"], setup.config.get("name"), 0
        return body

    def command(self, vx, vy, now):
        self.commands += 1
        super().command(vx * self.gain, vy * self.gain, now)


def make(setup):
    return CountingBody.from_setup(setup)
"""
