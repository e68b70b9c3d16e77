"""What a key carries and who writes it, and its messages as one JSON line.

This module owns how the terminal tools read a key of the swarm's grammar
(docs/wire.md): the message it carries, the process that writes it, and
the message decoded through `wire`'s own decoders. Without the run's
parameters the bounds a decoder checks are opened (any arena, any id, the
number of targets a Tick itself holds), so any swarm's messages decode;
with them (`--config`), a message the swarm's processes would refuse is
refused here too, with the same reason.
"""

from __future__ import annotations

import json
import math
from typing import Any

import msgpack

from zswarm import wire
from zswarm.params import Params
from zswarm.wire import schema

# The message each kind of key carries (its last segment; obs keys end in the agent's id).
LEAVES = {"state": "State", "cmd": "Cmd", "stats": "Stats", "obs": "Obs", "roster": "Roster",
          "tick": "Tick", "states": "Bundle", "event": "Event", "pose": "Pose"}  # fmt: skip

_ANY = 2**31  # an id bound no swarm reaches


def message_name(key: str) -> str:
    """The wire message a key carries ('Tick' for .../world/tick), by its grammar."""
    parts = key.split("/")
    leaf = parts[-2] if len(parts) >= 2 and parts[-2] == "obs" else parts[-1]
    return LEAVES.get(leaf, "Unknown")


def writer(keys: wire.Keys, key: str) -> str:
    """The process that writes a key: 'world', 'hub', 'agent/3', ... ('?' for a foreign key)."""
    if not key.startswith(keys.root + "/"):
        return "?"
    parts = key[len(keys.root) + 1 :].split("/")
    if parts[0] == "agent" and len(parts) > 1:
        return f"agent/{parts[1]}"
    return parts[0]


def absolute(keys: wire.Keys, key: str) -> str:
    """A key given relative to the swarm ('world/tick') or whole ('zswarm/lab/world/tick')."""
    return key if key.startswith("zswarm/") else f"{keys.root}/{key.lstrip('/')}"


def _targets_in_tick(raw: bytes) -> int:
    try:
        m = msgpack.unpackb(raw) if len(raw) <= wire.MAX_BYTES else None
    except Exception:  # msgpack raises several unrelated types; decode_tick then names the fault
        return 0
    return len(m[7]) if type(m) is list and len(m) > 7 and type(m[7]) is list else 0


class Decoder:
    def __init__(self, keys: wire.Keys, params: Params | None = None) -> None:
        self.keys, self.params = keys, params

    def decode(self, key: str, raw: bytes) -> Any:
        """The message on `key`, decoded; WireError (with its reason) if refused."""
        p = self.params
        arena = p.arena if p else math.inf
        n = p.n_agents if p else _ANY
        kind = message_name(key)
        if kind == "Tick":
            return wire.decode_tick(raw, arena, n, p.n_targets if p else _targets_in_tick(raw))
        if kind == "State":
            return wire.decode_state(raw, self.keys.agent_id(key, "state"), arena, n)
        if kind == "Cmd":
            return wire.decode_cmd(raw, self.keys.agent_id(key, "cmd"), n)
        if kind == "Pose":
            return wire.decode_pose(raw, self.keys.agent_id(key, "pose"), arena, n)
        if kind == "Obs":
            return wire.decode_obs(raw, self.keys.obs_id(key), arena, n, p.n_targets if p else _ANY)
        if kind == "Stats":
            return wire.decode_stats(raw, self.keys.stats_source(key))
        if kind == "Roster":
            return wire.decode_roster(raw, n)
        if kind == "Bundle":
            return wire.decode_bundle(raw, arena, n)
        if kind == "Event":
            return wire.decode_event(raw, self.keys.event_source(key))
        raise wire.WireError("key", f"{key!r} carries no message of the swarm's grammar")

    def record(self, key: str, raw: bytes) -> dict[str, Any]:
        """The message as JSON data: ``{"key", "message", "data"}``, data its
        fields by name as the wire's schema names them (`zswarm.wire.schema`,
        docs/wire.schema.json: what `topic pub` takes), or ``{"key",
        "message", "refused": {"reason", "why"}, "bytes"}`` when the
        swarm's decoder refuses it."""
        name = message_name(key)
        try:
            self.decode(key, raw)
            _, data = schema.to_object(raw, name)
        except wire.WireError as err:
            return {"key": key, "message": name, "refused": {"reason": err.reason, "why": str(err)},
                    "bytes": len(raw)}  # fmt: skip
        return {"key": key, "message": name, "data": data}

    def line(self, key: str, raw: bytes) -> str:
        """One line: the key, the message's name and its fields as JSON (or
        `refused` and why), the fields as `record` names them."""
        got = self.record(key, raw)
        if "refused" in got:
            return f"{key} refused {json.dumps({**got['refused'], 'bytes': got['bytes']})}"
        return f"{key} {got['message']} {json.dumps(got['data'], separators=(',', ':'))}"
