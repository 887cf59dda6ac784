"""ROS 2: the node ``casadi-hri ros2`` (extra ``.[ros2]``) and the bag export (extra ``.[bag]``).

:mod:`.topics` names the topics and their message types; :mod:`.control` is the node's logic in plain Python (no
rclpy: the latest inputs and their checks, the planner step, the per-tick command); :mod:`.parameters` its ROS
parameters and what they build; :mod:`.node` the rclpy glue; :mod:`.player` a scene player and kinematic robot to
run it against; :mod:`.bag` writes a result file as a ROS 2 bag with the same topics (rosbags, no ROS install).
"""
