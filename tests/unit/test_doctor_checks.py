"""`zswarm doctor`'s checks of what a swarm answers, each OK, WARN or FAIL in
words: the processes alive, their versions, their clocks, the info replies,
the endpoints and the flags. Against a real router and on certificates:
tests/integration/test_doctor.py."""

from __future__ import annotations

import json

import pytest
from helpers import args_for, by_status

from zswarm import doctor, wire
from zswarm.doctor.swarm import doctor_config
from zswarm.net import lifecycle, zconfig
from zswarm.params import ParamError


def test_alive_lists_processes_and_names_what_is_missing() -> None:
    keys = ["zswarm/lab/world/alive", "zswarm/lab/agent/0/alive", "zswarm/lab/agent/1/alive",
            "zswarm/lab/agent/3/alive", "zswarm/lab/router/alive", "zswarm/other/world/alive"]  # fmt: skip
    by = doctor.alive_sources(keys, "lab")
    got = by_status(doctor.check_alive(by, "lab", 5))
    assert got["OK"] == ["OK   alive: on swarm 'lab': router, world, agents 0-1, 3 (3)"]
    assert got["WARN"] == ["WARN alive: agents 2, 4 of 5 are not alive"]
    got = by_status(doctor.check_alive(by, "lbx", None))
    assert "the router carries swarms lab, other: is --swarm right?" in got["WARN"][0]
    got = by_status(doctor.check_alive({"lab": ["agent/0"]}, "lab", 1))
    assert "no world is alive" in got["WARN"][0]


def reply(source: str, wire_version: int = wire.VERSION, wall: float = 100.0) -> doctor.Reply:
    info = wire.Info(source, "0.1.0", wire_version, "1.10.2", "3.11", "robot", 7, wall)
    return doctor.Reply(wire.decode_info(info.encode()), asked=99.0, received=99.2)


def test_versions_two_wire_versions_fail_and_silence_is_said() -> None:
    got = by_status(doctor.check_versions([reply("world"), reply("agent/0", wire.VERSION + 1)],
                                          ["agent/0", "agent/1", "world"]))  # fmt: skip
    assert [line for line in got["FAIL"] if "two wire versions on one swarm" in line], got
    assert [line for line in got["WARN"] if "silent to the info query: agent/1" in line], got
    got = by_status(doctor.check_versions([], ["world"], "lab", 3.0))
    silent = "1 process(es) are alive on swarm 'lab' but none answered the info query within 3 s"
    assert [line for line in got["WARN"] if silent in line], got
    # A wrong swarm: nothing alive, so nothing asked; the alive check names the swarms there are.
    got = by_status(doctor.check_versions([], [], "lbx", 3.0) + doctor.check_clocks([], 0.1, alive=False))
    assert got["SKIP"] == [
        "SKIP versions: nothing is alive on swarm 'lbx', so no process was asked (the alive check says which "
        "swarms the router carries)",
        "SKIP clocks: nothing is alive on the swarm: no clock to compare",
    ]


def test_clock_offsets_from_the_round_trip_and_the_threshold() -> None:
    offsets = doctor.offsets_from_replies([reply("world", wall=99.5), reply("agent/0", wall=99.1)])
    assert offsets[0].offset == pytest.approx(0.4) and offsets[0].error == pytest.approx(0.1)
    got = by_status(doctor.check_clocks(offsets, 0.1))
    assert [line for line in got["WARN"] if "world on robot is +400.0 ms ± 100.0 ms" in line], got
    assert [line for line in got["OK"] if "agent/0 on robot is +0.0 ms ± 100.0 ms" in line], got
    assert doctor.check_clocks([], 0.1)[0].status is doctor.Status.WARN


def test_info_replies_are_validated() -> None:
    info = lifecycle.this_process("agent/4")
    assert wire.decode_info(info.encode()) == info
    for bad in (b"\xc1", b"\x93\x02\x0b\x01", wire.Info("x", "v", 1, "z", "p", "h", 1, 1.0).encode()[:-3]):
        with pytest.raises(wire.WireError):
            wire.decode_info(bad)
    with pytest.raises(ValueError):
        wire.Keys("lab").info("../x")


def test_endpoints_are_parsed() -> None:
    assert doctor.endpoint_address("tcp/127.0.0.1:7447") == ("tcp", "127.0.0.1", 7447)
    assert doctor.endpoint_address("tls/[::1]:7447") == ("tls", "::1", 7447)
    assert doctor.endpoint_address("udp/127.0.0.1:7447") is None


def test_the_doctor_waits_a_tools_connect_timeout_for_its_router_by_default() -> None:
    assert args_for().connect_timeout == zconfig.TOOL_CONNECT_TIMEOUT == 10.0
    conf = doctor_config(args_for())
    assert json.loads(conf.get_json("connect/timeout_ms")) == 10_000
    assert json.loads(conf.get_json("connect/exit_on_failure")) is True


def test_bad_flags_are_refused() -> None:
    with pytest.raises(ParamError, match="--timeout"):
        args_for("--timeout", "0")
    with pytest.raises(ParamError, match="--agents"):
        args_for("--agents", "0")
