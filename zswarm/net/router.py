"""`zswarm router`: a Zenoh router made of the Python package (no zenohd here).

This module owns the router process: a session in router mode listening on
the given endpoints, a liveliness token under the swarm, and a clean close on
SIGINT/SIGTERM. It prints one line ``ready <endpoint> ...`` on stdout once it
listens, which `zswarm up` and the tests wait for.
"""

from __future__ import annotations

import argparse
import time

from zswarm.net import node, wire


def configure(parser: argparse.ArgumentParser) -> None:
    node.add_zenoh_arguments(parser, router=True)


def run(args: argparse.Namespace) -> int:
    node.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)
    watch = node.ParentWatch(args.exit_with_parent)
    session = node.open_session(args, "router", mode="router")
    try:
        _token = session.liveliness().declare_token(keys.router_alive)
        listen = args.listen or [node.DEFAULT_ENDPOINT]
        print("ready " + " ".join(listen), flush=True)
        node.log("router", f"listening on {', '.join(listen)}")
        while True:
            watch.check()
            time.sleep(0.1)
    except KeyboardInterrupt:
        return 130
    finally:
        session.close()
