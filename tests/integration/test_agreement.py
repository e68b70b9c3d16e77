"""Processes started by hand must agree: the world refuses an agent of other
parameters, which exits naming them; the hub, the monitor and the tools
check the world the same way."""

from __future__ import annotations

import pytest
import zenoh

from zswarm import wire
from zswarm.net import lifecycle
from zswarm.params import Params

from .conftest import Procs, Router, Swarm, net_args, param_args, wait_for, zenoh_conf, zswarm_cmd

pytestmark = pytest.mark.integration

SMALL = {"n_agents": 3, "k": 2, "arena": 8.0, "seed": 4, "steps": 60}


def test_an_agent_of_other_parameters_is_refused_by_the_world_and_exits_naming_them(make_swarm) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm(SMALL)
    sw.procs.start("monitor", zswarm_cmd("monitor", "--log", str(sw.log_path), "--quiet", *sw.common()))
    sw.procs.start("world", zswarm_cmd("world", "--wait-monitor", "--summary", str(sw.summary_path),
                                       "--pace", "50", *sw.common()))  # fmt: skip
    sw.start_agent(0)
    sw.start_agent(1)
    wrong = net_args(sw.swarm, sw.endpoint) + param_args({**SMALL, "k": 1, "memory": 5})
    stray = sw.procs.start("stray", zswarm_cmd("agent", "--id", "2", *wrong))
    assert stray.wait(60) == 2, sw.procs.log("stray")
    err = sw.procs.log("stray")
    assert "zswarm agent: error: parameters differ from the world's: k = 2 (world), 1 (this agent), " \
           "memory = 20 (world), 5 (this agent)\n" in err, err  # fmt: skip
    # The world's own door, for an agent that does not check itself: a token and an Info of k = 1.
    keys = wire.Keys(sw.swarm)
    other = lifecycle.info_answer("agent/2", Params.from_dict({**SMALL, "k": 1}))
    with zenoh.open(zenoh_conf(connect=[sw.endpoint])) as session:
        queryable = session.declare_queryable(
            keys.info("agent/2"), lambda q: q.reply(q.key_expr, other(b"")[0])
        )
        token = session.liveliness().declare_token(keys.agent_alive(2))
        wait_for(lambda: "agent 2 refused" in sw.procs.log("world"), 30, "the world's refusal")
        token.undeclare()
        queryable.undeclare()
    assert "agent 2 refused: its parameters differ from the world's: k = 1 (agent 2), 2 (world)" in \
        sw.procs.log("world")  # fmt: skip
    sw.start_agent(2)  # the same id with the run's parameters: admitted, and the world starts
    summary = sw.wait_end(timeout=90)
    assert summary["ticks"] == 60
    records = sw.records()
    assert all(r["alive"] == 3 for r in sw.ticks()), "neither stray was ever in a roster"
    refused = [r for r in records if r.get("event") == "agent_refused"]
    assert refused and {r["subject"] for r in refused} == {"agent/2"}
    assert any("k = 1 (agent 2), 2 (world)" in r["detail"]["why"] for r in refused)


def test_the_hub_the_monitor_and_the_tools_check_the_world(procs: Procs, swarm: str, router: Router) -> None:
    common = net_args(swarm, router.endpoint)
    procs.start("world", zswarm_cmd("world", "--start-timeout", "600", *common, *param_args(SMALL)))
    wait_for(lambda: "waiting for" in procs.log("world"), 30, "the world to wait for its agents")
    wrong = common + param_args({**SMALL, "n_agents": 4})
    config = procs.dir / "other.toml"
    config.write_text("n_agents = 3\nk = 2\narena = 8.0\nseed = 4\nsteps = 61\n")
    cases = {
        "hub": (["hub", *wrong], 2, "n_agents = 3 (world), 4 (this hub)"),
        "monitor": (
            ["monitor", "--log", "m.jsonl", "--quiet", *wrong],
            2,
            "n_agents = 3 (world), 4 (this monitor)",
        ),
        "record": (["record", "r.mcap", *wrong], 2, "n_agents = 3 (world), 4 (this recorder)"),
        "top": (["top", "--config", str(config), *common], 2, "steps = 60 (world), 61 (this top)"),
    }
    for name, (argv, code, said) in cases.items():
        proc = procs.start(name, zswarm_cmd(*argv))
        assert proc.wait(60) == code, procs.log(name)
        assert f"zswarm {name}: error: parameters differ from the world's: {said}" in procs.log(name)
