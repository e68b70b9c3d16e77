"""The dashboard's web server: a static page and one websocket per viewer.

This module owns what travels between a frame source and the browser: the
page (``static/``, served from here, nothing from elsewhere) and the JSON
messages on ``/ws`` (hello, frame, neighbours, reply and history to the
page; select, fault and replay from it). The source is read by one task,
and each viewer has its own sender: a slow viewer delays only itself, and
nothing waits for a viewer. docs/monitoring.md, "The page's protocol".
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
from collections import deque
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from zswarm.dash.frames import Frame, FrameSource, frame_to_json, neighbours

STATIC = Path(__file__).with_name("static")
MAX_RATE = 10.0  # frames a second per viewer
HISTORY = 20_000  # metric rows kept for a viewer that connects late
EVENTS = 2_000
ACTIONS = ("kill", "freeze", "restart")

# What a fault button calls: (action, agent id) -> a line saying what was done.
# It raises (ValueError, RuntimeError, OSError) with a message when it cannot.
FaultAction = Callable[[str, int], str]


def history_row(f: Frame) -> dict[str, Any]:
    return {"t": f.t, "wall": f.wall, "xi": f.xi, "theta": f.theta, "alive": f.alive,
            "duration_ms": f.duration_ms, "late": f.late}  # fmt: skip


def add_row(history: deque[dict[str, Any]], row: dict[str, Any]) -> None:
    """Append a frame's metric row, after removing the rows it goes back over
    (the same frame offered again, after a seek, is not added twice)."""
    if history and history[-1]["t"] == row["t"] and history[-1]["wall"] == row["wall"]:
        return
    while history and history[-1]["t"] >= row["t"]:
        history.pop()
    history.append(row)


class Viewer:
    """One open page: the newest frame it has not been sent yet, with the
    events of every frame it skipped."""

    def __init__(self, ws: web.WebSocketResponse) -> None:
        self.ws = ws
        self.pending: Frame | None = None
        self.ready = asyncio.Event()
        self.selected: set[int] = set()

    def offer(self, f: Frame) -> None:
        if self.pending is not None and self.pending.events:
            f = dataclasses.replace(f, events=self.pending.events + f.events)
        self.pending = f
        self.ready.set()

    def take(self) -> Frame | None:
        f, self.pending = self.pending, None
        self.ready.clear()
        return f


class DashServer:
    def __init__(self, source: FrameSource, *, controls: bool = False, fault: FaultAction | None = None,
                 k: int | None = None, max_rate: float = MAX_RATE) -> None:  # fmt: skip
        if max_rate <= 0:
            raise ValueError(f"max_rate={max_rate} is not allowed: above 0")
        if k is not None and k < 1:
            raise ValueError(f"k={k} is not allowed: at least 1")
        self.source = source
        self.controls = controls and fault is not None
        self.fault = fault
        self.k = k
        self.period = 1.0 / max_rate
        self.viewers: set[Viewer] = set()
        self.history: deque[dict[str, Any]] = deque(maxlen=HISTORY)
        self.events: deque[dict[str, Any]] = deque(maxlen=EVENTS)
        self.frames_read = 0
        self.latest: Frame | None = None  # shown at once to a viewer that connects

    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/", self.index)
        app.router.add_get("/favicon.ico", self.favicon)  # asked for whatever the page says
        app.router.add_get("/ws", self.websocket)
        app.router.add_static("/static/", STATIC, show_index=False)
        app.cleanup_ctx.append(self._reading)
        return app

    async def _reading(self, app: web.Application) -> Any:
        task = asyncio.create_task(self.read_source())
        yield
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    async def read_source(self) -> None:
        async for f in self.source.frames():
            self.frames_read += 1
            self.latest = f
            add_row(self.history, history_row(f))
            self.events.extend(f.events)
            for v in self.viewers:
                v.offer(f)

    async def index(self, request: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC / "index.html")

    async def favicon(self, request: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC / "favicon.svg", headers={"Content-Type": "image/svg+xml"})

    def hello(self) -> dict[str, Any]:
        length = getattr(self.source, "length", None)
        replay = None
        if length is not None:
            first, last = getattr(self.source, "first_tick", None), getattr(self.source, "last_tick", None)
            replay = {"length": length, "first": first, "last": last}
        return {"type": "hello", "controls": self.controls, "k": self.k, "replay": replay,
                "history": list(self.history), "events": list(self.events)}  # fmt: skip

    async def websocket(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        viewer = Viewer(ws)
        self.viewers.add(viewer)
        sender = asyncio.create_task(self._send(viewer))
        try:
            await ws.send_str(json.dumps(self.hello()))
            if self.latest is not None:  # a source that waits (a paused or ended replay) still shows
                viewer.offer(dataclasses.replace(self.latest, events=()))  # its events are in the hello
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await self.on_message(viewer, msg.data)
        finally:
            self.viewers.discard(viewer)
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sender
            self._select()
        return ws

    async def _send(self, viewer: Viewer) -> None:
        loop = asyncio.get_running_loop()
        while not viewer.ws.closed:
            await viewer.ready.wait()
            f = viewer.take()
            if f is None:
                continue
            start = loop.time()
            nbrs = self.neighbours(f, viewer.selected)
            msg = {"type": "frame", "frame": frame_to_json(f), "neighbours": nbrs}
            await viewer.ws.send_str(json.dumps(msg))
            await asyncio.sleep(max(self.period - (loop.time() - start), 0.0))

    def neighbours(self, f: Frame, selected: set[int]) -> dict[str, list[int]]:
        """The k neighbours in `f` of each selected agent alive in it (none without k)."""
        if self.k is None:
            return {}
        alive = set(f.ids)
        return {str(i): list(neighbours(f, i, self.k)) for i in sorted(selected) if i in alive}

    def _select(self) -> None:
        select = getattr(self.source, "select", None)
        if select is not None:
            select(set().union(*(v.selected for v in self.viewers)) if self.viewers else set())

    async def on_message(self, viewer: Viewer, text: str) -> None:
        try:
            msg = json.loads(text)
        except ValueError:
            return
        if not isinstance(msg, dict):
            return
        kind = msg.get("type")
        if kind == "select":
            ids = msg.get("ids")
            if isinstance(ids, list):
                viewer.selected = {i for i in ids if type(i) is int}
                self._select()
                f = self.latest
                if f is not None:
                    nbrs = self.neighbours(f, viewer.selected)
                    await viewer.ws.send_str(
                        json.dumps({"type": "neighbours", "t": f.t, "wall": f.wall, "neighbours": nbrs})
                    )
        elif kind == "fault":
            ok, text = await self.apply_fault(msg.get("action"), msg.get("agent"))
            await viewer.ws.send_str(json.dumps({"type": "reply", "ok": ok, "text": text}))
        elif kind == "replay":
            refused = self.replay(msg.get("op"), msg.get("value"))
            if refused is not None:
                await viewer.ws.send_str(json.dumps({"type": "reply", "ok": False, "text": refused}))
            elif msg.get("op") == "seek":
                await self._rewrite_history()

    async def _rewrite_history(self) -> None:
        """After a seek: the rows of the recording up to where it landed, here and on every page."""
        frames: Callable[[], list[Frame]] | None = getattr(self.source, "history", None)
        if frames is None:
            return
        self.history = deque((history_row(f) for f in frames()), maxlen=HISTORY)
        text = json.dumps({"type": "history", "history": list(self.history)})
        for v in list(self.viewers):
            v.pending = None  # a frame from before the seek would put its tick back on the plots
            with contextlib.suppress(ConnectionError):
                await v.ws.send_str(text)

    async def apply_fault(self, action: Any, agent: Any) -> tuple[bool, str]:
        if not self.controls or self.fault is None:
            return False, "controls are off: start the dashboard with --controls"
        if action not in ACTIONS or type(agent) is not int or agent < 0:
            return False, f"not a fault: {action!r} on agent {agent!r} (actions: {', '.join(ACTIONS)})"
        fault = self.fault
        try:  # the fault command may take a while: off the loop, so frames keep flowing
            text = await asyncio.get_running_loop().run_in_executor(None, fault, action, agent)
        except (ValueError, RuntimeError, OSError) as exc:
            return False, f"{action} agent {agent}: {exc}"
        return True, text

    def replay(self, op: Any, value: Any) -> str | None:
        """Pause, resume, seek (to a tick) or speed on a replay source; what
        was wrong if the source refused it (a tick outside the recording, a
        speed that is no positive number); ignored by a live source."""
        fn: Callable[..., Any] | None = getattr(self.source, op, None) if op in (
            "pause", "resume", "seek", "speed") else None  # fmt: skip
        if fn is None:
            return None
        try:
            fn(value) if op in ("seek", "speed") else fn()
        except ValueError as exc:
            return str(exc)
        return None


async def serve(
    source: FrameSource,
    host: str,
    port: int,
    controls: bool,
    fault: FaultAction | None,
    *,
    k: int | None = None,
    max_rate: float = MAX_RATE,
    on_ready: Callable[[str], None] | None = None,
    until: Awaitable[Any] | None = None,
) -> None:
    """Serve the page at http://host:port/ (port 0: a free one) until
    `until` completes (or forever); `on_ready(url)` once it listens."""
    server = DashServer(source, controls=controls, fault=fault, k=k, max_rate=max_rate)
    runner = web.AppRunner(server.app(), access_log=None)
    await runner.setup()
    try:
        site = web.TCPSite(runner, host, port)
        await site.start()
        bound = runner.addresses[0][1] if runner.addresses else port
        if on_ready is not None:
            on_ready(f"http://{host}:{bound}/")
        if until is None:
            await asyncio.Event().wait()
        else:
            await until
    finally:
        await runner.cleanup()
