"""No silent waits: every command that connects says what it waits for and
where, tools give up after --connect-timeout naming the endpoint, swarm
processes keep waiting, and ports are checked before anything connects."""

from __future__ import annotations

import json
import os
import socket
import subprocess
from pathlib import Path

import pytest

from .conftest import Procs, free_port, zswarm_cmd

pytestmark = pytest.mark.integration

PARAMS = ["--agents", "4", "--k", "2"]
# Every tool that connects to a swarm, with what it needs besides the endpoint.
TOOLS = {
    "topic list": ["topic", "list"],
    "topic echo": ["topic", "echo", "world/tick"],
    "topic hz": ["topic", "hz", "world/tick"],
    "top": ["top"],
    "dash": ["dash", *PARAMS],
    "record": ["record", "run.mcap", *PARAMS],
    "foxglove": ["foxglove", "--port", "0", *PARAMS],
    "ros2-bridge": ["ros2-bridge", *PARAMS],
}


def run_tool(procs: Procs, name: str, argv: list[str]) -> tuple[int, str]:
    proc = procs.start(name.replace(" ", "-"), zswarm_cmd(*argv))
    code = proc.wait(60)  # a bound for a broken test, far above the timeout asked for
    return code, procs.log(name.replace(" ", "-"))


@pytest.mark.parametrize("tool", list(TOOLS))
def test_a_tool_with_no_router_says_what_it_waits_for_then_gives_up_naming_the_endpoint(
    procs: Procs, swarm: str, tool: str
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    code, err = run_tool(procs, tool, [*TOOLS[tool], "--swarm", swarm, "--connect", endpoint,
                                       "--connect-timeout", "2"])  # fmt: skip
    assert code == 1, err
    # The first notice comes after one second of waiting, and says where and why.
    assert f"waiting for a router at {endpoint} (1 s of 2): nothing listens there (connection refused)" in err
    assert f"error: no router at {endpoint} after 2 s (--connect-timeout)" in err, err
    assert "Traceback" not in err and "never awaited" not in err


def test_doctor_with_no_router_fails_the_check_naming_the_endpoint(procs: Procs, swarm: str) -> None:
    port = free_port()
    code, err = run_tool(procs, "doctor", ["doctor", "--swarm", swarm, "--connect", f"tcp/127.0.0.1:{port}",
                                           "--connect-timeout", "2"])  # fmt: skip
    out = (procs.dir / "doctor.out").read_text()
    assert code == 1, out + err
    assert f"FAIL reach: nothing listens on 127.0.0.1:{port} (connection refused)" in out


def test_a_swarm_process_keeps_waiting_for_its_router_and_says_so(procs: Procs, swarm: str) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = procs.start("agent0", zswarm_cmd("agent", "--id", "0", *PARAMS, "--swarm", swarm,
                                            "--connect", endpoint))  # fmt: skip
    procs.wait_for("agent0", lambda: "(5 s)" in procs.log("agent0"), 60, "the agent's second notice")
    err = procs.log("agent0")
    assert f"agent 0: waiting for a router at {endpoint} (1 s): nothing listens there" in err
    assert proc.poll() is None, err  # no --connect-timeout: it waits for ever


def test_fault_gives_up_on_an_up_that_does_not_answer(procs: Procs, tmp_path: Path) -> None:
    # An "up" whose control socket accepts connections but never answers (a frozen up).
    name = f"zswarm-test-{os.getpid()}-{free_port()}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as silent:
        silent.bind("\0" + name)
        silent.listen(1)
        run_dir = tmp_path / "run"
        run_dir.mkdir()
        (run_dir / "control.json").write_text(json.dumps({"socket": name, "pid": os.getpid(), "swarm": "x"}))
        code, err = run_tool(
            procs, "fault", ["fault", str(run_dir), "kill", "agent/1", "--connect-timeout", "2"]
        )
    assert code == 1, err
    assert f"waiting for an answer from the zswarm up at {run_dir} (1 s of 2)" in err
    assert f"error: the zswarm up of {run_dir} did not answer within 2 s (--connect-timeout)" in err


@pytest.mark.parametrize("tool", ["dash", "foxglove"])
def test_a_port_in_use_is_refused_before_anything_connects(procs: Procs, swarm: str, tool: str) -> None:
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        code, err = run_tool(procs, tool, [tool, *PARAMS, "--port", str(port), "--swarm", swarm,
                                           "--connect", f"tcp/127.0.0.1:{free_port()}"])  # fmt: skip
    assert code == 1, err
    assert f"error: --port {port}: cannot serve on 127.0.0.1:{port}: in use by another process" in err
    assert "connecting" not in err and "waiting for" not in err  # refused before the session


def test_up_refuses_a_dash_port_in_use_before_starting_anything(tmp_path: Path, swarm: str) -> None:
    run_dir = tmp_path / "run"
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        out = subprocess.run(zswarm_cmd("up", *PARAMS, "--ticks", "10", "--dash", "--dash-port", str(port),
                                        "--run-dir", str(run_dir), "--swarm", swarm),
                             capture_output=True, text=True, timeout=60)  # fmt: skip
    assert out.returncode == 1, out.stdout + out.stderr
    assert f"zswarm up: error: --dash-port {port}: cannot serve on 127.0.0.1:{port}: in use" in out.stderr
    assert "never awaited" not in out.stderr
    assert not (run_dir / "processes.json").exists()  # nothing was started
