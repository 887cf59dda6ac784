"""Robot loading, limits and configuration conversions, including every error path."""

import dataclasses
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_hri.core.kinematics import forward_kinematics
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import Robot, load_robot
from casadi_hri.core.robot_files import known_robots
from casadi_hri.exceptions import ConfigError, DataFileError, FrameNotFound, LimitError, RobotNotFound

ROBOTS = Path(__file__).resolve().parent / "robots"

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
        (PANDA_TOML + "[robot.base_pose]\nxy = [0, 0]\n", ConfigError, "base_pose.xy.*valid keys: xyz, rpy"),
        (PANDA_TOML + "[robot.base_pose]\nxyz = [0, 0]\n", ConfigError, "base_pose.xyz.*has 2 values; expected 3"),
        (PANDA_TOML + "[robot.base_pose]\nrpy = [0, nan, 0]\n", ConfigError, "base_pose.rpy.*3 finite numbers"),
        (PANDA_TOML + "[robot.base_pose]\nxyz = [0, 0, inf]\n", ConfigError, "base_pose.xyz.*3 finite numbers"),
        (PANDA_TOML + "[robot.base_pose]\nxyz = [0, 1e3, 0]\n", ConfigError, "MAX_BASE_OFFSET = 5"),
        (PANDA_TOML + "base_pose = [0, 0, 0]\n", ConfigError, "base_pose = .*expected a table"),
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


def _pinocchio_model(robot: Robot) -> pin.Model:
    """The robot's URDF as pinocchio reads it (its base at the origin), with the robot's other joints locked."""
    full = pin.buildModelFromUrdf(str(robot.urdf_path))
    locked = [full.getJointId(name) for name in full.names[1:] if name not in robot.joint_names]
    return pin.buildReducedModel(full, locked, pin.neutral(full))


def test_base_pose_moves_every_frame_into_the_world(tmp_path: Path) -> None:
    base = "[robot.base_pose]\nxyz = [0.4, -0.3, 0.75]\nrpy = [0.2, -0.1, 2.5]\n"
    robot = load_robot(write(tmp_path, "p.toml", PANDA_TOML + base))
    world_base = pin.SE3(pin.rpy.rpyToMatrix(0.2, -0.1, 2.5), np.array([0.4, -0.3, 0.75]))
    np.testing.assert_allclose(robot.base_pose, world_base.homogeneous)
    reference = _pinocchio_model(robot)
    data = reference.createData()
    fk = forward_kinematics(robot)
    for q in np.random.default_rng(0).uniform(robot.lower, robot.upper, (20, robot.nq)):
        pin.framesForwardKinematics(reference, data, q)
        expected = {name: world_base * data.oMf[reference.getFrameId(name)] for name in robot.point_frames}
        points, ee_pos, ee_rot = (np.asarray(value) for value in fk(q))
        for column, name in enumerate(robot.point_frames):
            np.testing.assert_allclose(points[:, column], expected[name].translation, atol=1e-10)
            np.testing.assert_allclose(robot.frame_pose(q, name)[0], expected[name].translation, atol=1e-10)
        np.testing.assert_allclose(ee_pos.ravel(), expected["panda_hand_tcp"].translation, atol=1e-10)
        np.testing.assert_allclose(ee_rot, expected["panda_hand_tcp"].rotation, atol=1e-10)


def test_base_pose_is_in_the_cache_key(tmp_path: Path) -> None:
    spec = ProblemSpec(horizon=2, human_joints=("head",), n_goals=1, z_floor=None)
    plain = load_robot(two_link(tmp_path))
    identity = load_robot(two_link(tmp_path, "[robot.base_pose]\nxyz = [0, 0, 0]\n"))
    moved = load_robot(two_link(tmp_path, "[robot.base_pose]\nxyz = [0, 0, 0.01]\n"))
    keys = [Problem(robot, spec).structure_key() for robot in (plain, identity, moved)]
    assert keys[0] == keys[1] != keys[2]
    turned = load_robot(two_link(tmp_path, "[robot.base_pose]\nrpy = [0, 0, 1e-6]\n"))
    assert Problem(turned, spec).structure_key() not in keys


def test_robot_refuses_a_base_pose_that_is_no_rigid_transform(tmp_path: Path) -> None:
    robot = load_robot(two_link(tmp_path))
    for bad in (np.eye(3), np.diag([1.0, 1.0, -1.0, 1.0]), np.full((4, 4), math.nan), 2 * np.eye(4), "up"):
        with pytest.raises(ConfigError, match="base_pose of robot 'two_link'.*4x4 rigid transform"):
            dataclasses.replace(robot, base_pose=bad)


