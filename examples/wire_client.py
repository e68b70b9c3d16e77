"""A zswarm client written from docs/wire.md alone: plain Python, eclipse-zenoh and msgpack, no zswarm.

It follows a running swarm: each Tick's running Xi and Theta (from the running sums) and, with a
hub, each Bundle's rows, one JSON line each.
    python examples/wire_client.py --connect tcp/127.0.0.1:7447 --swarm lab --agents 50 --ticks 100
"""

import argparse
import json
import queue
import struct

import msgpack
import zenoh

VERSION, TICK, BUNDLE = 3, 4, 7

p = argparse.ArgumentParser()
p.add_argument("--connect", default="tcp/127.0.0.1:7447")
p.add_argument("--swarm", default="default")
p.add_argument("--agents", type=int, required=True, help="N, the swarm's agents (Theta's denominator)")
p.add_argument("--ticks", type=int, default=0, help="stop after this many Ticks (default: the final one)")
args = p.parse_args()

conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
conf.insert_json5("scouting/multicast/enabled", "false")
root = f"zswarm/{args.swarm}"
got: queue.SimpleQueue = queue.SimpleQueue()


def tick(m: list) -> dict:
    # [version, 4, t, ids, x, s, y, covered, engaged, covered_sum, engaged_sum, steps, late, duration,
    #  lockstep, final, dropped]; x and y are flattened pairs.
    t, ids, x, s, y, covered, _engaged, covered_sum, engaged_sum, steps, late = m[2:13]
    return {"message": "Tick", "t": t, "alive": len(ids), "tracking": sum(s), "targets": len(y) // 2,
            "xi": covered_sum / (steps * len(covered)), "theta": engaged_sum / (steps * args.agents),
            "late": late, "final": m[15], "first_pose": x[:2]}


def bundle(m: list) -> dict:
    # [version, 7, t, n, ints, floats(, origins, proofs)]: per row int64 id, tick, offer stamp and
    # float64 x0, x1, offer p0, offer p1, little-endian, row after row.
    t, n, ints, floats = m[2:6]
    i, f = struct.unpack(f"<{3 * n}q", ints), struct.unpack(f"<{4 * n}d", floats)
    return {"message": "Bundle", "t": t, "ids": list(i[0::3]), "ticks": list(i[1::3]),
            "stamps": list(i[2::3]), "poses": [[f[4 * q], f[4 * q + 1]] for q in range(n)]}


def on_sample(sample: zenoh.Sample) -> None:
    m = msgpack.unpackb(sample.payload.to_bytes())
    if type(m) is list and len(m) > 2 and m[0] == VERSION and m[1] in (TICK, BUNDLE):
        got.put(tick(m) if m[1] == TICK else bundle(m))


with zenoh.open(conf) as session:
    subs = [session.declare_subscriber(f"{root}/world/tick", on_sample),
            session.declare_subscriber(f"{root}/hub/states", on_sample)]
    print("ready", flush=True)
    seen = 0
    while True:
        record = got.get()
        print(json.dumps(record), flush=True)
        seen += record["message"] == "Tick"
        if record["message"] == "Tick" and (record["final"] or seen == args.ticks):
            break
