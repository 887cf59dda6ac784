"""Symbolic forward kinematics against pinocchio.framesForwardKinematics."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_hri.core.kinematics import forward_kinematics
from casadi_hri.core.robot import Robot, load_robot
from casadi_hri.exceptions import UnsupportedJoint

TOLERANCE = 1e-10
N_CONFIGURATIONS = 100
ERD_ROBOTS = ("panda", "ur5", "xarm7", "kinova")

SYNTHETIC_URDF = """<?xml version="1.0"?>
<robot name="synthetic">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/><link name="l5"/>
  <link name="tool"/>
  <joint name="twist" type="revolute">
    <parent link="base"/><child link="l1"/><origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.2 0.5"/>
    <axis xyz="0.6 0.8 0"/><limit lower="-2" upper="2" effort="1" velocity="1.5"/>
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="l1"/><child link="l2"/><origin xyz="0 0 0.2" rpy="0 0.4 0"/>
    <axis xyz="1 0 0"/><limit lower="-0.3" upper="0.5" effort="1" velocity="0.4"/>
  </joint>
  <joint name="oblique_slide" type="prismatic">
    <parent link="l2"/><child link="l3"/><origin xyz="0.05 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0.6 -0.8"/><limit lower="-0.2" upper="0.2" effort="1" velocity="0.3"/>
  </joint>
  <joint name="spin" type="continuous">
    <parent link="l3"/><child link="l4"/><origin xyz="0 0.1 0.1" rpy="-0.7 0 0.2"/>
    <axis xyz="0.48 0.6 0.64"/><limit effort="1" velocity="2"/>
  </joint>
  <joint name="flip" type="revolute">
    <parent link="l4"/><child link="l5"/><origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="tool_mount" type="fixed">
    <parent link="l5"/><child link="tool"/><origin xyz="0.03 0.02 0.15" rpy="0.1 0.2 0.3"/>
  </joint>
</robot>
"""
SYNTHETIC_TOML = """[robot]
name = "synthetic"
source = "urdf"
urdf = "synthetic.urdf"
ee_frame = "tool"
point_frames = ["l1", "l2", "l3", "l4", "l5", "tool"]
"""
PLANAR_TOML = """[robot]
name = "planar"
source = "urdf"
urdf = "planar.urdf"
ee_frame = "l1"
point_frames = ["l1"]
"""
PLANAR_URDF = """<?xml version="1.0"?>
<robot name="planar">
  <link name="base"/><link name="l1"/>
  <joint name="floor" type="planar"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/></joint>
</robot>
"""


def random_configurations(robot: Robot, rng: np.random.Generator) -> np.ndarray:
    """Configurations within the limits (continuous joints: any angle in [-2 pi, 2 pi]), shape (n, nq)."""
    lower = np.where(robot.continuous, -2 * math.pi, robot.lower)
    upper = np.where(robot.continuous, 2 * math.pi, robot.upper)
    return rng.uniform(lower, upper, size=(N_CONFIGURATIONS, robot.nq))


def assert_matches_pinocchio(robot: Robot, seed: int = 0) -> None:
    """FK of every frame of the model (as point frames) and of the EE agrees with pinocchio."""
    every_frame = dataclasses.replace(robot, point_frames=tuple(frame.name for frame in robot.model.frames))
    fk = forward_kinematics(every_frame)
    data = robot.model.createData()
    ee_id = robot.model.getFrameId(robot.ee_frame)
    for q in random_configurations(robot, np.random.default_rng(seed)):
        points, ee_pos, ee_rot = (np.array(value) for value in fk(q))
        pin.framesForwardKinematics(robot.model, data, robot.to_pinocchio(q))
        expected = np.column_stack([placement.translation for placement in data.oMf])
        np.testing.assert_allclose(points, expected, rtol=0, atol=TOLERANCE)
        np.testing.assert_allclose(ee_pos.ravel(), data.oMf[ee_id].translation, rtol=0, atol=TOLERANCE)
        np.testing.assert_allclose(ee_rot, data.oMf[ee_id].rotation, rtol=0, atol=TOLERANCE)


@pytest.mark.parametrize("name", ERD_ROBOTS)
def test_fk_matches_pinocchio(name: str) -> None:
    assert_matches_pinocchio(load_robot(name))


def test_fk_matches_pinocchio_iiwa14(data_dir: Path) -> None:
    assert_matches_pinocchio(load_robot("iiwa14", data_dir))


def test_fk_interface() -> None:
    robot = load_robot("kinova")
    fk = forward_kinematics(robot)
    assert fk.name() == "fk"
    assert fk.name_in() == ["q"]
    assert fk.name_out() == ["points", "ee_pos", "ee_rot"]
    assert fk.size_in("q") == (robot.nq, 1)
    assert fk.size_out("points") == (3, len(robot.point_frames))
    assert fk.size_out("ee_pos") == (3, 1)
    assert fk.size_out("ee_rot") == (3, 3)
    q = robot.clamp(np.full(robot.nq, 1.0))
    points = np.array(fk(q=q)["points"])
    for column, frame in enumerate(robot.point_frames):
        np.testing.assert_allclose(points[:, column], robot.frame_pose(q, frame)[0], atol=TOLERANCE)


def test_synthetic_unaligned_prismatic_fixed(tmp_path: Path) -> None:
    (tmp_path / "synthetic.urdf").write_text(SYNTHETIC_URDF)
    (tmp_path / "synthetic.toml").write_text(SYNTHETIC_TOML)
    robot = load_robot(tmp_path / "synthetic.toml")
    kinds = [joint.shortname() for joint in list(robot.model.joints)[1:]]
    assert kinds == [
        "JointModelRevoluteUnaligned",
        "JointModelPX",
        "JointModelPrismaticUnaligned",
        "JointModelRevoluteUnboundedUnaligned",
        "JointModelRevoluteUnaligned",
    ]
    assert robot.continuous.tolist() == [False, False, False, True, False]
    assert_matches_pinocchio(robot, seed=1)


def test_planar_joint_is_unsupported(tmp_path: Path) -> None:
    (tmp_path / "planar.urdf").write_text(PLANAR_URDF)
    (tmp_path / "planar.toml").write_text(PLANAR_TOML)
    with pytest.raises(UnsupportedJoint, match="'floor'.*'planar'"):
        load_robot(tmp_path / "planar.toml")


def test_helical_joint_is_unsupported() -> None:
    robot = load_robot("ur5")
    model = pin.Model()
    joint_id = model.addJoint(0, pin.JointModelHZ(0.1), pin.SE3.Identity(), "screw")
    model.addJointFrame(joint_id)
    helical = dataclasses.replace(
        robot,
        model=model,
        ee_frame="screw",
        point_frames=("screw",),
        joint_names=("screw",),
        lower=[-1.0],
        upper=[1.0],
        velocity_limit=[1.0],
        continuous=[False],
        acceleration_limit=[10.0],
    )
    with pytest.raises(UnsupportedJoint, match="'screw'.*JointModelHZ"):
        forward_kinematics(helical)
