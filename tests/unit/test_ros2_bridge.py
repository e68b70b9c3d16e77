"""The bridge's logic: a Tick (and its States) in, ROS 2 messages out, decoded
with rosbags; a fault service call in, `up`'s reply out."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import pytest

from zswarm import testing, wire
from zswarm.launch.control import ControlError
from zswarm.params import ParamError, Params
from zswarm.rmw import types
from zswarm.ros2 import bridge

typesys = pytest.importorskip("rosbags.typesys")
STORE = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)  # rosbags' own store, not zswarm's
PARAMS = Params.from_dict({"n_agents": 3, "k": 1, "arena": 10.0, "rho": 1.0, "memory": 5})
NONE3 = (0.0, 0.0, wire.NONE_STAMP)


def tick(t: int, ids: tuple[int, ...], x: tuple[float, ...], s: tuple[bool, ...], y: tuple[float, ...],
         final: bool = False, lockstep: bool = True) -> wire.Tick:  # fmt: skip
    return testing.tick(t, ids=ids, x=x, s=s, y=y, covered=(False,) * (len(y) // 2), engaged=sum(s),
                        covered_sum=0, engaged_sum=0, steps=t + 1, late=(), duration=0.001, lockstep=lockstep,
                        final=final, dropped={})  # fmt: skip


def decode(out: dict[str, bytes], topic: str, kind: str) -> Any:
    return STORE.deserialize_cdr(out[topic], kind)


def test_topics_live_under_the_namespace_and_tf_and_clock_at_the_root() -> None:
    t = bridge.Topics("/zswarm", 2)
    assert [(name, kind) for name, kind, _ in t.all()] == [
        ("/zswarm/agents", "geometry_msgs/msg/PoseArray"),
        ("/zswarm/agent_ids", "std_msgs/msg/UInt32MultiArray"),
        ("/zswarm/targets", "geometry_msgs/msg/PoseArray"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
        ("/clock", "rosgraph_msgs/msg/Clock"),
        ("/zswarm/markers", "visualization_msgs/msg/MarkerArray"),
        ("/zswarm/agent0/pose", "geometry_msgs/msg/PoseStamped"),
        ("/zswarm/agent0/tracking", "std_msgs/msg/Bool"),
        ("/zswarm/agent1/pose", "geometry_msgs/msg/PoseStamped"),
        ("/zswarm/agent1/tracking", "std_msgs/msg/Bool"),
    ]
    assert "/zswarm/markers" not in [name for name, _, _ in t.all(markers=False)]
    assert bridge.Topics("/", 1).pose(0) == "/agent0/pose" and t.fault(1, "kill") == "/zswarm/agent1/kill"


def test_a_tick_becomes_poses_ids_tracking_targets_and_tf() -> None:
    logic = bridge.BridgeLogic(bridge.Topics("/lab", 3), PARAMS, "map", tick_hz=2.0, tf_prefix="lab/")
    logic.on_tick(tick(0, (0, 2), (1.0, 1.0, 5.0, 5.0), (False, True), (3.0, 3.0)), 0)
    out = dict(logic.on_tick(tick(3, (0, 2), (2.0, 2.0, 5.0, 4.0), (True, False), (3.0, 4.0)), 123))
    assert "/lab/agent1/pose" not in out and "/lab/agent1/tracking" not in out, "agent 1 is not alive"
    p0 = decode(out, "/lab/agent0/pose", "geometry_msgs/msg/PoseStamped")
    # lockstep: tick 3 at 2 ticks a second is 1.5 s of sim time
    assert (p0.header.stamp.sec, p0.header.stamp.nanosec, p0.header.frame_id) == (1, 500_000_000, "map")
    assert (p0.pose.position.x, p0.pose.position.y, p0.pose.position.z) == (2.0, 2.0, 0.0)
    yaw = 2 * math.atan2(p0.pose.orientation.z, p0.pose.orientation.w)
    assert yaw == pytest.approx(math.pi / 4), "heading of its last move, (1, 1) to (2, 2)"
    assert decode(out, "/lab/agent0/tracking", "std_msgs/msg/Bool").data is True
    assert decode(out, "/lab/agent2/tracking", "std_msgs/msg/Bool").data is False
    agents = decode(out, "/lab/agents", "geometry_msgs/msg/PoseArray")
    assert [(p.position.x, p.position.y) for p in agents.poses] == [(2.0, 2.0), (5.0, 4.0)]
    assert list(decode(out, "/lab/agent_ids", "std_msgs/msg/UInt32MultiArray").data) == [0, 2]
    targets = decode(out, "/lab/targets", "geometry_msgs/msg/PoseArray")
    assert [(p.position.x, p.position.y) for p in targets.poses] == [(3.0, 4.0)]
    tf = decode(out, "/tf", "tf2_msgs/msg/TFMessage")
    frames = {(x.header.frame_id, x.child_frame_id): x.transform for x in tf.transforms}
    assert set(frames) == {("map", "lab/agent0"), ("map", "lab/agent2"), ("map", "lab/target0")}
    moved = frames["map", "lab/agent2"].translation
    assert (moved.x, moved.y) == (5.0, 4.0)
    clock = dict(logic.clock(tick(3, (0,), (1.0, 1.0), (False,), (3.0, 3.0))))
    assert decode(clock, "/clock", "rosgraph_msgs/msg/Clock").clock.sec == 1


def test_real_time_and_wall_stamps_carry_the_wall_time_and_no_clock() -> None:
    wall = 1_700_000_000_123_456_789
    rt = tick(4, (0,), (1.0, 1.0), (False,), (3.0, 3.0), lockstep=False)
    for logic, tk in [
        (bridge.BridgeLogic(bridge.Topics("/z", 3), PARAMS, "map"), rt),
        (bridge.BridgeLogic(bridge.Topics("/z", 3), PARAMS, "map", wall_stamps=True),
         tick(4, (0,), (1.0, 1.0), (False,), (3.0, 3.0))),
    ]:  # fmt: skip
        out = dict(logic.on_tick(tk, wall))
        stamp = decode(out, "/z/agent0/pose", "geometry_msgs/msg/PoseStamped").header.stamp
        assert stamp.sec * 10**9 + stamp.nanosec == wall
        assert logic.clock(tk) == []


def state(t: int, i: int, x: tuple[float, float], own: tuple[float, float, int] = NONE3) -> wire.State:
    return wire.State(t, i, x, 2.0, own[2] != wire.NONE_STAMP, own, own)


def test_markers_show_agents_targets_links_memory_and_attraction() -> None:
    logic = bridge.BridgeLogic(bridge.Topics("/z", 3), PARAMS, "map")
    t = 10
    # Agent 0 saw the target at tick 8 (still within memory 5); agent 1, nearest to 0, adopts it;
    # agent 2, far off, has nothing. An old state of tick 9 is not this tick's.
    for st in [state(t, 0, (1.0, 1.0), (1.5, 1.5, 8)), state(t, 1, (2.0, 1.0)), state(t, 2, (8.0, 8.0)),
               state(t - 1, 2, (8.0, 8.0), (9.0, 9.0, 7))]:  # fmt: skip
        logic.on_state(st)
    out = dict(logic.on_tick(tick(t, (0, 1, 2), (1.0, 1.0, 2.0, 1.0, 8.0, 8.0), (True, False, False),
                                  (1.5, 1.5)), 0))  # fmt: skip
    markers = decode(out, "/z/markers", "visualization_msgs/msg/MarkerArray").markers
    assert markers[0].action == 3, "DELETEALL first: an agent that left leaves no marker"
    by_ns: dict[str, list[Any]] = {}
    for m in markers[1:]:
        by_ns.setdefault(m.ns, []).append(m)
    agents = {m.id: m for m in by_ns["agents"]}
    assert sorted(agents) == [0, 1, 2]
    rgb = {i: (m.color.r, m.color.g, m.color.b) for i, m in agents.items()}  # float32 on the wire
    assert rgb[0] == pytest.approx(bridge.TRACKING[:3]) and rgb[1] == pytest.approx(bridge.EXPLORING[:3])
    assert sorted(m.text for m in by_ns["agent_ids"]) == ["0", "1", "2"]
    (disc,) = by_ns["targets"]
    assert (disc.type, disc.scale.x, disc.pose.position.x) == (bridge.CYLINDER, 2 * PARAMS.radius, 1.5)
    (links,) = by_ns["links"]  # k = 1: 0-1 (each other's nearest) and 2-1
    ends = [(p.x, p.y) for p in links.points]
    pairs = sorted(zip(ends[::2], ends[1::2], strict=True))
    assert pairs == [((1.0, 1.0), (2.0, 1.0)), ((2.0, 1.0), (8.0, 8.0))]
    (memory,) = by_ns["memory"]
    assert [(p.x, p.y) for p in memory.points] == [(1.5, 1.5)]
    (attraction,) = by_ns["attraction"]
    assert [(p.x, p.y) for p in attraction.points] == [(1.5, 1.5), (1.5, 1.5)], "agents 0 and 1, not 2"
    assert bridge.attraction_points({}, t, PARAMS) == {}


def test_a_fault_call_goes_to_up_and_its_reply_comes_back() -> None:
    asked: list[tuple[Path, dict[str, Any]]] = []

    def up(run_dir: Path, body: dict[str, Any]) -> dict[str, Any]:
        asked.append((run_dir, body))
        if body["action"] == "restart":
            return {"ok": False, "error": "agent 4 is not in the run"}
        return {"ok": True, "action": body["action"], "subjects": [body["target"]]}

    def response(raw: bytes) -> tuple[bool, str]:
        # rosbags ships no service types: zswarm's store registers them (test_rmw_types.py)
        msg = types.decode("std_srvs/srv/Trigger_Response", raw)
        return bool(msg.success), str(msg.message)

    run = Path("runs/x")
    assert response(bridge.fault_call("kill", 3, run, 5.0, up)) == (True, "kill applied to agent/3")
    assert response(bridge.fault_call("freeze", 2, run, 1.5, up)) == (True, "freeze applied to agent/2")
    assert response(bridge.fault_call("restart", 4, run, 5.0, up)) == (False, "agent 4 is not in the run")
    assert [b for _, b in asked] == [
        {"action": "kill", "target": "agent/3"},
        {"action": "freeze", "target": "agent/2", "duration_s": 1.5},
        {"action": "restart", "target": "agent/4"},
    ]

    def gone(run_dir: Path, body: dict[str, Any]) -> dict[str, Any]:
        raise ControlError(f"no zswarm up is running in {run_dir}")

    refused = response(bridge.fault_call("kill", 0, run, 5.0, gone))
    assert refused == (False, "no zswarm up is running in runs/x")


def flags(**over: object) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    bridge.configure(parser)
    args = parser.parse_args([])
    for k, v in over.items():
        setattr(args, k, v)
    return args


@pytest.mark.parametrize(("name", "value", "words"), [
    ("domain", 300, "domain id 300"), ("namespace", "zswarm", "not a ROS namespace"),
    ("node_name", "a-b", "not a ROS name"), ("max_rate", -1.0, "--max-rate"),
    ("swarm", "a/b", "--swarm"), ("tick_hz", 0.0, "--tick-hz"), ("freeze_s", -1.0, "--freeze-s"),
    ("run_dir", "/nonexistent/run", "--run-dir"), ("tf_prefix", "a\x00", "--tf-prefix"),
])  # fmt: skip
def test_bad_flags_are_refused_in_words(name: str, value: object, words: str) -> None:
    with pytest.raises(ParamError, match=words):
        bridge.check_arguments(flags(**{name: value}))


def test_the_ros_session_is_a_client_of_the_ros_router() -> None:
    ros = bridge.ros_arguments(flags(ros_connect=["tcp/127.0.0.1:7448"], connect=["tcp/127.0.0.1:7447"]))
    assert (ros.connect, ros.listen, ros.mode) == (["tcp/127.0.0.1:7448"], None, "client")
