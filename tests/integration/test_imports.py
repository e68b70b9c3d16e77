"""What a fresh interpreter loads: importing the package, the wire and the
hardware-mode launcher pays for no compiler, no Zenoh and no module that only
another path needs. Each check runs in a child process, so that a module the
test process already imported cannot hide an import (an agent process's own
imports are in test_agent_imports.py)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from helpers import TEAM_BODY

ROOT = Path(__file__).resolve().parents[2]


def test_importing_the_package_loads_neither_the_compiler_nor_zenoh() -> None:
    # Agent processes import zswarm; numba alone costs tens of MiB per process.
    code = (
        "import sys, zswarm; zswarm.Params(); "
        "print(sorted(m for m in ('numba', 'zenoh', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_a_diff_drive_body_and_the_hardware_launcher_load_no_compiler() -> None:
    # The experiment drives its robots compiled; a robot's own process, and
    # the launcher that starts them, must not pay numba's memory and start-up.
    code = (
        "import sys; import zswarm.body.diffdrive, zswarm.repro.robot_processes; "
        "from zswarm.body import make_body; print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


LAZY = ("zswarm.wire.world", "zswarm.wire.events")


def loaded_after(code: str) -> list[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    probe = f"{code}\nimport sys\nprint(sorted(m for m in {LAZY!r} if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    names: list[str] = ast.literal_eval(done.stdout)
    return names


def test_importing_the_wire_leaves_the_world_and_events_unloaded() -> None:
    assert loaded_after("from zswarm import wire\nwire.Keys('s'), wire.State, wire.Stats") == []


def test_a_name_of_theirs_loads_its_module() -> None:
    assert loaded_after("from zswarm.wire import Tick") == ["zswarm.wire.world"]
    assert loaded_after("from zswarm import wire\nwire.decode_event") == ["zswarm.wire.events"]


def test_a_team_body_by_entry_point_is_found_by_its_name(tmp_path: Path) -> None:
    # An installed distribution is a dist-info folder on the path: what pip leaves behind.
    (tmp_path / "teambody.py").write_text(TEAM_BODY)
    info = tmp_path / "teambody-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: teambody\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[zswarm.bodies]\ncounting = teambody:CountingBody\n")
    code = textwrap.dedent(
        """
        from zswarm.body import plugin, start_of
        from zswarm.params import Params
        p = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0})
        assert plugin.known()["counting"] == "teambody:CountingBody"
        body = plugin.make("counting", plugin.BodySetup(0, p, start_of(0, p), {"gain": 3.0}))
        print(type(body).__name__, body.gain)
        """
    )
    env = {"PYTHONPATH": f"{tmp_path}:{ROOT}"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["CountingBody", "3.0"]
