"""The swarm as ROS 2 sees it: the bridge process (`zswarm ros2-bridge`, docs/ros2.md).

`bridge` republishes the world's ticks and the agents' states on
rmw_zenoh's keys (poses, TF, markers, /clock) and applies faults asked
for by ROS 2 service calls; the ROS 2 names and types it uses are
`zswarm.rmw`'s. Nothing here needs ROS 2 installed; docs/ros2.md says
what has not been tried against a real one.
"""
