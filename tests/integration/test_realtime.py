"""Real-time clock: a late command applies at the next tick, an old one never.

The test itself plays agent 0 against a real `zswarm world --rate 4`: its own
Zenoh session declares the agent's liveliness token, subscribes to its Obs
and to the world's Tick facts, and times its Cmd messages by hand.
"""

from __future__ import annotations

import json
import queue
import time

import pytest
import zenoh

from zswarm import wire
from zswarm.params import Params

from .conftest import Procs, Router, answer_info, net_args, param_args, zenoh_conf, zswarm_cmd

pytestmark = pytest.mark.integration

RATE = 4.0  # Hz: a period of 250 ms, ample for a command sent on cue to arrive within it
# N = 2 so that k = 1 is allowed; agent 1 never starts (--wait-agents 1).
RUN = {"n_agents": 2, "k": 1, "arena": 8.0, "seed": 5, "steps": 7}
LATE = 2  # the tick whose command is sent only after it closed


def test_a_late_command_applies_at_the_next_tick_and_an_older_one_never(
    procs: Procs, router: Router, swarm: str
) -> None:
    params = Params.from_dict(RUN)
    summary = procs.dir / "summary.json"
    # Every process is started before this process opens a session (never fork after zenoh.open).
    world = ["--rate", str(RATE), "--wait-agents", "1", "--start-timeout", "30", "--summary", str(summary)]
    procs.start("world", zswarm_cmd("world", *world, *net_args(swarm, router.endpoint), *param_args(RUN)))
    keys = wire.Keys(swarm)
    events: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
    obs: dict[int, wire.Obs] = {}
    tk: dict[int, wire.Tick] = {}
    sent: dict[int, list[wire.Cmd]] = {}  # by the tick at which it was sent (the Obs it answers)
    session = zenoh.open(zenoh_conf("client", [router.endpoint]))
    try:
        held: list[object] = [
            session.declare_subscriber(keys.obs(0), lambda s: events.put(("obs", s.payload.to_bytes()))),
            session.declare_subscriber(keys.tick, lambda s: events.put(("tick", s.payload.to_bytes()))),
        ]
        pub = session.declare_publisher(keys.cmd(0), congestion_control=zenoh.CongestionControl.BLOCK,
                                        priority=zenoh.Priority.INTERACTIVE_HIGH)  # fmt: skip
        held.append(answer_info(session, swarm, "agent/0", params))  # the world admits only one that agrees
        held.append(session.liveliness().declare_token(keys.agent_alive(0)))  # the world starts now
        v: dict[str, tuple[float, float]] = {}

        def send(at: int, c: wire.Cmd) -> None:
            pub.put(c.encode())
            sent.setdefault(at, []).append(c)

        end = time.monotonic() + 40
        while not (tk and max(tk) == params.steps - 1) and time.monotonic() < end:
            try:
                kind, raw = events.get(timeout=0.1)
            except queue.Empty:
                continue
            if kind == "tick":
                tick = wire.decode_tick(raw, params.arena, params.n_agents, params.n_targets)
                tk[tick.t] = tick
                if tick.t == LATE:  # tick 2 has closed without our command: send it now
                    send(LATE + 1, wire.Cmd(LATE, 0, v["late"], False))
                continue
            o = wire.decode_obs(raw, 0, params.arena, params.n_agents, params.n_targets)
            obs[o.t] = o
            if o.t == 0:
                # Velocities towards the centre on both axes: no wall is reached, nothing clamped.
                sx, sy = (1.0 if c < params.arena / 2 else -1.0 for c in o.x)
                v.update(fresh=(0.03 * sx, 0.02 * sy), late=(0.05 * sx, 0.04 * sy),
                         old=(-0.07 * sx, -0.07 * sy), again=(0.04 * sx, 0.03 * sy))  # fmt: skip
                send(0, wire.Cmd(0, 0, (0.0, 0.0), False))
            elif o.t == 1:
                send(1, wire.Cmd(1, 0, v["fresh"], False))
            elif o.t == LATE + 2:
                # Tick 2's command was applied at tick 3: a command for tick 1
                # (older) or a replay of tick 2's is not applied again.
                send(o.t, wire.Cmd(1, 0, v["old"], False))
                send(o.t, wire.Cmd(LATE, 0, v["old"], False))
            elif o.t == LATE + 3:
                send(o.t, wire.Cmd(o.t, 0, v["again"], False))
            elif o.t == LATE + 4:
                send(o.t, wire.Cmd(o.t, 0, (0.0, 0.0), False))
            # no command at all at tick 2 (it comes late) nor at tick 3
        del held
    finally:
        session.close()
    assert sorted(tk) == list(range(params.steps)), f"ticks seen: {sorted(tk)}\n{procs.log('world')}"
    assert sorted(obs) == list(range(params.steps))
    assert procs.wait("world", 10) == 0, procs.log("world")

    def pose(t: int) -> tuple[float, float]:
        """Agent 0's pose after tick t (x[t+1]); pose(-1) is where tick 0 found it."""
        if t < 0:
            return obs[0].x
        assert tk[t].ids == (0,)
        return tk[t].x[0], tk[t].x[1]

    def moved(t: int, by: tuple[float, float]) -> bool:
        (x0, x1), (p0, p1) = pose(t - 1), pose(t)
        return (p0, p1) == (x0 + by[0], x1 + by[1])  # exact: the world computes x + v in float64

    timing = {at: [(c.t, c.v) for c in cs] for at, cs in sent.items()}
    late = {t: tk[t].late for t in tk}
    assert late == {0: (), 1: (), 2: (0,), 3: (0,), 4: (0,), 5: (), 6: ()}, (late, timing)
    assert moved(0, (0.0, 0.0)) and moved(1, v["fresh"]), "a command that arrives in time applies at once"
    assert moved(LATE, (0.0, 0.0)), "without its command the agent stood still at tick 2"
    assert moved(LATE + 1, v["late"]), f"Cmd(2), arriving during tick 3, moved it at tick 3: {timing}"
    assert moved(LATE + 2, (0.0, 0.0)), "Cmd(1) and a replayed Cmd(2), older than applied, did not move it"
    assert moved(LATE + 3, v["again"]) and moved(LATE + 4, (0.0, 0.0)), "fresh commands still apply"
    assert tk[params.steps - 1].final
    result = json.loads(summary.read_text())
    assert result["late_ticks"] == 3 and result["ticks"] == params.steps, result
