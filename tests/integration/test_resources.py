"""Resources: up's OOM choice, and a full disk under the monitor's log and under every command that writes.

The full disk is a real one: a tmpfs of a few hundred KiB mounted for the
test (so only as root, where mount is allowed; skipped otherwise, as the
test says), filled by the run itself or beforehand. No write is faked:
ENOSPC comes from the kernel.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shlex
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from zswarm.launch import limits

from .conftest import Procs, free_port, read_jsonl, wait_for, zswarm_cmd

pytestmark = pytest.mark.integration


def oom_adj(pid: int) -> int:
    return int(Path(f"/proc/{pid}/oom_score_adj").read_text())


def test_up_raises_its_childrens_oom_score_agents_first_and_lowers_its_own_or_says_why_once(
    procs: Procs, swarm: str, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    argv = ["--agents", "3", "--k", "2", "--ticks", "100000", "--pace", "20", "--run-dir", str(run_dir),
            "--listen", f"tcp/127.0.0.1:{free_port()}", "--swarm", swarm, "--quiet",
            "--no-report"]  # fmt: skip
    up = procs.start("up", zswarm_cmd("up", *argv), stdout=True)
    table = wait_for(lambda: (run_dir / "processes.json").exists() and json.loads(
        (run_dir / "processes.json").read_text()), 60, "processes.json")  # fmt: skip
    scores = {p["name"]: oom_adj(p["pid"]) for p in table}
    up_score = oom_adj(up.pid)
    up.terminate()
    out, _ = up.communicate(timeout=30)
    text = out.decode()
    print(json.dumps({"up": up_score, **scores}))
    for name, score in scores.items():
        assert score == limits.OOM_SCORE_ADJ[limits.kind_of(name)], (name, scores)
    assert min(s for n, s in scores.items() if n.startswith("agent")) > max(
        s for n, s in scores.items() if not n.startswith("agent"))  # fmt: skip
    said = [line for line in text.splitlines() if "OOM score" in line]
    if up_score == limits.UP_OOM_SCORE_ADJ:
        assert said == [], text
    else:  # not permitted here (no CAP_SYS_RESOURCE): said once, and the run went on
        assert up_score == 0 and len(said) == 1 and "CAP_SYS_RESOURCE" in said[0], text


@contextlib.contextmanager
def small_disk(tmp_path: Path, kib: int) -> Iterator[Path]:
    if os.geteuid() != 0:
        pytest.skip("a full disk is a tmpfs mounted for the test: needs root")
    where = tmp_path / "disk"
    where.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kib}k", "tmpfs", str(where)],
                          capture_output=True, text=True)  # fmt: skip
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def fill(disk: Path) -> None:
    with contextlib.suppress(OSError), (disk / "filler").open("wb") as f:
        while True:
            f.write(bytes(4096))
            f.flush()


# The 256 KiB disk holds about 1400 ticks of log (with the run's other files):
# the run goes on for hundreds of ticks after its log stops (asserted below,
# with up's done: line).
TICKS = 2000


def test_a_full_log_disk_stops_the_log_not_the_swarm(procs: Procs, swarm: str, tmp_path: Path) -> None:
    with small_disk(tmp_path, 256) as disk:
        run_dir = disk / "run"
        argv = ["--agents", "3", "--k", "2", "--ticks", str(TICKS), "--run-dir", str(run_dir),
                "--listen", f"tcp/127.0.0.1:{free_port()}", "--swarm", swarm, "--quiet",
                "--restart-agents", "on-failure"]  # fmt: skip
        began = time.monotonic()
        up = procs.start("up", zswarm_cmd("up", *argv), stdout=True)
        out, _ = up.communicate(timeout=300)
        seconds = time.monotonic() - began
        text = out.decode()
        records = read_jsonl(run_dir / "monitor.jsonl")
        raw = (run_dir / "monitor.jsonl").read_bytes()
        logs = {p.name: p.read_text(errors="replace") for p in run_dir.glob("*.log")}
    ticks = [r for r in records if "event" not in r]
    print(json.dumps({"logged": len(ticks), "of": TICKS, "seconds": round(seconds, 1), "up": text[-600:]}))
    assert up.returncode == 0, text
    full = [line for line in text.splitlines() if "cannot write its log" in line]
    assert len(full) == 1 and full[0].startswith("zswarm up: error: "), text  # said once, by up
    assert "done:" in text, text
    assert 0 < len(ticks) <= TICKS - 200, len(ticks)  # the log stopped mid-run, the run went on...
    assert raw.endswith(b"\n") and len(records) == raw.count(b"\n")  # ...at a whole record
    assert [r["t"] for r in ticks] == list(range(len(ticks)))
    stopped = re.search(r"stopped writing it at tick (\d+) ", full[0])
    assert stopped and int(stopped[1]) > ticks[-1]["t"], full  # a tick by number, one it did not write
    assert "process_restart" not in text and "process_exit" not in text, text  # nobody died of it
    for name, log in logs.items():
        assert "Traceback" not in log, (name, log)


@pytest.mark.parametrize("line", [
    "sim --agents 5 --k 2 --steps 200 --trace {disk}/trace.jsonl",
    "sim --agents 5 --k 2 --steps 200 --trace {disk}/trace.npz",
    "sweep --agents 5 --k 2 --steps 30 --seeds 2 --workers 1 --quiet --out {disk}/sweep.jsonl",
    "acl --agents 3 --out {disk}/acl",
    "acl --agents 3 --tls --out {disk}/acl",
    "report {run} --out {disk}/timeline.png",
    "up --agents 3 --k 2 --ticks 50 --run-dir {disk}/run --quiet",
])  # fmt: skip
def test_every_command_that_writes_says_a_full_disk_in_one_error_line(tmp_path: Path, line: str) -> None:
    run = tmp_path / "done"  # a run to report on, made where there is room
    run.mkdir()
    tick = {"t": 0, "wall": 1.0, "coverage": [1], "xi": 1.0, "theta": 0.0, "alive": 1, "engaged": 0,
            "duration_ms": 1.0, "late": [], "mode": "lockstep"}  # fmt: skip
    (run / "monitor.jsonl").write_text(json.dumps({"event": "start"}) + "\n" + json.dumps(tick) + "\n")
    with small_disk(tmp_path, 64) as disk:
        fill(disk)
        args = line.format(disk=disk, run=run).split()
        done = subprocess.run(zswarm_cmd(*args), capture_output=True, text=True, timeout=120)
    err = done.stderr.strip().splitlines()
    command = args[0]
    assert done.returncode == 1, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr, done.stderr
    assert len(err) == 1 and err[0].startswith(f"zswarm {command}: error: "), done.stderr
    assert "no space left on the device" in err[0], err


def test_ups_end_of_run_report_is_bounded_in_time(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from zswarm.launch.session import bounded_report

    run = tmp_path / "run"
    run.mkdir()
    with (run / "monitor.jsonl").open("w") as f:  # a log that takes its report longer than the bound
        f.write(json.dumps({"event": "start"}) + "\n")
        for t in range(20_000):
            tick = {"t": t, "wall": 1.0 + t, "coverage": [1], "xi": 1.0, "theta": 0.0, "alive": 1,
                    "engaged": 0, "duration_ms": 1.0, "late": [], "mode": "lockstep"}  # fmt: skip
            f.write(json.dumps(tick) + "\n")
    bounded_report(run, "always", limit_s=0.05)
    out = capsys.readouterr().out
    assert "zswarm up: no report: not done in 0.05 s; zswarm report" in out, out


PIDS = Path("/sys/fs/cgroup/pids")  # cgroup v1's pids controller (v2: the unified tree's pids.max)


@contextlib.contextmanager
def pid_limit(tmp_path: Path, limit: int) -> Iterator[Path]:
    """A cgroup whose tasks (processes and threads) are at most `limit`; root only."""
    unified = Path("/sys/fs/cgroup")
    base = PIDS if PIDS.is_dir() else unified
    if os.geteuid() != 0 or not (base / "cgroup.procs").exists():
        pytest.skip("a process limit is a pids cgroup made for the test: needs root and cgroups")
    group = base / f"zswarm-test-{os.getpid()}-{tmp_path.name}"
    try:
        group.mkdir()
        (group / "pids.max").write_text(f"{limit}\n")
    except OSError as exc:
        pytest.skip(f"cannot make a pids cgroup here: {exc}")
    try:
        yield group
    finally:
        end = time.monotonic() + 30
        while time.monotonic() < end and (group / "cgroup.procs").read_text().strip():
            time.sleep(0.2)
        with contextlib.suppress(OSError):
            group.rmdir()


def test_a_swarm_at_the_process_limit_is_an_error_naming_the_process_and_the_limit(
    procs: Procs, swarm: str, tmp_path: Path
) -> None:
    # 8 agents of 3 threads each, beside the router (9), the world (6), the
    # hub, the monitor and up: about 50 tasks when all run, more at start-up.
    with pid_limit(tmp_path, 40) as group:
        argv = ["--agents", "8", "--k", "2", "--ticks", "200", "--run-dir", str(tmp_path / "run"),
                "--listen", f"tcp/127.0.0.1:{free_port()}", "--swarm", swarm, "--quiet",
                "--no-report"]  # fmt: skip
        procs_file = shlex.quote(str(group / "cgroup.procs"))
        inside = f"echo $$ > {procs_file} && exec {shlex.join(zswarm_cmd('up', *argv))}"
        began = time.monotonic()
        up = procs.start("up", ["sh", "-c", inside], stdout=True)
        out, _ = up.communicate(timeout=200)
        seconds = time.monotonic() - began
    text = out.decode()
    errors = [line for line in text.splitlines() if line.startswith("zswarm up: error: ")]
    print(json.dumps({"seconds": round(seconds, 1), "errors": errors}))
    assert up.returncode == 1, text
    # Which process meets the limit first is a race (an agent, or the world
    # starting its threads); the one error names it, and the limits.
    assert len(errors) == 1 and "limit of processes or threads" in errors[0], text
    assert re.search(r"\b(agent[ /]?\d+|world|hub|monitor) could not|cannot start \w", errors[0]), text
    assert "pids" in errors[0] or "ulimit -u" in errors[0], text