def test_a_link_and_a_joint_sharing_a_name_resolve_to_the_body_frame() -> None:
    robot = load_robot(ROBOTS / "shared_names.toml")
    assert robot.joint_names == ("shoulder", "wrist")
    frames = {(frame.name, frame.type) for frame in robot.model.frames}
    assert {("tool", pin.FrameType.BODY), ("tool#joint", pin.FrameType.FIXED_JOINT)} <= frames
    assert {("elbow", pin.FrameType.BODY), ("elbow#joint", pin.FrameType.FIXED_JOINT)} <= frames
    reference = pin.buildModelFromUrdf(str(robot.urdf_path))
    data = reference.createData()
    fk = forward_kinematics(robot)
    for q in np.random.default_rng(1).uniform(robot.lower, robot.upper, (10, robot.nq)):
        pin.framesForwardKinematics(reference, data, np.array([q[0], 0.0, q[1]]))  # the elbow locked at 0
        for column, name in enumerate(robot.point_frames):
            body = data.oMf[reference.getFrameId(name, pin.FrameType.BODY)]
            np.testing.assert_allclose(np.asarray(fk(q)[0])[:, column], body.translation, atol=1e-10)
            np.testing.assert_allclose(robot.frame_pose(q, name)[0], body.translation, atol=1e-10)


def test_z1_with_its_shared_gripper_stator_name_loads(tmp_path: Path) -> None:
    text = PANDA_TOML.replace('"panda"', '"z1"').replace("panda_hand_tcp", "gripperStator")
    text = text.replace('"panda_link2"', '"link02"').replace("locked_joints", "# locked_joints")
    robot = load_robot(write(tmp_path, "z1.toml", text))
    assert robot.nq == 7 and robot.ee_frame == "gripperStator"
    assert "gripperStator#joint" in [frame.name for frame in robot.model.frames]


# --- a hostile robot folder: every file pinocchio cannot model is one line and exit 2 from the CLI -----------------

LIMIT = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'


def _joint(name: str, parent: str, child: str, kind: str = "revolute", inner: str = LIMIT) -> str:
    return f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>{inner}</joint>'


def _chain(joints: int, kind: str = "revolute") -> str:
    links = "".join(f'<link name="l{i}"/>' for i in range(joints + 1))
    inner = f'<origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>{LIMIT}'
    joint_text = "".join(_joint(f"j{i}", f"l{i}", f"l{i + 1}", kind, inner) for i in range(joints))
    return f'<robot name="c">{links}{joint_text}</robot>'


def _two(first: str = LIMIT, second_kind: str = "revolute") -> str:
    return (
        '<robot name="t"><link name="l0"/><link name="l1"/><link name="l2"/>'
        f"{_joint('j0', 'l0', 'l1', inner=first)}{_joint('j1', 'l1', 'l2', second_kind)}</robot>"
    )


