"""Launch plans: every process of a swarm, where it runs and its command line
(docs/deployment.md, "Launch files").

This module owns the plan (`Plan`, `Process`), read from a launch file (its
TOML format and validation: a bad plan is refused before anything starts,
with a message naming the entry and the field) or made from `zswarm up`'s
flags (`zswarm.launch.from_flags`), and each process's command line
(`argv`), from which its host, Zenoh mode, endpoints, swarm, lease,
parameters and flags follow. It opens no process and touches no network;
`zswarm.launch.start` runs a plan. Endpoints and security: docs/deployment.md,
"Peer mode" and "Security in a launch file".
"""

from __future__ import annotations

import socket
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from zswarm import wire
from zswarm.net import zconfig
from zswarm.params import ParamError, Params, read_text_file

if TYPE_CHECKING:
    from zswarm.launch.netns import Namespaces

MODES = ("routed", "peer")
SCOUTING = ("listed", "multicast")
SERVICES = ("world", "monitor", "hub")
# The kinds that log in with credentials of their own when secure (the
# dashboard and the recorder of `zswarm up` as read-only users).
USERS = ("router", *SERVICES, "agent", "dash", "record")
TOP_FIELDS = {
    "swarm", "mode", "lease_ms", "params", "host", "router", "peer", "process", "agents",
    "secure", "secure_dir",
}  # fmt: skip
HOST_FIELDS = {"name", "address"}
ROUTER_FIELDS = {"host", "port", "listen", "flags"}
PEER_FIELDS = {"port", "scouting", "interface"}
PROCESS_FIELDS = {"kind", "host", "flags", "listen"}
AGENTS_FIELDS = {"ids", "host", "flags"}
DEFAULT_ROUTER_PORT = 7447
DEFAULT_PEER_PORT = 7500
# Flags the plan sets itself: given in an entry's `flags` they would contradict it.
PLAN_FLAGS = {
    "--swarm", "--connect", "--listen", "--mode", "--lease-ms", "--scouting", "--scouting-interface",
    "--config", "--id", "--plan",
}  # fmt: skip
# Flags a secure plan sets itself: each process's credentials and the world's keys.
SECURE_FLAGS = {"--zenoh-config", "--sign-key", "--world-key"}


class LaunchError(ParamError):
    """A launch file that cannot run; the message names the entry and the field."""


@dataclass(frozen=True)
class Host:
    name: str
    address: str


LOCAL = Host("localhost", "127.0.0.1")  # this machine, in a plan made by a command (`zswarm up`'s flags)


@dataclass(frozen=True)
class Process:
    """One process of the plan: what it is, where it runs, its own flags."""

    name: str  # "router", "world", "monitor", "hub", "agent3"; under `zswarm up` also "dash", "record"
    kind: str  # the zswarm command: router, world, monitor, hub, agent (dash, record)
    host: str
    flags: tuple[str, ...] = ()
    agent_id: int | None = None
    listen: tuple[str, ...] = ()  # its own endpoints (the router's; a peer's)
    entry: str = ""  # where the plan names it, for messages
    connect: str | None = None  # where it reaches the router, if not where the others do
    prefix: tuple[str, ...] = ()  # what it runs under: ("ip", "netns", "exec", NS) in a namespace


