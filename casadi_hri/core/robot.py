"""Loading a robot arm: reduced pinocchio model, planned joints, limits, end effector and distance points.

Over 400 lines because the loader's checks of a robot file stay beside the :class:`Robot` they build.

A robot is described by a TOML file (``models/robots/<name>.toml`` for the known robots, or any path)::

    [robot]
    name = "panda"
    source = "example-robot-data"          # or "urdf"
    example_robot_data = "panda"           # with source = "example-robot-data"
    # urdf = "comoto-paper/iiwa14.urdf"    # with source = "urdf": absolute, else data_dir- then TOML-relative,
    # urdf = "python://airo_models/arms/ur5e/ur5e.urdf"   # or inside an installed Python package
    ee_frame = "panda_hand_tcp"
    tool_axis = [0.0, 0.0, 1.0]                     # optional: the EE frame's axis out of the tool (default z)
    point_frames = ["panda_link2", "panda_link3"]   # distance points, base -> tip
    locked_joints = ["panda_finger_joint1"]         # optional, locked at their neutral position
    velocity_limit = [2.0, 2.0]                     # optional [rad/s]/[m/s], overrides the URDF
    acceleration_limit = [10.0, 10.0]               # optional [rad/s^2]/[m/s^2] (default ACCELERATION_LIMIT)
    mesh_dirs = ["meshes"]                          # optional: folders searched for the URDF's meshes
    body_radius = 0.15                              # optional [m]: capsule radius between the distance points
    contact_area = 1.0                              # optional [cm^2]: ISO/TS 15066 Annex A contact area
    [robot.base_pose]                               # optional: the base's pose in the world (table) frame
    xyz = [0.0, 0.0, 0.0]                           # [m]
    rpy = [0.0, 0.0, 0.0]                           # [rad] roll, pitch, yaw about the fixed x, y, z (URDF <origin>)
    [robot.position_limits]                         # optional, tightens the URDF limits
    lower = [-1.0, -1.0]
    upper = [1.0, 1.0]
    [robot.packages]                                # optional: package://<name>/... -> <folder>/...
    my_arm_description = "../my_arm_description"

Every path in the file (``urdf``, ``mesh_dirs``, ``packages``) is absolute, relative to the TOML file's folder (a
relative ``urdf`` is looked up in the data folder first), or ``python://<package>/<path>`` inside an installed Python
package. The meshes are only read by the replay.

The URDF is checked (:mod:`.urdf_check`) before pinocchio parses it. The base pose is applied to the model, so every
frame pose is in the world frame. A name that a link and a joint share (Z1's ``gripperStator``) is the link's frame;
the joint's becomes ``<name>#joint``.

The planning coordinates are one angle [rad] or position [m] per joint. Continuous joints, (cos, sin) in pinocchio,
are one unbounded angle for the planner (``Robot.to_pinocchio``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from casadi_hri.core.robot_files import (
    SOURCE_ERD,
    erd_urdf,
    known_robots,
    read_config,
    resolve_urdf,
    silenced_output,
    toml_path,
)
from casadi_hri.core.robot_files import config_path as find_config
from casadi_hri.core.robot_model import (
    base_pose_of,
    check_frame,
    check_joints,
    numbers,
    park_body_names,
    placed_at,
    restore_body_names,
    rigid_transform,
)
from casadi_hri.core.urdf_check import check_urdf
from casadi_hri.exceptions import (
    ConfigError,
    DataFileError,
    LimitError,
)
from casadi_hri.storage import read_limited

CONTINUOUS_JOINT_TYPES = frozenset(
    {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned"}
)
PRISMATIC_JOINT_TYPES = frozenset({"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"})
BODY_RADIUS = 0.15  # [m] default body capsule radius: the PROTOCOL metric's robot sphere radius
# [cm^2] default Annex A contact area A of the pressure-based permitted speed v = p_T A / sqrt(mu k) (ISO/TS 15066
# eq. A.6; A is the smaller of the robot's and the body part's contact surface, A.3.5). 1 cm^2 is an assumption: the
# reference area that Annex A calculators use for the Table A.2 pressures (e.g. the ISO 10218-2:2025 Annex A
# calculator at safety.stimba.sk/en/pfl: "k is calibrated for ~1 cm^2; larger A is non-conservative"). A rounded
# link touches over more, an edge or a tool tip over less: measure it for the real tool.
CONTACT_AREA = 1.0
ACCELERATION_LIMIT = 10.0
"""[rad/s^2] The default joint acceleration limit, when the TOML has no ``acceleration_limit`` (URDFs carry none): an
assumption of the order published for the Franka Panda, 7.5-20 rad/s^2 (Franka Control Interface documentation,
"Limits for Panda"). The shipped files: ``panda.toml`` has the FCI's per-joint values, ``iiwa14.toml`` 1000 rad/s^2
(the paper's kinematic, velocity-controlled robot: its 10 rad/s velocity limit within one 10 ms control step, not a
real iiwa's), ur5, kinova and xarm7 this default. Use the datasheet's for a real arm. Every command keeps them
(:mod:`casadi_hri.safety.governor`), the monitor's stopping model brakes at them (:mod:`casadi_hri.safety.tick`) and,
with ``ProblemSpec.acceleration_limits``, the NLP's rows plan within them."""


@dataclasses.dataclass(frozen=True, eq=False)
class Robot:
    """A robot arm ready for planning.

    Attributes:
        name: Robot name.
        model: Reduced pinocchio model (gripper/finger joints locked at their neutral position).
        ee_frame: End-effector frame name.
        point_frames: Frames whose origins are the distance points, ordered base -> tip.
        joint_names: Planned joints, one angle/position each, in pinocchio order.
        lower: Position lower limits [rad]/[m], shape (nq,); -inf for continuous joints.
        upper: Position upper limits [rad]/[m], shape (nq,); +inf for continuous joints.
        velocity_limit: Velocity limits [rad/s]/[m/s], > 0, shape (nq,).
        continuous: Whether each joint is continuous (revolute-unbounded), bool, shape (nq,).
        urdf_bytes: The URDF text used (for cache keys).
        urdf_path: Where the URDF was read from (for replay meshes).
        package_dirs: Mesh search directories (the ``mesh_dirs``; example-robot-data's folder).
        config: How to load the robot again: a known robot name, or the absolute path of its TOML file.
        data_dir: The data folder the URDF was found in, or None when it was not read from one.
        tool_axis: Unit axis of the EE frame that points out of the tool, in the EE frame, shape (3,).
        packages: ``package://`` names and the folders they stand for (for replay meshes).
        body_radius: Radius [m] of the body capsules between consecutive distance points (safety.geometry).
        contact_area: Annex A contact area [cm^2] of the pressure-based permitted contact speed (safety.monitor;
            default :data:`CONTACT_AREA`).
        base_pose: The base's pose in the world frame, a homogeneous transform (4, 4) [m]; ``model`` already holds it
            (``load_robot`` applies it with :func:`placed_at`), this records it for cache keys and the replay.
        acceleration_limit: Acceleration limits [rad/s^2]/[m/s^2], > 0, shape (nq,) (TOML ``acceleration_limit``,
            default :data:`ACCELERATION_LIMIT`), kept by every command of the safety filter.
    """

    name: str
    model: pin.Model
    ee_frame: str
    point_frames: tuple[str, ...]
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    continuous: np.ndarray
    urdf_bytes: bytes
    urdf_path: Path
    package_dirs: tuple[Path, ...]
    config: str = ""
    data_dir: Path | None = None
    tool_axis: np.ndarray = (0.0, 0.0, 1.0)
    packages: tuple[tuple[str, Path], ...] = ()
    body_radius: float = BODY_RADIUS
    contact_area: float = CONTACT_AREA
    base_pose: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))
    acceleration_limit: np.ndarray | None = None

    def __post_init__(self) -> None:
        check_joints(self.model, f"robot {self.name!r}")
        if tuple(self.model.names[1:]) != tuple(self.joint_names):
            raise ConfigError(
                f"joint_names {self.joint_names} do not match the model joints {tuple(self.model.names[1:])}"
            )
        check_frame(self.model, self.ee_frame, "ee_frame")
        if not self.point_frames:
            raise ConfigError(f"point_frames of robot {self.name!r} is empty; expected at least one frame")
        for frame in self.point_frames:
            check_frame(self.model, frame, "point frame")
        if self.acceleration_limit is None:
            object.__setattr__(self, "acceleration_limit", np.full(self.nq, ACCELERATION_LIMIT))
        for field in ("lower", "upper", "velocity_limit", "continuous", "acceleration_limit"):
            value = np.array(getattr(self, field), dtype=bool if field == "continuous" else float)
            if value.shape != (self.nq,):
                raise ConfigError(f"{field} of robot {self.name!r} has shape {value.shape}; expected ({self.nq},)")
            value.setflags(write=False)
            object.__setattr__(self, field, value)
        axis = np.array(self.tool_axis, dtype=float)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-9:
            raise ConfigError(f"tool_axis {axis.tolist()} of robot {self.name!r}; expected 3 numbers, not all zero")
        axis = axis / np.linalg.norm(axis)
        axis.setflags(write=False)
        object.__setattr__(self, "tool_axis", axis)
        radius = self.body_radius
        if not (isinstance(radius, int | float) and math.isfinite(radius) and radius >= 0):
            raise ConfigError(f"body_radius of robot {self.name!r} is {self.body_radius!r}; expected a number >= 0 [m]")
        area = self.contact_area
        if not (isinstance(area, int | float) and math.isfinite(area) and area > 0):
            raise ConfigError(f"contact_area of robot {self.name!r} is {area!r}; expected a number > 0 [cm^2]")
        if np.any(self.lower > self.upper):
            raise ConfigError(f"lower limits {self.lower} exceed upper limits {self.upper} for robot {self.name!r}")
        object.__setattr__(self, "base_pose", rigid_transform(self.base_pose, f"base_pose of robot {self.name!r}"))
        for field in ("velocity_limit", "acceleration_limit"):
            value = getattr(self, field)
            if not np.all(np.isfinite(value) & (value > 0)):
                raise ConfigError(f"{field} {value} of robot {self.name!r}; expected finite values > 0")

    def __repr__(self) -> str:  # not the dataclass's: that one prints the whole URDF
        return f"Robot(name={self.name!r}, nq={self.nq}, config={self.config!r})"

    @property
    def nq(self) -> int:
        """Number of planned coordinates (kinova: 6, although its pinocchio nq is 9)."""
        return len(self.joint_names)

    @property
    def structure_bytes(self) -> bytes:
        """For cache keys: the URDF text, and the base pose unless it is the identity (then the key is unchanged)."""
        identity = np.array_equal(self.base_pose, np.eye(4))
        return self.urdf_bytes + (b"" if identity else b"\nbase_pose " + self.base_pose.tobytes())

    def _unit(self, index: int) -> str:
        joint = self.model.joints[self.model.getJointId(self.joint_names[index])]
        return "m" if joint.shortname() in PRISMATIC_JOINT_TYPES else "rad"

    def _vector(self, q: np.ndarray, size: int, what: str) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (size,) or not np.all(np.isfinite(q)):
            raise ConfigError(f"{what} {q.tolist()} of robot {self.name!r}; expected {size} finite numbers")
        return q

    def to_pinocchio(self, q: np.ndarray) -> np.ndarray:
        """Planning coordinates -> pinocchio configuration.

        Args:
            q: Joint angles [rad] / positions [m], shape (nq,).

        Returns:
            The pinocchio configuration, shape (model.nq,): (cos, sin) for continuous joints.
        """
        q = self._vector(q, self.nq, "q")
        qp = np.zeros(self.model.nq)
        for joint in list(self.model.joints)[1:]:
            angle = q[joint.idx_v]
            if self.continuous[joint.idx_v]:
                qp[joint.idx_q : joint.idx_q + 2] = (math.cos(angle), math.sin(angle))
            else:
                qp[joint.idx_q] = angle
        return qp

    def from_pinocchio(self, qp: np.ndarray) -> np.ndarray:
        """Pinocchio configuration -> planning coordinates (atan2 for continuous joints).

        Args:
            qp: Pinocchio configuration, shape (model.nq,).

        Returns:
            Joint angles [rad] / positions [m], shape (nq,); continuous angles in (-pi, pi].
        """
        qp = self._vector(qp, self.model.nq, "pinocchio configuration")
        q = np.zeros(self.nq)
        for joint in list(self.model.joints)[1:]:
            if self.continuous[joint.idx_v]:
                q[joint.idx_v] = math.atan2(qp[joint.idx_q + 1], qp[joint.idx_q])
            else:
                q[joint.idx_v] = qp[joint.idx_q]
        return q

    def frame_pose(self, q: np.ndarray, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """Numeric pose of a frame in the world frame (the base pose applied), computed by pinocchio (for checks).

        Args:
            q: Joint angles [rad] / positions [m], shape (nq,).
            frame: Frame name.

        Returns:
            The frame origin position [m], shape (3,), and rotation matrix, shape (3, 3).
        """
        frame_id = check_frame(self.model, frame, "frame")
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, self.to_pinocchio(q))
        pose = data.oMf[frame_id]
        return pose.translation.copy(), pose.rotation.copy()

    def check_within_limits(self, q: np.ndarray, what: str = "start") -> None:
        """Raise LimitError if ``q`` is outside the position limits.

        Args:
            q: Joint angles [rad] / positions [m], shape (nq,).
            what: What ``q`` is, for the message (e.g. "start", "goal").
        """
        q = self._vector(q, self.nq, what)
        for index, joint_name in enumerate(self.joint_names):
            unit = self._unit(index)
            if q[index] < self.lower[index]:
                raise LimitError(
                    f"{what} joint {joint_name!r} = {q[index]:.6g} {unit} is below its lower limit "
                    f"{self.lower[index]:.6g} {unit} (robot {self.name!r})"
                )
            if q[index] > self.upper[index]:
                raise LimitError(
                    f"{what} joint {joint_name!r} = {q[index]:.6g} {unit} is above its upper limit "
                    f"{self.upper[index]:.6g} {unit} (robot {self.name!r})"
                )

    def clamp(self, q: np.ndarray) -> np.ndarray:
        """Clamp ``q`` into the position limits.

        Args:
            q: Joint angles [rad] / positions [m], shape (nq,).

        Returns:
            A new array, shape (nq,), within [lower, upper].
        """
        return np.clip(self._vector(q, self.nq, "q"), self.lower, self.upper)


