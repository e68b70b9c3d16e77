"""Running a launch plan: how zswarm starts a swarm's processes (docs/runtime.md, docs/deployment.md).

This module owns the start of one host's share of a plan, whether `zswarm
up` made it from its flags or read it from a launch file: which host this
is, the checks before anything is written (agents against this machine's
memory, the secure files), the run directory's files, the secure files and
network namespaces the plan needs, the start in one order (each process
that prints a ready line ready before the next), the wait until the run
ends, and the stop. Each process is started with its command line from the
plan; supervision is `zswarm.launch.supervise.Children`'s, and `up`'s own
session (its events, faults, `zswarm fault`) comes in as a `Watch`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from zswarm.launch import capacity, netns, node
from zswarm.launch.from_flags import SOURCE as UP
from zswarm.launch.limits import OomScores
from zswarm.launch.plan import LaunchError, Plan, Process, load
from zswarm.launch.supervise import Children, Detail, child_env, command_line, entry, say, wait_ready
from zswarm.net import signals
from zswarm.params import STRATEGIES, ParamError, Params, toml_text

# The order of the start: the monitor before the world (the log then holds the
# run from tick 0), the dashboard and recorder too (so do the page and the
# file), the hub before the agents (they then read bundles from their first tick).
ORDER = {"router": 0, "monitor": 1, "dash": 2, "record": 3, "hub": 4, "world": 5, "agent": 6}
# The processes that print a "ready" line once they serve, and how long it may take.
READY_S = {"router": 15.0, "hub": 30.0, "dash": 30.0, "record": 30.0}
CALLED = {"dash": "dashboard", "record": "recorder"}  # in "the X did not start"
# `up`'s own flags that still mean something with --plan; the plan gives the rest.
UP_FLAGS = {
    "plan",
    "host",
    "run_dir",
    "quiet",
    "restart",
    "restart_agents",
    "max_restarts",
    "exit_with_parent",
    "dry_run",
    "json",
    "skip_agent_check",
}


# Loads a strategy as an agent process does, and says what refused it.
_LOAD_STRATEGY = (
    "import sys\n"
    "from zswarm.core.strategy import StrategyError, load\n"
    "try:\n"
    "    load(sys.argv[1])\n"
    "except StrategyError as exc:\n"
    "    sys.exit(str(exc))\n"
)


def check_strategy(name: str) -> None:
    """A plug-in strategy (docs/strategy.md, "Your own strategy") loaded as
    this host's agent processes will load it: with this interpreter, `-P`
    and their environment (`supervise.child_env`), so a module that only
    this process can import (from its working directory, say) is refused
    here, before anything starts. The shipped strategies need no check."""
    if name in STRATEGIES:
        return
    done = subprocess.run([*entry()[:2], "-c", _LOAD_STRATEGY, name], env=child_env(),
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    if done.returncode != 0:
        why = done.stderr.strip().splitlines()[-1:] or [f"exit code {done.returncode}"]
        raise ParamError(f"{why[0]}; nothing was started")


@dataclass(frozen=True)
class Options:
    """How one host's processes are run: where their files go, and their supervision."""

    run_dir: Path
    restart: str = "on-failure"  # router, monitor, dashboard, hub, world
    restart_agents: str = "never"
    max_restarts: int = 5
    quiet: bool = False  # no monitor status line
    skip_agent_check: bool = False  # start more agents than this machine's memory and the bound allow

    def policy(self, kind: str) -> str:
        # A recorder started again would start its file again: it is left down.
        return "never" if kind == "record" else self.restart_agents if kind == "agent" else self.restart