@dataclass
class Plan:
    source: str
    swarm: str
    mode: str
    lease_ms: int
    params: Params
    params_file: Path | None  # the file of `params = "..."`; None for a [params] table
    params_table: dict[str, Any]
    hosts: dict[str, Host]
    processes: list[Process] = field(default_factory=list)
    scouting: str = "listed"
    interface: str | None = None
    secure_dir: Path | None = None  # with `secure = true`: the certificates, credentials and keys
    # Made by `zswarm up` from its flags only (a launch file has no field for them):
    connect: str | None = None  # where clients reach the router, said outright (`up --connect`, `--listen`)
    secure_fresh: bool = False  # the secure files are made anew at every start (`up --secure`)
    namespaces: Namespaces | None = None  # agents in network namespaces of their own, made at the start
    files: tuple[tuple[Path, str], ...] = ()  # files written before anything starts (the membership)
    path: Path | None = None  # the launch file read, copied into the run directory
    warning: str | None = None  # said at every start: an open swarm reachable beyond this machine

    @property
    def proto(self) -> str:
        """The link protocol of the plan's endpoints: TLS when secure."""
        return "tls" if self.secure_dir is not None else "tcp"

    def secure_argv(self, proc: Process) -> list[str]:
        """A secure plan's flags of a process: its own credentials, and the world's keys."""
        d = self.secure_dir
        if d is None:
            return []
        if proc.kind not in USERS:
            return []
        out = ["--zenoh-config", str(d / f"{proc.name}.json5")]
        if proc.kind == "world":
            out += ["--sign-key", str(d / "world-sign.key")]
        elif proc.kind in ("agent", "monitor"):  # adopt only attested sightings; log only signed ticks
            out += ["--world-key", str(d / "world-sign.pub")]
        return out

    def find(self, name: str) -> Process | None:
        return next((p for p in self.processes if p.name == name), None)

    def on_host(self, host: str) -> list[Process]:
        return [p for p in self.processes if p.host == host]

    def router(self) -> Process | None:
        return self.find("router")

    def router_endpoint(self) -> str | None:
        """Where clients reach the router (its host's address, its port)."""
        if self.connect is not None:
            return self.connect
        r = self.router()
        if r is None:
            return None
        return f"{self.proto}/{self.hosts[r.host].address}:{_port_of(r.listen[0])}"

    def endpoint_of(self, proc: Process) -> str | None:
        """Where the others reach this process in peer mode (None: a router, or scouting)."""
        return proc.listen[0] if proc.kind != "router" and proc.listen else None

    def zenoh_argv(self, proc: Process) -> list[str]:
        """The swarm, lease, mode and endpoints of a process."""
        out = ["--swarm", self.swarm, "--lease-ms", str(self.lease_ms)]
        router = self.router_endpoint()
        if proc.kind == "router":
            for ep in proc.listen:
                out += ["--listen", ep]
            return out
        if self.mode == "routed":
            where = proc.connect or router
            assert where is not None
            return [*out, "--mode", "client", "--connect", where]
        out += ["--mode", "peer"]
        for ep in proc.listen:
            out += ["--listen", ep]
        if self.scouting == "multicast":
            out += ["--scouting", "--scouting-interface", str(self.interface)]
        else:
            for other in self.processes:
                peer = self.endpoint_of(other)
                if other is not proc and peer is not None:
                    out += ["--connect", peer]
        if router is not None:
            out += ["--connect", router]
        return out

    def params_argv(self) -> list[str]:
        if self.params_file is not None:
            return ["--config", str(self.params_file)]
        out: list[str] = []
        for name, value in self.params_table.items():
            out += [f"--{name.replace('_', '-')}", str(value)]
        return out

    def argv(self, proc: Process) -> list[str]:
        """The process's command line (after ``zswarm``), everything spelled out."""
        out = [proc.kind]
        if proc.agent_id is not None:
            out += ["--id", str(proc.agent_id)]
        out += self.zenoh_argv(proc)
        if proc.kind != "router":
            out += self.params_argv()
        return [*out, *self.secure_argv(proc), *proc.flags]

    def this_host(self) -> str | None:
        """The host of the plan that is this machine: its name or one of its addresses."""
        if len(self.hosts) == 1:
            return next(iter(self.hosts))
        names = {socket.gethostname(), socket.getfqdn(), socket.gethostname().split(".")[0]}
        for host in self.hosts.values():
            if host.name in names:
                return host.name
        mine = _local_addresses()
        matches = [
            h.name for h in self.hosts.values() if h.address in mine and not h.address.startswith("127.")
        ]
        return matches[0] if len(matches) == 1 else None


def _local_addresses() -> set[str]:
    found: set[str] = set()
    try:
        for info in socket.getaddrinfo(socket.gethostname(), None):
            found.add(str(info[4][0]))
    except OSError:
        pass
    return found


