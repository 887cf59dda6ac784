"""``casadi-hri ros2``: the ROS 2 node (needs the ``.[ros2]`` extra, in a venv of its own)."""

from __future__ import annotations

import argparse

from casadi_hri.exceptions import ConfigError

ROS_MODULES = ("rclpy", "builtin_interfaces", "diagnostic_msgs", "geometry_msgs", "sensor_msgs", "trajectory_msgs")


def cmd_ros2(args: argparse.Namespace) -> int:
    """Run the node with the ROS arguments after ``--ros-args`` (parameters: ``-p name:=value``)."""
    try:
        from casadi_hri.ros2.node import run
    except ModuleNotFoundError as e:
        if (e.name or "").split(".")[0] not in ROS_MODULES:
            raise
        raise ConfigError(
            f"casadi-hri ros2 needs the ROS 2 wheels (no module {e.name!r}): in a venv of its own, "
            "pip install 'casadi_hri[ros2]'"
        ) from None
    return run(["--ros-args", *args.ros_args] if args.ros_args else [])
