"""A lying insider, for tests only: an agent process with valid credentials
that answers every Obs with a State claiming a fresh sighting at LURE and
its own pose right there (so no plausibility check can fault it), and a
zero command. Its signature is made up: only the world's attestation can
expose it. With --no-proof it offers the same sighting with no signature
at all (a bundle of such a tick then carries no attestation columns). With
--mute it says the same pose and no sighting at all: what a swarm that
refuses its lies should do exactly as with.

    python tests/integration/liar.py --zenoh-config agent5.json5 --connect EP --swarm S --id 5 --n 6 --arena 4
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

import zenoh

from zswarm import wire
from zswarm.net import lifecycle
from zswarm.params import Params


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--zenoh-config")
    ap.add_argument("--connect", required=True)
    ap.add_argument("--swarm", required=True)
    ap.add_argument("--id", type=int, required=True)
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--arena", type=float, required=True)
    ap.add_argument("--lure", type=float, nargs=2, required=True)
    ap.add_argument("--a-r", type=float, default=2.0)
    ap.add_argument("--mute", action="store_true", help="the same pose, but no sighting: the baseline")
    ap.add_argument("--params", required=True, help="the run's parameters as JSON: its Info answer says them")
    ap.add_argument("--no-proof", action="store_true", help="the sighting with no signature at all")
    args = ap.parse_args()
    conf = zenoh.Config.from_file(args.zenoh_config) if args.zenoh_config else zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    keys, me, lure = wire.Keys(args.swarm), args.id, (args.lure[0], args.lure[1])
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    with zenoh.open(conf) as session:
        state_pub = session.declare_publisher(keys.state(me))
        cmd_pub = session.declare_publisher(keys.cmd(me))

        def on_obs(sample: zenoh.Sample) -> None:
            try:
                obs = wire.decode_obs(sample.payload.to_bytes(), me, args.arena, args.n, 64)
            except wire.WireError:
                return
            if args.mute:
                none = (0.0, 0.0, wire.NONE_STAMP)
                said = wire.State(obs.t, me, lure, args.a_r, False, none, none)
            else:
                sighting = (lure[0], lure[1], obs.t)
                origin, proof = (-1, b"") if args.no_proof else (me, bytes(64))
                said = wire.State(obs.t, me, lure, args.a_r, True, sighting, sighting, origin, proof)
            state_pub.put(said.encode())
            cmd_pub.put(wire.Cmd(obs.t, me, (0.0, 0.0), said.s).encode())

        sub = session.declare_subscriber(keys.obs(me), on_obs)
        # It answers the parameter check as an agent does: the world admits no agent that does not.
        answer = lifecycle.info_answer(f"agent/{me}", Params.from_dict(json.loads(args.params)))

        def on_info(query: zenoh.Query) -> None:
            query.reply(query.key_expr, answer(b"")[0])
            query.drop()

        info = session.declare_queryable(keys.info(f"agent/{me}"), on_info)
        token = session.liveliness().declare_token(keys.agent_alive(me))
        print("ready", flush=True)
        done.wait()
        token.undeclare()
        info.undeclare()
        sub.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
