"""Fault plans: loading, validation messages, seeded targets, chaos, outages."""

from __future__ import annotations

import itertools
import random
from pathlib import Path

import numpy as np
import pytest

from zswarm.faults import plan
from zswarm.faults.plan import FaultPlan, PlanError

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "deploy" / "faults" / "example.toml"


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "plan.toml"
    path.write_text(text)
    return path


def test_the_example_plan_loads_and_resolves() -> None:
    p = plan.load(EXAMPLE)
    assert p.seed == 7 and len(p.entries) == 8
    p.check(10)
    faults = p.schedule(10)
    assert [f.action for f in faults] == [
        "kill", "freeze", "stop", "restart", "delay", "loss", "partition", "heal",
    ]  # fmt: skip
    assert faults[0].subjects == ("agent/3", "agent/7") and faults[0].restart_after_s == 2.0
    assert len(faults[1].subjects) == 2  # 20 % of 10
    assert faults[3].subjects == ("monitor",)
    assert faults[4].ms == 50.0 and faults[4].jitter_ms == 5.0 and faults[5].pct == 10.0
    assert faults[0].detail()["group"] == "3,7"
    assert p.network_agents(10) == [0, 2, 4, 5]


def test_a_fraction_is_a_seeded_draw_of_the_alive_agents() -> None:
    p = plan.from_dict({"seed": 3, "fault": [{"at_tick": 1, "action": "kill", "target": "fraction:0.3"}]})
    first = p.schedule(20)[0].subjects
    assert first == p.schedule(20)[0].subjects and len(first) == 6
    alive = [1, 4, 5, 8, 9]
    drawn = p.schedule(20, alive)[0].agent_ids()
    assert len(drawn) == 2 and set(drawn) <= set(alive)  # round(0.3 * 5)
    other = plan.from_dict({"seed": 4, "fault": [{"at_tick": 1, "action": "kill", "target": "fraction:0.3"}]})
    assert other.schedule(20)[0].subjects != first
    # global random state is left alone
    random.seed(1)
    np.random.seed(1)
    before = (random.random(), np.random.random())
    random.seed(1)
    np.random.seed(1)
    p.schedule(20)
    assert (random.random(), np.random.random()) == before


