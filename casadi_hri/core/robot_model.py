"""Edits of a robot's pinocchio model at load: its base placed in the world, and frame names made unique where a
link and a joint share one (pinocchio's ``getFrameId`` and model reduction refuse a name that several frames hold)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

JOINT_FRAME_SUFFIX = "#joint"  # the joint frame's new name where a link and a joint share one


def _frame_names(model: pin.Model) -> list[str]:
    return [frame.name for frame in model.frames]


def _set_frame_name(model: pin.Model, index: int, name: str) -> None:
    frame = model.frames[index]
    frame.name = name
    model.frames[index] = frame


def park_body_names(model: pin.Model) -> tuple[pin.Model, list[str]]:
    """A copy of ``model`` in which each body frame whose name a joint frame shares is renamed ``<name>\\0`` (no
    XML name holds a NUL), and those names: pinocchio's reduction refuses a name that several frames hold."""
    model = model.copy()
    names = _frame_names(model)
    shared = sorted({name for name in names if names.count(name) > 1})
    for index, frame in enumerate(model.frames):
        if frame.name in shared and frame.type == pin.FrameType.BODY:
            _set_frame_name(model, index, frame.name + "\0")
    return model, shared


def restore_body_names(model: pin.Model, shared: list[str]) -> None:
    """Give each parked body frame its name back, renaming the joint frame that held it ``<name>#joint``."""
    names = _frame_names(model)
    for name in shared:
        new_name = name + JOINT_FRAME_SUFFIX
        while new_name in names:
            new_name += JOINT_FRAME_SUFFIX
        for index, held in enumerate(names):
            if held == name:
                _set_frame_name(model, index, new_name)
            elif held == name + "\0":
                _set_frame_name(model, index, name)
        names = _frame_names(model)


def is_transform(matrix: np.ndarray) -> bool:
    """Whether a (4, 4) matrix is a finite rigid transform: a rotation (to 1e-9) and [0, 0, 0, 1] below it."""
    if not np.all(np.isfinite(matrix)) or not np.array_equal(matrix[3], [0.0, 0.0, 0.0, 1.0]):
        return False
    rotation = matrix[:3, :3]
    return bool(np.abs(rotation.T @ rotation - np.eye(3)).max() < 1e-9 and np.linalg.det(rotation) > 0)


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
