#!/usr/bin/env python
"""Benchmark of the distributed runtime; not a test.

Runs `zswarm up` (embedded router on a free loopback port) and measures:

* lockstep ticks/s for N = 10, 25, 50 agent processes through the hub (the
  default of `zswarm up`), and N = 50 without it (world run time, from its
  summary: start-up excluded), with the median and p99 tick duration;
* the late-tick percentage in real-time mode at 10 Hz and 20 Hz with N = 50;
* the resident memory (VmRSS) of agent processes, sampled mid-run;
* the CPU time per tick of each kind of process (agents, world, hub, router,
  monitor), which says where a tick's cost goes;
* with --ceiling, two bare Zenoh ceilings, no strategy and no validation:
  N Python processes that only exchange one small message each per round,
  all to all (the N^2 deliveries of a tick read directly), and the hub
  pattern of a tick (coordinator -> each peer -> hub -> all peers ->
  coordinator), read the way zswarm's processes read.

Goals on the 2-core machine: >= 50 lockstep ticks/s at N = 50, and 10 Hz
real-time with < 1 % late ticks at N = 50. Timings on a shared machine are
noisy, so beside each run are three gauges of the machine: the 1-minute
load average before it, 'ref us' just before it (one agent decision, N = 50
and k = 20, in a warm loop in this process: the interpreter's speed on warm
caches) and 'steal %' during it (the share of the machine's CPU time the
hypervisor gave to other guests, from /proc/stat). The CPU time of one
agent's tick, the same work in every run, is the figure that says how fast
the machine ran the swarm.

    python tools/bench_net.py             # the full table (a few minutes)
    python tools/bench_net.py --quick     # fewer ticks
    python tools/bench_net.py --repeat 3  # the goal rows 3 times, with their spread
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import benchlog

from zswarm.core import one_agent
from zswarm.core.state import NONE
from zswarm.params import Params


def machine_jiffies() -> tuple[int, int]:
    """(stolen, all) CPU time of the whole machine so far, in clock ticks
    (/proc/stat): time the hypervisor gave to other guests shows as stolen."""
    fields = [int(f) for f in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return fields[7], sum(fields[:8])  # user nice system idle iowait irq softirq steal


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process so far (Linux /proc)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def last_tick(log: Path) -> int:
    """The newest tick in a monitor log (-1 before the first)."""
    try:
        with log.open("rb") as f:
            f.seek(max(0, log.stat().st_size - 4096))
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return -1
    for line in reversed(lines[1:] or lines):
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("t"), int):  # an event's t may be null
            return int(rec["t"])
    return -1


def group(name: str) -> str:
    return "agents" if name.startswith("agent") else name


def reference_us() -> float:
    """The machine's speed now: microseconds per agent decision in a warm
    loop (`one_agent.decide_one`, 50 candidates, k = 20; the best of five
    batches of 0.1 s, since a shared machine only ever slows a batch)."""
    params = Params(n_agents=50, k=20)
    ids = list(range(50))
    rows = [float(v) for i in ids for v in ((7 * i) % 50 * 0.5, (11 * i) % 50 * 0.5, 12.5, 12.5)]
    share_t = [i % 7 - 3 for i in ids]  # stamps -3..3: valid early in a batch, expired later
    row = one_agent.Row(id=3, x=(rows[12], rows[13]), v=(0.05, -0.05), a_r=2.0, p_self=(0.0, 0.0),
                        t_self=NONE, p_att=(0.0, 0.0), t_att=NONE, tracking=False)  # fmt: skip
    best = float("inf")
    for _ in range(5):
        count, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < 0.1:
            for t in range(100):
                one_agent.decide_one(row, ids, rows, share_t, t, params)
            count += 100
        best = min(best, 1e6 * elapsed / count)
    return best


START_TIMEOUT = 600  # seconds `up` waits for the agents of a run of more than 50


def run_up(
    n: int, ticks: int, flags: list[str], workdir: Path, name: str, code: Path | None = None
) -> dict[str, Any]:
    """One `zswarm up` run; `code` runs another checkout's zswarm instead of this one."""
    run_dir = workdir / f"{name.replace(' ', '_')}-{len(list(workdir.iterdir()))}"
    k = min(20, n - 1)
    swarm = f"bench{os.getpid()}-{len(list(workdir.iterdir()))}"
    # 200 agents importing and opening sessions at once on a loaded 2-core machine can take
    # longer than up's default wait for them; a world that starts without them ticks nothing.
    start = ["--start-timeout", str(START_TIMEOUT)] if n > 50 else []
    argv = [sys.executable, "-m", "zswarm.cli", "up", "--agents", str(n), "--k", str(k),
            "--ticks", str(ticks), *flags, *start, "--run-dir", str(run_dir), "--quiet",
            "--swarm", swarm]  # fmt: skip
    load, ref = os.getloadavg()[0], reference_us()
    env = dict(os.environ)
    if code is not None:
        env["PYTHONPATH"] = str(code)
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
        env=env, cwd=code,
    )  # fmt: skip
    rss: list[float] = []
    # CPU per tick of each kind of process, between 20 % and 80 % of the run.
    marks: list[tuple[int, dict[str, float], tuple[int, int]]] = []
    try:
        table = run_dir / "processes.json"
        log = run_dir / "monitor.jsonl"
        while proc.poll() is None:
            time.sleep(0.2)
            if not table.exists():
                continue
            t = last_tick(log)
            if len(marks) < 2 and t >= ticks * (0.2 if not marks else 0.8):
                pids = {p["name"]: p["pid"] for p in json.loads(table.read_text())}
                cpu: dict[str, float] = {}
                for pname, pid in pids.items():
                    c = cpu_seconds(pid)
                    if c is not None:
                        cpu[group(pname)] = cpu.get(group(pname), 0.0) + c
                marks.append((t, cpu, machine_jiffies()))
                # Memory once every agent has exchanged full-size messages.
                rss = [r for r in (rss_mib(pid) for pn, pid in pids.items() if pn.startswith("agent")) if r]
        out = proc.communicate()[0].decode()
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.wait(10)
    if proc.returncode != 0:
        raise SystemExit(f"{name}: zswarm up failed:\n{out}")
    summary = json.loads((run_dir / "summary.json").read_text())
    durations = sorted(
        r["duration_ms"]
        for r in map(json.loads, (run_dir / "monitor.jsonl").read_text().splitlines())
        if "t" in r and "event" not in r
    )
    if not durations:  # a world that started without its agents (they were late) logs no tick
        raise SystemExit(f"{name}: the monitor logged no tick (did the agents start in time?):\n{out}")
    cpu_ms: dict[str, float] = {}
    steal = float("nan")
    if len(marks) == 2 and marks[1][0] > marks[0][0]:
        (t0, a, (s0, j0)), (t1, b, (s1, j1)) = marks
        cpu_ms = {g: 1000 * (b[g] - a[g]) / (t1 - t0) for g in b if g in a}
        steal = 100.0 * (s1 - s0) / max(j1 - j0, 1)
    return {
        "name": name,
        "n": n,
        "ticks": summary["ticks"],
        "seconds": summary["seconds"],
        "rate": summary["ticks"] / summary["seconds"],
        "late_pct": summary["late_pct"],
        "stretched_pct": 100.0 * summary.get("stretched_ticks", 0) / max(summary["ticks"], 1),
        "median_ms": statistics.median(durations),
        "p99_ms": durations[min(len(durations) - 1, int(0.99 * len(durations)))],
        "rss_mib": statistics.median(rss) if rss else float("nan"),
        "load": load,
        "ref_us": ref,
        "steal_pct": steal,
        "cpu_ms": cpu_ms,
    }


