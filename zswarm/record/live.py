"""`zswarm foxglove`: serve a live swarm over Foxglove's WebSocket protocol.

It attaches to a swarm like the recorder and serves the same channels
(`zswarm.record.scene`, but for the raw wire payloads) with foxglove-sdk's
WebSocket server, behind a relay (`zswarm.record.relay`) that answers both
names of the subprotocol and listens on 127.0.0.1 unless told otherwise:
the protocol has no authentication. It runs until Ctrl-C or SIGTERM, or with
`--exit-at-end` until the world's final tick. docs/monitoring.md, "Foxglove".
"""

from __future__ import annotations

import argparse
import time

import foxglove

from zswarm import wire
from zswarm.net import lifecycle, zconfig
from zswarm.net.agreement import check_world
from zswarm.params import ParamError, add_param_arguments, params_from_args
from zswarm.record.builder import FrameBuilder
from zswarm.record.command import Recorder
from zswarm.record.feed import Feed
from zswarm.record.relay import Relay
from zswarm.record.scene import Channels


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 picks a free one)")
    parser.add_argument("--exit-at-end", action="store_true", help="stop after the world's final tick")
    lifecycle.add_sched_argument(parser, "batch")
    zconfig.add_zenoh_arguments(parser, connect_timeout=zconfig.TOOL_CONNECT_TIMEOUT)
    add_param_arguments(parser)


def run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    zconfig.check_zenoh_arguments(args)
    if not 0 <= args.port < 65536:
        raise ParamError(f"--port={args.port} is not a TCP port")
    lifecycle.check_port_free(args.host, args.port, "--port")  # before anything connects

    def body(shell: lifecycle.Shell) -> int:
        context = foxglove.Context()
        server = foxglove.start_server(name=f"zswarm {args.swarm}", host="127.0.0.1", port=0,
                                       context=context)  # fmt: skip
        shell.at_end(server.stop)
        relay = Relay(args.host, args.port, server.port).start()  # OSError (a port in use) names the port
        shell.at_end(relay.stop)
        recorder = Recorder(Channels(context, raw=False), FrameBuilder(params, args.swarm))
        transport = shell.open_transport()
        check_world(transport, wire.Keys(args.swarm), params, "this Foxglove server", "foxglove",
                    watch=shell.watch)  # fmt: skip
        feed = Feed(transport, args.swarm)
        url = f"ws://{args.host}:{relay.port}"
        print(f"ready {url}", flush=True)
        lifecycle.log("foxglove", f"serving swarm {args.swarm!r} on {url}")
        while not (args.exit_at_end and recorder.builder.final):
            sample = feed.get(timeout=0.1)
            if sample is not None:
                recorder.write(sample)
            shell.watch.check()
        time.sleep(0.2)  # the last messages leave before the server stops
        return 0

    return lifecycle.run_process(args, "foxglove", body)
