"""What one :meth:`Planner.step` did: an :class:`Outcome` and a reason, instead of status strings to parse."""

from __future__ import annotations

from enum import Enum


class Outcome(Enum):
    """What a step did; ``Step.reason`` says why, ``Step.fallback`` which plan it emitted.

    A step checks in this order: the measured state, the forecast, the solve. The first check that is not normal
    names the step; a later failure in the same step is added to its reason ("...; then <status>").

    Members:
        SOLVED: the solver converged; the reason is its status ("Solve_Succeeded").
        TRUNCATED: the solver converged but the safety filter cut its plan short (held it before the table plane, or
            clipped it to the joint limits: :mod:`casadi_hri.planner.truncation`); the reason is the solver's status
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