# One peer of the ceiling measurement: on "go r" publish one message; once
# the other N-1 messages of round r arrived, report "done r".
PEER = r"""
import json, queue, struct, sys, zenoh
ep, i, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("connect/endpoints", json.dumps([ep]))
c.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(c)
try:
    q, counts = queue.SimpleQueue(), {}
    def on_state(smp):
        r = struct.unpack("<q", smp.payload.to_bytes()[:8])[0]
        counts[r] = counts.get(r, 0) + 1
        if counts[r] == n - 1:
            q.put(r)
    def on_go(smp):
        q.put(-2 - struct.unpack("<q", smp.payload.to_bytes())[0])
    held = [s.declare_subscriber("ceil/go", on_go),
            s.declare_subscriber("ceil/st/*", on_state, allowed_origin=zenoh.Locality.REMOTE)]
    bc = zenoh.CongestionControl.BLOCK
    st = s.declare_publisher(f"ceil/st/{i}", congestion_control=bc)
    done = s.declare_publisher(f"ceil/done/{i}", congestion_control=bc)
    held.append(s.liveliness().declare_token(f"ceil/alive/{i}"))
    while (r := q.get()) != -1:
        if r <= -2:
            st.put(struct.pack("<q", -2 - r) + bytes(90))
        else:
            counts.pop(r, None)
            done.put(struct.pack("<q", r))
finally:
    s.close()
"""


