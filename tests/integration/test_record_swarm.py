"""Recording, replay, Foxglove live and the terminal tools against one real swarm.

One small lockstep swarm over real Zenoh on loopback (router, world, four
agents, monitor) runs at a capped pace while the recorder and the Foxglove
server are attached; the live checks (topic list, echo, hz, top, a
Foxglove WebSocket client) run while it does, the others after its end:
the MCAP file read back with the `mcap` library, and the replay compared
with the monitor's log and the world's summary.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import struct
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("mcap")
websockets = pytest.importorskip("websockets")

from mcap.reader import make_reader  # noqa: E402

from integration.conftest import Procs, Swarm, free_port, param_args, read_jsonl, ticks  # noqa: E402
from zswarm.inspect import top, topic  # noqa: E402
from zswarm.record import replay  # noqa: E402
from zswarm.record.reader import Recording  # noqa: E402
from zswarm.record.replay import ReplaySource  # noqa: E402

pytestmark = pytest.mark.integration
Capture = pytest.CaptureFixture[str]

# A small arena, so that targets are found and tracking states change.
PARAMS = {"n_agents": 4, "k": 2, "memory": 20, "arena": 8.0, "policy": "evasive", "steps": 1000, "seed": 5}
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
# Ticks a second: the run lasts 25 s, time for the live checks (under 20 s on
# a loaded 2-core machine; each says so, Live.running, if the run ended first).
PACE = 40.0

# A module's configure/run in a process of its own (cli.py does not list these commands here).
RUN = (
    "import argparse, importlib, sys; m = importlib.import_module(sys.argv[1]); "
    "p = argparse.ArgumentParser(); m.configure(p); sys.exit(m.run(p.parse_args(sys.argv[2:])))"
)


def module_cmd(module: str, *args: str) -> list[str]:
    return [sys.executable, "-c", RUN, module, *args]


def call(module: ModuleType, *args: str) -> int:
    """A command's run() in this process, as the CLI would call it."""
    parser = argparse.ArgumentParser()
    module.configure(parser)
    return int(module.run(parser.parse_args(list(args))))


@dataclass
class Live:
    procs: Procs
    swarm: Swarm
    dir: Path
    mcap: Path
    ws_port: int

    def net(self) -> list[str]:
        return ["--swarm", self.swarm.swarm, "--connect", self.swarm.endpoint]

    def running(self) -> None:
        assert self.procs.procs["world"].poll() is None, "the swarm ended before the live checks were done"


def ready(procs: Procs, name: str, args: list[str]) -> str:
    proc = procs.start(name, args, stdout=True)
    assert proc.stdout is not None
    line = proc.stdout.readline().decode()
    assert line.startswith("ready"), f"{name} did not start: {line!r} {procs.log(name)}"
    return line.strip()


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    d = tmp_path_factory.mktemp("swarm")
    procs = Procs(d)
    try:
        name = "t" + uuid.uuid4().hex[:10]
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        ready(procs, "router", [sys.executable, "-m", "zswarm.cli", "router", "--listen", endpoint,
                                "--swarm", name])  # fmt: skip
        common = ["--swarm", name, "--connect", endpoint, *param_args(PARAMS)]
        out = d / "run.mcap"
        ready(procs, "record", module_cmd("zswarm.record.command", str(out), *common))
        ws_port = free_port()
        url = ready(procs, "foxglove", module_cmd("zswarm.record.live", "--port", str(ws_port), *common))
        assert url == f"ready ws://127.0.0.1:{ws_port}"
        sw = Swarm(procs, name, endpoint, PARAMS)
        sw.start(world_args=["--pace", str(PACE)])
        table = [{"name": n, "pid": p.pid, "args": p.args} for n, p in procs.procs.items()]
        (d / "processes.json").write_text(json.dumps(table))
        end = 60.0
        deadline = time.monotonic() + end
        while sw.last_t() < 5:
            assert time.monotonic() < deadline, f"no tick after {end} s: {procs.log('world')}"
            time.sleep(0.05)
        yield Live(procs, sw, d, out, ws_port)
    finally:
        procs.stop_all()


