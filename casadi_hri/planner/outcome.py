"""What one :meth:`Planner.step` did: an :class:`Outcome` and a reason, instead of status strings to parse.

Besides the outcomes of the step's checks and solve, the filter's own: the safety filter
(:meth:`casadi_hri.safety.filter.SafetyFilter.limits`) holds a plan at the knot before one that would put a distance
point below the table plane, and clips one that leaves the joint limits. A solved plan that it changes is no longer
the plan the solver returned: a full-horizon plan held before the table does not reach the target, although its
solve succeeded. :func:`truncated` turns such a step's ``SOLVED`` into ``TRUNCATED``, with a reason that keeps the
solver's status and says where the plan was cut and how far its last knot is from where it was to end.
"""

from __future__ import annotations

from enum import Enum

import numpy as np


class Outcome(Enum):
    """What a step did; ``Step.reason`` says why, ``Step.fallback`` which plan it emitted.

    A step checks in this order: the measured state, the forecast, the solve. The first check that is not normal
    names the step; a later failure in the same step is added to its reason ("...; then <status>").

    Members:
        SOLVED: the solver converged; the reason is its status ("Solve_Succeeded").
        TRUNCATED: the solver converged but the safety filter cut its plan short (held it before the table plane, or
            clipped it to the joint limits: :func:`truncated`); the reason is the solver's status
            and where the plan was cut ("Solve_Succeeded; the safety filter held the plan at knot 11 of 19 (...): its
            last knot is 0.548 rad from the target"). The plan emitted is the cut one (fallback "none").
        NOT_CONVERGED: the solver ran, or refused its inputs, without converging; the reason is its status
            ("Maximum_Iterations_Exceeded", "fatrop_return_code_1", "invalid_input: ...", "separation_unverified").
        SOLVE_FAILED: the solver call raised, or a parameter was NaN or Inf.
        PREDICTION_FAILED: no forecast, or one with NaN, Inf or a covariance that is not positive definite.
        STALE_FORECAST: the forecast's first row is further than ``PlannerSettings.forecast_age`` from t (in the past or
            in the future); it is not used.
        INVALID_MEASUREMENT: q_measured holds a NaN, an Inf or a value beyond ``MAX_JOINT_POSITION``; no solve runs
            and the arm decelerates on the held plan, from the state that plan implies.
        STATE_JUMP: q_measured is further than ``PlannerSettings.jump_tolerance`` from the held plan's path; the step
            replans from it, its first command within ``PlannerSettings.jump_acceleration`` of the last one.
        OUTSIDE_LIMITS: q_measured is outside the joint position limits; the step plans from it clamped into them.
    """

    SOLVED = "solved"
    TRUNCATED = "truncated"
    NOT_CONVERGED = "not_converged"
    SOLVE_FAILED = "solve_failed"
    PREDICTION_FAILED = "prediction_failed"
    STALE_FORECAST = "stale_forecast"
    INVALID_MEASUREMENT = "invalid_measurement"
    STATE_JUMP = "state_jump"
    OUTSIDE_LIMITS = "outside_limits"

    def status(self, reason: str) -> str:
        """The status string of a result file: the solver's own status for a solve that ran ("Solve_Succeeded",
        "fatrop_return_code_1"), else ``"<value>: <reason>"`` ("prediction_failed: no forecast", "truncated:
        Solve_Succeeded; the safety filter held ...")."""
        if self in (Outcome.SOLVED, Outcome.NOT_CONVERGED):
            return reason
        return f"{self.value}: {reason}"


def measured_first(
    measured: Outcome | None, measured_reason: str, outcome: Outcome, reason: str
) -> tuple[Outcome, str]:
    """The outcome and reason of a step that planned from a corrected measurement (``OUTSIDE_LIMITS``,
    ``STATE_JUMP``): that names the step, and what the solve did is added to its reason ("...; then <status>");
    otherwise ``(outcome, reason)``."""
    if measured not in (Outcome.OUTSIDE_LIMITS, Outcome.STATE_JUMP):
        return outcome, reason
    return measured, measured_reason + ("" if outcome is Outcome.SOLVED else f"; then {outcome.status(reason)}")


# [rad] a filtered knot further than this from the plan it was given is a cut; the solver's own bound overshoot
# (at most plan_filter.SOLVER_OVERSHOOT = 1e-6 rad, clipped knot-wise) is not.
TRUNCATION_TOLERANCE = 1e-5


def truncation(
    x0: np.ndarray, U: np.ndarray, X: np.ndarray, dt: float, z_floor: float | None, target: np.ndarray | None
) -> str:
    """Why the filtered knots X (N+1, nq) [rad] are not the plan of controls U (N, nq) [rad/s] from x0, or "".

    Args:
        x0: the plan's start (nq,) [rad] (the filter's X[0]).
        U: the controls handed to the filter.
        X: the filter's knots.
        dt: knot spacing [s].
        z_floor: the table plane [m], or None.
        target: the joint target the plan's last knot was fixed to, or None.

    Returns:
        "" when every knot is within :data:`TRUNCATION_TOLERANCE` of the plan; else, e.g., "the safety filter held
        the plan at knot 11 of 19 (knot 12 would put a distance point below the table plane z = 0 m): its last knot
        is 0.548 rad from the target" (the Euclidean norm over the joints).
    """
    planned = np.vstack([x0, x0 + dt * np.cumsum(U, axis=0)])
    gap = np.max(np.abs(X - planned), axis=1)
    if not np.any(gap > TRUNCATION_TOLERANCE):
        return ""
    N, k = len(U), int(np.argmax(gap > TRUNCATION_TOLERANCE))
    if z_floor is not None and k >= 1 and np.all(X[k:] == X[k - 1]):
        table = f"knot {k} would put a distance point below the table plane z = {z_floor:g} m"
        what = f"held the plan at knot {k - 1} of {N} ({table})"
    else:
        what = f"clipped the plan to the joint limits from knot {k} of {N}"
    end, where = (planned[-1], "the solved plan's") if target is None else (np.asarray(target), "the target")
    return f"the safety filter {what}: its last knot is {np.linalg.norm(X[-1] - end):.3f} rad from {where}"


def truncated(
    outcome: Outcome,
    reason: str,
    x0: np.ndarray,
    U: np.ndarray,
    X: np.ndarray,
    dt: float,
    z_floor: float | None,
    target: np.ndarray | None,
    filtered: np.ndarray,
) -> tuple[Outcome, str]:
    """A step's outcome and reason after the filter: a ``SOLVED`` plan the filter cut (see
    :func:`truncation`) becomes ``TRUNCATED`` with reason "<solver status>; <where it was cut>";
    anything else is returned as it is. ``filtered``: the filter's controls; equal to U, nothing was cut (a
    check that saves :func:`truncation`'s ~40-90 us on every step the filter leaves alone)."""
    cut = (
        truncation(x0, U, X, dt, z_floor, target)
        if outcome is Outcome.SOLVED and not np.array_equal(filtered, U)
        else ""
    )
    return (Outcome.TRUNCATED, f"{reason}; {cut}") if cut else (outcome, reason)