def _port_of(endpoint: str) -> int:
    return int(endpoint.split("?")[0].rsplit(":", 1)[1])


# -- reading and checking ------------------------------------------------------


def _need(value: Any, kinds: type | tuple[type, ...], where: str, name: str, what: str) -> Any:
    if isinstance(value, bool) and bool not in (kinds if isinstance(kinds, tuple) else (kinds,)):
        raise LaunchError(f"{where}, field {name}: must be {what}, got {value!r}")
    if not isinstance(value, kinds):
        raise LaunchError(f"{where}, field {name}: must be {what}, got {value!r}")
    return value


def _fields(table: Any, allowed: set[str], where: str) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise LaunchError(f"{where}: must be a table, got {table!r}")
    extra = sorted(set(table) - allowed)
    if extra:
        raise LaunchError(f"{where}: unknown field {extra[0]!r} (fields: {', '.join(sorted(allowed))})")
    return table


def _flags(table: dict[str, Any], where: str) -> tuple[str, ...]:
    flags = table.get("flags", [])
    if not isinstance(flags, list) or not all(isinstance(f, str) for f in flags):
        raise LaunchError(
            f'{where}, field flags: must be a list of strings such as ["--rate", "10"], got {flags!r}'
        )
    for f in flags:
        if f.split("=", 1)[0] in PLAN_FLAGS:
            raise LaunchError(f"{where}, field flags: {f} is set by the plan itself (swarm, mode, lease, "
                              "endpoints, params, id), not in flags")  # fmt: skip
    return tuple(flags)


def _port(value: Any, where: str, name: str) -> int:
    port = _need(value, int, where, name, "a port number")
    if not 1 <= port <= 65535:
        raise LaunchError(f"{where}, field {name}: must be in [1, 65535], got {port}")
    return int(port)


def _endpoints(value: Any, where: str, name: str) -> tuple[str, ...]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not items or not all(isinstance(e, str) for e in items):
        raise LaunchError(
            f'{where}, field {name}: must be an endpoint or a list of them, e.g. "tcp/0.0.0.0:7447"'
        )
    for ep in items:
        try:
            zconfig.check_endpoint(ep, f"{where}, field {name}:", listen=True)
        except ParamError as exc:
            raise LaunchError(str(exc)) from None
    return tuple(items)


def _ids(value: Any, where: str, n_agents: int) -> list[int]:
    if isinstance(value, str):
        lo, sep, hi = value.partition("-")
        if not sep or not lo.strip().isdigit() or not hi.strip().isdigit():
            raise LaunchError(f'{where}, field ids: a range "A-B" or a list of ids, got {value!r}')
        ids = list(range(int(lo), int(hi) + 1))
    elif isinstance(value, list) and all(isinstance(i, int) and not isinstance(i, bool) for i in value):
        ids = list(value)
    else:
        raise LaunchError(f'{where}, field ids: a range "A-B" or a list of ids, got {value!r}')
    if not ids:
        raise LaunchError(f"{where}, field ids: names no agent")
    bad = [i for i in ids if not 0 <= i < n_agents]
    if bad:
        raise LaunchError(
            f"{where}, field ids: agent {bad[0]} does not exist (N = {n_agents}: ids 0..{n_agents - 1})"
        )
    return ids


def _host(value: Any, where: str, hosts: dict[str, Host], agent: int | None = None) -> str:
    name = _need(value, str, where, "host", "the name of a [[host]]")
    if agent is not None:
        name = name.replace("{id}", str(agent))
    if name not in hosts:
        raise LaunchError(f"{where}, field host: no [[host]] is named {name!r} (hosts: {', '.join(hosts)})")
    return str(name)


