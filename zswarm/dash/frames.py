"""Frames: one tick of a swarm, everything the dashboard draws.

This module owns the `Frame` (what a live swarm, a recording or a replay
hands the dashboard for one tick), its JSON form (what the server sends to
the page, and what a recording may store), and `FrameSource`, the one
thing the dashboard server reads. It touches no network and no file.
In the JSON `agents` maps an agent id, as a decimal string, to its detail;
`frame_from_json` refuses any other shape with a `FrameError` naming the
field. docs/monitoring.md, "The page's protocol".
"""

from __future__ import annotations

import math
from collections.abc import AsyncIterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from zswarm import wire
from zswarm.core.one_agent import nearest_one


class FrameError(ValueError):
    """A frame's JSON that is not of the documented shape; the message names the field."""


@dataclass(frozen=True)
class Frame:
    """One tick of a swarm.

    t: the tick; wall: Unix time when it was seen; arena: the side L of the
    arena [0, L]^2; rho: the targets' sensing radius; ids, x, tracking: the
    agents alive at t, their poses and their tracking states S (same
    order); targets: the targets' positions; xi, theta: the running Xi and
    Theta; alive: agents alive; duration_ms: how long the tick took; late:
    the late ticks so far (ticks that closed with some command missing,
    the monitor's count); dropped:
    refused messages by process and reason; events: the Event records (the
    run log's shape: event, t, wall, source, subject, detail) since the
    previous frame; agents: per-agent detail when known (its own sighting
    ``own``, what it offers ``offer``, as [p0, p1, stamp], and ``a_r``).
    """

    t: int
    wall: float
    arena: float
    rho: float
    ids: tuple[int, ...]
    x: tuple[tuple[float, float], ...]
    tracking: tuple[bool, ...]
    targets: tuple[tuple[float, float], ...]
    xi: float
    theta: float
    alive: int
    duration_ms: float
    late: int
    dropped: dict[str, dict[str, int]] = field(default_factory=dict)
    events: tuple[dict[str, Any], ...] = ()
    agents: dict[int, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (len(self.ids) == len(self.x) == len(self.tracking)):
            raise FrameError(
                f"frame t={self.t}: ids, x and tracking differ in length "
                f"({len(self.ids)}, {len(self.x)}, {len(self.tracking)})"
            )


class FrameSource(Protocol):
    """What the dashboard server reads: frames, newest last.

    A live source yields each tick as it comes (the server drops the ones it
    has no time to send); a replay source also offers pause(), resume(),
    seek(t) to a tick t, speed(x), length (its frames) and first_tick and
    last_tick (the ticks it can seek to). seek and speed raise ValueError,
    with the reason, for what they refuse.
    """

    def frames(self) -> AsyncIterator[Frame]: ...


def frame_to_json(f: Frame) -> dict[str, Any]:
    """The frame as JSON-ready data (lists, not tuples; agent ids as strings)."""
    return {
        "t": f.t,
        "wall": f.wall,
        "arena": f.arena,
        "rho": f.rho,
        "ids": list(f.ids),
        "x": [[a, b] for a, b in f.x],
        "tracking": list(f.tracking),
        "targets": [[a, b] for a, b in f.targets],
        "xi": f.xi,
        "theta": f.theta,
        "alive": f.alive,
        "duration_ms": f.duration_ms,
        "late": f.late,
        "dropped": {who: dict(counts) for who, counts in f.dropped.items()},
        "events": [dict(e) for e in f.events],
        "agents": {str(i): dict(d) for i, d in f.agents.items()},
    }


def frame_of_tick(
    tick: wire.Tick,
    *,
    arena: float,
    rho: float,
    n_agents: int,
    n_targets: int,
    wall: float,
    late: int,
    dropped: dict[str, dict[str, int]] | None = None,
    events: tuple[dict[str, Any], ...] = (),
    agents: dict[int, dict[str, Any]] | None = None,
) -> Frame:
    """The frame of the world's Tick (running Xi and Theta as the monitor computes them)."""
    steps = max(tick.steps, 1)
    return Frame(
        t=tick.t,
        wall=wall,
        arena=arena,
        rho=rho,
        ids=tick.ids,
        x=tuple((tick.x[2 * q], tick.x[2 * q + 1]) for q in range(len(tick.ids))),
        tracking=tick.s,
        targets=tuple((tick.y[2 * j], tick.y[2 * j + 1]) for j in range(n_targets)),
        xi=tick.covered_sum / (steps * n_targets),
        theta=tick.engaged_sum / (steps * n_agents),
        alive=len(tick.ids),
        duration_ms=round(tick.duration * 1e3, 3),
        late=late,
        dropped=dropped if dropped is not None else {"world": tick.dropped} if tick.dropped else {},
        events=events,
        agents=agents if agents is not None else {},
    )


# ------------------------------------------------------------------ reading


def _get(d: dict[str, Any], name: str) -> Any:
    if name not in d:
        raise FrameError(f"frame has no field {name!r}")
    return d[name]


def _int(v: Any, what: str) -> int:
    if type(v) is not int:
        raise FrameError(f"frame field {what} is {type(v).__name__}, not an integer")
    return v


def _float(v: Any, what: str) -> float:
    if type(v) not in (int, float):  # bool is excluded by the exact type test
        raise FrameError(f"frame field {what} is {type(v).__name__}, not a number")
    out = float(v)
    if not math.isfinite(out):
        raise FrameError(f"frame field {what} is {out!r}, not finite")
    return out


def _list(v: Any, what: str) -> list[Any]:
    if type(v) is not list:
        raise FrameError(f"frame field {what} is {type(v).__name__}, not a list")
    return v


def _points(v: Any, what: str) -> tuple[tuple[float, float], ...]:
    out = []
    for q, p in enumerate(_list(v, what)):
        if type(p) is not list or len(p) != 2:
            raise FrameError(f"frame field {what}[{q}] is not a pair [x0, x1]")
        out.append((_float(p[0], f"{what}[{q}]"), _float(p[1], f"{what}[{q}]")))
    return tuple(out)


def _dict(v: Any, what: str) -> dict[str, Any]:
    if type(v) is not dict:
        raise FrameError(f"frame field {what} is {type(v).__name__}, not an object")
    return v


def frame_from_json(d: Any) -> Frame:
    """The frame of `frame_to_json`'s data; FrameError naming the field otherwise."""
    d = _dict(d, "(the frame)")
    tracking = _list(_get(d, "tracking"), "tracking")
    if not all(type(s) is bool for s in tracking):
        raise FrameError("frame field tracking holds something that is not a boolean")
    dropped: dict[str, dict[str, int]] = {}
    for who, counts in _dict(_get(d, "dropped"), "dropped").items():
        dropped[who] = {r: _int(n, f"dropped.{who}.{r}") for r, n in _dict(counts, f"dropped.{who}").items()}
    events = tuple(_dict(e, f"events[{q}]") for q, e in enumerate(_list(_get(d, "events"), "events")))
    agents: dict[int, dict[str, Any]] = {}
    for key, detail in _dict(_get(d, "agents"), "agents").items():
        if not (isinstance(key, str) and key.isdigit() and str(int(key)) == key):
            raise FrameError(f"frame field agents has key {key!r}, not an agent id")
        agents[int(key)] = _dict(detail, f"agents.{key}")
    return Frame(
        t=_int(_get(d, "t"), "t"),
        wall=_float(_get(d, "wall"), "wall"),
        arena=_float(_get(d, "arena"), "arena"),
        rho=_float(_get(d, "rho"), "rho"),
        ids=tuple(_int(i, "ids") for i in _list(_get(d, "ids"), "ids")),
        x=_points(_get(d, "x"), "x"),
        tracking=tuple(tracking),
        targets=_points(_get(d, "targets"), "targets"),
        xi=_float(_get(d, "xi"), "xi"),
        theta=_float(_get(d, "theta"), "theta"),
        alive=_int(_get(d, "alive"), "alive"),
        duration_ms=_float(_get(d, "duration_ms"), "duration_ms"),
        late=_int(_get(d, "late"), "late"),
        dropped=dropped,
        events=events,
        agents=agents,
    )


def neighbours(f: Frame, agent: int, k: int) -> tuple[int, ...]:
    """Agent `agent`'s k neighbours in this frame (`nearest`): what the
    server sends the page for a clicked agent."""
    return nearest(f.ids, f.x, agent, k, f"tick {f.t}")


def nearest(
    ids: Sequence[int], x: Sequence[tuple[float, float]], agent: int, k: int, where: str = "these poses"
) -> tuple[int, ...]:
    """The k nearest other agents of `agent`, nearest first, by the
    strategy's own selection (docs/strategy.md, Step 4:
    `zswarm.core.one_agent.nearest_one`, ties to the lower id); fewer when
    fewer are alive."""
    if agent not in ids:
        raise ValueError(f"agent {agent} is not alive at {where}")
    if k < 1:
        raise ValueError(f"k={k} is not allowed: at least 1")
    order = list(range(len(ids)))
    if any(ids[q] > ids[q + 1] for q in range(len(ids) - 1)):  # the selection takes ids ascending
        order.sort(key=ids.__getitem__)
    by_id = [ids[q] for q in order]
    x0, x1 = x[ids.index(agent)]
    picked = nearest_one(x0, x1, agent, by_id, [x[q][0] for q in order], [x[q][1] for q in order], k)
    return tuple(by_id[j] for j in picked)
