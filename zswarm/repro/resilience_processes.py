"""The resilience experiment's points over real processes: `zswarm up` in
lockstep (docs/faults.md, "Faults in the simulator and the resilience
experiment").

Each point is one run of `zswarm up` as a user starts it: its own router on
a free loopback port (scouting off, as ever), a hub, the world, the monitor
and N agent processes, the condition's fault plan given with `--faults`,
paced so that `up` sees every tick's record in time. `up` applies the plan's
faults between ticks (docs/faults.md, "Faults between ticks"), so a run's
covered and engaged sums, read from the monitor's end record, must equal
the simulator's with the same parameters, seed and plan, bit for bit. A run
that does not (a late tick, a hold that timed out, a tick missing from the
log) is reported as not equal with the reason its log gives. The
simulator's spread over many seeds is set beside them for information.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from zswarm.core.membership import Membership
from zswarm.core.seeds import derive_seed
from zswarm.launch import supervise
from zswarm.params import Params
from zswarm.repro.stats import summarise

PROCESS_FRACTIONS = (0.0, 0.4, 0.8)
PACE_HZ = 25.0  # ticks a second at most: up polls the log every 50 ms, so it sees each tick in time
DEADLINE_S = 0.5  # lockstep: the longest a tick waits for a killed agent's command
SPREAD = 2.0  # a run agrees when it differs from the simulator by at most this many sd of the seeds
Simulate = Callable[[Params, Membership], tuple[int, int]]


def toml_of(data: Mapping[str, Any]) -> str:
    """A fault plan's fields as TOML: scalars, a [chaos] table, [[fault]] entries."""

    def value(v: Any) -> str:
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = [f"{k} = {value(v)}" for k, v in data.items() if k not in ("chaos", "fault")]
    if isinstance(data.get("chaos"), dict):
        lines += ["", "[chaos]", *(f"{k} = {value(v)}" for k, v in data["chaos"].items())]
    for entry in data.get("fault", []):
        lines += ["", "[[fault]]", *(f"{k} = {value(v)}" for k, v in entry.items())]
    return "\n".join(lines) + "\n"


def read_log(path: Path, params: Params) -> dict[str, Any]:
    """What a point needs of a monitor log: the run's sums (from its end
    record), the tick whose record fired a kill, the first tick with fewer
    agents alive, and what in the log makes the run another than the
    simulator's (`reasons`). ValueError when the run did not end."""
    from zswarm.faults.report import load

    run = load(path)
    if run.end is None:
        raise ValueError(f"{path}: the run has no end record")
    steps = int(run.end["ticks"])
    kills = [ev.t for ev in run.events if ev.kind == "fault_kill" and ev.t is not None]
    fewer = next((tk.t for tk in run.ticks if tk.alive < params.n_agents), None)
    late = [tk for tk in run.ticks if tk.late]
    reasons = [f"{len(late)} late tick(s), the first {late[0].t} (closed without {late[0].late} "
               "agent(s)' command)"] if late else []  # fmt: skip
    for ev in (ev for ev in run.events if ev.kind == "hold_timeout"):
        awaited = [f"{ev.detail[k]} to {verb}" for k, verb in (("leaving", "leave"), ("coming", "come"))
                   if ev.detail.get(k)]  # fmt: skip
        reasons.append(f"hold_timeout at tick {ev.t}: agent(s) {' and '.join(awaited) or '?'} still awaited")
    missing = int(run.end.get("missing", 0))
    reasons += [f"{missing} tick(s) missing from the log"] if missing else []
    return {
        "covered": round(float(run.end["xi"]) * steps * params.n_targets),
        "engaged": round(float(run.end["theta"]) * steps * params.n_agents),
        "xi": float(run.end["xi"]),
        "theta": float(run.end["theta"]),
        "steps": steps,
        "logged": int(run.end.get("logged", len(run.ticks))),
        "missing": missing,
        "late_ticks": int(run.end.get("late_ticks", 0)),
        "reasons": reasons,
        "applied_at": min(kills, default=None),
        "fewer_at": fewer,
        "alive_end": run.ticks[-1].alive,
    }


