"""A scene player and kinematic robot for the ROS 2 node: ``python -m casadi_hri.ros2.player --scenario uola-120``.

The other side of ``casadi-hri ros2``, for a demonstration or a test without a robot: it plays the scenario's
recorded person on ``/human/points`` (the UOLA skeleton in the robot's base frame, stamped, in real time from the
node's first ``/casadi_hri/monitor`` message), integrates a kinematic robot from the node's ``/casadi_hri/command``
velocities (each one reached over one control period at constant acceleration, from the task's start at rest) and
publishes its ``/joint_states`` at the control rate. It stops once the end effector has held the goal pose for
``--hold`` seconds, or after ``--timeout``, and writes a trace (``--out``): every command's stamp and the robot's
positions, the monitor's states and the command transport times.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseArray
from rclpy.node import Node
from sensor_msgs.msg import JointState

from casadi_hri.core.costs import orientation_error
from casadi_hri.interpolation import interp_rows
from casadi_hri.ros2 import topics
from casadi_hri.sim.scenario import load_scenario
from casadi_hri.storage import atomic_write


class Player(Node):
    """Plays a scenario's person and integrates its robot from the node's commands."""

    def __init__(self, scenario, rate: float) -> None:
        super().__init__("casadi_hri_player")
        self.scenario, self.period = scenario, 1.0 / rate
        self.robot = scenario.robot
        self.q = np.asarray(scenario.task.start, dtype=float).copy()
        self.q0, self.v = self.q.copy(), np.zeros_like(self.q)
        self.truth = scenario.human.truth
        self.goal = self.robot.frame_pose(scenario.task.target, self.robot.ee_frame)
        self.begin: float | None = None  # when the scene started [s, ROS clock]
        self.stamps: list[float] = []
        self.positions: list[list[float]] = []
        self.transport: list[float] = []
        self.monitor: list[tuple[float, str, str]] = []
        self.at_goal_since: float | None = None
        self.joint_states = self.create_publisher(JointState, topics.JOINT_STATES, 10)
        self.points = self.create_publisher(PoseArray, topics.HUMAN_POINTS, 10)
        self.create_subscription(JointState, topics.COMMAND, self._on_command, 10)
        self.create_subscription(DiagnosticArray, topics.MONITOR, self._on_monitor, 10)
        self.create_timer(self.period, self._publish)

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_monitor(self, msg: DiagnosticArray) -> None:
        if self.begin is None:
            self.begin = self.now()
            self.get_logger().info("the node is up: the scene starts")
        values = {kv.key: kv.value for kv in msg.status[0].values}
        self.monitor.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, values["state"], values["input"]))

    def _on_command(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.transport.append(self.now() - stamp)
        index = [list(msg.name).index(j) for j in self.robot.joint_names]
        velocity = np.asarray(msg.velocity)[index]  # reached at the end of the tick, at constant acceleration
        self.q, self.v = self.q + 0.5 * self.period * (self.v + velocity), velocity
        self.stamps.append(stamp)
        self.positions.append(self.q.tolist())

    def scene_time(self, t: float) -> float:
        return float(self.truth.times[0] + (t - self.begin))

    def _publish(self) -> None:
        now = self.get_clock().now()
        state = JointState(name=list(self.robot.joint_names), position=self.q.tolist())
        state.header.stamp = now.to_msg()
        self.joint_states.publish(state)
        if self.begin is None:
            return
        t = np.array([self.scene_time(now.nanoseconds * 1e-9)])
        person = interp_rows(t, self.truth.times, self.truth.joints)[0]
        msg = PoseArray()
        msg.header.stamp, msg.header.frame_id = now.to_msg(), topics.BASE_FRAME
        for x, y, z in person:
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = float(x), float(y), float(z)
            msg.poses.append(pose)
        self.points.publish(msg)

    def goal_errors(self) -> tuple[float, float]:
        position, rotation = self.robot.frame_pose(self.q, self.robot.ee_frame)
        return float(np.linalg.norm(position - self.goal[0])), orientation_error(rotation, self.goal[1])

    def trace(self) -> dict:
        position, rotation = self.goal_errors()
        return {
            "scenario": self.scenario.name,
            "period": self.period,
            "begin": self.begin,
            "scene_start": float(self.truth.times[0]),
            "q0": self.q0.tolist(),
            "stamps": self.stamps,
            "q": self.positions,
            "transport": self.transport,
            "monitor": self.monitor,
            "goal_error": [position, rotation],
        }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m casadi_hri.ros2.player", description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="uola-120", help="the scenario whose person and robot play (uola-120)")
    parser.add_argument("--data-dir", type=Path, help="the shared data folder")
    parser.add_argument("--out", type=Path, help="write the trace JSON here")
    parser.add_argument("--timeout", type=float, default=60.0, help="stop this long after the scene starts [s]")
    parser.add_argument("--wait", type=float, default=600.0, help="wait this long for the node (a first compile) [s]")
    parser.add_argument("--hold", type=float, default=1.0, help="stop once the goal is held this long [s]")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario, args.data_dir, predictor="recorded", clamp_start=True)  # no training
    rclpy.init()
    player = Player(scenario, scenario.planning.safety.rate)
    sim = scenario.sim
    waited, started = time.monotonic(), None
    try:
        while rclpy.ok():
            now = time.monotonic()
            started = now if started is None and player.begin is not None else started
            if now - (waited if started is None else started) > (args.wait if started is None else args.timeout):
                break
            rclpy.spin_once(player, timeout_sec=0.05)
            position, rotation = player.goal_errors()
            at_goal = position <= sim.goal_tolerance and rotation <= sim.rot_tolerance
            player.at_goal_since = (player.at_goal_since or player.now()) if at_goal else None
            if player.at_goal_since is not None and player.now() - player.at_goal_since >= args.hold:
                break
    finally:
        trace = player.trace()
        if args.out:
            atomic_write(args.out, json.dumps(trace))
        player.destroy_node()
        rclpy.try_shutdown()
    position, rotation = trace["goal_error"]
    print(f"player: {len(trace['stamps'])} commands; EE {1e3 * position:.1f} mm, {rotation:.3f} rad from the goal")
    return 0


if __name__ == "__main__":
    sys.exit(main())
