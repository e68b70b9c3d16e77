"""Recording, replay and render without a network: synthetic ticks and a short sim trace."""

from __future__ import annotations

import argparse
import asyncio
import json
import math
from pathlib import Path
from typing import Any

import pytest

foxglove = pytest.importorskip("foxglove")
pytest.importorskip("mcap")

import msgpack  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

from zswarm import testing, wire  # noqa: E402
from zswarm.dash.frames import Frame  # noqa: E402
from zswarm.params import ParamError, Params  # noqa: E402
from zswarm.record import render, replay  # noqa: E402
from zswarm.record.builder import FrameBuilder  # noqa: E402
from zswarm.record.command import Recorder, metadata  # noqa: E402
from zswarm.record.feed import Sample  # noqa: E402
from zswarm.record.reader import Recording, RecordingError, Timed  # noqa: E402
from zswarm.record.replay import ReplaySource  # noqa: E402
from zswarm.record.scene import METADATA, Channels  # noqa: E402
from zswarm.sim.trace import write_trace  # noqa: E402

P = Params.from_dict({"n_agents": 3, "k": 2, "arena": 10.0, "n_targets": 1, "steps": 20})
KEYS = wire.Keys("lab")
S = 1_000_000_000  # ns


def tick(t: int, final: bool = False, late: tuple[int, ...] = ()) -> wire.Tick:
    return testing.tick(
        t, ids=(0, 1, 2), x=(1.0, 1.0, 2.0, 2.0, 3.0 + t / 10, 3.0), s=(t % 2 == 0, False, True),
        y=(5.0, 5.0), covered=(t > 2,), engaged=1 + (t % 2 == 0), covered_sum=max(t - 2, 0),
        engaged_sum=t + 1, steps=t + 1, late=late, duration=0.002, lockstep=True, final=final,
        dropped={"decode": 1} if t > 5 else {},
    )  # fmt: skip


def event(t: int) -> wire.Event:
    return testing.event("agent_leave", t, wall=1.7e9, source="world", subject="agent/2", detail={"why": "x"})


def write(path: Path, samples: list[Sample]) -> None:
    context = foxglove.Context()
    with foxglove.open_mcap(path, context=context) as writer:
        writer.write_metadata(METADATA, metadata(P, "lab", control=False))
        recorder = Recorder(Channels(context, raw=True), FrameBuilder(P, "lab"))
        for s in samples:
            recorder.write(s)


def run_samples(n: int = 10) -> list[Sample]:
    out = [Sample(KEYS.world_alive, None, True, 0)]
    for t in range(n):
        if t == 4:
            out.append(Sample(KEYS.event("world"), event(t).encode(), True, t * S + 1))
        stats = wire.Stats("agent/1", t, {"time": t})
        out.append(Sample(KEYS.stats(1), stats.encode(), True, t * S + 2))
        out.append(
            Sample(
                KEYS.tick, tick(t, final=t == n - 1, late=(1,) if t == 3 else ()).encode(), True, t * S + 3
            )
        )
    return out


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    path = tmp_path / "run.mcap"
    write(path, run_samples())
    return path


def test_a_recording_keeps_every_payload_byte_for_byte(recording: Path) -> None:
    rec = Recording(recording)
    assert rec.params == P and rec.swarm == "lab"
    wanted = [(s.key, s.raw, s.ns) for s in run_samples() if s.raw is not None]
    assert list(rec.payloads()) == wanted
    with recording.open("rb") as f:
        reader = make_reader(f)
        logs = [
            (ch.topic, schema.name if schema else None)
            for schema, ch, _ in reader.iter_messages(topics=["/events"])
        ]
    assert logs == [("/events", "foxglove.Log")]


def conforms(value: Any, schema: dict[str, Any]) -> bool:
    """`value` is of the JSON Schema `schema`'s declared type (the subset the recordings use)."""
    kind = schema["type"]
    if kind == "object":
        props = schema["properties"]
        return isinstance(value, dict) and set(value) == set(props) and all(
            conforms(value[k], props[k]) for k in props)  # fmt: skip
    types = {"integer": (int,), "number": (int, float), "string": (str,), "boolean": (bool,)}[kind]
    return isinstance(value, types) and (kind == "boolean" or not isinstance(value, bool))