def loopback_router() -> tuple[Any, str]:
    """A router session in this process on a free loopback port, and its endpoint."""
    import socket

    import zenoh

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        ep = f"tcp/127.0.0.1:{sock.getsockname()[1]}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([ep]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf), ep


def ceiling(n: int, rounds: int) -> float:
    """All-to-all rounds/s of N bare Zenoh processes (see PEER)."""
    import queue
    import struct

    import zenoh

    session, ep = loopback_router()
    procs: list[subprocess.Popen[bytes]] = []
    try:
        q: queue.SimpleQueue[tuple[str, int]] = queue.SimpleQueue()
        held = [
            session.liveliness().declare_subscriber(
                "ceil/alive/*", lambda smp: q.put(("alive", 0)), history=True
            ),
            session.declare_subscriber(
                "ceil/done/*", lambda smp: q.put(("done", struct.unpack("<q", smp.payload.to_bytes())[0]))
            ),
        ]
        go = session.declare_publisher("ceil/go", congestion_control=zenoh.CongestionControl.BLOCK)
        procs = [subprocess.Popen([sys.executable, "-c", PEER, ep, str(i), str(n)]) for i in range(n)]
        alive = 0
        while alive < n:
            alive += q.get(timeout=60)[0] == "alive"
        time.sleep(1.0)
        began = time.monotonic()
        for r in range(rounds):
            go.put(struct.pack("<q", r))
            done = 0
            while done < n:
                kind, v = q.get(timeout=30)
                done += kind == "done" and v == r
        rate = rounds / (time.monotonic() - began)
        go.put(struct.pack("<q", -1))  # -2 - (-1) = -1: the peers' stop
        del held
        return rate
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)
        session.close()


# The hub pattern of a lockstep tick with nothing else: a coordinator sends
# each peer one message ("Obs"), each peer answers the hub ("State"), the hub
# sends one message to all once it has N ("Bundle"), each peer then answers
# the coordinator ("Cmd"). Peers and hub answer in direct callbacks on
# Zenoh's one worker thread (`zenoh_transport.direct`), as zswarm's processes do.
HUB_PATTERN = r"""
import os, struct, sys, json, threading
os.environ.setdefault("ZENOH_RUNTIME", sys.argv[4])
import zenoh
from zswarm.net.zenoh_transport import direct
role, ep, arg = sys.argv[1], sys.argv[2], int(sys.argv[3])
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("connect/endpoints", json.dumps([ep]))
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("transport/shared_memory/enabled", "false")
s = zenoh.open(c)
B = dict(congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.INTERACTIVE_HIGH)
rnd = lambda smp: struct.unpack("<q", smp.payload.to_bytes()[:8])[0]
stop = threading.Event()
def fail(exc):
    print(repr(exc), file=sys.stderr)
    stop.set()
def guarded(fn):
    def call(smp):
        try:
            fn(smp)
        except BaseException as exc:
            fail(exc)
    return direct(call)
try:
    if role == "peer":
        st, cmd = s.declare_publisher(f"hp/st/{arg}", **B), s.declare_publisher(f"hp/cmd/{arg}", **B)
        def on_obs(smp):
            r = rnd(smp)
            if r < 0:
                stop.set()
            else:
                st.put(struct.pack("<q", r) + bytes(100))
        def on_bundle(smp):
            cmd.put(struct.pack("<q", rnd(smp)) + bytes(40))
        held = [s.declare_subscriber(f"hp/obs/{arg}", guarded(on_obs)),
                s.declare_subscriber("hp/bundle", guarded(on_bundle))]
        tok = s.liveliness().declare_token(f"hp/alive/{arg}")
    else:
        pub = s.declare_publisher("hp/bundle", **B)
        got = {}
        def on_state(smp):
            r = rnd(smp)
            if r < 0:
                stop.set()
                return
            got[r] = got.get(r, 0) + 1
            if got[r] == arg:
                pub.put(struct.pack("<q", r) + bytes(88 * arg))
                del got[r]
        held = [s.declare_subscriber("hp/st/*", guarded(on_state))]
        tok = s.liveliness().declare_token("hp/alive/hub")
    stop.wait()
finally:
    s.close()
"""


