"""A robot's pinocchio model at load: its checks (frames, joints, numbers of the TOML), its base placed in the world,
and frame names made unique where a link and a joint share one (pinocchio's ``getFrameId`` and model reduction refuse a
name that several frames hold)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from casadi_hri.exceptions import ConfigError, FrameNotFound, UnsupportedJoint
from casadi_hri.limits import check_at_most

JOINT_FRAME_SUFFIX = "#joint"  # the joint frame's new name where a link and a joint share one


def _set_frame_name(model: pin.Model, index: int, name: str) -> None:
    frame = model.frames[index]
    frame.name = name
    model.frames[index] = frame


def park_body_names(model: pin.Model) -> tuple[pin.Model, list[str]]:
    """A copy of ``model`` in which each body frame whose name a joint frame shares is renamed ``<name>\\0`` (no
    XML name holds a NUL), and those names: pinocchio's reduction refuses a name that several frames hold."""
    model = model.copy()
    names = frame_names(model)
    shared = sorted({name for name in names if names.count(name) > 1})
    for index, frame in enumerate(model.frames):
        if frame.name in shared and frame.type == pin.FrameType.BODY:
            _set_frame_name(model, index, frame.name + "\0")
    return model, shared


def restore_body_names(model: pin.Model, shared: list[str]) -> None:
    """Give each parked body frame its name back, renaming the joint frame that held it ``<name>#joint``."""
    names = frame_names(model)
    for name in shared:
        new_name = name + JOINT_FRAME_SUFFIX
        while new_name in names:
            new_name += JOINT_FRAME_SUFFIX
        for index, held in enumerate(names):
            if held == name:
                _set_frame_name(model, index, new_name)
            elif held == name + "\0":
                _set_frame_name(model, index, name)
        names = frame_names(model)


def rigid_transform(value: np.ndarray, what: str) -> np.ndarray:
    """``value`` as a read-only (4, 4) array, or ConfigError naming ``what`` unless it is a finite rigid transform: a
    rotation (to 1e-9) and [0, 0, 0, 1] below it."""
    try:
        matrix = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} is {value!r}; expected a 4x4 rigid transform") from None
    rotation = matrix[:3, :3] if matrix.shape == (4, 4) else np.zeros((3, 3))
    rigid = (
        matrix.shape == (4, 4)
        and np.all(np.isfinite(matrix))
        and np.array_equal(matrix[3], [0.0, 0.0, 0.0, 1.0])
        and np.abs(rotation.T @ rotation - np.eye(3)).max() < 1e-9
        and np.linalg.det(rotation) > 0
    )
    if not rigid:
        raise ConfigError(f"{what} is {matrix.tolist()}; expected a 4x4 rigid transform")
    matrix.setflags(write=False)
    return matrix


def placed_at(model: pin.Model, base_pose: np.ndarray) -> pin.Model:
    """A copy of ``model`` with its base at ``base_pose`` (4, 4) in the world: the placements of the joints and
    frames on the universe are premultiplied by it, so that every frame pose is in the world frame."""
    model = model.copy()
    base = pin.SE3(np.asarray(base_pose, dtype=float))
    for joint_id in range(1, model.njoints):
        if model.parents[joint_id] == 0:
            model.jointPlacements[joint_id] = base * model.jointPlacements[joint_id]
    for index in range(1, len(model.frames)):  # frame 0, the universe, stays the world
        frame = model.frames[index]
        if frame.parentJoint == 0:
            frame.placement = base * frame.placement
            model.frames[index] = frame
    return model


def frame_names(model: pin.Model) -> list[str]:
    return [frame.name for frame in model.frames]


def check_frame(model: pin.Model, frame: str, what: str) -> int:
    """Index of ``frame`` in ``model``, or FrameNotFound listing the valid frames (ConfigError if several share it)."""
    matches = [index for index, name in enumerate(frame_names(model)) if name == frame]
    if not isinstance(frame, str) or not matches:
        raise FrameNotFound(f"unknown {what} {frame!r}; valid frames: {', '.join(frame_names(model))}")
    if len(matches) > 1:
        raise ConfigError(f"{what} {frame!r} names {len(matches)} frames of the model; expected unique frame names")
    return matches[0]


def check_joints(model: pin.Model, where: str) -> None:
    """UnsupportedJoint unless every joint has one degree of freedom (one planned angle or position)."""
    for joint_name, joint in zip(model.names[1:], list(model.joints)[1:], strict=True):
        if joint.nv != 1:
            raise UnsupportedJoint(
                f"joint {joint_name!r} of {where} has type {joint.shortname()} with {joint.nv} degrees of "
                "freedom; expected joints with one angle or position each"
            )


def numbers(values: Sequence[float], size: int, what: str, where: str, *, positive: bool = False) -> np.ndarray:
    """``values`` as a float array of shape (size,), or ConfigError naming ``what`` and ``where``."""
    array = np.asarray(values, dtype=float)
    if array.shape != (size,):
        raise ConfigError(f"{what} {list(values)} in {where} has {array.size} values; expected {size}")
    if positive and not np.all(np.isfinite(array) & (array > 0)):
        raise ConfigError(f"{what} {array.tolist()} in {where}; expected finite values > 0")
    return array


def base_pose_of(config: dict, where: str) -> np.ndarray:
    """The ``[robot.base_pose]`` table as a (4, 4) transform (identity without one)."""
    table = config.get("base_pose", {})
    xyz = numbers(table.get("xyz", [0.0, 0.0, 0.0]), 3, "robot.base_pose.xyz", where)
    rpy = numbers(table.get("rpy", [0.0, 0.0, 0.0]), 3, "robot.base_pose.rpy", where)
    for key, value in (("xyz", xyz), ("rpy", rpy)):
        if not np.all(np.isfinite(value)):
            raise ConfigError(f"robot.base_pose.{key} = {value.tolist()} in {where}; expected 3 finite numbers")
    check_at_most(float(np.abs(xyz).max()), "MAX_BASE_OFFSET", f"the largest of robot.base_pose.xyz [m] in {where}")
    return pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz).homogeneous
