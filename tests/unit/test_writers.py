"""On an open swarm a second writer of a key is named: two different
messages of one tick on agent i's State or Cmd key, or on an agent's Obs
key, raise one `second_writer` event a period, and change nothing decided;
a message sent again unchanged (or an Obs whose roster alone changed) does
not. Where senders log in, nobody checks (only agent i may write its keys)."""

from __future__ import annotations

from zswarm import testing, wire
from zswarm.net.agent_logic import AgentLogic
from zswarm.net.hub_logic import HubLogic
from zswarm.net.world_logic import WorldLogic
from zswarm.net.writers import PERIOD, SecondWriters
from zswarm.params import Params

P = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0, "seed": 5, "steps": 100})
K = wire.Keys("lab")
NONE3 = (0.0, 0.0, wire.NONE_STAMP)


def state(t: int, i: int, x: tuple[float, float], a_r: float = 2.0) -> bytes:
    return wire.State(t, i, x, a_r, False, NONE3, NONE3).encode()


def obs(t: int, x: tuple[float, float] = (4.0, 4.0), roster: tuple[int, ...] = (0, 1, 2)) -> bytes:
    return wire.Obs(t, 0, x, (), roster, t == 0, True, 0.5).encode()


def seconds(out: list[tuple[str, object]]) -> list[wire.Event]:
    return [m for _, m in out if isinstance(m, wire.Event) and m.kind == "second_writer"]


def test_the_same_message_again_is_no_second_writer_and_a_different_one_is_named_once_a_period() -> None:
    w = SecondWriters("agent/0", K.event("agent/0"), 1000.0)
    assert w.check("agent/1", "State", 3, ("a",), 0.0) == []
    assert w.check("agent/1", "State", 3, ("a",), 0.1) == []  # sent again
    (ev,) = [m for _, m in w.check("agent/1", "State", 3, ("b",), 0.2)]
    assert isinstance(ev, wire.Event)
    assert (ev.t, ev.source, ev.kind, ev.subject) == (3, "agent/0", "second_writer", "agent/1")
    assert ev.wall == 1000.2
    assert ev.detail["message"] == "State" and "second writer" in str(ev.detail["why"])
    assert w.check("agent/1", "State", 4, ("a",), 0.3) == []
    assert w.check("agent/1", "State", 4, ("c",), 0.4) == []  # named this period already
    assert w.check("agent/2", "State", 4, ("a",), 0.4) == []
    assert len(w.check("agent/2", "State", 4, ("d",), 0.5)) == 1  # another subject: its own period
    assert w.check("agent/1", "State", 3, ("z",), 0.6) == []  # older than the newest tick seen
    assert w.check("agent/1", "State", 5, ("a",), PERIOD + 0.2) == []
    assert len(w.check("agent/1", "State", 5, ("b",), PERIOD + 0.2)) == 1


def test_an_agent_names_a_second_writer_of_a_state_and_decides_as_without_the_event() -> None:
    def run(forge: bool) -> list[tuple[str, object]]:
        a = AgentLogic(0, P, K, 0.0)
        out = a.on_obs(K.obs(0), obs(0), 0.0)
        out += a.on_state(K.state(1), state(0, 1, (6.0, 6.0)), 0.01)
        if forge:  # plausible (its pose, another repulsion), after the real one
            out += a.on_state(K.state(1), state(0, 1, (6.0, 6.0), a_r=3.0), 0.015)
        out += a.on_state(K.state(2), state(0, 2, (2.0, 2.0)), 0.02)
        return out

    honest, forged = run(False), run(True)
    (ev,) = seconds(forged)
    assert (ev.source, ev.subject, ev.t, ev.detail["message"]) == ("agent/0", "agent/1", 0, "State")
    assert seconds(honest) == [] and [o for o in forged if o[1] is not ev] == honest


def test_an_agent_names_a_second_writer_of_its_obs_but_not_a_changed_roster() -> None:
    a = AgentLogic(0, P, K, 0.0)
    a.on_obs(K.obs(0), obs(0), 0.0)
    assert seconds(a.on_obs(K.obs(0), obs(0, roster=(0, 1)), 0.1)) == []  # the world's, sent again
    (ev,) = seconds(a.on_obs(K.obs(0), obs(0, x=(1.0, 1.0)), 0.2))
    assert (ev.subject, ev.detail["message"]) == ("world", "Obs")


def test_the_hub_names_a_second_writer_of_a_state() -> None:
    hub = HubLogic(P, K, 0.0)
    hub.on_roster(K.roster, wire.Roster(0, (0, 1, 2), True, 0.4).encode(), 0.0)
    hub.on_state(K.state(1), state(0, 1, (6.0, 6.0)), 0.0)
    (ev,) = seconds(hub.on_state(K.state(1), state(0, 1, (6.0, 6.0), a_r=3.0), 0.0))
    assert (ev.source, ev.subject) == ("hub", "agent/1")


def test_the_world_names_a_second_writer_of_a_cmd() -> None:
    w = WorldLogic(P, K, 0.0)
    assert w.on_cmd(K.cmd(1), testing.cmd(1, 0, (0.1, 0.0)).encode(), 0.0) == []
    assert w.on_cmd(K.cmd(1), testing.cmd(1, 0, (0.1, 0.0)).encode(), 0.0) == []
    (ev,) = seconds(w.on_cmd(K.cmd(1), testing.cmd(1, 0, (0.0, 0.1)).encode(), 0.1))
    assert (ev.source, ev.subject, ev.detail["message"]) == ("world", "agent/1", "Cmd")


def test_where_senders_log_in_nobody_checks() -> None:
    a = AgentLogic(0, P, K, 0.0, authenticated=True)
    a.on_obs(K.obs(0), obs(0), 0.0)
    a.on_state(K.state(1), state(0, 1, (6.0, 6.0)), 0.01)
    assert seconds(a.on_state(K.state(1), state(0, 1, (6.0, 6.0), a_r=3.0), 0.015)) == []
    w = WorldLogic(P, K, 0.0, authenticated=True)
    w.on_cmd(K.cmd(1), testing.cmd(1, 0, (0.1, 0.0)).encode(), 0.0)
    assert w.on_cmd(K.cmd(1), testing.cmd(1, 0, (0.0, 0.1)).encode(), 0.1) == []
