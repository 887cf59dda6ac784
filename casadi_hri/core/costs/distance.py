"""The "distance" term: inverse Mahalanobis proximity of the robot points to the predicted human joints.

c = Σ_h Σ_r 1 / (d_hrᵀ P_h d_hr + ε), with d_hr = robot point r − predicted mean of human joint h and P_h =
Σ_h⁻¹ the precision (inverse covariance) of joint h. This is the paper's formula. The offset ε > 0 keeps the
term finite and smooth (C∞) when a robot point sits exactly on a human mean, where it peaks at n_pairs / ε.
"""

import math

import casadi as ca

from casadi_hri.core.costs.term import CostTerm, Knot, term_function
from casadi_hri.exceptions import ConfigError

SPACE_DIM = 3
"""Dimension of the Cartesian space [-]."""


def distance_cost(n_points: int, n_human: int, eps: float = 1e-2) -> ca.Function:
    """Build the distance cost.

    Args:
        n_points: Number of robot distance points (link origins) [-], at least 1.
        n_human: Number of human joints [-], at least 1.
        eps: Offset in the denominator [-] (the Mahalanobis distance squared is dimensionless), > 0.

    Returns:
        Function "distance" with inputs ``points`` (3 x n_points) [m], ``means`` (3 x n_human) [m] and
        ``precisions`` (9 x n_human) [1/m^2] (column j: row-major 3x3 inverse covariance of joint j),
        and one output ``cost`` (1x1) [-].

    Raises:
        ConfigError: If a count is not a positive integer or ``eps`` is not a finite positive number.
    """
    for name, count in (("n_points", n_points), ("n_human", n_human)):
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise ConfigError(f"distance_cost: {name} must be a positive integer, got {count!r}")
    if not math.isfinite(eps) or eps <= 0.0:
        raise ConfigError(f"distance_cost: eps must be a finite number > 0, got {eps!r}")

    points = ca.SX.sym("points", SPACE_DIM, n_points)
    means = ca.SX.sym("means", SPACE_DIM, n_human)
    precisions = ca.SX.sym("precisions", SPACE_DIM * SPACE_DIM, n_human)

    cost = ca.SX(0)
    for joint in range(n_human):
        # casadi reshapes column-major, so the transpose recovers the row-major matrix.
        precision = ca.reshape(precisions[:, joint], SPACE_DIM, SPACE_DIM).T
        offsets = points - ca.repmat(means[:, joint], 1, n_points)
        mahalanobis_sq = ca.sum1(offsets * ca.mtimes(precision, offsets))
        cost += ca.sum2(1.0 / (mahalanobis_sq + eps))

    return term_function("distance", cost, points=points, means=means, precisions=precisions)


def _at_knot(knot: Knot) -> ca.SX:
    means, precisions, eps = knot["human_means"], knot["human_precisions"], knot.spec.distance_eps
    if not knot.spec.people:
        return distance_cost(knot.points.shape[1], means.shape[1], eps)(knot.points, means, precisions)
    present, total = knot["people_present"], ca.SX(0)
    for person, rows in enumerate(knot.spec.person_slices):  # an absent person's points weigh 0
        cost = distance_cost(knot.points.shape[1], rows.stop - rows.start, eps)
        total += present[person] * cost(knot.points, means[:, rows], precisions[:, rows])
    return total


DISTANCE = CostTerm("distance", _at_knot)
"""The term: every distance point against every predicted human point (the per-window means and precisions), of
every person present (``ProblemSpec.people``)."""
