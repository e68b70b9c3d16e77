"""Zenoh configs for one swarm with user/password auth and per-process access control (`zswarm acl`).

This module owns the router's rules (deny by default: each process logs in
with its own user name and may put, declare tokens, subscribe and receive
exactly the keys its module in `zswarm/net` uses, and ask or answer the Info
it needs) and the files `zswarm acl --out DIR` writes: ``users.txt``,
``router.json5`` and one ``<user>.json5`` of credentials per process, which
it loads with ``--zenoh-config``. docs/deployment.md, "Security" has the
table of what each user may do, the commands and what a refused client
does; tests/integration/test_access.py checks what the rules refuse.
"""

from __future__ import annotations

import json
import os
import re
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zswarm import wire

_USER_RE = re.compile(r"[A-Za-z0-9_-]+")


def agent_user(i: int) -> str:
    return f"agent{i}"


READERS = ("dash", "record")  # read-only users: the dashboard and the recorder of `zswarm up`


def users(n_agents: int) -> list[str]:
    """Every user name of a swarm of n_agents: the agents, the world, the hub, the monitor,
    `zswarm up`'s own session (its events, and the tick it follows), and the read-only
    dashboard and recorder."""
    return [agent_user(i) for i in range(n_agents)] + ["world", "hub", "monitor", "up", *READERS]


@dataclass(frozen=True)
class Tls:
    """Certificate files for mutual TLS (`zswarm.security.certs` makes them)."""

    ca: Path
    router: tuple[Path, Path]  # certificate, private key
    clients: dict[str, tuple[Path, Path]]  # by user name: certificate, private key


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages,
            "key_exprs": key_exprs}  # fmt: skip