def _read_hosts(raw: Any, source: str) -> dict[str, Host]:
    if not isinstance(raw, list) or not raw:
        raise LaunchError(f"{source}: needs at least one [[host]] with a name and an address")
    hosts: dict[str, Host] = {}
    for n, table in enumerate(raw, 1):
        where = f"{source}: [[host]] number {n}"
        t = _fields(table, HOST_FIELDS, where)
        for key in ("name", "address"):
            if key not in t:
                raise LaunchError(f"{where}, field {key}: missing")
        name = _need(t["name"], str, where, "name", "a string")
        address = _need(t["address"], str, where, "address", "an IP address or host name")
        if not name or name in hosts:
            raise LaunchError(f"{where}, field name: {name!r} is empty or named twice")
        if not address or any(c in address for c in "/ "):
            raise LaunchError(f"{where}, field address: {address!r} is not an address such as 192.168.1.20")
        hosts[name] = Host(name, address)
    return hosts


def _read_params(data: dict[str, Any], base: Path, source: str) -> tuple[Params, Path | None, dict[str, Any]]:
    raw = data.get("params")
    if raw is None:
        raise LaunchError(f'{source}: field params: missing (a [params] table, or params = "params.toml")')
    try:
        if isinstance(raw, str):
            path = (base / raw).resolve()
            params = Params.from_toml(path)
            params.require_sync("a launch file")
            return params, path, {}
        if isinstance(raw, dict):
            params = Params.from_dict(dict(raw), source=f"{source} [params]")
            params.require_sync("a launch file")
            return params, None, dict(raw)
    except ParamError as exc:
        raise LaunchError(f"{source}: field params: {exc}") from None
    raise LaunchError(f"{source}: field params: a [params] table or the name of a TOML file, got {raw!r}")


LOOPBACK_HOSTS = ("localhost", "::1", "[::1]")


def is_loopback(address: str) -> bool:
    """Whether an address (or an endpoint's host part) is this machine's loopback."""
    return address.startswith("127.") or address in LOOPBACK_HOSTS


def endpoint_host(endpoint: str) -> str:
    """The host part of an endpoint such as tcp/10.0.0.5:7447 or tls/[::1]:7447."""
    return endpoint.split("/", 1)[-1].split("?")[0].rsplit(":", 1)[0]


def _beyond_loopback(data: dict[str, Any], hosts: dict[str, Host]) -> str | None:
    """Why a plan's swarm is reachable beyond this machine, or None."""
    if len(hosts) > 1:
        return f"it has {len(hosts)} hosts"
    far = [h.address for h in hosts.values() if not is_loopback(h.address)]
    router = data.get("router")
    listen = router.get("listen", []) if isinstance(router, dict) else []
    listen = [listen] if isinstance(listen, str) else listen if isinstance(listen, list) else []
    far += [endpoint_host(ep) for ep in listen if isinstance(ep, str) and not is_loopback(endpoint_host(ep))]
    return f"it is reached at {far[0]}" if far else None