def hub_ceiling(n: int, rounds: int) -> float:
    """Rounds/s of the bare hub pattern (see HUB_PATTERN) with N peers."""
    import struct

    import zenoh

    from zswarm.net.zconfig import ONE_THREAD_RUNTIME

    session, ep = loopback_router()
    procs: list[subprocess.Popen[bytes]] = []
    block: dict[str, Any] = {"congestion_control": zenoh.CongestionControl.BLOCK,
                             "priority": zenoh.Priority.INTERACTIVE_HIGH}  # fmt: skip
    try:
        alive = session.liveliness().declare_subscriber("hp/alive/*", zenoh.handlers.FifoChannel(4 * n))
        cmds = session.declare_subscriber("hp/cmd/*", zenoh.handlers.RingChannel(4 * n + 16))
        obs = [session.declare_publisher(f"hp/obs/{i}", **block) for i in range(n)]
        hub = session.declare_publisher("hp/st/stop", **block)
        launch = [sys.executable, "-c", HUB_PATTERN]
        procs = [subprocess.Popen([*launch, "hub", ep, str(n), ONE_THREAD_RUNTIME])]
        procs += [subprocess.Popen([*launch, "peer", ep, str(i), ONE_THREAD_RUNTIME]) for i in range(n)]
        for _ in range(n + 1):
            alive.recv()
        time.sleep(1.0)
        began = time.monotonic()
        for r in range(rounds):
            for pub in obs:
                pub.put(struct.pack("<q", r) + bytes(80))
            done = 0
            while done < n:
                done += struct.unpack("<q", cmds.recv().payload.to_bytes()[:8])[0] == r
        rate = rounds / (time.monotonic() - began)
        for pub in obs:
            pub.put(struct.pack("<q", -1))
        hub.put(struct.pack("<q", -1))
        return rate
    finally:
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.terminate()
                p.wait(5)
        session.close()


GOAL_ROWS = ("lockstep N=50", "real-time 10 Hz N=50")
LARGE_GOAL_ROWS = ("lockstep N=200", "real-time 10 Hz N=200")  # with --large

NOTES = """Goals on the 2-core machine: at least 50 lockstep ticks/s at N = 50, and under 1 % late
ticks in real time at 10 Hz with N = 50; further: 150 lockstep ticks/s at N = 50, 20 at N = 200,
10 Hz at N = 200 with under 1 % late ticks, and half the CPU per agent tick of the code before it
(the rows against another checkout, run in turn with this one's; CHECKOUT in the command, named
by its commit in the goal rows). *median ms* and *p99 ms*: tick durations (in real time, the
period). *stretched %*: real-time ticks that closed off the schedule. *load*: the 1-minute load
average before the run; *ref us*: one agent decision in a warm loop just before it; *steal %*: CPU
time the hypervisor gave to other guests during it. *per agent*: CPU ms of one agent's tick, the
same work in every run. docs/performance.md explains each figure."""


def per_agent_ms(row: dict[str, Any]) -> float:
    """CPU per tick of one agent process, on average (ms)."""
    agents = row["cpu_ms"].get("agents")
    return float("nan") if agents is None else agents / row["n"]


def markdown(rows: list[dict[str, Any]]) -> str:
    """The run table and the CPU table, as markdown for results/bench/net.md."""
    groups = ("agents", "world", "hub", "router", "monitor")
    head = ["run", "ticks", "ticks/s", "late %", "stretched %", "median ms", "p99 ms", "agent RSS MiB",
            "load", "ref us"]  # fmt: skip
    runs = [head] + [
        [r["name"], r["ticks"], f"{r['rate']:.1f}", f"{r['late_pct']:.2f}", f"{r['stretched_pct']:.2f}",
         f"{r['median_ms']:.2f}", f"{r['p99_ms']:.2f}", f"{r['rss_mib']:.1f}", f"{r['load']:.1f}",
         f"{r['ref_us']:.1f}"]
        for r in rows
    ]  # fmt: skip
    cpu = [["run", *groups, "per agent", "steal %"]] + [
        [r["name"], *(f"{r['cpu_ms'][g]:.2f}" if g in r["cpu_ms"] else "-" for g in groups),
         f"{per_agent_ms(r):.3f}", f"{r['steal_pct']:.2f}"]
        for r in rows
    ]  # fmt: skip
    return "\n\n".join([benchlog.markdown_table(runs), "CPU per tick (ms, all processes of a kind, "
                         "from 20 % to 80 % of each run):", benchlog.markdown_table(cpu)])  # fmt: skip


