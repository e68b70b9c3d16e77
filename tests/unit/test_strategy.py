"""The strategy plug-in: naming and loading, what a decision sees and may
return, its state and draws, the reference driver against the in-memory
live swarm, and `zswarm sim`, `compare` and `up` with a strategy from
outside the package (docs/strategy.md, "Your own strategy")."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import random
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from strategy_plugins import write_example

from zswarm.cli import main
from zswarm.core import drive, one_agent, phases, rng, strategy
from zswarm.core.constants import NONE
from zswarm.core.membership import Membership
from zswarm.core.seeds import derive_seed
from zswarm.core.state import initial_world
from zswarm.net.agent_step import AgentStep, CandidateRows
from zswarm.net.memory_swarm import MemorySwarm
from zswarm.params import STRATEGIES, ParamError, Params, add_param_arguments, params_from_args, toml_text
from zswarm.sim import engine, reference
from zswarm.sim.runner import run_many, run_one
from zswarm.wire import Obs, State

# A small arena, so that targets are found, sightings shared and tracking
# states change (the in-memory swarm's parity setting).
BUSY = {"n_agents": 10, "k": 5, "memory": 20, "arena": 8.0, "policy": "evasive", "steps": 300, "seed": 5}


@pytest.fixture
def example(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """The example of docs/strategy.md as a module outside the package, importable here."""
    name = write_example(tmp_path / "plugins")
    monkeypatch.syspath_prepend(str(tmp_path / "plugins"))
    return name


def plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, module: str, source: str) -> None:
    (tmp_path / f"{module}.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))


# ------------------------------------------------------------------ naming and loading
def test_the_shipped_strategies_are_the_parameters_and_each_loads() -> None:
    assert set(STRATEGIES) == {"paper", *strategy.SHIPPED}
    assert strategy.load("paper") is strategy.PAPER and strategy.PAPER.trusted
    for name in strategy.SHIPPED:
        rule = strategy.load(name)
        assert rule.name == name and not rule.trusted and strategy.load(name) is rule


@pytest.mark.parametrize("value", ["", "nope", "a:", ":b", "a b:c", "a:b:c", "1a:b", "a.:b"])
def test_the_parameter_refuses_what_names_no_strategy(value: str) -> None:
    with pytest.raises(
        ParamError, match=r"strategy=.*is not allowed: one of paper, cmommt, levy, or module:attr"
    ):
        Params(strategy=value)


def test_the_parameter_travels_in_toml_and_flags(tmp_path: Path) -> None:
    p = Params(strategy="team.rules:Mine.v2")
    path = tmp_path / "params.toml"
    path.write_text(toml_text(p))
    assert Params.from_toml(path) == p
    parser = argparse.ArgumentParser()
    add_param_arguments(parser)
    assert params_from_args(parser.parse_args(["--strategy", "cmommt"])).strategy == "cmommt"
    assert Params.from_dict({"k": 3}).strategy == "paper"  # records of runs before the parameter


@pytest.mark.parametrize(
    ("source", "name", "said"),
    [
        (None, "nosuch_module:X", "no module named 'nosuch_module'"),
        ("import nosuch_dependency\n", "plug_dep:X", "importing plug_dep failed: No module named"),
        ("raise RuntimeError('broken')\n", "plug_raises:X", "plug_raises raised RuntimeError: broken"),
        ("X = 1\n", "plug_attr:Nope", "has no 'Nope'"),
        ("class X:\n    pass\n", "plug_nodecide:X", "X has no decide(view, state) method"),
        ("class X:\n    def __init__(self, a):\n        pass\n    def decide(self, v, s):\n        pass\n",
         "plug_init:X", "made with no arguments"),
    ],
)  # fmt: skip
def test_a_strategy_that_cannot_load_is_refused_saying_why(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, source: str | None, name: str, said: str
) -> None:
    if source is not None:
        plugin(tmp_path, monkeypatch, name.partition(":")[0], source)
    with pytest.raises(strategy.StrategyError) as err:
        strategy.load(name)
    assert said in str(err.value) and repr(name) in str(err.value)
    if source is None:
        assert "PYTHONPATH" in str(err.value)


def test_a_class_an_instance_and_an_object_without_start_all_load(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    plugin(tmp_path, monkeypatch, "plug_forms", (
        "class Stay:\n"
        "    def decide(self, view, state):\n"
        "        return view.me.replace(v=(0.0, 0.0)), state\n"
        "INSTANCE = Stay()\n"
        "class Nested:\n"
        "    Inner = Stay\n"
    ))  # fmt: skip
    for name in ("plug_forms:Stay", "plug_forms:INSTANCE", "plug_forms:Nested.Inner"):
        rule = strategy.load(name)
        assert rule.start(3, Params()) is None


# ------------------------------------------------------------------ what a decision sees and returns
def small_view(t: int = 7) -> strategy.View:
    """Agent 1 of three, at step t, with its own sighting and agent 2 offering one."""
    me = one_agent.Row(1, (2.0, 2.0), (0.05, 0.0), 2.0, (2.5, 2.0), t, (0.0, 0.0), NONE, False)
    ids = [0, 1, 2]
    rows = [1.0, 1.0, 0.0, 0.0, 2.0, 2.0, 2.5, 2.0, 4.0, 1.0, 4.5, 1.5]
    return strategy.View(
        t, Params(n_agents=3, k=2, arena=8.0), me, ids, rows, [NONE, t, t - 1], [(0, 2.5, 2.0)]
    )


def returning(out: Any) -> strategy.Rule:
    return strategy.Rule("test:Rule", lambda view, state: out(view), lambda i, p: None)


@pytest.mark.parametrize(
    ("out", "said"),
    [
        (lambda v: v.me, "decide returned Row, not (row, state)"),
        (lambda v: ("row", None), "decide returned str as its row, not a Row"),
        (lambda v: (v.me.replace(x=(3.0, 3.0)), None), "position x changed"),
        (lambda v: (v.me.replace(id=2), None), "id or position x changed"),
        (lambda v: (v.me.replace(p_self=(1.0, 1.0)), None), "own sighting (p_self, t_self) changed"),
        (lambda v: (v.me.replace(t_self=3), None), "own sighting (p_self, t_self) changed"),
        (lambda v: (v.me.replace(v=(math.nan, 0.0)), None), "v=nan is not a finite number"),
        (lambda v: (v.me.replace(v=(True, 0.0)), None), "v=True is not a finite number"),
        (lambda v: (v.me.replace(v=(0.1,)), None), "is not a pair of numbers"),
        (lambda v: (v.me.replace(a_r=math.inf), None), "a_r=inf is not a finite number"),
        (lambda v: (v.me.replace(tracking=1), None), "tracking=1 is not a bool"),
        (lambda v: (v.me.replace(p_att=(3.0, 3.0), t_att=6), None), "nor a sighting the agent knows"),
        (lambda v: (v.me.replace(p_att=(4.5, 1.5), t_att=7), None), "neither NONE nor"),  # its stamp is 6
        (lambda v: (v.me.replace(t_att=7.0), None), "t_att=7.0 is not an int"),
        (lambda v: 1 / 0, "decide raised ZeroDivisionError"),
    ],
)  # fmt: skip
def test_what_no_agent_may_return_is_refused_naming_the_tick_and_agent(out: Any, said: str) -> None:
    with pytest.raises(strategy.StrategyError) as err:
        strategy.decide(returning(out), small_view(), None)
    assert "strategy 'test:Rule' at tick 7, agent 1: " in str(err.value) and said in str(err.value)


@pytest.mark.parametrize(
    "changes",
    [
        {"v": (0.05, -0.05), "tracking": True},
        {"p_att": (2.5, 2.0), "t_att": 7, "tracking": True},  # its own sighting
        {"p_att": (2.5, 2.0), "t_att": 7, "t_self": NONE},  # agent 2's offer, its own forgotten
        {"p_att": (4.5, 1.5), "t_att": 6},  # agent 2's offer of step 6
        {"p_att": (9.0, -1.0), "t_att": NONE},  # no point: its coordinates do not matter
    ],
)
def test_what_an_agent_may_do_passes_unchanged(changes: dict[str, Any]) -> None:
    view = small_view()
    row = view.me.replace(**changes)
    got, state = strategy.decide(returning(lambda v: (row, "next")), view, None)
    assert got is row and state == "next"


def test_whole_numbers_are_made_floats_exactly() -> None:
    view = small_view()
    got, _ = strategy.decide(returning(lambda v: (v.me.replace(v=[0, 1], a_r=3), None)), view, None)
    assert got.v == (0.0, 1.0) and type(got.v[0]) is float and got.a_r == 3.0 and type(got.a_r) is float


def test_the_views_helpers_read_the_candidates_rows() -> None:
    view = small_view()
    assert view.others() == [
        strategy.Peer(0, (1.0, 1.0), (0.0, 0.0), NONE),
        strategy.Peer(2, (4.0, 1.0), (4.5, 1.5), 6),
    ]
    assert [p.id for p in view.nearest(2)] == [0, 2] and [p.id for p in view.nearest(1)] == [0]
    assert view.fresh(7 - 20) and not view.fresh(7 - 21) and not view.fresh(NONE)


def test_draws_are_a_pure_function_of_seed_draw_agent_and_step() -> None:
    view = small_view()
    before = random.getstate(), np.random.get_state()
    draws = [view.uniform(j) for j in range(4)]
    assert random.getstate() == before[0] and all(
        np.array_equal(a, b) for a, b in zip(np.random.get_state(), before[1], strict=True)
    )  # no global random state
    assert draws == [view.uniform(j) for j in range(4)] and len(set(draws)) == 4
    want = [float(rng.uniform(view.params.seed, rng.STRATEGY + j, 1, 7)[0]) for j in range(4)]
    assert draws == want  # the array version's bits, as the engine's streams
    assert small_view(t=8).uniform(0) != draws[0]
    assert replace(view, params=view.params.replace(seed=1)).uniform(0) != draws[0]
    with pytest.raises(strategy.StrategyError, match="j=-1"):
        view.uniform(-1)


# ------------------------------------------------------------------ state
COUNTER = (
    "class Count:\n"
    "    def start(self, agent_id, params):\n"
    "        return 0\n"
    "    def decide(self, view, n):\n"
    "        return view.me.replace(v=(0.001 * (n % 7), 0.0)), n + 1\n"
)


def test_a_tick_decided_again_starts_from_the_same_state(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    plugin(tmp_path, monkeypatch, "plug_count", COUNTER)
    p = Params(n_agents=3, k=2, arena=8.0, strategy="plug_count:Count")
    step = AgentStep(1, p)
    none3 = (0.0, 0.0, NONE)
    others = [State(0, i, (1.0 + i, 1.0), 2.0, False, none3, none3) for i in (0, 2)]
    for t in range(3):
        own = step.observe(Obs(t, 1, (2.0, 2.0), (), (0, 1, 2), t == 0, True, 1.0))
        cands = CandidateRows.of_states([own, *others])
        before = step.mem
        first = step.decide(t, cands)
        step.mem = before  # as an attested decision does before it decides again
        again = step.decide(t, cands)
        assert first == again and step.state == t + 1
        assert first.v == (0.001 * t, 0.0)


def test_an_agent_that_rejoins_starts_its_strategy_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    plugin(tmp_path, monkeypatch, "plug_count", COUNTER)
    p = Params(n_agents=4, k=2, arena=8.0, strategy="plug_count:Count")
    rule = strategy.load(p.strategy)
    world = drive.initial(p, rule)
    alive = np.array([True, True, False, True])
    for _ in range(5):
        world, _ = drive.step(world, rule, p, alive)
    assert world.states == [5, 5, 0, 5]
    everyone = np.ones(4, dtype=np.bool_)
    world, _ = drive.step(world, rule, p, everyone, joined=~alive)
    world, _ = drive.step(world, rule, p, everyone, joined=np.zeros(4, dtype=np.bool_))
    assert world.states == [7, 7, 2, 7]


# ------------------------------------------------------------------ the driver against the live logic
@pytest.mark.parametrize("name", ["example", "cmommt", "levy"])
@pytest.mark.parametrize("hub", [False, True], ids=["direct", "hub"])
def test_the_in_memory_live_swarm_equals_the_reference_driver_bit_for_bit(
    request: pytest.FixtureRequest, name: str, hub: bool
) -> None:
    """The real logic, wiring and reactor of every process over the in-memory
    bus, each agent deciding with the strategy, against the driver."""
    strategy_name = request.getfixturevalue("example") if name == "example" else name
    p = Params.from_dict({**BUSY, "strategy": strategy_name})
    ref = reference.run(p, record=True)
    assert ref.trace is not None and ref.covered > 0 and ref.engaged > 0, "too quiet to test parity"
    assert ref.trace.tracking.any(axis=1).sum() < p.steps, "S never changes"
    sw = MemorySwarm(p, hub=hub)
    sw.run()
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(p.steps))
    for r in tk:
        assert r["late"] == [] and "dropped" not in r, r
        assert np.array(r["x"]).tobytes() == ref.trace.x[r["t"]].tobytes(), f"tick {r['t']} differs"
    summary = sw.world.summary()
    assert (summary["covered"], summary["engaged"]) == (ref.covered, ref.engaged)
    assert sw.clock.now == 0.0, "no deadline was ever waited for"


def test_the_engine_and_the_array_step_refuse_another_strategy() -> None:
    p = Params(n_agents=5, k=2, steps=10, strategy="levy")
    with pytest.raises(ParamError, match="numba engine runs the paper's strategy only"):
        engine.run(initial_world(p), p, 3)
    with pytest.raises(ParamError, match="numba engine runs the paper's strategy only"):
        engine.run_members(initial_world(p), p, 3, Membership(5))
    with pytest.raises(ParamError, match="reference step runs the paper's strategy only"):
        phases.step(initial_world(p), p)


def test_run_one_runs_another_strategy_in_the_reference_driver_with_faults() -> None:
    from zswarm.sim.runner import SimFaults

    p = Params.from_dict({**BUSY, "strategy": "levy", "steps": 120})
    members = Membership.of(p.n_agents, [(2, 30, 60), (7, 0, 50)])
    got = run_one(p, faults=SimFaults(members))
    ref = reference.run(p, members=members)
    assert got.engine == "reference" and (got.covered, got.engaged) == (ref.covered, ref.engaged)
    assert got.to_dict()["engine"] == "reference" and got.faults is not None
    assert run_one(p.replace(strategy="paper")).engine == "numba"


# ------------------------------------------------------------------ the commands
def test_compare_pairs_the_strategies_by_seed(example: str) -> None:
    flags = ["--agents", "10", "--k", "5", "--arena", "8", "--steps", "150", "--seeds", "3", "--seed", "2",
             "--workers", "1", "--quiet"]  # fmt: skip
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["compare", "--strategies", f"paper,{example},cmommt", *flags, "--json"]) == 0
    doc = json.loads(out.getvalue())
    seeds = [derive_seed(2, {}, r) for r in range(3)]
    assert doc["seeds"] == seeds and doc["baseline"] == "paper" and doc["level"] == 0.95
    assert [s["name"] for s in doc["strategies"]] == ["paper", example, "cmommt"]
    assert [s["engine"] for s in doc["strategies"]] == ["numba", "reference", "reference"]
    base = Params(n_agents=10, k=5, arena=8.0, steps=150)
    xi = {}
    for s in doc["strategies"]:
        assert [r["seed"] for r in s["runs"]] == seeds
        want = [run_one(base.replace(strategy=s["name"], seed=seed)).xi for seed in seeds]
        assert [r["xi"] for r in s["runs"]] == want
        xi[s["name"]] = want
        assert s["xi"]["mean"] == pytest.approx(sum(want) / 3) and s["xi"]["n"] == 3
    assert doc["strategies"][0]["xi_minus_baseline"] is None
    diff = doc["strategies"][1]["xi_minus_baseline"]
    assert diff["mean"] == pytest.approx(
        sum(a - b for a, b in zip(xi[example], xi["paper"], strict=True)) / 3
    )
    assert diff["lo"] <= diff["mean"] <= diff["hi"]
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert main(["compare", "--strategies", f"paper,{example}", *flags]) == 0
    lines = text.getvalue().splitlines()
    assert lines[0].startswith("zswarm compare: N = 10, T = 150, 3 seed(s) (the same for every strategy)")
    assert lines[1].split()[:4] == ["strategy", "engine", "Xi", "[95"]
    assert lines[2].split()[:2] == ["paper", "numba"] and lines[2].split()[-2:] == ["-", "-"]
    assert lines[3].split()[:2] == [example, "reference"]


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["--strategies", "paper,paper"], "named twice"),
        (["--strategies", "paper,,levy"], "an empty name"),
        (["--strategies", "paper,nosuch:X"], "no module named 'nosuch'"),
        (["--strategy", "levy"], "--strategy is one run's"),
        (["--seeds", "0"], "--seeds=0"),
        (["--level", "1.5"], "--level=1.5"),
    ],
)
def test_compare_refuses_bad_input_saying_what(argv: list[str], said: str) -> None:
    from zswarm.repro import compare

    parser = argparse.ArgumentParser()
    compare.configure(parser)
    args = parser.parse_args(["--agents", "5", "--k", "2", "--steps", "10", "--quiet", *argv])
    with pytest.raises(ParamError, match=said):
        compare.run(args)


def test_a_sweep_takes_strategies_as_an_axis(example: str) -> None:
    from zswarm.sim import sweep as sweeping

    assert sweeping.parse_axis(f"strategy=paper, {example}") == ("strategy", ["paper", example])
    runs = sweeping.expand(Params(n_agents=6, k=3, arena=8.0, steps=40), [("strategy", ["levy", example])], 1)
    assert [r.params.strategy for r in runs] == ["levy", example]


def test_a_sweeps_other_strategies_never_go_into_the_multi_run_engine() -> None:
    # The multi-run engine compiles the paper's strategy only: a block of
    # Lévy runs would silently be the paper's.
    from zswarm.sim import sweep as sweeping

    base = Params(n_agents=6, k=3, arena=8.0, steps=40)
    runs = sweeping.expand(base, [("strategy", ["paper", "levy"])], 8)
    batches = sweeping.batches(runs)
    assert sorted(len(b) for b in batches) == [1] * 8 + [8]
    (block,) = [b for b in batches if len(b) == 8]
    assert {r.params.strategy for r in block} == {"paper"}
    with pytest.raises(ParamError, match="reference driver"):
        run_many([replace(base, strategy="levy")])
