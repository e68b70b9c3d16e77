"""Parameters: defaults, validation with clear messages, TOML and flags."""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import pytest

from zswarm.params import ParamError, Params, add_param_arguments, params_from_args


def test_defaults_are_the_spec_defaults() -> None:
    p = Params()
    assert (p.n_agents, p.arena, p.radius, p.n_targets) == (50, 25.0, 1.0, 1)
    assert (p.v_agent, p.v_target, p.k, p.memory) == (0.1, 0.2, 20, 20)
    assert (p.omega, p.c, p.a_r_min, p.a_r_max, p.delta_track, p.delta_explore, p.d) == (
        2.0, 2.0, 2.0, 12.0, 0.75, 0.1, 6,
    )  # fmt: skip
    assert (p.policy, p.evasion, p.share, p.speed_limit, p.placement) == (
        "evasive", "coast", "own", "clip", "uniform",
    )  # fmt: skip
    assert (p.t_limit, p.t_evade, p.waypoint_radius, p.waypoint_period, p.turn_limit) == (
        10,
        30,
        1.5,
        200,
        180.0,
    )
    assert p.steps == 100_000
    assert Params(arena=50).radius == 2.0  # rho = L/25 unless given


@pytest.mark.parametrize(
    ("changes", "named"),
    [
        ({"k": 50}, "k=50"),
        ({"k": 0}, "k=0"),
        ({"n_agents": 10, "k": 10}, "k=10"),
        ({"v_agent": -0.1}, "v_agent=-0.1"),
        ({"v_target": math.nan}, "v_target=nan"),
        ({"v_agent": math.inf}, "v_agent=inf"),
        ({"rho": 0.0}, "rho=0.0"),
        ({"rho": -1.0}, "rho=-1.0"),
        ({"policy": "sneaky"}, "policy='sneaky'"),
        ({"share": "gossip"}, "share='gossip'"),
        ({"memory": -1}, "memory=-1"),
        ({"memory": 2.5}, "memory=2.5"),
        ({"memory": 2**62}, "memory="),
        ({"k": True}, "k=True"),
        ({"a_r_min": 5.0, "a_r_max": 4.0}, "a_r_min=5.0"),
        ({"n_targets": 0}, "n_targets=0"),
        ({"steps": 0}, "steps=0"),
        ({"steps": 10**13}, "steps="),
        ({"turn_limit": 0.0}, "turn_limit=0.0"),
        ({"update": "sequential", "strategy": "cmommt"}, "update='sequential'"),
    ],
)
def test_invalid_values_are_refused_with_the_name_and_value(changes: dict[str, object], named: str) -> None:
    with pytest.raises(ParamError) as err:
        Params(**changes)  # type: ignore[arg-type]
    assert named in str(err.value)
    assert "allowed" in str(err.value)


def test_params_are_frozen() -> None:
    with pytest.raises(AttributeError):
        Params().k = 3  # type: ignore[misc]


def test_toml_loads_and_unknown_keys_are_refused(tmp_path: Path) -> None:
    good = tmp_path / "good.toml"
    good.write_text('k = 7\narena = 30\npolicy = "nonevasive"\n')
    p = Params.from_toml(good)
    assert (p.k, p.arena, p.policy) == (7, 30.0, "nonevasive")
    assert isinstance(p.arena, float)
    table = tmp_path / "table.toml"
    table.write_text("[params]\nk = 9\n")
    assert Params.from_toml(table).k == 9
    bad = tmp_path / "bad.toml"
    bad.write_text("k = 7\nneighbours = 3\n")
    with pytest.raises(ParamError, match=r"unknown key.*neighbours"):
        Params.from_toml(bad)
    with pytest.raises(ParamError, match="not valid TOML"):
        (tmp_path / "broken.toml").write_text("k = = 3")
        Params.from_toml(tmp_path / "broken.toml")
    with pytest.raises(ParamError, match="not found"):
        Params.from_toml(tmp_path / "missing.toml")


def test_flags_override_the_config_file(tmp_path: Path) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text("k = 7\nmemory = 50\n")
    parser = argparse.ArgumentParser()
    add_param_arguments(parser)
    args = parser.parse_args(["--config", str(cfg), "--memory", "5", "--agents", "30"])
    p = params_from_args(args)
    assert (p.k, p.memory, p.n_agents) == (7, 5, 30)


def test_round_trip_through_dict() -> None:
    p = Params(k=3, rho=0.5, share="relay", seed=99)
    assert Params.from_dict(p.to_dict()) == p
    # to_dict copies the fields without dataclasses.asdict's deep copy: every value is a scalar.
    assert p.to_dict() == dataclasses.asdict(p) and list(p.to_dict()) == list(dataclasses.asdict(p))
    assert all(v is None or type(v) in (str, int, float) for v in p.to_dict().values())


def test_readme_parameter_table_is_the_generated_one() -> None:
    from zswarm.params import parameter_table

    readme = (Path(__file__).parents[2] / "README.md").read_text()
    assert parameter_table() in readme


def test_example_config_loads() -> None:
    path = Path(__file__).parents[2] / "deploy" / "examples" / "paper-defaults.toml"
    assert Params.from_toml(path) == Params()


def test_a_r_rule_from_flag_and_toml_and_recorded(tmp_path: Path) -> None:
    assert Params().a_r_rule == "spec"
    parser = argparse.ArgumentParser()
    add_param_arguments(parser)
    assert params_from_args(parser.parse_args(["--a-r-rule", "bounded"])).a_r_rule == "bounded"
    cfg = tmp_path / "run.toml"
    cfg.write_text('a_r_rule = "bounded"\n')
    p = Params.from_toml(cfg)
    assert p.a_r_rule == "bounded"
    assert p.to_dict()["a_r_rule"] == "bounded" and Params.from_dict(p.to_dict()) == p
    with pytest.raises(ParamError, match="a_r_rule='clamped' is not allowed: one of spec, bounded"):
        Params(a_r_rule="clamped")  # type: ignore[arg-type]
    with pytest.raises(SystemExit):
        parser.parse_args(["--a-r-rule", "clamped"])
