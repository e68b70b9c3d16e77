"""An agent process loads no numpy, nor any module only some other path
needs: not at import, not through a tick.

numpy is most of what an agent's memory would be beyond the interpreter and
Zenoh (docs/scaling.md, "Memory"), and an agent's tick needs none of it
(`zswarm.core.one_agent` steps its row in plain floats). The others in
`NOT_LOADED` are each needed only when asked for: a --plan, a --body, a
misspelt parameter, a `zswarm doctor` query, or another process (the wire's
modules of the world's records and of events). And whatever an agent does
load, it loads at start-up: a module first imported while it ticks would be
compiled after it released start-up's memory. Each check runs in a fresh
interpreter, so a module that the test process already imported cannot hide
an import.
"""

from __future__ import annotations

import ast
import gc
import os
import subprocess
import sys
import weakref
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# What an agent without --plan or --body never loads, and who needs it:
NOT_LOADED = (
    "numpy",  # the world's arrays
    "zswarm.launch.plan",  # --plan
    "zswarm.net.pilot",  # --body (hardware mode)
    "importlib.metadata",  # the Zenoh version, in a process's Info (zswarm doctor)
    "email",  # importlib.metadata's
    "platform",  # the Python version, in the Info
    "socket",  # the host name, in the Info (the transport takes two constants from _socket)
    "difflib",  # the name a misspelt parameter suggests
    "zswarm.wire.world",  # the world's Roster, Tick and history (the world, hub, monitor)
    "zswarm.wire.events",  # Events (the world, monitor, `zswarm up`, faults)
    "numba",  # the simulator's and the robot experiment's compiled steps
    "rosbags",  # ROS 2 types (--body ros2, the bridge)
    "zswarm.rmw",  # rmw_zenoh's names and nodes (likewise)
    "zswarm.body.ros2",  # --body ros2
)

# Prints which of them are loaded (`sys.modules`, submodules counted).
LOADED = (
    "import sys\n"
    f"print(sorted(m for m in sys.modules for n in {NOT_LOADED!r} if m == n or m.startswith(n + '.')))"
)

# One agent's start-up as `zswarm agent` does it (the command line parsed,
# parameters from a TOML file), then ticks in lockstep from the hub's
# bundles and in real time from the states read directly.
AGENT_TICKS = r"""
import argparse, sys, tempfile
from pathlib import Path

from zswarm import cli
from zswarm.net import agent_node
from zswarm import wire
from zswarm.net.agent_logic import AgentLogic
from zswarm.params import params_from_args

with tempfile.TemporaryDirectory() as tmp:
    config = Path(tmp) / "params.toml"
    config.write_text("n_agents = 6\nk = 3\narena = 6.0\nsteps = 50\nseed = 3\n")
    parser = argparse.ArgumentParser()
    agent_node.configure(parser)
    args = parser.parse_args(["--id", "2", "--hub", "--config", str(config)])
    params = params_from_args(args)
    agent_node.strategy.load(params.strategy)  # as `zswarm agent` loads it, before start-up ends
# What start-up loaded: a module first loaded while the agent runs would
# be compiled after release_startup_memory, its garbage left resident.
STARTED = set(sys.modules)
keys = wire.Keys("s")
logic = AgentLogic(2, params, keys, 0.0, use_hub=True, stats_period=0.5)
logic.on_hub(keys.hub_alive, True, 0.0)
none3 = (0.0, 0.0, wire.NONE_STAMP)
cmds = stats = 0
for t in range(5):
    lockstep = t < 3
    if not lockstep:
        logic.on_hub(keys.hub_alive, False, 0.0)
    roster = tuple(range(6))
    obs = wire.Obs(t, 2, (1.0 + 0.1 * t, 2.0), ((0, 1.2, 2.1),), roster, t == 0, lockstep, 0.5)
    out = logic.on_obs(keys.obs(2), obs.encode(), float(t))
    others = [wire.State(t, i, (0.5 * i + 0.3, 3.0), 2.0, False, none3, none3) for i in roster if i != 2]
    if lockstep:
        out += logic.on_bundle(keys.hub_states, wire.Bundle.of(t, others).encode(), float(t))
    else:
        for st in others:
            out += logic.on_state(keys.state(st.id), st.encode(), float(t))
    out += logic.on_time(float(t) + 0.6)
    cmds += sum(isinstance(m, wire.Cmd) for _, m in out)
    stats += sum(isinstance(m, wire.Stats) for _, m in out)
    for _, m in out:
        m.encode()
assert cmds == 5, f"{cmds} commands in 5 ticks"
assert stats >= 4, f"{stats} counter reports in 5 s"
assert sorted(set(sys.modules) - STARTED) == [], sorted(set(sys.modules) - STARTED)
"""


