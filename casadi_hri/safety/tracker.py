"""An acceleration-limited tracker: the joint command of one control tick that follows a reference path.

Each tick moves every joint at constant acceleration a = (v_new - v) / dt over the tick (position
q + (v + v_new) dt / 2), with the new velocity v_new chosen as the reference velocity plus a correction toward the
reference position (the time-optimal sqrt law, sign(e) min(|e| / dt, sqrt(a_max |e|))), then clipped to:

- the acceleration limits: |v_new - v| <= a_max dt, the change of all joints shrunk by one factor, so that the arm
  keeps its direction (a stop brakes along the path: every joint reaches rest at the same time);
- the velocity limits: |v_new| <= v_max;
- what can still stop before the position limits at a_max: q_new + v_new^2 / (2 a_max) + a_max dt^2 / 8 <= upper
  (and the mirror image at the lower limit; a_max dt^2 / 8 bounds the discrete stop's extra distance).

Braking at a_max keeps the last condition true, so a tracker started inside it never leaves the position limits,
and its acceleration and velocity never exceed their limits. The acceleration clip wins when the state started
outside the stopping condition (a measured state the tracker did not produce). No square root of a negative is
taken.

Why not ruckig (DESIGN.md suggests it; version 0.19.4 was tried): it does not keep position limits (a stop from
1 rad/s at 10 rad/s^2 toward a ``max_position`` 0.02 rad away reached 0.050 rad), and it plans to one target state,
while each tick here follows a moving reference scaled by the monitor: one clip per joint does that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from casadi_hri.exceptions import ConfigError


@dataclass(frozen=True, eq=False)
class JointLimits:
    """The limits a command keeps, per joint (nq,).

    Attributes:
        lower, upper: position limits [rad] (+-inf for continuous joints).
        velocity: velocity limits [rad/s], > 0.
        acceleration: acceleration limits [rad/s^2], > 0.
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def __post_init__(self) -> None:
        for name in ("lower", "upper", "velocity", "acceleration"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        if not (np.all(np.isfinite(self.acceleration)) and np.all(self.acceleration > 0)):
            raise ConfigError(f"acceleration limits {self.acceleration.tolist()}; expected finite values > 0")


def _stop_bound(room: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float) -> np.ndarray:
    """The largest v_new with q_new + v_new^2 / (2a) + a dt^2 / 8 <= limit, for room = limit - q >= or < 0."""
    slack = room - 0.5 * v * dt - a * dt * dt / 8.0
    inside = slack >= 0.0
    root = a * (-0.5 * dt + np.sqrt(0.25 * dt * dt + 2.0 * np.where(inside, slack, 0.0) / a))
    # No positive velocity stops in time: at most what keeps q_new at the limit, and not positive.
    back = np.minimum(2.0 * room / dt - v, 0.0)
    return np.where(inside, root, back)


def track(
    q: np.ndarray,
    v: np.ndarray,
    reference: np.ndarray,
    reference_velocity: np.ndarray,
    limits: JointLimits,
    dt: float,
    scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One tick of the tracker.

    Args:
        q, v: the joints' position [rad] and velocity [rad/s] now (nq,).
        reference, reference_velocity: the reference position [rad] and velocity [rad/s] now (nq,).
        limits: the joint limits.
        dt: the tick [s].
        scale: the monitor's speed scale in [0, 1]; it scales the whole desired velocity (0: brake to rest).

    Returns:
        q_new, v_new after the tick and the tick's acceleration [rad/s^2].
    """
    a = limits.acceleration
    error = reference - q
    correction = np.sign(error) * np.minimum(np.abs(error) / dt, np.sqrt(a * np.abs(error)))
    desired = scale * (reference_velocity + correction)
    high = np.minimum(limits.velocity, _stop_bound(limits.upper - q, v, a, dt))
    low = np.maximum(-limits.velocity, -_stop_bound(q - limits.lower, -v, a, dt))
    change = desired - v  # scaled as a whole so that the arm keeps its direction (and brakes along its path)
    ratio = np.abs(change) / (a * dt)
    desired = v + change / max(1.0, float(np.max(ratio)))
    v_new = np.clip(np.clip(desired, low, np.maximum(low, high)), v - a * dt, v + a * dt)
    return q + 0.5 * (v + v_new) * dt, v_new, (v_new - v) / dt