# ------------------------------------------------------------------ live


def test_topic_list_names_every_key_and_its_writer(live: Live, capsys: pytest.CaptureFixture[str]) -> None:
    live.running()
    assert call(topic, "list", "--window", "1.0", *live.net()) == 0
    out = capsys.readouterr().out
    root = f"zswarm/{live.swarm.swarm}"
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith(root + "/")}
    assert rows[f"{root}/world/tick"][1:4] == ["Tick", "world", "yes"]
    for i in range(4):
        assert rows[f"{root}/agent/{i}/state"][1:4] == ["State", f"agent/{i}", "yes"]
        assert rows[f"{root}/agent/{i}/cmd"][1:4] == ["Cmd", f"agent/{i}", "yes"]
        assert rows[f"{root}/world/obs/{i}"][1:4] == ["Obs", "world", "yes"]
        assert f"  {root}/agent/{i}/alive" in out
    for who in ("world", "monitor", "router"):
        assert f"  {root}/{who}/alive" in out
    # About 40 ticks a second for one second, each an Obs per agent.
    assert int(rows[f"{root}/world/obs/0"][4]) >= 5


def test_topic_echo_decodes_messages_one_line_each(live: Live, capsys: pytest.CaptureFixture[str]) -> None:
    live.running()
    assert call(topic, "echo", "world/tick", "--count", "3", "--timeout", "10", *live.net()) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3
    key = f"zswarm/{live.swarm.swarm}/world/tick"
    got = [json.loads(line.split(" ", 2)[2]) for line in lines]
    assert all(line.split(" ")[:2] == [key, "Tick"] for line in lines)
    assert [g["t"] for g in got] == list(range(got[0]["t"], got[0]["t"] + 3))
    assert all(g["ids"] == [0, 1, 2, 3] and len(g["x"]) == 8 for g in got)
    assert call(topic, "echo", "agent/*/cmd", "--count", "4", "--timeout", "10", *live.net()) == 0
    cmds = capsys.readouterr().out.splitlines()
    assert len(cmds) == 4 and all(" Cmd {" in line for line in cmds)


def test_topic_hz_measures_the_paced_rate(live: Live, capsys: pytest.CaptureFixture[str]) -> None:
    live.running()
    args = ("hz", "world/tick", "--window", "2", "--period", "2", "--reports", "1", *live.net())
    assert call(topic, *args) == 0
    out = capsys.readouterr().out
    m = re.search(r"rate ([\d.]+) Hz over (\d+) msgs .* size mean (\d+) B", out)
    assert m, out
    # The world is capped at PACE; a rate above it would mean counting something twice.
    assert 0 < float(m[1]) <= PACE * 1.2 and int(m[2]) >= 2 and int(m[3]) > 100


def test_top_shows_every_process_with_its_tick_and_cpu(live: Live, capsys: Capture) -> None:
    live.running()
    args = ("--run-dir", str(live.dir), "--interval", "1.5", "--iterations", "1", *live.net())
    assert call(top, *args) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[2:] if line}
    for name in ("router", "world", "monitor", "agent/0", "agent/3"):
        assert rows[name][1] == "yes", out
    world = rows["world"]
    assert world[2].isdigit() and float(world[5]) >= 0.0 and float(world[6]) > 1, out
    # Agents report their newest tick in Stats about once a second.
    assert rows["agent/0"][2].isdigit() or rows["agent/0"][2] == "-"


