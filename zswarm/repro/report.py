"""REPRODUCTION.md: every figure with its data table and seeds, the verdicts, the robots.

The report only formats: numbers come from `data`, `claims` and `robots`,
and the text around them states how they were obtained (grid, thresholds,
estimators), so a reader can redo every verdict by hand from the tables
(docs/reproduction.md, "Reading the report").
"""

from __future__ import annotations

import csv
import math
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from zswarm.repro import claims as cl
from zswarm.repro.data import Cell, Table
from zswarm.repro.plan import (
    AXES,
    EXPERIMENTS,
    K_MEMORY,
    M_MAIN,
    POLICIES,
    V_AGENT,
    V_MAIN,
    Grid,
    Plan,
    Variant,
    base_params,
)
from zswarm.repro.robots import FOLLOW_FRACTION, RobotExperiment, RobotSetup
from zswarm.repro.stats import Summary, summarise

LABEL = {"nonevasive": "non-ev.", "evasive": "evasive"}
MARK = {cl.PASS: "✔", cl.FAIL: "✘", cl.INCONCLUSIVE: "?"}


@dataclass(frozen=True)
class RunInfo:
    command: str  # the explicit command that reproduces this report
    started: str  # ISO time of the first session
    wall_s: float  # wall time summed over every session of this grid
    sessions: int
    compute_s: float  # sum of per-run stepping times
    done: int  # runs with results
    total: int  # runs in the plan
    machine: str
    commit: str
    dirty: bool = False  # the code had uncommitted changes (written only with --allow-dirty)


@dataclass(frozen=True)
class Sensitivity:
    """Robot tracking under other setups: rows of (label, setup, experiment)."""

    rows: list[tuple[str, RobotSetup, RobotExperiment]] = field(default_factory=list)


@dataclass(frozen=True)
class VariantOutcome:
    """The verdicts under one variant (docs/reproduction.md, "Verdicts under every option").

    grid: the grid its simulations ran on (None: a reading of a claim's
    words, judged on this report's own runs); runs: its simulations."""

    variant: Variant
    verdicts: list[cl.Verdict]
    grid: Grid | None = None
    runs: int = 0


SHORT = {cl.PASS: "PASS", cl.FAIL: "FAIL", cl.INCONCLUSIVE: "inconcl.", cl.NOT_EVALUATED: "—"}


def _variants(lines: list[str], verdicts: list[cl.Verdict], outcomes: Sequence[VariantOutcome]) -> None:
    """The claim x variant table: which verdicts depend on which choice."""
    if not outcomes:
        return
    cols = [("this report", verdicts), *((o.variant.name, o.verdicts) for o in outcomes)]
    rows = []
    for i, v in enumerate(verdicts):
        cells = []
        for _, vs in cols:
            got = vs[i].status if i < len(vs) else cl.NOT_EVALUATED
            cells.append(f"{MARK.get(got, '')} {SHORT[got]}".strip())
        rows.append([f"{v.number}", *cells])
    grids = {
        (g.steps, tuple(g.seeds_for(e) for e in EXPERIMENTS), g.base_seed): g
        for g in (o.grid for o in outcomes)
        if g is not None
    }.values()
    lines += [
        "## Verdicts under every option",
        "",
        "Each column judges the claims with the same code under one of SPEC's options or one reading of a "
        "claim's words (`zswarm reproduce --variant NAME`); a verdict that changes along a row depends on "
        "that choice. Readings of a claim's words (moderate-*) are judged on this report's own runs. "
        "Options need their own simulations, run on a smaller grid; compare an option's column with "
        "**defaults**, SPEC's defaults on that same grid, not with this report's column.",
        "",
        *_table(["claim", *(name for name, _ in cols)], rows),
        "",
    ]
    for g in grids:
        seeds = ", ".join(f"{e} {g.seeds_for(e)}" for e in EXPERIMENTS)
        lines.append(f"- Options' grid: T = {g.steps:,}, seeds per point: {seeds}, base seed {g.base_seed}.")
    for o in outcomes:
        where = f"{o.runs} simulations" if o.grid is not None else "this report's runs"
        lines.append(f"- **{o.variant.name}**: {o.variant.what} ({where}).")
    lines.append("")
    changed = [
        o
        for o in outcomes
        if o.grid is None and [v.status for v in o.verdicts] != [v.status for v in verdicts]
    ]
    for o in changed:
        for v, w in zip(verdicts, o.verdicts, strict=True):
            if v.status != w.status:
                lines.append(f"- {o.variant.name}, claim {w.number}: {w.status} ({w.note or w.seen})"[:400])
    base = next((o for o in outcomes if o.variant.name == "defaults"), None)
    for o in outcomes:
        if base is None or o.grid is None or o is base:
            continue
        for v, w in zip(base.verdicts, o.verdicts, strict=True):
            if v.status != w.status:
                lines.append(f"- {o.variant.name}, claim {w.number}: {w.status} ({w.note or w.seen})"[:400])
    lines.append("")


