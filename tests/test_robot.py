"""Robot loading, limits and configuration conversions, including every error path."""

import math
from pathlib import Path

import numpy as np
import pytest

from casadi_hri.core.robot import Robot, load_robot
from casadi_hri.core.robot_files import known_robots
from casadi_hri.exceptions import ConfigError, DataFileError, FrameNotFound, LimitError, RobotNotFound

PANDA_TOML = """[robot]
name = "my_panda"
source = "example-robot-data"
example_robot_data = "panda"
ee_frame = "panda_hand_tcp"
point_frames = ["panda_link2", "panda_hand_tcp"]
locked_joints = ["panda_finger_joint1", "panda_finger_joint2"]
"""
TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/><link name="l1"/><link name="l2"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="{velocity}"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="l1"/><child link="l2"/><origin xyz="0 0 0.5"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.4" effort="1" velocity="0.5"/>
  </joint>
</robot>
"""
TWO_LINK_TOML = """[robot]
name = "two_link"
source = "urdf"
urdf = "two_link.urdf"
ee_frame = "l2"
point_frames = ["l1", "l2"]
"""


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


def two_link(tmp_path: Path, toml_extra: str = "", velocity: str = "2.0") -> Path:
    write(tmp_path, "two_link.urdf", TWO_LINK_URDF.format(velocity=velocity))
    return write(tmp_path, "two_link.toml", TWO_LINK_TOML + toml_extra)


@pytest.fixture(scope="module")
def panda() -> Robot:
    return load_robot("panda")


@pytest.fixture(scope="module")
def kinova() -> Robot:
    return load_robot("kinova")


def test_known_robots() -> None:
    assert known_robots() == ("iiwa14", "kinova", "panda", "ur5", "xarm7")


@pytest.mark.parametrize(
    ("name", "nq", "ee_frame"),
    [("panda", 7, "panda_hand_tcp"), ("ur5", 6, "tool0"), ("xarm7", 7, "link_eef"), ("kinova", 6, None)],
)
def test_load_example_robot_data(name: str, nq: int, ee_frame: str | None) -> None:
    robot = load_robot(name)
    assert robot.name == name
    assert robot.nq == nq == len(robot.joint_names)
    assert ee_frame in (None, robot.ee_frame)
    assert robot.urdf_path.is_file()
    assert robot.urdf_bytes == robot.urdf_path.read_bytes()
    assert all(folder.is_dir() for folder in robot.package_dirs) and robot.package_dirs
    assert np.all(robot.velocity_limit > 0)
    assert np.all(robot.lower < robot.upper)
    assert not robot.lower.flags.writeable


def test_panda_fingers_locked(panda: Robot) -> None:
    assert panda.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert panda.model.nq == 7
    np.testing.assert_allclose(panda.upper[3], -0.0698)
    np.testing.assert_allclose(panda.velocity_limit, [2.175] * 4 + [2.61] * 3)


def test_kinova_continuous_joints(kinova: Robot) -> None:
    assert kinova.model.nq == 9
    assert kinova.continuous.tolist() == [True, False, False, True, False, True]
    assert np.all(np.isinf(kinova.lower[kinova.continuous])) and np.all(kinova.lower[kinova.continuous] < 0)
    assert np.all(np.isposinf(kinova.upper[kinova.continuous]))
    np.testing.assert_allclose(kinova.lower[1], 0.82030475, atol=1e-8)


def test_kinova_to_from_pinocchio(kinova: Robot) -> None:
    q = np.array([3.0, 1.0, 2.0, -2.5, 3.0, 0.5])
    qp = kinova.to_pinocchio(q)
    expected = [math.cos(3.0), math.sin(3.0), 1.0, 2.0, math.cos(-2.5), math.sin(-2.5), 3.0, math.cos(0.5)]
    np.testing.assert_allclose(qp, [*expected, math.sin(0.5)])
    np.testing.assert_allclose(kinova.from_pinocchio(qp), q)
    wrapped = kinova.from_pinocchio(kinova.to_pinocchio(q + 2 * math.pi * np.array([1, 0, 0, -1, 0, 2])))
    np.testing.assert_allclose(wrapped, q, atol=1e-12)


def test_iiwa14(data_dir: Path) -> None:
    robot = load_robot("iiwa14", data_dir)
    assert robot.joint_names == tuple(f"iiwa_joint_{i}" for i in range(1, 8))
    assert robot.point_frames[-1] == robot.ee_frame == "iiwa_link_ee"
    assert robot.package_dirs == ()
    assert robot.urdf_path == (data_dir / "comoto-paper" / "iiwa14.urdf").resolve()
    np.testing.assert_allclose(robot.upper, [2.96705972839, 2.09439510239] * 3 + [3.05432619099])
    position, rotation = robot.frame_pose(np.zeros(7), "iiwa_link_ee")
    np.testing.assert_allclose(position, [0, 0, 1.306], atol=1e-9)
    # tool0_joint has rpy (0, -pi/2, 0)
    pitch_minus_90 = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    np.testing.assert_allclose(rotation, pitch_minus_90, atol=1e-9)


def test_iiwa14_without_data_dir() -> None:
    with pytest.raises(DataFileError, match=r"comoto-paper/iiwa14\.urdf.*--data-dir"):
        load_robot("iiwa14")


def test_missing_urdf_with_data_dir(tmp_path: Path) -> None:
    config = write(tmp_path, "gone.toml", TWO_LINK_TOML.replace("two_link.urdf", "nowhere/gone.urdf"))
    with pytest.raises(DataFileError, match="nowhere/gone.urdf") as error:
        load_robot(config, tmp_path / "data")
    assert "--data-dir" not in str(error.value)


def test_urdf_relative_to_data_dir_first(tmp_path: Path) -> None:
    config = two_link(tmp_path)
    data = tmp_path / "data"
    data.mkdir()
    write(data, "two_link.urdf", TWO_LINK_URDF.format(velocity="7.0"))
    assert load_robot(config, data).velocity_limit[0] == 7.0
    assert load_robot(config).velocity_limit[0] == 2.0


def test_unknown_robot() -> None:
    with pytest.raises(RobotNotFound, match="'nao'.*iiwa14, kinova, panda, ur5, xarm7"):
        load_robot("nao")
    with pytest.raises(RobotNotFound, match="missing.toml not found.*panda"):
        load_robot(Path("missing.toml"))


def test_toml_path(tmp_path: Path) -> None:
    robot = load_robot(write(tmp_path, "p.toml", PANDA_TOML))
    assert robot.name == "my_panda"
    assert robot.point_frames == ("panda_link2", "panda_hand_tcp")


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        (
            'ee_frame = "panda_hand_tcp"',
            'ee_frame = "hand"',
            "ee_frame 'hand'; valid frames: universe, panda_link0",
        ),
        ('"panda_link2",', '"elbow",', "point frame 'elbow'; valid frames: .*panda_hand_tcp"),
    ],
)
def test_unknown_frame(tmp_path: Path, old: str, new: str, match: str) -> None:
    with pytest.raises(FrameNotFound, match=match):
        load_robot(write(tmp_path, "p.toml", PANDA_TOML.replace(old, new)))


def test_frame_pose_unknown_frame(panda: Robot) -> None:
    with pytest.raises(FrameNotFound, match="'gripper'.*panda_hand"):
        panda.frame_pose(np.zeros(7), "gripper")


@pytest.mark.parametrize(
    ("text", "error", "match"),
    [
        ("[robot\nname = 1", ConfigError, "malformed TOML"),
        (PANDA_TOML + 'colour = "red"\n', ConfigError, "unknown key 'robot.colour'.*valid keys: name"),
        (PANDA_TOML + "[other]\n", ConfigError, r"top-level keys \['other', 'robot'\]"),
        ("robot = 3\n", ConfigError, "expected a table"),
        (
            PANDA_TOML.replace('"panda_hand_tcp"\n', "3\n"),
            ConfigError,
            "robot.ee_frame = 3.*expected a string",
        ),
        (PANDA_TOML.replace('["panda_link2", ', '["panda_link2", 2, '), ConfigError, "list of strings"),
        (PANDA_TOML + "velocity_limit = [1, true]\n", ConfigError, "velocity_limit.*list of numbers"),
        (
            PANDA_TOML.replace('ee_frame = "panda_hand_tcp"\n', ""),
            ConfigError,
            "missing key 'robot.ee_frame'",
        ),
        (PANDA_TOML.replace('"example-robot-data"', '"sdf"'), ConfigError, "'sdf'.*example-robot-data, urdf"),
        (
            PANDA_TOML.replace('source = "example-robot-data"', 'source = "urdf"'),
            ConfigError,
            "needs.*robot.urdf",
        ),
        (PANDA_TOML + 'urdf = "x.urdf"\n', ConfigError, "not 'robot.urdf'"),
        (PANDA_TOML.replace('= "panda"', '= "pandas"'), ConfigError, "'pandas'.*expected one of.*panda"),
        (PANDA_TOML.replace('= "panda"', '= "anymal"'), ConfigError, "not a fixed-base URDF robot"),
        (PANDA_TOML.replace('"panda_finger_joint2"', '"finger"'), ConfigError, "'finger' .*valid joints"),
        (PANDA_TOML + "velocity_limit = [1.0, 2.0]\n", ConfigError, r"has 2 values; expected 7"),
        (PANDA_TOML + "velocity_limit = [1, 1, 1, 0, 1, 1, 1]\n", ConfigError, "expected finite values > 0"),
        (
            PANDA_TOML + "[robot.position_limits]\nlow = [0]\n",
            ConfigError,
            "position_limits.low.*lower, upper",
        ),
        (PANDA_TOML + "[robot.position_limits]\nlower = 0\n", ConfigError, "lower = 0.*list of numbers"),
        (
            PANDA_TOML + "[robot.position_limits]\nlower = [-9, 0, 0, -2, 0, 0, 0]\n",
            ConfigError,
            "outside the URDF",
        ),
    ],
)
def test_bad_config(tmp_path: Path, text: str, error: type, match: str) -> None:
    config = write(tmp_path, "bad.toml", text)
    with pytest.raises(error, match=match) as raised:
        load_robot(config)
    assert str(config) in str(raised.value)


def test_position_limits_tighten(tmp_path: Path) -> None:
    robot = load_robot(two_link(tmp_path, "[robot.position_limits]\nlower = [-0.5, 0.1]\nupper = [0.5, 0.3]\n"))
    np.testing.assert_allclose(robot.lower, [-0.5, 0.1])
    np.testing.assert_allclose(robot.upper, [0.5, 0.3])


def test_velocity_limit_sources(tmp_path: Path) -> None:
    np.testing.assert_allclose(load_robot(two_link(tmp_path)).velocity_limit, [2.0, 0.5])
    toml = two_link(tmp_path, "velocity_limit = [1, 0.25]\n", velocity="0")
    np.testing.assert_allclose(load_robot(toml).velocity_limit, [1.0, 0.25])
    np.testing.assert_allclose(load_robot(toml, velocity_limit=[3.0, 0.1]).velocity_limit, [3.0, 0.1])
    with pytest.raises(ConfigError, match=r"velocity_limit argument has 1 values; expected 2"):
        load_robot(toml, velocity_limit=[3.0])
    with pytest.raises(ConfigError, match=r"velocity_limit \[3.0, -1.0\] in the velocity_limit argument"):
        load_robot(toml, velocity_limit=[3.0, -1.0])


def test_zero_urdf_velocity_needs_toml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"no positive velocity limit for joints \['j1'\].*robot.velocity_limit"):
        load_robot(two_link(tmp_path, velocity="0"))


def test_check_within_limits(tmp_path: Path, kinova: Robot) -> None:
    robot = load_robot(two_link(tmp_path))
    robot.check_within_limits(np.array([1.0, 0.0]))
    with pytest.raises(LimitError, match=r"start joint 'j1' = 1.5 rad is above its upper limit 1 rad"):
        robot.check_within_limits(np.array([1.5, 0.2]))
    with pytest.raises(LimitError, match=r"goal joint 'j2' = -0.1 m is below its lower limit 0 m"):
        robot.check_within_limits(np.array([0.0, -0.1]), what="goal")
    with pytest.raises(ConfigError, match="expected 2 finite numbers"):
        robot.check_within_limits(np.array([0.0, 0.1, 0.2]))
    with pytest.raises(ConfigError, match="expected 2 finite numbers"):
        robot.check_within_limits(np.array([0.0, math.nan]))
    kinova.check_within_limits(np.array([100.0, 1.0, 2.0, -100.0, 3.0, 50.0]))


def test_clamp(tmp_path: Path, kinova: Robot) -> None:
    robot = load_robot(two_link(tmp_path))
    q = np.array([-3.0, 0.2])
    np.testing.assert_allclose(robot.clamp(q), [-1.0, 0.2])
    np.testing.assert_allclose(q, [-3.0, 0.2])
    np.testing.assert_allclose(robot.clamp(np.array([0.5, 9.0])), [0.5, 0.4])
    np.testing.assert_allclose(
        kinova.clamp(np.array([9.0, 0.0, 9.0, -9.0, 1.0, 9.0])),
        [9, 0.82030475, 5.95157275, -9, 1.0, 9],
        atol=1e-8,
    )
    with pytest.raises(ConfigError, match="expected 2 finite numbers"):
        robot.clamp(np.zeros(3))