def test_the_recordings_schemas_are_foxgloves_and_its_messages_follow_them(recording: Path) -> None:
    from foxglove.messages import FrameTransforms, Log, SceneUpdate

    from zswarm.record.scene import scene_update

    with recording.open("rb") as f:
        got = [(schema, ch, m) for schema, ch, m in make_reader(f).iter_messages()]
    schemas = {ch.topic: schema for schema, ch, _ in got}
    # The scene and the log carry Foxglove's own protobuf schemas, byte for byte: Foxglove opens them as such.
    for topic, message in (("/scene", SceneUpdate), ("/tf", FrameTransforms), ("/events", Log)):
        theirs, ours = message.get_schema(), schemas[topic]
        assert ours is not None and (ours.name, ours.encoding, ours.data) == (theirs.name, theirs.encoding,
                                                                             theirs.data)  # fmt: skip
    # Each /scene message is the protobuf of that tick's frame.
    scenes = [m for _, ch, m in got if ch.topic == "/scene"]
    frames = list(Recording(recording).frames())
    assert [m.data for m in scenes] == [scene_update(f.frame, f.ns).encode() for f in frames]
    # The JSON channels declare a JSON Schema every message follows.
    for topic in ("/metrics", "/presence"):
        schema = schemas[topic]
        assert schema is not None and schema.encoding == "jsonschema"
        declared = json.loads(schema.data)
        assert declared["title"] == schema.name
        messages = [json.loads(m.data) for _, ch, m in got if ch.topic == topic]
        assert messages and all(conforms(m, declared) for m in messages), topic


def test_frames_of_a_recording_are_the_monitors(recording: Path) -> None:
    frames = [f.frame for f in Recording(recording).frames()]
    assert [f.t for f in frames] == list(range(10))
    f = frames[-1]
    assert f.xi == tick(9).covered_sum / (10 * 1) and f.theta == 10 / (10 * 3)
    assert f.late == 1 and f.alive == 3 and f.tracking == (False, False, True)
    assert f.dropped == {"world": {"decode": 1}, "agents": {"time": 9}}
    assert [len(g.events) for g in frames] == [0, 0, 0, 0, 1, 0, 0, 0, 0, 0]
    assert frames[4].events[0] == {"event": "agent_leave", "t": 4, "wall": 1.7e9, "source": "world",
                                   "subject": "agent/2", "detail": {"why": "x"}}  # fmt: skip


def test_refused_payloads_are_counted_not_fatal() -> None:
    b = FrameBuilder(P, "lab")
    assert b.feed(KEYS.tick, b"\x00garbage", 0.0) is None
    assert b.feed(KEYS.tick, tick(0, late=()).encode()[:-1] + b"\x90", 0.0) is None
    assert b.feed(KEYS.event("hub"), event(1).encode(), 0.0) is None  # a world Event on the hub's key
    assert b.drops.as_dict() == {"decode": 1, "shape": 1, "id": 1}
    frame = b.feed(KEYS.tick, tick(1).encode(), 0.0)
    assert frame is not None and frame.dropped["reader"] == {"decode": 1, "shape": 1, "id": 1}


def test_not_a_recording_is_refused_by_name(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="does not exist"):
        Recording(tmp_path / "none.mcap")
    (tmp_path / "text.mcap").write_text("hello")
    with pytest.raises(RecordingError, match="not a readable MCAP file"):
        Recording(tmp_path / "text.mcap")
    with foxglove.open_mcap(tmp_path / "other.mcap", context=foxglove.Context()):
        pass
    with pytest.raises(RecordingError, match="no 'zswarm' metadata"):
        Recording(tmp_path / "other.mcap")


# ------------------------------------------------------------------ replay


def frames(n: int) -> list[Timed]:
    b = FrameBuilder(P, "lab")
    out = []
    for t in range(n):
        if t in (3, 4):
            b.feed(KEYS.event("world"), event(t).encode(), 0.0)
        f = b.feed(KEYS.tick, tick(t).encode(), float(t))
        assert f is not None
        out.append(Timed(t * S, f))
    return out


class Steps:
    """A clock that moves one second at each look, and runs `at[k]` at look k."""

    def __init__(self, at: dict[int, Any] | None = None) -> None:
        self.now, self.looks, self.at = 0.0, 0, at or {}

    def __call__(self) -> float:
        self.looks += 1
        if self.looks in self.at:
            self.at[self.looks]()
        self.now += 1.0
        return self.now


def play(source: ReplaySource, n: int) -> list[Frame]:
    async def take() -> list[Frame]:
        out: list[Frame] = []
        async for f in source.frames():
            out.append(f)
            if len(out) == n:
                break
        return out

    return asyncio.run(take())