def _ms(s: Summary, digits: int = 3) -> str:
    """Mean ± half-width of its 95 % t interval over seeds."""
    if s.n == 0 or math.isnan(s.mean):
        return "—"
    if s.n < 2:
        return f"{s.mean:.{digits}f} (1 seed)"
    return f"{s.mean:.{digits}f} ± {s.half_width():.{digits}f}"


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def _cell_text(c: Cell | None, which: str) -> str:
    if c is None or not c.xi:
        return "—"
    return _ms(c.xi_s if which == "xi" else c.theta_s)


def _seeds(lines: list[tuple[str, Cell | None]]) -> list[str]:
    body = [f"- {label}: {', '.join(str(s) for s in c.seeds)}" for label, c in lines if c is not None]
    return ["<details><summary>seeds of these runs</summary>", "", *body, "", "</details>", ""]


def _kstar_text(d: cl.Draws, p: str, v: float, j: int, m: int, ks: Sequence[int]) -> str:
    try:
        return cl.kstar_estimate(d, p, v, j, m, ks).text(1)
    except cl.Missing:
        return "—"


def _k_table(
    t: Table, g: Grid, cols: list[tuple[str, str, float, int, int]], which: str, d: cl.Draws
) -> list[str]:
    header = ["k", *(c[0] for c in cols)]
    rows = [[str(k), *(_cell_text(t.get(p, v, j, m, k), which) for _, p, v, j, m in cols)] for k in g.ks]
    kstar = ["**k\\***", *(_kstar_text(d, p, v, j, m, g.ks) for _, p, v, j, m in cols)]
    lines = _table(header, [*rows, kstar] if which == "xi" else rows)
    seeds = [(f"{lab}, k={k}", t.get(p, v, j, m, k)) for lab, p, v, j, m in cols for k in g.ks]
    return [*lines, "", *_seeds(seeds)]


def _figure(lines: list[str], title: str, name: str, figures: dict[str, Path] | None, caption: str) -> None:
    lines += [f"### {title}", ""]
    if figures and name in figures:
        lines += [f"![{title}](figures/{figures[name].name})", ""]
    lines += [caption, ""]


def _seen(v: cl.Verdict) -> str:
    if v.note:
        return v.note
    if v.status == cl.PASS:
        return f"all {len(v.checks)} checks pass (below)"
    return v.seen


def _verdicts(lines: list[str], verdicts: list[cl.Verdict]) -> None:
    lines += ["## Verdicts", ""]
    lines += _table(
        ["#", "claim (docs/reproduction.md)", "verdict", "what was seen"],
        [[str(v.number), v.claim, f"**{v.status}**", _seen(v)] for v in verdicts],
    )
    lines += ["", "Every check behind each verdict:", ""]
    for v in verdicts:
        lines.append(f"- **Claim {v.number} — {v.status}**" + (f" ({v.note})" if v.note else ""))
        lines += [f"  - {MARK[c.status]} {c.status}: {c.text}" for c in v.checks]
    lines.append("")


