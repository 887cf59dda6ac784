"""The rclpy glue of ``casadi-hri ros2``: messages in and out of :class:`~casadi_hri.ros2.control.Controller`.

Imports rclpy and the message packages (the ``.[ros2]`` extra, in a venv of its own). Two timers on one
single-threaded executor: the control tick at the control rate (publishes ``/casadi_hri/command`` and
``/casadi_hri/monitor``) and the planner step every ``replan_period`` (publishes ``/casadi_hri/trajectory``). The
message-to-command latency is the time from a ``/joint_states`` message's arrival to the publication of the first
command after it.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from dataclasses import fields
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from casadi_hri.planner.step import Step
from casadi_hri.ros2.control import Command
from casadi_hri.ros2.parameters import NodeParameters, build_controller
from casadi_hri.ros2.topics import LEVELS, MONITOR_NAME, monitor_values
from casadi_hri.storage import atomic_write

QUEUE = 10  # the depth of every publisher (reliable, volatile: the ROS defaults)
LATEST = 1  # the depth of the subscriptions: a node that falls behind reads the newest message, not a queued old one


class PlannerNode(Node):
    """The node ``casadi_hri``: parameters of :class:`NodeParameters`, topics of :mod:`casadi_hri.ros2.topics`."""

    def __init__(self) -> None:
        super().__init__("casadi_hri")
        defaults = NodeParameters()
        values = {f.name: self.declare_parameter(f.name, getattr(defaults, f.name)).value for f in fields(defaults)}
        self.params = NodeParameters(**values)
        self.get_logger().info(f"building the planner of scenario {self.params.scenario!r} (compiles on first use)")
        self.controller, scenario, replan_period = build_controller(self.params)
        self.names = list(scenario.robot.joint_names)
        self.dt = scenario.spec.dt
        self._start = self.get_clock().now().nanoseconds
        self._arrival: int | None = None  # the first /joint_states arrival not yet answered by a command [ns]
        self.latencies: list[float] = []
        self.counts: Counter[str] = Counter()
        self.statuses: Counter[str] = Counter()
        p = self.params
        self.create_subscription(JointState, p.joint_states_topic, self._on_joint_state, LATEST)
        self.create_subscription(PoseArray, p.points_topic, self._on_points, LATEST)
        self.trajectory = self.create_publisher(JointTrajectory, p.trajectory_topic, QUEUE)
        self.command = self.create_publisher(JointState, p.command_topic, QUEUE)
        self.monitor = self.create_publisher(DiagnosticArray, p.monitor_topic, QUEUE)
        self.create_timer(self.controller.period, self._tick)
        self.create_timer(replan_period, self._replan)
        self.get_logger().info(
            f"robot {scenario.robot.name} ({len(self.names)} joints): ticks at {1 / self.controller.period:g} Hz, "
            f"a plan every {replan_period:g} s; listening on {p.joint_states_topic} and {p.points_topic}"
        )

    # --- clock --------------------------------------------------------------------------------------------------
    def _now(self) -> float:
        """The node's clock [s] (since its start)."""
        return (self.get_clock().now().nanoseconds - self._start) * 1e-9

    def _seconds(self, stamp) -> float:
        return (stamp.sec * 1_000_000_000 + stamp.nanosec - self._start) * 1e-9

    def _stamp(self, t: float):
        return rclpy.time.Time(nanoseconds=self._start + round(t * 1e9)).to_msg()

    # --- inputs -------------------------------------------------------------------------------------------------
    def _count(self, kind: str, problem: str) -> None:
        self.counts[kind] += 1
        if problem:
            self.statuses[problem.split(":")[0]] += 1

    def _on_joint_state(self, msg: JointState) -> None:
        arrival = self.get_clock().now().nanoseconds
        problem = self.controller.joint_state(
            self._now(), self._seconds(msg.header.stamp), msg.name, msg.position, msg.velocity
        )
        self._count("joint_states", problem)
        if not problem and self._arrival is None:
            self._arrival = arrival

    def _on_points(self, msg: PoseArray) -> None:
        points = np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses]).reshape(-1, 3)
        problem = self.controller.points(self._now(), self._seconds(msg.header.stamp), msg.header.frame_id, points)
        self._count("points", problem)

    # --- outputs ------------------------------------------------------------------------------------------------
    def _tick(self) -> None:
        command = self.controller.tick(self._now())
        if command.position is not None:
            msg = JointState(name=self.names, position=command.position.tolist(), velocity=command.velocity.tolist())
            msg.header.stamp, msg.header.frame_id = self._stamp(command.time), self.params.frame
            self.command.publish(msg)
            self.counts["commands"] += 1
            if self._arrival is not None:
                self.latencies.append((self.get_clock().now().nanoseconds - self._arrival) * 1e-9)
                self._arrival = None
        self.monitor.publish(self._monitor_message(command))
        self.statuses[command.status.split(":")[0] or "ok"] += 1

    def _monitor_message(self, command: Command) -> DiagnosticArray:
        values = monitor_values(command.state, command.scale, command.separation, command.protective, command.status)
        status = DiagnosticStatus(
            level=bytes([LEVELS[command.state]]),
            name=MONITOR_NAME,
            message=command.state,
            hardware_id=self.names[0],
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._stamp(command.time)
        return msg

    def _replan(self) -> None:
        step = self.controller.replan(self._now())
        if step is not None:
            self.trajectory.publish(self._trajectory_message(step))
            self.counts["plans"] += 1
            self.statuses[f"plan {step.fallback}"] += 1

    def _trajectory_message(self, step: Step) -> JointTrajectory:
        velocities = np.vstack([step.U, np.zeros((1, step.U.shape[1]))])
        msg = JointTrajectory(joint_names=self.names)
        msg.header.stamp, msg.header.frame_id = self._stamp(step.time), self.params.frame
        for k, (x, v) in enumerate(zip(step.X, velocities, strict=True)):
            ns = round(k * self.dt * 1e9)
            duration = Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            msg.points.append(
                JointTrajectoryPoint(positions=x.tolist(), velocities=v.tolist(), time_from_start=duration)
            )
        return msg

    def summary(self) -> dict:
        """Message counts, statuses and the message-to-command latency [ms] (median, p99, max) so far."""
        latency = 1e3 * np.asarray(self.latencies)
        quantiles = {"median": 50, "p99": 99, "max": 100}
        return {
            "counts": dict(self.counts),
            "statuses": dict(self.statuses),
            "latency_ms": {k: float(np.percentile(latency, q)) for k, q in quantiles.items()} if len(latency) else {},
            "latency_samples": len(latency),
        }


def run(ros_args: list[str]) -> int:
    """Run the node until ``duration`` (then 0) or Ctrl-C (KeyboardInterrupt, which the CLI turns into status 130);
    writes the summary file (parameter ``summary``) in both cases.

    rclpy's own signal handlers are off, so that Ctrl-C interrupts the build (a first compile) as well as the loop.
    """
    rclpy.init(args=["casadi-hri", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = PlannerNode()
        deadline = time.monotonic() + node.params.duration if node.params.duration else math.inf
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        if node is not None:
            summary = node.summary()
            node.get_logger().info(f"summary: {json.dumps(summary)}")
            if node.params.summary:
                atomic_write(Path(node.params.summary), json.dumps(summary, indent=1))
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
