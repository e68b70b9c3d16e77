"""The body interface of hardware mode (the package's docstring says what each call means),
and what a body is made from (`BodySetup`, `zswarm.body.plugin` says how)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from zswarm.params import ParamError, Params

Localisation = tuple[float, float, float]  # x, y (arena units), heading (radians)


class Body(Protocol):
    """What an agent drives: pose in, velocity command out, a stop.

    A body may also have (the pilot looks for them): ``tick_hz``, its ticks
    per second (the time it is given in lockstep is t / tick_hz; default 1);
    ``ready(now) -> bool``, False while its pose for `now` has not come yet
    (it then calls its setup's `wake` when it comes); ``fault() -> str``,
    why it holds itself stopped ("" when it does not); ``close()``, called
    after the last `stop` when the agent leaves.
    """

    def pose(self, now: float) -> Localisation:
        """Where the body is at `now`, as its localisation reports it."""
        ...

    def command(self, vx: float, vy: float, now: float) -> None:
        """Drive with velocity (vx, vy), arena units per tick, from `now` on."""
        ...

    def stop(self) -> None:
        """Stop at once; the next `command` drives again."""
        ...


def _nothing() -> None:
    """A wake-up that goes nowhere (a body made outside an agent process)."""


@dataclass(frozen=True)
class BodySetup:
    """What a body is made from.

    start: where the simulator starts this agent (its initial placement),
    for a simulated body; config: the body's table for this agent; source:
    where it came from, for messages; session: the agent's Zenoh session
    (None while flags are checked, or without one); wake: for a body whose
    pose may come later (`ready`), call it, from any thread, when one has
    come.
    """

    agent_id: int
    params: Params
    start: tuple[float, float]
    config: Mapping[str, Any] = field(default_factory=dict)
    source: str = "the body's configuration"
    session: Any = None
    wake: Callable[[], None] = _nothing


def refuse_unknown(config: Mapping[str, Any], known_fields: Sequence[str], source: str) -> None:
    unknown = sorted(set(config) - set(known_fields))
    if unknown:
        raise ParamError(f"{source}: unknown field(s) {', '.join(unknown)}; known: {', '.join(known_fields)}")
