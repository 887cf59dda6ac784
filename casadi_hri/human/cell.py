"""Several people in one cell, from the UOLA recordings: where the second person stands and how a passer-by walks.

The designated person (the one the task is for) is placed as every ``uola-N`` scene places its recording: its
first-frame right shoulder at the paper's station, facing the robot across the table from +y. The cell's geometry
(robot base frame [m]: x forward from the base, z up):

- **The second person** (:func:`opposite_side`) is another recording placed the same way, then turned by 180 degrees
  about the vertical line x = :data:`OPPOSITE_PIVOT_X`, y = 0: the rigid transform (x, y, z) -> (2 x_p - x, -y, z).
  That line passes through the designated station's torso, so the second person stands across the robot, at -y,
  facing +y, and reaches into the same workspace from the other side of the table.
- **A passer-by** (:func:`passer_by`) walks behind the robot along the straight line x = :data:`WALK_X`, from
  y = -:data:`WALK_HALF_LENGTH` to +:data:`WALK_HALF_LENGTH`, at a constant speed (ISO 13855's walking speeds span
  1.0-1.6 m/s). The pose is a recording's first frame, turned to face the walking direction and translated rigidly
  (no gait), crossing y = 0 :data:`WALK_CROSSING` s after the observation ends.
"""

from __future__ import annotations

import numpy as np

from casadi_hri.exceptions import ConfigError
from casadi_hri.human.motion import HumanMotion, joint_index

OPPOSITE_PIVOT_X = 0.39  # [m] the x of the designated station's torso (station x 0.19 + 0.20 m to the torso)
WALK_X = -0.8  # [m] the passer-by's line, behind the robot base
WALK_HALF_LENGTH = 2.5  # [m] the walk runs from y = -2.5 m to +2.5 m, then the passer-by stands outside the cell
WALK_CROSSING = 1.5  # [s] after the observation ends, the passer-by crosses y = 0 (behind the base)
WALK_SPEEDS = (1.0, 1.6)  # [m/s] the range of walking speeds a scene may ask for
WALK_RATE = 100.0  # [Hz] the passer-by's ground truth, as the recordings' rows


def opposite_side(motion: HumanMotion) -> HumanMotion:
    """A recording placed at the designated station, turned to the other side of the table (see the module)."""
    joints = motion.joints.copy()
    joints[..., 0] = 2.0 * OPPOSITE_PIVOT_X - joints[..., 0]
    joints[..., 1] = -joints[..., 1]
    return HumanMotion(times=motion.times.copy(), joints=joints)


def passer_by(pose: np.ndarray, speed: float, start_time: float, duration: float) -> HumanMotion:
    """A person in the standing ``pose`` (11, 3) [m] walking along the passer-by's line at ``speed`` [m/s], sampled
    at :data:`WALK_RATE` from t = 0 to ``duration`` [s]; at y = 0 at ``start_time`` + :data:`WALK_CROSSING` [s],
    held at the ends of the line.

    Raises:
        ConfigError: a speed outside :data:`WALK_SPEEDS`.
    """
    low, high = WALK_SPEEDS
    if not low <= speed <= high:
        raise ConfigError(f"passer-by speed {speed!r} m/s; expected {low:g} to {high:g} m/s (ISO 13855 walking)")
    pose = np.asarray(pose, dtype=float)
    torso = pose[joint_index("torso")]
    facing = pose.copy()  # the recordings face -y: turned by 180 degrees about the torso's vertical, facing +y
    facing[:, :2] = 2.0 * torso[:2] - pose[:, :2]
    times = np.arange(0.0, duration + 1e-9, 1.0 / WALK_RATE)
    y = np.clip(speed * (times - start_time - WALK_CROSSING), -WALK_HALF_LENGTH, WALK_HALF_LENGTH)
    offset = np.zeros((len(times), 1, 3))
    offset[:, 0, 0], offset[:, 0, 1] = WALK_X - torso[0], y - torso[1]
    return HumanMotion(times=times, joints=facing[None] + offset)
