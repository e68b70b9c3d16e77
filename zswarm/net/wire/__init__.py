"""The wire: every key expression and every message of the distributed runtime.

This module owns the key grammar, the message types, their msgpack encoding,
the schema version and the validation of everything that arrives. Nothing
else in zswarm builds a key string or unpacks a payload; processes call
`Keys` for keys and one `decode_*` function per message type, and drop and
count whatever raises `WireError`.

Key grammar (``<swarm>`` keeps two swarms on one network apart; ``<id>`` is
an agent id in canonical decimal, 0 <= id < N)::

    zswarm/<swarm>/agent/<id>/state   agent -> agents   State, every tick
    zswarm/<swarm>/agent/<id>/cmd     agent -> world    Cmd, every tick
    zswarm/<swarm>/agent/<id>/stats   agent -> monitor  Stats, about 1 Hz
    zswarm/<swarm>/agent/<id>/pose    agent -> world    Pose, every tick (hardware mode)
    zswarm/<swarm>/agent/<id>/alive   agent's liveliness token
    zswarm/<swarm>/world/obs/<id>     world -> agent    Obs, every tick
    zswarm/<swarm>/world/roster       world -> hub      Roster, every tick
    zswarm/<swarm>/world/tick         world -> monitor  Tick, every tick
    zswarm/<swarm>/world/alive        world's liveliness token
    zswarm/<swarm>/world/history      world's queryable: HistoryQuery in, History replies
    zswarm/<swarm>/hub/states         hub -> agents     Bundle, every tick
    zswarm/<swarm>/hub/stats          hub -> monitor    Stats, about 1 Hz
    zswarm/<swarm>/hub/alive          hub's liveliness token
    zswarm/<swarm>/monitor/alive      monitor's liveliness token
    zswarm/<swarm>/router/alive       router's liveliness token
    zswarm/<swarm>/<source>/event     source -> monitor Event, when something happens

An Event's source is "up", "world", "monitor", "hub", "fault" or
"agent/<id>"; its key lies under that source's own prefix.

The hub (optional, `zswarm hub`) republishes each tick's states as one
Bundle, so that an agent receives one message a tick instead of N - 1; it
writes only under ``zswarm/<swarm>/hub/``.

An agent writes (puts and tokens) only under ``zswarm/<swarm>/agent/<id>/``,
so an access-control rule per agent can confine it to that prefix.

Messages are msgpack arrays ``[VERSION, KIND, field, ...]``. A decoder
checks, in this order: msgpack, version, kind, shape and types, finite
numbers, positions inside the arena [0, L]^2, and that the id in the message
equals the id in its key. Each failure raises `WireError` with a short
`reason` (the counter name) and a message naming what was wrong.

Its modules: `codec` (the version, kinds, `WireError`, `Drops`, the
encoding and the checks every decoder builds on), `keys` (the grammar
above), `step` (Obs, State, Cmd, Pose, Bundle: a tick's step), `reports`
(Stats, Info: what a process says of itself), `world` (Roster, Tick, the
tick history) and `events` (Event). Every name is importable from
`zswarm.net.wire`. Importing it loads the first four, which an agent
uses; `world` and `events` are loaded when one of their names is first
used, so an agent process, which uses neither, never compiles them
(docs/scaling.md, "Memory").
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from zswarm.net.wire.codec import BUNDLE as BUNDLE
from zswarm.net.wire.codec import CMD as CMD
from zswarm.net.wire.codec import EVENT as EVENT
from zswarm.net.wire.codec import HISTORY as HISTORY
from zswarm.net.wire.codec import HISTORY_QUERY as HISTORY_QUERY
from zswarm.net.wire.codec import INFO as INFO
from zswarm.net.wire.codec import MAX_BYTES as MAX_BYTES
from zswarm.net.wire.codec import NONE_STAMP as NONE_STAMP
from zswarm.net.wire.codec import OBS as OBS
from zswarm.net.wire.codec import POSE as POSE
from zswarm.net.wire.codec import ROSTER as ROSTER
from zswarm.net.wire.codec import STATE as STATE
from zswarm.net.wire.codec import STATS as STATS
from zswarm.net.wire.codec import TICK as TICK
from zswarm.net.wire.codec import VERSION as VERSION
from zswarm.net.wire.codec import Drops as Drops
from zswarm.net.wire.codec import WireError as WireError
from zswarm.net.wire.keys import EVENT_SOURCES as EVENT_SOURCES
from zswarm.net.wire.keys import Keys as Keys
from zswarm.net.wire.keys import check_event_source as check_event_source
from zswarm.net.wire.keys import check_swarm as check_swarm
from zswarm.net.wire.reports import INFO_FIELDS as INFO_FIELDS
from zswarm.net.wire.reports import Info as Info
from zswarm.net.wire.reports import Stats as Stats
from zswarm.net.wire.reports import decode_info as decode_info
from zswarm.net.wire.reports import decode_stats as decode_stats
from zswarm.net.wire.step import PROOF_BYTES as PROOF_BYTES
from zswarm.net.wire.step import Bundle as Bundle
from zswarm.net.wire.step import Cmd as Cmd
from zswarm.net.wire.step import Obs as Obs
from zswarm.net.wire.step import Pose as Pose
from zswarm.net.wire.step import State as State
from zswarm.net.wire.step import decode_bundle as decode_bundle
from zswarm.net.wire.step import decode_cmd as decode_cmd
from zswarm.net.wire.step import decode_obs as decode_obs
from zswarm.net.wire.step import decode_pose as decode_pose
from zswarm.net.wire.step import decode_state as decode_state

# The modules loaded on first use, and their public names (all of them: a test checks).
_LAZY = {
    "world": (
        "HISTORY_REPLY_BYTES History HistoryQuery Roster Tick decode_history decode_history_query "
        "decode_roster decode_tick history_replies tick_number"
    ),
    "events": "EVENT_DETAIL_MAX EVENT_TEXT_MAX Event decode_event",
}
_WHERE = {name: module for module, names in _LAZY.items() for name in names.split()}

if TYPE_CHECKING:
    from zswarm.net.wire.events import EVENT_DETAIL_MAX as EVENT_DETAIL_MAX
    from zswarm.net.wire.events import EVENT_TEXT_MAX as EVENT_TEXT_MAX
    from zswarm.net.wire.events import Event as Event
    from zswarm.net.wire.events import decode_event as decode_event
    from zswarm.net.wire.world import HISTORY_REPLY_BYTES as HISTORY_REPLY_BYTES
    from zswarm.net.wire.world import History as History
    from zswarm.net.wire.world import HistoryQuery as HistoryQuery
    from zswarm.net.wire.world import Roster as Roster
    from zswarm.net.wire.world import Tick as Tick
    from zswarm.net.wire.world import decode_history as decode_history
    from zswarm.net.wire.world import decode_history_query as decode_history_query
    from zswarm.net.wire.world import decode_roster as decode_roster
    from zswarm.net.wire.world import decode_tick as decode_tick
    from zswarm.net.wire.world import history_replies as history_replies
    from zswarm.net.wire.world import tick_number as tick_number
else:  # hidden from the type checker, which then still refuses a misspelt name

    def __getattr__(name: str) -> Any:
        module = _WHERE.get(name)
        if module is None:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
        globals()[name] = value  # from now on a plain attribute
        return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])
