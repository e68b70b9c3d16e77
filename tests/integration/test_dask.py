"""Sweeps and the reproduction on a real Dask cluster on loopback.

A real `dask scheduler` and two `dask worker` processes (one thread each,
no nanny, no dashboard, free ports on 127.0.0.1) are started as
subprocesses, and a few tests add a worker of their own; each pid is
recorded and ended when the tests end, pass or fail (SIGTERM, then SIGKILL:
only those pids). Checked: a sweep and a small reproduction give the same
runs, seeds and results as locally; a resumed file is finished without
redoing its runs; a worker SIGKILLed mid-run loses nothing; Ctrl-C leaves
nothing running on the cluster; an unreachable or malformed address, and
workers with other zswarm code, are refused before anything runs. The
cluster tests skip when Dask is not installed; the test that local runs
need no Dask always runs.
"""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from zswarm import cli
from zswarm.params import ParamError, Params
from zswarm.repro import command, plots
from zswarm.sim import executors, sweep
from zswarm.testing import free_port

from .conftest import terminate

SAME = ("params", "seed", "xi", "theta", "covered", "engaged", "numerics", "point", "replicate")
SWEEP = ["--grid", "k=2,4", "--grid", "policy=evasive,nonevasive", "--seeds", "2",
         "--steps", "400", "--agents", "10", "--quiet"]  # fmt: skip
SWEEP_RUNS = 8
# runs long enough to be caught in the middle (a fraction of a second each),
# in six blocks of the multi-run engine (8 runs a block, one task each), so
# that every one of three workers gets some
LONG = ["--grid", "k=2:9", "--seeds", "6", "--steps", "60000", "--agents", "30", "--quiet"]
LONG_RUNS = 48


def lines(path: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in path.read_text().splitlines()]


def by_seed(records: list[dict[str, Any]]) -> dict[int, dict[str, Any]]:
    """Each run's identity and results, without its wall times."""
    return {r["seed"]: {k: r[k] for k in SAME} for r in records}


class Cluster:
    """A scheduler and its workers as subprocesses of this test run."""

    def __init__(self, workdir: Path) -> None:
        self.dir = workdir
        self.procs: list[subprocess.Popen[bytes]] = []
        self.address = f"tcp://127.0.0.1:{free_port()}"
        self.workers: list[subprocess.Popen[bytes]] = []

    def _start(self, name: str, args: list[str]) -> subprocess.Popen[bytes]:
        with (self.dir / f"{name}.log").open("ab") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "dask", *args],
                stdout=log,
                stderr=subprocess.STDOUT,
                cwd=self.dir,
                start_new_session=True,
            )
        self.procs.append(proc)
        return proc

    def start(self, workers: int, *extra: str) -> None:
        """The scheduler, then `workers` workers (with `extra` flags); returns when all have joined."""
        pytest.importorskip("distributed", reason="Dask is not installed (pip install -e '.[cluster]')")
        self.start_scheduler()
        for _ in range(workers):
            self.start_worker(*extra)
        self.wait_workers(workers)

    def start_scheduler(self) -> None:
        port = self.address.rsplit(":", 1)[1]
        self._start("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"])
        end = time.monotonic() + 60
        while time.monotonic() < end:
            try:
                socket.create_connection(("127.0.0.1", int(port)), timeout=1).close()
                return
            except OSError:
                time.sleep(0.1)
        raise AssertionError(f"the scheduler did not start: {self.log('scheduler')}")

    def start_worker(self, *extra: str) -> subprocess.Popen[bytes]:
        name = f"worker{len(self.workers)}"
        proc = self._start(
            name,
            ["worker", self.address, "--nthreads", "1", "--nworkers", "1", "--no-nanny", "--no-dashboard",
             "--host", "127.0.0.1", "--worker-port", str(free_port()), "--name", name,
             "--local-directory", str(self.dir / name), "--death-timeout", "60", *extra],
        )  # fmt: skip
        self.workers.append(proc)
        return proc

    def wait_workers(self, n: int) -> None:
        from distributed import Client

        with Client(self.address, timeout=60, set_as_default=False) as client:
            client.wait_for_workers(n, timeout=90)

    def log(self, name: str) -> str:
        path = self.dir / f"{name}.log"
        return path.read_text(errors="replace")[-3000:] if path.exists() else ""

    def stop(self) -> None:
        """Workers first (a worker whose scheduler is gone waits to reconnect), then the scheduler."""
        for group in (self.procs[1:], self.procs[:1]):
            terminate(group, 5.0)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    c = Cluster(tmp_path_factory.mktemp("dask"))
    try:
        c.start(2)
        yield c
    finally:
        c.stop()


