"""The router's rules (zswarm.security.acl) let each process use the keys its module uses."""

from __future__ import annotations

from zswarm import wire
from zswarm.security import acl


def allowed(policy: str, flow: str, message: str) -> set[str]:
    """The key expressions the policy's rules allow for that flow and message."""
    block = acl.access_control("lab", 3)
    rules = {r["id"]: r for r in block["rules"]}
    (pol,) = [p for p in block["policies"] if p["id"] == policy]
    return {k for rid in pol["rules"] for k in rules[rid]["key_exprs"]
            if flow in rules[rid]["flows"] and message in rules[rid]["messages"]}  # fmt: skip


def test_the_world_may_read_every_key_its_node_follows() -> None:
    keys = wire.Keys("lab")
    # zswarm/net/world_node.py: commands (poses in hardware mode), the
    # monitor's log_end (--wait-monitor), up's fault holds; the tokens of
    # agents, monitor, hub and router.
    reads = {keys.all_cmds, keys.all_poses, keys.event("monitor"), keys.event("up")}
    assert reads <= allowed("world", "ingress", "declare_subscriber")
    assert reads <= allowed("world", "egress", "put")
    tokens = {keys.all_agent_alive, keys.monitor_alive, keys.hub_alive, keys.router_alive}
    assert tokens <= allowed("world", "ingress", "declare_liveliness_subscriber")
    assert tokens <= allowed("world", "egress", "liveliness_token")
    # ... and no more events than those: not the agents', nor the hub's.
    assert keys.event("hub") not in allowed("world", "egress", "put")
    assert keys.all_events not in allowed("world", "ingress", "declare_subscriber")