class Watch(Protocol):
    """What watches a run beside its processes: `up`'s session, or the plain
    messages of a launch file's host (`HostWatch`)."""

    label: str  # "" or " of host NAME", in "every process ... stopped"
    log: Path | None  # the monitor's log, whose last tick an interrupted run reports

    def event(self, kind: str, subject: str, detail: Detail) -> None: ...
    def prepared(self, launch: Launch) -> None: ...  # files and namespaces made, nothing started
    def router_up(self, launch: Launch) -> None: ...  # before the first process that is not the router
    def started(self, launch: Launch) -> None: ...  # every process started
    def step(self, now: float) -> None: ...  # every turn of the wait
    def restarting(self, name: str) -> bool: ...  # the watch is starting this process again
    def release(self) -> None: ...  # before the processes are stopped
    def close(self) -> None: ...
    def finished(self, launch: Launch) -> None: ...  # after a run that ended well


def check_up_flags(args: argparse.Namespace, up_configure: node.Configure) -> None:
    parser = argparse.ArgumentParser()
    up_configure(parser)
    defaults = node.defaults_of(up_configure)
    given = sorted(d for d, v in vars(args).items() if d not in UP_FLAGS and v != defaults.get(d, v))
    if given:  # named by its long flags: --report and --no-report set one value
        names = [f for a in parser._actions if a.dest == given[0] for f in a.option_strings if f[1] == "-"]
        flag = "/".join(names) or "--" + given[0].replace("_", "-")
        raise LaunchError(f"{flag} does not go with --plan: the plan gives the parameters, endpoints and "
                          "flags of every process (put it in the plan)")  # fmt: skip


def pick_host(plan: Plan, wanted: str | None) -> str:
    if wanted is not None:
        if wanted not in plan.hosts:
            raise LaunchError(f"--host {wanted}: the plan {plan.source} has no such host "
                              f"(hosts: {', '.join(plan.hosts)})")  # fmt: skip
        return wanted
    found = plan.this_host()
    if found is None:
        hosts = ", ".join(plan.hosts)
        raise LaunchError(f"--plan {plan.source}: none of its hosts ({hosts}) is this machine by name or "
                          "address; say which with --host NAME")  # fmt: skip
    return found


def file_plan(args: argparse.Namespace, up_configure: node.Configure) -> tuple[Plan, str]:
    """`zswarm up --plan FILE`: the launch file, checked whole, and the host this is."""
    check_up_flags(args, up_configure)
    plan = load(args.plan)
    node.check_flags(plan)  # every process's flags, before anything starts
    host = pick_host(plan, args.host)
    if not plan.on_host(host):
        raise LaunchError(f"--plan {plan.source}: host {host} runs no process of the plan")
    return plan, host


def secure_files(plan: Plan, host: str, mine: list[Process], make: bool = True) -> str | None:
    """A secure plan's files for this host's processes: made anew for `up
    --secure`, made on the router's host when its folder does not exist yet,
    else checked. What to say, or None. With `make` false, nothing is
    written (a dry run): what would be made is said."""
    folder = plan.secure_dir
    if folder is None:
        return None
    router = plan.router()
    made = ""
    if plan.secure_fresh or (router is not None and router.host == host and not folder.exists()):
        if not make:
            return f"secure: would make TLS certificates, passwords and access control in {folder}"
        from zswarm.security import certs  # needs the `secure` extra

        spaces = plan.namespaces
        ends = [spaces.host_address(i) for i in spaces.ids] if spaces else []
        addresses = [*certs.DEFAULT_HOSTS, *(h.address for h in plan.hosts.values()), *ends]
        try:
            certs.make_secure_dir(folder, plan.swarm, plan.params.n_agents, list(dict.fromkeys(addresses)))
        except ValueError as exc:
            raise LaunchError(f"{plan.source}: secure = true: {exc}") from None
        made = "made "
    for proc in mine:
        argv = plan.secure_argv(proc)
        for path in (Path(a) for a in argv[1::2]):
            if not path.exists():
                raise LaunchError(
                    f"{plan.source}: secure = true: {path} is missing for {proc.name}; copy the folder "
                    f"{folder} from the router's host (`zswarm up --plan` there makes it)"
                )  # fmt: skip
    return (f"secure: {made}TLS certificates, passwords and access control in {folder} (keys and "
            "passwords readable by their owner only); the world attests every sighting")  # fmt: skip


