"""The terminal tools' pieces without a network: keys, decoding, the hz report, top's table."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import pytest

from zswarm import wire
from zswarm.inspect import top, topic
from zswarm.inspect.decode import Decoder, absolute, message_name, writer
from zswarm.inspect.topic import report
from zswarm.params import ParamError, Params

K = wire.Keys("lab")


def test_keys_say_what_they_carry_and_who_writes_them() -> None:
    cases = {K.state(3): ("State", "agent/3"), K.cmd(12): ("Cmd", "agent/12"), K.obs(4): ("Obs", "world"),
             K.tick: ("Tick", "world"), K.roster: ("Roster", "world"), K.hub_states: ("Bundle", "hub"),
             K.hub_stats: ("Stats", "hub"), K.stats(0): ("Stats", "agent/0"), K.event("up"): ("Event", "up"),
             K.event("agent/2"): ("Event", "agent/2")}  # fmt: skip
    for key, (msg, who) in cases.items():
        assert (message_name(key), writer(K, key)) == (msg, who), key
    assert writer(K, "zswarm/other/world/tick") == "?"
    assert absolute(K, "world/tick") == absolute(K, "/world/tick") == K.tick
    assert absolute(K, "zswarm/x/agent/*/state") == "zswarm/x/agent/*/state"


def test_every_message_decodes_to_one_json_line() -> None:
    d = Decoder(K)
    msgs = {
        K.state(1): wire.State(3, 1, (1.0, 2.0), 2.0, True, (1.0, 1.0, 2), (0.0, 0.0, wire.NONE_STAMP)),
        K.cmd(1): wire.Cmd(3, 1, (0.1, 0.0), True),
        K.obs(1): wire.Obs(3, 1, (1.0, 2.0), ((0, 1.5, 2.5),), (0, 1), False, True, 0.5),
        K.tick: wire.Tick(
            3,
            (0, 1),
            (1.0, 1.0, 2.0, 2.0),
            (True, False),
            (5.0, 5.0, 6.0, 6.0),
            (True, False),
            1,
            2,
            3,
            4,
            (),
            0.01,
            True,
            False,
            {},
        ),
        K.hub_stats: wire.Stats("hub", 3, {"decode": 2}),
        K.roster: wire.Roster(3, (0, 1), True, 0.4),
        K.event("world"): wire.Event(3, 1.7e9, "world", "agent_leave", "agent/1", {"n": 1}),
    }
    for key, msg in msgs.items():
        line = d.line(key, msg.encode())
        head, name, body = line.split(" ", 2)
        assert (head, name) == (key, type(msg).__name__)
        assert json.loads(body)["t"] == 3
    # Two targets in the Tick: found from the message itself, with no parameters.
    assert '"y":[5.0,5.0,6.0,6.0]' in d.line(K.tick, msgs[K.tick].encode())


def test_with_the_runs_parameters_the_swarms_refusals_apply() -> None:
    far = wire.Cmd(3, 1, (0.1, 0.0), True).encode()
    pose = wire.State(3, 1, (50.0, 2.0), 2.0, True, (1.0, 1.0, 2), (0.0, 0.0, wire.NONE_STAMP)).encode()
    assert " State " in Decoder(K).line(K.state(1), pose)  # open bounds: any arena
    line = Decoder(K, Params.from_dict({"n_agents": 4, "k": 2, "arena": 10.0})).line(K.state(1), pose)
    assert (
        line.startswith(f"{K.state(1)} refused ") and json.loads(line.split(" ", 2)[2])["reason"] == "arena"
    )
    assert json.loads(Decoder(K).line(K.cmd(2), far).split(" ", 2)[2])["reason"] == "id"
    assert json.loads(Decoder(K).line(K.root + "/foo", b"x").split(" ", 2)[2])["reason"] == "key"


def test_the_hz_report_gives_rate_spread_and_sizes() -> None:
    samples = [(10.0 + 0.1 * q, 100 + q, "k") for q in range(11)]
    text = report("k", samples, 2.0)
    assert "rate 10.0 Hz over 11 msgs (1 key)" in text
    assert "interval min 100.00 ms max 100.00 ms std 0.00 ms" in text
    assert "size mean 105 B min 100 B max 110 B" in text
    assert report("k", samples[:1], 2.0) == "k: 1 message(s) in the last 2 s"


def test_top_tabulates_processes_with_their_ticks_cpu_and_refusals(tmp_path: Path) -> None:
    (tmp_path / "processes.json").write_text(json.dumps([
        {"name": "world", "pid": os.getpid(), "args": []}, {"name": "agent0", "pid": 2**22 + 1, "args": []},
    ]))  # fmt: skip
    table = top.Table(K, Decoder(K), top.read_pids(tmp_path))
    table.on_token(K.world_alive, True)
    table.on_token(K.agent_alive(0), True)
    table.on_token(K.agent_alive(1), True)
    table.on_token(K.agent_alive(1), False)
    t = wire.Tick(40, (0,), (1.0, 1.0), (False,), (5.0, 5.0), (False,), 0, 0, 0, 41, (), 0.01, True, False,
                  {"late_cmd": 2})  # fmt: skip
    table.on_message(K.tick, t.encode())
    table.on_message(K.stats(0), wire.Stats("agent/0", 37, {"time": 1, "partial": 0}).encode())
    table.on_message(K.stats(0), b"junk")
    table.look(1.0)
    sum(range(200_000))  # some CPU for this process (the "world" here)
    table.look(2.0)
    text = table.render()
    lines = text.splitlines()
    assert lines[0] == "swarm 'lab': 2 processes alive, world at tick 40; this tool refused {'decode': 1}"
    rows = {line.split()[0]: line.split() for line in lines[2:]}
    assert (
        rows["world"][1:4] == ["yes", "40", "-"]
        and float(rows["world"][5]) >= 0
        and rows["world"][7] == "late_cmd=2"
    )
    assert rows["agent/0"][:4] == ["agent/0", "yes", "37", "3"] and float(rows["agent/0"][4]) >= 0
    assert rows["agent/0"][5:] == ["-", "-", "time=1"]  # its pid is not on this host
    assert rows["agent/1"][:3] == ["agent/1", "no", "-"]
    assert list(rows) == ["world", "agent/0", "agent/1"]


def test_top_refuses_a_run_dir_without_processes(tmp_path: Path) -> None:
    with pytest.raises(ParamError, match=r"no processes\.json"):
        top.read_pids(tmp_path)
    (tmp_path / "processes.json").write_text('[{"pid": 3}]')
    with pytest.raises(ParamError, match="name and pid"):
        top.read_pids(tmp_path)


def test_echo_records_are_the_wire_schemas_object_view_or_the_refusal() -> None:
    d = Decoder(K)
    cmd = wire.Cmd(3, 1, (0.1, 0.0), True).encode()
    data = {"t": 3, "id": 1, "v0": 0.1, "v1": 0.0, "s": True}
    assert d.record(K.cmd(1), cmd) == {"key": K.cmd(1), "message": "Cmd", "data": data}
    got = d.record(K.cmd(2), cmd)
    assert got["refused"]["reason"] == "id" and got["bytes"] == len(cmd) and "data" not in got
    # What echo prints, pub takes: the same bytes again.
    from zswarm.wire import schema

    assert schema.from_object("Cmd", json.loads(json.dumps(d.record(K.cmd(1), cmd)["data"]))) == cmd


def test_a_window_report_counts_bytes_over_the_time_it_covers() -> None:
    # Ten messages of 100 B at 10 Hz heard in the first second of a 5 s window: 1 kB/s, not 0.2 kB/s.
    samples = [(10.0 + 0.1 * q, 100, "k") for q in range(10)]
    r = topic.window_record("k", samples, 1.0)
    assert r["bytes_per_s"] == pytest.approx(1000.0) and r["rate_hz"] == pytest.approx(10.0)
    assert r["interval_ms"]["min"] == pytest.approx(100.0)
    assert r["bytes"] == {"mean": 100, "min": 100, "max": 100}
    assert topic.window_record("k", [], 2.0) | {"key": "k"} == {
        "key": "k", "window_s": 2.0, "messages": 0, "keys": 0, "bytes_per_s": 0.0, "bytes": None,
        "rate_hz": None, "interval_ms": None}  # fmt: skip
    assert topic.bw_report("k", samples, 1.0) == (
        "k: 1.00 kB/s from 10 messages in 1 s  size mean 0.10 kB min 0.10 kB max 0.10 kB")  # fmt: skip


def call_topic(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    topic.configure(parser)
    return topic.run(parser.parse_args(list(argv)))


def test_pub_refuses_a_message_the_swarm_would_refuse_and_a_secure_router_without_credentials() -> None:
    cmd = json.dumps({"t": 3, "id": 1, "v0": 0.1, "v1": 0.0, "s": True})
    with pytest.raises(ParamError, match="needs credentials allowed to write zswarm/lab/agent/1/cmd"):
        call_topic("pub", "agent/1/cmd", cmd, "--swarm", "lab", "--connect", "tls/127.0.0.1:1")
    with pytest.raises(ParamError, match="not a Cmd for zswarm/lab/agent/2/cmd: id: Cmd carries agent id 1"):
        call_topic("pub", "agent/2/cmd", cmd, "--swarm", "lab", "--connect", "tcp/127.0.0.1:1")
    with pytest.raises(ParamError, match="lacks v1, s"):
        call_topic("pub", "agent/1/cmd", '{"t": 3, "id": 1, "v0": 0.1}', "--swarm", "lab")
    with pytest.raises(ParamError, match="is a key expression"):
        call_topic("pub", "agent/*/cmd", cmd, "--swarm", "lab")
    with pytest.raises(ParamError, match="carries no message"):
        call_topic("pub", "agent/1/speed", cmd, "--swarm", "lab")


def test_top_as_json_lines_and_its_lag_is_against_the_worlds_tick_when_reported() -> None:
    now = [50.0]
    table = top.Table(K, Decoder(K), {}, clock=lambda: now[0])
    tick = wire.Tick(40, (0,), (1.0, 1.0), (False,), (5.0, 5.0), (False,), 0, 0, 0, 41, (), 0.01, True, False,
                     {})  # fmt: skip
    table.on_message(K.tick, tick.encode())
    table.on_message(K.stats(0), wire.Stats("agent/0", 40, {}).encode())  # up to date when it said so
    later = wire.Tick(**{**{f: getattr(tick, f) for f in tick.__slots__}, "t": 140})
    now[0] = 51.5
    table.on_message(K.tick, later.encode())  # 100 ticks on, agent 0 silent since: not behind, 1.5 s ago
    table.on_message(K.stats(1), wire.Stats("agent/1", 130, {"time": 2}).encode())
    records = {r["process"]: r for r in table.records()}
    assert records["agent/0"] == {
        "process": "agent/0", "alive": None, "tick": 40, "world_tick": 140, "behind": 0, "ago_s": 1.5,
        "cpu_pct": None, "rss_mib": None, "refused": {}}  # fmt: skip
    assert records["agent/1"]["behind"] == 10 and records["agent/1"]["refused"] == {"time": 2}
    assert records["world"]["behind"] is None and json.loads(json.dumps(list(records.values())))