def json_lines(text: str) -> list[dict[str, Any]]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def test_the_terminal_tools_print_json_lines(live: Live, capsys: Capture) -> None:
    from zswarm import doctor
    from zswarm.wire import schema

    live.running()
    root = f"zswarm/{live.swarm.swarm}"
    assert call(topic, "list", "--window", "1.0", "--format", "json", *live.net()) == 0
    listed = json_lines(capsys.readouterr().out)
    by_key = {r["key"]: r for r in listed if "key" in r}
    assert by_key[f"{root}/world/tick"] | {"messages": 0, "mean_bytes": 0, "rate_hz": 0} == {
        "key": f"{root}/world/tick", "message": "Tick", "writer": "world", "writer_alive": True,
        "messages": 0, "mean_bytes": 0, "rate_hz": 0}  # fmt: skip
    assert {r["token"] for r in listed if "token" in r} >= {f"{root}/world/alive", f"{root}/agent/0/alive"}

    assert call(topic, "echo", "world/tick", "--count", "3", "--timeout", "10", "--format", "json",
                *live.net()) == 0  # fmt: skip
    echoed = json_lines(capsys.readouterr().out)
    assert [r["message"] for r in echoed] == ["Tick"] * 3 and set(echoed[0]["data"]) == {
        f.name for f in schema.BY_NAME["Tick"].fields if not f.optional}  # fmt: skip  (open: unsigned)
    assert [r["data"]["t"] for r in echoed] == list(range(echoed[0]["data"]["t"], echoed[0]["data"]["t"] + 3))

    # The first report of a 5 s window, after 1.5 s: bytes per second over what it covered.
    assert call(topic, "hz", "world/tick", "--window", "5", "--period", "1.5", "--reports", "1",
                "--format", "json", *live.net()) == 0  # fmt: skip
    (hz,) = json_lines(capsys.readouterr().out)
    assert 1.4 < hz["window_s"] < 2.5 and 0 < hz["rate_hz"] <= PACE * 1.2, hz
    assert hz["bytes_per_s"] == pytest.approx(hz["rate_hz"] * hz["bytes"]["mean"], rel=0.35), hz
    assert call(topic, "bw", "world/tick", "--window", "2", "--period", "1", "--reports", "2", "--format",
                "json", *live.net()) == 0  # fmt: skip
    assert [r["bytes_per_s"] > 0 for r in json_lines(capsys.readouterr().out)] == [True, True]

    assert call(topic, "info", "world/tick", "--window", "1", "--format", "json", *live.net()) == 0
    (info,) = json_lines(capsys.readouterr().out)
    assert (info["message"], info["kind"], info["writers"], info["writers_alive"]) == ("Tick", 4, ["world"],
                                                                                      ["world"])  # fmt: skip
    assert [f["name"] for f in info["fields"]] == [f.name for f in schema.BY_NAME["Tick"].fields]
    assert info["messages"] > 0

    assert call(top, "--run-dir", str(live.dir), "--interval", "1.5", "--iterations", "1", "--format", "json",
                *live.net()) == 0  # fmt: skip
    rows = {r["process"]: r for r in json_lines(capsys.readouterr().out)}
    assert rows["world"]["alive"] is True and rows["world"]["tick"] > 0 and rows["world"]["rss_mib"] > 1
    # Healthy agents are at the world's tick when they report (their Stats a second apart is not lag).
    assert all(rows[f"agent/{i}"]["behind"] in (None, 0, 1, 2) for i in range(4)), rows

    assert call(doctor, "--listen-time", "0.5", "--format", "json", *live.net()) == 0
    checks = json_lines(capsys.readouterr().out)
    assert all(set(c) == {"status", "check", "text"} for c in checks)
    assert [c["status"] for c in checks if c["check"] == "alive"] == ["OK"]


def test_topic_pub_puts_a_message_that_echo_reads(live: Live) -> None:
    net = ["--swarm", "pubtest", "--connect", live.swarm.endpoint]
    echo = subprocess.Popen(module_cmd("zswarm.inspect.topic", "echo", "fault/event", "--count", "1",
                                       "--timeout", "30", "--format", "json", *net),
                            stdout=subprocess.PIPE, text=True, cwd=live.dir)  # fmt: skip
    try:
        event = {
            "t": -1,
            "wall": 1.7e9,
            "source": "fault",
            "kind": "note",
            "subject": "test",
            "detail": {"n": 1},
        }
        time.sleep(1.0)  # echo's subscription reaches the router; pub repeats besides
        assert call(topic, "pub", "fault/event", json.dumps(event), "--times", "6", "--rate", "2", *net) == 0
        out, _ = echo.communicate(timeout=30)
    finally:
        echo.kill()
    (got,) = json_lines(out)
    assert got == {"key": "zswarm/pubtest/fault/event", "message": "Event", "data": event}


