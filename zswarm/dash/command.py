"""`zswarm dash`: a browser dashboard of a running swarm.

This module owns the dashboard process: its flags, the session it opens to
the swarm's router (the same Zenoh flags as every process, `zconfig`), the
live frame source on it, the web server on 127.0.0.1, and the fault
buttons' action. It prints ``ready http://HOST:PORT/`` on stdout once the
page is served (`zswarm up --dash` waits for that line and shows it).
It only listens: it publishes nothing and holds no token.
docs/monitoring.md, "Dashboard".
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import time
from pathlib import Path

from zswarm import wire
from zswarm.dash.live import LiveSource
from zswarm.dash.server import MAX_RATE, FaultAction, serve
from zswarm.net import lifecycle, zconfig
from zswarm.net.agreement import check_world
from zswarm.params import ParamError, Params, add_param_arguments, params_from_args

FREEZE_SECONDS = 3.0  # how long the freeze button freezes an agent


def configure(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("dashboard")
    g.add_argument("--host", default="127.0.0.1", help="address to serve the page on (default 127.0.0.1)")
    g.add_argument("--port", type=int, default=0, help="port to serve the page on (default 0: a free one)")
    g.add_argument(
        "--controls", action="store_true",
        help="show buttons that kill, freeze or restart an agent (as zswarm fault; needs --run-dir)",
    )  # fmt: skip
    g.add_argument(
        "--run-dir", metavar="DIR",
        help="the swarm's run directory (of zswarm up): its params.toml unless --config, and its faults",
    )  # fmt: skip
    g.add_argument(
        "--max-rate", type=float, default=MAX_RATE, help="frames a second to each page (default 10)"
    )
    lifecycle.add_sched_argument(g, "batch")
    zconfig.add_zenoh_arguments(parser, connect_timeout=zconfig.TOOL_CONNECT_TIMEOUT)
    add_param_arguments(parser)


def fault_command(run_dir: Path) -> FaultAction:
    """A fault button's action: the request `zswarm fault RUN_DIR ACTION
    agent/<id>` sends to the `zswarm up` running in `run_dir`, which applies
    it as any fault and logs it as an Event."""
    from zswarm.launch.control import request

    def apply(action: str, agent: int) -> str:
        body: dict[str, object] = {"action": action, "target": f"agent/{agent}"}
        if action == "freeze":
            body["duration_s"] = FREEZE_SECONDS
        reply = request(run_dir, body)  # ControlError (a RuntimeError) when no up answers
        if not reply.get("ok"):
            raise RuntimeError(str(reply.get("error", "refused")))
        subjects = ", ".join(reply.get("subjects", [])) or "nothing (no such process running)"
        return f"{reply.get('action', action)} applied to {subjects}"

    return apply


def dash_params(args: argparse.Namespace) -> Params:
    if args.run_dir and not args.config:
        config = Path(args.run_dir) / "params.toml"
        if not config.is_file():
            raise ParamError(f"--run-dir {args.run_dir} holds no params.toml: give --config FILE")
        args.config = str(config)
    return params_from_args(args)


def check_args(args: argparse.Namespace) -> None:
    if not 0 <= args.port <= 65535:
        raise ParamError(f"--port={args.port} is not a port: in [0, 65535]")
    if not 0 < args.max_rate <= 60:
        raise ParamError(f"--max-rate={args.max_rate} is not allowed: in (0, 60]")
    if args.controls and not args.run_dir:
        raise ParamError("--controls needs --run-dir: faults are applied to the swarm of a run directory")
    lifecycle.check_port_free(args.host, args.port, "--port")  # before anything connects


def run(args: argparse.Namespace) -> int:
    check_args(args)
    params = dash_params(args)
    zconfig.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)
    fault = fault_command(Path(args.run_dir)) if args.controls else None

    def body(shell: lifecycle.Shell) -> int:
        transport = shell.open_zenoh()
        check_world(transport, keys, params, "this dashboard", "dash", watch=shell.watch)
        source = LiveSource(transport.session, keys, params, time.time)
        shell.at_end(source.close)  # before the transport closes: registered after it
        asyncio.run(_serve(args, shell, source, fault, params.k))
        return 0

    return lifecycle.run_process(args, "dash", body)


async def _serve(args: argparse.Namespace, shell: lifecycle.Shell, source: LiveSource,
                 fault: FaultAction | None, k: int) -> None:  # fmt: skip
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        loop.add_signal_handler(sig, stop.set)

    ended: list[Exception] = []

    async def watch() -> None:
        while not stop.is_set():
            try:
                shell.watch.check()
            except SystemExit:
                stop.set()
            except Exception as exc:  # the parameter check: said once the server is down
                ended.append(exc)
                stop.set()
            await asyncio.sleep(lifecycle.ParentWatch.PERIOD)

    def ready(url: str) -> None:
        print(f"ready {url}", flush=True)
        lifecycle.log("dash", f"serving {url} (swarm {args.swarm}; controls {'on' if fault else 'off'})")

    watcher = asyncio.create_task(watch())
    stopped = asyncio.create_task(stop.wait())  # a task: cancelled, not left unawaited, if serving fails
    try:
        await serve(source, args.host, args.port, fault is not None, fault, k=k, max_rate=args.max_rate,
                    on_ready=ready, until=stopped)  # fmt: skip
    finally:
        watcher.cancel()
        stopped.cancel()
    if ended:
        raise ended[0]
