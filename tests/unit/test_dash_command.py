"""`zswarm dash` flags: refusals that name the flag, the run directory's
parameters, and the command line `zswarm up --dash` starts it with."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from zswarm.dash import command
from zswarm.launch import up
from zswarm.params import ParamError, Params


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    command.configure(parser)
    return parser.parse_args(argv)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--port", "70000"], "--port=70000"),
        (["--max-rate", "0"], "--max-rate=0"),
        (["--controls"], "--controls needs --run-dir"),
    ],
)
def test_bad_flags_are_named(argv: list[str], message: str) -> None:
    with pytest.raises(ParamError, match=message):
        command.check_args(parse(argv))


def test_parameters_come_from_the_run_directory(tmp_path: Path) -> None:
    (tmp_path / "params.toml").write_text("n_agents = 7\nk = 3\n")
    params = command.dash_params(parse(["--run-dir", str(tmp_path)]))
    assert params == Params(n_agents=7, k=3)


def test_a_run_directory_without_parameters_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ParamError, match=r"holds no params\.toml"):
        command.dash_params(parse(["--run-dir", str(tmp_path)]))


def test_the_command_line_of_up_parses(tmp_path: Path) -> None:
    from zswarm.launch.from_flags import Setting, up_plan

    parser = argparse.ArgumentParser()
    up.configure(parser)
    flags = ["--swarm", "lab", "--lease-ms", "500", "--dash", "--dash-port", "8080", "--dash-controls"]
    plan = up_plan(parser.parse_args(flags), Params(n_agents=3, k=2), Setting(tmp_path, router_port=7000))
    dash = plan.find("dash")
    assert dash is not None
    argv = plan.argv(dash)
    assert argv[0] == "dash"
    args = parse([*argv[1:], "--exit-with-parent"])
    assert (args.swarm, args.connect, args.lease_ms, args.config) == (
        "lab",
        ["tcp/127.0.0.1:7000"],
        500,
        str(tmp_path / "params.toml"),
    )
    assert (args.port, args.controls, args.run_dir, args.exit_with_parent) == (
        8080,
        True,
        str(tmp_path),
        True,
    )
    command.check_args(args)