def _method(lines: list[str]) -> None:
    lines += [
        "## How the verdicts are computed",
        "",
        "Each check is one statistic of the seed means (named in its text) with its 95 % t interval: the "
        "statistic plus and minus t(df) standard errors. The standard error comes from a bootstrap over "
        "seeds (every grid point's seeds resampled with replacement, deviations scaled by sqrt(n / (n - 1)) "
        "so that a resampled mean has the variance of the sample mean, the statistic recomputed on each "
        "resample); the degrees of freedom are Welch-Satterthwaite's over the grid points the statistic "
        "depends on, weighted by their shares of its variance. A simulation study of this procedure "
        "(tools/interval_coverage.py, docs/reproduction.md) shows it holds its level where the percentile "
        "bootstrap used before did not. **PASS**: the "
        "whole interval is on the side of the threshold the claim states; **FAIL**: it is wholly on the "
        "other side; **INCONCLUSIVE**: it straddles the threshold, so the seeds cannot tell. A claim fails "
        "if any check fails, is inconclusive if none fails and one is inconclusive, and passes otherwise. "
        "k\\* is read on a grid of spacing 1 around the optimum: once the grid's runs are in, every integer "
        "k between the grid neighbours of each compared curve's argmax is run as well (the refinement), and "
        "k\\* is the vertex of the least-squares parabola in log k through every k of that window (kept "
        "inside it; a curve not refined, its optimum at an end of the grid, takes the parabola through "
        "its argmax and two neighbours); the window is chosen once from the observed means and the "
        "interval is kept inside the k run. "
        "Tables give mean ± the half-width of "
        "the 95 % t interval of the mean over seeds. The thresholds, fixed in `zswarm/repro/claims.py` "
        "before the full run (docs/reproduction.md gives the reading of each claim):",
        "",
        *_table(
            ["constant", "value", "meaning"], [[k, f"{v:g}", why] for k, (v, why) in cl.THRESHOLDS.items()]
        ),
        "",
    ]


def _start_text(s: RobotSetup) -> str:
    if s.target_start_m is None:
        return "uniform, out of reach"
    return f"{s.target_start_m:g} m from the centre"


