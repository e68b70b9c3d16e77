"""The parameter check (`zswarm.net.agreement`): what differs, the world's
door for agents, and every other process's check of the world, over the
in-memory bus with the Info answers of `lifecycle`."""

from __future__ import annotations

from collections.abc import Callable

import msgpack
import pytest

from zswarm import wire
from zswarm.net import agreement, lifecycle
from zswarm.net.agreement import AgentGate, ParamsDiffer, WorldCheck, disagreement
from zswarm.net.transport import MemoryBus
from zswarm.params import Params

WORLD = Params(n_agents=4, k=2, steps=50)
KEYS = wire.Keys("lab")


def info(source: str, params: Params | None, wire_version: int = wire.VERSION) -> wire.Info:
    got = lifecycle.this_process(source, params)
    return wire.Info(*(getattr(got, f) for f in wire.INFO_FIELDS[:2]), wire_version,
                     *(getattr(got, f) for f in wire.INFO_FIELDS[3:]))  # fmt: skip


def test_equal_parameters_agree_and_every_difference_is_named_in_the_parameters_order() -> None:
    assert disagreement(WORLD, info("world", WORLD), "world", "this agent") is None
    theirs = info("world", WORLD.replace(k=3, memory=7))
    assert disagreement(WORLD, theirs, "world", "this agent") == "k = 3 (world), 2 (this agent), " \
        "memory = 7 (world), 20 (this agent)"  # fmt: skip
    other = info("world", WORLD.replace(policy="nonevasive"))
    assert "policy = nonevasive (world), evasive (this agent)" in str(
        disagreement(WORLD, other, "world", "this agent")
    )


def test_another_wire_is_said_before_any_parameter() -> None:
    older = info("world", WORLD.replace(k=3), wire_version=wire.VERSION - 1)
    said = disagreement(WORLD, older, "world", "this hub")
    assert said is not None and said.startswith(f"the wire differs: version {wire.VERSION - 1} (world), "
                                                f"{wire.VERSION} (this hub)")  # fmt: skip


def test_an_info_of_the_older_wire_still_decodes_without_parameters() -> None:
    fields = [wire.VERSION - 1, wire.INFO, "agent/1", "0.1.0", 2, "1.10.2", "3.11", "robot", 7, 1.5]
    got = wire.decode_info(msgpack.packb(fields))
    assert (got.wire, got.params, got.values) == (2, "", {})
    full = info("agent/1", WORLD)
    assert wire.decode_info(full.encode()) == full and full.params == WORLD.digest()
    for bad in ({"k": [1]}, {1: 2}, {"x": "y" * 201}):
        raw = msgpack.packb([*fields[:2], *fields[2:], "d", bad])
        with pytest.raises(wire.WireError):
            wire.decode_info(raw)


class Door:
    """An AgentGate on the bus, in front of a list of what the logic was told."""

    def __init__(self, spawn: agreement.Spawn | None = None) -> None:
        self.bus = MemoryBus()
        self.world = self.bus.transport()
        self.told: list[tuple[str, bool]] = []
        self.refused: list[tuple[int, str]] = []
        self.gate = AgentGate(self.world, KEYS, WORLD, lambda k, p: self.told.append((k, p)), lambda _: None,
                              lambda i, why: self.refused.append((i, why)),
                              spawn=spawn or (lambda fn: fn()))  # fmt: skip
        self.world.follow(KEYS.all_agent_alive, self.gate.on_alive)

    def agent(self, i: int, params: Params) -> Callable[[], None]:
        t = self.bus.transport()
        t.queryable(KEYS.info(f"agent/{i}"), lifecycle.info_answer(f"agent/{i}", params))
        t.token(KEYS.agent_alive(i))
        self.bus.pump()
        return t.close


def test_the_world_admits_an_agent_of_its_parameters_and_tells_its_leave() -> None:
    door = Door()
    leave = door.agent(1, WORLD)
    assert door.told == [(KEYS.agent_alive(1), True)] and door.gate.admitted == {1}
    leave()
    door.bus.pump()
    assert door.told[-1] == (KEYS.agent_alive(1), False) and door.gate.admitted == set()


def test_the_world_refuses_an_agent_of_other_parameters_and_never_tells_its_logic() -> None:
    door = Door()
    leave = door.agent(2, WORLD.replace(k=1))
    assert door.told == [] and door.refused == [(2, "k = 1 (agent 2), 2 (world)")]
    leave()
    door.bus.pump()
    assert door.told == [], "the leave of an agent never let in is not told either"
    door.agent(2, WORLD)  # the same id, started again with the right parameters
    assert door.told == [(KEYS.agent_alive(2), True)]


def test_an_answer_that_comes_after_the_agent_left_is_dropped() -> None:
    jobs: list[Callable[[], None]] = []
    door = Door(spawn=jobs.append)
    leave = door.agent(3, WORLD)
    leave()
    door.bus.pump()
    for job in jobs:
        job()
    assert door.told == [] and door.gate.admitted == set()


def test_every_other_process_checks_the_world_and_says_what_differs() -> None:
    bus = MemoryBus()
    world = bus.transport()
    world.queryable(KEYS.info("world"), lifecycle.info_answer("world", WORLD))
    world.token(KEYS.world_alive)
    failed: list[BaseException] = []
    lines: list[str] = []
    agree = WorldCheck(bus.transport(), KEYS, WORLD, "this agent", lines.append, spawn=lambda fn: fn())
    differ = WorldCheck(bus.transport(), KEYS, WORLD.replace(k=3), "this agent", lines.append,
                        on_differ=failed.append, spawn=lambda fn: fn())  # fmt: skip
    agree.follow()
    differ.follow()
    bus.pump()
    agree.check()  # raises nothing
    assert agree.agreed == 1 and agree.error is None
    assert [str(e) for e in failed] == ["parameters differ from the world's: k = 2 (world), 3 (this agent)"]
    with pytest.raises(ParamsDiffer, match=r"k = 2 \(world\), 3 \(this agent\)"):
        differ.check()


def test_a_question_that_fails_is_said_and_asked_again_until_the_agent_answers(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(agreement, "RETRY", 0.0)
    jobs: list[Callable[[], None]] = []
    door = Door(spawn=jobs.append)
    lines: list[str] = []
    door.gate.log = lines.append
    door.agent(1, WORLD)
    asked = door.world.get
    fails = [RuntimeError("no route")]

    def flaky(key: str, payload: bytes, timeout: float) -> list[bytes]:
        if fails:
            raise fails.pop()
        return asked(key, payload, timeout)

    monkeypatch.setattr(door.world, "get", flaky)
    for job in jobs:
        job()
    assert door.gate.admitted == {1} and door.told == [(KEYS.agent_alive(1), True)]
    assert len(lines) == 1 and "the question failed (RuntimeError: no route)" in lines[0], lines


def test_a_question_that_fails_because_the_session_closed_ends_without_a_word() -> None:
    jobs: list[Callable[[], None]] = []
    door = Door(spawn=jobs.append)
    lines: list[str] = []
    door.gate.log = lines.append
    door.agent(1, WORLD)
    door.world.close()
    for job in jobs:
        job()
    assert door.gate.admitted == set() and lines == []