def test_a_foxglove_client_receives_the_channels(live: Live) -> None:
    live.running()

    async def client() -> tuple[dict[str, Any], dict[str, dict[str, Any]], list[dict[str, Any]], int]:
        url = f"ws://127.0.0.1:{live.ws_port}"
        # Foxglove offers both; foxglove-sdk's server answers in its own, a superset of the first.
        async with websockets.connect(url, subprotocols=SUBPROTOCOLS) as ws:
            assert ws.subprotocol == "foxglove.sdk.v1"
            info: dict[str, Any] = {}
            channels: dict[str, dict[str, Any]] = {}
            while not ({"/scene", "/metrics"} <= set(channels) and info):
                msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
                if msg["op"] == "serverInfo":
                    info = msg
                elif msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            subs = {1: channels["/scene"]["id"], 2: channels["/metrics"]["id"]}
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": sid, "channelId": cid} for sid, cid in subs.items()]}))  # fmt: skip
            metrics: list[dict[str, Any]] = []
            scene_bytes = 0
            while len(metrics) < 3 or not scene_bytes:
                data = await asyncio.wait_for(ws.recv(), 10)
                if isinstance(data, bytes) and data[0] == 1:  # Message Data: op, subscription, time, payload
                    sid, _ns = struct.unpack_from("<IQ", data, 1)
                    if sid == 2:
                        metrics.append(json.loads(data[13:]))
                    elif sid == 1:
                        scene_bytes = len(data) - 13
            return info, channels, metrics, scene_bytes

    info, channels, metrics, scene_bytes = asyncio.run(client())

    async def legacy() -> tuple[str | None, dict[str, Any]]:
        # A client that knows only the old name (older Foxglove Studio, Lichtblick) is answered in it.
        async with websockets.connect(f"ws://127.0.0.1:{live.ws_port}", subprotocols=SUBPROTOCOLS[:1]) as ws:
            first = json.loads(await asyncio.wait_for(ws.recv(), 10))
            return ws.subprotocol, first

    name, first = asyncio.run(legacy())
    assert name == "foxglove.websocket.v1" and first["op"] == "serverInfo"
    assert info["name"] == f"zswarm {live.swarm.swarm}"
    assert channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert channels["/scene"]["encoding"] == "protobuf"
    assert channels["/metrics"]["schemaName"] == "zswarm.Metrics"
    assert channels["/metrics"]["encoding"] == "json"
    assert channels["/events"]["schemaName"] == "foxglove.Log"
    assert channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
    assert not any(topic.startswith("/wire/") for topic in channels)
    ts = [m["t"] for m in metrics]
    assert ts == sorted(ts) and ts[-1] > ts[0] and all(0.0 <= m["xi"] <= 1.0 for m in metrics)
    assert scene_bytes > 4 * 20  # four spheres at least


# ------------------------------------------------------------------ after the run


@pytest.fixture(scope="module")
def ended(live: Live) -> dict[str, Any]:
    summary = live.swarm.wait_end(timeout=120)
    assert live.procs.wait("record", 10) == 0, live.procs.log("record")
    return summary


def test_the_recording_holds_every_tick_with_foxglove_schemas(live: Live, ended: dict[str, Any]) -> None:
    steps = PARAMS["steps"]
    with live.mcap.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert reader.get_header().profile == "zswarm"
        by_topic = {c.topic: (c, summary.schemas[c.schema_id]) for c in summary.channels.values()}
        counts = {c.topic: summary.statistics.channel_message_counts.get(cid, 0)
                  for cid, c in summary.channels.items()}  # fmt: skip
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    scene, scene_schema = by_topic["/scene"]
    assert (scene_schema.name, scene_schema.encoding, scene.message_encoding) == (
        "foxglove.SceneUpdate", "protobuf", "protobuf")  # fmt: skip
    metrics, metrics_schema = by_topic["/metrics"]
    assert (metrics_schema.name, metrics_schema.encoding, metrics.message_encoding) == (
        "zswarm.Metrics", "jsonschema", "json")  # fmt: skip
    tick_topic = f"/wire/zswarm/{live.swarm.swarm}/world/tick"
    tick, tick_schema = by_topic[tick_topic]
    assert (tick_schema.name, tick_schema.encoding, tick.message_encoding) == (
        "zswarm.wire.Tick", "jsonschema", "json")  # fmt: skip
    assert counts["/scene"] == counts["/tf"] == counts["/metrics"] == counts[tick_topic] == steps
    assert "/unparsed" not in by_topic  # every payload of the run is its key's message
    assert counts["/presence"] >= 4 + 3  # agents, world, monitor, router at least
    assert json.loads(meta["zswarm"]["params"])["n_agents"] == 4
    assert meta["zswarm"]["swarm"] == live.swarm.swarm