def _robots(
    lines: list[str], exp: RobotExperiment | None, sens: Sensitivity | None, figures: dict[str, Path] | None
) -> None:
    lines += ["## Robot experiment (claim 10, the paper's Table 1)", ""]
    if exp is None or not exp.with_memory:
        lines += ["Not run (robot runs = 0).", ""]
        return
    s = exp.setup
    p = s.params(True, 0)
    tick = 1 / s.tick_hz
    lines += [
        "Six simulated differential-drive robots run the core's strategy unchanged "
        "(`zswarm/repro/robots.py`) inside what a real robot adds: each tick the robots report "
        "their positions with localisation jitter; the target computer moves the virtual target (the "
        "evasive policy, turning instantly) and counts coverage from those reports, as the paper's computer "
        "did; each robot decides from the reports, and its command reaches the wheels after the loop "
        "latency. The body turns toward the command within a turn-rate and an angular-acceleration "
        "limit, drives forward at |v_cmd|·max(0, cos error) within a linear-acceleration limit and "
        "the wheel speed the turn leaves, never sideways. Odometric drift is not modelled: with a virtual "
        "target everything lives in the robots' own reported frame, where a robot's drift moves nothing "
        "that is measured.",
        "",
        *_table(
            ["setting", "value", "source"],
            [
                ["robots, k", f"{s.n_robots}, {s.k}", "the paper (k = 5 is all-to-all)"],
                ["rho", f"{s.rho_m} m", "the paper"],
                ["robot top speed", f"{s.robot_speed} m/s", "the paper"],
                [
                    "target speed v_o",
                    f"{s.target_speed} m/s",
                    "the paper's average; the evasive policy moves at v_o (flight is capped at v_o, and with "
                    "r ≤ rho the cap always binds), so the measured mean below is v_o up to wall stops",
                ],
                ["memory", f"{s.memory_s:g} s = {p.memory} ticks, or 0", "the paper"],
                ["duration", f"{s.duration_s:g} s = {p.steps} ticks", "the paper (about 2 min)"],
                [
                    "decision tick",
                    f"{s.tick_hz:.4g} Hz ({tick:.3g} s)",
                    "length unit = rho; at this rate 0.1 m/s is the simulator's 0.1 rho/step and 15 s is 20 "
                    "steps, the paper's default memory, so every per-step constant of the strategy keeps its "
                    "simulated meaning",
                ],
                [
                    "turn-rate limit",
                    f"{s.turn_rate_deg_s:.1f} °/s",
                    "spinning on the spot at the paper's 0.10 m/s wheel speed with the 0.160 m wheel "
                    "track of ROBOTIS's TurtleBot3 Burger (turtlebot3_burger model.sdf; its e-Manual's "
                    "2.84 rad/s at 0.22 m/s is the same ratio)",
                ],
                [
                    "acceleration limits",
                    f"{s.accel_m_s2:g} m/s², {s.turn_accel_rad_s2:g} rad/s²",
                    "ROBOTIS's Nav2 parameters for the TurtleBot3 Burger (decel_lim_x, acc_lim_theta)",
                ],
                [
                    "loop latency",
                    f"{s.latency_s:g} s ({s.delay_substeps()} body substeps)",
                    "not in the paper; the loop period of the Robotarium, small differential-drive robots "
                    "whose poses also pass through a central computer (Pickem et al. 2017; its simulator's "
                    "time_step)",
                ],
                [
                    "localisation jitter",
                    f"sd {s.position_noise_m:g} m per axis, independent per tick",
                    "the TurtleBot3 Burger's laser range noise (model.sdf), as the jitter of a LIDAR-aided "
                    "pose report",
                ],
                [
                    "body integration",
                    f"{s.substeps} substeps per tick ({tick / s.substeps:.3g} s)",
                    "about the Robotarium loop period",
                ],
                [
                    "arena",
                    f"{s.arena_m:g} m × {s.arena_m:g} m",
                    "an indoor open area (not stated in the paper): 2 min at 0.1 m/s crosses it about "
                    "2.4 times",
                ],
                [
                    "robots start",
                    f"uniform in a disc of {s.centre_radius_m:g} m at the centre, random headings, at rest",
                    "the paper: robots arranged in the middle",
                ],
                [
                    "target starts",
                    _start_text(s),
                    "not in the paper. Uniform over the arena as in the simulations (docs/strategy.md, "
                    "World), redrawn while a robot is within rho: the paper's robots had to encounter the "
                    "target, so no run begins with it already found",
                ],
                [
                    "strategy lengths",
                    f"a_R,min = {p.a_r_min * s.unit_m:.2f} m, a_R,max = {p.a_r_max * s.unit_m:.2f} m, "
                    f"waypoint radius {p.waypoint_radius * s.unit_m:.2f} m"
                    + (
                        " (the simulations' fractions of L)"
                        if s.length_scale == "arena"
                        else " (kept in rho)"
                    ),
                    "the simulations' 2, 12 and 1.5 of an arena of 25, scaled to this arena as the paper's "
                    "robots scaled the simulated swarm down (kept in rho, a_R,max = 9 m would be almost "
                    "twice a 5 m arena: the sensitivity table has that row)",
                ],
                [
                    "target before its first contact",
                    "waypoints" if s.target_before_contact == "waypoints" else "coasts (the simulations')",
                    "the paper: the target follows waypoints until it encounters a robot, then evades "
                    "(Params.evasive_start)",
                ],
                [
                    "runs",
                    f"{s.runs} per condition, paired: run i of both conditions has the same seed "
                    "(robot starts, target start, noise)",
                    "the paper's count; the pairing is this reproduction's: the target start's variance "
                    "cancels",
                ],
            ],
        ),
        "",
        "No value was adjusted to the results; the sensitivity table below shows how Table 1 moves with the "
        "latency, the turn rate, where the target starts, the arena's size (not in the paper), the "
        "strategy's lengths kept in rho and a target that coasts from the start.",
        "",
    ]
    w, o = exp.percent(True), exp.percent(False)
    rows = [
        [
            str(i + 1),
            f"{a:.1f}",
            f"{ra.target_start_m:.2f}",
            str(ra.seed),
            f"{b:.1f}",
            f"{rb.target_start_m:.2f}",
            str(rb.seed),
        ]
        for i, (a, b, ra, rb) in enumerate(zip(o, w, exp.without_memory, exp.with_memory, strict=True))
    ]
    sw, so = summarise(w), summarise(o)
    lines += [
        "**Table 1.** Tracking performance Ξ (%) per run, with the target's start (m from the centre).",
        "",
        *_table(["run", "without memory", "start m", "seed", "with memory (15 s)", "start m", "seed"], rows),
        f"| **mean ± sd** | **{so.mean:.1f} ± {so.sd:.1f}** | | | **{sw.mean:.1f} ± {sw.sd:.1f}** | | |",
        "",
    ]
    if exp.paired is not None and exp.welch is not None:
        lines.append(
            f"Paired t-test over the runs (two-sided, claim 10's test): t = {exp.paired.t:.3f}, df = "
            f"{exp.paired.df:.0f}, **p = {exp.paired.p:.3g}** (Welch's unpaired test, for comparison: p = "
            f"{exp.welch.p:.3g})."
        )
    lines += ["", *_remain(exp), ""]
    tsp = [r.target_speed for r in exp.with_memory + exp.without_memory]
    rsp = [r.robot_speed for r in exp.with_memory + exp.without_memory]
    lines += [
        f"Measured mean target speed {summarise(tsp).mean * 100:.2f} cm/s, mean robot speed "
        f"{summarise(rsp).mean * 100:.2f} cm/s. Paper: 37.2 ± 4.6 % without, 49.4 ± 9.2 % with memory, "
        "p < 0.01 (its ± match the population sd, ddof = 0). The paper notes its robot numbers do not match "
        "its simulations either (scale, density, duration); only the direction and significance are claimed.",
        "",
    ]
    if figures and "robots_paths" in figures:
        lines += [
            "![robot paths](figures/robots_paths.png)",
            "",
            "Paths of run 1 of each condition (triangles: starts, star: target start).",
            "",
        ]
    if sens and sens.rows:
        lines += ["**Sensitivity of Table 1** (not used for the verdict; seeds derived the same way):", ""]
        srows = []
        for label, st, ex in sens.rows:
            a, b = summarise(ex.percent(False)), summarise(ex.percent(True))
            srows.append(
                [
                    label,
                    f"{st.latency_s:g}",
                    f"{st.turn_rate_deg_s:.1f}",
                    _start_text(st),
                    str(st.runs),
                    f"{a.mean:.1f} ± {a.sd:.1f}",
                    f"{b.mean:.1f} ± {b.sd:.1f}",
                    f"{ex.paired.p:.3g}" if ex.paired else "—",
                    f"{100 * ex.following(False):.0f} / {100 * ex.following(True):.0f}",
                ]
            )
        lines += _table(
            [
                "setup",
                "latency s",
                "turn °/s",
                "target start",
                "runs",
                "without memory %",
                "with memory %",
                "paired p",
                "follows % (without / with)",
            ],
            srows,
        )
        lines.append("")


