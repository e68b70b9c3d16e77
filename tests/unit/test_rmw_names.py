"""rmw_zenoh's keys, tokens, GIDs and attachments, as its design document
gives them (ros2/rmw_zenoh docs/design.md at commit 2feea92b2e42)."""

from __future__ import annotations

import random

import pytest

from zswarm.rmw import names as rmw

POSE_STAMPED = rmw.RosType(
    "geometry_msgs/msg/PoseStamped", "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
)

STRING = rmw.RosType(
    "std_msgs/msg/String", "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
)
ADD_TWO_INTS = rmw.RosType(
    "example_interfaces/srv/AddTwoInts",
    "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a",
)


def test_topic_keys_are_the_design_documents_examples() -> None:
    assert rmw.topic_key(0, "/chatter", STRING) == (
        "0/chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    )
    assert rmw.topic_key(0, rmw.join_name("/robot1", "chatter"), STRING) == (
        "0/robot1/chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    )
    assert rmw.topic_key(2, "/add_two_ints", ADD_TWO_INTS) == (
        "2/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/"
        "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
    )


def test_liveliness_tokens_are_the_design_documents_examples() -> None:
    assert rmw.node_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "/", "listener") == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    )
    hash_ = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    assert rmw.entity_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, 10, "/", "listener", "/chatter",
                            STRING, rmw.QoS(depth=10), kind="MS") == (
        f"@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
        f"std_msgs::msg::dds_::String_/{hash_}/::,10:,:,:,,"
    )  # fmt: skip
    assert rmw.entity_token(2, "8b20917502ee955ac4476e0266340d5c", 0, 10, "/", "talker", "/chatter",
                            STRING, rmw.QoS(depth=7)) == (
        f"@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        f"std_msgs::msg::dds_::String_/{hash_}/::,7:,:,:,,"
    )  # fmt: skip
    srv = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
    assert rmw.entity_token(2, "f9980ee0495eaafb3e38f0d19e2eae12", 0, 10, "/", "add_two_ints_server",
                            "/add_two_ints", ADD_TWO_INTS, rmw.QoS(depth=10), kind="SS") == (
        f"@ros2_lv/2/f9980ee0495eaafb3e38f0d19e2eae12/0/10/SS/%/%/add_two_ints_server/%add_two_ints/"
        f"example_interfaces::srv::dds_::AddTwoInts_/{srv}/::,10:,:,:,,"
    )  # fmt: skip
    assert rmw.entity_token(2, "e1dc8d1b45ae8717fce78689cc655685", 0, 10, "/", "add_two_ints_client",
                            "/add_two_ints", ADD_TWO_INTS, rmw.QoS(depth=10), kind="SC") == (
        f"@ros2_lv/2/e1dc8d1b45ae8717fce78689cc655685/0/10/SC/%/%/add_two_ints_client/%add_two_ints/"
        f"example_interfaces::srv::dds_::AddTwoInts_/{srv}/::,10:,:,:,,"
    )  # fmt: skip


def test_a_namespaced_publisher_token_mangles_every_slash() -> None:
    token = rmw.entity_token(0, "ab" * 16, 0, 3, "/zswarm", "zswarm_bridge", "/zswarm/agent4/pose",
                             POSE_STAMPED, rmw.QoS())  # fmt: skip
    parts = token.split("/")
    assert parts[:9] == ["@ros2_lv", "0", "ab" * 16, "0", "3", "MP", "%", "%zswarm", "zswarm_bridge"]
    assert parts[9:] == ["%zswarm%agent4%pose", "geometry_msgs::msg::dds_::PoseStamped_",
                         POSE_STAMPED.type_hash, "::,10:,:,:,,"]  # fmt: skip


def test_qos_strings_leave_out_the_defaults() -> None:
    assert rmw.qos_keyexpr(rmw.DEFAULT_QOS) == "::,:,:,:,,"
    assert rmw.qos_keyexpr(rmw.QoS(reliability=2, durability=1, history=2, depth=5)) == "2:1:2,5:,:,:,,"


def test_the_attachment_is_the_documented_layout_and_zenohs_serialization() -> None:
    zext = pytest.importorskip("zenoh.ext")
    rng = random.Random(7)
    for _ in range(50):
        seq, stamp = rng.randrange(1, 2**62), rng.randrange(0, 2**62)
        g = bytes(rng.randrange(256) for _ in range(16))
        raw = rmw.attachment(seq, stamp, g)
        assert len(raw) == 8 + 8 + 1 + 16
        assert raw == seq.to_bytes(8, "little") + stamp.to_bytes(8, "little") + b"\x10" + g
        # rmw_zenoh serializes it with Zenoh's serializer: the same bytes
        assert raw == zext.z_serialize((zext.Int64(seq), zext.Int64(stamp), g)).to_bytes()
        assert rmw.parse_attachment(raw) == (seq, stamp, g)
    with pytest.raises(ValueError, match="16 bytes"):
        rmw.attachment(1, 1, b"short")


def test_the_gid_is_xxh3_128_of_the_token_little_endian() -> None:
    pytest.importorskip("xxhash")
    # XXH3-128 of the empty input is 99aa06d3014798d86001c324468d497f (xxHash's own test vector).
    assert rmw.gid("") == bytes.fromhex("99aa06d3014798d86001c324468d497f")[::-1]
    token = rmw.node_token(0, "ab" * 16, 0, "/", "n")
    assert rmw.gid(token) == rmw.gid(token) and rmw.gid(token) != rmw.gid(token + "x")


def test_names_are_checked() -> None:
    assert rmw.check_namespace("/") == "/" and rmw.check_namespace("/a/b_2") == "/a/b_2"
    for bad in ("", "zswarm", "/a/", "/2a", "/a b", "/a//b"):
        with pytest.raises(ValueError, match="namespace"):
            rmw.check_namespace(bad)
    with pytest.raises(ValueError, match="node name"):
        rmw.check_node_name("9lives")
    with pytest.raises(ValueError, match="domain"):
        rmw.check_domain(233)
    for good in ("/cmd_vel", "/robot1/3d/scan"):
        assert rmw.check_topic(good) == good
    for bad in ("cmd_vel", "/", "/3d", "/a//b", "/a/", "/a b", "/a__b"):
        with pytest.raises(ValueError, match="topic"):
            rmw.check_topic(bad)
    with pytest.raises(ValueError, match="kind"):
        rmw.entity_token(0, "z", 0, 1, "/", "n", "/t", STRING, rmw.QoS(), kind="XX")
