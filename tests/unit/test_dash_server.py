"""The dashboard server: the page and its files, the hello, coalescing to the
page's rate without losing an event, selections, fault buttons and replay
commands; over a real local server (aiohttp's test server)."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import re
from collections import deque
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import pytest

pytest.importorskip("aiohttp")

from aiohttp.test_utils import TestClient, TestServer

from zswarm.dash.frames import Frame, frame_from_json
from zswarm.dash.server import STATIC, DashServer, FaultAction, add_row, history_row


def frame(t: int, events: tuple[dict[str, Any], ...] = ()) -> Frame:
    return Frame(t=t, wall=1000.0 + t, arena=25.0, rho=1.0, ids=(0, 1), x=((1.0, 1.0), (2.0, 2.0)),
                 tracking=(False, True), targets=((5.0, 5.0),), xi=t / 1000, theta=0.5, alive=2,
                 duration_ms=1.0, late=0, events=events)  # fmt: skip


def event(n: int) -> dict[str, Any]:
    return {
        "event": "agent_leave",
        "t": n,
        "wall": 1.0,
        "source": "world",
        "subject": f"agent/{n}",
        "detail": {},
    }


class FastSource:
    """Frames as fast as the loop goes (far above the page's rate), an event every 7th."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.done = asyncio.Event()
        self.selections: list[set[int]] = []

    async def frames(self) -> AsyncIterator[Frame]:
        for t in range(self.n):
            yield frame(t, (event(t),) if t % 7 == 0 else ())
            await asyncio.sleep(0.001)
        self.done.set()
        await asyncio.Event().wait()  # a live source never ends

    def select(self, ids: set[int]) -> None:
        self.selections.append(set(ids))


class ReplaySource(FastSource):
    length, first_tick, last_tick = 123, 10, 132

    def __init__(self) -> None:
        super().__init__(0)
        self.calls: list[tuple[str, Any]] = []

    def pause(self) -> None:
        self.calls.append(("pause", None))

    def resume(self) -> None:
        self.calls.append(("resume", None))

    def seek(self, t: int) -> None:
        if not self.first_tick <= t <= self.last_tick:
            raise ValueError(f"tick {t} is outside")
        self.calls.append(("seek", t))

    def history(self) -> list[Frame]:
        landed = [t for op, t in self.calls if op == "seek"][-1]
        return [frame(t) for t in range(self.first_tick, landed + 1)]

    def speed(self, x: float) -> None:
        if type(x) is not float:
            raise ValueError(f"speed {x} is not allowed")
        self.calls.append(("speed", x))


def with_client(server: DashServer, body: Callable[[TestClient[Any, Any]], Awaitable[None]]) -> None:
    async def main() -> None:
        async with TestClient(TestServer(server.app())) as client:
            await body(client)

    asyncio.run(main())


async def receive(ws: Any, timeout: float = 10.0) -> dict[str, Any]:
    msg = await ws.receive(timeout=timeout)
    return dict(json.loads(msg.data))


def test_page_and_files_are_served_and_nothing_comes_from_elsewhere() -> None:
    async def body(client: TestClient[Any, Any]) -> None:
        index = await client.get("/")
        assert index.status == 200
        html = await index.text()
        for ref in re.findall(r'(?:src|href)="([^"]+)"', html):
            assert ref.startswith("/static/"), ref
            assert (await client.get(ref)).status == 200
        assert (await client.get("/static/../server.py")).status in (403, 404)

        icon = await client.get("/favicon.ico")
        assert icon.status == 200 and icon.content_type == "image/svg+xml"

    with_client(DashServer(FastSource(0)), body)
    # No CDN, no font, script or style from elsewhere: nothing fetches an address off this server
    # (an SVG namespace or a licence's address is no fetch).
    fetch = re.compile(
        r"""(?:src|href)\s*=\s*["']?(?:https?:)?//|url\(\s*["']?(?:https?:)?//|@import|"""
        r"""fetch\(\s*["'](?:https?:)?//|XMLHttpRequest|new\s+WebSocket\(\s*["']wss?://"""
    )
    files = [path for path in STATIC.rglob("*") if path.is_file()]
    assert {p.name for p in files} >= {"index.html", "dash.js", "plots.js", "find.js", "uPlot.iife.min.js",
                                       "uPlot.LICENSE", "favicon.svg"}  # fmt: skip
    for path in files:
        assert not fetch.search(path.read_text()), path
    assert "MIT License" in (STATIC / "vendor" / "uPlot.LICENSE").read_text()


def test_frames_are_coalesced_to_the_rate_and_no_event_is_lost() -> None:
    n, rate = 300, 20.0
    source = FastSource(n)
    server = DashServer(source, max_rate=rate)

    async def body(client: TestClient[Any, Any]) -> None:
        loop = asyncio.get_running_loop()
        async with client.ws_connect("/ws") as ws:
            hello = await receive(ws)
            assert hello["type"] == "hello" and hello["controls"] is False and hello["replay"] is None
            start = loop.time()
            got: list[Frame] = []
            while not got or got[-1].t < n - 1:
                msg = await receive(ws)
                assert msg["type"] == "frame"
                got.append(frame_from_json(msg["frame"]))
            elapsed = loop.time() - start
        assert source.done.is_set()
        ts = [f.t for f in got]
        assert ts == sorted(set(ts)), "frames out of order or repeated"
        assert len(got) < n / 3, f"{len(got)} frames of {n}: not coalesced"
        assert len(got) <= elapsed * rate + 2, f"{len(got)} frames in {elapsed:.2f} s at most {rate}/s"
        # Events read before the viewer came are in its hello; the others ride in its frames.
        seen = [e["t"] for e in hello["events"]] + [e["t"] for f in got for e in f.events]
        assert seen == list(range(0, n, 7))
        assert server.frames_read == n

    with_client(server, body)


def test_a_late_viewer_gets_the_history_events_and_newest_frame_so_far() -> None:
    source = FastSource(50)
    server = DashServer(source, k=3)

    async def body(client: TestClient[Any, Any]) -> None:
        await asyncio.wait_for(source.done.wait(), 10)
        async with client.ws_connect("/ws") as ws:
            hello = await receive(ws)
            latest = await receive(ws)
        assert hello["k"] == 3
        assert [r["t"] for r in hello["history"]] == list(range(50))
        assert [e["t"] for e in hello["events"]] == list(range(0, 50, 7))
        # The source sends nothing more, yet the page shows its newest frame, its events not twice.
        assert latest["type"] == "frame" and latest["frame"]["t"] == 49 and latest["frame"]["events"] == []

    with_client(server, body)


def test_selection_is_the_union_over_viewers_and_ends_with_them() -> None:
    source = FastSource(0)

    async def body(client: TestClient[Any, Any]) -> None:
        async with client.ws_connect("/ws") as a, client.ws_connect("/ws") as b:
            await receive(a), await receive(b)
            await a.send_str(json.dumps({"type": "select", "ids": [3]}))
            await b.send_str(json.dumps({"type": "select", "ids": [5, "x"]}))
            for _ in range(200):
                if source.selections and source.selections[-1] == {3, 5}:
                    break
                await asyncio.sleep(0.01)
            assert source.selections[-1] == {3, 5}
            await a.close()
            for _ in range(200):
                if source.selections[-1] == {5}:
                    break
                await asyncio.sleep(0.01)
            assert source.selections[-1] == {5}

    with_client(DashServer(source), body)


def fault_reply(server: DashServer, msg: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}

    async def body(client: TestClient[Any, Any]) -> None:
        async with client.ws_connect("/ws") as ws:
            await receive(ws)
            await ws.send_str(json.dumps(msg))
            out.update(await receive(ws))

    with_client(server, body)
    return out


def test_fault_buttons_are_refused_without_controls() -> None:
    calls: list[tuple[str, int]] = []

    def fault(action: str, agent: int) -> str:
        calls.append((action, agent))
        return "done"

    reply = fault_reply(DashServer(FastSource(0), controls=False, fault=fault),
                        {"type": "fault", "action": "kill", "agent": 2})  # fmt: skip
    assert reply == {
        "type": "reply",
        "ok": False,
        "text": "controls are off: start the dashboard with --controls",
    }
    assert calls == []


def test_fault_buttons_call_the_fault_action_with_controls() -> None:
    calls: list[tuple[str, int]] = []

    def fault(action: str, agent: int) -> str:
        calls.append((action, agent))
        if action == "restart":
            raise RuntimeError("agent 2 is alive")
        return f"{action}ed agent {agent}"

    action: FaultAction = fault
    server = DashServer(FastSource(0), controls=True, fault=action)
    assert (
        fault_reply(server, {"type": "fault", "action": "freeze", "agent": 2})["text"] == "freezeed agent 2"
    )
    assert fault_reply(server, {"type": "fault", "action": "restart", "agent": 2}) == {
        "type": "reply", "ok": False, "text": "restart agent 2: agent 2 is alive"}  # fmt: skip
    bad = fault_reply(server, {"type": "fault", "action": "explode", "agent": 2})
    assert not bad["ok"] and "not a fault" in bad["text"]
    assert calls == [("freeze", 2), ("restart", 2)]


def test_replay_commands_reach_a_replay_source() -> None:
    source = ReplaySource()

    async def body(client: TestClient[Any, Any]) -> None:
        async with client.ws_connect("/ws") as ws:
            hello = await receive(ws)
            assert hello["replay"] == {"length": 123, "first": 10, "last": 132}
            sent = [("pause", None), ("seek", 40), ("seek", 5), ("speed", 2.0), ("speed", "fast"),
                    ("resume", None), ("close", None)]  # fmt: skip
            for op, value in sent:
                await ws.send_str(json.dumps({"type": "replay", "op": op, "value": value}))
            # What the source refuses comes back to the page that asked, in order; a seek that
            # lands also sends the rows up to it; the rest is silent.
            got = [await receive(ws) for _ in range(3)]
            assert [m["type"] for m in got] == ["history", "reply", "reply"]
            replies = got[1:]
            assert all(r["ok"] is False for r in replies)
            assert [r["text"] for r in replies] == ["tick 5 is outside", "speed fast is not allowed"]
            for _ in range(200):
                if len(source.calls) == 4:
                    break
                await asyncio.sleep(0.01)

    with_client(DashServer(source), body)
    assert source.calls == [("pause", None), ("seek", 40), ("speed", 2.0), ("resume", None)]


def test_a_seek_sends_every_viewer_the_recordings_rows_up_to_where_it_landed() -> None:
    source = ReplaySource()
    server = DashServer(source)

    async def body(client: TestClient[Any, Any]) -> None:
        async with client.ws_connect("/ws") as ws, client.ws_connect("/ws") as other:
            for w in (ws, other):
                assert (await receive(w))["type"] == "hello"
            await ws.send_str(json.dumps({"type": "replay", "op": "seek", "value": 40}))
            for w in (ws, other):
                msg = await receive(w)
                assert msg["type"] == "history"
                assert [r["t"] for r in msg["history"]] == list(range(10, 41))
            assert [r["t"] for r in server.history] == list(range(10, 41))
            await ws.send_str(json.dumps({"type": "replay", "op": "seek", "value": 5}))  # refused: no rows
            assert (await receive(ws))["type"] == "reply"

    with_client(server, body)


def test_metric_rows_go_back_with_the_ticks_and_a_frame_offered_again_is_one_row() -> None:
    rows: deque[dict[str, Any]] = deque()
    for t in (0, 1, 2, 3, 4, 2, 3, 3):
        add_row(rows, history_row(frame(t)))
    assert [r["t"] for r in rows] == [0, 1, 2, 3]
    add_row(rows, history_row(dataclasses.replace(frame(3), wall=5.0)))  # tick 3 of a restarted world
    assert [(r["t"], r["wall"]) for r in rows] == [(0, 1000.0), (1, 1001.0), (2, 1002.0), (3, 5.0)]


def test_max_rate_must_be_positive() -> None:
    with pytest.raises(ValueError, match="max_rate=0"):
        DashServer(FastSource(0), max_rate=0)