def _remain(exp: RobotExperiment) -> list[str]:
    """Whether the memoryless robots "remain in place" as the paper's did."""
    n = len(exp.without_memory)
    return [
        f"**Do memoryless robots remain in place?** The paper's robots without memory \"tended to remain in "
        f'place even when the target had been encountered". Here the swarm *follows* the target (covers it '
        f"at least {100 * FOLLOW_FRACTION:.0f} % of the ticks after its first contact) in "
        f"**{100 * exp.following(False):.0f} %** of the {n} runs without memory and "
        f"{100 * exp.following(True):.0f} % with; the robots met the target in {exp.met(False)} and "
        f"{exp.met(True)} of the runs, and moved at {100 * exp.speed_after(False):.2f} cm/s without memory "
        f"and {100 * exp.speed_after(True):.2f} cm/s with after the first contact. "
        + (
            "So the memoryless robots here mostly do not remain in place: they follow the target, the "
            "opposite of the paper's mechanism; nothing was tuned to change that."
            if exp.following(False) >= 0.5
            else "So the memoryless robots here mostly lose the target once met, as the paper's did."
        )
    ]


def write_csv(path: Path, records: Sequence[dict[str, Any]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*AXES, "replicate", "seed", "xi", "theta", "wall_s"])
        for r in sorted(records, key=lambda r: ([str(r["params"][a]) for a in AXES], r.get("replicate", 0))):
            w.writerow(
                [
                    *(r["params"][a] for a in AXES),
                    r.get("replicate", ""),
                    r["seed"],
                    r["xi"],
                    r["theta"],
                    f"{r['wall_s']:.3f}",
                ]
            )


def _departures(g: Grid) -> list[str]:
    """Where these runs read the paper differently from its text, with the reason (values from Params)."""
    b = base_params(g)
    a_r_rule = str(getattr(b, "a_r_rule", "spec"))
    rows = [
        [
            "omega, c (Step 6)",
            f"{b.omega:g}, {b.c:g}",
            "text: 2 and 2; Algorithm 1: 1 and 0.5",
            "the text's pair; the authors' code lineage uses it and reproduces their published curves",
        ],
        [
            "repulsion strength (Step 7)",
            "alpha = a_R sqrt(pi / k)",
            "(a_R / r)^d: a_R alone",
            "the authors' code lineage; the text does not say how the strength scales with k",
        ],
        [
            "a_R update (Step 7)",
            f"rule {a_r_rule!r}: "
            + ("as written, may end below a_R,min" if a_r_rule == "spec" else "bounded"),
            f"a_R in [{b.a_r_min:g}, {b.a_r_max:g}], bounds stated",
            "the rule as written (and coded by the authors) steps past the bounds once; bounding it "
            "stiffens repulsion while tracking",
        ],
        [
            "evasive target",
            f"{b.evasion}: coasts straight between contacts, decaying contact counter",
            "waypoint motion between contacts, consecutive-contact counter",
            "under the literal reading memory stops mattering, against the paper's own results",
        ],
        [
            "speed limit (Step 8)",
            f"{b.speed_limit}: scaled to v_a only when faster",
            "Algorithm 1 normalises to v_a every step",
            "the text has agents expand to static equilibrium positions, which normalising forbids",
        ],
        [
            "attraction point (Step 5)",
            f"share = {b.share}: neighbours' own sightings, one hop",
            "not stated",
            "the lineage's rule; relay mode is an option",
        ],
        [
            "unstated constants",
            f"t_limit = {b.t_limit}, t_evade = {b.t_evade}, waypoint redrawn within {b.waypoint_radius:g} "
            f"or after {b.waypoint_period} steps",
            "not given",
            "the lineage's values",
        ],
        [
            "k grid",
            ", ".join(str(k) for k in g.ks),
            "every k in 1..49 (figures)",
            f"{len(g.ks)} of the {b.n_agents - 1} values keep the run short; dense where the optima lie",
        ],
    ]
    return [
        "## Departures from the paper's text",
        "",
        *_table(["what", "these runs", "the paper", "why"], rows),
        "",
    ]


