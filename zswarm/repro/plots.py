"""The figures, laid out like the paper's, as PNG files (needs matplotlib: zswarm[plots]).

The conventions are docs/reproduction.md, "Reading the report". Memory axes
are symmetric-log so that M = 0 sits on the axis with 1..2000. Nothing here
computes a result: every number comes from `data` or `claims`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

from zswarm.repro import claims
from zswarm.repro.data import Curve, Table
from zswarm.repro.plan import K_MEMORY, M_MAIN, POLICIES, V_AGENT, V_MAIN, Grid
from zswarm.repro.robots import RobotExperiment

STYLE = {"nonevasive": "-", "evasive": "--"}
MARKER = {"nonevasive": "o", "evasive": "s"}
LABEL = {"nonevasive": "non-evasive", "evasive": "evasive"}
LEGEND = {"handlelength": 3.6}  # long enough for a dashed line to show its dashes beside the marker


def _marks(p: str, color: Any) -> dict[str, Any]:
    """A policy's markers: non-evasive filled, evasive open (white inside)."""
    return {
        "marker": MARKER[p],
        "markerfacecolor": color if p == "nonevasive" else "white",
        "markeredgecolor": color,
    }


def clipped_band(mean: list[float], half: list[float]) -> tuple[list[float], list[float]]:
    """The band mean -/+ half, within [0, 1]."""
    return ([max(0.0, m - h) for m, h in zip(mean, half, strict=True)],
            [min(1.0, m + h) for m, h in zip(mean, half, strict=True)])  # fmt: skip


def available() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # files only: no display, no GUI backend
    import matplotlib.pyplot as plt

    return plt


def _band(ax: Any, c: Curve, which: str, color: Any, policy: str, label: str) -> None:
    stats = c.xi if which == "xi" else c.theta
    mean = [s.mean for s in stats]
    half = [s.half_width() if s.n > 1 else 0.0 for s in stats]  # one seed: no band
    ax.plot(c.x, mean, STYLE[policy], color=color, ms=4, label=label, **_marks(policy, color))
    low, high = clipped_band(mean, half)
    ax.fill_between(c.x, low, high, color=color, alpha=0.2, lw=0)


def _k_axes(ax: Any, ylabel: str) -> None:
    ax.set_xlabel("degree of connectivity k")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, **LEGEND)


def fig_speed(plt: Any, t: Table, g: Grid, which: str) -> Any:
    fig, ax = plt.subplots(figsize=(6, 4.2))
    cmap = plt.get_cmap("viridis")
    for i, v in enumerate(g.speeds):
        color = cmap(i / max(1, len(g.speeds) - 1) * 0.9)
        for p in POLICIES:
            _band(
                ax,
                t.over_k(p, v, 1, M_MAIN, g.ks),
                which,
                color,
                p,
                f"{LABEL[p]}, v_o/v_a={v / V_AGENT:g}",
            )
    _k_axes(ax, "tracking performance Ξ" if which == "xi" else "engagement ratio Θ")
    ax.set_title(
        f"Single target, M = {M_MAIN}, {g.seeds_for('speed')} seeds, T = {g.steps:,}, bands: 95 % intervals",
        fontsize=9,
    )
    return fig


def fig_targets(plt: Any, t: Table, g: Grid) -> Any:
    fig, ax = plt.subplots(figsize=(6, 4.2))
    cmap = plt.get_cmap("plasma")
    for i, j in enumerate(g.targets):
        color = cmap(i / max(1, len(g.targets) - 1) * 0.8)
        for p in POLICIES:
            _band(ax, t.over_k(p, V_MAIN, j, M_MAIN, g.ks), "xi", color, p, f"{LABEL[p]}, J={j}")
    _k_axes(ax, "tracking performance Ξ")
    ax.set_title(f"J targets, v_o = {V_MAIN}, M = {M_MAIN}", fontsize=9)
    return fig


def _m_axes(ax: Any, ylabel: str) -> None:
    ax.set_xscale("symlog", linthresh=1)
    ax.set_xlabel("memory length M (steps)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, **LEGEND)


def fig_memory(plt: Any, t: Table, g: Grid, which: str) -> Any:
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for p, color in zip(POLICIES, ("C3", "C0"), strict=True):
        _band(ax, t.over_m(p, V_MAIN, 1, g.memories, K_MEMORY), which, color, p, LABEL[p])
    _m_axes(ax, "tracking performance Ξ" if which == "xi" else "engagement ratio Θ")
    ax.set_title(f"Single target, k = {K_MEMORY}, v_o = {V_MAIN}", fontsize=9)
    return fig


def fig_memory_k(plt: Any, t: Table, g: Grid) -> Any:
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [3, 2]})
    cmap = plt.get_cmap("cividis")
    for i, m in enumerate(g.memories_mk):
        color = cmap(i / max(1, len(g.memories_mk) - 1))
        for p in POLICIES:
            c = t.over_k(p, V_MAIN, 1, m, g.ks)
            ax.plot(
                c.x, c.xi_mean, STYLE[p], color=color, ms=3, label=f"M={m}, {LABEL[p]}", **_marks(p, color)
            )
    _k_axes(ax, "tracking performance Ξ")
    ax.set_title("Ξ over (M, k): non-evasive solid, evasive dashed", fontsize=9)
    for p, color in zip(POLICIES, ("C3", "C0"), strict=True):
        pairs = claims.kstar_over_m(t, g, p)
        ax2.plot([m for m, _ in pairs], [k for _, k in pairs], STYLE[p], color=color, label=LABEL[p],
                 **_marks(p, color))  # fmt: skip
    _m_axes(ax2, "optimal connectivity k*")
    ax2.set_title("k* (refined argmax of Ξ over k) against M", fontsize=9)
    return fig