def test_replay_keeps_the_recorded_pace_times_speed() -> None:
    # One second of recording per look at speed 1: every frame in turn (the first is shown at once).
    src = ReplaySource(frames(10), rate=1000.0, hold=False, clock=Steps())
    assert [f.t for f in play(src, 20)] == list(range(10))
    # At speed 2 every other frame, carrying the events of those passed over; the last is always shown.
    src = ReplaySource(frames(10), rate=1000.0, speed=2.0, hold=False, clock=Steps())
    shown = play(src, 20)
    assert [f.t for f in shown] == [0, 2, 4, 6, 8, 9]
    assert [len(f.events) for f in shown] == [0, 0, 2, 0, 0, 0]


def test_pause_holds_the_replay_and_seek_shows_where_it_lands() -> None:
    src = ReplaySource(frames(10), rate=1000.0, hold=False)
    # Paused at the third look and resumed at the eighth: no frame is skipped meanwhile.
    src.clock = Steps({3: src.pause, 8: src.resume})
    assert [f.t for f in play(src, 4)] == [0, 1, 2, 3]
    src = ReplaySource(frames(10), rate=1000.0, hold=False, clock=Steps())
    src.pause()
    src.seek(7)
    assert [f.t for f in play(src, 1)] == [7]
    src.resume()
    assert [f.t for f in play(src, 10)] == [8, 9]
    src.seek(2)  # back, after the end
    assert [f.t for f in play(src, 1)] == [2]


def test_seek_takes_a_tick_not_a_frame_index() -> None:
    # A recording that starts at tick 3 and misses ticks 5, 6 and 8: indices and ticks differ.
    kept = [f for f in frames(10) if f.frame.t not in (0, 1, 2, 5, 6, 8)]
    src = ReplaySource(kept, rate=None, hold=False)
    assert (src.length, src.first_tick, src.last_tick) == (4, 3, 9)
    src.seek(7)
    assert src.position == 2 and [f.t for f in play(src, 9)] == [7, 9]
    src.seek(6)  # not recorded: the frame before it
    assert src.position == 1 and [f.t for f in play(src, 1)] == [4]
    src.seek(9.0)  # a JSON number may come as a float
    assert src.position == 3
    src.seek(3)
    assert src.position == 0


def test_seek_after_a_world_restart_goes_to_the_first_pass() -> None:
    # A world restarted from its checkpoint plays ticks 4 and 5 again.
    fs = frames(8)
    order = [0, 1, 2, 3, 4, 5, 4, 5, 6, 7]
    src = ReplaySource([Timed(q * S, fs[t].frame) for q, t in enumerate(order)], rate=None, hold=False)
    src.seek(5)
    assert src.position == 5
    src.seek(6)
    assert src.position == 8 and (src.first_tick, src.last_tick) == (0, 7)


def test_history_is_what_a_viewer_playing_from_the_start_saw_up_to_the_position() -> None:
    fs = frames(8)
    order = [0, 1, 2, 3, 4, 5, 4, 5, 6, 7]  # ticks 4 and 5 again after a world restart
    src = ReplaySource([Timed(q * S, fs[t].frame) for q, t in enumerate(order)], rate=None, hold=False)
    assert [f.t for f in src.history()] == [0]
    src.seek(3)
    assert [f.t for f in src.history()] == [0, 1, 2, 3]
    src.seek(7)  # the second pass replaces the first's ticks 4 and 5
    history = src.history()
    assert [f.t for f in history] == list(range(8))
    assert history[4] is fs[4].frame and [f.wall for f in history] == [fs[t].frame.wall for t in range(8)]


@pytest.mark.parametrize(
    ("t", "match"),
    [(2, "tick 2 is outside the recording: it holds ticks 3 to 9"), (10, "tick 10 is outside"),
     (-1, "tick -1 is outside"), (4.5, "seek to 4.5"), ("4", "seek to '4'"), (True, "seek to True"),
     (None, "seek to None")],
)  # fmt: skip
def test_seek_outside_the_recording_is_refused_and_stays(t: Any, match: str) -> None:
    src = ReplaySource(frames(10)[3:], rate=None, hold=False)
    src.seek(5)
    with pytest.raises(ParamError, match=match):
        src.seek(t)
    assert src.position == 2


