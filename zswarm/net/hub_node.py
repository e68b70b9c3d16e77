"""`zswarm hub`: each tick's agent states republished as one Bundle.

This module wires `hub_logic.HubLogic` to a transport: its publishers
(only under ``zswarm/<swarm>/hub/``), its subscriptions to the states and
the world's Roster, and its token. The bundle leaves from the callback
that brought the last awaited state (`reactor`). Agents started with
``--hub`` read directly whenever no hub is alive. docs/runtime.md, "The hub".
"""

from __future__ import annotations

import argparse
import threading
import time

from zswarm import wire
from zswarm.net import counters, lifecycle, zconfig
from zswarm.net.agreement import check_world
from zswarm.net.hub_logic import HubLogic
from zswarm.net.reactor import Clock, Reactor
from zswarm.net.transport import Publisher, QoS, Transport, TransportFactory
from zswarm.params import add_param_arguments, params_from_args


def configure(parser: argparse.ArgumentParser) -> None:
    counters.add_stats_argument(parser)
    zconfig.add_zenoh_arguments(parser)
    add_param_arguments(parser)


def wire_hub(logic: HubLogic, transport: Transport, log: Publisher, clock: Clock = time.monotonic) -> Reactor:
    r = Reactor(logic, transport, log, clock)
    keys = logic.keys
    r.publish(keys.hub_states, QoS.CONTROL)
    r.publish(keys.hub_stats, QoS.STATS)
    r.publish(logic.event_key, QoS.MONITOR)  # partial bundles, a quarantine it imposes (quarantine.py)
    transport.follow(keys.all_agent_alive, r.on_presence(logic.on_alive))
    transport.follow(keys.world_alive, r.on_presence(logic.on_world))
    transport.expect(keys.state(i) for i in range(logic.params.n_agents))
    transport.subscribe(keys.all_states, r.on(logic.on_state))
    transport.subscribe(keys.roster, r.on(logic.on_roster))
    transport.token(keys.hub_alive)
    return r


def run(
    args: argparse.Namespace, transport: TransportFactory | None = None, stop: threading.Event | None = None
) -> int:
    params = params_from_args(args)
    counters.check_stats_period(args)
    zconfig.check_zenoh_arguments(args)
    keys = wire.Keys(args.swarm)

    def body(shell: lifecycle.Shell) -> int:
        now = time.monotonic()
        logic = HubLogic(params, keys, now, args.stats_period, wall_offset=time.time() - now,
                         authenticated=zconfig.logs_in(args))  # fmt: skip
        shell.at_end(lambda: lifecycle.log("hub", f"stopped after {logic.bundles} bundle(s)"))
        transport = shell.open_transport(params=params)
        reactor = wire_hub(logic, transport, lifecycle.LogLines("hub"))
        check_world(transport, keys, params, "this hub", "hub", on_differ=reactor.fail)
        print(f"ready hub of swarm {args.swarm}", flush=True)
        lifecycle.log("hub", f"up on swarm {args.swarm!r}")
        reactor.serve(shell.watch.check)
        return 0

    return lifecycle.run_process(args, "hub", body, transport, stop)
