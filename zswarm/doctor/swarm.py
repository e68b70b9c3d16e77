"""The router and the swarm behind it: whether the router is reachable and a
Zenoh session opens, the processes alive, their versions and their clocks."""

from __future__ import annotations

import argparse
import platform
import socket
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from zswarm import wire
from zswarm.doctor.report import Check, fail, ok, skip, warn
from zswarm.net import lifecycle, zconfig
from zswarm.version import __version__


def endpoint_address(endpoint: str) -> tuple[str, str, int] | None:
    """(protocol, host, port) of a ``tcp/`` or ``tls/`` endpoint; None for others."""
    proto, _, rest = endpoint.partition("/")
    rest = rest.split("#", 1)[0].split("?", 1)[0]
    host, sep, port = rest.rpartition(":")
    if proto not in ("tcp", "tls") or not sep or not port.isdigit():
        return None
    return proto, host.strip("[]"), int(port)


def check_tcp(endpoint: str, timeout: float) -> Check:
    """Whether a TCP connection to the endpoint gets through, in words."""
    addr = endpoint_address(endpoint)
    if addr is None:
        return skip("reach", f"{endpoint}: only tcp/ and tls/ endpoints are tried at the socket level")
    _, host, port = addr
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return ok("reach", f"{host}:{port} accepts TCP connections")
    except socket.gaierror:
        return fail("reach", f"cannot resolve the host name {host!r}: a typo, or no name service")
    except ConnectionRefusedError:
        return fail("reach", f"nothing listens on {host}:{port} (connection refused): is the router "
                             "running, and on this port?")  # fmt: skip
    except TimeoutError:
        return fail("reach", f"no answer from {host}:{port} within {timeout:g} s: a wrong address, a "
                             "firewall, or the host is down")  # fmt: skip
    except OSError as exc:
        return fail("reach", f"cannot reach {host}:{port}: {exc.strerror or exc}")


def doctor_config(args: argparse.Namespace) -> Any:
    """A client session that gives up after `--connect-timeout` instead of retrying forever."""
    client = argparse.Namespace(**{**vars(args), "mode": "client", "listen": None})
    return zconfig.zenoh_config(client)


def alive_tokens(session: Any, keys: wire.Keys, timeout: float) -> list[str]:
    """The liveliness tokens the session can see: every swarm's, and this swarm's.

    On a secure router the monitor's credentials may list only their own
    swarm's tokens, so a query on `zswarm/**` gets nothing there; both are
    asked at once.
    """
    asks = [session.liveliness().get(key, timeout=timeout) for key in ("zswarm/**", keys.all_alive)]
    return sorted({str(r.ok.key_expr) for ask in asks for r in ask if r.ok is not None})


def open_session(args: argparse.Namespace) -> tuple[Any, Check]:
    """(session or None, the check saying how it went)."""
    import zenoh

    endpoints = args.connect or [zconfig.DEFAULT_ENDPOINT]
    try:
        session = zenoh.open(doctor_config(args))
    except Exception as exc:
        why = str(exc).split(" at /", 1)[0].rstrip(".")  # Zenoh appends where in its source it failed
        return None, fail("router", f"no Zenoh session with {', '.join(endpoints)}: {why}. If the router "
                                    "wants TLS or a password, give them with --zenoh-config")  # fmt: skip
    routers = [str(z) for z in session.info.routers_zid()]
    if not routers:
        session.close()
        return None, fail("router", f"a session opened but no router is behind {', '.join(endpoints)}")
    return session, ok("router", f"connected to router {routers[0]} at {', '.join(endpoints)}")


# ---------------------------------------------------------------- the swarm


def alive_sources(keys: Iterable[str], swarm: str) -> dict[str, list[str]]:
    """The processes of each swarm from token keys ``zswarm/<swarm>/<source>/alive``."""
    out: dict[str, list[str]] = {}
    for key in keys:
        parts = key.split("/")
        if len(parts) >= 4 and parts[0] == "zswarm" and parts[-1] == "alive":
            out.setdefault(parts[1], []).append("/".join(parts[2:-1]))
    for sources in out.values():
        sources.sort()
    return out


def _ranges(ids: list[int]) -> str:
    spans: list[str] = []
    for i in sorted(ids):
        if spans and i == int(spans[-1].split("-")[-1]) + 1:
            spans[-1] = f"{spans[-1].split('-')[0]}-{i}"
        else:
            spans.append(str(i))
    return ", ".join(spans)


def check_alive(by_swarm: dict[str, list[str]], swarm: str, n_agents: int | None) -> list[Check]:
    sources = by_swarm.get(swarm, [])
    if not sources:
        others = sorted(s for s in by_swarm if s != swarm)
        hint = f"; the router carries swarms {', '.join(others)}: is --swarm right?" if others else ""
        return [warn("alive", f"nothing is alive on swarm {swarm!r}{hint}")]
    agents = sorted(int(s.split("/")[1]) for s in sources if s.startswith("agent/"))
    others = [s for s in sources if not s.startswith("agent/")]
    text = ", ".join(others + ([f"agents {_ranges(agents)} ({len(agents)})"] if agents else []))
    out = [ok("alive", f"on swarm {swarm!r}: {text}")]
    if "world" not in others:
        out.append(warn("alive", f"no world is alive on swarm {swarm!r}: nothing moves until one starts"))
    if n_agents is not None:
        missing = sorted(set(range(n_agents)) - set(agents))
        extra = [i for i in agents if i >= n_agents]
        if missing:
            out.append(warn("alive", f"agents {_ranges(missing)} of {n_agents} are not alive"))
        if extra:
            out.append(warn("alive", f"agents {_ranges(extra)} are alive but outside --agents {n_agents}"))
    return out