def checkout_label(path: Path) -> str:
    """The other checkout as the results name it: by its commit, never by
    its path on this machine."""
    try:
        head = subprocess.run(
            ["git", "-C", str(path), "rev-parse", "--short=12", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "the other checkout"
    dirty = subprocess.run(
        ["git", "-C", str(path), "status", "--porcelain"], capture_output=True, text=True
    ).stdout
    return f"commit {head}" + (" (with uncommitted changes)" if dirty.strip() else "")


def public_argv(argv: list[str]) -> list[str]:
    """The command line with --against's path replaced by CHECKOUT."""
    out = []
    for i, a in enumerate(argv):
        if i > 0 and argv[i - 1] == "--against":
            out.append("CHECKOUT")
        elif a.startswith("--against="):
            out.append("--against=CHECKOUT")
        else:
            out.append(a)
    return out


def spread(values: list[float]) -> str:
    v = [x for x in values if x == x]  # a run too short for its CPU marks gives NaN
    return f"{statistics.median(v):.4g} [{min(v):.4g} - {max(v):.4g}]" if v else "-"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer ticks per run")
    ap.add_argument("--only", choices=("lockstep", "realtime"), help="run one half")
    ap.add_argument("--ceiling", action="store_true", help="also measure the bare Zenoh all-to-all ceiling")
    ap.add_argument(
        "--repeat", type=int, default=1, metavar="R",
        help="run the goal rows (lockstep and 10 Hz at N=50; with --large N=200 too) R times, interleaved,"
        " and add their spread",
    )  # fmt: skip
    ap.add_argument(
        "--against", type=Path, metavar="CHECKOUT",
        help="also run the goal rows with another checkout, alternating with this one (before/after)",
    )  # fmt: skip
    ap.add_argument(
        "--large", action="store_true",
        help="add the N = 200 rows (lockstep, 5 Hz, 10 Hz); lockstep and 10 Hz are goal rows then",
    )  # fmt: skip
    ap.add_argument("--no-save", action="store_true", help="do not write results/bench/net.md and .json")
    args = ap.parse_args()
    if args.against is not None and not (args.against / "zswarm" / "cli.py").is_file():
        ap.error(f"--against {args.against}: not a zswarm checkout (no zswarm/cli.py)")
    if not 1 <= args.repeat <= 20:
        ap.error(f"--repeat={args.repeat} is not allowed: in [1, 20]")
    other = checkout_label(args.against) if args.against is not None else ""
    scale = 0.3 if args.quick else 1.0
    plan: list[tuple[int, int, list[str], str]] = []
    if args.only != "realtime":
        for n, ticks in ((10, 3000), (25, 1500), (50, 1000)):
            plan.append((n, max(100, int(ticks * scale)), ["--lockstep"], f"lockstep N={n}"))
        plan.append((50, max(50, int(150 * scale)), ["--lockstep", "--no-hub"], "lockstep N=50 no hub"))
    if args.only != "lockstep":
        for hz, ticks in ((10, 1200), (20, 1200)):
            plan.append((50, max(100, int(ticks * scale)), ["--rate", str(hz)], f"real-time {hz} Hz N=50"))
    if args.large:
        if args.only != "realtime":
            plan.append((200, max(50, int(300 * scale)), ["--lockstep"], "lockstep N=200"))
        if args.only != "lockstep":
            plan.append((200, max(50, int(600 * scale)), ["--rate", "5"], "real-time 5 Hz N=200"))
            plan.append((200, max(50, int(600 * scale)), ["--rate", "10"], "real-time 10 Hz N=200"))
    goal_names = GOAL_ROWS + (LARGE_GOAL_ROWS if args.large else ())
    goals = [row for row in plan if row[3] in goal_names]
    rows = []
    repeats: dict[str, list[dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory(prefix="zswarm-bench-") as tmp:
        for n, ticks, flags, name in plan:
            print(f"running {name} ({ticks} ticks)...", file=sys.stderr, flush=True)
            rows.append(run_up(n, ticks, flags, Path(tmp), name))
            repeats.setdefault(name, []).append(rows[-1])
        # Interleaved, so that a slow spell of a shared machine does not fall on one row only,
        # and with --against each goal row of the other checkout right after this one's.
        against: dict[str, list[dict[str, Any]]] = {}
        for k in range(args.repeat):
            for n, ticks, flags, name in goals:
                if k > 0:
                    print(f"running {name} ({ticks} ticks), repeat {k + 1}...", file=sys.stderr, flush=True)
                    repeats[name].append(run_up(n, ticks, flags, Path(tmp), name))
                if args.against is not None:
                    print(
                        f"running {name} with {args.against}, repeat {k + 1}...", file=sys.stderr, flush=True
                    )
                    against.setdefault(name, []).append(
                        run_up(n, ticks, flags, Path(tmp), name, args.against)
                    )
    print(f"\nzswarm distributed runtime on {os.cpu_count()} cores")
    head = (
        f"{'run':<24}{'ticks':>7}{'ticks/s':>9}{'late %':>8}{'stretched %':>13}{'median ms':>11}"
        f"{'p99 ms':>9}{'agent RSS MiB':>15}{'load':>6}{'ref us':>8}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['name']:<24}{r['ticks']:>7}{r['rate']:>9.1f}{r['late_pct']:>8.2f}{r['stretched_pct']:>13.2f}"
            f"{r['median_ms']:>11.2f}"
            f"{r['p99_ms']:>9.2f}{r['rss_mib']:>15.1f}{r['load']:>6.1f}{r['ref_us']:>8.1f}"
        )
    print("\nCPU per tick (ms, all processes of a kind, from 20 % to 80 % of each run)")
    groups = ("agents", "world", "hub", "router", "monitor")
    print(f"{'run':<24}" + "".join(f"{g:>9}" for g in groups) + f"{'per agent':>11}{'steal %':>9}")
    for r in rows:
        c = r["cpu_ms"]
        cells = "".join(f"{c[g]:>9.2f}" if g in c else f"{'-':>9}" for g in groups)
        print(f"{r['name']:<24}{cells}{per_agent_ms(r):>11.3f}{r['steal_pct']:>9.2f}")
    goal_table: list[list[object]] = [["goal row", "code", "figure", "median [min - max]", "one by one"]]
    if args.repeat > 1 or args.against is not None:
        print(f"\ngoal rows over {args.repeat} runs: median [min - max]")
        sides = [("this checkout", repeats)] + ([(other, against)] if args.against else [])
        for name in goal_names:
            for code, table in sides:
                runs = table.get(name, [])
                if not runs:
                    continue
                figures = {
                    "ticks/s": [r["rate"] for r in runs], "late %": [r["late_pct"] for r in runs],
                    "ms CPU per agent tick": [per_agent_ms(r) for r in runs],
                    "ref us": [r["ref_us"] for r in runs], "steal %": [r["steal_pct"] for r in runs],
                }  # fmt: skip
                print(f"{name} ({code})")
                for label, values in figures.items():
                    print(f"  {label:<22}{spread(values):>8}")
                    one_by_one = ", ".join(f"{v:.4g}" for v in values)
                    goal_table.append([name, code, label, spread(values), one_by_one])
    ceilings: list[list[object]] = [["N", "all to all", "hub pattern"]]
    if args.ceiling:
        print("\nbare Zenoh ceilings (no strategy, no validation), rounds/s")
        print(f"{'N':>5}{'all to all':>12}{'hub pattern':>13}")
        for n, rounds in ((10, 300), (25, 200), (50, 100)):
            a2a = ceiling(n, max(30, int(rounds * scale)))
            hubbed = hub_ceiling(n, max(100, int(rounds * 10 * scale)))
            print(f"{n:>5}{a2a:>12.1f}{hubbed:>13.1f}", flush=True)
            ceilings.append([n, f"{a2a:.1f}", f"{hubbed:.1f}"])
    print("\ngoals: >= 50 lockstep ticks/s at N=50; < 1 % late ticks at 10 Hz, N=50")
    print("('median ms' and 'p99 ms': tick durations, which in real time are the period; 'stretched %':")
    print(" real-time ticks that closed off the schedule: opened late and lengthened to give agents 0.9")
    print(" of a period, or the shorter ones after it that catch up with the schedule)")
    if not args.no_save:
        parts = [markdown(rows)]
        if len(goal_table) > 1:
            parts += [f"Goal rows over {args.repeat} interleaved runs:", benchlog.markdown_table(goal_table)]
        if len(ceilings) > 1:
            parts += ["Bare Zenoh ceilings, rounds/s:", benchlog.markdown_table(ceilings)]
        data = {"rows": rows, "repeats": repeats, "against": against, "against_checkout": other}
        md, _ = benchlog.write_results(
            "net", "\n\n".join(parts), data, title="Distributed runtime: zswarm up on one machine",
            notes=NOTES, argv=public_argv(sys.argv),
        )  # fmt: skip
        print(f"\nwritten: {md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