LAUGHS = (
    '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">'
    + "".join(f'<!ENTITY {chr(98 + i)} "{("&" + chr(97 + i) + ";") * 10}">' for i in range(8))
    + ']><robot name="&i;"><link name="l0"/></robot>'
)
HOSTILE = {
    "no joints": ('<robot name="r"><link name="base"/></robot>', "", "no movable joint"),
    "only fixed joints": (_chain(3, "fixed"), "", r"no movable joint \(3 joints, all fixed\)"),
    "1,000 joints": (_chain(1000), "", "MAX_URDF_JOINTS = 500"),
    "60 planned joints": (_chain(60), "", "MAX_PLANNED_JOINTS = 50"),
    "every joint locked": (_two(), 'locked_joints = ["j0", "j1"]\n', "locks every movable joint"),
    "a locked fixed joint": (_two(second_kind="fixed"), 'locked_joints = ["j1"]\n', "'j1' .* is not a joint"),
    "duplicate joint names": (_two().replace("'j1'", "'j0'").replace('"j1"', '"j0"'), "", "two <joint>.*'j0'"),
    "duplicate link names": (
        _two().replace('<link name="l2"/>', '<link name="l1"/><link name="l2"/>'),
        "",
        "two <link>",
    ),
    "a joint without a name": (_two().replace('name="j1"', ""), "", "a <joint> without a name"),
    "a NaN limit": (_two(LIMIT.replace('lower="-1"', 'lower="nan"')), "", "limit lower='nan'.*finite number"),
    "an infinite velocity": (_two(LIMIT.replace('velocity="1"', 'velocity="inf"')), "", "velocity='inf'"),
    "a NaN origin": (_two(f'<origin xyz="0 nan 0"/>{LIMIT}'), "", "origin xyz='0 nan 0'"),
    "a zero axis": (_two(f'<axis xyz="0 0 0"/>{LIMIT}'), "", "nonzero axis"),
    "lower above upper": (_two(LIMIT.replace('lower="-1"', 'lower="2"')), "", "lower=2 > upper=1"),
    "no limit on a revolute joint": (_two(""), "", "no <limit>"),
    "a limit without effort": (_two(LIMIT.replace('effort="1" ', "")), "", "<limit> .* has no effort"),
    "a floating joint": (_two(second_kind="floating"), "", "type 'floating'.*fixed-base"),
    "an unknown joint type": (_two(second_kind="spherical"), "", "type 'spherical'"),
    "a missing child link": (_two().replace('<child link="l2"/>', '<child link="l9"/>'), "", "child link 'l9'"),
    "two roots": (_two().replace("</robot>", '<link name="extra"/></robot>'), "", "2 root links"),
    "a link with two parents": (_two().replace('<child link="l1"/>', '<child link="l2"/>', 1), "", "child of two"),
    "a loop": (_two().replace('<child link="l2"/>', '<child link="l0"/>'), "", r"links \['l0', 'l1'\].*in a loop"),
    "not XML": ("<robot><link", "", "cannot parse URDF"),
    "not a robot": ("<sdf/>", "", "root element <sdf>"),
    "entity expansion": (LAUGHS, "", "cannot parse URDF"),
    "a mesh folder in a symlink loop": (_two(), 'mesh_dirs = ["loop/meshes"]\n', "robot.mesh_dirs.*cannot be resolv"),
    "a package in a symlink loop": (
        _two(),
        '[robot.packages]\narm = "loop"\n',
        "robot.packages.arm.*cannot be resolved",
    ),
}


def hostile_folder(folder: Path, case: str) -> Path:
    """A robot folder holding case's URDF, a TOML for it and a symlink loop ``loop`` (loop -> ring -> loop)."""
    urdf, extra, _ = HOSTILE[case]
    folder.mkdir(exist_ok=True)
    (folder / "robot.urdf").write_text(urdf)
    (folder / "loop").symlink_to("ring")
    (folder / "ring").symlink_to("loop")
    text = '[robot]\nname = "hostile"\nsource = "urdf"\nurdf = "robot.urdf"\nee_frame = "l0"\npoint_frames = ["l0"]\n'
    return write(folder, "robot.toml", text + extra)


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_robot_folder_is_one_line_from_the_cli(tmp_path: Path, case: str, capsys) -> None:
    from casadi_hri.cli import main

    toml = hostile_folder(tmp_path, case)
    try:
        status = main(["codegen", "--robot", str(toml)])
    except SystemExit as exit_:
        status = exit_.code
    out, err = capsys.readouterr()
    assert status == 2 and "Traceback" not in out + err, (status, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("casadi-hri: error: "), err
    assert re.search(HOSTILE[case][2], lines[0]), lines[0]


@pytest.mark.parametrize("case", ["no joints", "every joint locked", "5,000 joints"])
def test_what_crashed_pinocchio_is_one_line_in_a_process_of_its_own(tmp_path: Path, case: str) -> None:
    if case == "5,000 joints":  # pinocchio's parser overflows its stack on this chain (a segmentation fault)
        HOSTILE[case] = (_chain(5000), "", "MAX_URDF_JOINTS = 500")
    toml = hostile_folder(tmp_path, case)
    command = [sys.executable, "-m", "casadi_hri.cli", "codegen", "--robot", str(toml)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2, (done.returncode, done.stderr)  # -11 for a segmentation fault
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr and re.search(HOSTILE[case][2], lines[0]), done.stderr


def test_a_urdf_in_a_symlink_loop_is_a_config_error(tmp_path: Path) -> None:
    toml = hostile_folder(tmp_path, "no joints")
    (tmp_path / "robot.urdf").unlink()
    (tmp_path / "robot.urdf").symlink_to("robot.urdf")
    with pytest.raises(ConfigError, match="robot.urdf = 'robot.urdf' in .* cannot be resolved: Symlink loop"):
        load_robot(toml)
