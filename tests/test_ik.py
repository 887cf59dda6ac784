"""Closed-loop IK: a planar two-link arm against its closed form, full and tool-axis poses on the Panda, the joint
limits, the error paths, and the default scenario's EE poses against its hand-written joint solutions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_hri.core.ik import POSITION_TOLERANCE, ROTATION_TOLERANCE, PoseGoal, solve_ik
from casadi_hri.core.robot import Robot, load_robot
from casadi_hri.exceptions import ConfigError, UnreachableGoal
from casadi_hri.sim.scenario import SCENARIOS_DIR
from casadi_hri.sim.scenario_file import read_scenario_file

# Planar 2R arm in the x-y plane: links of 0.6 m and 0.4 m, joint limits [-2, 2] and [-limit, limit] rad.
PLANAR_URDF = """<?xml version="1.0"?>
<robot name="planar">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.6 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-{limit}" upper="{limit}" effort="1" velocity="1"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0.4 0 0"/></joint>
</robot>
"""
PLANAR_TOML = """[robot]
name = "planar"
source = "urdf"
urdf = "planar.urdf"
ee_frame = "tip"
point_frames = ["l2", "tip"]
"""
L1, L2 = 0.6, 0.4


def planar(tmp_path: Path, limit: float = 3.0) -> Robot:
    (tmp_path / "planar.urdf").write_text(PLANAR_URDF.format(limit=limit))
    (tmp_path / "planar.toml").write_text(PLANAR_TOML)
    return load_robot(tmp_path / "planar.toml")


def test_planar_arm_matches_the_closed_form(tmp_path: Path) -> None:
    robot = planar(tmp_path)
    x, y = 0.5, 0.6
    q = solve_ik(robot, PoseGoal([x, y, 0.0]), seed=np.array([0.0, 1.0]))
    elbow = math.acos((x * x + y * y - L1 * L1 - L2 * L2) / (2 * L1 * L2))  # elbow-left branch (seed q2 > 0)
    shoulder = math.atan2(y, x) - math.atan2(L2 * math.sin(elbow), L1 + L2 * math.cos(elbow))
    np.testing.assert_allclose(q, [shoulder, elbow], atol=1e-4)
    np.testing.assert_allclose(robot.frame_pose(q, "tip")[0], [x, y, 0.0], atol=POSITION_TOLERANCE)
    mirrored = solve_ik(robot, PoseGoal([x, y, 0.0]), seed=np.array([1.5, -1.0]))  # the other branch
    np.testing.assert_allclose(mirrored[1], -elbow, atol=1e-4)


def test_out_of_reach_names_the_pose_and_the_gap(tmp_path: Path) -> None:
    robot = planar(tmp_path)
    with pytest.raises(UnreachableGoal) as error:
        solve_ik(robot, PoseGoal([1.5, 0.0, 0.0]), what="start")
    message = str(error.value)
    assert "unreachable start pose for robot 'planar' (EE frame 'tip'): position [1.5, 0.0, 0.0] m" in message
    assert "stays 0.5 m away" in message  # 1.5 m - (0.6 + 0.4) m, the arm stretched towards the goal
    assert "\n" not in message


def test_joint_limits_are_respected(tmp_path: Path) -> None:
    robot = planar(tmp_path, limit=1.0)  # the elbow bends at most 1 rad: the tip stays >= 0.87 m from the base
    inner = 0.5 * math.sqrt(L1 * L1 + L2 * L2 + 2 * L1 * L2 * math.cos(1.0))
    with pytest.raises(UnreachableGoal, match="within the joint limits"):
        solve_ik(robot, PoseGoal([inner, 0.0, 0.0]))
    q = solve_ik(robot, PoseGoal([0.9, 0.1, 0.0]))
    assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
    np.testing.assert_allclose(robot.frame_pose(q, "tip")[0], [0.9, 0.1, 0.0], atol=POSITION_TOLERANCE)


@pytest.fixture(scope="module")
def panda() -> Robot:
    return load_robot("panda")


def test_full_pose_of_a_known_configuration(panda: Robot) -> None:
    q0 = np.array([0.3, -0.2, 0.1, -1.9, 0.2, 1.8, 0.4])
    position, rotation = panda.frame_pose(q0, panda.ee_frame)
    q = solve_ik(panda, PoseGoal(position, rotation=rotation))
    p, r = panda.frame_pose(q, panda.ee_frame)
    assert np.linalg.norm(p - position) < POSITION_TOLERANCE
    assert np.linalg.norm(pin.log3(r @ rotation.T)) < ROTATION_TOLERANCE


def test_tool_direction_leaves_the_rotation_about_the_axis_free(panda: Robot) -> None:
    q = solve_ik(panda, PoseGoal([0.4, 0.2, 0.35], tool_direction=[1.0, 0.0, -1.0]))
    p, r = panda.frame_pose(q, panda.ee_frame)
    assert np.linalg.norm(p - [0.4, 0.2, 0.35]) < POSITION_TOLERANCE
    angle = math.acos(np.clip(r @ panda.tool_axis @ (np.array([1.0, 0.0, -1.0]) / math.sqrt(2)), -1, 1))
    assert angle < ROTATION_TOLERANCE


@pytest.mark.parametrize("name", ["panda", "ur5", "xarm7"])
def test_default_poses_reproduce_the_hand_written_joint_solutions(name: str) -> None:
    """Seeded at the hand-written joints, IK of the default task's EE poses stays on them (they solve the poses)."""
    task = read_scenario_file(SCENARIOS_DIR / "default.toml")["task"]
    robot = load_robot(name)
    for joints, position in (("start", "start_position"), ("target", "goal_position")):
        hand = np.array(task[name][joints])
        goal = PoseGoal(task[position], tool_direction=task["tool_direction"])
        np.testing.assert_allclose(solve_ik(robot, goal, seed=hand), hand, atol=2e-3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"position": [0.1, 0.2]}, "expected 3 finite numbers"),
        ({"position": [0.1, 0.2, math.nan]}, "expected 3 finite numbers"),
        ({"position": [0, 0, 0], "rotation": np.eye(3), "tool_direction": [0, 0, 1]}, "not both"),
        ({"position": [0, 0, 0], "rotation": 2 * np.eye(3)}, "not a rotation matrix"),
        ({"position": [0, 0, 0], "tool_direction": [0, 0, 0]}, "not all zero"),
    ],
)
def test_bad_pose_goals(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        PoseGoal(**kwargs)