@pytest.fixture(scope="module")
def local(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local") / "runs.jsonl"
    assert cli.main(["sweep", *SWEEP, "--workers", "1", "--out", str(out)]) == 0
    return out


@pytest.mark.integration
def test_a_sweep_on_dask_equals_the_local_one_with_distinct_recorded_seeds(
    cluster: Cluster, local: Path, tmp_path: Path
) -> None:
    out = tmp_path / "runs.jsonl"
    assert cli.main(["sweep", *SWEEP, "--dask", cluster.address, "--out", str(out)]) == 0
    got, want = lines(out), lines(local)
    assert len(got) == SWEEP_RUNS
    assert by_seed(got) == by_seed(want)
    base = Params(steps=400, n_agents=10, k=2)
    planned = sweep.expand(base, [("k", [2, 4]), ("policy", ["evasive", "nonevasive"])], seeds=2)
    assert sorted(r["seed"] for r in got) == sorted(r.params.seed for r in planned)
    assert len({r["seed"] for r in got}) == SWEEP_RUNS


@pytest.mark.integration
def test_a_resumed_sweep_runs_only_the_rest_on_dask(
    cluster: Cluster, local: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "runs.jsonl"
    kept = local.read_text().splitlines(keepends=True)
    # three runs finished, and a fourth line cut short by the interruption
    out.write_text("".join(kept[:3]) + kept[3][: len(kept[3]) // 2])
    assert cli.main(["sweep", *SWEEP[:-1], "--dask", cluster.address, "--out", str(out)]) == 0
    assert f"resuming: 3 of {SWEEP_RUNS} runs" in capsys.readouterr().err
    text = out.read_text()
    assert text.startswith("".join(kept[:3]))  # the saved runs are kept as they were, not redone
    got = lines(out)
    assert len(got) == SWEEP_RUNS and len({r["seed"] for r in got}) == SWEEP_RUNS
    assert by_seed(got) == by_seed(lines(local))


@pytest.mark.integration
def test_a_worker_killed_mid_run_loses_nothing(cluster: Cluster, tmp_path: Path) -> None:
    from distributed import Client

    extra = cluster.start_worker()  # the one to kill; the module's two go on
    cluster.wait_workers(3)
    out = tmp_path / "runs.jsonl"
    sweeper = start_sweep(out, cluster.address)
    try:
        with Client(cluster.address, timeout=30, set_as_default=False) as client:
            victim = next(w for w, i in client.scheduler_info()["workers"].items() if i["name"] == "worker2")
            end = time.monotonic() + 120
            while not client.processing(victim)[victim] and time.monotonic() < end:
                time.sleep(0.05)
            assert client.processing(victim)[victim], "the extra worker never got a run"
            before = out.read_text() if out.exists() else ""
            extra.kill()  # SIGKILL: no goodbye to the scheduler
            extra.wait(10)
        _, err = sweeper.communicate(timeout=240)
    finally:
        if sweeper.poll() is None:
            sweeper.kill()
            sweeper.wait()
    assert sweeper.returncode == 0, err.decode()
    assert re.search(r"Remove worker addr: \S+ name: worker2", cluster.log("scheduler"))
    text = out.read_text()
    assert text.startswith(before) and text.endswith("\n")  # nothing lost, no partial line
    got = lines(out)
    assert len(got) == LONG_RUNS and len({r["seed"] for r in got}) == LONG_RUNS
    here = tmp_path / "local.jsonl"
    assert cli.main(["sweep", *LONG, "--out", str(here), "--workers", "1"]) == 0
    assert by_seed(got) == by_seed(lines(here))  # the rerun runs gave the same results


def start_sweep(out: Path, address: str, grid: list[str] = LONG) -> subprocess.Popen[bytes]:
    """`zswarm sweep GRID --dask address` as a user runs it; the caller ends it."""
    cmd = [sys.executable, "-m", "zswarm.cli", "sweep", *grid, "--out", str(out), "--dask", address]
    return subprocess.Popen(cmd, stderr=subprocess.PIPE)


@pytest.mark.integration
@pytest.mark.slow  # the slow set's; the default run keeps test_repro_interrupt's local Ctrl-C
def test_ctrl_c_stops_the_cluster_too_and_the_same_command_resumes(cluster: Cluster, tmp_path: Path) -> None:
    from distributed import Client

    out = tmp_path / "runs.jsonl"
    # 72 runs in nine blocks of eight on two workers, a block a second or
    # more: blocks left to run when the signal comes after the first results,
    # even if a loaded machine delays this test's look at the file.
    many = ["--grid", "k=2:25", "--seeds", "3", *LONG[4:]]
    sweeper = start_sweep(out, cluster.address, many)
    try:
        end = time.monotonic() + 120
        while (not out.exists() or out.read_text().count("\n") < 2) and time.monotonic() < end:
            time.sleep(0.05)
        at_signal = out.read_text().count("\n") if out.exists() else 0
        sweeper.send_signal(signal.SIGINT)
        _, err = sweeper.communicate(timeout=60)
    finally:
        if sweeper.poll() is None:
            sweeper.kill()
            sweeper.wait()
    seen = f"{at_signal} runs saved when the signal was sent, {len(lines(out))} at the end: {err.decode()}"
    assert sweeper.returncode == 130, seen
    before = out.read_text()
    assert 2 <= len(lines(out)) < 72

    def queued(dask_scheduler: Any) -> int:
        return len(dask_scheduler.tasks)

    with Client(cluster.address, timeout=30, set_as_default=False) as client:
        end = time.monotonic() + 30
        while client.run_on_scheduler(queued) and time.monotonic() < end:
            time.sleep(0.1)
        assert client.run_on_scheduler(queued) == 0  # the interrupted sweep's runs are dropped
    again = subprocess.run(
        [sys.executable, "-m", "zswarm.cli", "sweep", *many, "--out", str(out), "--dask", cluster.address],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert out.read_text().startswith(before)  # the saved runs kept, not run again
    assert len({r["seed"] for r in lines(out)}) == len(lines(out)) == 72


@pytest.mark.integration
def test_an_unreachable_scheduler_fails_at_once_naming_the_address(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("distributed", reason="Dask is not installed (pip install -e '.[cluster]')")
    # Far longer than the test allows: a refused port must not wait for it.
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 120.0)
    out = tmp_path / "runs.jsonl"
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    start = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "zswarm.cli", "sweep", *SWEEP, "--dask", address, "--out", str(out)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert time.monotonic() - start < 30
    assert done.returncode == 2
    assert f"cannot reach the Dask scheduler at {address}" in done.stderr
    assert "Traceback" not in done.stderr
    assert not out.exists()  # nothing ran
    with pytest.raises(ParamError, match="not a scheduler address"):
        executors.connect("no-port-here")


@pytest.mark.integration
def test_workers_with_other_code_are_refused_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    preload = tmp_path / "other_zswarm.py"  # a worker whose zswarm says another version
    preload.write_text('import zswarm.version\n\nzswarm.version.__version__ = "0.0.0+other"\n')
    c = Cluster(tmp_path)
    try:
        c.start(1, "--preload", str(preload))
        out = tmp_path / "runs.jsonl"
        with pytest.raises(SystemExit) as exc:
            cli.main(["sweep", *SWEEP, "--dask", c.address, "--out", str(out)])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert "zswarm 0.0.0+other" in err and "install the same zswarm on every machine" in err
        assert not out.exists()
    finally:
        c.stop()


REPRO = ["--steps", "200", "--seeds", "1", "--ks", "2,4", "--speeds", "0.2", "--targets", "1", "--memories",
         "0", "--memories-mk", "0", "--robot-runs", "0", "--no-sensitivity", "--quiet"]  # fmt: skip


@pytest.mark.integration
def test_reproduce_on_dask_equals_the_local_one(
    cluster: Cluster, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(command, "code_state", lambda: ("git 0000000", False))
    monkeypatch.setattr(command, "calibrate", lambda: (1e-6, 2e-6))  # the estimate is not under test
    monkeypatch.setattr(plots, "available", lambda: False)
    here, there = tmp_path / "local", tmp_path / "dask"
    assert cli.main(["reproduce", *REPRO, "--workers", "1", "--out", str(here)]) == 0
    assert cli.main(["reproduce", *REPRO, "--dask", cluster.address, "--out", str(there)]) == 0
    got, want = lines(there / "runs.jsonl"), lines(here / "runs.jsonl")
    assert len(got) == len(want) >= 8
    assert by_seed(got) == by_seed(want)
    report = (there / "REPRODUCTION.md").read_text()
    assert f"simulations ran on the Dask cluster at {cluster.address}" in report


def test_local_sweeps_need_no_dask(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now fails
    out = tmp_path / "runs.jsonl"
    assert cli.main(["sweep", *SWEEP, "--workers", "1", "--out", str(out)]) == 0
    assert len(lines(out)) == SWEEP_RUNS
    with pytest.raises(ParamError, match=r"pip install -e '\.\[cluster\]'"):
        executors.connect("tcp://127.0.0.1:8786")
