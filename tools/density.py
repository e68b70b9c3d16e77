"""Density: tracking Xi and engagement Theta against the swarm's density (an extension, not a claim).

Two sweeps run by `zswarm sweep` (the same code, called in this process):
the number of agents N at the paper's arena L = 25, and the arena's side L
at the paper's N = 50, both with rho = 1 fixed (SPEC's default rho is L/25,
which would scale the target's radius with the arena), k = 20, M = 20,
v_o = 0.2 and T = 100,000, for both target policies. The two sweeps meet at
the same densities N / L^2 (x 1/2, 1, 2, 4 the paper's), so the figure
shows whether density alone decides Xi and Theta, or the swarm's size and
the arena's size each count. docs/reproduction.md ("Density") reads it.

Writes results/density/: runs-n.jsonl and runs-l.jsonl (the sweeps' own
results, resumable), density.md (the table, with the commit and the
commands), density.json, and density.png (the figure, if matplotlib is
installed).

Usage: python tools/density.py [--seeds 8] [--workers 2] [--steps 100000] [--out results/density]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

from zswarm import cli
from zswarm.repro.stats import summarise

ROOT = Path(__file__).resolve().parent.parent
N_VALUES = (25, 50, 100, 200)  # at L = 25: densities x 1/2 .. x 4 the paper's
L_VALUES = (50.0, 35.355, 25.0, 17.678, 12.5)  # at N = 50: x 1/4 .. x 4
FIXED = ["--rho", "1", "--k", "20", "--memory", "20", "--v-target", "0.2"]
POLICIES = ("evasive", "nonevasive")


def sweep_args(which: str, seeds: int, steps: int, out: Path, workers: int) -> list[str]:
    axis = (
        ["--grid", "n_agents=" + ",".join(map(str, N_VALUES)), "--arena", "25"]
        if which == "n"
        else ["--grid", "arena=" + ",".join(f"{x:g}" for x in L_VALUES), "--n-agents", "50"]
    )
    return ["sweep", *axis, "--grid", "policy=" + ",".join(POLICIES), *FIXED, "--steps", str(steps),
            "--seeds", str(seeds), "--out", str(out), "--workers", str(workers), "--quiet"]  # fmt: skip


def commit() -> str:
    def git(*a: str) -> str:
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    head = git("rev-parse", "--short=12", "HEAD") or "unknown"
    dirty = bool(git("status", "--porcelain", "--", "zswarm", "tools"))
    return head + (" (uncommitted changes)" if dirty else "")


def table(records: list[dict[str, Any]], which: str) -> list[dict[str, Any]]:
    """One row per (policy, N or L): density, mean and 95 % t half-width of Xi and Theta."""
    groups: dict[tuple[str, float], list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        p = r["params"]
        groups[(p["policy"], p["n_agents"] if which == "n" else p["arena"])].append(r)
    rows = []
    for (policy, _), rs in sorted(groups.items()):
        p = rs[0]["params"]
        xi, th = summarise([r["xi"] for r in rs]), summarise([r["theta"] for r in rs])
        rows.append({
            "sweep": "N at L = 25" if which == "n" else "L at N = 50", "policy": policy,
            "n_agents": p["n_agents"], "arena": p["arena"], "density": p["n_agents"] / p["arena"] ** 2,
            "seeds": len(rs), "xi": xi.mean, "xi_hw": xi.half_width(), "theta": th.mean,
            "theta_hw": th.half_width(), "seed_values": sorted(r["seed"] for r in rs),
        })  # fmt: skip
    return rows


def figure(rows: list[dict[str, Any]], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    paper = 50 / 25.0**2
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, what, label in ((axes[0], "xi", "tracking Ξ"), (axes[1], "theta", "engagement Θ")):
        for policy, colour in zip(POLICIES, ("tab:red", "tab:blue"), strict=True):
            for sweep, style in (("N at L = 25", "-o"), ("L at N = 50", "--s")):
                pts = sorted((r for r in rows if r["policy"] == policy and r["sweep"] == sweep),
                             key=lambda r: r["density"])  # fmt: skip
                ax.errorbar([r["density"] / paper for r in pts], [r[what] for r in pts],
                            yerr=[r[f"{what}_hw"] for r in pts], fmt=style, color=colour, capsize=3,
                            label=f"{policy}, {sweep}")  # fmt: skip
        ax.set_xscale("log", base=2)
        ax.set_xlabel("density N / L² (× the paper's 50 / 25²)")
        ax.set_ylabel(label)
        ax.axvline(1.0, color="grey", lw=0.5)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(
        "Density sweep (rho = 1, k = 20, M = 20, v_o = 0.2; 95 % t intervals over seeds)", fontsize=9
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def markdown(rows: list[dict[str, Any]], head: str, commands: list[str], drawn: bool) -> str:
    lines = [
        "# Density sweep: Xi and Theta against N at L = 25 and against L at N = 50",
        "",
        f"Generated by `python tools/density.py`; code: {head}. An extension, not one of the paper's "
        'claims (docs/reproduction.md, "Density"). Mean ± half-width of the 95 % t interval over seeds.',
        "",
        "Commands (the same sweeps from the command line):",
        "",
        *(f"    zswarm {' '.join(c)}" for c in commands),
        "",
        "| sweep | policy | N | L | density × paper | seeds | Ξ | Θ |",
        "|---|---|---|---|---|---|---|---|",
    ]
    paper = 50 / 25.0**2
    for r in rows:
        lines.append(
            f"| {r['sweep']} | {r['policy']} | {r['n_agents']} | {r['arena']:g} | "
            f"{r['density'] / paper:.2f} | {r['seeds']} | {r['xi']:.3f} ± {r['xi_hw']:.3f} | "
            f"{r['theta']:.3f} ± {r['theta_hw']:.3f} |"
        )
    lines += [
        "",
        "![density](density.png)" if drawn else "(figure not drawn: matplotlib is not installed)",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--out", type=Path, default=Path("results/density"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows, commands = [], []
    for which in ("n", "l"):
        path = args.out / f"runs-{which}.jsonl"
        argv_ = sweep_args(which, args.seeds, args.steps, path, args.workers)
        code = cli.main(argv_)
        if code:
            return code
        shown = [a for a in argv_ if a not in ("--quiet",)]
        shown[shown.index("--out") + 1] = path.name
        commands.append(shown[: shown.index("--workers")] + shown[shown.index("--workers") + 2 :])
        records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        rows += table(records, which)
    drawn = figure(rows, args.out / "density.png")
    head = commit()
    (args.out / "density.md").write_text(markdown(rows, head, commands, drawn))
    data = {"commit": head, "steps": args.steps, "seeds": args.seeds, "rows": rows}
    (args.out / "density.json").write_text(json.dumps(data, indent=1, default=_nan) + "\n")
    print(markdown(rows, head, commands, drawn))
    return 0


def _nan(x: Any) -> Any:
    return None if isinstance(x, float) and math.isnan(x) else x


if __name__ == "__main__":
    sys.exit(main())
