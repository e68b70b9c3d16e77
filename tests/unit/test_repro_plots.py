"""The reproduction's figures on a small made-up table: every legend entry tells its series
apart (evasive from non-evasive, one speed from another), and the bands stay inside [0, 1]."""

from __future__ import annotations

from typing import Any

import pytest

pytest.importorskip("matplotlib")

from matplotlib.collections import PolyCollection
from matplotlib.colors import to_rgba

from zswarm.repro import plots
from zswarm.repro.data import Table
from zswarm.repro.plan import M_MAIN, POLICIES, PRESETS

KS = (1, 3, 5)


def table(speeds: tuple[float, ...]) -> Table:
    """Xi near 0 and Theta near 1 with a wide spread over three seeds: unclipped bands leave [0, 1]."""
    records: list[dict[str, Any]] = []
    for p in POLICIES:
        for v in speeds:
            for k in KS:
                for seed, (xi, theta) in enumerate(((0.0, 1.0), (0.0, 1.0), (0.2, 0.7))):
                    params = {"policy": p, "v_target": v, "n_targets": 1, "memory": M_MAIN, "k": k}
                    records.append({"params": params, "xi": xi, "theta": theta, "seed": seed})
    return Table.from_records(records)


def handle_style(h: Any) -> tuple[Any, ...]:
    return (to_rgba(h.get_color()), h.get_linestyle(), h.get_marker(), to_rgba(h.get_markerfacecolor()))


@pytest.mark.parametrize("which", ["xi", "theta"])
def test_figure_1s_legend_tells_every_series_apart_and_its_bands_stay_in_0_1(which: str) -> None:
    from dataclasses import replace

    grid = replace(PRESETS["quick"], ks=KS, speeds=(0.1, 0.2))
    plt = plots._plt()
    fig = plots.fig_speed(plt, table(grid.speeds), grid, which)
    try:
        (ax,) = fig.axes
        legend = ax.get_legend()
        labels = [t.get_text() for t in legend.get_texts()]
        assert sorted(labels) == sorted(
            f"{plots.LABEL[p]}, v_o/v_a={v / 0.1:g}" for p in POLICIES for v in (0.1, 0.2)
        )
        styles = [handle_style(h) for h in legend.legend_handles]
        assert len(set(styles)) == len(styles) == 4, styles
        # Of one speed (one colour), the two policies differ in their line, their marker and its fill.
        by_colour: dict[Any, list[tuple[Any, ...]]] = {}
        for s in styles:
            by_colour.setdefault(s[0], []).append(s)
        for pair in by_colour.values():
            (a, b) = pair
            assert a[1] != b[1] and a[2] != b[2] and a[3] != b[3], pair
        assert legend.handlelength >= 3
        # The bands are clipped to [0, 1] although mean -/+ half-width leaves it.
        bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
        assert len(bands) == 4
        ys = [y for band in bands for path in band.get_paths() for _, y in path.vertices]
        assert min(ys) >= 0.0 and max(ys) <= 1.0
        assert (min(ys) == 0.0) if which == "xi" else (max(ys) == 1.0)  # it would have gone past
    finally:
        plt.close(fig)


def test_the_band_is_clipped_but_not_moved() -> None:
    low, high = plots.clipped_band([0.05, 0.5, 0.97], [0.1, 0.1, 0.1])
    assert low == pytest.approx([0.0, 0.4, 0.87]) and high == pytest.approx([0.15, 0.6, 1.0])


def test_a_claim_line_is_wrapped_under_itself_not_cut() -> None:
    from zswarm.repro.command import claim_line

    text = "the optimum k* moves " * 20 + "the end"
    got = claim_line(7, "INCONCLUSIVE", text, width=80)
    lines = got.splitlines()
    assert lines[0].startswith("claim  7: INCONCLUSIVE  the optimum") and got.endswith("the end")
    assert all(len(line) <= 80 for line in lines) and len(lines) > 3
    assert all(line.startswith(" " * len("claim  7: INCONCLUSIVE  ")) for line in lines[1:])
    words = " ".join(f"claim 7: INCONCLUSIVE {text}".split())
    assert " ".join(" ".join(line.split()) for line in lines) == words  # every word kept, in order
