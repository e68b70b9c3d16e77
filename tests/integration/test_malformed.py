"""Malformed and foreign messages on the swarm's keys are counted and ignored."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh

from zswarm import testing, wire
from zswarm.core.state import initial_world
from zswarm.params import Params
from zswarm.sim import engine

from .conftest import Router, Swarm, wait_for, zenoh_conf

pytestmark = pytest.mark.integration

RUN = {"n_agents": 5, "k": 3, "arena": 8.0, "seed": 5, "steps": 400}


@pytest.fixture
def session(router: Router) -> Iterator[zenoh.Session]:
    s = zenoh.open(zenoh_conf("client", [router.endpoint]))
    try:
        yield s
    finally:
        s.close()


def bad_state(**kw: object) -> bytes:
    fields = dict(t=60, id=1, x=(1.0, 2.0), a_r=2.0, s=False, own=(0.0, 0.0, wire.NONE_STAMP),
                  offer=(0.0, 0.0, wire.NONE_STAMP))  # fmt: skip
    fields.update(kw)
    return testing.state(**fields).encode()  # type: ignore[arg-type]


def started(
    make_swarm: Callable[[dict[str, Any]], Swarm], hub: bool
) -> tuple[Params, engine.EngineResult, Swarm]:
    """The reference run, and the same swarm started and at tick 50."""
    params = Params.from_dict(RUN)
    ref = engine.run(initial_world(params), params, params.steps, record=True)
    assert ref.trace is not None
    sw = make_swarm(RUN)
    sw.start(world_args=["--pace", "100"], monitor_args=["--positions"], hub=hub)
    sw.wait_tick(50, 30)
    return params, ref, sw


def assert_is_the_simulators_run(
    sw: Swarm, ref: engine.EngineResult, summary: dict[str, Any], params: Params
) -> None:
    assert ref.trace is not None
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(params.steps))
    for r in tk:
        assert np.abs(np.array(r["x"]) - ref.trace.x[r["t"]]).max() <= 1e-9
    assert (summary["covered"], summary["engaged"]) == (ref.covered, ref.engaged)


def put_all(session: zenoh.Session, garbage: dict[str, list[bytes]]) -> None:
    """Publish each payload on its key, as a foreign process would."""
    for key, payloads in garbage.items():
        for raw in payloads:
            session.put(key, raw, congestion_control=zenoh.CongestionControl.BLOCK)


def test_malformed_and_foreign_messages_are_counted_and_ignored(make_swarm, session, swarm) -> None:  # type: ignore[no-untyped-def]
    params, ref, sw = started(make_swarm, hub=False)

    keys, other = wire.Keys(swarm), wire.Keys(swarm + "x")
    garbage = {
        keys.state(1): [
            b"\xc1 not msgpack",
            msgpack.packb([wire.VERSION + 1, wire.STATE, 60, 1]),  # another schema version
            bad_state(x=(math.nan, 1.0)),
            bad_state(x=(100.0, 1.0)),
            bad_state(id=2),  # agent 2's state on agent 1's key
        ],
        "zswarm/" + swarm + "/agent/one/state": [bad_state()],
        keys.obs(1): [b"\x00\x01"],
        keys.cmd(1): [wire.Cmd(60, 1, (math.inf, 0.0), False).encode()],
        keys.tick: [b"{}"],
        other.state(1): [b"\xc1 foreign swarm"],  # another swarm: never even delivered
    }
    put_all(session, garbage)

    def counted() -> dict[str, Any] | None:
        tk = sw.ticks()
        d = tk[-1].get("dropped", {}) if tk else {}
        agents = d.get("agents", {})
        ok = all(agents.get(r, 0) >= 5 for r in ("version", "nonfinite", "arena", "id", "key"))
        ok = ok and agents.get("decode", 0) >= 6
        return (
            d if ok and d.get("world", {}).get("nonfinite") and d.get("monitor", {}).get("decode") else None
        )

    dropped = wait_for(counted, 10, "the refusals to be counted")
    summary = sw.wait_end(timeout=30)

    # Each of the 5 agents refused the garbage state, agent 1 also its garbage
    # obs; the other swarm's message never reached this swarm (it would be 11).
    assert dropped["agents"]["decode"] == 5 + 1
    assert summary["dropped"] == {"nonfinite": 1}
    # Ignored: the run is exactly the simulator's, tick for tick.
    assert_is_the_simulators_run(sw, ref, summary, params)
    for name in ("world", *[f"agent{i}" for i in range(5)]):
        assert "Traceback" not in sw.procs.log(name)


def test_through_the_hub_bad_states_and_forged_bundles_are_counted_and_ignored(  # type: ignore[no-untyped-def]
    make_swarm, session, swarm
) -> None:
    params, ref, sw = started(make_swarm, hub=True)

    keys = wire.Keys(swarm)
    none = (0.0, 0.0, wire.NONE_STAMP)
    garbage = {
        keys.state(1): [bad_state(x=(math.nan, 1.0)), bad_state(id=2)],  # the hub refuses these
        keys.hub_states: [  # and every agent these
            b"\xc1 not msgpack",
            wire.Bundle.of(60, [wire.State(60, 1, (math.nan, 2.0), 2.0, False, none, none)]).encode(),
            wire.Bundle.of(60, [wire.State(60, 7, (1.0, 2.0), 2.0, False, none, none)]).encode(),  # id >= N
        ],
    }
    put_all(session, garbage)

    def counted() -> dict[str, Any] | None:
        tk = sw.ticks()
        d = tk[-1].get("dropped", {}) if tk else {}
        hub, agents = d.get("hub", {}), d.get("agents", {})
        ok = hub.get("nonfinite") == 1 and hub.get("id") == 1
        ok = ok and all(agents.get(why) == 5 for why in ("decode", "nonfinite", "id"))
        return d if ok else None

    wait_for(counted, 10, "the hub's and the agents' refusals to be counted")
    summary = sw.wait_end(timeout=30)
    assert_is_the_simulators_run(sw, ref, summary, params)
    for name in ("hub", *[f"agent{i}" for i in range(5)]):
        assert "Traceback" not in sw.procs.log(name)
