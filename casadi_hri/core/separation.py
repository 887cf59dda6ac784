"""Chance-constrained separation for the NLP: every robot body capsule against every predicted human sphere.

For capsule i (axis from link origin a_i to a_{i+1}, radius r_R) and predicted human point j (mean mu_j, covariance
Sigma_j, radius r_j), with p the closest axis point to mu_j and d = |mu_j - p|, the exact chance constraint is::

    d - r_R - r_j - kappa sqrt(n' Sigma_j n) - d_min >= 0,      n = (mu_j - p) / d

kappa = Phi^-1(confidence) makes the 1-D margin along n hold with that probability for a Gaussian forecast. The
NLP uses a conservative, cheaper form of it (one row per knot, not one per pair; scripts/separation_latency.py):

- sigma_j = sqrt(min(trace, Gershgorin bound) of Sigma_j) >= sqrt(lambda_max(Sigma_j)) >= sqrt(n' Sigma_j n) for
  every direction n, so R_ij = r_R + r_j + d_min + kappa sigma_j is at least the exact required distance;
- h_ij = (d^2 - R_ij^2) / (2 R_ij), which is >= 0 exactly when d >= R_ij, and has no 1/d curvature where a mean
  nears a capsule axis (d and n are singular there);
- the rows of one knot are aggregated by a soft minimum, h = -log(sum exp(-beta h_ij)) / beta <= min h_ij, so that
  h >= 0 implies every h_ij >= 0 (the bound is at most ln(pairs) / beta below the min, when all pairs tie);
- screening: a knot's row holds the K (``ProblemSpec.separation_spheres``) predicted spheres nearest to the robot of
  the initial guess, as parameters [mean, R] (:func:`screen_values` ranks all of them); the window solver then
  checks the plan against every sphere and solves again with the nearest ones at the plan while an unselected
  sphere is closer than the selected ones (:class:`casadi_hri.core.solver.WindowSolver`): the Hessian of 7 x 5
  pairs instead of 7 x 11.

Hence h >= 0 implies the exact constraint for every pair. The slack s >= 0 (one per stage) is scaled: the row is
h + SLACK_UNIT s >= 0 and the cost penalty * SLACK_UNIT * s, an exact L1 penalty on the violation (penalty [1/m] times
metres); the NLP stays feasible when the person comes closer than any plan can avoid. With the slack in metres its
bound multiplier is the penalty (1000) wherever the constraint is inactive, far from where an interior-point solver
starts it (1), and fatrop needed about twice the iterations to get there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.stats import norm

from casadi_hri.exceptions import ConfigError

# Bump when the formulation changes: it enters the compiled solver's cache key (Problem.structure_key).
SEPARATION_VERSION = 3  # 1: one row per pair at knots 0..N-1; 2: one soft-min row per knot at knots 1..N;
# 3: the row holds the K screened spheres
SIGMA_EPS = 1e-8  # [m^2] keeps sigma differentiable at a zero variance
# [1/m] sharpness of the soft minimum over a knot's pairs: a few cm below the true minimum at worst, ~0 once one
# pair is clearly nearest (the numbers: results/separation_constants.md).
SOFT_MIN_BETA = 100.0
# [m] separation violation covered by one unit of slack (row h + SLACK_UNIT s, cost penalty * SLACK_UNIT * s): the
# fewest fatrop iterations among the units that kept every test window converging (results/separation_constants.md).
SLACK_UNIT = 0.1
# fatrop's push of the initial point into its bounds (default 1e-2, absolute and relative) for a problem with these
# constraints: their slacks start at the bound 0 and the warm start sits at the active rows, which the default push
# moves away (fewer iterations and lower costs: results/separation_constants.md). A problem without the constraints
# keeps the defaults (and with them the committed plans).
SEPARATION_FATROP_OPTIONS = {"bound_push": 1e-8, "bound_frac": 1e-8}


@dataclass(frozen=True)
class SeparationSettings:
    """Numeric settings of the chance-constrained separation (NLP parameters: changing them needs no rebuild).

    Attributes:
        d_min: required margin beyond the body radii [m]. Default 0.05 m.
        confidence: probability that the margin holds along the separation direction; kappa = Phi^-1(confidence).
            Default 0.95 (kappa = 1.645).
        penalty: L1 penalty on the violation [1/m]. Default 1000: an exact penalty once it exceeds the constraint's
            multiplier, which the cost terms' scale keeps far below (results/separation_constants.md).
    """

    d_min: float = 0.05
    confidence: float = 0.95
    penalty: float = 1000.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.d_min) and self.d_min >= 0):
            raise ConfigError(f"separation d_min = {self.d_min!r}; expected a finite number >= 0 [m]")
        if not 0.5 <= self.confidence < 1.0:
            raise ConfigError(f"separation confidence = {self.confidence!r}; expected a probability in [0.5, 1)")
        if not (math.isfinite(self.penalty) and self.penalty > 0):
            raise ConfigError(f"separation penalty = {self.penalty!r}; expected a finite number > 0")

    @property
    def kappa(self) -> float:
        return float(norm.ppf(self.confidence))

    def vector(self) -> list[float]:
        """The packed ``separation`` parameter: [d_min, kappa, penalty]."""
        return [self.d_min, self.kappa, self.penalty]


def sigma_bound(cov: ca.SX) -> ca.SX:
    """An upper bound [m] of sqrt(n' cov n) over unit n: sqrt of min(trace, Gershgorin bound) of a PSD (3, 3) cov."""
    gershgorin = ca.mmax(ca.vertcat(*[ca.sum2(ca.fabs(cov[i, :])) for i in range(3)]))
    return ca.sqrt(ca.fmin(ca.trace(cov), gershgorin) + SIGMA_EPS)


def soft_min(values: ca.SX, beta: float) -> ca.SX:
    """-log(sum exp(-beta v)) / beta <= min v, shifted by the min so that no exponential overflows or underflows."""
    low = ca.mmin(values)
    return low - ca.log(ca.sum1(ca.exp(-beta * (values - low)))) / beta


def candidate_spheres(
    body: tuple,
    means: ca.SX,
    covs: ca.SX,
    radii: ca.SX,
    velocities: ca.SX | None = None,
    permitted: ca.SX | None = None,
) -> tuple:
    """The screening's candidate spheres from the predicted points' columns (J): the points themselves when ``body``
    is empty, else one per ``ProblemSpec.body_spheres`` row (C): mean, covariance and velocity interpolated along its
    segment, its own radius, the lower permitted speed of the segment's two points.

    Returns:
        (means (3, C), covs (9, C), radii (C,), velocities (3, C) or None, permitted (C,) or None).
    """
    if not body:
        return means, covs, radii, velocities, permitted
    weights = np.zeros((means.shape[1], len(body)))
    for c, (a, b, fraction, _) in enumerate(body):
        weights[a, c] += 1.0 - fraction
        weights[b, c] += fraction
    W = ca.DM(weights)
    moving = None if velocities is None else ca.mtimes(velocities, W)
    lowest = None if permitted is None else ca.vertcat(*[ca.fmin(permitted[a], permitted[b]) for a, b, _, _ in body])
    return ca.mtimes(means, W), ca.mtimes(covs, W), ca.DM([r for *_, r in body]), moving, lowest


def required_distances(radius: float, covs: ca.SX, radii: ca.SX, params: ca.SX) -> ca.SX:
    """R_j = r_R + r_j + d_min + kappa sigma_j (J,) [m]: the distance from a capsule axis sphere j needs.

    Args:
        radius: capsule radius r_R [m].
        covs: human covariances (9, J) [m^2], column j row-major.
        radii: human point radii (J,) [m] (the human model's ``radii``, a parameter).
        params: [d_min, kappa, penalty].
    """
    d_min, kappa = params[0], params[1]
    sigmas = [sigma_bound(ca.reshape(covs[:, j], 3, 3).T) for j in range(covs.shape[1])]
    return radius + radii + d_min + kappa * ca.vertcat(*sigmas)


def pair_margins(points: ca.SX, lengths: list[float], spheres: ca.SX) -> ca.SX:
    """The pair values h_ij, capsule-major: ((m - 1) K,) [m]; h_ij >= 0 implies the exact chance constraint.

    Args:
        points: robot link origins (3, m) [m].
        lengths: the numeric axis lengths |a_{i+1} - a_i| [m] (rigid, so constant); a zero-length axis is a sphere.
        spheres: (4, K) columns [mean (3) [m], R_j [m]] (:func:`required_distances`).
    """
    values = []
    for i, length in enumerate(lengths):
        a, step = points[:, i], points[:, i + 1] - points[:, i]
        for j in range(spheres.shape[1]):
            rel, R = spheres[:3, j] - a, spheres[3, j]
            t = ca.fmin(ca.fmax(ca.dot(rel, step) / length**2, 0), 1) if length > 0 else 0
            values.append((ca.sumsqr(rel - t * step) - R**2) / (2 * R))
    return ca.vertcat(*values)


def separation_constraints(points: ca.SX, lengths: list[float], spheres: ca.SX) -> ca.SX:
    """The knot's constraint value h (without the slack), the soft minimum of :func:`pair_margins` [m]."""
    return soft_min(pair_margins(points, lengths, spheres), SOFT_MIN_BETA)


def screen_values(
    points: ca.SX, radius: float, lengths: list[float], means: ca.SX, covs: ca.SX, radii: ca.SX, params: ca.SX
) -> tuple[ca.SX, ca.SX]:
    """Every sphere of one knot, for screening: its margin min_i h_ij over the capsules (J,) [m] and its
    [mean, R_j] (4, J) [m] (the arguments as in :func:`required_distances` and :func:`pair_margins`; means (3, J))."""
    spheres = ca.vertcat(means, required_distances(radius, covs, radii, params).T)
    margins = ca.reshape(pair_margins(points, lengths, spheres), spheres.shape[1], len(lengths))
    return ca.vertcat(*[ca.mmin(margins[j, :]) for j in range(spheres.shape[1])]), spheres
