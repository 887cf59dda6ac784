"""The "goal" term: reach the goal pose.

c = ρ(|p_goal − p_ee|) + 1 − ⟨q_goal, q_ee⟩², as in DESIGN.md.

The position part uses the pseudo-Huber ρ(r) = δ (sqrt(1 + r²/δ²) − 1) instead of the plain distance: it is
smooth (C∞) at the goal, where |·| has a kink, and it stays ≈ r − δ far from it. It is evaluated from r²
directly, so no square root of zero appears.

The orientation part uses ⟨q_goal, q_ee⟩² = (1 + tr(R_goalᵀ R_ee)) / 4, which needs no quaternion extraction
and has no sign ambiguity (q and −q give the same value): 0 at the goal orientation, 1 at a half turn.
"""

import math

import casadi as ca

from casadi_hri.core.costs.term import CostTerm, term_function
from casadi_hri.core.layout import COORDINATE_RANGE, Parameter
from casadi_hri.exceptions import ConfigError

SPACE_DIM = 3
"""Dimension of the Cartesian space [-]."""


def goal_cost(delta: float = 0.05) -> ca.Function:
    """Build the goal-pose cost.

    Args:
        delta: Pseudo-Huber transition radius δ [m], > 0.

    Returns:
        Function "goal" with inputs ``ee_pos`` (3) [m], ``ee_rot`` (3x3) [-], ``goal_pos`` (3) [m] and
        ``goal_rot`` (3x3) [-] (rotation matrices, from the frame to the base), and one output ``cost`` (1x1).

    Raises:
        ConfigError: If ``delta`` is not a finite positive number.
    """
    if not math.isfinite(delta) or delta <= 0.0:
        raise ConfigError(f"goal_cost: delta must be a finite number > 0 [m], got {delta!r}")

    ee_pos = ca.SX.sym("ee_pos", SPACE_DIM)
    ee_rot = ca.SX.sym("ee_rot", SPACE_DIM, SPACE_DIM)
    goal_pos = ca.SX.sym("goal_pos", SPACE_DIM)
    goal_rot = ca.SX.sym("goal_rot", SPACE_DIM, SPACE_DIM)

    distance_sq = ca.sumsqr(goal_pos - ee_pos)
    position_cost = delta * (ca.sqrt(1.0 + distance_sq / delta**2) - 1.0)
    trace = ca.sum1(ca.sum2(goal_rot * ee_rot))  # tr(R_goalᵀ R_ee) as an elementwise sum
    orientation_cost = 1.0 - (1.0 + trace) / 4.0

    return term_function(
        "goal", position_cost + orientation_cost, ee_pos=ee_pos, ee_rot=ee_rot, goal_pos=goal_pos, goal_rot=goal_rot
    )


ROTATION_RANGE = (-1.0 - 1e-6, 1.0 + 1e-6)
"""Valid range of a rotation matrix's elements [-], with room for rounding."""

GOAL = CostTerm(
    "goal",
    lambda knot: goal_cost(knot.spec.goal_delta)(knot.ee_pos, knot.ee_rot, knot["goal_pos"], knot["goal_rot"]),
    (  # the EE pose of the task's joint target
        Parameter("goal_pos", (3,), valid=COORDINATE_RANGE, from_task=lambda task, fk: fk(task.target)[1]),  # [m]
        Parameter("goal_rot", (3, 3), valid=ROTATION_RANGE, matrix=True, from_task=lambda task, fk: fk(task.target)[2]),
    ),
)
"""The term: the EE pose against the goal pose."""
