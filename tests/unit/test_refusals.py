"""A refused message costs nothing. Where senders log in (the router's access
control binds agent i's keys to agent i), a State that fails the checks
counts as absent from its tick at once (no wait until the deadline), and a
source refused `quarantine.AFTER` times in a row is quarantined for a while,
named in one event, and its messages meanwhile dropped unread. On an open
swarm anyone may write agent i's keys: the real state is still waited for,
nobody is set aside, and the source is named in a `forged` event."""

from __future__ import annotations

from zswarm import wire
from zswarm.net.agent_logic import AgentLogic
from zswarm.net.hub_logic import HubLogic
from zswarm.net.quarantine import AFTER, PERIOD
from zswarm.params import Params

P = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0, "seed": 5, "steps": 100})
K = wire.Keys("lab")
NONE3 = (0.0, 0.0, wire.NONE_STAMP)


def state(t: int, i: int, x: tuple[float, float]) -> bytes:
    return wire.State(t, i, x, 2.0, False, NONE3, NONE3).encode()


def obs(t: int) -> bytes:
    return wire.Obs(t, 0, (4.0, 4.0), (), (0, 1, 2), t == 0, True, 0.5).encode()


def kinds(out: list[tuple[str, object]]) -> list[str]:
    return [type(m).__name__ for _, m in out]


def test_an_agent_decides_at_once_when_a_state_it_waits_for_is_refused() -> None:
    a = AgentLogic(0, P, K, 0.0, authenticated=True)
    a.on_obs(K.obs(0), obs(0), 0.0)
    a.on_state(K.state(2), state(0, 2, (2.0, 2.0)), 0.01)
    a.on_state(K.state(1), state(0, 1, (6.0, 6.0)), 0.01)
    a.on_obs(K.obs(0), obs(1), 0.1)  # decided tick 0 with every state
    a.on_state(K.state(2), state(1, 2, (2.0, 2.0)), 0.11)
    out = a.on_state(K.state(1), state(1, 1, (1.0, 1.0)), 0.12)  # farther than v_a from (6, 6)
    assert kinds(out) == ["Cmd"] and a.drops.as_dict() == {"pose": 1}  # no partial: nobody waited


def test_the_hub_bundles_at_once_when_a_state_it_waits_for_is_refused() -> None:
    hub = HubLogic(P, K, 0.0, authenticated=True)
    hub.on_roster(K.roster, wire.Roster(0, (0, 1, 2), True, 0.4).encode(), 0.0)
    for i, x in ((0, (4.0, 4.0)), (1, (6.0, 6.0)), (2, (2.0, 2.0))):
        hub.on_state(K.state(i), state(0, i, x), 0.0)
    hub.on_roster(K.roster, wire.Roster(1, (0, 1, 2), True, 0.4).encode(), 0.1)
    hub.on_state(K.state(0), state(1, 0, (4.0, 4.0)), 0.1)
    hub.on_state(K.state(2), state(1, 2, (2.0, 2.0)), 0.1)
    out = hub.on_state(K.state(1), state(1, 1, (1.0, 1.0)), 0.1)
    (bundle,) = [m for _, m in out]
    assert isinstance(bundle, wire.Bundle) and bundle.ids == (0, 2)
    assert hub.drops.as_dict() == {"pose": 1}


