"""The topics of the ROS 2 node and of a result's bag: names, message types and the monitor message's fields.

- in ``/joint_states`` (``sensor_msgs/msg/JointState``): the measured joint positions [rad], by name;
- in ``/human/points`` (``geometry_msgs/msg/PoseArray``): one pose per point of the human model, in its order, in
  the robot's base frame [m], stamped;
- out ``/casadi_hri/trajectory`` (``trajectory_msgs/msg/JointTrajectory``): the plan of every step (knots,
  positions [rad], velocities [rad/s]);
- out ``/casadi_hri/command`` (``sensor_msgs/msg/JointState``): the per-tick command after the monitor, position
  [rad] and velocity [rad/s], at the control rate;
- out ``/casadi_hri/monitor`` (``diagnostic_msgs/msg/DiagnosticArray``): one status per tick, the monitor's state
  and S - S_p.

The monitor message holds one ``DiagnosticStatus`` named :data:`MONITOR_NAME`: its ``level`` is OK (normal), WARN
(slowed) or ERROR (stopped), its ``message`` the state, and its ``values`` the keys of :data:`MONITOR_KEYS`.
"""

from __future__ import annotations

JOINT_STATES, HUMAN_POINTS = "/joint_states", "/human/points"
TRAJECTORY, COMMAND, MONITOR = "/casadi_hri/trajectory", "/casadi_hri/command", "/casadi_hri/monitor"
TYPES = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    HUMAN_POINTS: "geometry_msgs/msg/PoseArray",
    TRAJECTORY: "trajectory_msgs/msg/JointTrajectory",
    COMMAND: "sensor_msgs/msg/JointState",
    MONITOR: "diagnostic_msgs/msg/DiagnosticArray",
}
BASE_FRAME = "base"  # frame_id of the points and of the plans
MONITOR_NAME = "casadi_hri/monitor"
# The monitor status's values: state, path-speed scale [-], S [m], S_p [m], S - S_p [m], and the input status.
MONITOR_KEYS = ("state", "scale", "separation", "protective_distance", "margin", "input")
LEVELS = {"normal": 0, "slowed": 1, "stopped": 2}  # DiagnosticStatus OK, WARN, ERROR


def monitor_values(state: str, scale: float, separation: float, protective: float, status: str) -> dict[str, str]:
    """The monitor status's key-value pairs (:data:`MONITOR_KEYS`) as the strings a DiagnosticStatus holds."""
    numbers = (scale, separation, protective, separation - protective)
    return dict(zip(MONITOR_KEYS, (state, *(f"{v:.6g}" for v in numbers), status or "ok"), strict=True))
