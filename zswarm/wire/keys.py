"""The key grammar (`zswarm.wire`): `Keys` builds a swarm's key
expressions and reads the agent id or event source back out of a key."""

from __future__ import annotations

import re

from zswarm.wire.codec import WireError

_SWARM_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
_ID_RE = re.compile(r"0|[1-9][0-9]{0,8}")
# The processes that report events, besides agents ("agent/<id>").
EVENT_SOURCES = ("up", "world", "monitor", "hub", "fault")


def check_swarm(swarm: str) -> str:
    """A swarm id is one key segment of letters, digits, '_' or '-'."""
    if not isinstance(swarm, str) or not _SWARM_RE.fullmatch(swarm):
        raise ValueError(f"swarm id {swarm!r} is not allowed: 1-64 characters of letters, digits, '_' or '-'")
    return swarm


class Keys:
    """The key expressions of one swarm."""

    def __init__(self, swarm: str) -> None:
        self.swarm = check_swarm(swarm)
        self.root = f"zswarm/{swarm}"
        self.all_states = f"{self.root}/agent/*/state"
        self.all_cmds = f"{self.root}/agent/*/cmd"
        self.all_agent_alive = f"{self.root}/agent/*/alive"
        self.all_agent_stats = f"{self.root}/agent/*/stats"
        self.all_poses = f"{self.root}/agent/*/pose"
        self.all_alive = f"{self.root}/**/alive"
        self.tick = f"{self.root}/world/tick"
        self.roster = f"{self.root}/world/roster"
        self.world_alive = f"{self.root}/world/alive"
        self.history = f"{self.root}/world/history"
        self.hub_states = f"{self.root}/hub/states"
        self.hub_stats = f"{self.root}/hub/stats"
        self.hub_alive = f"{self.root}/hub/alive"
        self.monitor_alive = f"{self.root}/monitor/alive"
        self.router_alive = f"{self.root}/router/alive"
        self.all_events = f"{self.root}/**/event"
        self.all_info = f"{self.root}/**/info"
        self.all_agent_info = f"{self.root}/agent/*/info"
        self._agent = f"{self.root}/agent/"
        self._obs = f"{self.root}/world/obs/"
        self._ids: dict[str, tuple[int, str]] = {}

    def agent_prefix(self, i: int) -> str:
        """Everything agent i may write lies under this prefix."""
        return f"{self._agent}{i}/"

    def state(self, i: int) -> str:
        return f"{self._agent}{i}/state"

    def cmd(self, i: int) -> str:
        return f"{self._agent}{i}/cmd"

    def stats(self, i: int) -> str:
        return f"{self._agent}{i}/stats"

    def pose(self, i: int) -> str:
        return f"{self._agent}{i}/pose"

    def agent_alive(self, i: int) -> str:
        return f"{self._agent}{i}/alive"

    def obs(self, i: int) -> str:
        return f"{self._obs}{i}"

    def agent_id(self, key: str, leaf: str) -> int:
        """The id in ``.../agent/<id>/<leaf>``; WireError('key') otherwise."""
        cached = self._ids.get(key)
        if cached is not None and cached[1] == leaf:
            return cached[0]
        if not key.startswith(self._agent) or not key.endswith("/" + leaf):
            raise WireError("key", f"{key!r} is not a {leaf} key of swarm {self.swarm!r}")
        return self._keep(key, leaf, _parse_id(key[len(self._agent) : -len(leaf) - 1], key))

    def obs_id(self, key: str) -> int:
        cached = self._ids.get(key)
        if cached is not None and cached[1] == "obs":
            return cached[0]
        if not key.startswith(self._obs):
            raise WireError("key", f"{key!r} is not an obs key of swarm {self.swarm!r}")
        return self._keep(key, "obs", _parse_id(key[len(self._obs) :], key))

    def _keep(self, key: str, leaf: str, i: int) -> int:
        """Remember a parsed key: every tick brings the same N keys again."""
        if len(self._ids) >= 65536:  # keys of foreign publishers cannot grow it without bound
            self._ids.clear()
        self._ids[key] = (i, leaf)
        return i

    def event(self, source: str) -> str:
        """The event key of `source` ("world", "up", ..., "agent/<id>"), under its own prefix."""
        check_event_source(source)
        return f"{self.root}/{source}/event"

    def info(self, source: str) -> str:
        """The info queryable of `source` (named as for events, or "router"), under its own prefix."""
        if source != "router":
            check_event_source(source)
        return f"{self.root}/{source}/info"

    def event_source(self, key: str) -> str:
        """The source whose event key this is; WireError('key') otherwise."""
        if key.startswith(self.root + "/") and key.endswith("/event"):
            source = key[len(self.root) + 1 : -len("/event")]
            if source in EVENT_SOURCES:
                return source
            if source.startswith("agent/") and _ID_RE.fullmatch(source[len("agent/") :]):
                return source
        raise WireError("key", f"{key!r} is not an event key of swarm {self.swarm!r}")

    def stats_source(self, key: str) -> str:
        """'agent/<id>' for an agent's stats key, 'hub' for the hub's."""
        return "hub" if key == self.hub_stats else f"agent/{self.agent_id(key, 'stats')}"


def check_event_source(source: str) -> str:
    """An event source is one of EVENT_SOURCES or "agent/<id>"."""
    if source in EVENT_SOURCES or (
        isinstance(source, str) and source.startswith("agent/") and _ID_RE.fullmatch(source[len("agent/") :])
    ):
        return source
    raise ValueError(f"event source {source!r} is none of {', '.join(EVENT_SOURCES)} or agent/<id>")


def _parse_id(text: str, key: str) -> int:
    if not _ID_RE.fullmatch(text):
        raise WireError("key", f"{key!r}: agent id {text!r} is not a canonical decimal integer")
    return int(text)
