"""The ROS 2 bridge over real processes: a small swarm on loopback, the
bridge, and a plain Zenoh client in the test that reads the ROS keys
(poses, ids, TF, markers, /clock), decodes the CDR with rosbags, finds the
node's and publishers' tokens, and calls a fault service of the bridge of
a running `zswarm up` as a ROS 2 client would."""

from __future__ import annotations

import re
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from zswarm import cli
from zswarm.rmw import names as rmw
from zswarm.rmw import types

from .conftest import Procs, Swarm, free_port, read_jsonl, ticks, wait_for, zenoh_conf, zswarm_cmd

pytestmark = pytest.mark.integration

typesys = pytest.importorskip("rosbags.typesys")
pytest.importorskip("xxhash")
STORE = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
SMALL = {"n_agents": 4, "k": 3, "arena": 8.0, "rho": 1.5, "seed": 11, "steps": 150}
POSE_STAMPED = types.ros_type("geometry_msgs/msg/PoseStamped")
BOOL = types.ros_type("std_msgs/msg/Bool")
POSE_ARRAY = types.ros_type("geometry_msgs/msg/PoseArray")


def bridge_cmd(*args: str) -> list[str]:
    if "ros2-bridge" in cli.COMMANDS:
        return zswarm_cmd("ros2-bridge", *args)
    glue = ("import sys; from zswarm import cli; "
            "cli.COMMANDS['ros2-bridge'] = ('zswarm.ros2.bridge', 'ROS 2 bridge'); "
            "sys.exit(cli.main(sys.argv[1:]))")  # fmt: skip
    return [sys.executable, "-c", glue, "ros2-bridge", *args]


def pose_key(i: int) -> str:
    """Agent `i`'s pose topic in domain 3 under the namespace /zswarm."""
    return f"3/zswarm/agent{i}/pose/geometry_msgs::msg::dds_::PoseStamped_/{POSE_STAMPED.type_hash}"


def start_bridge(procs: Procs, sw: Swarm | None, *flags: str) -> str:
    proc = procs.start("bridge", bridge_cmd(*(sw.common() if sw is not None else ()), *flags), stdout=True)
    assert proc.stdout is not None
    line = proc.stdout.readline().decode()
    assert line.startswith("ready "), f"bridge did not start: {line!r} {procs.log('bridge')}"
    return line.split()[1]


