"""`zswarm topic list | info | echo | hz | bw | pub`: the keys of a running swarm, as `ros2 topic`.

``list`` shows every key that carries messages over `--window` and who
writes it, ``info KEY`` the message a key carries and its fields, ``echo``
the decoded messages, ``hz`` and ``bw`` a key's rate and bandwidth, and
``pub`` publishes a message given by its fields; every command takes
`--format json`. Subscribing to every key (``list``) takes the swarm's
control traffic too, for the window only: the callbacks only count.
docs/monitoring.md, "Terminal tools".
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from typing import Any

from zswarm import wire
from zswarm.inspect import session
from zswarm.inspect.decode import Decoder, absolute, message_name, writer
from zswarm.net import signals
from zswarm.net.transport import QoS
from zswarm.params import ParamError
from zswarm.wire import schema


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")

    def action(name: str, text: str, key: bool = True) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=text, description=text)
        if key:
            p.add_argument("key", help="a key or key expression, relative to the swarm (world/tick) or whole")
        return p

    p = action("list", "the keys alive on the swarm and who writes them", key=False)
    p.add_argument("--window", type=float, default=1.0, help="seconds to listen (default 1)")
    p = action("info", "the message a key carries, its fields, its writers and its rate")
    p.add_argument("--window", type=float, default=1.0, help="seconds to listen (default 1)")
    p = action("echo", "decoded messages on a key, one line each")
    p.add_argument("--count", type=int, default=0, help="stop after this many messages (default: never)")
    p.add_argument("--timeout", type=float, default=0.0, help="give up after S seconds (default: never)")
    for name, text in (("hz", "rates and sizes of a key"), ("bw", "the bandwidth of a key")):
        p = action(name, text)
        p.add_argument("--window", type=float, default=5.0, help="seconds of the sliding window (default 5)")
        p.add_argument("--period", type=float, default=1.0, help="seconds between reports (default 1)")
        p.add_argument("--reports", type=int, default=0, help="stop after this many reports (default: never)")
    p = action("pub", "publish a test message on a key, given as its fields by name")
    p.add_argument(
        "data", help="the message's fields as JSON, as `echo --format json` prints them: '{\"t\": 1, ...}'"
    )
    p.add_argument("--times", type=int, default=1, help="publish it this many times (default 1)")
    p.add_argument("--rate", type=float, default=1.0, help="times a second (default 1)")
    for p in sub.choices.values():
        session.add_format(p)
        session.add_arguments(p)


def _positive(value: float, flag: str) -> None:
    if not value > 0:
        raise ParamError(f"{flag}={value} is not allowed: a positive number of seconds")


def _natural(key: str) -> tuple[Any, ...]:
    """Sort agent/10 after agent/9."""
    return tuple((0, int(c), "") if c.isdigit() else (1, 0, c) for c in key.split("/"))


def _say(args: argparse.Namespace, text: str, record: dict[str, Any]) -> None:
    if args.format == "json":
        session.emit(record)
    else:
        print(text, flush=True)


def listen(
    args: argparse.Namespace, expr: str, seconds: float
) -> tuple[dict[str, int], dict[str, int], set[str]]:
    """(messages by key, bytes by key, tokens alive) heard on `expr` in `seconds`."""
    keys = wire.Keys(args.swarm)
    lock = threading.Lock()
    count: Counter[str] = Counter()
    size: Counter[str] = Counter()
    tokens: set[str] = set()

    def on_sample(key: str, raw: bytes) -> None:
        with lock:
            count[key] += 1
            size[key] += len(raw)

    def on_token(key: str, present: bool) -> None:
        with lock:
            (tokens.add if present else tokens.discard)(key)

    with session.transport(args, f"topic {args.action}") as t:
        t.subscribe(expr, on_sample)
        t.follow(keys.all_alive, on_token)
        time.sleep(seconds)
        with lock:
            return dict(count), dict(size), set(tokens)


def list_keys(args: argparse.Namespace) -> int:
    _positive(args.window, "--window")
    keys = wire.Keys(args.swarm)
    seen, bytes_, alive = listen(args, f"{keys.root}/**", args.window)
    alive_writers = {writer(keys, k) for k in alive}
    ordered = sorted(seen, key=_natural)
    if args.format == "json":
        for key in ordered:
            w = writer(keys, key)
            session.emit(
                {
                    "key": key,
                    "message": message_name(key),
                    "writer": w,
                    "writer_alive": w in alive_writers,
                    "messages": seen[key],
                    "mean_bytes": round(bytes_[key] / seen[key]),
                    "rate_hz": seen[key] / args.window,
                }
            )
        for key in sorted(alive, key=_natural):
            session.emit({"token": key, "writer": writer(keys, key)})
        return 0
    rows: list[tuple[str, ...]] = [("KEY", "MESSAGE", "WRITER", "WRITER ALIVE", "MSGS", "MEAN BYTES")]
    for key in ordered:
        w = writer(keys, key)
        rows.append((key, message_name(key), w, "yes" if w in alive_writers else "no", str(seen[key]),
                     str(round(bytes_[key] / seen[key]))))  # fmt: skip
    print(f"swarm {args.swarm!r}: {len(seen)} keys with messages in {args.window:g} s")
    print(columns(rows))
    print(f"\nliveliness tokens ({len(alive)}):")
    for key in sorted(alive, key=_natural):
        print(f"  {key}")
    return 0


def columns(rows: Sequence[tuple[str, ...]]) -> str:
    """Rows as aligned columns (the first row the header)."""
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    return "\n".join("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip() for r in rows)


def info(args: argparse.Namespace) -> int:
    _positive(args.window, "--window")
    keys = wire.Keys(args.swarm)
    expr = absolute(keys, args.key)
    name = message_name(expr)
    msg = schema.BY_NAME.get(name)
    seen, bytes_, alive = listen(args, expr, args.window)
    writers = sorted({writer(keys, k) for k in seen}, key=_natural)
    alive_writers = {writer(keys, k) for k in alive}
    fields = [{"name": f.name, "type": schema._type_text(f.schema), "optional": f.optional, "text": f.text}
              for f in (msg.fields if msg else ())]  # fmt: skip
    n = sum(seen.values())
    record = {
        "key": expr,
        "message": name,
        "kind": msg.kind if msg else None,
        "fields": fields,
        "writers": writers,
        "writers_alive": [w for w in writers if w in alive_writers],
        "keys": len(seen),
        "messages": n,
        "rate_hz": n / args.window,
        "mean_bytes": round(sum(bytes_.values()) / n) if n else None,
    }
    if args.format == "json":
        session.emit(record)
        return 0
    print(f"key: {expr}")
    print(f"message: {name}" + (f" (kind {msg.kind}, wire version {wire.VERSION})" if msg else
                                " (no message of the swarm's grammar)"))  # fmt: skip
    print(f"writers: {', '.join(writers) or 'none heard'}" + (
        f" (alive: {', '.join(record['writers_alive']) or 'none'})" if writers else ""))  # fmt: skip
    print(f"heard: {n} messages on {len(seen)} key(s) in {args.window:g} s, {n / args.window:.1f} Hz"
          + (f", {record['mean_bytes']} B each on average" if n else ""))  # fmt: skip
    if fields:
        print("fields (docs/wire.schema.json):")
        print(
            columns(
                [
                    ("  NAME", "TYPE", "MEANING"),
                    *(
                        (
                            f"  {f['name']}",
                            str(f["type"]),
                            str(f["text"]) + (" (attestation only)" if f["optional"] else ""),
                        )
                        for f in fields
                    ),
                ]
            )
        )
    return 0


def echo(args: argparse.Namespace) -> int:
    if args.count < 0:
        raise ParamError(f"--count={args.count} is not allowed: at least 0")
    keys = wire.Keys(args.swarm)
    decoder = Decoder(keys, session.params(args))
    expr = absolute(keys, args.key)
    lines: deque[str] = deque()
    cond = threading.Condition()
    shown = 0
    as_json = args.format == "json"

    def on_sample(key: str, raw: bytes) -> None:
        # Decoded here: echo is for reading, not for speed.
        text = (
            json.dumps(decoder.record(key, raw), separators=(",", ":")) if as_json else decoder.line(key, raw)
        )
        with cond:
            lines.append(text)
            cond.notify()

    end = time.monotonic() + args.timeout if args.timeout > 0 else None
    with session.transport(args, f"topic {args.action}") as t:
        t.subscribe(expr, on_sample)
        agree = session.agreement(args, t, "topic")
        while not (args.count and shown >= args.count):
            agree()
            with cond:
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    break
                if not lines:
                    signals.wait(cond, 0.25 if left is None else min(left, 0.25))
                batch = list(lines)
                lines.clear()
            for text in batch[: args.count - shown if args.count else None]:
                print(text, flush=True)
                shown += 1
    if args.count and shown < args.count:
        text = f"{expr}: {shown} of {args.count} messages in {args.timeout:g} s"
        _say(args, text, {"key": expr, "timeout": args.timeout, "messages": shown, "wanted": args.count})
        return 1
    return 0


def window_record(expr: str, samples: list[tuple[float, int, str]], span: float) -> dict[str, Any]:
    """The numbers of one report over the window's samples (receipt time,
    size, key), `span` the seconds the window covers: the window's length,
    or, while it fills, the time listened so far."""
    sizes = [s[1] for s in samples]
    out: dict[str, Any] = {
        "key": expr,
        "window_s": round(span, 3),
        "messages": len(samples),
        "keys": len({s[2] for s in samples}),
        "bytes_per_s": sum(sizes) / span if span > 0 else None,
    }
    out["bytes"] = {"mean": statistics.fmean(sizes), "min": min(sizes), "max": max(sizes)} if sizes else None
    if len(samples) < 2:
        out["rate_hz"], out["interval_ms"] = None, None
        return out
    times = [s[0] for s in samples]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    out["rate_hz"] = (len(samples) - 1) / (times[-1] - times[0]) if times[-1] > times[0] else float("inf")
    out["interval_ms"] = {
        "min": min(gaps) * 1e3,
        "max": max(gaps) * 1e3,
        "std": statistics.pstdev(gaps) * 1e3,
    }
    return out


def report(expr: str, samples: list[tuple[float, int, str]], span: float) -> str:
    """One report of `hz` as a line of text (`window_record`'s numbers)."""
    r = window_record(expr, samples, span)
    if r["rate_hz"] is None:
        return f"{expr}: {len(samples)} message(s) in the last {span:g} s"
    i, b, keys = r["interval_ms"], r["bytes"], r["keys"]
    return (
        f"{expr}: rate {r['rate_hz']:.1f} Hz over {len(samples)} msgs ({keys} key{'s' if keys > 1 else ''})  "
        f"interval min {i['min']:.2f} ms max {i['max']:.2f} ms std {i['std']:.2f} ms  "
        f"size mean {b['mean']:.0f} B min {b['min']} B max {b['max']} B  "
        f"{r['bytes_per_s'] / 1e3:.1f} kB/s"
    )


def bw_report(expr: str, samples: list[tuple[float, int, str]], span: float) -> str:
    """One report of `bw` as a line of text, as `ros2 topic bw` words it."""
    r = window_record(expr, samples, span)
    if not samples:
        return f"{expr}: no message in the last {span:g} s"
    b = r["bytes"]
    return (
        f"{expr}: {r['bytes_per_s'] / 1e3:.2f} kB/s from {len(samples)} messages in {span:g} s  "
        f"size mean {b['mean'] / 1e3:.2f} kB min {b['min'] / 1e3:.2f} kB max {b['max'] / 1e3:.2f} kB"
    )


def windowed(
    args: argparse.Namespace, text: Callable[[str, list[tuple[float, int, str]], float], str]
) -> int:
    """`hz` and `bw`: a report every period over the samples of the sliding window."""
    _positive(args.window, "--window")
    _positive(args.period, "--period")
    if args.reports < 0:
        raise ParamError(f"--reports={args.reports} is not allowed: at least 0")
    keys = wire.Keys(args.swarm)
    expr = absolute(keys, args.key)
    lock = threading.Lock()
    samples: deque[tuple[float, int, str]] = deque()
    clock = time.monotonic

    def on_sample(key: str, raw: bytes) -> None:
        with lock:
            samples.append((clock(), len(raw), key))

    done = 0
    with session.transport(args, f"topic {args.action}") as t:
        t.subscribe(expr, on_sample)
        agree = session.agreement(args, t, "topic")
        began = clock()
        while not (args.reports and done >= args.reports):
            time.sleep(args.period)
            agree()
            now = clock()
            with lock:
                while samples and samples[0][0] < now - args.window:
                    samples.popleft()
                window = list(samples)
            # Until the window has filled, it covers the time listened: the rate of bytes is then right too.
            span = min(args.window, now - began)
            _say(args, text(expr, window, span), window_record(expr, window, span))
            done += 1
    return 0


def publish(args: argparse.Namespace) -> int:
    if args.times < 1:
        raise ParamError(f"--times={args.times} is not allowed: at least 1")
    _positive(args.rate, "--rate")
    keys = wire.Keys(args.swarm)
    key = absolute(keys, args.key)
    if any(c in key for c in "*$?#"):
        raise ParamError(f"{key!r} is a key expression: topic pub puts on one key")
    secure = [ep for ep in args.connect or () if ep.startswith(("tls/", "quic/"))]
    if secure and not args.zenoh_config:
        raise ParamError(
            f"{secure[0]} is a secure swarm's router: topic pub needs credentials allowed to write {key} "
            "(--zenoh-config with a user the router's rules let put there; docs/deployment.md, Security)"
        )
    name = message_name(key)
    if name not in schema.BY_NAME:
        raise ParamError(f"{key!r} carries no message of the swarm's grammar (docs/wire.md, key grammar)")
    try:
        data = json.loads(args.data)
        raw = schema.from_object(name, data)
        Decoder(keys, session.params(args)).decode(key, raw)  # what the swarm's decoder would refuse, refused
    except ValueError as exc:  # bad JSON, or a WireError (a ValueError) naming the field
        raise ParamError(f"not a {name} for {key}: {exc}") from None
    with session.transport(args, "topic pub") as t:
        pub = t.publisher(key, QoS.CONTROL if name not in ("Tick", "Event", "Stats") else QoS.MONITOR)
        for q in range(args.times):
            if q:
                time.sleep(1.0 / args.rate)
            pub.put(raw)
        time.sleep(0.2)  # the last one leaves before the session closes
    _say(args, f"{key}: published a {name} ({len(raw)} B) {args.times} time(s)",
         {"key": key, "message": name, "bytes": len(raw), "times": args.times})  # fmt: skip
    return 0


def run(args: argparse.Namespace) -> int:
    actions: dict[str, Callable[[argparse.Namespace], int]] = {
        "list": list_keys, "info": info, "echo": echo, "pub": publish,
        "hz": lambda a: windowed(a, report), "bw": lambda a: windowed(a, bw_report),
    }  # fmt: skip
    return actions[args.action](args)