def test_a_source_refused_again_and_again_is_quarantined_named_then_let_back() -> None:
    hub = HubLogic(P, K, 0.0, wall_offset=1000.0, authenticated=True)
    hub.on_roster(K.roster, wire.Roster(0, (0, 1, 2), True, 0.4).encode(), 0.0)
    hub.on_state(K.state(1), state(0, 1, (6.0, 6.0)), 0.0)
    out: list[tuple[str, object]] = []
    for t in range(1, AFTER + 1):  # each tick far beyond v_a from its one accepted pose
        hub.on_roster(K.roster, wire.Roster(t, (0, 1, 2), True, 0.4).encode(), 0.1 * t)
        out += hub.on_state(K.state(1), state(t, 1, (1.0, 1.0)), 0.1 * t)
    (ev,) = [m for k, m in out if k == K.event("hub")]
    assert isinstance(ev, wire.Event)
    assert (ev.kind, ev.subject, ev.source, ev.detail["reason"]) == ("quarantine", "agent/1", "hub", "pose")
    assert ev.wall == 1000.0 + 0.1 * AFTER and ev.t == AFTER
    # Quarantined: dropped unread, and never waited for.
    t = AFTER + 1
    hub.on_roster(K.roster, wire.Roster(t, (0, 1, 2), True, 0.4).encode(), 1.0)
    hub.on_state(K.state(1), b"anything", 1.0)
    hub.on_state(K.state(0), state(t, 0, (4.0, 4.0)), 1.0)
    out = hub.on_state(K.state(2), state(t, 2, (2.0, 2.0)), 1.0)
    assert [m.ids for _, m in out if isinstance(m, wire.Bundle)] == [(0, 2)]
    assert hub.drops.as_dict() == {"pose": AFTER, "quarantined": 1}
    # After the period it is read (and waited for) again.
    t, later = t + 1, 0.1 * AFTER + PERIOD + 0.1
    hub.on_roster(K.roster, wire.Roster(t, (0, 1, 2), True, 0.4).encode(), later)
    hub.on_state(K.state(0), state(t, 0, (4.0, 4.0)), later)
    assert hub.on_state(K.state(2), state(t, 2, (2.0, 2.0)), later) == []  # waits for agent 1
    hub.on_state(K.state(1), state(t, 1, (6.0, 6.0)), later)
    assert hub.drops.as_dict()["quarantined"] == 1


def test_an_accepted_message_ends_the_refusals_in_a_row() -> None:
    a = AgentLogic(0, P, K, 0.0, authenticated=True)
    a.on_obs(K.obs(0), obs(0), 0.0)
    for n in range(3 * AFTER):
        raw = b"garbage" if n % AFTER != AFTER - 1 else state(0, 1, (6.0, 6.0))
        assert all(k != K.event("agent/0") for k, _ in a.on_state(K.state(1), raw, 0.0))
    assert "quarantined" not in a.drops.as_dict()


def test_on_an_open_swarm_a_forger_is_named_but_silences_nobody() -> None:
    # Anyone may write on agent 1's keys: its refused States say nothing of
    # agent 1, whose real State is still waited for and decided with.
    a = AgentLogic(0, P, K, 0.0)
    a.on_obs(K.obs(0), obs(0), 0.0)
    a.on_state(K.state(2), state(0, 2, (2.0, 2.0)), 0.01)
    a.on_state(K.state(1), state(0, 1, (6.0, 6.0)), 0.01)
    a.on_obs(K.obs(0), obs(1), 0.1)
    a.on_state(K.state(2), state(1, 2, (2.0, 2.0)), 0.11)
    out: list[tuple[str, object]] = []
    for n in range(2 * AFTER):  # a forger's stream of implausible States in agent 1's name
        out += a.on_state(K.state(1), state(1, 1, (1.0, 1.0)), 0.12 + 0.001 * n)
    (ev,) = [m for k, m in out if k == K.event("agent/0")]  # once a period, however many
    assert isinstance(ev, wire.Event)
    assert (ev.kind, ev.subject, ev.detail["reason"]) == ("forged", "agent/1", "pose")
    assert "Cmd" not in kinds(out), "decided without agent 1's real State"
    assert kinds(a.on_state(K.state(1), state(1, 1, (6.0, 6.1)), 0.2)) == ["Cmd"]
    assert a.drops.as_dict() == {"pose": 2 * AFTER}