def test_the_bridge_publishes_the_swarm_on_rmw_zenohs_keys(make_swarm) -> None:  # type: ignore[no-untyped-def]
    sw: Swarm = make_swarm(SMALL)
    node_token = start_bridge(sw.procs, sw, "--namespace", "/zswarm", "--domain", "3", "--max-rate", "0",
                              "--tick-hz", "4")
    got: list[tuple[str, bytes, bytes]] = []
    lock = threading.Lock()

    def on_sample(s: zenoh.Sample) -> None:
        att = s.attachment.to_bytes() if s.attachment is not None else b""
        with lock:
            got.append((str(s.key_expr), s.payload.to_bytes(), att))

    with zenoh.open(zenoh_conf(connect=[sw.endpoint])) as session:
        sub = session.declare_subscriber("3/**", on_sample)

        def ros_tokens() -> list[str]:
            replies = session.liveliness().get("@ros2_lv/**", timeout=2)
            return [str(r.ok.key_expr) for r in replies if r.ok is not None]

        tokens = wait_for(lambda: node_token in ros_tokens() and ros_tokens(), 10, "the bridge's tokens")
        sw.start(monitor_args=["--positions"])
        summary = sw.wait_end(timeout=60)
        assert summary["ticks"] == SMALL["steps"]
        assert sw.procs.wait("bridge", 10) == 0, sw.procs.log("bridge")  # it exits after the final tick
        # The bridge's last samples may still be on their way through the
        # router when it has exited: wait for every logged tick's pose (the
        # comparison below says what is missing, if anything is).
        n_logged = len(sw.ticks())

        def every_pose_came() -> bool:
            with lock:
                keys = [key for key, _, _ in got]
            return all(keys.count(pose_key(i)) >= n_logged for i in range(4))

        end = time.monotonic() + 10
        while not every_pose_came() and time.monotonic() < end:
            time.sleep(0.05)
        sub.undeclare()

    # the tokens, in the documented format
    node_parts = node_token.split("/")
    # the session's Zenoh id as Zenoh writes it: hex, without leading zeros (so up to 32 digits)
    assert node_parts[:2] == ["@ros2_lv", "3"] and re.fullmatch("[0-9a-f]{1,32}", node_parts[2])
    assert node_parts[3:] == ["0", "0", "NN", "%", "%zswarm", "zswarm_bridge"]
    assert node_token in tokens
    session_id = node_parts[2]
    want_pubs = {f"/zswarm/agent{i}/{leaf}" for i in range(4) for leaf in ("pose", "tracking")}
    want_pubs |= {"/zswarm/agents", "/zswarm/agent_ids", "/zswarm/targets", "/zswarm/markers"}
    want_pubs |= {"/tf", "/clock"}
    pub_tokens = [t for t in tokens if t.split("/")[5] == "MP"]
    assert {rmw.demangle(t.split("/")[9]) for t in pub_tokens} == want_pubs
    for t in pub_tokens:
        p = t.split("/")
        assert (
            p[:3] == ["@ros2_lv", "3", session_id]
            and p[3] == "0"
            and p[6:9] == ["%", "%zswarm", "zswarm_bridge"]
        )
        assert p[12] == {"%tf": "::,100:,:,:,,", "%clock": "::,1:,:,:,,"}.get(p[9], "::,10:,:,:,,")
    pose_token = next(t for t in pub_tokens if t.split("/")[9] == "%zswarm%agent2%pose")
    assert pose_token.split("/")[10:12] == [
        "geometry_msgs::msg::dds_::PoseStamped_",
        POSE_STAMPED.type_hash,
    ]

    # every agent's poses, decoded with rosbags, are the monitor's logged poses, tick by tick
    logged: dict[int, list[tuple[float, float]]] = {i: [] for i in range(4)}
    for rec in sw.ticks():
        for i, xy in zip(rec["ids"], rec["x"], strict=True):
            logged[i].append((xy[0], xy[1]))
    by_key: dict[str, list[tuple[bytes, bytes]]] = {}
    for key, payload, att in got:
        by_key.setdefault(key, []).append((payload, att))
    for i in range(4):
        key = pose_key(i)
        assert key in by_key, (len(got), sorted(by_key)[:3], sw.procs.log("bridge"))
        msgs = [STORE.deserialize_cdr(p, "geometry_msgs/msg/PoseStamped") for p, _ in by_key[key]]
        poses = [(m.pose.position.x, m.pose.position.y) for m in msgs]
        assert poses == logged[i], f"agent {i}: every tick's pose, in order"
        assert all(m.header.frame_id == "map" for m in msgs)
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs]
        assert stamps == [t * 250_000_000 for t in range(SMALL["steps"])], "lockstep: sim time, 4 Hz"
        seqs = [rmw.parse_attachment(a) for _, a in by_key[key]]
        assert [s for s, _, _ in seqs] == list(range(1, len(msgs) + 1)), "sequence numbers from 1"
        token = next(t for t in pub_tokens if t.split("/")[9] == f"%zswarm%agent{i}%pose")
        assert {g for _, _, g in seqs} == {rmw.gid(token)}, "the GID of the publisher's token"
    # the tracking states add up to the monitor's engaged count, tick by tick
    states = []
    for i in range(4):
        key = f"3/zswarm/agent{i}/tracking/std_msgs::msg::dds_::Bool_/{BOOL.type_hash}"
        states.append([STORE.deserialize_cdr(p, "std_msgs/msg/Bool").data for p, _ in by_key[key]])
    assert all(r["alive"] == 4 for r in sw.ticks())
    assert [sum(s) for s in zip(*states, strict=True)] == [r["engaged"] for r in sw.ticks()]
    assert any(r["engaged"] for r in sw.ticks()), "some agent tracked: the check is not vacuous"
    targets_key = f"3/zswarm/targets/geometry_msgs::msg::dds_::PoseArray_/{POSE_ARRAY.type_hash}"
    targets = [STORE.deserialize_cdr(p, "geometry_msgs/msg/PoseArray") for p, _ in by_key[targets_key]]
    assert len(targets) == SMALL["steps"] and all(len(m.poses) == 1 for m in targets)
    assert all(0.0 <= m.poses[0].position.x <= SMALL["arena"] for m in targets)

    # /clock: every tick's sim time; TF: map -> agent<i>, target0 at the logged poses; the ids
    def decoded(topic: str, type_name: str) -> list[Any]:
        return [STORE.deserialize_cdr(p, type_name) for p, _ in by_key[key_of(topic, type_name)]]

    clock = [m.clock for m in decoded("/clock", "rosgraph_msgs/msg/Clock")]
    assert [c.sec * 10**9 + c.nanosec for c in clock] == [t * 250_000_000 for t in range(SMALL["steps"])]
    tfs = decoded("/tf", "tf2_msgs/msg/TFMessage")
    assert len(tfs) == SMALL["steps"]
    for rec, tf in zip(sw.ticks(), tfs, strict=True):
        where = {x.child_frame_id: (x.transform.translation.x, x.transform.translation.y)
                 for x in tf.transforms}  # fmt: skip
        assert {x.header.frame_id for x in tf.transforms} == {"map"}
        assert [where[f"agent{i}"] for i in rec["ids"]] == [tuple(xy) for xy in rec["x"]]
        assert "target0" in where
    ids = [m.data.tolist() for m in decoded("/zswarm/agent_ids", "std_msgs/msg/UInt32MultiArray")]
    assert ids == [rec["ids"] for rec in sw.ticks()]
    arrays = [m.markers for m in decoded("/zswarm/markers", "visualization_msgs/msg/MarkerArray")]
    assert len(arrays) == SMALL["steps"]
    assert {"agents", "agent_ids", "targets", "links"} <= {m.ns for m in arrays[-1][1:]}
    assert any(m.ns == "memory" for ms in arrays for m in ms), "some agent remembered a sighting"
    assert any(m.ns == "attraction" for ms in arrays for m in ms)