def _summary(verdicts: list[cl.Verdict], drivers: dict[int, str]) -> list[str]:
    by: dict[str, list[cl.Verdict]] = {}
    for v in verdicts:
        by.setdefault(v.status, []).append(v)

    def nums(status: str) -> str:
        got = [str(v.number) for v in by.get(status, [])]
        return ("claims " + ", ".join(got)) if got else "none"

    lines = [
        "## Summary",
        "",
        f"- **Reproduced** (PASS): {nums(cl.PASS)}.",
        f"- **Not reproduced** (FAIL): {nums(cl.FAIL)}.",
        f"- **Undecided** (INCONCLUSIVE: the seeds cannot resolve it): {nums(cl.INCONCLUSIVE)}.",
    ]
    if by.get(cl.NOT_EVALUATED):
        lines.append(f"- **Not evaluated** (data missing): {nums(cl.NOT_EVALUATED)}.")
    for status, what in ((cl.FAIL, "fails on"), (cl.INCONCLUSIVE, "is undecided on")):
        for v in by.get(status, []):
            lines.append(f"- Claim {v.number} {what}: {v.seen}.")
            driver = drivers.get(v.number)
            if driver:
                lines.append(f"  What drives it: {driver}")
    lines.append("")
    return lines


def _drivers(
    t: Table, g: Grid, robots: RobotExperiment | None, sensitivity: Sensitivity | None
) -> dict[int, str]:
    """For the claims that can miss, what the data say drives the result (read with each verdict)."""
    out: dict[int, str] = {}
    ms = sorted(m for m in set(g.memories) | {0})
    xi = {m: t.cells.get(("nonevasive", V_MAIN, 1, m, K_MEMORY)) for m in ms}
    curve = [(m, c) for m, c in xi.items() if c is not None and c.xi]
    if len(curve) > 1 and curve[0][0] == 0:
        x0, th0 = curve[0][1].xi_s.mean, curve[0][1].theta_s.mean
        steps = ", ".join(
            f"M={m}: Xi {c.xi_s.mean:.3f} ({100 * (x0 - c.xi_s.mean) / x0:+.1f} % loss), "
            f"Theta {c.theta_s.mean:.3f}"
            for m, c in curve[1:]
            if m <= 4 * cl.MODERATE_M
        )
        out[7] = (
            f"against a non-evasive target memory costs Xi steadily as M grows, while engagement rises "
            f"(M=0: Xi {x0:.3f}, Theta {th0:.3f}; {steps}): agents hold on to sightings the target has "
            f"left behind. Which M counts as moderate (up to {cl.MODERATE_M}) and how large a loss is small "
            f"({100 * cl.SMALL_COST:.0f} %) are this project's readings of the paper's words, fixed before "
            f"the run."
        )
    if robots is not None and robots.without_memory:
        low = sum(1 for x in robots.percent(False) if x < 10)
        high = sum(1 for x in robots.percent(False) if x > 60)
        n = len(robots.without_memory)
        text = (
            f"the runs are all or nothing: without memory {low} of {n} runs tracked under 10 % and {high} "
            f"over 60 %, set by whether the robots find the target early; with so two-peaked an outcome "
            f"{n} runs a condition cannot resolve the difference"
        )
        big = [
            e
            for label, _, e in (sensitivity.rows if sensitivity else [])
            if label.startswith("chosen setup") and len(e.without_memory) > n
        ]
        if big and (welch := big[-1].paired) is not None:
            e = big[-1]
            without, with_ = statistics.mean(e.percent(False)), statistics.mean(e.percent(True))
            text += (
                f"; with {len(e.without_memory)} runs a condition memory helps clearly "
                f"({without:.1f} % without against {with_:.1f} % with, paired p = {welch.p:.2g}: "
                f"the sensitivity table)"
            )
        out[10] = text + "."
    return out