def test_chaos_is_repeatable_and_has_its_rate() -> None:
    p = plan.from_dict({"seed": 11, "chaos": {"rate_per_min": 60, "actions": ["kill", "freeze", "delay"]}})
    a = p.chaos_faults(10, until_s=600)
    assert a == p.chaos_faults(10, until_s=600)
    assert 480 < len(a) < 720  # Poisson, mean 600
    assert {f.action for f in a} == {"kill", "freeze", "delay"}
    assert {s for f in a for s in f.subjects} == {f"agent/{i}" for i in range(10)}
    times = [f.at_s or 0.0 for f in a]
    assert all(x < y for x, y in itertools.pairwise(times))
    # a longer horizon only adds faults at the end
    assert p.chaos_faults(10, until_s=900)[: len(a)] == a
    assert plan.from_dict({"seed": 12, "chaos": {"rate_per_min": 60}}).chaos_faults(10, 600) != a
    assert p.with_chaos(6).chaos is not None and p.with_chaos(6).chaos.actions == ("kill", "freeze", "delay")
    with pytest.raises(PlanError, match="needs an end"):
        p.chaos_faults(10)


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ('[[fault]]\nat_tick = 5\naction = "explode"\ntarget = "world"', "number 1, field action"),
        ('[[fault]]\naction = "kill"\ntarget = "world"', "exactly one of at_tick and at_s"),
        ('[[fault]]\nat_tick = 5\nat_s = 1.0\naction = "kill"\ntarget = "world"', "exactly one"),
        ('[[fault]]\nat_tick = -1\naction = "kill"\ntarget = "world"', "field at_tick"),
        ('[[fault]]\nat_tick = 1.5\naction = "kill"\ntarget = "world"', "field at_tick: must be an integer"),
        (
            '[[fault]]\nat_tick = 99999999999999999999\naction = "kill"\ntarget = "world"',
            "field at_tick: must be in",
        ),
        ('[[fault]]\nat_s = 1e300\naction = "kill"\ntarget = "world"', "field at_s: must be in"),
        ('[[fault]]\nat_s = nan\naction = "kill"\ntarget = "world"', "field at_s: must be a number"),
        ('[[fault]]\nat_tick = 5\naction = "freeze"\ntarget = "hub"\nduration_s = 1e300', "field duration_s"),
        ('[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "agents:1,x"', "field target"),
        ('[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "agents:1,1"', "distinct"),
        ('[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "fraction:1.5"', "field target"),
        ('[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "moon"', "'moon' is not a target"),
        ('[[fault]]\nat_tick = 5\naction = "kill"', "field target: missing"),
        ('[[fault]]\nat_tick = 5\naction = "delay"\ntarget = "agents:1"', "field ms"),
        ('[[fault]]\nat_tick = 5\naction = "delay"\ntarget = "agents:1"\nms = -3', "field ms: must be in"),
        ('[[fault]]\nat_tick = 5\naction = "loss"\ntarget = "agents:1"\npct = 150', "field pct"),
        ('[[fault]]\nat_tick = 5\naction = "delay"\ntarget = "world"\nms = 5', "world is not an agent"),
        ('[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "world"\nduration_s = 1', "duration_s: only"),
        ('[[fault]]\nat_tick = 5\naction = "freeze"\ntarget = "hub"\nrestart_after_s = 1', "restart_after_s"),
        ('[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "hub"\ntick = 3', "unknown field 'tick'"),
        (
            '[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "hub"\n[[fault]]\nat_s = "x"\n'
            'action = "kill"\ntarget = "hub"',
            "number 2, field at_s",
        ),
        ('seed = "seven"', "field seed"),
        ("speed = 3", "unknown top-level field 'speed'"),
        ('[chaos]\nactions = ["kill"]', "[chaos], field rate_per_min: missing"),
        ('[chaos]\nrate_per_min = 5\nactions = ["heal"]', "[chaos], field actions"),
        ('[chaos]\nrate_per_min = 5\nactions = ["delay"]\ntargets = ["agents", "hub"]', "targets"),
        ("[chaos]\nrate_per_min = 0", "field rate_per_min"),
        ("[[fault]\n", "not valid TOML"),
    ],
)
def test_a_bad_plan_is_refused_naming_the_entry_and_field(tmp_path: Path, text: str, named: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(PlanError) as err:
        plan.load(path)
    assert named in str(err.value) and str(path) in str(err.value)


def test_files_that_are_not_plans_are_refused(tmp_path: Path) -> None:
    with pytest.raises(PlanError, match="does not exist"):
        plan.load(tmp_path / "nope.toml")
    with pytest.raises(PlanError, match="is a directory"):
        plan.load(tmp_path)
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(PlanError, match="not a text"):
        plan.load(tmp_path / "bin.toml")


def test_check_refuses_what_the_run_does_not_have() -> None:
    p = plan.load(EXAMPLE)
    with pytest.raises(PlanError, match="agent 7 does not exist"):
        p.check(5)
    with pytest.raises(PlanError, match="no monitor"):
        p.check(10, services=("world", "router"))


def test_agent_outages_say_what_the_simulator_can_model() -> None:
    p = plan.from_dict({
        "seed": 1,
        "fault": [
            {"at_tick": 10, "action": "kill", "target": "agents:1", "restart_after_s": 0.5},
            {"at_tick": 20, "action": "stop", "target": "agents:2"},
            {"at_s": 1.0, "action": "freeze", "target": "agents:3", "duration_s": 0.25},
            {"at_tick": 5, "action": "restart", "target": "agents:4"},
            {"at_tick": 5, "action": "delay", "target": "agents:5", "ms": 10},
            {"at_tick": 5, "action": "kill", "target": "world"},
            {"at_tick": 30, "action": "partition", "target": "agents:0,6"},
            {"at_tick": 40, "action": "heal"},
            {"at_tick": 12, "action": "kill", "target": "agents:1"},  # already out: no second outage
        ],
    })  # fmt: skip
    assert plan.agent_outages(p, 8, tick_s=0.1) == [
        (0, 30, 40), (1, 10, 15), (2, 20, None), (3, 10, 13), (4, 5, 6), (6, 30, 40),
    ]  # fmt: skip
    chaos = FaultPlan(seed=2).with_chaos(30)
    outs = plan.agent_outages(chaos, 5, tick_s=0.05, ticks=2000)
    assert outs == plan.agent_outages(chaos, 5, tick_s=0.05, ticks=2000) and outs
    assert all(0 <= a < 5 and 0 <= t0 < 2000 for a, t0, _ in outs)
    with pytest.raises(ValueError, match="tick_s"):
        plan.agent_outages(p, 8, tick_s=0)
