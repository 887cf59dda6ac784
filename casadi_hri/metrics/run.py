"""The metrics of one simulated run, from its arrays: goal errors, clearance and separation at the knots, and at the
control rate the task time, success and the speed-and-separation metrics (PROTOCOL.md)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from casadi_hri.core.kinematics import positions
from casadi_hri.interpolation import interp_rows
from casadi_hri.metrics.continuous import task_time
from casadi_hri.metrics.paper import CLEARANCE_DEFINITION, SEPARATION_DEFINITION, separation
from casadi_hri.metrics.safety import monitor_metrics
from casadi_hri.safety.filter import SafetyFilter

GoalErrors = Callable[[np.ndarray], tuple[float, float]]  # q -> (EE position error [m], orientation error [rad])


def truth_at_knots(times: np.ndarray, truth_times: np.ndarray, truth_joints: np.ndarray) -> np.ndarray:
    """The ground-truth human at the knot times (K, J, 3) [m], interpolated linearly."""
    return interp_rows(times, truth_times, truth_joints)


def point_clearance(points: np.ndarray, human: np.ndarray) -> float:
    """Minimum distance [m] between the robot's distance points (K, m, 3) and the human joints (K, J, 3) at the same
    knots (:data:`casadi_hri.metrics.paper.CLEARANCE_DEFINITION`)."""
    gaps = np.linalg.norm(points[:, :, None, :] - human[:, None, :, :], axis=-1)
    return float(gaps.min())


def knot_metrics(points: np.ndarray, human: np.ndarray, q_final: np.ndarray, goal_errors: GoalErrors) -> dict:
    """The final goal errors, the clearance and the separation of a run at its knots.

    Args:
        points: the robot's distance points at the executed knots [m], shape (K, m, 3).
        human: the ground-truth human at the same knots [m], shape (K, J, 3) (:func:`truth_at_knots`).
        q_final: the last executed joint positions [rad].
        goal_errors: the EE errors of a configuration to the goal pose.
    """
    pos_err, rot_err = goal_errors(q_final)
    return {
        "final_position_error": pos_err,
        "final_orientation_error": rot_err,
        "min_point_distance": point_clearance(points, human),
        "min_separation": float(separation(points, human).min()),
        "distance_definitions": {"min_point_distance": CLEARANCE_DEFINITION, "min_separation": SEPARATION_DEFINITION},
    }


def trace_metrics(
    trace: dict,
    measure: Callable[[float], np.ndarray],
    safety: SafetyFilter,
    goal_errors: GoalErrors,
    tolerances: tuple[float, float],
    time_limit: float,
    people: Sequence[str] = (),
) -> dict:
    """Task time (None: never reached), success, clean success and the monitor metrics
    (:func:`.safety.monitor_metrics`) of a control-rate trace (``RunResult.monitor``).

    The task time is the first control instant from which the EE stays within the goal tolerances; success is
    reaching it within ``time_limit``; a clean success (``clean_success``, PROTOCOL.md) is a success with no frame in
    contact (``contact_frames`` = 0: no control frame with separation < 0): a robot that pushes through the person
    at the permitted contact speed has not done the job well. The person is measured as the filter measured it
    (``measure``: the measured person at a time, finite-difference velocity), so that a monitored run scores 0
    violations exactly when the filter kept its invariant.

    Args:
        trace: the trace (``times``, ``q``, ``state``).
        measure: the measured person at a time [s]: (J, 3) [m], the points of the monitor's human model, or
            (P, J, 3) for several people (the metrics then carry ``people``, see :func:`.safety.monitor_metrics`).
        safety: the safety filter that executed the run (control rate, FK, monitor).
        goal_errors: the EE errors of a configuration to the goal pose.
        tolerances: the goal's position [m] and orientation [rad] tolerances.
        time_limit: the run's time limit [s].
        people: with several people, their ids in ``measure``'s order: ``people`` then maps each id to its
            metrics.
    """
    times, q = np.asarray(trace["times"]), np.asarray(trace["q"])
    errors = np.array([goal_errors(qi) for qi in q])
    t_task = task_time(times, errors[:, 0], errors[:, 1], *tolerances)
    dtc = 1.0 / safety.rate
    monitor = safety.monitor
    human_now = np.array([measure(t) for t in times[:-1]])  # (n, J, 3), or (n, P, J, 3) for several people
    if human_now.ndim != 4:  # one person (or no step: shape (0,))
        human_now = human_now.reshape(-1, monitor.human.size, 3)
    before = np.array([measure(t - dtc) for t in times[:-1]]).reshape(human_now.shape)
    origins, _ = positions(safety.fk, q)
    states = trace["state"][: len(times) - 1]  # per step; the last instant starts none
    stops = [monitor.stop_time(qd) for qd in np.diff(q, axis=0) / dtc]
    velocity = (human_now - before) / dtc
    monitored = monitor_metrics(origins, human_now, velocity, states, dtc, monitor.rule, monitor.human, stops)
    success = bool(t_task <= time_limit)  # False when NaN (never reached)
    excess = acceleration_violations(q, dtc, safety.governor.limits.acceleration)
    clean = success and monitored["contact_frames"] == 0
    if "people" in monitored:
        monitored["people"] = dict(zip(people, monitored["people"], strict=True))
    return {
        "task_time": float(t_task) if math.isfinite(t_task) else None,
        "success": success,
        "clean_success": clean,
        **monitored,
        "acceleration_violations": excess,
    }


ACCELERATION_TOLERANCE = 1e-6  # [-] relative slack of the acceleration check, for rounding


def acceleration_violations(q: np.ndarray, period: float, limit: np.ndarray) -> int:
    """The control instants at which the executed joint acceleration exceeds its limit: the second difference of
    the positions q (T, nq) [rad] sampled every ``period`` [s], over period^2, against ``limit`` (nq,) [rad/s^2]
    (with a constant acceleration over each tick, as the governor commands, it is the mean of two ticks')."""
    q = np.asarray(q, dtype=float)
    if len(q) < 3:
        return 0
    acceleration = np.abs(np.diff(q, n=2, axis=0)) / period**2
    return int(np.sum(np.any(acceleration > np.asarray(limit) * (1.0 + ACCELERATION_TOLERANCE), axis=1)))
