"""No message crashes a process, in process and fast (tests/fuzz.py's payloads).

Every decoder, given any payload of any kind, returns a message or raises
`wire.WireError` with a known reason; every process's logic (agents reading
directly, through the hub and checking attestations; the hub; the world;
the monitor, with and without the world's key) takes any sequence of
hostile messages on every key it reads and the clock, and raises nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from fuzz import payloads
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from zswarm import wire
from zswarm.net.agent_logic import AgentLogic
from zswarm.net.hub_logic import HubLogic
from zswarm.net.monitor_logic import MonitorLogic
from zswarm.net.world_logic import WorldLogic
from zswarm.params import Params
from zswarm.security import attest

P = Params.from_dict({"n_agents": 4, "k": 3, "arena": 8.0, "n_targets": 2, "seed": 5, "steps": 50})
N, J, L = P.n_agents, P.n_targets, P.arena
K = wire.Keys("fz")
# Every reason a refusal may be counted under (docs/wire.md, and the monitor's).
REASONS = {"decode", "version", "kind", "shape", "nonfinite", "arena", "time", "id", "key", "pose",
           "sighting", "attest", "partial", "late_cmd", "quarantined", "repeat", "replay", "conflict",
           "inconsistent", "impossible", "ahead", "final_after_gap", "signature"}  # fmt: skip
PRIVATE, PUBLIC = (bytes.fromhex(k.decode()) for k in attest.new_key_pair())
DECODER_EXAMPLES, DECODER_EXAMPLES_MANY = 150, 600  # payloads, every decoder on each
BATCH_EXAMPLES, BATCH_EXAMPLES_MANY = 40, 120  # batches of messages into a process's logic
ANY = payloads(N, J, L)
MODES = st.sampled_from(["direct", "hub", "attested"])


def default_and_slow(body: Callable[..., None], n: int, many: int, *draws: Any) -> tuple[Any, Any]:
    """Two tests of `body`: n examples in the default run, and the full count
    (`many`) in the slow set (pytest -m slow; CI runs it after the default run)."""

    def drawn(count: int) -> Any:
        slow_ok = [HealthCheck.too_slow, HealthCheck.data_too_large]
        drawing = settings(max_examples=count, deadline=None, database=None, suppress_health_check=slow_ok)
        return drawing(given(*draws)(body))

    return drawn(n), pytest.mark.slow(drawn(many))


DECODERS: dict[str, Callable[[bytes], Any]] = {
    "obs": lambda raw: wire.decode_obs(raw, 0, L, N, J),
    "state": lambda raw: wire.decode_state(raw, 0, L, N),
    "cmd": lambda raw: wire.decode_cmd(raw, 0, N),
    "pose": lambda raw: wire.decode_pose(raw, 0, L, N),
    "bundle": lambda raw: wire.decode_bundle(raw, L, N),
    "roster": lambda raw: wire.decode_roster(raw, N),
    "tick": lambda raw: wire.decode_tick(raw, L, N, J),
    "history": lambda raw: wire.decode_history(raw, L, N, J),
    "history_query": wire.decode_history_query,
    "event": lambda raw: wire.decode_event(raw, "agent/0"),
    "stats": lambda raw: wire.decode_stats(raw, "agent/0"),
    "info": wire.decode_info,
}


def every_decoder(kind_raw: tuple[str, bytes]) -> None:
    _, raw = kind_raw
    for decode in DECODERS.values():
        try:
            decode(raw)
        except wire.WireError as err:
            assert err.reason in REASONS, err


(
    test_every_decoder_accepts_or_refuses_with_a_reason,
    test_every_decoder_accepts_or_refuses_with_a_reason_many,
) = default_and_slow(every_decoder, DECODER_EXAMPLES, DECODER_EXAMPLES_MANY, ANY)


def _agent(mode: str) -> AgentLogic:
    verifier = attest.Verifier(PUBLIC, "fz") if mode == "attested" else None
    a = AgentLogic(0, P, K, 0.0, use_hub=mode != "direct", verifier=verifier)
    if mode != "direct":
        a.on_hub(K.hub_alive, True, 0.0)
    for i in range(N):
        a.on_alive(K.agent_alive(i), True, 0.0)
    a.on_obs(K.obs(0), wire.Obs(0, 0, (4.0, 4.0), (), tuple(range(N)), True, True, 0.5).encode(), 0.0)
    return a


def _world(signed: bool) -> WorldLogic:
    w = WorldLogic(P, K, 0.0, start_timeout=0.0, signer=attest.Signer(PRIVATE, "fz") if signed else None)
    for i in range(N):
        w.on_alive(K.agent_alive(i), True, 0.0)
    w.on_time(0.0)
    return w


def _monitor(keyed: bool) -> MonitorLogic:
    m = MonitorLogic(P, K, 0.0, verifier=attest.Verifier(PUBLIC, "fz") if keyed else None)
    m.start("fz", 1000.0)
    return m


KEYS = st.sampled_from([K.obs(0), K.state(1), K.state(0), K.state(3), K.hub_states, K.cmd(2), K.cmd(0),
                        K.roster, K.tick, K.event("agent/1"), K.event("world"), K.stats(1), K.hub_stats,
                        K.pose(1), "zswarm/fz/agent/99/state", "zswarm/other/agent/1/state"])  # fmt: skip

BATCHES = st.lists(st.tuples(KEYS, ANY), min_size=1, max_size=30)


def _feed(logic: Any, handlers: dict[str, Callable[[str, bytes, float], Any]],
          batch: list[tuple[str, tuple[str, bytes]]]) -> None:  # fmt: skip
    now = 0.0
    for key, (_, raw) in batch:
        now += 0.01
        for prefix, handle in handlers.items():
            if key.endswith(prefix) or prefix == "*":
                handle(key, raw, now)
        logic.on_time(now)
    logic.on_time(now + 10.0)  # every deadline passed


def _agent_takes(batch: list[tuple[str, tuple[str, bytes]]], mode: str) -> None:
    a = _agent(mode)
    _feed(a, {"/obs/0": a.on_obs, "/state": a.on_state, "hub/states": a.on_bundle}, batch)
    assert set(a.drops.as_dict()) <= REASONS


test_an_agent_survives_any_messages, test_an_agent_survives_any_messages_many = default_and_slow(
    _agent_takes, BATCH_EXAMPLES, BATCH_EXAMPLES_MANY, BATCHES, MODES
)


def _hub_takes(batch: list[tuple[str, tuple[str, bytes]]]) -> None:
    hub = HubLogic(P, K, 0.0)
    hub.on_roster(K.roster, wire.Roster(0, tuple(range(N)), True, 0.4).encode(), 0.0)
    _feed(hub, {"/roster": hub.on_roster, "/state": hub.on_state}, batch)
    assert set(hub.drops.as_dict()) <= REASONS


test_the_hub_survives_any_messages, test_the_hub_survives_any_messages_many = default_and_slow(
    _hub_takes, BATCH_EXAMPLES, BATCH_EXAMPLES_MANY, BATCHES
)


def _world_takes(batch: list[tuple[str, tuple[str, bytes]]], signed: bool) -> None:
    w = _world(signed)
    _feed(w, {"/cmd": w.on_cmd}, batch)
    assert set(w.drops.as_dict()) <= REASONS


test_the_world_survives_any_messages, test_the_world_survives_any_messages_many = default_and_slow(
    _world_takes, BATCH_EXAMPLES, BATCH_EXAMPLES_MANY, BATCHES, st.booleans()
)


def _monitor_takes(batch: list[tuple[str, tuple[str, bytes]]], keyed: bool) -> None:
    m = _monitor(keyed)
    m.asking = True  # a history question out: its replies are read too

    def history(key: str, raw: bytes, now: float) -> Any:
        m.asking = True
        return m.on_history(key, raw, now)

    _feed(m, {"/tick": m.on_tick, "/event": m.on_event, "/stats": m.on_stats, "*": history}, batch)
    assert set(m.drops.as_dict()) <= REASONS


test_the_monitor_survives_any_messages, test_the_monitor_survives_any_messages_many = default_and_slow(
    _monitor_takes, BATCH_EXAMPLES, BATCH_EXAMPLES_MANY, BATCHES, st.booleans()
)
