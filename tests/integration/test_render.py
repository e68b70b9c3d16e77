"""`zswarm render` writes MP4, GIF and PNG through imageio's ffmpeg (a
process of its own), and the trace's two formats draw the same pictures."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

from zswarm.params import Params
from zswarm.record import render
from zswarm.sim.trace import write_trace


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


def test_a_trace_renders_to_mp4_gif_and_png(trace: tuple[Path, Path], tmp_path: Path) -> None:
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    npz, jsonl = trace
    mp4, gif, png = tmp_path / "a.mp4", tmp_path / "b.gif", tmp_path / "c.png"
    assert call_render(str(npz), "--out", str(mp4), "--size", "160", "--fps", "10") == 0
    reader = imageio.get_reader(mp4)
    assert reader.count_frames() == 12 and reader.get_meta_data()["size"] == (160, 160)
    reader.close()
    assert call_render(str(jsonl), "--out", str(gif), "--size", "96", "--every", "5") == 0
    assert [f.shape for f in imageio.mimread(gif)] == [(96, 96, 3)] * 3  # steps 1, 6, 11
    assert call_render(str(jsonl), "--frames", "1,6,12", "--png", str(png), "--size", "128") == 0
    picture = imageio.imread(png)
    assert picture.shape[:2] == (128, 3 * 128)
    # The two formats of one trace draw the same pictures.
    a, b = render.load(npz), render.load(jsonl)
    assert [p.t for p in a.pictures] == [p.t for p in b.pictures] == list(range(1, 13))
    assert all(
        (p.x == q.x).all() and (p.tracking == q.tracking).all()
        for p, q in zip(a.pictures, b.pictures, strict=True)
    )
