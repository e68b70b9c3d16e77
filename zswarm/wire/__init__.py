"""The wire: every key expression and every message of the distributed runtime.

This package owns the key grammar, the message types, their msgpack
encoding, the schema version and the validation of everything that arrives
(docs/wire.md). Nothing else in zswarm builds a key string or unpacks a
payload: processes call `Keys` for keys and one `decode_*` function per
message type, and drop and count whatever raises `WireError`.

Its modules: `codec` (the version, kinds, `WireError`, `Drops`, the checks),
`keys`, `step` (Obs, State, Cmd, Pose, Bundle), `reports` (Stats, Info),
`world` (Roster, Tick, the tick history), `events` (Event) and `schema`
(imported by name only). Importing the package loads the first four, which
an agent uses; `world` and `events` load on first use (docs/scaling.md, "Memory").
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from zswarm.wire.codec import BUNDLE as BUNDLE
from zswarm.wire.codec import CMD as CMD
from zswarm.wire.codec import EVENT as EVENT
from zswarm.wire.codec import HISTORY as HISTORY
from zswarm.wire.codec import HISTORY_QUERY as HISTORY_QUERY
from zswarm.wire.codec import INFO as INFO
from zswarm.wire.codec import MAX_BYTES as MAX_BYTES
from zswarm.wire.codec import NONE_STAMP as NONE_STAMP
from zswarm.wire.codec import OBS as OBS
from zswarm.wire.codec import POSE as POSE
from zswarm.wire.codec import ROSTER as ROSTER
from zswarm.wire.codec import STATE as STATE
from zswarm.wire.codec import STATS as STATS
from zswarm.wire.codec import TICK as TICK
from zswarm.wire.codec import VERSION as VERSION
from zswarm.wire.codec import Drops as Drops
from zswarm.wire.codec import WireError as WireError
from zswarm.wire.keys import EVENT_SOURCES as EVENT_SOURCES
from zswarm.wire.keys import Keys as Keys
from zswarm.wire.keys import check_event_source as check_event_source
from zswarm.wire.keys import check_swarm as check_swarm
from zswarm.wire.reports import INFO_FIELDS as INFO_FIELDS
from zswarm.wire.reports import Info as Info
from zswarm.wire.reports import Stats as Stats
from zswarm.wire.reports import decode_info as decode_info
from zswarm.wire.reports import decode_stats as decode_stats
from zswarm.wire.step import PROOF_BYTES as PROOF_BYTES
from zswarm.wire.step import Bundle as Bundle
from zswarm.wire.step import Cmd as Cmd
from zswarm.wire.step import Obs as Obs
from zswarm.wire.step import Pose as Pose
from zswarm.wire.step import State as State
from zswarm.wire.step import decode_bundle as decode_bundle
from zswarm.wire.step import decode_cmd as decode_cmd
from zswarm.wire.step import decode_obs as decode_obs
from zswarm.wire.step import decode_pose as decode_pose
from zswarm.wire.step import decode_state as decode_state

# The modules loaded on first use, and their public names (all of them: a test checks).
_LAZY = {
    "world": (
        "HISTORY_REPLY_BYTES History HistoryQuery Roster Tick decode_history decode_history_query "
        "decode_roster decode_tick history_replies tick_number TICK_PROOF_BYTES"
    ),
    "events": "EVENT_DETAIL_MAX EVENT_MAX_BYTES EVENT_OWNERS EVENT_TEXT_MAX Event decode_event event_owners "
    "may_report",
}
_WHERE = {name: module for module, names in _LAZY.items() for name in names.split()}

if TYPE_CHECKING:
    from zswarm.wire.events import EVENT_DETAIL_MAX as EVENT_DETAIL_MAX
    from zswarm.wire.events import EVENT_MAX_BYTES as EVENT_MAX_BYTES
    from zswarm.wire.events import EVENT_OWNERS as EVENT_OWNERS
    from zswarm.wire.events import EVENT_TEXT_MAX as EVENT_TEXT_MAX
    from zswarm.wire.events import Event as Event
    from zswarm.wire.events import decode_event as decode_event
    from zswarm.wire.events import event_owners as event_owners
    from zswarm.wire.events import may_report as may_report
    from zswarm.wire.world import HISTORY_REPLY_BYTES as HISTORY_REPLY_BYTES
    from zswarm.wire.world import TICK_PROOF_BYTES as TICK_PROOF_BYTES
    from zswarm.wire.world import History as History
    from zswarm.wire.world import HistoryQuery as HistoryQuery
    from zswarm.wire.world import Roster as Roster
    from zswarm.wire.world import Tick as Tick
    from zswarm.wire.world import decode_history as decode_history
    from zswarm.wire.world import decode_history_query as decode_history_query
    from zswarm.wire.world import decode_roster as decode_roster
    from zswarm.wire.world import decode_tick as decode_tick
    from zswarm.wire.world import history_replies as history_replies
    from zswarm.wire.world import tick_number as tick_number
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
