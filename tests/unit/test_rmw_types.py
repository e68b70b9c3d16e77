"""ROS 2 types through rosbags: every hash zswarm uses is the published one,
services are registered as rosidl describes them, and CDR bytes have the
layout ROS 2 puts on the wire."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rosbags.typesys")

from zswarm.rmw import types

# Published RIHS01 hashes (ROS 2 Jazzy; the same in Kilted): String and
# AddTwoInts are the examples of rmw_zenoh's design document (docs/design.md,
# commit 2feea92b2e42); the others are what `ros2 topic info -v` and the
# rosidl-generated type descriptions (share/<pkg>/msg/<Type>.json) of a ROS 2
# installation report, as quoted by public projects that talk to ROS 2 on
# rmw_zenoh (docs/ros2.md, "Types"), without their prefix RIHS01_.
PUBLISHED = {
    "std_msgs/msg/String": "df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "example_interfaces/srv/AddTwoInts": "e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a",
    "geometry_msgs/msg/Twist": "9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "geometry_msgs/msg/TwistStamped": "5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "nav_msgs/msg/Odometry": "3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "geometry_msgs/msg/PoseStamped": "10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "geometry_msgs/msg/PoseArray": "af0cc36d190e104d546d168d6b39df04fa4b4ccecf59cb4c9ed328d3d5004aa0",
    "std_msgs/msg/Bool": "feb91e995ff9ebd09c0cb3d2aed18b11077585839fb5db80193b62d74528f6c9",
    "std_msgs/msg/UInt32MultiArray": "6c2577c7ad3cbdcc2164a41c12f1d5ad314ea320f3fb1ee47e78019fe16bb5b0",
    "tf2_msgs/msg/TFMessage": "e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    "visualization_msgs/msg/MarkerArray": "86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf",
    "rosgraph_msgs/msg/Clock": "692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
    "service_msgs/msg/ServiceEventInfo": "41bcbbe07a75c9b52bc96bfd5c24d7f0fc0a08c0cb7921b3373c5732345a6f45",
    "std_srvs/srv/Trigger": "eeff2cd6fa5ad9d27cdf4dec64818317839b62f212a91e6b5304b634b2062c5f",
    "std_srvs/srv/Trigger_Request": "d010825374ce8918e72bfd826c82603e60f45419e932ea976f807b74a863a199",
    "std_srvs/srv/Trigger_Response": "2d946c21e2fc3f1e9ca6986a8191d85fcc70097a8bb7771a053564bc47009cdf",
    "std_srvs/srv/Trigger_Event": "ec4a1d26b0575e61906890342aba9523a2360e9845857c5590fa6e23bc39e1c2",
}


def test_every_type_has_its_published_hash() -> None:
    types.register_service("example_interfaces/srv/AddTwoInts", "int64 a\nint64 b\n", "int64 sum\n")
    for name, want in PUBLISHED.items():
        got = types.ros_type(name)
        assert (got.name, got.type_hash) == (name, "RIHS01_" + want)
    assert types.ros_type("std_srvs/srv/Trigger").dds_name == "std_srvs::srv::dds_::Trigger_"


def test_char_fields_hash_as_rosidl_makes_them_uint8() -> None:
    # rosbags itself hashes ServiceEventInfo's char[16] client_gid as char, which
    # gives another hash than ROS 2's: the store corrects it (and every service's with it).
    from rosbags.typesys import Stores, get_typestore

    plain = get_typestore(Stores.ROS2_JAZZY).hash_rihs01("service_msgs/msg/ServiceEventInfo")
    assert plain != "RIHS01_" + PUBLISHED["service_msgs/msg/ServiceEventInfo"]


def test_cdr_has_ros_2s_layout() -> None:
    # std_msgs/String "hello": encapsulation CDR_LE, uint32 length with the NUL, the bytes, the NUL.
    hello = types.encode("std_msgs/msg/String", types.new("std_msgs/msg/String", data="hello"))
    assert hello == bytes.fromhex("00010000") + (6).to_bytes(4, "little") + b"hello\x00"
    # Twist: six float64, aligned to 8 from the end of the encapsulation header.
    v = types.new("geometry_msgs/msg/Vector3", x=1.5, y=-2.0, z=0.0)
    w = types.new("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.25)
    twist = types.encode("geometry_msgs/msg/Twist", types.new("geometry_msgs/msg/Twist", linear=v, angular=w))
    assert twist == bytes.fromhex("00010000") + np.array([1.5, -2.0, 0.0, 0.0, 0.0, 0.25], "<f8").tobytes()
    # An empty request holds rosidl's one placeholder byte.
    empty = types.encode("std_srvs/srv/Trigger_Request", types.new("std_srvs/srv/Trigger_Request"))
    assert empty == bytes.fromhex("0001000000")


def test_messages_round_trip_and_helpers_agree() -> None:
    odom = types.new(
        "nav_msgs/msg/Odometry", header=types.header(1_700_000_000_123_456_789, "odom"),
        child_frame_id="base_footprint",
    )  # fmt: skip
    odom.pose.pose = types.pose(1.25, -3.5, 2.0)
    back = types.decode("nav_msgs/msg/Odometry", types.encode("nav_msgs/msg/Odometry", odom))
    assert (back.header.frame_id, back.child_frame_id) == ("odom", "base_footprint")
    assert types.stamp_ns(back.header.stamp) == 1_700_000_000_123_456_789
    assert (back.pose.pose.position.x, back.pose.pose.position.y) == (1.25, -3.5)
    assert types.yaw_of(back.pose.pose.orientation) == pytest.approx(2.0, abs=1e-12)
    assert back.pose.covariance.shape == (36,) and not back.pose.covariance.any()
    assert types.yaw_of(types.yaw_quaternion(-3.0)) == pytest.approx(-3.0, abs=1e-12)
    assert types.yaw_of(types.yaw_quaternion(math.pi / 2)) == pytest.approx(math.pi / 2)


def test_bad_input_is_refused_in_words() -> None:
    with pytest.raises(types.MessageError, match="not a nav_msgs/msg/Odometry"):
        types.decode("nav_msgs/msg/Odometry", b"\x00\x01\x00\x00\x05")
    with pytest.raises(KeyError, match="no ROS 2 type 'pkg/msg/Nothing'"):
        types.ros_type("pkg/msg/Nothing")
    with pytest.raises(TypeError, match="no field"):
        types.new("std_msgs/msg/Bool", value=True)
    with pytest.raises(ValueError, match="int32 seconds"):
        types.stamp(2**31 * 10**9)
    with pytest.raises(ValueError, match="NUL"):
        types.header(0, "a\x00b")
