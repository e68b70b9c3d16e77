"""`zswarm replay FILE --publish`: a recording said again on Zenoh, as the swarm said it.

This module owns how a recording goes back onto the network, as `ros2 bag
play` does for a bag: every recorded payload on its key, byte for byte
(the Ticks, Stats and Events; with a `--control` recording, every message),
and the liveliness tokens as they came and went, so that every live tool
(`topic`, `top`, `doctor`, the dashboard, `zswarm foxglove`, the ROS 2
bridge) works against it as against the run. It plays at the recorded pace
(the receipt times), `speed` times faster, or a tick at a time
(`--step`: Enter publishes the next tick's messages). Keys are moved to
the swarm id asked for (the recording's by default), nothing else is
changed. docs/monitoring.md, "Replay onto the network".
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import TextIO

from zswarm import wire
from zswarm.inspect.decode import message_name
from zswarm.net import lifecycle, zconfig
from zswarm.net.transport import Closeable, Publisher, QoS, Transport
from zswarm.params import ParamError
from zswarm.record.reader import Recording

# How each message travels, as its writer sends it (docs/wire.md).
QOS_OF = {"Tick": QoS.MONITOR, "Event": QoS.MONITOR, "Stats": QoS.STATS}
LINGER = 0.5  # seconds after the last payload before the tokens go: its delivery


@dataclass(frozen=True, slots=True)
class Item:
    ns: int  # when the recorder received it
    key: str  # relative to the swarm: "world/tick"
    raw: bytes | None  # None: a liveliness change
    present: bool
    tick: int | None  # the t of a Tick, else None


def items(rec: Recording) -> Iterator[Item]:
    """Everything a recording heard of its swarm, in order, keys relative to the swarm."""
    root = f"zswarm/{rec.swarm}/"
    for key, raw, present, ns in rec.samples():
        if not key.startswith(root):
            continue
        t = None
        if raw is not None and message_name(key) == "Tick":
            try:
                t = wire.tick_number(raw)
            except Exception:  # not a Tick array: published as it came all the same
                t = None
            t = t if type(t) is int else None
        yield Item(ns, key[len(root) :], raw, present, t)


def from_tick(stream: Iterable[Item], start: int | None) -> Iterator[Item]:
    """The items from the first Tick at `start` or later (the tokens before
    it too, so that who is alive is right when it begins)."""
    if start is None:
        yield from stream
        return
    begun = False
    held: list[Item] = []
    for it in stream:
        if not begun and it.tick is not None and it.tick >= start:
            begun = True
            yield from held
        if begun:
            yield it
        elif it.raw is None:
            held.append(it)


def ticks(stream: Iterable[Item]) -> Iterator[list[Item]]:
    """The items in groups that each end with a Tick (the last group may not)."""
    group: list[Item] = []
    for it in stream:
        group.append(it)
        if it.tick is not None:
            yield group
            group = []
    if group:
        yield group


class Player:
    """Publishes items on a transport under one swarm's keys, with the tokens they say."""

    def __init__(self, transport: Transport, swarm: str) -> None:
        self.transport = transport
        self.root = wire.Keys(swarm).root
        self.publishers: dict[str, Publisher] = {}
        self.tokens: dict[str, Closeable] = {}
        self.published = 0
        self.first_tick: int | None = None
        self.last_tick: int | None = None

    def put(self, it: Item) -> None:
        key = f"{self.root}/{it.key}"
        if it.raw is None:
            token = self.tokens.pop(key, None)
            if it.present:
                self.tokens[key] = token or self.transport.token(key)
            elif token is not None:
                token.close()
            return
        pub = self.publishers.get(key)
        if pub is None:
            qos = QOS_OF.get(message_name(key), QoS.CONTROL)
            pub = self.publishers[key] = self.transport.publisher(key, qos)
        pub.put(it.raw)
        self.published += 1
        if it.tick is not None:
            self.first_tick = it.tick if self.first_tick is None else self.first_tick
            self.last_tick = it.tick

    def close(self) -> None:
        for token in self.tokens.values():
            token.close()
        self.tokens.clear()


def paced(
    stream: Iterable[Item],
    speed: float,
    put: Callable[[Item], None],
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> None:
    """Each item at its recorded time since the first, divided by `speed`."""
    t0: float | None = None
    ns0 = 0
    for it in stream:
        if t0 is None:
            t0, ns0 = clock(), it.ns
        due = t0 + (it.ns - ns0) / 1e9 / speed
        wait = due - clock()
        if wait > 0:
            sleep(wait)
        put(it)


def stepped(stream: Iterable[Item], put: Callable[[Item], None], ask: Callable[[int | None], bool]) -> None:
    """A tick at a time: `ask(t)` before the group that ends with Tick t; False stops."""
    for group in ticks(stream):
        if not ask(group[-1].tick):
            return
        for it in group:
            put(it)


def _ask_stdin(inp: TextIO, out: TextIO) -> Callable[[int | None], bool]:
    def ask(t: int | None) -> bool:
        print(f"replay: Enter publishes tick {t}" if t is not None else "replay: Enter publishes the rest",
              file=out, flush=True)  # fmt: skip
        return inp.readline() != ""  # end of input: stop

    return ask


def run(args: argparse.Namespace) -> int:
    rec = Recording(args.file)
    if not (args.speed > 0):
        raise ParamError(f"--speed={args.speed} is not allowed: a positive factor")
    args.swarm = args.swarm or rec.swarm
    wire.check_swarm(args.swarm)
    zconfig.check_zenoh_arguments(args)
    stream = from_tick(items(rec), args.start)

    def body(shell: lifecycle.Shell) -> int:
        player = Player(shell.open_transport(), args.swarm)
        shell.at_end(player.close)  # the tokens go before the session
        print("ready", flush=True)
        lifecycle.log("replay", f"publishing {args.file} (swarm {rec.swarm!r}) on swarm {args.swarm!r}")

        def put(it: Item) -> None:
            shell.watch.check()
            player.put(it)

        if args.step:
            stepped(stream, put, _ask_stdin(sys.stdin, sys.stderr))
        else:
            paced(stream, args.speed, put)
        time.sleep(LINGER)
        lifecycle.log("replay", f"published {player.published} payloads, ticks {player.first_tick} to "
                                f"{player.last_tick}")  # fmt: skip
        return 0

    return lifecycle.run_process(args, "replay", body)