def test_on_an_open_swarm_the_hub_waits_for_the_real_state() -> None:
    hub = HubLogic(P, K, 0.0)
    hub.on_roster(K.roster, wire.Roster(0, (0, 1, 2), True, 0.4).encode(), 0.0)
    for i, x in ((0, (4.0, 4.0)), (1, (6.0, 6.0)), (2, (2.0, 2.0))):
        hub.on_state(K.state(i), state(0, i, x), 0.0)
    hub.on_roster(K.roster, wire.Roster(1, (0, 1, 2), True, 0.4).encode(), 0.1)
    hub.on_state(K.state(0), state(1, 0, (4.0, 4.0)), 0.1)
    hub.on_state(K.state(2), state(1, 2, (2.0, 2.0)), 0.1)
    assert hub.on_state(K.state(1), state(1, 1, (1.0, 1.0)), 0.1) == []
    (bundle,) = [m for _, m in hub.on_state(K.state(1), state(1, 1, (6.0, 6.1)), 0.1)]
    assert isinstance(bundle, wire.Bundle) and bundle.ids == (0, 1, 2)


def test_on_an_open_swarm_a_named_forger_silences_nobody_at_the_ticks_after() -> None:
    # The forged event names agent 1 once a PERIOD; that bookkeeping must not
    # set agent 1 aside when the next tick opens (`Refusals.refresh`): its
    # real State of tick 2 is still waited for (the run stays the simulator's).
    a = AgentLogic(0, P, K, 0.0)
    a.on_obs(K.obs(0), obs(0), 0.0)
    a.on_state(K.state(2), state(0, 2, (2.0, 2.0)), 0.01)
    a.on_state(K.state(1), state(0, 1, (6.0, 6.0)), 0.01)
    a.on_obs(K.obs(0), obs(1), 0.1)
    a.on_state(K.state(2), state(1, 2, (2.0, 2.0)), 0.11)
    out: list[tuple[str, object]] = []
    for n in range(AFTER):
        out += a.on_state(K.state(1), b"\xc1 not msgpack", 0.12 + 0.001 * n)
    assert [m.kind for k, m in out if isinstance(m, wire.Event)] == ["forged"]
    assert kinds(a.on_state(K.state(1), state(1, 1, (6.0, 6.0)), 0.2)) == ["Cmd"]
    a.on_obs(K.obs(0), obs(2), 0.3)  # the next tick, well within the PERIOD
    assert a.on_state(K.state(2), state(2, 2, (2.0, 2.0)), 0.31) == [], "decided without agent 1"
    assert kinds(a.on_state(K.state(1), state(2, 1, (6.0, 6.1)), 0.32)) == ["Cmd"]


def test_on_an_open_swarm_the_hub_waits_for_a_named_forgers_victim_at_the_ticks_after() -> None:
    hub = HubLogic(P, K, 0.0)
    hub.on_roster(K.roster, wire.Roster(0, (0, 1, 2), True, 0.4).encode(), 0.0)
    for i, x in ((0, (4.0, 4.0)), (1, (6.0, 6.0)), (2, (2.0, 2.0))):
        hub.on_state(K.state(i), state(0, i, x), 0.0)
    out = [o for n in range(AFTER) for o in hub.on_state(K.state(1), b"\xc1 not msgpack", 0.01 + 0.001 * n)]
    assert [m.kind for k, m in out if isinstance(m, wire.Event)] == ["forged"]
    hub.on_roster(K.roster, wire.Roster(1, (0, 1, 2), True, 0.4).encode(), 0.1)
    hub.on_state(K.state(0), state(1, 0, (4.0, 4.0)), 0.1)
    assert hub.on_state(K.state(2), state(1, 2, (2.0, 2.0)), 0.1) == [], "bundled without agent 1"
    (bundle,) = [m for _, m in hub.on_state(K.state(1), state(1, 1, (6.0, 6.1)), 0.1)]
    assert isinstance(bundle, wire.Bundle) and bundle.ids == (0, 1, 2)
