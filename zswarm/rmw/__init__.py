"""ROS 2 on rmw_zenoh, with no ROS 2 installed: names, types, a node (docs/ros2.md).

`names` spells what rmw_zenoh puts on Zenoh (keys, liveliness tokens, QoS
strings, GIDs, attachments), `types` encodes and decodes ROS 2 messages and
gives their type hashes (through rosbags), and `node` is one ROS 2 node on
a Zenoh session, with publishers, subscriptions and service servers. The
bridge (`zswarm.ros2`) and the ROS 2 body (`zswarm.body.ros2`) use it; it
imports nothing else of zswarm.
"""