def run_up(
    params: Params, plan_toml: str | None, run_dir: Path, pace: float, deadline: float
) -> dict[str, Any]:
    """One lockstep `zswarm up` run of these parameters and plan, in `run_dir`."""
    from zswarm.params import toml_text

    run_dir.mkdir(parents=True, exist_ok=True)
    config = run_dir / "point.toml"
    config.write_text(toml_text(params))
    argv = [
        *supervise.entry(),
        "up",
        "--config",
        str(config),
        "--run-dir",
        str(run_dir),
        "--lockstep",
        "--pace",
        f"{pace:g}",
        "--deadline",
        f"{deadline:g}",
        "--quiet",
        "--no-report",
    ]
    if plan_toml is not None:
        plan = run_dir / "faults.toml"
        plan.write_text(plan_toml)
        argv += ["--faults", str(plan)]
    timeout = 120.0 + 3.0 * params.steps / pace
    out_path = run_dir / "up.out"
    with out_path.open("w") as out:
        try:
            env = supervise.child_env()
            done = subprocess.run(argv, stdout=out, stderr=subprocess.STDOUT, timeout=timeout, env=env)
            code = done.returncode
        except subprocess.TimeoutExpired:
            code = None
    if code != 0:
        tail = out_path.read_text(errors="replace").strip().splitlines()[-3:]
        why = "timed out" if code is None else f"exited with {code}"
        raise RuntimeError(f"zswarm up in {run_dir} {why}: {' / '.join(tail)}")
    return read_log(run_dir / "monitor.jsonl", params)


def simulate(params: Params, members: Membership) -> tuple[int, int]:
    """The simulator's covered and engaged sums for these outages."""
    from zswarm.core.state import initial_world
    from zswarm.sim import engine

    res = engine.run_members(initial_world(params), params, params.steps, members)
    return res.covered, res.engaged


def point_seed(base_seed: int, r: int) -> int:
    """The seed of runtime replicate r (the in-memory points' too)."""
    return derive_seed(base_seed, {"runtime": r}, r)


