"""ROS 2: the node ``casadi-hri ros2`` (extra ``.[ros2]``) and the bag export (extra ``.[bag]``).

:mod:`.topics` names the topics and their message types; :mod:`.control` is the node's logic in plain Python (no
rclpy: latest inputs, their checks, the planner step and the per-tick command); :mod:`.node` is the rclpy glue;
:mod:`.bag` writes a result file as a ROS 2 bag with the same topics (rosbags, no ROS install needed).
"""