def test_every_channel_of_the_recording_decodes_by_its_declared_schema(
    live: Live, ended: dict[str, Any]
) -> None:
    pytest.importorskip("google.protobuf")
    pytest.importorskip("jsonschema")
    from by_schema import decode

    seen: dict[str, int] = {}
    with live.mcap.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            value = decode(schema, channel.message_encoding, message.data)
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == "/scene":  # an entity per agent alive and per target, besides the border
                ids = {e["id"] for e in value["entities"]}
                assert {"arena", "target/0"} <= ids and {i for i in ids if i.startswith("agent/")}, ids
    assert {"/scene", "/tf", "/metrics", "/events", "/presence"} <= set(seen)
    assert sum(t.startswith("/wire/") for t in seen) >= 1 + 4  # the Tick, each agent's Stats
    assert seen["/scene"] == PARAMS["steps"]


def test_a_replay_gives_the_recorded_xi_and_theta_tick_by_tick(live: Live, ended: dict[str, Any]) -> None:
    records = read_jsonl(live.swarm.log_path)
    logged = {r["t"]: r for r in ticks(records)}
    source = ReplaySource.open(str(live.mcap), rate=None, hold=False)

    async def every() -> list[Any]:
        return [f async for f in source.frames()]

    frames = asyncio.run(every())
    assert [f.t for f in frames] == list(range(PARAMS["steps"])) == sorted(logged)
    for f in frames:
        r = logged[f.t]
        assert (f.xi, f.theta, f.alive, f.duration_ms) == (r["xi"], r["theta"], r["alive"], r["duration_ms"])
    last, end = frames[-1], records[-1]
    assert end["event"] == "end"
    assert last.xi == end["xi"] == ended["xi"] and last.theta == end["theta"] == ended["theta"]
    assert last.late == end["late_ticks"] == ended["late_ticks"]
    assert ended["engaged"] > 0, "the run never tracked: too quiet to compare"

    # Paced at 30 frames a second and sped up, it skips frames but ends on the final one.
    fast = ReplaySource.open(str(live.mcap), rate=30.0, speed=50.0, hold=False)

    async def paced() -> list[Any]:
        return [f async for f in fast.frames()]

    shown = asyncio.run(paced())
    assert 1 < len(shown) < len(frames)
    assert (shown[-1].t, shown[-1].xi, shown[-1].theta) == (last.t, last.xi, last.theta)


def test_replay_prints_the_run_to_its_end(live: Live, ended: dict[str, Any], capsys: Capture) -> None:
    assert call(replay, str(live.mcap), "--print", "--speed", "100") == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1].startswith(f"t={PARAMS['steps'] - 1} xi={ended['xi']!r} theta={ended['theta']!r} ")


# The replay onto the network, this many times the recorded pace: 200 ticks a
# second, 5 s for the run (topic hz's 2 s window falls inside it), well below
# a replay that reads the file as fast as it can (the 1000 ticks in under a
# second: test_a_replay_gives_the_recorded_xi_and_theta_tick_by_tick).
SPEED = 5.0