def _paper_numbers(t: Table, g: Grid, robots: RobotExperiment | None) -> list[str]:
    """The paper's figures carry no numbers; these are the ones its text gives, beside ours."""
    rel = [c.xi_s.sd / c.xi_s.mean for c in t.cells.values() if len(c.xi) > 1 and c.xi_s.mean > 0]
    relt = [
        c.theta_s.sd / c.theta_s.mean for c in t.cells.values() if len(c.theta) > 1 and c.theta_s.mean > 0
    ]

    def spread(xs: list[float]) -> str:
        if not xs:
            return "— (one seed per point)"
        xs = sorted(xs)
        return f"median {100 * xs[len(xs) // 2]:.2f} %, largest {100 * xs[-1]:.1f} % (over {len(xs)} points)"

    rows = [
        [
            "N, L, v_a, T",
            "50, 25, 0.1, 100,000",
            f"{base_params(g).n_agents}, {base_params(g).arena:g}, {V_AGENT}, {g.steps:,}",
        ],
        ["variability of Ξ between seeds (sd / mean)", "below 1 %", spread(rel)],
        ["variability of Θ between seeds (sd / mean)", "below 1 %", spread(relt)],
    ]
    if robots is not None and robots.with_memory and robots.without_memory:
        o, w = summarise(robots.percent(False)), summarise(robots.percent(True))
        p = f"paired p = {robots.paired.p:.2g}" if robots.paired is not None else "p: —"
        rows.append(
            [
                "robots: tracking without / with memory",
                "37.2 ± 4.6 % / 49.4 ± 9.2 %, p < 0.01",
                f"{o.mean:.1f} ± {o.sd:.1f} % / {w.mean:.1f} ± {w.sd:.1f} %, {p}",
            ]
        )
    return [
        "## The paper's numbers beside ours",
        "",
        "The paper's figures carry no numbers; every number its text gives is here (its claims are "
        "judged in the verdicts). The robots' ± is the sd over runs, as in the paper's Table 1.",
        "",
        *_table(["quantity", "paper", "zswarm"], rows),
        "",
    ]


DIRTY_BANNER = [
    "> [!CAUTION]",
    "> **UNCOMMITTED CODE.** This report was written with `--allow-dirty` from a tree whose code had "
    "uncommitted changes: the commit named below does not say what produced these numbers.",
    "",
]


