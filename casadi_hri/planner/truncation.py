"""Whether the safety filter cut a solved plan short: the ``truncated`` outcome of a step, and why, in words.

The filter (:meth:`casadi_hri.safety.filter.SafetyFilter.limits`) holds a plan at the knot before one that would
put a distance point below the table plane, and clips one that leaves the joint limits. A solved plan that it
changes is no longer the plan the solver returned: a full-horizon plan held before the table does not reach the
target, although its solve succeeded. :func:`truncated` turns such a step's :data:`~Outcome.SOLVED` into
:data:`~Outcome.TRUNCATED`, with a reason that keeps the solver's status and says where the plan was cut and how far
its last knot is from where it was to end.
"""

from __future__ import annotations

import numpy as np

from casadi_hri.planner.outcome import Outcome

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
) -> tuple[Outcome, str]:
    """A step's outcome and reason after the filter: a :data:`~Outcome.SOLVED` plan the filter cut (see
    :func:`truncation`) becomes :data:`~Outcome.TRUNCATED` with reason "<solver status>; <where it was cut>";
    anything else is returned as it is."""
    cut = truncation(x0, U, X, dt, z_floor, target) if outcome is Outcome.SOLVED else ""
    return (Outcome.TRUNCATED, f"{reason}; {cut}") if cut else (outcome, reason)