@dataclass(frozen=True)
class Reply:
    info: wire.Info
    asked: float  # this host's clock when the query left
    received: float  # and when the reply came


def check_versions(
    replies: list[Reply], alive: list[str], swarm: str = "", timeout: float | None = None
) -> list[Check]:
    mine = f"zswarm {__version__}, wire {wire.VERSION}, eclipse-zenoh {lifecycle.zenoh_version()}"
    out = [ok("versions", f"this host: {mine}, Python {platform.python_version()}")]
    on = f" on swarm {swarm!r}" if swarm else ""
    if not replies and not alive:
        out.append(skip("versions", f"nothing is alive{on}, so no process was asked (the alive check says "
                                    "which swarms the router carries)"))  # fmt: skip
        return out
    if not replies:
        within = f" within {timeout:g} s" if timeout is not None else ""
        text = (f"{len(alive)} process(es) are alive{on} but none answered the info query{within}: a zswarm "
                "older than the query, or the router's rules do not let this session ask (give the monitor's "
                "--zenoh-config)")  # fmt: skip
        out.append(warn("versions", text))
        return out
    wires = sorted({r.info.wire for r in replies})
    packages = sorted({r.info.zswarm for r in replies})
    zenohs = sorted({r.info.zenoh for r in replies})
    if len(wires) > 1:
        by = {w: [r.info.source for r in replies if r.info.wire == w] for w in wires}
        text = "; ".join(f"wire {w}: {', '.join(s)}" for w, s in by.items())
        out.append(fail("versions", f"two wire versions on one swarm, which ignore each other: {text}"))
    elif wires != [wire.VERSION]:
        out.append(warn("versions", f"the swarm speaks wire {wires[0]}, this host {wire.VERSION}"))
    if len(packages) > 1 or len(zenohs) > 1:
        out.append(warn("versions", f"mixed versions: zswarm {', '.join(packages)}; "
                                    f"eclipse-zenoh {', '.join(zenohs)}"))  # fmt: skip
    if len(wires) == 1 and len(packages) == 1 and len(zenohs) == 1:
        out.append(ok("versions", f"{len(replies)} processes run zswarm {packages[0]}, wire {wires[0]}, "
                                  f"eclipse-zenoh {zenohs[0]}"))  # fmt: skip
    silent = sorted(set(alive) - {r.info.source for r in replies})
    if silent:
        out.append(warn("versions", f"alive but silent to the info query: {', '.join(silent)}"))
    return out


@dataclass(frozen=True)
class Offset:
    who: str
    offset: float  # seconds their clock is ahead of this host's
    error: float  # at most this far off (half the round trip); inf when one-way
    how: str


def offsets_from_replies(replies: list[Reply]) -> list[Offset]:
    return [Offset(f"{r.info.source} on {r.info.host}", r.info.wall - (r.asked + r.received) / 2,
                   (r.received - r.asked) / 2, "info query") for r in replies]  # fmt: skip


def check_clocks(offsets: list[Offset], warn_s: float, alive: bool = True) -> list[Check]:
    if not offsets and not alive:
        return [skip("clocks", "nothing is alive on the swarm: no clock to compare")]
    if not offsets:
        return [warn("clocks", "no message carried another host's wall time: no offset measured")]
    out = []
    # The best estimate from each: the round trip with the least error; of
    # one-way readings (offset minus a delay >= 0), the largest.
    best: dict[str, Offset] = {}
    for o in offsets:
        b = best.get(o.who)
        if b is None or (o.error < b.error if o.error != float("inf") else o.offset > b.offset):
            best[o.who] = o
    for o in sorted(best.values(), key=lambda o: -abs(o.offset)):
        bound = f" ± {o.error * 1e3:.1f} ms" if o.error != float("inf") else " (includes the one-way delay)"
        text = f"{o.who} is {o.offset * 1e3:+.1f} ms{bound} from this host ({o.how})"
        if abs(o.offset) > warn_s:
            out.append(warn("clocks", f"{text}: logs and ROS stamps from there are off; run NTP or chrony"))
        else:
            out.append(ok("clocks", text))
    return out


def ask_info(session: Any, keys: wire.Keys, timeout: float) -> list[Reply]:
    import zenoh

    asked = time.time()
    out = []
    for reply in session.get(keys.all_info, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE):
        received = time.time()
        if reply.ok is None:
            continue
        try:
            out.append(Reply(wire.decode_info(reply.ok.payload.to_bytes()), asked, received))
        except wire.WireError:
            continue
    return out


def listen(session: Any, keys: wire.Keys, seconds: float) -> list[Offset]:
    """Offsets from the Events heard (their wall) and the router's timestamps on Ticks."""
    lock = threading.Lock()
    heard: list[Offset] = []

    def on_event(sample: Any) -> None:
        now = time.time()
        try:
            event = wire.decode_event(sample.payload.to_bytes(), keys.event_source(str(sample.key_expr)))
        except wire.WireError:
            return
        with lock:
            heard.append(Offset(event.source, event.wall - now, float("inf"), "an Event's wall"))

    def on_tick(sample: Any) -> None:
        now = time.time()
        ts = sample.timestamp
        if ts is not None:
            with lock:
                heard.append(Offset(f"zenoh node {ts.get_id()} (the router)",
                                    ts.get_time_as_ntp64().as_nanos() / 1e9 - now, float("inf"),
                                    "its timestamp on a Tick"))  # fmt: skip

    subs = [
        session.declare_subscriber(keys.all_events, on_event),
        session.declare_subscriber(keys.tick, on_tick),
    ]
    time.sleep(seconds)
    for s in subs:
        s.undeclare()
    with lock:
        return list(heard)
