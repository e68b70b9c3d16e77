"""The dashboard in a real browser: a small swarm started by `zswarm up`,
`zswarm dash --controls` attached to its router and run directory, and the
page opened in headless Chromium (the Debian `chromium` package, driven by
playwright through its executable path: no browser download).

It checks that every agent and the target are drawn, that the numbers move
with the ticks, that the charts have axes with labels and ticks (read off a
screenshot), show the values under the pointer and zoom, that the agent
under the pointer is named, that the search box selects an agent, that a
clicked agent's neighbours are the strategy's k nearest (docs/strategy.md,
Step 4) as zswarm.dash.frames computes them, that the kill button kills an
agent through `up` (it leaves the page's alive count and its events reach
the timeline), and saves a screenshot
(in the test's directory; with ZSWARM_DOCS_SCREENSHOT=1 also as
docs/img/dashboard.png, taken with ZSWARM_DASH_AGENTS=30).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from tests.integration.conftest import ROOT, Procs, free_port, param_args, zswarm_cmd

pytest.importorskip("aiohttp", reason="the dashboard needs aiohttp (pip install -e '.[dash]')")
sync_api = pytest.importorskip("playwright.sync_api", reason="needs playwright (pip install playwright)")

from zswarm.dash.frames import frame_from_json, neighbours  # noqa: E402

pytestmark = pytest.mark.integration

CHROMIUM = os.environ.get("ZSWARM_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
]  # fmt: skip
# ZSWARM_DASH_AGENTS=30 makes a fuller picture for the docs.
N = int(os.environ.get("ZSWARM_DASH_AGENTS", "6"))
K = min(N - 1, max(3, N // 3))
PARAMS = {"n_agents": N, "k": K, "n_targets": 1, "steps": 100_000, "seed": 3}  # stopped by the test


@contextlib.contextmanager
def chromium_page(tmp_path: Path) -> Iterator[tuple[Any, list[str]]]:
    """A page in headless Chromium, and the page's uncaught errors as they come."""
    with sync_api.sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(tmp_path / "chromium-profile"), executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
            viewport={"width": 1280, "height": 900},
        )  # fmt: skip
        try:
            page = context.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            yield page, errors
        finally:
            context.close()


def start_dash(procs: Procs, run_dir: Path, endpoint: str, swarm: str) -> str:
    argv = [sys.executable, "-m", "zswarm.dash", "--port", "0", "--controls", "--run-dir", str(run_dir),
            "--connect", endpoint, "--swarm", swarm]  # fmt: skip
    proc = procs.start("dash", argv, stdout=True)
    assert proc.stdout is not None
    line = proc.stdout.readline().decode()
    assert line.startswith("ready http://127.0.0.1:"), f"dash did not start: {line!r} {procs.log('dash')}"
    return line.split()[1]