def access_control(swarm: str, n_agents: int, by_certificate: bool = False) -> dict[str, Any]:
    """The router's `access_control` block: deny by default, allow what each process uses."""
    if n_agents < 1:
        raise ValueError(f"n_agents={n_agents}: at least 1")
    keys = wire.Keys(swarm)  # raises ValueError on a bad swarm id
    obs = [keys.obs(i) for i in range(n_agents)]
    monitored = [keys.tick, keys.all_agent_stats, keys.hub_stats, keys.all_events]
    # The world reads commands (or poses), the monitor's events (its log_end ends
    # a run that waits for a monitor at once, not after MONITOR_RETURN_WAIT) and
    # up's (a planned fault on a service applied).
    world_reads = [keys.all_cmds, keys.all_poses, keys.event("monitor"), keys.event("up")]
    rules = [
        # A publisher learns from the router's subscriber declarations that
        # someone listens; without them it sends nothing (and no error).
        _rule("see-subscribers", "egress", ["declare_subscriber"], [f"{keys.root}/**"]),
        # Every agent: the others' states, and who is alive. (A liveliness
        # subscriber with history=True asks for the current tokens within
        # its declaration: "liveliness_query" is not needed.)
        # Through the hub, the same states come as one Bundle a tick.
        _rule("agent-in", "ingress", ["declare_subscriber"], [keys.all_states, keys.hub_states]),
        _rule("agent-in-alive", "ingress", ["declare_liveliness_subscriber"],
              [keys.all_agent_alive, keys.hub_alive, keys.world_alive]),
        _rule("agent-out", "egress", ["put"], [keys.all_states, keys.hub_states]),
        _rule("agent-out-alive", "egress", ["liveliness_token"],
              [keys.all_agent_alive, keys.hub_alive, keys.world_alive]),
        # The world: puts every Obs, the Roster and the Tick, reads commands and tokens.
        _rule("world-in", "ingress", ["put"], [*obs, keys.roster, keys.tick, keys.event("world")]),
        _rule("world-in-token", "ingress", ["liveliness_token"], [keys.world_alive]),
        # Commands, or in hardware mode the poses agents report (docs/hardware.md),
        # and the monitor's and up's events (world_reads).
        _rule("world-in-sub", "ingress", ["declare_subscriber"], world_reads),
        # The router's token too: the world holds the run while the router is gone;
        # the hub's: a hub back mid-tick gets the tick's Roster again.
        _rule("world-in-alive", "ingress", ["declare_liveliness_subscriber"],
              [keys.all_agent_alive, keys.monitor_alive, keys.router_alive, keys.hub_alive]),
        _rule("world-out", "egress", ["put"], world_reads),
        _rule("world-out-alive", "egress", ["liveliness_token"],
              [keys.all_agent_alive, keys.monitor_alive, keys.router_alive, keys.hub_alive]),
        # The hub: reads the states and the Roster, puts the Bundle and its counters.
        _rule("hub-in", "ingress", ["put"], [keys.hub_states, keys.hub_stats, keys.event("hub")]),
        _rule("hub-in-token", "ingress", ["liveliness_token"], [keys.hub_alive]),
        _rule("hub-in-sub", "ingress", ["declare_subscriber"], [keys.all_states, keys.roster]),
        _rule("hub-in-alive", "ingress", ["declare_liveliness_subscriber"], [keys.all_agent_alive,
                                                                            keys.world_alive]),
        _rule("hub-out", "egress", ["put"], [keys.all_states, keys.roster]),
        _rule("hub-out-alive", "egress", ["liveliness_token"], [keys.all_agent_alive, keys.world_alive]),
        # The world's tick history: the monitor asks, the world answers.
        _rule("world-in-history", "ingress", ["declare_queryable", "reply"], [keys.history]),
        _rule("world-out-history", "egress", ["query"], [keys.history]),
        # The monitor: only listens (and asks for missed ticks), and shows it is there.
        _rule("monitor-in", "ingress", ["declare_subscriber"], monitored),
        _rule("monitor-in-token", "ingress", ["liveliness_token", "put"], [keys.monitor_alive,
                                                                         keys.event("monitor")]),
        _rule("monitor-in-history", "ingress", ["query"], [keys.history]),
        _rule("monitor-out", "egress", ["put"], monitored),
        _rule("monitor-out-history", "egress", ["reply"], [keys.history]),
        # `zswarm doctor` with the monitor's credentials asks every process's Info.
        _rule("monitor-in-info", "ingress", ["query"], [keys.all_info]),
        _rule("monitor-out-info", "egress", ["reply"], [keys.all_info]),
        # ... and lists who is alive (a liveliness query on the swarm's tokens).
        _rule("monitor-in-alive-query", "ingress", ["liveliness_query"], [keys.all_alive]),
        # ... and follows the world, the hub and the router (their leaves and returns are events).
        _rule("monitor-in-alive-sub", "ingress", ["declare_liveliness_subscriber"],
              [keys.world_alive, keys.hub_alive, keys.router_alive]),
        # The parameter check (zswarm.net.agreement): the world asks each agent's Info,
        # the agents and the hub ask the world's (the monitor may ask them all).
        _rule("world-asks-info", "ingress", ["query"], [keys.all_agent_info]),
        _rule("world-gets-info", "egress", ["reply"], [keys.all_agent_info]),
        _rule("asks-world-info", "ingress", ["query"], [keys.info("world")]),
        _rule("gets-world-info", "egress", ["reply"], [keys.info("world")]),
        _rule("monitor-out-alive", "egress", ["liveliness_token"], [keys.all_alive]),
        # `zswarm up`: its events and the faults it injects; it follows the tick and the monitor.
        _rule("up-in", "ingress", ["put"], [keys.event("up"), keys.event("fault")]),
        _rule("up-in-sub", "ingress", ["declare_subscriber"], [keys.tick, keys.event("monitor")]),
        _rule("up-in-alive", "ingress", ["declare_liveliness_subscriber"], [keys.monitor_alive]),
        _rule("up-out", "egress", ["put"], [keys.tick, keys.event("monitor")]),  # the monitor's log_full
        _rule("up-out-alive", "egress", ["liveliness_token"], [keys.monitor_alive]),
        # The dashboard and the recorder: read anything of the swarm, write nothing.
        _rule("reader-in", "ingress", ["declare_subscriber", "declare_liveliness_subscriber",
                                       "liveliness_query"], [f"{keys.root}/**"]),
        _rule("reader-out", "egress", ["put", "liveliness_token"], [f"{keys.root}/**"]),
    ]  # fmt: skip
    # With TLS, a subject is the user name AND the certificate's common name:
    # a password alone, or a certificate alone, gives nothing.
    # Every process answers the Info query under its own name, and only there
    # (a query reaches it under the asker's key expression, `**/info`).
    rules.append(_rule("info-out", "egress", ["query"], [keys.all_info]))
    for user, source in _info_sources(n_agents).items():
        rules.append(_rule(f"{user}-info", "ingress", ["declare_queryable", "reply"], [keys.info(source)]))
    subjects = [
        {"id": u, "usernames": [u], **({"cert_common_names": [u]} if by_certificate else {})}
        for u in users(n_agents)
    ]
    info = {user: [f"{user}-info", "info-out"] for user in _info_sources(n_agents)}
    policies = [
        {"id": "world", "subjects": ["world"],
         "rules": [*info["world"], "see-subscribers", "world-in", "world-in-token", "world-in-sub",
                   "world-in-alive", "world-out", "world-out-alive", "world-in-history",
                   "world-out-history", "world-asks-info", "world-gets-info"]},
        {"id": "hub", "subjects": ["hub"],
         "rules": [*info["hub"], "see-subscribers", "hub-in", "hub-in-token", "hub-in-sub", "hub-in-alive",
                   "hub-out", "hub-out-alive", "asks-world-info", "gets-world-info"]},
        {"id": "monitor", "subjects": ["monitor"],
         "rules": [*info["monitor"], "see-subscribers", "monitor-in", "monitor-in-token", "monitor-out",
                   "monitor-in-history", "monitor-out-history", "monitor-in-info", "monitor-out-info",
                   "monitor-in-alive-query", "monitor-out-alive", "monitor-in-alive-sub"]},
        {"id": "up", "subjects": ["up"],
         "rules": ["see-subscribers", "up-in", "up-in-sub", "up-in-alive", "up-out", "up-out-alive"]},
        {"id": "readers", "subjects": list(READERS), "rules": ["reader-in", "reader-out"]},
    ]  # fmt: skip
    for i in range(n_agents):
        me = agent_user(i)
        rules += [
            # Its own prefix, nothing else: state, cmd, stats and its token.
            _rule(f"{me}-own", "ingress", ["put", "liveliness_token"], [keys.agent_prefix(i) + "**"]),
            # Its own observation only: the world tells no agent what another sees.
            _rule(f"{me}-obs-in", "ingress", ["declare_subscriber"], [keys.obs(i)]),
            _rule(f"{me}-obs-out", "egress", ["put"], [keys.obs(i)]),
        ]
        policies.append({
            "id": me, "subjects": [me],
            "rules": [*info[me], "see-subscribers", "agent-in", "agent-in-alive", "agent-out",
                      "agent-out-alive", f"{me}-own", f"{me}-obs-in", f"{me}-obs-out", "asks-world-info",
                      "gets-world-info"],
        })  # fmt: skip
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _info_sources(n_agents: int) -> dict[str, str]:
    """The Info source each process answers as (`lifecycle.Shell.open_transport`), by user."""
    return {**{agent_user(i): f"agent/{i}" for i in range(n_agents)}, "world": "world", "hub": "hub",
            "monitor": "monitor"}  # fmt: skip


