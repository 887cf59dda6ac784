"""The "smoothness" term: penalise joint velocities, c = |u|², as in the paper."""

import casadi as ca

from casadi_hri.core.costs.term import CostTerm, term_function
from casadi_hri.exceptions import ConfigError


def smoothness_cost(nq: int) -> ca.Function:
    """Build the smoothness cost.

    Args:
        nq: Number of joints [-], at least 1.

    Returns:
        Function "smoothness" with input ``u`` (nq) joint velocities [rad/s] and one output ``cost`` (1x1)
        [rad^2/s^2].

    Raises:
        ConfigError: If ``nq`` is not a positive integer.
    """
    if not isinstance(nq, int) or isinstance(nq, bool) or nq < 1:
        raise ConfigError(f"smoothness_cost: nq must be a positive integer, got {nq!r}")
    u = ca.SX.sym("u", nq)
    return term_function("smoothness", ca.sumsqr(u), u=u)


SMOOTHNESS = CostTerm("smoothness", lambda knot: smoothness_cost(knot.u.shape[0])(knot.u))
"""The term: the knot's joint velocities."""
