"""The "legibility" term: make the true goal the most probable one given the end-effector position.

The paper's decoupled form is c = 1 − exp(a_R) / Σ_G exp(a_G), with a_G = |G − S|² − |G − x|² over the goal
set (the true goal G_R and the others), S the legibility start and x the EE position. It is evaluated here in
the algebraically equal form 1 − 1/(1 + Σ_o exp(a_o − a_R)), which cancels the common scale of the
exponentials and cannot divide zero by zero. With a single goal the sum is empty and the term is identically
0.
"""

import casadi as ca

from casadi_hri.core.costs.term import CostTerm, term_function
from casadi_hri.core.layout import COORDINATE_RANGE, Parameter
from casadi_hri.exceptions import ConfigError

SPACE_DIM = 3
"""Dimension of the Cartesian space [-]."""


def _goal_score(goal: ca.SX, start: ca.SX, ee_pos: ca.SX) -> ca.SX:
    """Return a_G = |G − S|² − |G − x|² for each column G of ``goal`` [m^2] (1 x n_columns)."""
    n_columns = goal.shape[1]
    from_start = goal - ca.repmat(start, 1, n_columns)
    from_ee = goal - ca.repmat(ee_pos, 1, n_columns)
    return ca.sum1(from_start**2) - ca.sum1(from_ee**2)


def legibility_cost(n_goals: int) -> ca.Function:
    """Build the legibility cost.

    Args:
        n_goals: Size of the goal set, the true goal included [-], at least 1.

    Returns:
        Function "legibility" with inputs ``ee_pos`` (3) [m], ``start`` (3) [m], ``true_goal`` (3) [m] and
        ``other_goals`` (3 x (n_goals − 1)) [m], and one output ``cost`` (1x1) [-] in [0, 1).

    Raises:
        ConfigError: If ``n_goals`` is not a positive integer.
    """
    if not isinstance(n_goals, int) or isinstance(n_goals, bool) or n_goals < 1:
        raise ConfigError(f"legibility_cost: n_goals must be a positive integer, got {n_goals!r}")

    ee_pos = ca.SX.sym("ee_pos", SPACE_DIM)
    start = ca.SX.sym("start", SPACE_DIM)
    true_goal = ca.SX.sym("true_goal", SPACE_DIM)
    other_goals = ca.SX.sym("other_goals", SPACE_DIM, n_goals - 1)

    true_score = _goal_score(true_goal, start, ee_pos)
    other_scores = _goal_score(other_goals, start, ee_pos)
    odds = ca.sum2(ca.exp(other_scores - ca.repmat(true_score, 1, n_goals - 1)))
    cost = 1.0 - 1.0 / (1.0 + odds)

    return term_function("legibility", cost, ee_pos=ee_pos, start=start, true_goal=true_goal, other_goals=other_goals)


LEGIBILITY = CostTerm(
    "legibility",
    lambda knot: legibility_cost(knot.spec.n_goals)(
        knot.ee_pos, knot["start_ee"], knot["legible_goal"], knot["other_goals"]
    ),
    (
        Parameter("legible_goal", (3,), valid=COORDINATE_RANGE, from_task=lambda task, fk: task.legible_goal),  # [m]
        Parameter(
            "other_goals", ("other_goals", 3), valid=COORDINATE_RANGE, from_task=lambda task, fk: task.other_goals
        ),  # [m]
    ),
)
"""The term: the task's goal set, seen from the window's start EE (a per-window parameter)."""
