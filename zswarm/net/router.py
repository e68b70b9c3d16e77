"""`zswarm router`: a Zenoh router made of the Python package (no zenohd here).

This module owns the router process: a session in router mode listening on
the given endpoints, a liveliness token under the swarm, and a clean close on
SIGINT/SIGTERM. It prints one line ``ready <endpoint> ...`` on stdout once it
listens, which `zswarm up` and the tests wait for. docs/runtime.md,
"Processes and keys".
"""

from __future__ import annotations

import argparse
import time

import zenoh

from zswarm import wire
from zswarm.net import lifecycle, zconfig
from zswarm.params import StartError


def configure(parser: argparse.ArgumentParser) -> None:
    zconfig.add_zenoh_arguments(parser, router=True)


def run(args: argparse.Namespace) -> int:
    zconfig.check_zenoh_arguments(args, mode="router")
    keys = wire.Keys(args.swarm)
    listen = args.listen or [zconfig.DEFAULT_ENDPOINT]

    def body(shell: lifecycle.Shell) -> int:
        try:
            transport = shell.open_transport(mode="router")
        except zenoh.ZError as exc:  # a port in use, an address not on this machine, a missing key
            reason = zconfig.zenoh_reason(exc)
            raise StartError(f"the router cannot start on {', '.join(listen)}: {reason}") from None
        transport.token(keys.router_alive)
        print("ready " + " ".join(listen), flush=True)
        lifecycle.log("router", f"listening on {', '.join(listen)}")
        while True:  # Zenoh routes on its own threads; this one only waits for the end
            shell.watch.check()
            time.sleep(0.1)

    return lifecycle.run_process(args, "router", body)