def router_config(swarm: str, n_agents: int, users_file: Path, tls: Tls | None = None) -> dict[str, Any]:
    """A router config: the user dictionary and the access control of one swarm
    (and, given `tls`, its certificate, requiring every client's: mutual TLS)."""
    transport: dict[str, Any] = {"auth": {"usrpwd": {"dictionary_file": str(Path(users_file).resolve())}}}
    if tls is not None:
        cert, key = tls.router
        transport["link"] = {"tls": {
            "root_ca_certificate": str(tls.ca.resolve()), "listen_certificate": str(cert.resolve()),
            "listen_private_key": str(key.resolve()), "enable_mtls": True,
        }}  # fmt: skip
    return {
        "mode": "router",
        "transport": transport,
        "access_control": access_control(swarm, n_agents, by_certificate=tls is not None),
    }


def client_config(user: str, password: str, tls: Tls | None = None) -> dict[str, Any]:
    """A process's config: its credentials (and certificate) only; zswarm's flags set the rest."""
    transport: dict[str, Any] = {"auth": {"usrpwd": {"user": user, "password": password}}}
    if tls is not None:
        cert, key = tls.clients[user]
        transport["link"] = {"tls": {
            "root_ca_certificate": str(tls.ca.resolve()), "connect_certificate": str(cert.resolve()),
            "connect_private_key": str(key.resolve()), "enable_mtls": True,
        }}  # fmt: skip
    return {"transport": transport}


