"""A synthetic person: a right-arm reach along a minimum-jerk path (the built-in scenario's human)."""

from __future__ import annotations

import numpy as np

from casadi_hri.exceptions import ConfigError
from casadi_hri.human.motion import HumanMotion, complete_skeleton

PALM_TO_WRIST = 0.1  # [m] wrist behind the palm along the reach
UPPER_ARM_LENGTH = 0.3  # [m]
FOREARM_LENGTH = 0.3  # [m]


def minimum_jerk_reach(
    start_palm: np.ndarray,
    end_palm: np.ndarray,
    shoulder: np.ndarray,
    t0: float,
    duration: float,
    times: np.ndarray,
) -> HumanMotion:
    """A synthetic right-arm reach: the palm follows a minimum-jerk path, the body stays still.

    The wrist is 0.1 m behind the palm along the reach direction. The elbow keeps 0.3 m to the shoulder and to
    the wrist, on the side of the shoulder-wrist line that points most downwards (a hanging elbow); when the
    wrist is out of reach it lies on that line. The rest of the skeleton is rigid (:func:`complete_skeleton`).

    Args:
        start_palm: Palm position before the reach [m], shape (3,).
        end_palm: Palm position after the reach [m], shape (3,).
        shoulder: Right shoulder position [m], shape (3,), fixed.
        t0: Start time of the reach [s].
        duration: Duration of the reach [s], > 0.
        times: Sample times [s], shape (T,).

    Returns:
        The motion.

    Raises:
        ConfigError: Non-positive duration, or start and end palm positions that coincide.
    """
    start, end, shoulder = (np.asarray(v, dtype=float).reshape(3) for v in (start_palm, end_palm, shoulder))
    times = np.asarray(times, dtype=float)
    if not duration > 0:
        raise ConfigError(f"reach duration {duration}; expected > 0 [s]")
    reach = end - start
    if np.linalg.norm(reach) < 1e-9:
        raise ConfigError(f"start_palm {start} equals end_palm {end}; expected a reach of non-zero length")
    s = np.clip((times - t0) / duration, 0.0, 1.0)[:, None]
    palm = start + reach * (10 * s**3 - 15 * s**4 + 6 * s**5)
    wrist = palm - PALM_TO_WRIST * reach / np.linalg.norm(reach)
    along = wrist - shoulder
    distance = np.linalg.norm(along, axis=1, keepdims=True)
    axis = along / np.maximum(distance, 1e-12)
    down = np.array([0.0, 0.0, -1.0])
    normal = down - (axis @ down)[:, None] * axis
    normal_norm = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(normal_norm > 1e-9, normal / np.maximum(normal_norm, 1e-12), np.array([1.0, 0.0, 0.0]))
    reachable = np.minimum(distance, UPPER_ARM_LENGTH + FOREARM_LENGTH)
    # Elbow on the circle of the two spheres |e - shoulder| = L1, |e - wrist| = L2 (law of cosines).
    along_elbow = (reachable**2 + UPPER_ARM_LENGTH**2 - FOREARM_LENGTH**2) / (2 * np.maximum(reachable, 1e-12))
    height = np.sqrt(np.maximum(UPPER_ARM_LENGTH**2 - along_elbow**2, 0.0))
    elbow = shoulder + along_elbow * axis + height * normal
    arm = np.stack([np.broadcast_to(shoulder, palm.shape), elbow, wrist, palm], axis=1)
    return HumanMotion(times=times, joints=complete_skeleton(arm))
