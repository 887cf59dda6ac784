"""A result file as a ROS 2 bag with the node's topics (``casadi-hri export r.json --bag DIR``; extra ``.[bag]``).

The bag is written with ``rosbags`` (pure Python, no ROS install), in the rosbag2 format (version 8, SQLite 3
storage), with the message definitions of ROS 2 Jazzy; ``ros2 bag info``, ``ros2 bag play``, Foxglove and rosbags
read it. Its topics are those of :mod:`casadi_hri.ros2.topics`, stamped with the run's times [s]:

- ``/joint_states``: the executed positions at every control instant of the monitor trace;
- ``/casadi_hri/command``: every control step's command, the position it reaches and the velocity of the step;
- ``/casadi_hri/monitor``: every control step's monitor state, path-speed scale, S, S_p and S - S_p;
- ``/casadi_hri/trajectory``: every replan's plan, its knots ``dt`` apart;
- ``/human/points``: the ground-truth person (when the result holds one), one pose per point, identity orientation.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.ros2.topics import (
    BASE_FRAME,
    COMMAND,
    HUMAN_POINTS,
    JOINT_STATES,
    LEVELS,
    MONITOR,
    MONITOR_NAME,
    TRAJECTORY,
    TYPES,
    monitor_values,
)
from casadi_hri.sim.result import RunResult

BAG_VERSION = 8


def _typestore() -> Any:
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ConfigError("--bag needs rosbags: pip install 'casadi_hri[bag]'") from None
    return get_typestore(Stores.ROS2_JAZZY)


def _nanoseconds(t: float) -> int:
    return int(round(float(t) * 1e9))


class _Messages:
    """Builds the messages of one result with a rosbags typestore."""

    def __init__(self, typestore: Any, result: RunResult) -> None:
        self.types = typestore.types
        self.result = result
        self.names = list(result.joint_names)

    def stamp(self, t: float) -> Any:
        ns = _nanoseconds(t)
        return self.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    def header(self, t: float) -> Any:
        return self.types["std_msgs/msg/Header"](stamp=self.stamp(t), frame_id=BASE_FRAME)

    def joint_state(self, t: float, position: np.ndarray, velocity: np.ndarray | None = None) -> Any:
        empty = np.zeros(0)
        return self.types["sensor_msgs/msg/JointState"](
            header=self.header(t),
            name=self.names,
            position=np.asarray(position, dtype=float),
            velocity=empty if velocity is None else np.asarray(velocity, dtype=float),
            effort=empty,
        )

    def poses(self, t: float, points: np.ndarray) -> Any:
        point, quaternion, pose = (self.types[f"geometry_msgs/msg/{n}"] for n in ("Point", "Quaternion", "Pose"))
        identity = quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        items = [pose(position=point(x=float(x), y=float(y), z=float(z)), orientation=identity) for x, y, z in points]
        return self.types["geometry_msgs/msg/PoseArray"](header=self.header(t), poses=items)

    def trajectory(self, t: float, X: np.ndarray, dt: float) -> Any:
        point = self.types["trajectory_msgs/msg/JointTrajectoryPoint"]
        duration = self.types["builtin_interfaces/msg/Duration"]
        velocities = np.vstack([np.diff(X, axis=0) / dt, np.zeros((1, X.shape[1]))])
        empty = np.zeros(0)
        points = []
        for k, (x, v) in enumerate(zip(X, velocities, strict=True)):
            ns = _nanoseconds(k * dt)
            points.append(
                point(
                    positions=x.astype(float),
                    velocities=v,
                    accelerations=empty,
                    effort=empty,
                    time_from_start=duration(sec=ns // 10**9, nanosec=ns % 10**9),
                )
            )
        return self.types["trajectory_msgs/msg/JointTrajectory"](
            header=self.header(t), joint_names=self.names, points=points
        )

    def monitor(self, t: float, state: str, scale: float, separation: float, protective: float) -> Any:
        key_value = self.types["diagnostic_msgs/msg/KeyValue"]
        status = self.types["diagnostic_msgs/msg/DiagnosticStatus"]
        values = monitor_values(state, scale, separation, protective, "")
        diagnostic = status(
            level=LEVELS[state],
            name=MONITOR_NAME,
            message=state,
            hardware_id=self.result.robot,
            values=[key_value(key=k, value=v) for k, v in values.items()],
        )
        return self.types["diagnostic_msgs/msg/DiagnosticArray"](header=self.header(t), status=[diagnostic])


def messages(result: RunResult, typestore: Any) -> Iterator[tuple[str, float, Any]]:
    """(topic, time [s], message) of every message of the result's bag, topic by topic.

    Raises:
        DataFileError: the result has no control-rate monitor trace (it predates it: run it again).
    """
    trace = result.monitor
    if not trace or "separation" not in trace:
        raise DataFileError("the result has no control-rate monitor trace (made by an older version); run it again")
    build = _Messages(typestore, result)
    times, q = np.asarray(trace["times"], dtype=float), np.asarray(trace["q"], dtype=float)
    for t, position in zip(times, q, strict=True):
        yield JOINT_STATES, t, build.joint_state(t, position)
    velocity = np.diff(q, axis=0) / np.diff(times)[:, None]
    for i in range(len(times) - 1):
        yield COMMAND, times[i], build.joint_state(times[i], q[i + 1], velocity[i])
    for i in range(len(times) - 1):
        values = (trace["state"][i], trace["sdot"][i], trace["separation"][i], trace["protective_distance"][i])
        yield MONITOR, times[i], build.monitor(times[i], *values)
    dt = float(result.settings["problem"]["dt"])
    for record in result.replans:
        yield TRAJECTORY, record.time, build.trajectory(record.time, record.plan_q, dt)
    if result.human_truth:
        for t, points in zip(result.human_truth["times"], result.human_truth["joints"], strict=True):
            yield HUMAN_POINTS, t, build.poses(t, points)


def export_bag(result: RunResult, folder: Path) -> dict[str, int]:
    """Write the result as a ROS 2 bag in a new folder; the message count of each topic.

    The bag is written into a temporary folder beside ``folder``, then renamed: a failed export leaves nothing.

    Raises:
        ConfigError: rosbags is not installed.
        DataFileError: ``folder`` exists, its parent folder is missing, or the bag cannot be written.
    """
    typestore = _typestore()
    from rosbags.rosbag2 import Writer, WriterError

    folder = Path(folder)
    if os.path.lexists(folder):
        raise DataFileError(f"--bag {folder} exists; expected a new folder (a bag is never written over)")
    if not folder.parent.is_dir():
        raise DataFileError(f"--bag {folder}: folder {folder.parent} does not exist (create it first)")
    counts: dict[str, int] = {}
    try:
        staging = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name[:50]}."))
    except OSError as e:
        raise DataFileError(f"cannot write the bag {folder}: {e.strerror}") from None
    try:
        with Writer(staging / folder.name, version=BAG_VERSION) as writer:
            connections: dict[str, Any] = {}
            for topic, t, message in messages(result, typestore):
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, TYPES[topic], typestore=typestore)
                writer.write(connections[topic], _nanoseconds(t), typestore.serialize_cdr(message, TYPES[topic]))
                counts[topic] = counts.get(topic, 0) + 1
        os.rename(staging / folder.name, folder)
    except (OSError, WriterError) as e:
        raise DataFileError(f"cannot write the bag {folder}: {getattr(e, 'strerror', None) or e}") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return counts