class Launch:
    """One host's processes of a plan: checked, started in order, waited on, stopped by pid."""

    def __init__(self, plan: Plan, host: str, options: Options) -> None:
        self.plan, self.host, self.options = plan, host, options
        self.run_dir = options.run_dir
        self.mine = sorted(plan.on_host(host), key=lambda p: (ORDER[p.kind], p.agent_id or 0))
        self.kids: Children | None = None
        self.links: netns.Links | None = None
        self.janitor: subprocess.Popen[bytes] | None = None

    # -- what it would start (no I/O) ------------------------------------------
    def argv(self, proc: Process) -> list[str]:
        """The plan's command line, plus where this run's log and summary go
        when the plan's flags do not say."""
        argv = self.plan.argv(proc)
        if proc.kind == "monitor":
            if "--log" not in proc.flags:
                argv += ["--log", str(self.run_dir / "monitor.jsonl")]
            if self.options.quiet and "--quiet" not in proc.flags:
                argv.append("--quiet")
        if proc.kind == "world" and "--summary" not in proc.flags:
            argv += ["--summary", str(self.run_dir / "summary.json")]
        return argv

    def commands(self) -> list[tuple[Process, list[str]]]:
        """Every process it would start, in order, with its whole command line."""
        return [(p, command_line(self.argv(p), p.prefix)) for p in self.mine]

    def kids_names(self) -> list[str]:
        return [] if self.kids is None else list(self.kids.kids)

    def flag(self, name: str, flag: str) -> str | None:
        """The value of a flag on a process's command line, if it runs here."""
        proc = next((p for p in self.mine if p.name == name), None)
        argv = self.argv(proc) if proc is not None else []
        return argv[argv.index(flag) + 1] if flag in argv[:-1] else None

    def check(self) -> str | None:
        """Everything that can refuse the run before anything is written:
        the agents against this machine, the secure files this host needs.
        What would be said of the secure files, or None."""
        agents = sum(p.kind == "agent" for p in self.mine)
        if not self.options.skip_agent_check:
            source = self.plan.source  # who asks for them: a launch file, up's flags, an experiment
            if self.plan.path is not None:
                source = f"--plan {source}"
            elif source == UP:
                source = f"--agents {agents}"
            capacity.check_agents(agents, capacity.available_mib(), source)
        if agents:
            check_strategy(self.plan.params.strategy)
        return secure_files(self.plan, self.host, self.mine, make=False)

    # -- the run ---------------------------------------------------------------
    def write_files(self) -> None:
        """The run directory: the parameters (checked to read back as they
        are), the launch file, the plan's own files."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        config = self.run_dir / "params.toml"
        config.write_text(toml_text(self.plan.params))
        if Params.from_toml(config) != self.plan.params:  # the file must say exactly what runs
            raise RuntimeError(f"{config} does not read back as the parameters it was written from")
        if self.plan.path is not None:
            (self.run_dir / "plan.toml").write_bytes(self.plan.path.read_bytes())
        for path, text in self.plan.files:
            path.write_text(text)

    def make_secure(self) -> str | None:
        """The secure files, made where the plan says; what to say of them."""
        return secure_files(self.plan, self.host, self.mine)

    def make_namespaces(self) -> None:
        spaces = self.plan.namespaces
        if spaces is None:
            return
        # The janitor first: it removes the namespaces even after a SIGKILL of up.
        self.janitor = netns.start_janitor(spaces.run_id, self.plan.swarm)
        self.links = netns.Links(spaces)
        self.links.create()

    def start(self, watch: Watch) -> None:
        """Every process, in order; RuntimeError when one that prints a ready line does not."""
        oom = OomScores(say)  # up lowers its own OOM score, raises its children's (zswarm.launch.limits)
        oom.lower_self()
        self.kids = kids = Children(self.run_dir, watch.event, self.options.max_restarts, oom)
        routed = False
        for proc in self.mine:
            if proc.kind != "router" and not routed:
                routed = True
                watch.router_up(self)
            ready = READY_S.get(proc.kind)
            terminal = proc.kind == "monitor" and not self.options.quiet  # its status line
            out = subprocess.PIPE if ready else sys.stdout if terminal else None
            policy = self.options.policy(proc.kind)
            child = kids.start(proc.name, self.argv(proc), stdout=out, policy=policy, prefix=proc.prefix)
            if ready:
                log = self.run_dir / f"{proc.name}.log"
                line = wait_ready(child, CALLED.get(proc.kind, proc.name), ready, log)
                if proc.kind == "dash":
                    say(f"dashboard {line.split()[1]}")
                elif proc.kind == "record":
                    say(f"recording into {proc.flags[0]}")
        kids.record()

    def wait(self, watch: Watch, limit_s: float | None = None) -> None:
        """Until the world's run ends (or, on a host without the world, every
        process is down for good); RuntimeError when it cannot end well, or
        has not ended after `limit_s`."""
        kids = self.kids
        assert kids is not None
        world = kids.kids.get("world")
        router = kids.kids.get("router") if self.plan.mode == "routed" else None
        end = None if limit_s is None else time.monotonic() + limit_s
        while not (world is not None and world.proc.poll() == 0 and not world.held):
            now = time.monotonic()
            if end is not None and now > end:
                raise RuntimeError(f"the run did not end in {limit_s:g} s; see the logs in {self.run_dir}")
            watch.step(now)
            kids.supervise(now)
            if world is not None:
                if kids.down_for_good("world") and not watch.restarting("world"):
                    if world.proc.returncode == 0 and not world.held:
                        break  # it ended the run since the loop's check
                    code = world.proc.returncode
                    raise RuntimeError(f"the world exited with {code}; see {self.run_dir / 'world.log'}")
            elif all(kids.down_for_good(n) for n in kids.kids):
                logs = f"see the logs in {self.run_dir}"
                raise RuntimeError(f"every process of host {self.host} has ended; {logs}")
            if router is not None and self._router_gone(router.held, watch):
                code = router.proc.returncode
                raise RuntimeError(f"the router exited with {code}; see {self.run_dir / 'router.log'}")
            time.sleep(0.05)
        for name, seconds in (("monitor", 3.0), ("record", 5.0)):  # the final tick logged, the file closed
            if name in kids.kids:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    kids.kids[name].proc.wait(seconds)

    def _router_gone(self, held: bool, watch: Watch) -> bool:
        """Whether the router of a routed plan is down with no restart to come."""
        assert self.kids is not None
        return self.kids.down_for_good("router") and not held and not watch.restarting("router")

    def stop(self) -> None:
        """Stop every process by pid, then remove the namespaces (the janitor too)."""
        if self.kids is not None:
            self.kids.stop()
        if self.links is not None:
            self.links.destroy()
            self.links = None
        if self.janitor is not None and self.janitor.stdin is not None:
            self.janitor.stdin.close()  # it removes whatever is left, then exits
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.janitor.wait(10.0)
            self.janitor = None


class Silent:
    """A watch that adds nothing to the processes and says nothing."""

    label = ""
    log: Path | None = None

    def event(self, kind: str, subject: str, detail: Detail) -> None:
        pass

    def prepared(self, launch: Launch) -> None:
        pass

    def router_up(self, launch: Launch) -> None:
        pass

    def started(self, launch: Launch) -> None:
        pass

    def step(self, now: float) -> None:
        pass

    def restarting(self, name: str) -> bool:
        return False

    def release(self) -> None:
        pass

    def close(self) -> None:
        pass

    def finished(self, launch: Launch) -> None:
        pass


class HostWatch(Silent):
    """A launch file's host: its processes' events and its start said."""

    def __init__(self, plan: Plan, host: str) -> None:
        self.plan, self.host = plan, host
        self.label = f" of host {host}"

    def event(self, kind: str, subject: str, detail: Detail) -> None:
        shown = " ".join(f"{k}={v}" for k, v in detail.items())
        say(f"{kind} {subject}" + (f" ({shown})" if shown else ""))

    def started(self, launch: Launch) -> None:
        names = ", ".join(p.name for p in launch.mine)
        say(f"host {self.host} of {self.plan.source} ({self.plan.mode}, swarm {self.plan.swarm}): started "
            f"{names}; run directory {launch.run_dir}")  # fmt: skip
        say("Ctrl-C stops every process")


def _so_far(log_path: Path) -> str:
    """Running Xi and Theta of the last tick in the monitor's log, if any."""
    last: dict[str, object] = {}
    with contextlib.suppress(OSError):
        for line in log_path.read_text().splitlines():
            with contextlib.suppress(ValueError):
                rec = json.loads(line)
                if isinstance(rec, dict) and "xi" in rec and "t" in rec:
                    last = rec
    if not last:
        return ""
    return f" after {int(last['t']) + 1} ticks (Xi = {last['xi']:.4f}, Theta = {last['theta']:.4f})"  # type: ignore[call-overload]