def run_fresh(code: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_importing_the_agent_command_loads_none_of_them() -> None:
    code = (
        "from zswarm import cli\n"
        "from zswarm.net import agent_node, agent_logic, agent_step, gather, hub_logic, hub_node\n"
    )
    assert run_fresh(code + LOADED) == "[]"


def test_an_agent_ticks_without_them() -> None:
    assert run_fresh(AGENT_TICKS + LOADED) == "[]"


@pytest.mark.parametrize("name", ["cmommt", "levy"])
def test_an_agent_of_a_shipped_baseline_ticks_without_them(name: str) -> None:
    # The baselines are plain Python too; whatever they need is loaded at start-up.
    flags = '"--config", str(config)]'
    ticks = AGENT_TICKS.replace(flags, f'{flags[:-1]}, "--strategy", "{name}"]')
    assert ticks != AGENT_TICKS
    assert run_fresh(ticks + f"assert logic.step.rule.name == {name!r}\n" + LOADED) == "[]"


def test_an_agent_releases_its_startup_memory() -> None:
    # glibc's malloc_trim is there on Linux: the call must find it, and load nothing more.
    code = "from zswarm.net import agent_node\nassert agent_node.release_startup_memory() is True\n"
    assert run_fresh(code + LOADED) == "[]"


def test_the_check_sees_them_when_they_are_loaded() -> None:
    # The world needs numpy, a --plan the plan's module, a body its pilot, an
    # Info the rest: the same check must then name each.
    code = (
        "from zswarm.net import world_node, lifecycle\n"
        "from zswarm.net import agent_node\n"
        "from zswarm.net.agent_node import make_pilot\n"
        "import zswarm.launch.plan, zswarm.params\n"
        "lifecycle.this_process('agent/0')\n"
        "try:\n"
        "    zswarm.params.Params.from_dict({'n_agent': 3})\n"
        "except zswarm.params.ParamError:\n"
        "    pass\n"
        "import argparse\n"
        "from zswarm import wire\n"
        "args = argparse.Namespace(id=0, body='holonomic', body_config=None, body_option=[], stale_s=1.0,"
        " geofence=0.0)\n"
        "make_pilot(args, zswarm.params.Params(n_agents=3, k=2), wire.Keys('s'), 0.0)\n"
        "wire.Tick, wire.Event\n"
        "import zswarm.body.diffdrive_compiled\n"
        "args.body = 'ros2'\n"
        "agent_node.body_setup(args, zswarm.params.Params(n_agents=3, k=2))\n"
    )
    loaded = ast.literal_eval(run_fresh(code + LOADED))
    assert {n for n in NOT_LOADED if any(m == n or m.startswith(n + ".") for m in loaded)} == set(NOT_LOADED)


def test_an_agent_collects_its_garbage_at_most_once_a_period() -> None:
    # A full collection (generation 2) also empties the free lists (COLLECT_PERIOD says why).
    from zswarm.net.agent_node import Collector

    now = [100.0]
    collect = Collector(lambda: now[0], period=0.1)

    def full_collections() -> int:
        return int(gc.get_stats()[2]["collections"])

    before = full_collections()
    collect()  # not due yet: a period after it was made
    assert full_collections() == before
    now[0] += 0.1
    collect()
    assert full_collections() == before + 1
    now[0] += 0.05
    collect()
    assert full_collections() == before + 1
    now[0] += 0.05
    collect()
    assert full_collections() == before + 2


def test_an_agent_freezes_what_survives_a_collection_and_thaws_once_a_period() -> None:
    # Each collection freezes its survivors, so the next walks only what is new;
    # a cycle that dies among frozen objects is freed by the next thaw.
    from zswarm.net.agent_node import Collector

    class Node:
        pass

    now = [100.0]
    collect = Collector(lambda: now[0], period=0.1, unfreeze=1.0)
    try:
        now[0] += 0.1
        collect()
        frozen = gc.get_freeze_count()
        assert frozen > 0
        made = [[i] for i in range(1000)]  # containers the collector tracks
        node = Node()
        node.me = node  # type: ignore[attr-defined]  # a cycle: only a collection frees it
        gone = weakref.ref(node)
        now[0] += 0.1
        collect()
        assert gc.get_freeze_count() >= frozen + len(made)
        del node
        now[0] += 0.1
        collect()
        assert gone() is not None  # frozen: this collection did not walk it
        now[0] += 1.0
        collect()
        assert gone() is None  # the thaw's collection walked everything
    finally:
        gc.unfreeze()