@pytest.mark.skipif(
    not Path(CHROMIUM).is_file(), reason=f"no Chromium at {CHROMIUM}: apt-get install chromium"
)
def test_dashboard_in_headless_chromium(procs: Procs, swarm: str, tmp_path: Path) -> None:
    run_dir, endpoint = tmp_path / "run", f"tcp/127.0.0.1:{free_port()}"
    up = [
        "up",
        *param_args(PARAMS),
        "--pace",
        "15",
        "--quiet",
        "--run-dir",
        str(run_dir),
        "--listen",
        endpoint,
    ]
    procs.start("up", zswarm_cmd(*up, "--swarm", swarm))
    # up writes its control endpoint once every process is started.
    procs.wait_for("up", lambda: (run_dir / "control.json").exists(), 120, "zswarm up to start its processes")
    url = start_dash(procs, run_dir, endpoint, swarm)

    with chromium_page(tmp_path) as (page, errors):
        page.goto(url)
        page.wait_for_function("window.dash.framesReceived >= 3", timeout=30_000)

        # Every agent and the target drawn, and said so in the page.
        first = page.evaluate("({t: dash.frame.t, agents: dash.agentsDrawn, targets: dash.targetsDrawn})")
        assert first["agents"] == N and first["targets"] == 1
        assert page.inner_text("#status") == "live" and not page.is_visible("#replay")
        assert page.inner_text("#n-agents") == str(N) and page.inner_text("#n-targets") == "1"

        # The numbers move with the ticks.
        page.wait_for_function(f"dash.frame.t >= {first['t'] + 10}", timeout=30_000)
        assert int(page.inner_text("#tick")) > first["t"]
        assert page.evaluate("dash.history.length") > 3

        # A click on an agent selects it; its neighbours are the strategy's.
        box = page.locator("#arena").bounding_box()
        assert box is not None
        f = frame_from_json(page.evaluate("dash.frame"))
        scale = box["width"] / f.arena
        x0, x1 = f.x[0]
        page.mouse.click(box["x"] + x0 * scale, box["y"] + box["height"] - x1 * scale)
        assert page.evaluate("dash.selected") is not None
        page.evaluate("dashSelect(2)")
        page.wait_for_function("dash.frame.agents['2'] !== undefined", timeout=30_000)
        got = page.evaluate("({frame: dash.frame, nbrs: dash.neighbours})")
        assert tuple(got["nbrs"]) == neighbours(frame_from_json(got["frame"]), 2, K)
        detail = got["frame"]["agents"]["2"]
        assert {"own", "offer", "a_r"} <= set(detail)
        page.wait_for_function("dash.frame.agents['2'] && 'attraction' in dash.frame.agents['2']",
                               timeout=30_000)  # fmt: skip
        assert "agent 2 at" in page.inner_text("#selection")

        check_charts_hover_and_search(page, tmp_path)

        # The kill button kills an agent through up: it leaves the count, and the timeline says so.
        victim = N - 1
        page.fill("#fault-agent", str(victim))
        page.click("#controls button[data-action=kill]")
        page.wait_for_function("document.getElementById('fault-reply').textContent.includes('applied')",
                               timeout=30_000)  # fmt: skip
        page.wait_for_function(f"dash.frame.alive === {N - 1} && dash.agentsDrawn === {N - 1}",
                               timeout=30_000)  # fmt: skip
        assert page.inner_text("#alive") == str(N - 1)
        page.wait_for_function(f"dash.events.some(e => e.subject === 'agent/{victim}')", timeout=30_000)
        assert f"agent/{victim}" in page.inner_text("#events")
        page.wait_for_timeout(1500)  # a few more ticks on the plots
        docs = os.environ.get("ZSWARM_DOCS_SCREENSHOT") == "1"
        if docs:  # a picture of the swarm at work: a tracking agent clicked
            page.wait_for_function("dash.frame.tracking.filter(Boolean).length >= 3", timeout=300_000)
            page.evaluate("dashSelect(dash.frame.ids[dash.frame.tracking.indexOf(true)])")
            page.wait_for_function(
                "(d => d && d.attraction && dash.frame.tracking.filter(Boolean).length >= 3)"
                "(dash.frame.agents[String(dash.selected)])", timeout=300_000,
            )  # fmt: skip
        shot = tmp_path / "dashboard.png"
        page.screenshot(path=str(shot), full_page=True)
        assert shot.stat().st_size > 10_000
        if docs:
            (ROOT / "docs" / "img").mkdir(exist_ok=True)
            shutil.copy(shot, ROOT / "docs" / "img" / "dashboard.png")
        assert errors == [], errors


def dark(pixels: Any) -> Any:
    """Where a screenshot (H x W x 3 or 4) is drawn in dark ink: text, ticks, axes."""
    return pixels[:, :, :3].max(axis=2) < 110


