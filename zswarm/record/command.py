"""`zswarm record FILE`: write a running swarm into an MCAP file.

It attaches to a swarm like the monitor and writes every Tick, Stats and
Event payload as it came (`--control` adds every other key), the liveliness
changes, and Foxglove's scene and plots of each tick (`zswarm.record.scene`),
with the parameters and the swarm id in the metadata record ``zswarm``. It
ends after the world's final tick (unless `--keep-going`), and on Ctrl-C or
SIGTERM it closes the file properly first. docs/monitoring.md, "Recording
and replay".
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import foxglove
from foxglove.mcap import MCAPWriteOptions

from zswarm import wire
from zswarm.net import lifecycle, zconfig
from zswarm.net.agreement import check_world
from zswarm.params import ParamError, Params, add_param_arguments, params_from_args
from zswarm.record.builder import FrameBuilder
from zswarm.record.feed import Feed, Sample
from zswarm.record.scene import METADATA, Channels

PROFILE = "zswarm"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", metavar="FILE", help="the MCAP file to write (.mcap)")
    parser.add_argument("--overwrite", action="store_true", help="replace FILE if it exists")
    parser.add_argument(
        "--control", action="store_true",
        help="also record every control message (Obs, State, Cmd, Roster, Bundle): larger, complete",
    )  # fmt: skip
    parser.add_argument("--keep-going", action="store_true", help="do not stop after the world's final tick")
    parser.add_argument(
        "--linger", type=float, default=0.5, metavar="S",
        help="after the final tick, keep recording this long for late events (default 0.5)",
    )  # fmt: skip
    lifecycle.add_sched_argument(parser, "batch")
    zconfig.add_zenoh_arguments(parser, connect_timeout=zconfig.TOOL_CONNECT_TIMEOUT)
    add_param_arguments(parser)


def metadata(params: Params, swarm: str, control: bool) -> dict[str, str]:
    return {"swarm": swarm, "params": json.dumps(params.to_dict(), sort_keys=True),
            "wire_version": str(wire.VERSION), "control": str(control).lower(),
            "started": repr(time.time())}  # fmt: skip


class Recorder:
    """Writes samples into the channels, and builds the frames for the scene."""

    def __init__(self, channels: Channels, builder: FrameBuilder) -> None:
        self.channels, self.builder = channels, builder
        self.samples = 0

    def write(self, s: Sample) -> None:
        self.samples += 1
        if s.raw is None:
            self.channels.token(s.key, s.present, s.ns)
            return
        self.channels.payload(s.key, s.raw, s.ns)
        if s.key.endswith("/event"):
            event = self.builder.event(s.key, s.raw)
            if event is not None:
                self.channels.event(event, s.ns)
            return
        frame = self.builder.feed(s.key, s.raw, s.ns / 1e9)
        if frame is not None:
            self.channels.frame(frame, s.ns)


def run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    zconfig.check_zenoh_arguments(args)
    if args.linger < 0:
        raise ParamError(f"--linger={args.linger} is not allowed: at least 0")
    path = Path(args.out)
    if path.exists() and not args.overwrite:
        raise ParamError(f"{path} exists: pass --overwrite to replace it")

    def body(shell: lifecycle.Shell) -> int:
        path.parent.mkdir(parents=True, exist_ok=True)
        context = foxglove.Context()
        writer = foxglove.open_mcap(path, allow_overwrite=True, context=context,
                                    writer_options=MCAPWriteOptions(profile=PROFILE))  # fmt: skip
        shell.at_end(writer.close)  # after the transport: no sample is written then
        writer.write_metadata(METADATA, metadata(params, args.swarm, args.control))
        recorder = Recorder(Channels(context, raw=True), FrameBuilder(params, args.swarm))
        transport = shell.open_transport()
        check_world(transport, wire.Keys(args.swarm), params, "this recorder", "record", watch=shell.watch)
        feed = Feed(transport, args.swarm, everything=args.control)
        print("ready", flush=True)
        lifecycle.log("record", f"recording swarm {args.swarm!r} into {path}")
        ends_at = None
        try:
            while ends_at is None or time.monotonic() < ends_at:
                sample = feed.get(timeout=0.1)
                if sample is not None:
                    recorder.write(sample)
                shell.watch.check()
                if ends_at is None and recorder.builder.final and not args.keep_going:
                    ends_at = time.monotonic() + args.linger
            while (sample := feed.get(timeout=0.0)) is not None:  # what came during the linger
                recorder.write(sample)
        finally:
            b = recorder.builder
            lifecycle.log("record", f"{b.ticks} ticks, {recorder.samples} samples into {path}"
                          + (f"; refused {b.drops.as_dict()}" if b.drops.total() else ""))  # fmt: skip
        return 0

    return lifecycle.run_process(args, "record", body)
