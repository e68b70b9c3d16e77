"""Fixtures for integration tests: real processes over real Zenoh on loopback.

Every process a test starts goes through `Procs`, which records its pid and,
when the test ends (pass or fail), sends SIGTERM, waits, then SIGKILLs what
is left: only those pids, never by name. Routers listen on free ports of
127.0.0.1 with scouting off, and each test uses its own swarm id.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest
import zenoh
from helpers import param_args

from zswarm import wire
from zswarm.net import lifecycle
from zswarm.params import Params
from zswarm.testing import free_port as free_port  # the tests here take it from this module

ROOT = Path(__file__).resolve().parents[2]


def zswarm_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "zswarm.cli", *args]


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    if env.get("ZENOH_RUNTIME") == "":
        env.pop("ZENOH_RUNTIME")  # an empty value makes zenoh.open panic
    return env


def zenoh_conf(mode: str = "client", connect: Sequence[str] = ()) -> zenoh.Config:
    """A test process's own session: scouting off, shared memory off; a
    client of the given router, or a peer listening on nothing."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if mode == "peer":
        conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


def answer_info(session: zenoh.Session, swarm: str, source: str, params: Params) -> zenoh.Queryable[None]:
    """A stand-in process's answer to the Info question (`zswarm.net.agreement`):
    the world admits an agent only once its Info says it runs the world's parameters."""
    answer = lifecycle.info_answer(source, params)

    def reply(query: zenoh.Query) -> None:
        query.reply(query.key_expr, answer(b"")[0])
        query.drop()  # the asker's get ends with it

    return session.declare_queryable(wire.Keys(swarm).info(source), reply)


def wait_for(
    pred: Callable[[], Any],
    timeout: float,
    what: str,
    poll: float = 0.02,
    proc: subprocess.Popen[bytes] | None = None,
    log: Callable[[], str] = lambda: "",
) -> Any:
    """`pred()` once true; an AssertionError after `timeout` seconds, or as soon
    as `proc` (the process that would make it true) has exited, with `log()`."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            value = pred()  # what it did just before it exited
            if value:
                return value
            raise AssertionError(f"waiting for {what}: its process exited {proc.returncode} first\n{log()}")
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}\n{log()}")


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        if line.endswith("}"):  # a line being written is skipped, not an error
            out.append(json.loads(line))
    return out


def ticks(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in records if "t" in r and "event" not in r]


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not reaped by its parent) counts as gone.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def terminate(procs: list[subprocess.Popen[bytes]], grace: float) -> None:
    """SIGTERM to those still running, SIGKILL to those not gone after `grace` seconds."""
    live = [p for p in procs if p.poll() is None]
    for p in live:
        p.send_signal(signal.SIGTERM)
    end = time.monotonic() + grace
    for p in live:
        try:
            p.wait(max(end - time.monotonic(), 0.01))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


class Procs:
    """The processes of one test, by name; all ended at teardown."""

    def __init__(self, workdir: Path) -> None:
        self.dir = workdir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.started: list[subprocess.Popen[bytes]] = []

    def start(self, name: str, args: list[str], stdout: bool = False) -> subprocess.Popen[bytes]:
        err = (self.dir / f"{name}.err").open("ab")
        out = subprocess.PIPE if stdout else (self.dir / f"{name}.out").open("ab")
        proc = subprocess.Popen(
            args, stdout=out, stderr=err, cwd=self.dir, env=child_env(), start_new_session=True
        )
        err.close()
        if not stdout:
            out.close()  # type: ignore[union-attr]
        self.procs[name] = proc
        self.started.append(proc)
        return proc

    def log(self, name: str) -> str:
        path = self.dir / f"{name}.err"
        return path.read_text(errors="replace") if path.exists() else ""

    def output(self, name: str) -> str:
        """What the process has written so far: its stdout (what of it a pipe
        holds now, without waiting) and its stderr."""
        proc = self.procs[name]
        out = b""
        if proc.stdout is not None:
            fd = proc.stdout.fileno()
            os.set_blocking(fd, False)
            try:
                out = proc.stdout.read() or b""
            except (BlockingIOError, ValueError):
                out = b""
            finally:
                os.set_blocking(fd, True)
        else:
            path = self.dir / f"{name}.out"
            out = path.read_bytes() if path.exists() else b""
        return f"{name}'s stdout:\n{out.decode(errors='replace')}\n{name}'s stderr:\n{self.log(name)}"

    def wait_for(
        self, name: str, pred: Callable[[], Any], timeout: float, what: str, poll: float = 0.02
    ) -> Any:
        """`wait_for` on process `name`: fails at once, with its output, if it exits first."""
        return wait_for(pred, timeout, what, poll, self.procs[name], lambda: self.output(name))

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        self.procs[name].send_signal(sig)

    def wait(self, name: str, timeout: float) -> int:
        return self.procs[name].wait(timeout)

    def stop_all(self) -> None:
        terminate(self.started, 3.0)
        for p in self.started:
            if p.stdout is not None:
                p.stdout.close()


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.stop_all()


@pytest.fixture
def swarm() -> str:
    return "t" + uuid.uuid4().hex[:10]


class Router:
    def __init__(self, endpoint: str, proc: subprocess.Popen[bytes]) -> None:
        self.endpoint = endpoint
        self.proc = proc


@pytest.fixture
def router(procs: Procs, swarm: str) -> Router:
    return start_router(procs, swarm)


def start_router(procs: Procs, swarm: str) -> Router:
    """`zswarm router` on a free loopback port, once it says it is ready."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = procs.start("router", zswarm_cmd("router", "--listen", endpoint, "--swarm", swarm), stdout=True)
    assert proc.stdout is not None
    line = proc.stdout.readline().decode()
    assert line.startswith("ready"), f"router did not start: {line!r} {procs.log('router')}"
    return Router(endpoint, proc)