def parse(data: dict[str, Any], source: str, base: Path) -> Plan:
    """A plan from its TOML data; LaunchError naming the entry and field if it cannot run."""
    raw_data = data
    extra = sorted(set(data) - TOP_FIELDS)
    if extra:
        raise LaunchError(
            f"{source}: unknown top-level field {extra[0]!r} (fields: {', '.join(sorted(TOP_FIELDS))})"
        )
    swarm = _need(data.get("swarm", "default"), str, source, "swarm", "a swarm id")
    try:
        wire.check_swarm(swarm)
    except ValueError as exc:
        raise LaunchError(f"{source}: field swarm: {exc}") from None
    mode = data.get("mode", "routed")
    if mode not in MODES:
        raise LaunchError(f"{source}: field mode: must be one of {', '.join(MODES)}, got {mode!r}")
    lease = _need(data.get("lease_ms", zconfig.DEFAULT_LEASE_MS), int, source, "lease_ms", "milliseconds")
    if not 100 <= lease <= 600_000:
        raise LaunchError(f"{source}: field lease_ms: must be in [100, 600000], got {lease}")
    params, params_file, table = _read_params(data, base, source)
    hosts = _read_hosts(data.get("host"), source)
    plan = Plan(source, swarm, mode, lease, params, params_file, table, hosts)
    beyond = _beyond_loopback(data, hosts)
    if beyond is not None and "secure" not in data:
        # Secure by default beyond this machine: an open swarm can be steered
        # by anyone who reaches its router (docs/deployment.md, Security).
        if mode != "routed":
            raise LaunchError(f"{source}: {beyond}, so it is secure unless it says secure = false, and a "
                              'secure plan needs mode = "routed": add secure = false to run it open to the '
                              "network, or use a router")  # fmt: skip
        data = {**data, "secure": True}
    if beyond is not None and data.get("secure") is False:
        plan.warning = (f"warning: {source} runs an open swarm ({beyond}, secure = false): anyone who "
                        "reaches it can steer, stall or impersonate any process (docs/deployment.md, "
                        "Security)")  # fmt: skip
    if _need(data.get("secure", False), bool, source, "secure", "true or false"):
        if mode != "routed":
            raise LaunchError(f'{source}: field secure: needs mode = "routed" (the router enforces the '
                              "access control; peers would talk past it)")  # fmt: skip
        where = _need(data.get("secure_dir", f"{Path(source).stem}.secure"), str, source, "secure_dir",
                      "a folder (relative to the plan)")  # fmt: skip
        plan.secure_dir = (base / where).resolve()
    elif "secure_dir" in data:
        raise LaunchError(f"{source}: field secure_dir: only a plan with secure = true takes it")

    peer = _fields(data.get("peer", {}), PEER_FIELDS, f"{source}: [peer]")
    if peer and mode != "peer":
        raise LaunchError(f'{source}: [peer]: only a plan with mode = "peer" takes it')
    peer_port = _port(peer.get("port", DEFAULT_PEER_PORT), f"{source}: [peer]", "port")
    plan.scouting = peer.get("scouting", "listed")
    if plan.scouting not in SCOUTING:
        raise LaunchError(
            f"{source}: [peer], field scouting: must be one of {', '.join(SCOUTING)}, got {plan.scouting!r}"
        )
    if plan.scouting == "multicast":
        plan.interface = _need(peer.get("interface"), str, f"{source}: [peer]", "interface",
                               "the network interface to scout on (multicast needs it named)")  # fmt: skip
    elif "interface" in peer:
        raise LaunchError(f'{source}: [peer], field interface: only scouting = "multicast" takes it')

    router = data.get("router")
    if router is not None:
        where = f"{source}: [router]"
        t = _fields(router, ROUTER_FIELDS, where)
        if "host" not in t:
            raise LaunchError(f"{where}, field host: missing (the [[host]] that runs the router)")
        host = _host(t["host"], where, hosts)
        port = _port(t.get("port", DEFAULT_ROUTER_PORT), where, "port")
        listen = (
            _endpoints(t["listen"], where, "listen")
            if "listen" in t
            else (f"{plan.proto}/{hosts[host].address}:{port}",)
        )
        if plan.secure_dir is not None and not all(ep.startswith("tls/") for ep in listen):
            also = "" if "secure" in raw_data else " (secure by default: its swarm reaches other machines)"
            raise LaunchError(f"{where}, field listen: a secure plan's router listens on tls/ endpoints"
                              f"{also}; or say secure = false")  # fmt: skip
        if "listen" in t and "port" in t and _port_of(listen[0]) != port:
            raise LaunchError(f"{where}, field port: {port} is not the port of listen {listen[0]!r}")
        plan.processes.append(Process("router", "router", host, _flags(t, where), listen=listen, entry=where))
    elif mode == "routed":
        raise LaunchError(f'{source}: [router]: missing; a routed plan needs one (or mode = "peer")')

    slots = {"world": 0, "monitor": 1, "hub": 2}
    taken: dict[str, str] = {}
    for n, process_table in enumerate(
        data.get("process", []) if isinstance(data.get("process", []), list) else [None], 1
    ):
        where = f"{source}: [[process]] number {n}"
        t = _fields(process_table, PROCESS_FIELDS, where)
        kind = t.get("kind")
        if kind not in SERVICES:
            raise LaunchError(f"{where}, field kind: must be one of {', '.join(SERVICES)}, got {kind!r}"
                              " (agents go in [[agents]], the router in [router])")  # fmt: skip
        if kind in taken:
            raise LaunchError(f"{where}, field kind: a second {kind} ({taken[kind]} has one)")
        taken[kind] = where
        if "host" not in t:
            raise LaunchError(f"{where}, field host: missing")
        host = _host(t["host"], where, hosts)
        listen = _peer_listen(t, where, mode, plan, hosts[host], peer_port + slots[kind])
        plan.processes.append(Process(kind, kind, host, _flags(t, where), listen=listen, entry=where))
    if "world" not in taken:
        raise LaunchError(f'{source}: [[process]]: no world; a plan needs one ([[process]] kind = "world")')

    owner: dict[int, str] = {}
    groups = data.get("agents", [])
    if not isinstance(groups, list):
        raise LaunchError(f"{source}: agents: must be [[agents]] tables")
    for n, table in enumerate(groups, 1):
        where = f"{source}: [[agents]] number {n}"
        t = _fields(table, AGENTS_FIELDS, where)
        for key in ("ids", "host"):
            if key not in t:
                raise LaunchError(f"{where}, field {key}: missing")
        flags = _flags(t, where)
        for i in _ids(t["ids"], where, params.n_agents):
            if i in owner:
                raise LaunchError(f"{where}, field ids: agent {i} is in {owner[i]} already")
            owner[i] = where
            host = _host(t["host"], where, hosts, agent=i)
            listen = _peer_listen({}, where, mode, plan, hosts[host], peer_port + 3 + i)
            plan.processes.append(
                Process(f"agent{i}", "agent", host, flags, agent_id=i, listen=listen, entry=where)
            )
    missing = [i for i in range(params.n_agents) if i not in owner]
    if missing:
        raise LaunchError(f"{source}: [[agents]]: agent {missing[0]} has no host (N = {params.n_agents}: "
                          f"every id 0..{params.n_agents - 1} needs an [[agents]] entry)")  # fmt: skip
    if plan.secure_dir is not None:
        for p in plan.processes:
            own = sorted(f for f in p.flags if f.split("=", 1)[0] in SECURE_FLAGS)
            if own:
                raise LaunchError(f"{p.entry}, field flags: {own[0]} is set by secure = true (each "
                                  "process's credentials and the world's keys), not in flags")  # fmt: skip
    _check_ports(plan)
    return plan


