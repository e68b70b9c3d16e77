"""Hostile clients, for tests only: a process that speaks the documented wire
to a swarm on a loopback router and attacks it. Each attack is a subcommand:

    ticks    forged Ticks: on each real Tick(t) it sees, Ticks t + 1 .. t + --ahead
             whose running sums add up (so only the world's own chain or its
             signature can tell them from the real ones), --count in all
    refuse   an insider (--id I, its own credentials): answers every Obs with
             a State that the plausibility checks refuse (a sighting beyond rho)
    cmd      a second writer of agent I's Cmds: at every Roster(t), a Cmd(t)
             that parks agent I where it is
    state    a second writer of agent I's States: at every Roster(t), a
             State(t) at agent I's last pose, claiming a fresh sighting there
    obs      a second writer of agent I's Obs: at every Roster(t), an Obs(t)
             telling agent I to (re)join

    python tests/integration/hostile.py ticks --connect tcp/127.0.0.1:PORT --swarm S --n 10 \
        --arena 8 --targets 1 --count 120

It prints "ready" once its subscriptions are declared, and "sent N" when it
stops (on SIGTERM, or after --count messages). Only 127.0.0.1 endpoints are
accepted.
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


def session(args: argparse.Namespace) -> zenoh.Session:
    if not args.connect.split("/", 1)[-1].startswith("127."):
        raise SystemExit(f"{args.connect}: the hostile clients speak to loopback only")
    conf = zenoh.Config.from_file(args.zenoh_config) if args.zenoh_config else zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return zenoh.open(conf)


class Attack:
    """Counts what it sent and stops after `count` (0: until SIGTERM)."""

    def __init__(self, count: int) -> None:
        self.count, self.sent = count, 0
        self.done = threading.Event()
        self.lock = threading.Lock()

    def put(self, pub: zenoh.Publisher, payload: bytes) -> None:
        with self.lock:
            if self.done.is_set():
                return
            pub.put(payload)
            self.sent += 1
            if self.count and self.sent >= self.count:
                self.done.set()


def forged_tick(real: wire.Tick, n_targets: int, arena: float) -> wire.Tick:
    """The tick after `real`, consistent with it: nobody covered, every
    agent engaged in a corner, the running sums carried on."""
    ids = real.ids
    return wire.Tick(
        t=real.t + 1, ids=ids, x=(0.0,) * (2 * len(ids)), s=(True,) * len(ids), y=real.y,
        covered=(False,) * n_targets, engaged=len(ids), covered_sum=real.covered_sum,
        engaged_sum=real.engaged_sum + len(ids),
        steps=real.steps + 1, late=(), duration=0.001, lockstep=real.lockstep, final=False,
        dropped=real.dropped,
    )  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("attack", choices=("ticks", "refuse", "cmd", "state", "obs"))
    ap.add_argument("--connect", required=True)
    ap.add_argument("--zenoh-config", help="an insider's credentials (zswarm up --secure's agent<i>.json5)")
    ap.add_argument("--swarm", required=True)
    ap.add_argument("--n", type=int, required=True, help="N, the swarm's agents")
    ap.add_argument("--arena", type=float, required=True)
    ap.add_argument("--targets", type=int, default=1, help="J, the swarm's targets")
    ap.add_argument("--steps", type=int, default=2**40, help="the run's ticks (forged ones stay before it)")
    ap.add_argument("--id", type=int, default=0, help="the agent attacked, or the insider's own id")
    ap.add_argument("--count", type=int, default=0, help="stop after this many messages (0: never)")
    ap.add_argument("--params", help="refuse: the run's parameters as JSON, for its Info answer")
    ap.add_argument("--ahead", type=int, default=2, help="ticks: forge this many ticks past each real one")
    args = ap.parse_args()
    keys = wire.Keys(args.swarm)
    attack = Attack(args.count)
    signal.signal(signal.SIGTERM, lambda *_: attack.done.set())
    me, n, arena = args.id, args.n, args.arena
    held: list[object] = []
    with session(args) as s:
        if args.attack == "ticks":
            pub = s.declare_publisher(keys.tick, congestion_control=zenoh.CongestionControl.BLOCK)

            def on_tick(sample: zenoh.Sample) -> None:
                try:
                    real = wire.decode_tick(sample.payload.to_bytes(), arena, n, args.targets)
                except wire.WireError:
                    return  # ours, or a forger's like us
                # The first of them may come after the world's own, the next cannot.
                for _ in range(args.ahead):
                    if real.t + 2 >= args.steps or real.final:
                        break
                    real = forged_tick(real, args.targets, arena)
                    attack.put(pub, real.encode())

            # Only the world's: its own forged ticks would breed more.
            held.append(s.declare_subscriber(keys.tick, on_tick, allowed_origin=zenoh.Locality.REMOTE))
        elif args.attack == "refuse":
            state_pub = s.declare_publisher(keys.state(me), congestion_control=zenoh.CongestionControl.BLOCK)
            cmd_pub = s.declare_publisher(keys.cmd(me), congestion_control=zenoh.CongestionControl.BLOCK)

            def on_obs(sample: zenoh.Sample) -> None:
                try:
                    obs = wire.decode_obs(sample.payload.to_bytes(), me, arena, n, args.targets)
                except wire.WireError:
                    return
                # A fresh sighting twice rho (arena / 25) from its own pose: no agent sights that far.
                x = (arena / 2, arena / 2)
                far = (arena / 2 + 2 * arena / 25, arena / 2, obs.t)
                attack.put(state_pub, wire.State(obs.t, me, x, 2.0, True, far, far).encode())
                cmd_pub.put(wire.Cmd(obs.t, me, (0.0, 0.0), True).encode())

            held.append(s.declare_subscriber(keys.obs(me), on_obs))
            if args.params:  # it answers the parameter check as an agent does: the world admits no other
                answer = lifecycle.info_answer(f"agent/{me}", Params.from_dict(json.loads(args.params)))

                def on_info(query: zenoh.Query) -> None:
                    query.reply(query.key_expr, answer(b"")[0])
                    query.drop()

                held.append(s.declare_queryable(keys.info(f"agent/{me}"), on_info))
            held.append(s.liveliness().declare_token(keys.agent_alive(me)))
        else:
            leaf = {"cmd": keys.cmd(me), "state": keys.state(me), "obs": keys.obs(me)}[args.attack]
            pub = s.declare_publisher(leaf, congestion_control=zenoh.CongestionControl.BLOCK)
            where = [(arena / 2, arena / 2)]

            def on_real_tick(sample: zenoh.Sample) -> None:
                try:
                    real = wire.decode_tick(sample.payload.to_bytes(), arena, n, args.targets)
                except wire.WireError:
                    return
                if me in real.ids:
                    q = real.ids.index(me)
                    where[0] = (real.x[2 * q], real.x[2 * q + 1])

            def on_roster(sample: zenoh.Sample) -> None:
                try:
                    roster = wire.decode_roster(sample.payload.to_bytes(), n)
                except wire.WireError:
                    return
                t, x = roster.t, where[0]
                msg: wire.Cmd | wire.State | wire.Obs
                if args.attack == "cmd":
                    msg = wire.Cmd(t, me, (0.0, 0.0), False)
                elif args.attack == "state":
                    msg = wire.State(t, me, x, 2.0, True, (*x, t), (*x, t))
                else:
                    msg = wire.Obs(t, me, x, (), roster.ids, True, roster.lockstep, 0.5)
                attack.put(pub, msg.encode())

            held.append(s.declare_subscriber(keys.tick, on_real_tick))
            held.append(s.declare_subscriber(keys.roster, on_roster))
        print("ready", flush=True)
        attack.done.wait()
        for h in held:
            h.undeclare()  # type: ignore[attr-defined]
    print(f"sent {attack.sent}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
