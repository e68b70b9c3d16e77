"""`zswarm acl`: write a swarm's router and process configs (`zswarm.security.acl`), with --tls
also its certificates (`zswarm.security.certs`, which needs the `secure` extra)."""

from __future__ import annotations

import argparse
from pathlib import Path

from zswarm.params import ParamError
from zswarm.security.acl import write_configs


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarm", default="default", help="swarm id (default: default)")
    parser.add_argument("--agents", type=int, required=True, metavar="N", help="number of agents N")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="directory to write into")
    parser.add_argument(
        "--tls", action="store_true",
        help="also a CA, certificates (mutual TLS) and the world's attestation keys, as `up --secure` makes",
    )  # fmt: skip
    parser.add_argument(
        "--host", action="append", default=[], metavar="HOST",
        help="with --tls: a name or address of the router (repeatable; 127.0.0.1 and localhost always)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    try:
        if args.tls:
            from zswarm.security import certs  # needs the `secure` extra

            files = certs.make_secure_dir(
                args.out, args.swarm, args.agents, [*certs.DEFAULT_HOSTS, *args.host]
            )
            paths = files.configs
            print(f"TLS: CA {files.ca}; the world signs with --sign-key {files.sign_key}, agents check with"
                  f" --world-key {files.verify_key}; endpoints tls/HOST:PORT")  # fmt: skip
        else:
            if args.host:
                raise ValueError("--host names the router's certificate: it needs --tls")
            paths = write_configs(args.out, args.swarm, args.agents)
    except ValueError as exc:
        raise ParamError(str(exc)) from None
    print(f"router: --zenoh-config {paths['router']} (users in {paths['users']})")
    print(f"world:  --zenoh-config {paths['world']}; hub: {paths['hub']}; monitor: {paths['monitor']}")
    print(f"agents: --zenoh-config {args.out / 'agent<i>.json5'} for i in 0..{args.agents - 1}")
    return 0
