"""An agent's decision rule as a plug-in (docs/strategy.md, "Your own strategy").

This module owns the interface between the runtime and a strategy: what an
agent knows when it decides tick t (`View`), what it gives back (its memory
`Row` after the decision and the strategy's own state), how a strategy is
named and loaded (`load`), the paper's steps 4 to 8 as one implementation
(`Paper`), and the checks on what a plug-in returns (`decide`). The live
agent (`zswarm.net.agent_step`) and the simulator's reference driver
(`zswarm.core.drive`) both call `decide`, so a strategy runs unchanged in
both. It imports no numpy: an agent process runs it.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NoReturn, Protocol

from zswarm.core import one_agent
from zswarm.core.constants import NONE
from zswarm.core.one_agent import Row
from zswarm.core.view import Peer, StrategyError, View
from zswarm.params import STRATEGIES, Params

__all__ = ["NONE", "Decide", "Paper", "Peer", "Row", "Rule", "Strategy", "StrategyError", "View", "load"]


Decide = Callable[[View, Any], tuple[Row, Any]]


class Strategy(Protocol):
    """A decision rule: `decide(view, state) -> (row, state)`.

    `row` is the agent's memory after its decision (`view.me.replace(...)`):
    its velocity command `v` and tracking state `tracking` (S_i, counted in
    Theta) at least. `state` is the strategy's own, handed to its next
    decision; `start(agent_id, params)` (optional) gives the first.
    """

    def decide(self, view: View, state: Any) -> tuple[Row, Any]: ...


@dataclass(frozen=True)
class Rule:
    """A loaded strategy: its name (the parameter's value) and its two calls."""

    name: str
    decide: Decide
    start: Callable[[int, Params], Any]
    trusted: bool = False  # the paper's: held to the engine by the parity tests, so not checked


class Paper:
    """The paper's steps 4 to 8 (docs/strategy.md): `one_agent.decide_one`, no state of its own."""

    def start(self, agent_id: int, params: Params) -> None:
        return None

    def decide(self, view: View, state: None) -> tuple[Row, None]:
        # Through the module, so a test that wraps decide_one sees the call.
        return one_agent.decide_one(view.me, view.ids, view.rows, view.share_t, view.t, view.params), state


_PAPER = Paper()
PAPER = Rule("paper", _PAPER.decide, _PAPER.start, trusted=True)
# The shipped baselines, each a plug-in like any other (docs/strategy.md, "Baselines").
SHIPPED = {"cmommt": "zswarm.core.baselines.cmommt:CMOMMT", "levy": "zswarm.core.baselines.levy:LevyWalk"}
_LOADED: dict[str, Rule] = {"paper": PAPER}


def _no_state(agent_id: int, params: Params) -> None:
    return None


def load(name: str) -> Rule:
    """The strategy `name`: a shipped one, or "module:attr" of a plug-in.

    attr names an object with a `decide(view, state)` method (and, if it
    likes, `start(agent_id, params)`), or a class whose instances have one,
    made with no arguments. The module is imported once per process.
    StrategyError says what is wrong.
    """
    rule = _LOADED.get(name)
    if rule is not None:
        return rule
    if name not in STRATEGIES and ":" not in name:
        raise StrategyError(f"strategy {name!r}: not one of {', '.join(STRATEGIES)}, nor module:attr")
    module_name, _, attr = SHIPPED.get(name, name).partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name or module_name.startswith(f"{exc.name}."):
            raise StrategyError(
                f"strategy {name!r}: no module named {exc.name!r} (a plug-in's module must be importable"
                " by every process that runs agents: put its folder on PYTHONPATH)"
            ) from None
        raise StrategyError(f"strategy {name!r}: importing {module_name} failed: {exc}") from exc
    except Exception as exc:
        raise StrategyError(
            f"strategy {name!r}: importing {module_name} raised {type(exc).__name__}: {exc}"
        ) from exc
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise StrategyError(f"strategy {name!r}: {getattr(obj, '__name__', obj)!s} has no {part!r}")
        obj = getattr(obj, part)
    if isinstance(obj, type):
        try:
            obj = obj()
        except Exception as exc:
            raise StrategyError(
                f"strategy {name!r}: {attr}() raised {type(exc).__name__}: {exc} (a strategy class is"
                " made with no arguments)"
            ) from exc
    decide = getattr(obj, "decide", None)
    if not callable(decide):
        raise StrategyError(f"strategy {name!r}: {attr} has no decide(view, state) method")
    start = getattr(obj, "start", None)
    if start is not None and not callable(start):
        raise StrategyError(f"strategy {name!r}: its start is not callable")
    rule = Rule(name, decide, start if start is not None else _no_state)
    _LOADED[name] = rule
    return rule


def decide(rule: Rule, view: View, state: Any) -> tuple[Row, Any]:
    """`rule`'s decision of `view`'s tick from `state`: the row after it and
    its state for the next tick.

    A plug-in's row is checked (`_checked`), so that what no agent may do
    fails here, naming the tick and the agent, in the live agent and in the
    reference driver alike, rather than as a State or Cmd another process
    refuses. Numbers given as ints are made floats (exactly).
    """
    if rule.trusted:
        return rule.decide(view, state)
    try:
        out = rule.decide(view, state)
    except StrategyError:
        raise
    except Exception as exc:
        raise StrategyError(
            f"strategy {rule.name!r} at tick {view.t}, agent {view.me.id}: decide raised "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    if type(out) is not tuple or len(out) != 2:
        _refuse(rule, view, f"decide returned {type(out).__name__}, not (row, state)")
    row, new_state = out
    return _checked(rule, view, row), new_state


def _refuse(rule: Rule, view: View, what: str) -> NoReturn:
    raise StrategyError(f"strategy {rule.name!r} at tick {view.t}, agent {view.me.id}: {what}")


def _float(rule: Rule, view: View, value: Any, what: str) -> float:
    if type(value) is float or (type(value) is int and abs(value) <= 2**53):
        f = float(value)
        if math.isfinite(f):
            return f
    _refuse(rule, view, f"{what}={value!r} is not a finite number")


def _pair(rule: Rule, view: View, value: Any, what: str) -> tuple[float, float]:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        _refuse(rule, view, f"{what}={value!r} is not a pair of numbers")
    return _float(rule, view, value[0], what), _float(rule, view, value[1], what)


def _checked(rule: Rule, view: View, row: Any) -> Row:
    """The row, if a plug-in may return it (ints made floats); StrategyError otherwise.

    What the rest of the runtime relies on: the position is the world's, the
    own sighting is step 3's (a decision may only forget it), the velocity
    and a_R are finite numbers, S is a bool, and the attraction point
    (p_att, t_att), which share=relay offers and attestation checks, is
    none, the agent's own sighting or point, or a candidate's offer of this
    tick, as the paper's rule adopts.
    """
    me = view.me
    if type(row) is not Row:
        _refuse(rule, view, f"decide returned {type(row).__name__} as its row, not a Row"
                " (view.me.replace(...))")  # fmt: skip
    if row.id != me.id or row.x != me.x:
        _refuse(rule, view, "the row's id or position x changed: the world moves an agent, by its velocity v")
    if row.p_self != me.p_self or row.t_self not in (me.t_self, NONE):
        _refuse(rule, view, "the own sighting (p_self, t_self) changed: a decision may only forget it"
                " (t_self=NONE)")  # fmt: skip
    if type(row.tracking) is not bool:
        _refuse(rule, view, f"tracking={row.tracking!r} is not a bool")
    v = _pair(rule, view, row.v, "v")
    a_r = _float(rule, view, row.a_r, "a_r")
    p_att = _pair(rule, view, row.p_att, "p_att")
    t_att = row.t_att
    if type(t_att) is not int:
        _refuse(rule, view, f"t_att={t_att!r} is not an int")
    if t_att != NONE and not _known_point(view, p_att, t_att):
        _refuse(rule, view, f"(p_att, t_att)=({p_att}, {t_att}) is neither NONE nor a sighting the agent"
                " knows (its own, its previous point, or a candidate's offer of this tick)")  # fmt: skip
    if (v, a_r, p_att) == (row.v, row.a_r, row.p_att):
        return row
    return Row(row.id, row.x, v, a_r, row.p_self, row.t_self, p_att, t_att, row.tracking)


def _known_point(view: View, p: tuple[float, float], stamp: int) -> bool:
    me = view.me
    if (stamp == me.t_self and p == me.p_self) or (stamp == me.t_att and p == me.p_att):
        return True
    rows = view.rows
    return any(
        s == stamp and rows[4 * q + 2] == p[0] and rows[4 * q + 3] == p[1] and view.ids[q] != me.id
        for q, s in enumerate(view.share_t)
    )