def load_robot(
    name_or_config: str | Path,
    data_dir: Path | None = None,
    *,
    velocity_limit: Sequence[float] | None = None,
) -> Robot:
    """Load a robot from a known name (``known_robots()``) or a robot TOML file.

    Args:
        name_or_config: A known robot name, or a path to a robot TOML file.
        data_dir: Folder against which a relative ``urdf`` is resolved first (e.g. ../shared/data).
        velocity_limit: Per-joint velocity limits [rad/s]/[m/s]; overrides the TOML and the URDF.

    Returns:
        The robot, with its reduced model and limits.

    Raises:
        RobotNotFound: Unknown name and no such TOML file.
        ConfigError: Malformed TOML, unknown key, wrong type, bad limits or locked joint.
        DataFileError: The URDF file is missing.
        FrameNotFound: Unknown ee_frame or point frame.
        UnsupportedJoint: A joint with other than one degree of freedom.
    """
    config_path = find_config(name_or_config)
    config = read_config(config_path)
    found_in = None
    if config["source"] == SOURCE_ERD:
        urdf_path, package_dirs = erd_urdf(config["example_robot_data"], config_path)
    else:
        (urdf_path, found_in), package_dirs = resolve_urdf(config["urdf"], data_dir, config_path), ()
    mesh_dirs = tuple(toml_path(d, "robot.mesh_dirs", config_path) for d in config.get("mesh_dirs", []))
    packages = tuple(
        (name, toml_path(folder, f"robot.packages.{name}", config_path))
        for name, folder in config.get("packages", {}).items()
    )
    where = str(config_path)
    base_pose = base_pose_of(config, where)
    urdf_bytes = read_limited(urdf_path, "MAX_URDF_BYTES", "URDF")
    locked = config.get("locked_joints", [])
    check_urdf(urdf_bytes, str(urdf_path), locked, where)  # before pinocchio: what it cannot model can crash it
    try:
        text = urdf_bytes.decode()
    except UnicodeDecodeError as error:
        raise DataFileError(f"cannot parse URDF {urdf_path}: not UTF-8 text ({error.reason})") from None
    try:
        with silenced_output():
            full_model = pin.buildModelFromXML(text)
    except (ValueError, RuntimeError) as error:
        raise DataFileError(f"cannot parse URDF {urdf_path}: {error}") from None
    full_model, shared = park_body_names(full_model)
    locked_ids = [full_model.getJointId(name) for name in locked]
    reduced = pin.buildReducedModel(full_model, locked_ids, pin.neutral(full_model))
    restore_body_names(reduced, shared)
    model = placed_at(reduced, base_pose)

    check_joints(model, str(urdf_path))
    joints = list(model.joints)[1:]
    nq = len(joints)
    continuous = np.array([joint.shortname() in CONTINUOUS_JOINT_TYPES for joint in joints])
    first_q = [joint.idx_q for joint in joints]  # a continuous joint's (cos, sin) limits are meaningless
    lower = np.where(continuous, -math.inf, model.lowerPositionLimit[first_q])
    upper = np.where(continuous, math.inf, model.upperPositionLimit[first_q])
    limits = config.get("position_limits", {})
    for key, urdf_limit in (("lower", lower), ("upper", upper)):
        if key in limits:
            user = numbers(limits[key], nq, f"robot.position_limits.{key}", where)
            tighter = user >= urdf_limit if key == "lower" else user <= urdf_limit
            if not np.all(tighter):
                raise ConfigError(
                    f"robot.position_limits.{key} = {user.tolist()} in {where} is outside the URDF limits "
                    f"{urdf_limit.tolist()}; position limits may only tighten them"
                )
            urdf_limit[:] = user

    if velocity_limit is not None:
        velocity = numbers(velocity_limit, nq, "velocity_limit", "the velocity_limit argument", positive=True)
    elif "velocity_limit" in config:
        velocity = numbers(config["velocity_limit"], nq, "robot.velocity_limit", where, positive=True)
    else:
        velocity = np.array([model.velocityLimit[joint.idx_v] for joint in joints])
        missing = [name for name, v in zip(model.names[1:], velocity, strict=True) if not (0 < v < math.inf)]
        if missing:
            raise ConfigError(
                f"URDF {urdf_path} gives no positive velocity limit for joints {missing}; "
                f"set robot.velocity_limit in {where}"
            )

    acceleration = config.get("acceleration_limit")  # None: the default
    acceleration = (
        None if acceleration is None else numbers(acceleration, nq, "robot.acceleration_limit", where, positive=True)
    )
    return Robot(
        name=config["name"],
        model=model,
        ee_frame=config["ee_frame"],
        point_frames=tuple(config["point_frames"]),
        joint_names=tuple(model.names[1:]),
        lower=lower,
        upper=upper,
        velocity_limit=velocity,
        continuous=continuous,
        urdf_bytes=urdf_bytes,
        urdf_path=urdf_path,
        package_dirs=mesh_dirs + package_dirs,
        config=_config_reference(name_or_config, config_path),
        data_dir=found_in,
        tool_axis=numbers(config.get("tool_axis", [0.0, 0.0, 1.0]), 3, "robot.tool_axis", where),
        packages=packages,
        body_radius=float(config.get("body_radius", BODY_RADIUS)),
        contact_area=float(config.get("contact_area", CONTACT_AREA)),
        base_pose=base_pose,
        acceleration_limit=acceleration,
    )


def _config_reference(name_or_config: str | Path, config_path: Path) -> str:
    """A known robot's name, else the absolute path of its TOML file (what ``load_robot`` needs to load it again)."""
    if isinstance(name_or_config, str) and name_or_config in known_robots():
        return name_or_config
    return str(config_path.resolve())