def run_plan(launch: Launch, watch: Watch) -> int:
    """Run one host's share of a plan to its end (`launch.check` passed):
    the one path of `zswarm up`, with flags or `--plan`. Its exit code."""
    if launch.plan.warning:
        say(launch.plan.warning)
    launch.write_files()
    note = launch.make_secure()
    if note:
        say(note)
    signals.install()
    stopped = f"every process{watch.label} stopped"
    try:
        launch.make_namespaces()
        watch.prepared(launch)
        launch.start(watch)
        watch.started(launch)
        launch.wait(watch)
    except RuntimeError as exc:
        launch.stop()
        say(f"error: {exc}")
        return 1
    except KeyboardInterrupt:
        launch.stop()
        say(f"interrupted; {stopped}{_late(watch)}")
        return 130
    except SystemExit as exc:  # SIGTERM or SIGHUP (signals.install)
        launch.stop()
        say(f"terminated; {stopped}{_late(watch)}")
        return int(exc.code) if isinstance(exc.code, int) else 1
    finally:
        watch.release()
        launch.stop()
        watch.close()
    summary = launch.flag("world", "--summary")
    s = _summary(launch) if summary is not None else None
    if summary is not None and s is None and "world" in launch.kids_names():
        say(f"done: the run ended, but its summary {summary} could not be read (a full disk?); "
            f"the world's log has its last line")  # fmt: skip
    if s is not None:
        say(
            f"done: {s['ticks']} ticks in {s['seconds']:.1f} s; "
            f"Xi = {s['xi']:.6f}, Theta = {s['theta']:.6f}, "
            f"late ticks {s['late_ticks']} ({s['late_pct']:.2f} %)"
            + (f", stretched ticks {s['stretched_ticks']}" if "stretched_ticks" in s else "")
        )
    watch.finished(launch)
    return 0


def _summary(launch: Launch) -> dict[str, Any] | None:
    """The world's summary.json, when this host has it whole (the world may run on another)."""
    path = launch.flag("world", "--summary")
    try:
        s = json.loads(Path(path).read_text()) if path is not None else None
    except (OSError, ValueError):
        return None
    keys = ("ticks", "seconds", "xi", "theta", "late_ticks", "late_pct")
    return s if isinstance(s, dict) and all(k in s for k in keys) else None


def _late(watch: Watch) -> str:
    """The so-far part of an interrupted run's line, read when it is said."""
    return "" if watch.log is None else f"{_so_far(watch.log)}; log so far: {watch.log}"
