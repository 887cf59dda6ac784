"""The six stage-cost terms of the planner, one module per term, and their registry.

Each module holds a pure factory that builds its term in casadi SX and returns a named ``casadi.Function`` with
named inputs and one output ``"cost"`` (1x1), and the :class:`~casadi_hri.core.costs.term.CostTerm` that declares
the term's parameters and applies the factory at a knot. See DESIGN.md for the cost table; each module documents
where it departs from the paper's formula. A new term is one module plus one :func:`register_term` call.
"""

import numpy as np

from casadi_hri.core.costs.distance import DISTANCE, distance_cost
from casadi_hri.core.costs.goal import GOAL, goal_cost
from casadi_hri.core.costs.legibility import LEGIBILITY, legibility_cost
from casadi_hri.core.costs.nominal import NOMINAL, nominal_cost
from casadi_hri.core.costs.smoothness import SMOOTHNESS, smoothness_cost
from casadi_hri.core.costs.term import TERMS, CostTerm, Knot, register_term
from casadi_hri.core.costs.visibility import VISIBILITY, visibility_cost
from casadi_hri.exceptions import ParameterError

TERM_NAMES: tuple[str, ...] = ("distance", "visibility", "legibility", "nominal", "smoothness", "goal")
"""Names of the built-in cost terms, in their canonical order (the default ``ProblemSpec.terms``, the order of the
weights)."""

# The registration order is the order of the terms' parameters in the layout (goal_pos, goal_rot, legible_goal,
# other_goals, object: the layout from before the terms declared their parameters, kept for the compiled solvers).
for _term in (GOAL, LEGIBILITY, VISIBILITY, DISTANCE, NOMINAL, SMOOTHNESS):
    register_term(_term)

ROTATION_SHAPE = (3, 3)
"""Shape of a rotation matrix."""


def orientation_error(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Return the geodesic angle between two rotations, arccos((tr(R_aᵀ R_b) − 1) / 2) [rad].

    The cosine is clipped to [−1, 1] so that rounding never yields NaN. For reporting, not for the solver.

    Args:
        R_a: Rotation matrix (3x3) [-].
        R_b: Rotation matrix (3x3) [-].

    Returns:
        The angle in [0, π] [rad].

    Raises:
        ParameterError: If a matrix is not 3x3 or not finite.
    """
    matrices = {"R_a": np.asarray(R_a, dtype=float), "R_b": np.asarray(R_b, dtype=float)}
    for name, matrix in matrices.items():
        if matrix.shape != ROTATION_SHAPE:
            raise ParameterError(f"orientation_error: {name} must be 3x3, got shape {matrix.shape}")
        if not np.all(np.isfinite(matrix)):
            raise ParameterError(f"orientation_error: {name} must be finite, got {matrix.tolist()}")
    cos_angle = (np.trace(matrices["R_a"].T @ matrices["R_b"]) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos_angle, -1.0, 1.0)))


__all__ = [
    "TERMS",
    "TERM_NAMES",
    "CostTerm",
    "Knot",
    "distance_cost",
    "goal_cost",
    "legibility_cost",
    "nominal_cost",
    "orientation_error",
    "register_term",
    "smoothness_cost",
    "visibility_cost",
]