def net_args(swarm: str, endpoint: str) -> list[str]:
    return ["--swarm", swarm, "--connect", endpoint]


class Swarm:
    """Handles on a world + agents + monitor (+ hub) started against one router."""

    def __init__(self, procs: Procs, swarm: str, endpoint: str, params: dict[str, Any]) -> None:
        self.procs = procs
        self.swarm = swarm
        self.endpoint = endpoint
        self.params = params
        self.log_path = procs.dir / "monitor.jsonl"
        self.summary_path = procs.dir / "summary.json"
        self.hub = False

    def common(self) -> list[str]:
        return net_args(self.swarm, self.endpoint) + param_args(self.params)

    def start_agent(self, i: int, name: str | None = None) -> None:
        flags = ["--hub"] if self.hub else []
        self.procs.start(name or f"agent{i}", zswarm_cmd("agent", "--id", str(i), *flags, *self.common()))

    def start_hub(self) -> None:
        proc = self.procs.start("hub", zswarm_cmd("hub", *self.common()), stdout=True)
        assert proc.stdout is not None
        line = proc.stdout.readline().decode()
        assert line.startswith("ready"), f"hub did not start: {line!r} {self.procs.log('hub')}"

    def start(
        self, world_args: Sequence[str] = (), monitor_args: Sequence[str] = (), hub: bool = False
    ) -> None:
        """Monitor, world, then (with `hub`, after a hub reading for them) the agents."""
        self.hub = hub
        if hub:
            self.start_hub()
        self.procs.start(
            "monitor",
            zswarm_cmd("monitor", "--log", str(self.log_path), "--quiet", *monitor_args, *self.common()),
        )
        self.procs.start(
            "world",
            zswarm_cmd(
                "world", "--wait-monitor", "--summary", str(self.summary_path), *world_args, *self.common()
            ),
        )
        for i in range(int(self.params["n_agents"])):
            self.start_agent(i)

    def records(self) -> list[dict[str, Any]]:
        return read_jsonl(self.log_path)

    def ticks(self) -> list[dict[str, Any]]:
        return ticks(self.records())

    def last_t(self) -> int:
        tk = self.ticks()
        return int(tk[-1]["t"]) if tk else -1

    def wait_tick(self, t: int, timeout: float) -> None:
        """Until tick `t` is logged; fails at once if the world exits first."""
        self.procs.wait_for("world", lambda: self.last_t() >= t, timeout, f"tick {t}")

    def wait_end(self, timeout: float) -> dict[str, Any]:
        code = self.procs.wait("world", timeout)
        assert code == 0, f"world exited {code}: {self.procs.log('world')}"
        self.procs.wait("monitor", 5)
        return dict(json.loads(self.summary_path.read_text()))


@pytest.fixture
def make_swarm(procs: Procs, swarm: str, router: Router) -> Callable[[dict[str, Any]], Swarm]:
    def make(params: dict[str, Any]) -> Swarm:
        return Swarm(procs, swarm, router.endpoint, params)

    return make