def test_replay_prints_from_the_tick_it_is_told(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    replay.configure(parser)
    args = ["--print", "--rate", "1000", "--speed", "1000"]
    assert replay.run(parser.parse_args([str(recording), *args, "--start", "6"])) == 0
    out = capsys.readouterr()
    # From the tick asked for to the last; one frame passed over (its sleep overslept, on a loaded
    # machine) is the rate cap at work, so only the ends and the order are certain.
    shown = [int(line.split()[0][2:]) for line in out.out.splitlines()]
    assert shown[0] == 6 and shown[-1] == 9 and shown == sorted(set(shown)), shown
    assert out.err == f"{recording}: 10 ticks, 0 to 9\n"
    with pytest.raises(ParamError, match="tick 10 is outside the recording: it holds ticks 0 to 9"):
        replay.run(parser.parse_args([str(recording), *args, "--start", "10"]))
    with pytest.raises(ParamError, match=r"speed 0\.0 is not allowed"):
        replay.run(parser.parse_args([str(recording), "--print", "--speed", "0"]))


def test_every_frame_mode_yields_all() -> None:
    assert [f.t for f in play(ReplaySource(frames(6), rate=None, hold=False), 99)] == list(range(6))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"rate": 0.0}, "rate=0.0"),
        ({"rate": math.inf}, "rate=inf"),
        ({"speed": -1.0}, "speed -1.0"),
        ({"speed": "fast"}, "speed fast"),
    ],
)
def test_bad_replay_settings_are_refused(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ReplaySource(frames(2), **kw)
    with pytest.raises(ParamError, match="no tick"):
        ReplaySource([])


def test_a_replay_plays_into_the_dashboard(recording: Path) -> None:
    pytest.importorskip("aiohttp")
    websockets = pytest.importorskip("websockets")
    from zswarm.dash import server

    source = ReplaySource.open(str(recording), rate=100.0, speed=1000.0)

    async def view() -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
        url: asyncio.Future[str] = asyncio.get_running_loop().create_future()
        stop = asyncio.Event()
        serving = asyncio.create_task(server.serve(source, "127.0.0.1", 0, False, None, k=source.k,
                                                   on_ready=url.set_result, until=stop.wait()))  # fmt: skip
        async with websockets.connect((await url).replace("http", "ws") + "ws") as ws:

            async def upto(last: int) -> list[dict[str, Any]]:
                got: list[dict[str, Any]] = []
                while not got or got[-1].get("t") != last:
                    msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
                    got.append(msg["frame"] if msg["type"] == "frame" else msg)
                return got

            hello = json.loads(await asyncio.wait_for(ws.recv(), 10))
            got = await upto(9)
            # At the end the replay holds; the page seeks by tick, and a tick past the end is refused.
            await ws.send(json.dumps({"type": "replay", "op": "pause"}))
            await ws.send(json.dumps({"type": "replay", "op": "seek", "value": 12}))
            await ws.send(json.dumps({"type": "replay", "op": "seek", "value": 4}))
            after = await upto(4)
        stop.set()
        await serving
        return hello, got, after

    hello, got, after = asyncio.run(view())
    assert after[0] == {"type": "reply", "ok": False,
                        "text": "tick 12 is outside the recording: it holds ticks 0 to 9"}  # fmt: skip
    # The seek sends the recording's rows up to where it landed, then its frame.
    assert after[1]["type"] == "history" and [r["t"] for r in after[1]["history"]] == [0, 1, 2, 3, 4]
    assert [f["t"] for f in after[2:]] == [4]
    assert hello["replay"] == {"length": 10, "first": 0, "last": 9}
    assert hello["k"] == P.k and hello["controls"] is False
    assert got[-1]["xi"] == tick(9).covered_sum / 10 and got[-1]["late"] == 1


# ------------------------------------------------------------------ render


def call_render(*args: str) -> int:
    parser = argparse.ArgumentParser()
    render.configure(parser)
    return render.run(parser.parse_args(list(args)))


@pytest.fixture(scope="module")
def trace(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("trace")
    params = Params.from_dict({"n_agents": 6, "k": 2, "arena": 6.0, "steps": 12})
    write_trace(d / "tr.npz", params)
    write_trace(d / "tr.jsonl", params)
    return d / "tr.npz", d / "tr.jsonl"


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((), "nothing to write"),
        (("--out", "x.avi"), "a video is .mp4 or .gif"),
        (("--png", "x.png"), "go together"),
        (("--frames", "1,x", "--png", "x.png"), "comma-separated"),
        (("--frames", "1,99", "--png", "x.png"), r"tick\(s\) \[99\] are not in the file"),
        (("--out", "x.gif", "--size", "100"), "multiple of 16"),
        (("--out", "x.gif", "--every", "0"), "--every=0"),
    ],
)
def test_bad_render_flags_are_refused(trace: tuple[Path, Path], tmp_path: Path, args: tuple[str, ...],
                                      match: str) -> None:  # fmt: skip
    with pytest.raises(ParamError, match=match):
        call_render(str(trace[0]), *(a if not a.startswith("x.") else str(tmp_path / a) for a in args))


