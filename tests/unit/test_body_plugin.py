"""The body plug-in point: kinds by name, entry point and module:Class path,
their configuration (per agent, options, {id}), and the pilot around a body
whose pose comes later or that holds itself stopped."""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import pytest
from helpers import TEAM_BODY

from zswarm import wire
from zswarm.body import plugin
from zswarm.body.holonomic import HolonomicBody
from zswarm.net.agent_node import body_setup, configure, make_pilot
from zswarm.net.pilot import POSE_PERIOD, Pilot
from zswarm.net.transport import LOG, Note
from zswarm.params import ParamError, Params

ROOT = Path(__file__).resolve().parents[2]
PARAMS = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0})
KEYS = wire.Keys("p")



def agent_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    configure(parser)
    return parser.parse_args(["--id", "1", "--agents", "3", "--k", "2", "--arena", "8", *argv])


def test_the_shipped_bodies_are_registered_as_entry_points_too() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = project["entry-points"]["zswarm.bodies"]
    assert declared == plugin.BUILTIN
    for kind in plugin.BUILTIN:
        assert hasattr(plugin.resolve(kind), "from_setup"), kind


def test_a_team_body_by_module_path_drives_an_agent(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "teambody.py").write_text(TEAM_BODY)
    monkeypatch.syspath_prepend(str(tmp_path))
    config = tmp_path / "body.toml"
    config.write_text('gain = 0.5\nname = "robot{id}"\n[agents.1]\ngain = 2.0\n')
    for kind in ("teambody:CountingBody", "teambody:make"):
        args = agent_args("--body", kind, "--body-config", str(config), "--body-option", "name=bot-{id}")
        pilot = make_pilot(args, PARAMS, KEYS, 0.0)
        assert isinstance(pilot, Pilot)
        body = pilot.body
        assert (body.gain, body.name, pilot.tick_hz) == (2.0, "bot-1", 2.0)  # type: ignore[attr-defined]
        x0 = body.pose(0.0)
        pilot.command(wire.Cmd(0, 1, (0.01, 0.0), False), 0.0)
        assert body.commands == 1  # type: ignore[attr-defined]
        assert body.pose(0.0)[0] == pytest.approx(x0[0] + 0.02)
    with pytest.raises(ValueError, match="needs a gain"):
        body_setup(agent_args("--body", "teambody:CountingBody"), PARAMS)


def test_configuration_merges_the_agents_table_and_the_options(tmp_path: Path) -> None:
    config = tmp_path / "b.toml"
    config.write_text('topic = "/robot{id}/cmd_vel"\nrate = 1\nlist = ["a{id}"]\n[agents.2]\nrate = 5\n')
    got, source = plugin.load_config(str(config), 2, ["stamped=true", "frame=odom", "depth=[1, 2]"])
    assert got == {"topic": "/robot2/cmd_vel", "rate": 5, "list": ["a2"], "stamped": True, "frame": "odom",
                   "depth": [1, 2]}  # fmt: skip
    assert source == f"--body-config {config}"
    assert plugin.load_config(str(config), 0)[0]["rate"] == 1


@pytest.mark.parametrize(("argv", "words"), [
    (["--body", "legs"], "'legs' is no known body"),
    (["--body", "no_such_module_zz:Body"], "cannot import no_such_module_zz"),
    (["--body", "zswarm.body.holonomic:Nothing"], "has no 'Nothing'"),
    (["--body", "holonomic", "--body-option", "wheels=2"], "unknown field"),
    (["--body", "diffdrive", "--body-option", "substeps=2.5"], "substeps"),
    (["--body", "holonomic", "--body-option", "novalue"], "not KEY=VALUE"),
    (["--body-option", "a=1"], "configure a --body"),
    (["--body", "holonomic", "--stale-s", "0"], "--stale-s"),
])  # fmt: skip
def test_bad_body_flags_are_refused_in_words(argv: list[str], words: str) -> None:
    with pytest.raises(ParamError, match=words):
        body_setup(agent_args(*argv), PARAMS)


def test_a_bad_agents_table_is_refused(tmp_path: Path) -> None:
    config = tmp_path / "b.toml"
    config.write_text("[agents.robot]\nrate = 1\n")
    with pytest.raises(ParamError, match=r"\[agents.robot\] is not an agent id"):
        plugin.load_config(str(config), 0)


class LatentBody(HolonomicBody):
    """A body whose pose for a time is there only once `arrive` says so."""

    def __init__(self) -> None:
        super().__init__(PARAMS, (4.0, 4.0))
        self.arrived: set[float] = {0.0}
        self.why = ""

    def ready(self, now: float) -> bool:
        return now in self.arrived

    def fault(self) -> str:
        return self.why


def test_a_pose_that_comes_later_is_reported_when_the_body_wakes_the_agent() -> None:
    body = LatentBody()
    pilot = Pilot(0, PARAMS, KEYS, body, 0.0)
    (key, first), = pilot.on_time(0.0, True, 0)
    assert key == KEYS.pose(0) and first.t == 0
    pilot.pose_for(0, True, 0.0)
    out = pilot.command(wire.Cmd(0, 0, (0.05, 0.0), True), 0.0)
    assert out == [], "tick 1's pose has not come"
    assert pilot.on_time(POSE_PERIOD, True, 1) == [] and pilot.on_body(0.3) == []
    body.arrived.add(1.0)
    (_, pose), = pilot.on_body(0.4)
    assert (pose.t, pose.s, pose.v, pose.stopped) == (1, True, (0.05, 0.0), False)
    assert pilot.on_body(0.5) == [], "reported once"


def test_a_body_that_holds_itself_stopped_is_reported_stopped_and_logged() -> None:
    body = LatentBody()
    body.arrived |= {1.0, 2.0}
    pilot = Pilot(0, PARAMS, KEYS, body, 0.0)
    pilot.pose_for(0, True, 0.0)
    body.why = "no pose for 0.5 s"
    out = pilot.command(wire.Cmd(0, 0, (0.05, 0.0), False), 0.0)
    assert (LOG, Note("body stopped: no pose for 0.5 s")) in out
    assert [m.stopped for k, m in out if k == KEYS.pose(0)] == [True]
    body.why = ""
    assert pilot.on_body(0.1) == [(LOG, Note("body: driving again"))]
    out = pilot.command(wire.Cmd(1, 0, (0.05, 0.0), False), 0.2)
    assert [m.stopped for k, m in out if k == KEYS.pose(0)] == [False]