def render(
    plan: Plan,
    table: Table,
    verdicts: list[cl.Verdict],
    robots: RobotExperiment | None,
    sensitivity: Sensitivity | None,
    figures: dict[str, Path] | None,
    figures_note: str,
    info: RunInfo,
    variants: Sequence[VariantOutcome] = (),
) -> str:
    g = plan.grid
    draws = cl.Draws(table)
    seeds = ", ".join(f"{e} {g.seeds_for(e)}" for e in EXPERIMENTS)
    lines = [
        "# Reproduction of Kwa, Leong Kit & Bouffanais (ALIFE 2021)",
        "",
        *(DIRTY_BANNER if info.dirty else []),
        "Generated by `zswarm reproduce`; do not edit by hand. How to read it: docs/reproduction.md.",
        "",
        *_summary(verdicts, _drivers(table, g, robots, sensitivity)),
        "## This run",
        "",
        f"- Command: `{info.command}`",
        f"- Grid: **{g.name}** (fingerprint {g.fingerprint()}), T = {g.steps:,} steps, seeds per point: "
        f"{seeds} (a point two experiments share has the larger count), base seed {g.base_seed}",
        f"- Runs: {info.done} of {info.total} simulations"
        + ("" if info.done == info.total else " — **INCOMPLETE: verdicts use only what has finished**"),
        f"- Wall time: {info.wall_s / 60:.1f} min over {info.sessions} session(s) (started {info.started}); "
        f"simulation compute {info.compute_s / 60:.1f} core-min",
        f"- Machine: {info.machine}; code: {info.commit}"
        + (" — **UNCOMMITTED CHANGES**" if info.dirty else ""),
        "- Settings (the defaults of docs/strategy.md; departures from the paper's text below): "
        "N = 50, L = 25, rho = 1, v_a = 0.1, omega = 2, c = 2, a_R,min = 2, a_R,max = 12 "
        "(a_r_rule = spec: a tracking agent's a_R may end below 2), delta_track = 0.75, "
        "delta_explore = 0.1, d = 6, evasive = coasting variant, t_limit = 10, t_evade = 30.",
        f"- Seeds: each run's seed is `derive_seed({g.base_seed}, point, replicate)` (zswarm.core.seeds), "
        "point = its (policy, v_target, n_targets, memory, k); shared configurations are run once. Every "
        "run's "
        "seed is listed under each table and in `data/runs.csv`; `runs.jsonl` holds every parameter.",
        f"- Figures: {figures_note}",
        "",
    ]
    _verdicts(lines, verdicts)
    _variants(lines, verdicts, variants)
    lines += _departures(g)
    lines += _paper_numbers(table, g, robots)
    lines += ["## Figures and data", ""]
    speed_cols = [(f"{LABEL[p]} {v / V_AGENT:g}", p, v, 1, M_MAIN) for p in POLICIES for v in g.speeds]
    _figure(
        lines,
        "Figure 1 — tracking vs k, one target",
        "fig1_tracking_vs_k",
        figures,
        f"Ξ (mean ± half-width of its 95 % interval over seeds) by k; columns: policy and v_o/v_a "
        f"(v_a = {V_AGENT}), M = {M_MAIN}.",
    )
    lines += _k_table(table, g, speed_cols, "xi", draws)
    _figure(
        lines,
        "Figure 2 — engagement vs k, one target",
        "fig2_engagement_vs_k",
        figures,
        "Θ for the same runs as figure 1.",
    )
    lines += _k_table(table, g, speed_cols, "theta", draws)
    tcols = [(f"{LABEL[p]} J={j}", p, V_MAIN, j, M_MAIN) for p in POLICIES for j in g.targets]
    _figure(
        lines,
        "Figure 3 — tracking vs k for J targets",
        "fig3_targets",
        figures,
        f"Ξ by k; v_o = {V_MAIN}, M = {M_MAIN}.",
    )
    lines += _k_table(table, g, tcols, "xi", draws)
    _figure(
        lines,
        "Figures 4 and 5 — tracking and engagement vs memory",
        "fig4_tracking_vs_memory",
        figures,
        f"k = {K_MEMORY}, v_o = {V_MAIN}.",
    )
    if figures and "fig5_engagement_vs_memory" in figures:
        lines += ["![Engagement vs memory](figures/fig5_engagement_vs_memory.png)", ""]
    mrows = []
    for m in g.memories:
        cells = [table.get(p, V_MAIN, 1, m, K_MEMORY) for p in POLICIES]
        mrows.append(
            [str(m), *(_cell_text(c, "xi") for c in cells), *(_cell_text(c, "theta") for c in cells)]
        )
    lines += _table(["M", *(f"Ξ {LABEL[p]}" for p in POLICIES), *(f"Θ {LABEL[p]}" for p in POLICIES)], mrows)
    lines += [
        "",
        *_seeds(
            [(f"{p}, M={m}", table.get(p, V_MAIN, 1, m, K_MEMORY)) for p in POLICIES for m in g.memories]
        ),
    ]
    mkcols = [(f"{LABEL[p]} M={m}", p, V_MAIN, 1, m) for p in POLICIES for m in g.memories_mk]
    _figure(
        lines,
        "Figure 6 — tracking over (M, k) and k*(M)",
        "fig6_memory_k",
        figures,
        f"Ξ by k for each M (v_o = {V_MAIN}); the last row is k\\* [95 % t interval].",
    )
    lines += _k_table(table, g, mkcols, "xi", draws)
    _figure(
        lines,
        "Figure 7 — engagement-tracking scatter",
        "fig7_engagement_tracking",
        figures,
        "Θ by k for each M, the same runs as figure 6 (the scatter plots Ξ of figure 6 against these).",
    )
    lines += _table(
        ["k", *(c[0] for c in mkcols)],
        [
            [str(k), *(_cell_text(table.get(p, v, j, m, k), "theta") for _, p, v, j, m in mkcols)]
            for k in g.ks
        ],
    )
    lines.append("")
    _robots(lines, robots, sensitivity, figures)
    _method(lines)
    return "\n".join(lines) + "\n"