def test_render_refuses_what_it_cannot_read(tmp_path: Path) -> None:
    (tmp_path / "a.txt").write_text("")
    with pytest.raises(ParamError, match="not a recording"):
        render.load(tmp_path / "a.txt")
    (tmp_path / "b.jsonl").write_text("{}\n")
    with pytest.raises(ParamError, match="not a zswarm sim trace"):
        render.load(tmp_path / "b.jsonl")


def test_every_channel_decodes_by_its_declared_schema_alone(tmp_path: Path) -> None:
    pytest.importorskip("google.protobuf")
    pytest.importorskip("jsonschema")
    from by_schema import decode

    # Agent 2 leaves at tick 5; a payload of another wire version and one on a foreign key come too.
    samples = run_samples(8)
    for q, s in enumerate(samples):
        if s.key == KEYS.tick and s.raw is not None:
            t = wire.decode_tick(s.raw, P.arena, P.n_agents, P.n_targets).t
            if t >= 5:
                old = tick(t, final=t == 7)
                samples[q] = Sample(s.key, wire.Tick(**{**{f: getattr(old, f) for f in old.__slots__},
                    "ids": (0, 1), "x": old.x[:4], "s": old.s[:2]}).encode(), True, s.ns)  # fmt: skip
    other = msgpack.packb([wire.VERSION + 1, wire.STATS, "agent/1", 3, {}])
    samples += [
        Sample(KEYS.stats(1), other, True, 99 * S),
        Sample(f"{KEYS.root}/x/y", b"\x01", True, 99 * S + 1),
    ]
    path = tmp_path / "run.mcap"
    write(path, samples)
    decoded: dict[str, list[Any]] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            decoded.setdefault(channel.topic, []).append(
                decode(schema, channel.message_encoding, message.data)
            )
    wires = [t for t in decoded if t.startswith("/wire/")]
    assert set(decoded) == {"/scene", "/tf", "/metrics", "/events", "/presence", "/unparsed", *wires}
    assert sorted(wires) == [f"/wire/{KEYS.stats(1)}", f"/wire/{KEYS.event('world')}", f"/wire/{KEYS.tick}"]
    # Each agent and target its own entity with a label; the one that left is deleted.
    scenes = decoded["/scene"]
    assert [sorted(e["id"] for e in s["entities"]) for s in scenes[:1]] == [
        ["agent/0", "agent/1", "agent/2", "arena", "target/0"]]  # fmt: skip
    agent1 = next(e for e in scenes[0]["entities"] if e["id"] == "agent/1")
    assert agent1["texts"][0]["text"] == "1" and {"key": "label", "value": "agent 1"} in agent1["metadata"]
    deleted = [[(d["id"], d.get("type", "MATCHING_ID")) for d in s.get("deletions", [])] for s in scenes]
    assert deleted == [[]] * 5 + [[("agent/2", "MATCHING_ID")]] + [[]] * 2
    assert "agent/2" not in {e["id"] for e in scenes[6]["entities"]}
    # A frame per agent and target, where the scene draws it.
    tf = decoded["/tf"][0]["transforms"]
    assert [t["child_frame_id"] for t in tf] == ["agent/0", "agent/1", "agent/2", "target/0"]
    assert {t["parent_frame_id"] for t in tf} == {"arena"} and tf[2]["translation"]["x"] == 3.0
    # The wire channels are the messages' object views, field by field.
    ticks = decoded[f"/wire/{KEYS.tick}"]
    assert (
        [m["t"] for m in ticks] == list(range(8))
        and ticks[3]["late"] == [1]
        and ticks[0]["x"][:2] == [1.0, 1.0]
    )
    assert decoded[f"/wire/{KEYS.stats(1)}"][0] == {"source": "agent/1", "t": 0, "dropped": {"time": 0}}
    unparsed = [(u["key"], u["reason"]) for u in decoded["/unparsed"]]
    assert unparsed == [(KEYS.stats(1), "version"), (f"{KEYS.root}/x/y", "key")]
    # And the replay reads them back byte for byte, the unparsed ones too.
    assert list(Recording(path).payloads()) == [(s.key, s.raw, s.ns) for s in samples if s.raw is not None]