def check_charts_hover_and_search(page: Any, tmp_path: Path) -> None:
    """The charts have axes with labels and ticks, show values under the pointer and zoom; the arena
    names the agent under the pointer; the search box selects an agent; the favicon is served."""
    imageio = pytest.importorskip("imageio.v2")
    page.wait_for_function(
        "dashCharts.metrics !== null && dashCharts.metrics.data[0].length > 5", timeout=30_000
    )
    chart = page.locator("#plot-metrics canvas").first
    shot = tmp_path / "chart.png"
    chart.screenshot(path=str(shot))
    ink = dark(imageio.imread(shot))
    h = ink.shape[0]
    # The y axis's label (rotated, at the far left) and its tick values; the x axis's below the plot.
    assert ink[:, :16].sum() > 30, "no y-axis label drawn"
    assert ink[:, 16:48].sum() > 20, "no y-axis tick values drawn"
    assert ink[h - 18 :, 60:].sum() > 30, "no x-axis label drawn"
    assert ink[h - 48 : h - 18, 60:].sum() > 60, "no x-axis tick values drawn"
    assert page.evaluate("dashCharts.metrics.axes.map(a => a.label)") == ["tick", "Xi, Theta"]
    assert page.evaluate("dashCharts.load.axes.map(a => a.label)") == ["tick", "agents alive", "tick (ms)"]

    # Hovering the chart shows each series' value there in its legend.
    box = chart.bounding_box()
    assert box is not None
    page.mouse.move(box["x"] + box["width"] * 0.6, box["y"] + box["height"] * 0.4)
    values = "[...document.querySelectorAll('#plot-metrics .u-legend .u-value')].map(e => e.textContent)"
    page.wait_for_function(f"{values}[1] !== '-' && {values}[1] !== '--'", timeout=10_000)
    got = page.evaluate(values)
    assert got[0].isdigit() and all(0.0 <= float(v) <= 1.0 for v in got[1:3]), got

    # Dragging across the chart zooms in on the ticks dragged over; a double-click zooms out.
    span = "(s => s.max - s.min)(dashCharts.metrics.scales.x)"
    before = page.evaluate(span)
    page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.5)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.55, box["y"] + box["height"] * 0.5, steps=5)
    page.mouse.up()
    assert page.evaluate("dashCharts.zoomed") and page.evaluate(span) < 0.5 * before
    page.mouse.dblclick(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
    assert not page.evaluate("dashCharts.zoomed")

    # The agent under the pointer is named beside it. Frames keep coming while
    # the pointer moves (many, on a loaded machine), so the agent may have left
    # the spot by the time the pointer is there: then point again, at the newest.
    arena = page.locator("#arena").bounding_box()
    assert arena is not None
    for _ in range(20):
        f = frame_from_json(page.evaluate("dash.frame"))
        scale = arena["width"] / f.arena
        q = len(f.ids) // 2
        (x0, x1), wanted = f.x[q], f.ids[q]
        page.mouse.move(arena["x"] + 1, arena["y"] + 1)
        page.mouse.move(arena["x"] + x0 * scale, arena["y"] + arena["height"] - x1 * scale)
        if page.evaluate("!document.getElementById('arena-tip').hidden"):
            break
    else:
        raise AssertionError("no tip beside the agent pointed at, in 20 tries")
    hovered = page.evaluate("dash.hovered")
    assert page.inner_text("#arena-tip").startswith(f"agent {hovered}: ")
    # The agent pointed at, unless it moved off by the frame that came since (agents move little a tick).
    assert hovered in f.ids and (hovered == wanted or page.evaluate("dash.frame.t") > f.t)
    page.screenshot(path=str(tmp_path / "hover.png"), full_page=True)

    # The search box selects an agent by id, and says when there is none.
    page.fill("#find-agent", str(f.ids[0]))
    page.press("#find-agent", "Enter")
    page.wait_for_function(f"dash.selected === {f.ids[0]}", timeout=10_000)
    page.fill("#find-agent", "9999")
    page.press("#find-agent", "Enter")
    assert page.inner_text("#find-reply") == "agent 9999 is not alive"
    page.fill("#find-agent", "")
    page.press("#find-agent", "Enter")
    assert page.inner_text("#find-reply") == ""
    assert page.evaluate("fetch('/favicon.ico').then(r => r.status)") == 200


def write_recording(path: Path, ticks: Sequence[int]) -> None:
    """A recording of three agents holding only `ticks`, as a recorder that missed some writes it."""
    foxglove = pytest.importorskip(
        "foxglove", reason="recording needs foxglove-sdk (pip install -e '.[record]')"
    )
    pytest.importorskip("mcap")
    from zswarm import testing, wire
    from zswarm.params import Params
    from zswarm.record.builder import FrameBuilder
    from zswarm.record.command import Recorder, metadata
    from zswarm.record.feed import Sample
    from zswarm.record.scene import METADATA, Channels

    params = Params.from_dict({"n_agents": 3, "k": 2, "arena": 10.0, "n_targets": 1, "steps": 100})
    keys, context = wire.Keys("replay"), foxglove.Context()
    with foxglove.open_mcap(path, context=context) as writer:
        writer.write_metadata(METADATA, metadata(params, "replay", control=False))
        recorder = Recorder(Channels(context, raw=True), FrameBuilder(params, "replay"))
        for q, t in enumerate(ticks):
            tick = testing.tick(
                t, ids=(0, 1, 2), x=(1.0, 1.0, 2.0, 2.0, 3.0 + t / 100, 3.0), s=(t % 2 == 0, False, True),
                y=(5.0, 5.0), covered=(True,), engaged=1, covered_sum=t + 1, engaged_sum=t + 1, steps=t + 1,
                late=(), duration=0.002, lockstep=True, final=t == ticks[-1], dropped={},
            )  # fmt: skip
            recorder.write(Sample(keys.tick, tick.encode(), True, (q + 1) * 100_000_000))


@pytest.mark.skipif(
    not Path(CHROMIUM).is_file(), reason=f"no Chromium at {CHROMIUM}: apt-get install chromium"
)
def test_a_replay_seeks_by_tick_in_headless_chromium(procs: Procs, tmp_path: Path) -> None:
    # Ticks 20 to 59 without 30 to 34: a frame's index is not its tick.
    ticks = [t for t in range(20, 60) if not 30 <= t < 35]
    write_recording(tmp_path / "run.mcap", ticks)
    argv = zswarm_cmd("replay", str(tmp_path / "run.mcap"), "--port", "0", "--speed", "10")
    proc = procs.start("replay", argv, stdout=True)
    assert proc.stdout is not None
    line = proc.stdout.readline().decode()
    assert line.startswith("dashboard: http://127.0.0.1:"), (
        f"replay did not start: {line!r} {procs.log('replay')}"
    )

    def seek(page: Any, field: str, tick: int) -> None:
        page.evaluate(f"(el => {{ el.value = {tick}; el.dispatchEvent(new Event('change')); }})"
                      f"(document.getElementById('{field}'))")  # fmt: skip

    with chromium_page(tmp_path) as (page, errors):
        page.goto(line.split()[1])
        # It plays to the end and holds there; the seek controls span the recording's ticks.
        page.wait_for_function(
            "dash.replay !== null && dash.frame !== null && dash.frame.t === 59", timeout=30_000
        )
        assert page.is_visible("#replay") and not page.is_visible("#controls")
        assert page.inner_text("#status") == "replay"
        assert page.evaluate("['replay-seek', 'replay-tick'].map(id => [$(id).min, $(id).max])") == [
            ["20", "59"], ["20", "59"]]  # fmt: skip
        page.click("#replay-pause")
        seek(page, "replay-tick", 25)
        page.wait_for_function("dash.frame.t === 25", timeout=10_000)
        assert page.input_value("#replay-seek") == "25" and page.inner_text("#tick") == "25"
        # The plots show the recording up to where the seek landed, not only from there on.
        shown = "dash.history.map(r => r.t).join(',')"
        page.wait_for_function(f"{shown} === '20,21,22,23,24,25'", timeout=10_000)
        seek(page, "replay-seek", 32)  # not recorded: the frame before it
        page.wait_for_function("dash.frame.t === 29", timeout=10_000)
        page.wait_for_function(f"{shown} === '{','.join(str(t) for t in ticks if t <= 29)}'", timeout=10_000)
        seek(page, "replay-tick", 99)
        page.wait_for_function("$('replay-reply').textContent.includes('outside')", timeout=10_000)
        assert (
            page.inner_text("#replay-reply")
            == "refused: tick 99 is outside the recording: it holds ticks 20 to 59"
        )
        page.click("#replay-resume")
        page.wait_for_function("dash.frame.t === 59", timeout=30_000)
        # Playing on adds the frames the page is sent (a few a second) after those rows.
        after = [int(t) for t in page.evaluate(shown).split(",")]
        assert after[:10] == list(range(20, 30)) and after == sorted(set(after)) and after[-1] == 59, after
        assert page.inner_text("#replay-reply") == ""
        page.screenshot(path=str(tmp_path / "replay.png"), full_page=True)
        assert errors == [], errors