def render_router(config: dict[str, Any], comment: str) -> str:
    """JSON5 text of a router config: one rule, subject or policy per line."""
    lines = [f"// {line}" if line else "//" for line in comment.splitlines()]
    lines.append("{")
    for name, value in config.items():
        if name != "access_control":
            lines.append(f"  {json.dumps(name)}: {json.dumps(value)},")
            continue
        lines.append(f"  {json.dumps(name)}: {{")
        for key, item in value.items():
            if isinstance(item, list):
                lines.append(f"    {json.dumps(key)}: [")
                lines += [f"      {json.dumps(entry)}," for entry in item]
                lines.append("    ],")
            else:
                lines.append(f"    {json.dumps(key)}: {json.dumps(item)},")
        lines.append("  },")
    lines.append("}")
    return "\n".join(lines) + "\n"


def read_users(path: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            user, sep, password = line.strip().partition(":")
            if sep and user:
                out[user] = password
    return out


def _write_private(path: Path, text: str) -> None:
    """Write a file that holds a password, readable by its owner only."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def write_configs(
    out: Path, swarm: str, n_agents: int, passwords: dict[str, str] | None = None, tls: Tls | None = None
) -> dict[str, Path]:
    """Write users.txt, router.json5 and one client config per user into `out`.

    Passwords: those given, else those already in out/users.txt, else new
    random ones. With `tls` every config also names its certificates
    (`zswarm up --secure`, `zswarm.security.certs`). Returns the path of
    each file by user name ("router" and "users" for the router's two).
    """
    out.mkdir(parents=True, exist_ok=True)
    users_file = out / "users.txt"
    known = {**read_users(users_file), **(passwords or {})}
    creds: dict[str, str] = {}
    for user in users(n_agents):
        creds[user] = known.get(user) or secrets.token_urlsafe(18)
    for user, password in known.items():  # keep users of a larger swarm made before
        creds.setdefault(user, password)
    for user, password in creds.items():
        if not _USER_RE.fullmatch(user) or not password or ":" in password or "\n" in password:
            raise ValueError(f"user {user!r}: names are letters, digits, '_' or '-'; no ':' in passwords")
    _write_private(users_file, "".join(f"{u}:{p}\n" for u, p in creds.items()))
    paths = {"users": users_file, "router": out / "router.json5"}
    made = f"Made by `zswarm acl` for swarm {swarm!r} of {n_agents} agents."
    comment = (
        f"{made}\nzswarm router --zenoh-config {paths['router']} --swarm {swarm} --listen tcp/0.0.0.0:7447\n"
        "Deny by default: each user may put, declare tokens, subscribe and receive what its process uses."
    )
    paths["router"].write_text(render_router(router_config(swarm, n_agents, users_file, tls), comment))
    for user in users(n_agents):
        paths[user] = out / f"{user}.json5"
        conf = json.dumps(client_config(user, creds[user], tls), indent=2)
        _write_private(paths[user], f"// {made}\n{conf}\n")
    return paths
