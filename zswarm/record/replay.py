"""`zswarm replay FILE`: play a recording back into the dashboard.

`ReplaySource` is the dashboard's `FrameSource` for a recording: the
recorded frames at the pace they were received, times `speed`, with pause,
resume and seek (to a tick, not a frame's index), at most `rate` frames a
second (the newest frame due, carrying the events of those passed over; the
last frame always). The frames are held in memory, so seeking is immediate.
docs/monitoring.md, "Recording and replay".
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import math
import sys
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

from zswarm.dash.frames import Frame
from zswarm.net import lifecycle, zconfig
from zswarm.params import ParamError
from zswarm.record.reader import Recording, Timed


class ReplaySource:
    """A recording as a dashboard frame source, with pause, resume, seek and speed."""

    def __init__(self, frames: list[Timed], *, rate: float | None = 30.0, speed: float = 1.0,
                 hold: bool = True, clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        if not frames:
            raise ParamError("the recording holds no tick")
        if rate is not None and not (math.isfinite(rate) and rate > 0):
            raise ParamError(f"rate={rate} is not allowed: a positive number of frames a second")
        self._frames = frames
        self._ns = [f.ns for f in frames]
        self._ticks = [f.frame.t for f in frames]
        self._highest = max(self._ticks)
        self.rate = rate
        self.hold = hold  # at the end, wait for a seek instead of ending
        self.clock = clock
        self._speed = 1.0
        self.speed(speed)
        self.paused = False
        self._pos = 0  # the next frame to show
        self._at_ns = frames[0].ns  # the recording's time the replay has reached
        self._shown = False  # the frame at the position changed (seek) and must be shown once

    k: int | None = None  # the recorded swarm's k (the dashboard shows a clicked agent's k neighbours)

    @classmethod
    def open(cls, path: str, **kw: Any) -> ReplaySource:
        rec = Recording(path)
        source = cls(list(rec.frames()), **kw)
        source.k = rec.params.k
        return source

    @property
    def length(self) -> int:
        """How many frames the recording holds."""
        return len(self._frames)

    @property
    def first_tick(self) -> int:
        """The tick of the first frame: the lowest tick one can seek to."""
        return self._ticks[0]

    @property
    def last_tick(self) -> int:
        """The highest tick recorded: the highest one can seek to."""
        return self._highest

    @property
    def position(self) -> int:
        """The index of the next frame to show."""
        return self._pos

    def ticks(self) -> list[int]:
        return list(self._ticks)

    def pause(self) -> None:
        self.paused = True

    def resume(self) -> None:
        self.paused = False

    def speed(self, x: float) -> None:
        if isinstance(x, bool) or not isinstance(x, int | float) or not (math.isfinite(x) and x > 0):
            raise ParamError(f"speed {x} is not allowed: a positive, finite factor")
        self._speed = float(x)

    def seek(self, t: int | float) -> None:
        """Go to tick t: its first frame, or the last frame before it if t
        was not recorded. A tick outside the recording is refused."""
        if isinstance(t, float) and t.is_integer():
            t = int(t)  # JSON numbers may arrive as 40.0
        if isinstance(t, bool) or not isinstance(t, int):
            raise ParamError(f"seek to {t!r} is not allowed: a tick is a whole number")
        if not self._ticks[0] <= t <= self._highest:
            raise ParamError(
                f"tick {t} is outside the recording: it holds ticks {self._ticks[0]} to {self._highest}"
            )
        # The first frame at tick t or past it; the ticks only go back where a
        # world restarted from a checkpoint, and then the earlier pass is the one meant.
        at = next(q for q, tq in enumerate(self._ticks) if tq >= t)
        self._pos = at if self._ticks[at] == t else at - 1
        self._at_ns = self._ns[self._pos]
        self._shown = False

    def history(self) -> list[Frame]:
        """The frames a viewer playing from the start would have seen by now:
        up to and including the frame at the position, from the last place
        before it where the ticks go back (a world restarted from its
        checkpoint) on, without the ones that restart repeated."""
        shown: list[Frame] = []
        for timed in self._frames[: self._pos + 1]:
            f = timed.frame
            while shown and shown[-1].t >= f.t:
                shown.pop()
            shown.append(f)
        return shown

    def _take(self, upto: int) -> Frame:
        """Frames [pos, upto] as one: the last, with the events of all."""
        chunk = self._frames[self._pos : upto + 1]
        self._pos = upto + 1
        last = chunk[-1].frame
        if len(chunk) == 1:
            return last
        events = tuple(e for f in chunk for e in f.frame.events)
        return dataclasses.replace(last, events=events)

    async def frames(self) -> AsyncIterator[Frame]:
        if self.rate is None:
            while self._pos < len(self._frames) or self.hold:
                if self.paused or self._pos >= len(self._frames):
                    await asyncio.sleep(0.05)
                    continue
                yield self._take(self._pos)
            return
        period = 1.0 / self.rate
        before = self.clock()
        while True:
            await asyncio.sleep(period)
            now = self.clock()
            elapsed, before = now - before, now
            if self._pos >= len(self._frames):
                if not self.hold:
                    return
                continue
            if not self._shown:  # a seek: show where it landed, paused or not
                self._shown = True
                yield self._take(self._pos)
                continue
            if self.paused:
                continue
            self._at_ns += int(elapsed * self._speed * 1e9)
            due = _last_at_or_before(self._ns, self._at_ns, self._pos)
            if due >= self._pos:
                yield self._take(due)


def _last_at_or_before(ns: list[int], at: int, start: int) -> int:
    """The last index from `start` on whose time is at most `at` (start - 1 if none)."""
    lo, hi = start, len(ns)
    while lo < hi:
        mid = (lo + hi) // 2
        if ns[mid] <= at:
            lo = mid + 1
        else:
            hi = mid
    return lo - 1


# ------------------------------------------------------------------ command


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="a recording made by zswarm record (.mcap)")
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed factor (default 1)")
    parser.add_argument("--rate", type=float, default=30.0, help="frames a second at most (default 30)")
    parser.add_argument("--start", type=int, default=None, metavar="TICK",
                        help="start at this tick (default: the recording's first)")  # fmt: skip
    parser.add_argument("--host", default="127.0.0.1", help="the dashboard's address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8050, help="the dashboard's port (default 8050)")
    parser.add_argument(
        "--print", action="store_true",
        help="no dashboard: print one line per frame (t, Xi, Theta, alive) and end with the recording",
    )  # fmt: skip
    g = parser.add_argument_group("onto the network (zswarm replay FILE --publish)")
    g.add_argument(
        "--publish", action="store_true",
        help="no dashboard: publish the recording on Zenoh, payloads and tokens, at its pace times --speed",
    )  # fmt: skip
    g.add_argument("--step", action="store_true", help="with --publish: a tick at a time, Enter for each")
    lifecycle.add_sched_argument(g, "batch")
    zconfig.add_zenoh_arguments(parser)
    parser.set_defaults(swarm=None)  # the recording's swarm id, unless --swarm


def _line(f: Frame) -> str:
    events = f" events={len(f.events)}" if f.events else ""
    return f"t={f.t} xi={f.xi!r} theta={f.theta!r} alive={f.alive} late={f.late}{events}"


async def print_frames(source: ReplaySource) -> None:
    async for f in source.frames():
        print(_line(f), flush=True)


def run(args: argparse.Namespace) -> int:
    if args.step and not args.publish:
        raise ParamError("--step goes with --publish: it steps what is published")
    if args.publish:
        if args.print:
            raise ParamError("--publish and --print do not go together: the one publishes, the other prints")
        from zswarm.record import publish

        return publish.run(args)
    if not 0 <= args.port < 65536:
        raise ParamError(f"--port={args.port} is not a TCP port (0: a free one)")
    source = ReplaySource.open(args.file, rate=args.rate, speed=args.speed, hold=not args.print)
    if args.start is not None:
        source.seek(args.start)
    print(f"{args.file}: {source.length} ticks, {source.first_tick} to {source.last_tick}", file=sys.stderr,
          flush=True)  # fmt: skip
    if args.print:
        asyncio.run(print_frames(source))
        return 0
    from zswarm.dash import server  # the dashboard's extra, only when a page is served

    def ready(url: str) -> None:
        print(f"dashboard: {url}", flush=True)

    # A replay has no fault buttons: there is no swarm to act on.
    serving = server.serve(source, args.host, args.port, False, None, k=source.k, on_ready=ready)
    asyncio.run(serving)
    return 0