@pytest.mark.slow  # the slow set's; the default run keeps test_up's recorded run replayed to the same figures
def test_replay_publish_drives_topic_hz_and_the_dashboard(live: Live, ended: dict[str, Any], capsys: Capture,
                                                           tmp_path: Path) -> None:  # fmt: skip
    pytest.importorskip("aiohttp")
    from zswarm.params import toml_text

    swarm = "replayed" + uuid.uuid4().hex[:6]
    net = ["--swarm", swarm, "--connect", live.swarm.endpoint]
    (tmp_path / "params.toml").write_text(toml_text(Recording(live.mcap).params))
    dash = live.procs.start("dash-replay", [sys.executable, "-m", "zswarm.dash", "--port", "0", "--config",
                                            str(tmp_path / "params.toml"), *net], stdout=True)  # fmt: skip
    assert dash.stdout is not None
    line = dash.stdout.readline().decode()
    assert line.startswith("ready http://"), f"dash did not start: {line!r} {live.procs.log('dash-replay')}"
    page = line.split()[1]

    async def frames() -> list[dict[str, Any]]:
        got: list[dict[str, Any]] = []
        async with websockets.connect(page.replace("http", "ws") + "ws") as ws:
            assert json.loads(await asyncio.wait_for(ws.recv(), 10))["type"] == "hello"
            ready(
                "replay",
                module_cmd("zswarm.record.replay", str(live.mcap), "--publish", "--speed", str(SPEED), *net),
            )
            # topic hz, in this process's thread pool, while the replay plays at the run's pace
            hz_args = ("hz", "world/tick", "--window=2", "--period=2", "--reports=1", "--format=json")
            hz = asyncio.get_running_loop().run_in_executor(None, call, topic, *hz_args, *net)
            while not got or got[-1]["t"] < PARAMS["steps"] - 1:
                msg = json.loads(await asyncio.wait_for(ws.recv(), 30))
                if msg["type"] == "frame":
                    got.append(msg["frame"])
            assert await hz == 0
        return got

    def ready(name: str, argv: list[str]) -> None:
        proc = live.procs.start(name, argv, stdout=True)
        assert proc.stdout is not None
        first = proc.stdout.readline().decode()
        assert first.strip() == "ready", f"{name} did not start: {first!r} {live.procs.log(name)}"

    shown = asyncio.run(frames())
    (hz,) = json_lines(capsys.readouterr().out)
    # Played at the recorded pace times SPEED, not as fast as the file reads.
    assert hz["key"] == f"zswarm/{swarm}/world/tick" and 0 < hz["rate_hz"] <= SPEED * PACE * 1.2, hz
    assert hz["messages"] >= 2 and hz["bytes"]["mean"] > 100
    # The dashboard, attached to the replayed swarm, ends on the run's Xi and Theta.
    last = shown[-1]
    assert (last["t"], last["xi"], last["theta"]) == (PARAMS["steps"] - 1, ended["xi"], ended["theta"])
    assert last["late"] == ended["late_ticks"]
    assert [f["t"] for f in shown] == sorted({f["t"] for f in shown}) and len(shown) > 10
    assert live.procs.wait("replay", 30) == 0, live.procs.log("replay")
    assert "published" in live.procs.log("replay")


def test_the_recording_renders(live: Live, ended: dict[str, Any], tmp_path: Path) -> None:
    from zswarm.record import render

    imageio = pytest.importorskip("imageio.v2")
    gif, png = tmp_path / "run.gif", tmp_path / "run.png"
    args = (str(live.mcap), "--out", str(gif), "--every", "50", "--size", "128",  # 20 frames of the 1000
            "--frames", "0,599", "--png", str(png))  # fmt: skip
    assert call(render, *args) == 0
    assert [f.shape for f in imageio.mimread(gif)] == [(128, 128, 3)] * 20
    assert imageio.imread(png).shape[:2] == (128, 256)
    assert Recording(live.mcap).params.n_agents == 4


def test_the_recorder_refuses_to_overwrite(live: Live) -> None:
    proc = subprocess.run(module_cmd("zswarm.record.command", str(live.mcap), *live.net()),
                          capture_output=True, text=True, timeout=30)  # fmt: skip
    assert proc.returncode != 0 and "exists: pass --overwrite" in proc.stderr
