"""Symbolic forward kinematics in CasADi SX, transcribed joint by joint from a pinocchio model.

The PyPI ``pin`` wheels ship without ``pinocchio.casadi``, so the transcription is ours:

- joint placement: ``oMi[j] = oMi[parent] * jointPlacements[j] * M_j(q)``, where ``M_j`` rotates about the
  joint axis (Rodrigues formula) for revolute joints and translates along it for prismatic joints;
- frame placement: ``oMi[frame.parentJoint] * frame.placement``.

Continuous joints use the planner's single angle.
"""

from __future__ import annotations

import casadi
import numpy as np
import pinocchio as pin

from casadi_hri.core.robot import CONTINUOUS_JOINT_TYPES, PRISMATIC_JOINT_TYPES, Robot
from casadi_hri.exceptions import UnsupportedJoint

REVOLUTE_JOINT_TYPES = CONTINUOUS_JOINT_TYPES | {
    "JointModelRX",
    "JointModelRY",
    "JointModelRZ",
    "JointModelRevoluteUnaligned",
}
_MOTION_LINEAR = slice(0, 3)
_MOTION_ANGULAR = slice(3, 6)


class _Pose:
    """A rigid transform (rotation R, translation p) with numeric or symbolic entries."""

    def __init__(self, rotation: casadi.SX | np.ndarray, translation: casadi.SX | np.ndarray) -> None:
        self.rotation = casadi.SX(rotation)
        self.translation = casadi.SX(translation).reshape((3, 1))

    @classmethod
    def from_se3(cls, placement: pin.SE3) -> _Pose:
        return cls(placement.rotation, placement.translation)

    def __mul__(self, other: _Pose) -> _Pose:
        return _Pose(
            casadi.mtimes(self.rotation, other.rotation),
            self.translation + casadi.mtimes(self.rotation, other.translation),
        )


def _rotation(axis: np.ndarray, angle: casadi.SX) -> casadi.SX:
    """Rodrigues formula R = cos(a) I + sin(a) [k]x + (1 - cos(a)) k k^T, unit axis k [-], angle a [rad]."""
    cos, sin = casadi.cos(angle), casadi.sin(angle)
    skew = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return cos * np.eye(3) + sin * skew + (1 - cos) * np.outer(axis, axis)


def _joint_motion(model: pin.Model, joint_id: int, q: casadi.SX) -> _Pose:
    """The transform M_j(q) of one joint, or UnsupportedJoint naming it and its type."""
    joint = model.joints[joint_id]
    kind = joint.shortname()
    if joint.nv != 1 or kind not in REVOLUTE_JOINT_TYPES | PRISMATIC_JOINT_TYPES:
        raise UnsupportedJoint(
            f"joint {model.names[joint_id]!r} has type {kind}; the symbolic kinematics supports "
            f"{', '.join(sorted(REVOLUTE_JOINT_TYPES | PRISMATIC_JOINT_TYPES))}"
        )
    joint_data = joint.createData()
    joint.calc(joint_data, pin.neutral(model))
    subspace = np.asarray(joint_data.S).reshape(6)  # motion subspace: (linear, angular) unit axis
    value = q[joint.idx_v]
    if kind in PRISMATIC_JOINT_TYPES:
        return _Pose(np.eye(3), subspace[_MOTION_LINEAR] * value)
    return _Pose(_rotation(subspace[_MOTION_ANGULAR], value), np.zeros(3))


def forward_kinematics(robot: Robot) -> casadi.Function:
    """Build the symbolic forward kinematics of a robot.

    Args:
        robot: The robot; its planning coordinates are one angle [rad] / position [m] per joint.

    Returns:
        casadi.Function "fk" with input "q" (nq x 1) and outputs "points" (3 x m, origins [m] of
        ``robot.point_frames`` in the world frame, the base at ``robot.base_pose``), "ee_pos" (3 x 1) [m] and
        "ee_rot" (3 x 3), the pose of ``robot.ee_frame``.

    Raises:
        UnsupportedJoint: A joint type other than revolute, continuous or prismatic.
    """
    model = robot.model
    q = casadi.SX.sym("q", robot.nq)
    joint_poses = [_Pose(np.eye(3), np.zeros(3))]  # the universe
    for joint_id in range(1, model.njoints):
        parent = joint_poses[model.parents[joint_id]]
        placement = _Pose.from_se3(model.jointPlacements[joint_id])
        joint_poses.append(parent * placement * _joint_motion(model, joint_id, q))

    def frame_pose(name: str) -> _Pose:
        frame = model.frames[model.getFrameId(name)]
        return joint_poses[frame.parentJoint] * _Pose.from_se3(frame.placement)

    points = casadi.horzcat(*[frame_pose(name).translation for name in robot.point_frames])
    ee = frame_pose(robot.ee_frame)
    return casadi.Function("fk", [q], [points, ee.translation, ee.rotation], ["q"], ["points", "ee_pos", "ee_rot"])


def positions(fk: casadi.Function, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numeric distance-point origins (K, m, 3) [m] and EE positions (K, 3) [m] of K configurations Q (K, nq).

    Args:
        fk: the Function of :func:`forward_kinematics`.
        Q: configurations [rad], one per row.
    """
    Q = np.asarray(Q, dtype=float)
    points, ee, _ = fk.map(len(Q))(Q.T)
    return np.asarray(points).reshape(3, len(Q), -1).transpose(1, 2, 0), np.asarray(ee).T
