"""The neighbours the dashboard shows: the strategy's own selection, computed
by the server (the page draws what it is sent), with every frame and in
answer to a selection."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Any

import numpy as np
import pytest

pytest.importorskip("aiohttp")

from aiohttp.test_utils import TestClient, TestServer

from zswarm.core import agents as rules
from zswarm.dash.frames import Frame, frame_from_json, nearest, neighbours
from zswarm.dash.server import DashServer

IDS = (0, 1, 4, 7, 9)
X = ((5.0, 5.0), (6.0, 5.0), (5.0, 4.0), (5.0, 5.5), (20.0, 20.0))


def frame(t: int) -> Frame:
    return Frame(t=t, wall=500.0 + t, arena=25.0, rho=1.0, ids=IDS, x=X, tracking=(False,) * 5,
                 targets=((1.0, 1.0),), xi=0.0, theta=0.0, alive=5, duration_ms=1.0, late=0)  # fmt: skip


class Frames:
    """`n` frames, one every few milliseconds; then nothing more (as a paused replay)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.done = asyncio.Event()

    async def frames(self) -> AsyncIterator[Frame]:
        for t in range(self.n):
            yield frame(t)
            await asyncio.sleep(0.005)
        self.done.set()
        await asyncio.Event().wait()


def run(server: DashServer, body: Any) -> None:
    async def main() -> None:
        async with TestClient(TestServer(server.app())) as client:
            await body(client)

    asyncio.run(main())


async def receive(ws: Any) -> dict[str, Any]:
    return dict(json.loads((await ws.receive(timeout=10.0)).data))


def test_each_frame_carries_the_selected_agents_neighbours() -> None:
    server = DashServer(Frames(10_000), k=2, max_rate=200.0)

    async def body(client: TestClient[Any, Any]) -> None:
        async with client.ws_connect("/ws") as ws:
            assert (await receive(ws))["type"] == "hello"
            await ws.send_str(json.dumps({"type": "select", "ids": [0, 9, 3]}))  # 3 is not alive
            for _ in range(200):
                msg = await receive(ws)
                if msg["type"] == "frame" and msg["neighbours"]:
                    break
            f = frame_from_json(msg["frame"])
            assert msg["neighbours"] == {"0": [7, 1], "9": list(neighbours(f, 9, 2))}
            await ws.send_str(json.dumps({"type": "select", "ids": []}))
            for _ in range(200):
                msg = await receive(ws)
                if msg["type"] == "frame" and not msg["neighbours"]:
                    break
            assert msg["neighbours"] == {}

    run(server, body)


def test_a_selection_is_answered_for_the_newest_frame_when_no_frame_comes() -> None:
    source = Frames(3)
    server = DashServer(source, k=3)

    async def body(client: TestClient[Any, Any]) -> None:
        await asyncio.wait_for(source.done.wait(), 10)
        async with client.ws_connect("/ws") as ws:
            assert (await receive(ws))["type"] == "hello"
            assert (await receive(ws))["frame"]["t"] == 2  # the newest, sent at once
            await ws.send_str(json.dumps({"type": "select", "ids": [4]}))
            msg = await receive(ws)
        # Agents 1 and 0 tie at distance 1 from agent 4: the lower id first.
        assert msg == {"type": "neighbours", "t": 2, "wall": 502.0, "neighbours": {"4": [0, 1, 7]}}

    run(server, body)


def test_without_k_no_neighbours_are_sent() -> None:
    source = Frames(3)
    server = DashServer(source)

    async def body(client: TestClient[Any, Any]) -> None:
        await asyncio.wait_for(source.done.wait(), 10)
        async with client.ws_connect("/ws") as ws:
            await receive(ws), await receive(ws)
            await ws.send_str(json.dumps({"type": "select", "ids": [4]}))
            assert (await receive(ws))["neighbours"] == {}

    run(server, body)
    with pytest.raises(ValueError, match="k=0 is not allowed"):
        DashServer(source, k=0)


def test_nearest_is_the_array_rule_whatever_the_order_of_the_ids() -> None:
    g = np.random.default_rng(8)
    for _ in range(300):
        n = int(g.integers(2, 30))
        ids = g.choice(100, size=n, replace=False)
        x = 10.0 + g.integers(0, 4, (n, 2)) * 0.5  # many exact ties
        me, k = int(g.choice(ids)), int(g.integers(1, n + 3))
        by_id = np.argsort(ids)
        q = int(np.flatnonzero(ids == me)[0])
        order, _ = rules.neighbours(x[[q]], np.array([me]), x[by_id], ids[by_id], k)
        got = nearest(tuple(ids.tolist()), tuple(map(tuple, x.tolist())), me, k)
        assert got == tuple(ids[by_id][order[0]].tolist())