def fig_scatter(plt: Any, t: Table, g: Grid) -> Any:
    fig, axes = plt.subplots(2, 1, figsize=(6, 7.5), sharex=True)
    markers = "os^vDP*Xhp<>"
    kmax = max(g.ks)
    for ax, p in zip(axes, POLICIES, strict=True):
        for i, m in enumerate(g.memories_mk):
            pts = [(t.get(p, V_MAIN, 1, m, k), k) for k in g.ks]
            have = [(c, k) for c, k in pts if c is not None and c.xi]
            ax.scatter(
                [c.theta_s.mean for c, _ in have],
                [c.xi_s.mean for c, _ in have],
                c=[k / kmax for _, k in have],
                cmap="Greys",
                vmin=-0.15,
                vmax=1.0,
                marker=markers[i % len(markers)],
                edgecolors="k",
                linewidths=0.3,
                s=28,
                label=f"M={m}",
            )
        ax.set_ylabel("tracking performance Ξ")
        ax.set_title(f"{LABEL[p]} target (darker = higher k)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=4)
    axes[-1].set_xlabel("engagement ratio Θ")
    return fig


def fig_robots(plt: Any, exp: RobotExperiment) -> Any:
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    for ax, runs, title in zip(
        axes, (exp.without_memory, exp.with_memory), ("without memory", "with memory"), strict=True
    ):
        run = runs[0]
        assert run.path_x is not None and run.path_y is not None
        for i in range(run.path_x.shape[1]):
            ax.plot(run.path_x[:, i, 0], run.path_x[:, i, 1], lw=0.8)
            ax.plot(*run.path_x[0, i], "k^", ms=4)
        ax.plot(run.path_y[:, 0], run.path_y[:, 1], "r:", lw=1, label="target")
        ax.plot(*run.path_y[0], "r*", ms=9)
        ax.set_xlim(0, exp.setup.arena_m)
        ax.set_ylim(0, exp.setup.arena_m)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"run 1 {title}: tracking {100 * run.tracking:.1f}%", fontsize=9)
        ax.legend(fontsize=7)
    return fig


FIGURES: dict[str, tuple[str, Callable[[Any, Table, Grid], Any]]] = {
    "fig1_tracking_vs_k": ("Tracking vs k, single target", lambda plt, t, g: fig_speed(plt, t, g, "xi")),
    "fig2_engagement_vs_k": (
        "Engagement vs k, single target",
        lambda plt, t, g: fig_speed(plt, t, g, "theta"),
    ),
    "fig3_targets": ("Tracking vs k for J targets", fig_targets),
    "fig4_tracking_vs_memory": ("Tracking vs memory", lambda plt, t, g: fig_memory(plt, t, g, "xi")),
    "fig5_engagement_vs_memory": ("Engagement vs memory", lambda plt, t, g: fig_memory(plt, t, g, "theta")),
    "fig6_memory_k": ("Tracking over (M, k) and k*(M)", fig_memory_k),
    "fig7_engagement_tracking": ("Engagement-tracking scatter", fig_scatter),
}


def draw_all(
    t: Table,
    g: Grid,
    robots: RobotExperiment | None,
    out_dir: Path,
    on_figure: Callable[[int, int, str], None] | None = None,
) -> dict[str, Path]:
    """Write every figure; returns name -> file; `on_figure(q, n, name)` as
    each is begun (the report's progress). Raises ImportError without matplotlib."""
    plt = _plt()
    out_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    jobs: list[tuple[str, Callable[[], Any]]] = [
        (name, functools.partial(f, plt, t, g)) for name, (_, f) in FIGURES.items()
    ]
    if robots is not None and robots.with_memory and robots.without_memory:
        jobs.append(("robots_paths", lambda: fig_robots(plt, robots)))
    for q, (name, make) in enumerate(jobs, start=1):
        if on_figure is not None:
            on_figure(q, len(jobs), name)
        fig = make()
        fig.tight_layout()
        path = out_dir / f"{name}.png"
        fig.savefig(path, dpi=130)
        plt.close(fig)
        written[name] = path
    return written