def process_points(
    small: Params,
    conditions: Sequence[Any],
    seeds: int,
    spread_seeds: int,
    out: Path,
    pace: float = PACE_HZ,
    deadline: float = DEADLINE_S,
    quiet: bool = True,
    up: Callable[[Params, str | None, Path, float, float], dict[str, Any]] = run_up,
    sim: Simulate = simulate,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Each condition (a `resilience.Condition`) over real processes for
    `seeds` replicates, and the simulator over `spread_seeds` (the first
    `seeds` of them the same). The rows per run, each equal to the simulator
    with its seed or not and why, and per condition the agreement with the
    simulator's spread (for information)."""
    rows, agreement = [], []
    J, N, T = small.n_targets, small.n_agents, small.steps
    for c in conditions:
        sims: list[tuple[int, int]] = []
        for r in range(max(seeds, spread_seeds)):
            p = small.replace(seed=point_seed(small.seed, r))
            members = c.members(p)
            sims.append(sim(p, members))
            if r >= seeds:
                continue
            data = c.plan_data(p.seed)
            plan = toml_of(data) if "fault" in data or "chaos" in data else None
            got = up(p, plan, out / f"{c.curve}-{c.x:g}-seed{p.seed}", pace, deadline)
            why = list(got["reasons"])
            if (got["covered"], got["engaged"]) != sims[r]:
                why.append(f"covered, engaged {got['covered']}, {got['engaged']}; the simulator's "
                           f"{sims[r][0]}, {sims[r][1]}")  # fmt: skip
            rows.append({
                "curve": c.curve, "x": c.x, "n": N, "arena": p.arena, "steps": T, "seed": p.seed,
                "kill_at": c.kill_at if c.x > 0 else None, "applied_at": got["applied_at"],
                "fewer_at": got["fewer_at"], "alive_end": got["alive_end"], "missing": got["missing"],
                "late_ticks": got["late_ticks"],
                "xi_processes": got["xi"], "xi_sim": sims[r][0] / (T * J),
                "theta_processes": got["theta"], "theta_sim": sims[r][1] / (T * N),
                "equal": not why, "why": "; ".join(why),
            })  # fmt: skip
            if not quiet:
                verdict = "equal" if not why else f"NOT equal: {rows[-1]['why']}"
                print(f"real processes: {c.curve} {c.x:g}, seed {p.seed}: {verdict}", file=sys.stderr)
        xi = summarise([s[0] / (T * J) for s in sims])
        theta = summarise([s[1] / (T * N) for s in sims])
        mine = [row for row in rows if row["curve"] == c.curve and row["x"] == c.x]
        agreement.append({
            "curve": c.curve, "x": c.x, "runs": len(mine), "sim_runs": xi.n,
            "xi_processes": summarise([row["xi_processes"] for row in mine]).mean,
            "xi_sim": xi.mean, "xi_sd": xi.sd,
            "theta_processes": summarise([row["theta_processes"] for row in mine]).mean,
            "theta_sim": theta.mean, "theta_sd": theta.sd,
            "within": all(_within(row["xi_processes"] - row["xi_sim"], xi.sd)
                          and _within(row["theta_processes"] - row["theta_sim"], theta.sd) for row in mine),
        })  # fmt: skip
    return rows, agreement


def _within(difference: float, sd: float) -> bool:
    """Whether a run's difference from the simulator with its seed is within
    the spread the seeds themselves make (paired: a low seed is low in both)."""
    return abs(difference) <= SPREAD * (0.0 if math.isnan(sd) else sd) + 1e-12


def table_lines(rows: Sequence[dict[str, Any]], agreement: Sequence[dict[str, Any]]) -> list[str]:
    """The real-process sections of the table."""
    if not rows:
        return []
    lines = ["## Real processes (`zswarm up`, lockstep) against the simulator", "",
             "Each run against the simulator with the same parameters, seed and plan. `up` fires the kill "
             "when it sees the record of the tick before the planned one, and the world holds the planned "
             "tick until the agents have left: the covered and engaged sums must equal the simulator's, bit "
             "for bit, and the command fails otherwise.",
             "", "| fraction killed | N, arena | ticks | seed | kill planned at, fired after tick, "
             "first tick with fewer alive | late ticks | Xi processes | Xi simulator | Theta processes "
             "| Theta simulator | equal |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]  # fmt: skip

    def tick(v: int | None) -> str:
        return "-" if v is None else str(v)

    for r in rows:
        when = f"{tick(r['kill_at'])}, {tick(r['applied_at'])}, {tick(r['fewer_at'])}"
        lines.append(
            f"| {r['x']:g} | {r['n']}, L = {r['arena']:g} | {r['steps']} | {r['seed']} | {when} "
            f"| {r['late_ticks']} | {r['xi_processes']:.4f} | {r['xi_sim']:.4f} | {r['theta_processes']:.4f} "
            f"| {r['theta_sim']:.4f} | {'yes, bit for bit' if r['equal'] else 'NO: ' + r['why']} |"
        )
    lines += ["", f"For information, per fraction: the real-process runs' mean against the simulator's "
              f"mean and standard deviation over its runs (the same seeds first); within: every "
              f"real-process run differs from the simulator with its seed by at most {SPREAD:g} of those "
              "standard deviations, for Xi and Theta.", "",
              "| fraction killed | runs | Xi processes | Xi simulator (sd) | Theta processes "
              "| Theta simulator (sd) | simulator runs | within |",
              "|---:|---:|---:|---:|---:|---:|---:|---|"]  # fmt: skip
    for a in agreement:
        lines.append(
            f"| {a['x']:g} | {a['runs']} | {a['xi_processes']:.4f} | {a['xi_sim']:.4f} ({a['xi_sd']:.4f}) "
            f"| {a['theta_processes']:.4f} | {a['theta_sim']:.4f} ({a['theta_sd']:.4f}) | {a['sim_runs']} "
            f"| {'yes' if a['within'] else 'NO'} |"
        )
    return [*lines, ""]


def plot(path: Path, rows: Sequence[dict[str, Any]], agreement: Sequence[dict[str, Any]],
         memory: Sequence[dict[str, Any]]) -> Path | None:  # fmt: skip
    """Xi and Theta against the fraction killed at the small runtime size:
    the simulator's mean and spread, the real-process runs and the in-memory
    points of the same curve. None when there is nothing to draw."""
    lost = [m for m in memory if m.get("curve") == "lost"]
    if not rows and not lost:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, metric, label in ((axes[0], "xi", "Xi"), (axes[1], "theta", "Theta")):
        spread = sorted(agreement, key=lambda a: a["x"])
        if spread:
            sd = [0.0 if math.isnan(a[f"{metric}_sd"]) else SPREAD * a[f"{metric}_sd"] for a in spread]
            ax.errorbar([a["x"] for a in spread], [a[f"{metric}_sim"] for a in spread], yerr=sd, marker="o",
                        capsize=3, label=f"simulator (± {SPREAD:g} sd)")  # fmt: skip
        if rows:
            ax.plot([r["x"] for r in rows], [r[f"{metric}_processes"] for r in rows], "s", mfc="none",
                    label="real processes")  # fmt: skip
        if lost:
            ax.plot([m["x"] for m in lost], [m[f"{metric}_runtime"] for m in lost], "x", ms=8,
                    label="in-memory runtime")  # fmt: skip
        ax.set_xlabel("fraction of agents killed at once, never back")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    first = rows[0] if rows else lost[0]
    fig.suptitle(f"the runtime against the simulator: N = {first['n']}, L = {first['arena']:g}, "
                 f"{first['steps']} ticks", fontsize=10)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
