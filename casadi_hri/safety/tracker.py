"""An acceleration-limited tracker: the joint command of one control tick that follows a reference path.

Each tick moves every joint at one velocity v_new over the tick (q_new = q + v_new dt; the acceleration of the tick
is (v_new - v) / dt), chosen to reach the reference's next point: v_new = v_ref + e / dt for the residual
e = r_next - q - v_ref dt, or, for a large residual, v_ref + sign(e) sqrt(a_max |e|) (the time-optimal sqrt law, so
that catching up does not overshoot). Where no limit binds, the arm is exactly on the reference path at every tick.
Then v_new is clipped to:

- the acceleration limits: |v_new - v| <= a_max dt, the change of all joints shrunk by one factor, so that the arm
  keeps its direction (a stop brakes along the path: every joint reaches rest at the same time);
- the velocity limits: |v_new| <= v_max;
- what can still stop before the position limits at a_max: q + v_new dt + v_new^2 / (2 a_max) <= upper (and the
  mirror image at the lower limit).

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


def _stop_bound(room: np.ndarray, a: np.ndarray, dt: float) -> np.ndarray:
    """The largest v_new with q + v_new dt + v_new^2 / (2a) <= limit, for room = limit - q (room < 0: back inside)."""
    inside = room >= 0.0
    root = a * (-dt + np.sqrt(dt * dt + 2.0 * np.where(inside, room, 0.0) / a))
    return np.where(inside, root, room / dt)


def track(
    q: np.ndarray,
    v: np.ndarray,
    target: np.ndarray,
    reference_velocity: np.ndarray,
    limits: JointLimits,
    dt: float,
    brake: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One tick of the tracker.

    Args:
        q, v: the joints' position [rad] and velocity [rad/s] now (nq,).
        target: the reference position at the end of the tick [rad] (nq,).
        reference_velocity: the reference velocity over the tick [rad/s] (nq,).
        limits: the joint limits.
        dt: the tick [s].
        brake: brake to rest along the current direction instead (a protective stop).

    Returns:
        q_new, v_new after the tick and the tick's acceleration [rad/s^2].
    """
    a = limits.acceleration
    if brake:
        desired = np.zeros_like(v)
    else:
        error = target - q - reference_velocity * dt
        desired = reference_velocity + np.sign(error) * np.minimum(np.abs(error) / dt, np.sqrt(a * np.abs(error)))
    change = desired - v  # scaled as a whole so that the arm keeps its direction (and brakes along its path)
    ratio = float(np.max(np.abs(change) / (a * dt)))
    if ratio > 1.0:
        desired = v + change / ratio
    high = np.minimum(limits.velocity, _stop_bound(limits.upper - q, a, dt))
    low = np.maximum(-limits.velocity, -_stop_bound(q - limits.lower, a, dt))
    v_new = np.clip(np.clip(desired, low, np.maximum(low, high)), v - a * dt, v + a * dt)
    return q + v_new * dt, v_new, (v_new - v) / dt
