"""Faults in the simulator: agents absent over ticks (docs/faults.md, "Faults
in the simulator and the resilience experiment").

The numba engine and the numpy reference give the same bits with agents
leaving and returning; the fault-free path is untouched; and the in-memory
swarm (the runtime's real logic) in lockstep, its agents stopped and started
by the same plan, gives the simulator's trajectory bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_eventful, assert_same_agents, assert_same_targets, parity_cases, parity_id

from zswarm.cli import main
from zswarm.core.membership import Membership, Outage
from zswarm.core.state import initial_world
from zswarm.core.step import Tally, step_members
from zswarm.faults import plan as plans
from zswarm.net.memory_swarm import Lines, Process
from zswarm.net.world_logic import WorldLogic
from zswarm.net.world_node import wire_world
from zswarm.params import ParamError, Params
from zswarm.sim import engine
from zswarm.sim.runner import SimFaults, run_one
from zswarm.testing import MemorySwarm

STEPS = 500


def busy_outages(n: int) -> list[Outage]:
    """One agent out and back, one gone for good, one out for a single tick, a
    stretch with two agents left (fewer than k + 1), and ten ticks with nobody."""
    out: list[Outage] = [(1, 30, 80), (2, 30, None), (0, 100, 101), (0, 250, 260), (1, 250, 260)]
    out += [(i, 150, 200) for i in range(3, n - 1)] + [(i, 250, 260) for i in range(3, n)]
    return out


# 300 steps hold every outage of busy_outages (the last ends at 260) for the
# 50 agents updated in turn; the slow set runs them STEPS (helpers.parity_cases).
@pytest.mark.parametrize(("options", "steps"), parity_cases(STEPS, in_turn=300, large=STEPS))
def test_engine_and_reference_give_the_same_bits_with_agents_absent(
    options: dict[str, object], steps: int
) -> None:
    p = Params(steps=steps, seed=1, **options)  # type: ignore[arg-type]
    members = Membership.of(p.n_agents, busy_outages(p.n_agents))
    world = initial_world(p)
    fast = engine.run_members(world, p, steps, members, record=True)
    assert fast.trace is not None
    chunked = world
    tally = Tally()
    for t in range(steps):
        world, facts = step_members(world, p, members)
        tally.add(facts)
        assert world.agents.x.tobytes() == fast.trace.x[t].tobytes(), f"agents differ at step {t}"
        assert world.targets.y.tobytes() == fast.trace.y[t].tobytes(), f"targets differ at step {t}"
        assert np.array_equal(world.agents.tracking, fast.trace.tracking[t]), t
        if t % 37 == 0:  # the engine in calls that end anywhere gives the same bits
            chunked = engine.run_members(chunked, p, world.t - chunked.t, members).world
            assert_same_agents(chunked.agents, world.agents, f"engine in chunks, step {t}")
            assert_same_targets(chunked.targets, world.targets, f"engine in chunks, step {t}")
    assert (tally.covered, tally.engaged) == (fast.covered, fast.engaged)
    assert_same_agents(fast.world.agents, world.agents, "engine, last step")
    assert_same_targets(fast.world.targets, world.targets, "engine, last step")
    assert fast.engaged > 0 and fast.covered > 0, "too quiet to test parity"
    if steps < STEPS:  # cut short (helpers.parity_cases): it still holds what the longer run adds
        assert_eventful(fast.trace.tracking, parity_id(options))


def test_absent_agents_do_not_move_and_return_with_the_initial_memory() -> None:
    p = Params(n_agents=12, k=4, arena=6.0, rho=0.8, steps=120, seed=3)
    members = Membership.of(p.n_agents, [(i, 40, 90) for i in range(6)])
    res = engine.run_members(initial_world(p), p, 90, members, record=True)
    assert res.trace is not None
    x = res.trace.x
    assert np.array_equal(x[39:90, :6], np.repeat(x[39:40, :6], 51, axis=0)), "absent agents wait"
    assert not np.array_equal(x[39, 6:], x[89, 6:]), "the others move"
    assert res.trace.tracking[:40].any(), "too quiet to test the reset"
    back = engine.run_members(res.world, p, 1, members).world.agents
    fresh = initial_world(p).agents
    from zswarm.core.state import rejoined

    reset = rejoined(res.world.agents, members.alive(90) & ~members.alive(89), p)
    assert np.array_equal(reset.a_r[:6], fresh.a_r[:6]) and not reset.tracking[:6].any()
    assert np.array_equal(reset.x, res.world.agents.x), "each returns where it waited"
    assert np.array_equal(reset.t_self[:6], fresh.t_self[:6]) and np.array_equal(reset.v[:6], fresh.v[:6])
    assert back.t_att.shape == (12,)


def test_without_outages_the_fault_path_equals_the_fault_free_engine() -> None:
    p = Params(steps=400, seed=9)
    plain = engine.run(initial_world(p), p, p.steps)
    none = engine.run_members(initial_world(p), p, p.steps, Membership(p.n_agents))
    assert_same_agents(plain.world.agents, none.world.agents, "no outages")
    assert (plain.covered, plain.engaged) == (none.covered, none.engaged)
    with_faults = run_one(p, faults=SimFaults(Membership(p.n_agents))).to_dict()
    assert with_faults.pop("faults")["outages"] == []
    assert run_one(p).to_dict().keys() == with_faults.keys()


def test_membership_refuses_bad_outages() -> None:
    with pytest.raises(ParamError, match=r"agent 5: there are agents 0\.\.4"):
        Membership.of(5, [(5, 1, 2)])
    with pytest.raises(ParamError, match="from tick 3 to 3"):
        Membership.of(5, [(1, 3, 3)])
    with pytest.raises(ParamError, match="agent 1 has overlapping outages"):
        Membership.of(5, [(1, 3, None), (1, 10, 20)])


# ------------------------------------------------------------- the runtime
class PacedSwarm(MemorySwarm):
    """The in-memory swarm with a paced lockstep world: between two ticks the
    clock waits, and a fault applied then lands exactly between them."""

    def start_world(self, resume: object = None) -> None:
        self.world = WorldLogic(self.params, self.keys, self.clock.now, deadline=self.deadline,
                                wait_monitor=True, pace=1000.0)  # fmt: skip
        t, log = self.bus.transport(), Lines()
        self.processes["world"] = Process("world", wire_world(self.world, t, log, self.clock), t, log)


def run_swarm_with(members: Membership, p: Params, hub: bool) -> PacedSwarm:
    """Each agent stopped before the tick it leaves at, started again before the one it returns at."""
    sw = PacedSwarm(p, hub=hub)
    for t in sorted({s for _, s, _ in members.outages} | {e for *_, e in members.outages if e is not None}):
        sw.run(until=lambda t=t: sw.world.step.t >= t and not sw.world.open)  # type: ignore[misc]
        assert sw.world.step.t == t
        for i, s, e in members.outages:
            if s == t:
                sw.stop(f"agent{i}")
            if e == t:
                sw.start_agent(i)
    sw.run()
    return sw


PLAN = """
seed = 3
[[fault]]
at_tick = 40
action = "kill"
target = "agents:2,7"
restart_after_s = 1.0
[[fault]]
at_tick = 60
action = "stop"
target = "agents:4"
[[fault]]
at_tick = 100
action = "restart"
target = "agents:0"
[[fault]]
at_tick = 150
action = "freeze"
target = "fraction:0.5"
duration_s = 2.0
[[fault]]
at_tick = 170
action = "restart"
target = "monitor"
"""


@pytest.mark.parametrize("hub", [False, True], ids=["direct", "hub"])
def test_a_lockstep_swarm_with_kills_and_restarts_equals_the_simulator(hub: bool, tmp_path: Path) -> None:
    p = Params.from_dict(
        {"n_agents": 10, "k": 5, "memory": 20, "arena": 8.0, "policy": "evasive", "steps": 300, "seed": 5}
    )
    (tmp_path / "plan.toml").write_text(PLAN)
    faults = SimFaults.of_plan(plans.load(tmp_path / "plan.toml"), p, tick_s=0.05)
    members = faults.members
    assert (2, 40, 60) in members.outages and (4, 60, None) in members.outages
    assert (0, 100, 101) in members.outages and len(members.outages) == 9  # 4 + half of 9
    assert faults.ignored == ("[[fault]] number 5 (restart monitor)",)
    ref = engine.run_members(initial_world(p), p, p.steps, members, record=True)
    assert ref.trace is not None and ref.covered > 0 and ref.engaged > 0, "too quiet to test parity"
    sw = run_swarm_with(members, p, hub)
    tk = sw.ticks()
    assert [r["t"] for r in tk] == list(range(p.steps))
    for r in tk:
        ids = np.flatnonzero(members.alive(r["t"])).tolist()
        assert r["ids"] == ids and r["late"] == [], r
        x = np.array(r["x"]).reshape(-1, 2)
        assert x.tobytes() == ref.trace.x[r["t"]][ids].tobytes(), f"tick {r['t']} differs"
    summary = sw.world.summary()
    assert (summary["covered"], summary["engaged"]) == (ref.covered, ref.engaged)
    assert summary["theta"] == ref.engaged / (p.steps * p.n_agents), "Theta over all N, present or not"


# ------------------------------------------------------------ the command
def test_sim_faults_records_the_outages_in_the_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "plan.toml").write_text(PLAN)
    args = ["sim", "--agents", "10", "--k", "5", "--arena", "8", "--steps", "300", "--seed", "5"]
    assert main([*args, "--faults", str(tmp_path / "plan.toml"), "--tick-s", "0.05", "--json"]) == 0
    out = capsys.readouterr()
    rec = json.loads(out.out)
    assert rec["faults"]["tick_s"] == 0.05 and [2, 40, 60] in rec["faults"]["outages"]
    assert "ignored by the simulator: [[fault]] number 5 (restart monitor)" in out.err
    p = Params.from_dict({"n_agents": 10, "k": 5, "arena": 8.0, "steps": 300, "seed": 5})
    members = Membership.of(10, [tuple(o) for o in rec["faults"]["outages"]])
    ref = engine.run_members(initial_world(p), p, p.steps, members)
    assert (rec["covered"], rec["engaged"]) == (ref.covered, ref.engaged)
    assert main([*args, "--json"]) == 0
    assert "faults" not in json.loads(capsys.readouterr().out)


def test_sim_faults_refuses_times_in_seconds_without_a_tick_length(tmp_path: Path) -> None:
    (tmp_path / "plan.toml").write_text(PLAN)
    p = Params(n_agents=10, k=5, steps=300)
    with pytest.raises(ParamError, match=r"number 1, field restart_after_s is in seconds.*--tick-s"):
        SimFaults.of_plan(plans.load(tmp_path / "plan.toml"), p)
    (tmp_path / "ticks.toml").write_text('[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "agents:1"\n')
    assert SimFaults.of_plan(plans.load(tmp_path / "ticks.toml"), p).members.outages == ((1, 5, None),)
    with pytest.raises(ParamError, match="agent 12 does not exist"):
        (tmp_path / "bad.toml").write_text('[[fault]]\nat_tick = 5\naction = "kill"\ntarget = "agents:12"\n')
        SimFaults.of_plan(plans.load(tmp_path / "bad.toml"), p)