def test_the_relay_asks_for_the_sdks_subprotocol_and_answers_in_the_clients() -> None:
    from zswarm.record import relay

    ask = (b"GET / HTTP/1.1\r\nHost: h\r\nUpgrade: websocket\r\n"
           b"sec-websocket-protocol: foxglove.websocket.v1\r\nSec-WebSocket-Key: k\r\n\r\n")  # fmt: skip
    asked, changed = relay.request_for_sdk(ask)
    assert changed and b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n" in asked
    assert asked.replace(b"Sec-WebSocket-Protocol: foxglove.sdk.v1", b"") == ask.replace(
        b"sec-websocket-protocol: foxglove.websocket.v1", b"")  # fmt: skip
    answer = b"HTTP/1.1 101 Switching Protocols\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
    assert relay.response_for_legacy(answer) == answer.replace(b"sdk.v1", b"websocket.v1")
    both = ask.replace(b"foxglove.websocket.v1", b"foxglove.websocket.v1, foxglove.sdk.v1")
    assert relay.request_for_sdk(both) == (both, False)  # offered the new name: passed as it is
    assert relay.request_for_sdk(b"GET / HTTP/1.1\r\n\r\n") == (b"GET / HTTP/1.1\r\n\r\n", False)


def test_publish_puts_every_payload_and_token_on_the_new_swarm_at_the_recorded_pace(recording: Path) -> None:
    from zswarm.net.transport import MemoryBus
    from zswarm.record import publish

    bus = MemoryBus()
    heard: list[tuple[str, bytes | bool]] = []
    listener = bus.transport()
    listener.subscribe("zswarm/again/**", lambda k, raw: heard.append((k, raw)))
    listener.follow("zswarm/again/**/alive", lambda k, present: heard.append((k, present)))
    player = publish.Player(bus.transport(), "again")
    now = [100.0]
    waits: list[float] = []

    def sleep(s: float) -> None:
        waits.append(s)
        now[0] += s

    def put(it: publish.Item) -> None:
        player.put(it)
        bus.pump()

    publish.paced(publish.items(Recording(recording)), 4.0, put, clock=lambda: now[0], sleep=sleep)
    wanted = [(s.key.replace("zswarm/lab/", "zswarm/again/"), s.raw if s.raw is not None else s.present)
              for s in run_samples()]  # fmt: skip
    assert heard == wanted  # byte for byte, in order, tokens among them
    assert sum(waits) == pytest.approx((run_samples()[-1].ns - run_samples()[0].ns) / 1e9 / 4.0)
    assert (player.first_tick, player.last_tick, player.published) == (0, 9, 21)
    player.close()
    bus.pump()
    assert heard[-1] == ("zswarm/again/world/alive", False)


def test_publish_steps_a_tick_at_a_time_and_starts_at_a_tick(recording: Path) -> None:
    from zswarm.record import publish

    asked: list[int | None] = []
    put: list[publish.Item] = []

    def ask(t: int | None) -> bool:
        asked.append(t)
        return len(asked) <= 2

    stream = publish.from_tick(publish.items(Recording(recording)), 4)
    publish.stepped(stream, put.append, ask)
    assert asked == [4, 5, 6]
    # The token from before tick 4 first, then tick 4; then what came up to tick 5, with it.
    assert [(it.key, it.tick) for it in put] == [
        ("world/alive", None), ("world/tick", 4), ("agent/1/stats", None), ("world/tick", 5)]  # fmt: skip
    assert put[0].raw is None and put[0].present


def test_render_says_how_far_it_is(capsys: pytest.CaptureFixture[str]) -> None:
    import io

    now = [0.0]
    out = io.StringIO()
    progress = render.Progress(10, "drawing", period=2.0, out=out, clock=lambda: now[0])
    for _ in range(10):
        now[0] += 0.5
        progress.step()
    assert out.getvalue().splitlines() == [
        "render: drawing 4/10 frames (40 %), 2 s, about 3 s left",
        "render: drawing 8/10 frames (80 %), 4 s, about 1 s left",
        "render: drawing 10/10 frames (100 %), 5 s",
    ]
