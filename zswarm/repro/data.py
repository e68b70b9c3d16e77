"""Results grouped by configuration: seed statistics and curves for the figures.

A `Table` maps the five grid coordinates (policy, v_target, n_targets,
memory, k) to the runs at that point. Missing points are allowed (an
interrupted run, a custom grid): curves skip them and the claims say what
they lacked (docs/reproduction.md, "Reading the report").
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from zswarm.repro.stats import Summary, summarise

Key = tuple[str, float, int, int, int]  # policy, v_target, n_targets, memory, k


@dataclass
class Cell:
    xi: list[float] = field(default_factory=list)
    theta: list[float] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)

    @property
    def xi_s(self) -> Summary:
        return summarise(self.xi)

    @property
    def theta_s(self) -> Summary:
        return summarise(self.theta)


def key_of(params: dict[str, Any]) -> Key:
    return (
        str(params["policy"]),
        float(params["v_target"]),
        int(params["n_targets"]),
        int(params["memory"]),
        int(params["k"]),
    )


@dataclass(frozen=True)
class Curve:
    """One line of a figure: x values with Xi and Theta statistics over seeds."""

    x: list[float]
    xi: list[Summary]
    theta: list[Summary]

    def __len__(self) -> int:
        return len(self.x)

    @property
    def xi_mean(self) -> list[float]:
        return [s.mean for s in self.xi]

    @property
    def theta_mean(self) -> list[float]:
        return [s.mean for s in self.theta]


class Table:
    def __init__(self) -> None:
        self.cells: dict[Key, Cell] = {}

    @classmethod
    def from_records(cls, records: Iterable[dict[str, Any]]) -> Table:
        table = cls()
        for rec in records:
            cell = table.cells.setdefault(key_of(rec["params"]), Cell())
            cell.xi.append(float(rec["xi"]))
            cell.theta.append(float(rec["theta"]))
            cell.seeds.append(int(rec["seed"]))
        return table

    def get(self, policy: str, v: float, j: int, m: int, k: int) -> Cell | None:
        return self.cells.get((policy, float(v), j, m, k))

    def over_k(self, policy: str, v: float, j: int, m: int, ks: Sequence[int]) -> Curve:
        return self._curve([(float(k), self.get(policy, v, j, m, k)) for k in ks])

    def over_m(self, policy: str, v: float, j: int, ms: Sequence[int], k: int) -> Curve:
        return self._curve([(float(m), self.get(policy, v, j, m, k)) for m in ms])

    @staticmethod
    def _curve(pairs: list[tuple[float, Cell | None]]) -> Curve:
        have = [(x, c) for x, c in pairs if c is not None and c.xi]
        return Curve([x for x, _ in have], [c.xi_s for _, c in have], [c.theta_s for _, c in have])


def argmax(values: Sequence[float]) -> int:
    """Index of the largest value (the first, on a tie)."""
    best = 0
    for i, v in enumerate(values):
        if v > values[best]:
            best = i
    return best


def optimum_k(curve: Curve) -> float:
    """k* of a tracking curve over k (see `optimum_k_rows`); nan for an empty curve."""
    if len(curve) == 0:
        return math.nan
    return float(optimum_k_rows(curve.x, np.asarray(curve.xi_mean, dtype=float)[:, None])[0])


def optimum_k_window(x: Sequence[float], ys: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """k* of each column of `ys` from every point of the window [lo, hi] of `x`.

    The vertex of the least-squares parabola in log k through all the
    window's points (at least three), kept inside the window; where the
    fitted parabola opens upwards, the window's end it rates higher. The
    window is the second stage's: the grid neighbours of the first stage's
    optimum and every integer k between them, so a curve flat around its
    peak gets k* from all of them, not from the three nearest a noisy
    argmax (whose vertex swings from one end of its bracket to the other).
    """
    xs = np.asarray(x, dtype=float)
    inside = (xs >= lo) & (xs <= hi)
    if inside.sum() < 3:
        raise ValueError(f"the window [{lo:g}, {hi:g}] holds {int(inside.sum())} of the ks, needs 3")
    u = np.log(xs[inside])
    mid = 0.5 * (u[0] + u[-1])
    du = u - mid  # centred: a better conditioned fit
    design = np.column_stack([du * du, du, np.ones_like(du)])
    a, b, c = np.linalg.pinv(design) @ ys[inside]
    ends = np.array([du[0], du[-1]])
    fit_ends = a * ends[:, None] ** 2 + b * ends[:, None] + c
    best_end = np.where(fit_ends[1] > fit_ends[0], ends[1], ends[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = np.where(a < 0, -b / (2 * a), best_end)
    return np.asarray(np.exp(mid + np.clip(vertex, ends[0], ends[1])))


def optimum_k_rows(x: Sequence[float], ys: np.ndarray, at: int | None = None) -> np.ndarray:
    """k* of each column of `ys` (shape: len(x) by columns), refined between grid points.

    The grid argmax, moved to the vertex of the parabola through it and its two
    neighbours in log k (the k grid is roughly log-spaced), and kept between
    those neighbours. At an end of the grid k* is that end: no interior optimum
    was seen. Sub-grid refinement lets two curves whose grid argmax coincide
    still be ordered by where their peaks lean. Columns are the observed means
    and their bootstrap resamples, so k* gets an interval by the same rule.
    `at`: the argmax's index for every column (chosen once from the observed
    means), instead of each column's own.
    """
    xs = np.asarray(x, dtype=float)
    n, cols = ys.shape
    i = np.argmax(ys, axis=0) if at is None else np.full(cols, at)  # the first on a tie
    out = xs[i].copy()
    if n < 3:
        return out
    inner = (i > 0) & (i < n - 1)
    c = np.arange(cols)[inner]
    j = i[inner]
    u0, u1, u2 = (np.log(xs[j + d]) for d in (-1, 0, 1))
    y0, y1, y2 = (ys[j + d, c] for d in (-1, 0, 1))
    # Vertex of the parabola through three points (u, y).
    num = (u1 - u0) ** 2 * (y1 - y2) - (u1 - u2) ** 2 * (y1 - y0)
    den = (u1 - u0) * (y1 - y2) - (u1 - u2) * (y1 - y0)
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = np.where(den != 0, u1 - 0.5 * num / den, u1)
    out[inner] = np.exp(np.clip(vertex, u0, u2))
    return out
