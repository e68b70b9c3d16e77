"""`zswarm render FILE`: a recording or a simulator trace as a video or a picture.

FILE is a recording (`zswarm record`, .mcap) or a simulator trace
(`zswarm sim --trace`, .npz or JSON Lines). `--out run.mp4` (H.264, through
imageio-ffmpeg's ffmpeg) or `--out run.gif` writes a video of its frames;
`--frames 0,100,500 --png out.png` one picture with a panel per chosen
tick, drawn with matplotlib. A trace's tick t is the state after step t
(1 to T); a recording's ticks are the world's. docs/monitoring.md, "Video".
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from zswarm.params import ParamError, Params

SEARCHING, TRACKING, TARGET = "#1f77b4", "#ff7f0e", "#d62728"
VIDEO_SUFFIXES = (".mp4", ".gif")


@dataclass(frozen=True)
class Picture:
    """One frame to draw: poses (n, 2), tracking (n,), targets (j, 2)."""

    t: int
    x: np.ndarray
    tracking: np.ndarray
    targets: np.ndarray
    caption: str


@dataclass(frozen=True)
class Run:
    arena: float
    rho: float
    pictures: list[Picture]


def _caption(t: int, tracking: np.ndarray, more: str = "") -> str:
    return f"t = {t}   tracking {int(tracking.sum())}/{len(tracking)}{more}"


def _trace_picture(t: int, x: np.ndarray, s: np.ndarray, y: np.ndarray) -> Picture:
    s = s.astype(bool)
    return Picture(t, x, s, y, _caption(t, s))


def load(path: Path) -> Run:
    """A recording or a simulator trace, by its suffix."""
    if not path.is_file():
        raise ParamError(f"{path} does not exist")
    if path.suffix == ".mcap":
        from zswarm.record.reader import Recording  # MCAP support only when asked for

        rec = Recording(path)
        pictures = []
        for timed in rec.frames():
            f = timed.frame
            s = np.array(f.tracking, dtype=bool)
            x = np.array(f.x, dtype=float).reshape(-1, 2)
            more = f"   Xi {f.xi:.4f}   Theta {f.theta:.4f}"
            pictures.append(Picture(f.t, x, s, np.array(f.targets).reshape(-1, 2), _caption(f.t, s, more)))
        return Run(rec.params.arena, rec.params.radius, pictures)
    if path.suffix == ".npz":
        with np.load(path) as z:
            if not {"x", "tracking", "y", "params"} <= set(z.files):
                raise ParamError(f"{path} is not a zswarm sim trace (arrays x, tracking, y, params)")
            params = Params.from_dict(json.loads(str(z["params"])), source=str(path))
            x, s, y = z["x"], z["tracking"], z["y"]
        pictures = [_trace_picture(q + 1, x[q], s[q], y[q]) for q in range(len(x))]
        return Run(params.arena, params.radius, pictures)
    if path.suffix in (".jsonl", ".json"):
        lines = path.read_text().splitlines()
        try:
            head = json.loads(lines[0])
            params = Params.from_dict(head["params"], source=str(path))
            pictures = []
            for line in lines[1:]:
                rec = json.loads(line)
                agents = np.array(rec["agents"], dtype=float).reshape(-1, 3)
                y = np.array(rec["targets"], dtype=float).reshape(-1, 2)
                pictures.append(_trace_picture(int(rec["t"]), agents[:, :2], agents[:, 2], y))
        except (IndexError, KeyError, TypeError, ValueError) as exc:
            raise ParamError(f"{path} is not a zswarm sim trace in JSON Lines: {exc}") from None
        return Run(params.arena, params.radius, pictures)
    raise ParamError(f"{path}: not a recording (.mcap) or a sim trace (.npz, .jsonl)")


class Painter:
    """One matplotlib figure, redrawn for every picture (artists made once)."""

    def __init__(self, run: Run, size: int, axes: int = 1) -> None:
        import matplotlib

        matplotlib.use("Agg")  # no display; set before pyplot is imported
        import matplotlib.pyplot as plt
        from matplotlib.patches import Circle

        self.run = run
        dpi = 100
        self.fig = plt.figure(figsize=(size * axes / dpi, size / dpi), dpi=dpi)
        self.panels: list[dict[str, Any]] = []
        for q in range(axes):
            ax = self.fig.add_axes((q / axes + 0.02 / axes, 0.02, 0.96 / axes, 0.9))
            ax.set_xlim(0, run.arena)
            ax.set_ylim(0, run.arena)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            first = run.pictures[0]
            discs = [ax.add_patch(Circle((a, b), run.rho, color=TARGET, alpha=0.2)) for a, b in first.targets]
            targets = ax.scatter(first.targets[:, 0], first.targets[:, 1], marker="s", s=18, c=TARGET)
            agents = ax.scatter(first.x[:, 0], first.x[:, 1], s=14)
            title = ax.set_title("", fontsize=9)
            self.panels.append({"discs": discs, "targets": targets, "agents": agents, "title": title})

    def draw(self, pictures: list[Picture]) -> np.ndarray:
        """The figure with picture q in panel q, as an RGB array (height, width, 3)."""
        for panel, p in zip(self.panels, pictures, strict=True):
            for disc, (a, b) in zip(panel["discs"], p.targets, strict=True):
                disc.center = (a, b)
            panel["targets"].set_offsets(p.targets)
            panel["agents"].set_offsets(p.x)
            panel["agents"].set_facecolor([TRACKING if s else SEARCHING for s in p.tracking])
            panel["title"].set_text(p.caption)
        self.fig.canvas.draw()
        rgba = np.asarray(self.fig.canvas.buffer_rgba())  # type: ignore[attr-defined]
        return rgba[..., :3].copy()

    def close(self) -> None:
        import matplotlib.pyplot as plt

        plt.close(self.fig)


def pick(run: Run, ticks: list[int]) -> list[Picture]:
    by_t = {p.t: p for p in run.pictures}
    missing = [t for t in ticks if t not in by_t]
    if missing:
        first, last = run.pictures[0].t, run.pictures[-1].t
        raise ParamError(f"--frames: tick(s) {missing} are not in the file (it holds ticks {first}..{last})")
    return [by_t[t] for t in ticks]


class Progress:
    """Frames drawn so far, on stderr every `period` seconds (and at the end): a
    video of thousands of frames takes minutes."""

    def __init__(self, total: int, what: str, period: float = 2.0, out: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.total, self.what, self.period, self.clock = total, what, period, clock
        self.out = out if out is not None else sys.stderr
        self.start = self._said = clock()
        self.done = 0

    def step(self) -> None:
        self.done += 1
        now = self.clock()
        if now - self._said >= self.period or self.done == self.total:
            self._said = now
            spent = now - self.start
            left = spent / self.done * (self.total - self.done)
            more = f", about {left:.0f} s left" if self.done < self.total else ""
            share = 100 * self.done / self.total
            print(f"render: {self.what} {self.done}/{self.total} frames ({share:.0f} %), {spent:.0f} s{more}",
                  file=self.out, flush=True)  # fmt: skip


def video_frames(run: Run, painter: Painter, every: int) -> Iterator[np.ndarray]:
    pictures = run.pictures[::every]
    progress = Progress(len(pictures), "drawing")
    for p in pictures:
        yield painter.draw([p])
        progress.step()


def write_video(run: Run, out: Path, *, fps: float, every: int, size: int) -> int:
    """Write the video; how many frames it holds."""
    import imageio.v2 as imageio

    painter = Painter(run, size)
    try:
        if out.suffix == ".mp4":
            # H.264 in yuv420p (what every player reads) needs even sides; size is a multiple of 16.
            writer = imageio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=16)
        else:
            writer = imageio.get_writer(out, mode="I", duration=1000.0 / fps, loop=0)
        n = 0
        with writer:
            for frame in video_frames(run, painter, every):
                writer.append_data(frame)
                n += 1
        return n
    finally:
        painter.close()


def write_png(run: Run, out: Path, ticks: list[int], size: int) -> None:
    import imageio.v2 as imageio

    pictures = pick(run, ticks)
    painter = Painter(run, size, axes=len(pictures))
    try:
        imageio.imwrite(out, painter.draw(pictures))
    finally:
        painter.close()


def _ticks(text: str) -> list[int]:
    try:
        ticks = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ParamError(f"--frames {text!r} is not a comma-separated list of ticks") from None
    if not ticks:
        raise ParamError("--frames names no tick")
    return ticks


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="a recording (.mcap) or a sim trace (.npz, .jsonl)")
    parser.add_argument("--out", help="the video to write: .mp4 or .gif")
    parser.add_argument("--frames", help="ticks for --png, comma-separated (e.g. 0,100,500)")
    parser.add_argument("--png", help="the picture of the --frames ticks, one panel each")
    parser.add_argument("--fps", type=float, default=20.0, help="video frames a second (default 20)")
    parser.add_argument("--every", type=int, default=1, help="draw every K-th tick (default 1)")
    parser.add_argument("--size", type=int, default=640, help="pixels per side of a panel (default 640)")


def run(args: argparse.Namespace) -> int:
    if not args.out and not args.png:
        raise ParamError("nothing to write: pass --out FILE.mp4|.gif and/or --frames T,... --png FILE.png")
    if args.out and Path(args.out).suffix not in VIDEO_SUFFIXES:
        raise ParamError(f"--out {args.out}: a video is .mp4 or .gif")
    if bool(args.png) != bool(args.frames):
        raise ParamError("--png and --frames go together")
    if args.png and Path(args.png).suffix != ".png":
        raise ParamError(f"--png {args.png}: the picture is .png")
    if not 0 < args.fps <= 120:
        raise ParamError(f"--fps={args.fps} is not allowed: in (0, 120]")
    if args.every < 1:
        raise ParamError(f"--every={args.every} is not allowed: at least 1")
    if not (64 <= args.size <= 4096 and args.size % 16 == 0):
        raise ParamError(f"--size={args.size} is not allowed: a multiple of 16 in [64, 4096]")
    ticks = _ticks(args.frames) if args.frames else []
    print(f"render: reading {args.file}", file=sys.stderr, flush=True)
    data = load(Path(args.file))
    print(f"render: {len(data.pictures)} ticks read", file=sys.stderr, flush=True)
    if not data.pictures:
        raise ParamError(f"{args.file} holds no tick")
    if args.png:
        Path(args.png).parent.mkdir(parents=True, exist_ok=True)
        write_png(data, Path(args.png), ticks, args.size)
        print(f"wrote {args.png} (ticks {', '.join(map(str, ticks))})")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        n = write_video(data, Path(args.out), fps=args.fps, every=args.every, size=args.size)
        print(f"wrote {args.out} ({n} frames, {args.size}x{args.size}, {args.fps:g} fps)")
    return 0