def key_of(topic: str, type_name: str) -> str:
    ros_type = types.ros_type(type_name)
    return f"3/{topic.strip('/')}/{ros_type.dds_name}/{ros_type.type_hash}"


def test_a_ros_2_service_call_applies_a_fault_through_up_and_replies(procs: Procs, tmp_path: Path) -> None:
    """As `ros2 service call /zswarm/agent2/kill std_srvs/srv/Trigger` would on rmw_zenoh: a query
    on the service's key with the request's CDR and the client's attachment, one reply."""
    run_dir, endpoint, swarm = tmp_path / "run", f"tcp/127.0.0.1:{free_port()}", "tb" + str(free_port())
    small = ["--agents", "4", "--k", "3", "--arena", "8", "--seed", "5"]
    procs.start("up", zswarm_cmd("up", *small, "--ticks", "100000", "--pace", "40", "--run-dir", str(run_dir),
                                 "--listen", endpoint, "--quiet", "--swarm", swarm))  # fmt: skip
    procs.wait_for("up", lambda: len(ticks(read_jsonl(run_dir / "monitor.jsonl"))) >= 5, 60, "5 ticks of up")
    node_token = start_bridge(procs, None, "--connect", endpoint, "--swarm", swarm, *small,
                              "--run-dir", str(run_dir), "--no-markers")  # fmt: skip
    session_id = node_token.split("/")[2]
    trigger = types.ros_type("std_srvs/srv/Trigger")
    key = f"0/zswarm/agent2/kill/std_srvs::srv::dds_::Trigger_/{trigger.type_hash}"
    client_gid = bytes(range(16))
    with zenoh.open(zenoh_conf(connect=[endpoint])) as session:
        tokens = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**", timeout=2)
                  if r.ok is not None]  # fmt: skip
        server = f"@ros2_lv/0/{session_id}/0/"
        wanted = f"/SS/%/%zswarm/zswarm_bridge/%zswarm%agent2%kill/{trigger.dds_name}/{trigger.type_hash}/"
        assert any(t.startswith(server) and wanted in t for t in tokens), tokens
        request = bytes.fromhex("0001000000")  # Trigger_Request: the placeholder byte
        attachment = (7).to_bytes(8, "little") + time.time_ns().to_bytes(8, "little") + b"\x10" + client_gid
        replies = list(session.get(key, payload=request, attachment=attachment,
                                   target=zenoh.QueryTarget.ALL_COMPLETE, timeout=20))  # fmt: skip
    oks = [r.ok for r in replies if r.ok is not None]
    assert len(oks) == 1, replies
    response_type = typesys.get_types_from_msg("bool success\nstring message\n", "std_srvs/Trigger_Response")
    store = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    store.register(response_type)
    (name,) = response_type
    reply = store.deserialize_cdr(oks[0].payload.to_bytes(), name)
    assert (reply.success, reply.message) == (True, "kill applied to agent/2")
    att = oks[0].attachment.to_bytes()
    assert att[:8] == (7).to_bytes(8, "little") and att[16:] == b"\x10" + client_gid, "seq and GID echoed"
    def kills() -> list[dict[str, Any]]:
        return [r for r in read_jsonl(run_dir / "monitor.jsonl") if r.get("event") == "fault_kill"]

    assert wait_for(kills, 10, "the kill in the run's log")[0]["subject"] == "agent/2"