def _peer_listen(
    t: dict[str, Any], where: str, mode: str, plan: Plan, host: Host, port: int
) -> tuple[str, ...]:
    if "listen" in t:
        if mode != "peer":
            raise LaunchError(
                f'{where}, field listen: only peers listen (mode = "peer"); clients reach the router'
            )
        return _endpoints(t["listen"], where, "listen")
    if mode != "peer":
        return ()
    if plan.scouting == "multicast":
        return (f"tcp/{host.address}:0",)  # any free port: scouting tells the others
    if port > 65535:
        raise LaunchError(f"{where}: its peer port {port} is over 65535 (lower [peer] port)")
    return (f"tcp/{host.address}:{port}",)


def _check_ports(plan: Plan) -> None:
    seen: dict[tuple[str, int], str] = {}
    for p in plan.processes:
        for ep in p.listen:
            port = _port_of(ep)
            if port == 0:
                continue
            key = (plan.hosts[p.host].address, port)
            if key in seen:
                raise LaunchError(f"{plan.source}: {p.name} and {seen[key]} both listen on port {port} of "
                                  f"host {p.host}")  # fmt: skip
            seen[key] = p.name


def load(path: str | Path) -> Plan:
    """Read and check a launch file; LaunchError (a ParamError) says what is wrong."""
    text = read_text_file(path, "--plan")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise LaunchError(f"--plan {path}: not valid TOML: {exc}") from None
    plan = parse(data, str(path), Path(path).resolve().parent)
    plan.path = Path(path)
    return plan
