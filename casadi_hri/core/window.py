"""The per-window parameters: those the problem computes from each window's raw data (its start state, its nominal
joint path and the human forecast) and that every cost term may read, and the one Function that computes them."""

from __future__ import annotations

import casadi as ca

from casadi_hri.core.layout import COORDINATE_RANGE, Parameter

WINDOW_PARAMETERS = (
    Parameter("start_ee", (3,), valid=COORDINATE_RANGE),  # the EE at the window's start [m]
    Parameter("nominal_ee", (3,), per_knot=True, valid=COORDINATE_RANGE),  # the EE of the nominal joint path [m]
    Parameter("human_means", ("human", 3), per_knot=True, valid=COORDINATE_RANGE),  # the forecast's means [m]
    Parameter("human_precisions", ("human", 3, 3), per_knot=True),  # their inverse covariances [1/m^2]
    Parameter("head_sigma", (), per_knot=True, valid=(1e-6, 1e3)),  # the head's standard deviation [m]
)
"""The per-window parameters, in layout order (with the separation, also ``human_covs``)."""


def window_function(
    fk: ca.Function, nq: int, knots: int, human_joints: tuple[str, ...], head: str | None, names: tuple[str, ...]
) -> ca.Function:
    """Function ``(q, nominal, means, covs) -> (*names, pd, nonfinite)``: the per-window parameters from the raw
    window data.

    Inputs, flattened in C order: the window's start q (nq,) [rad], its nominal joint path (knots, nq) [rad], the
    forecast at the knots of the points ``human_joints`` (knots, J, 3) [m] and their covariances (knots, J, 3, 3)
    [m^2]. Outputs: the entries ``names`` (those of :data:`WINDOW_PARAMETERS`, and ``human_covs``) in C order (the EE
    of q and of the nominal knots, the means, the symmetrised inverse covariances, the head's sigma sqrt(trace/3) [m]
    or 1 without a ``head`` among the points, and the covariances themselves), and ``pd``, the smallest leading minor
    of the covariances' symmetric parts (> 0: all positive definite, Sylvester's criterion; meaningful when
    ``nonfinite``, the number of NaN or Inf entries of the means and covariances, is 0).
    """
    K, J = knots, len(human_joints)
    # One knot's EE and one covariance's precision and minors as SX Functions mapped over the window, so that
    # the generated code stays small (it runs between solver calls, with cold caches).
    x = ca.SX.sym("q", nq)
    ee = ca.Function("window_ee", [x], [fk(x)[1]]).map(K + 1, "serial")
    cov = ca.SX.sym("cov", 9)
    a, b, c, d, e, f, g, h, i = (cov[n] for n in range(9))  # row-major C = [[a, b, c], [d, e, f], [g, h, i]]
    cof = [e * i - f * h, c * h - b * i, b * f - c * e, f * g - d * i, a * i - c * g, c * d - a * f]
    cof += [d * h - e * g, b * g - a * h, a * e - b * d]
    det = a * cof[0] + b * cof[3] + c * cof[6]
    inverse = [v / det for v in cof]  # row-major
    precision = [0.5 * (inverse[3 * r + col] + inverse[3 * col + r]) for r in range(3) for col in range(3)]
    bs, cs, es = 0.5 * (b + d), 0.5 * (c + g), 0.5 * (f + h)  # the symmetric part's off-diagonals
    minors = [a, a * e - bs * bs, a * (e * i - es * es) - bs * (bs * i - es * cs) + cs * (bs * es - e * cs)]
    inverse_fn = ca.Function("window_precision", [cov], [ca.vertcat(*precision), ca.vertcat(*minors)])

    q, nominal = ca.MX.sym("q", nq), ca.MX.sym("nominal", nq, K)
    means, covs = ca.MX.sym("means", 3 * J * K), ca.MX.sym("covs", 9 * J * K)
    ees = ee(ca.horzcat(q, nominal))
    precisions, all_minors = inverse_fn.map(J * K, "serial")(ca.reshape(covs, 9, J * K))
    if head is not None and head in human_joints:
        index = human_joints.index(head)
        diagonal = [9 * (k * J + index) + 4 * n for k in range(K) for n in range(3)]
        head_sigma = ca.sqrt(ca.sum1(ca.reshape(covs[diagonal], 3, K)).T / 3.0)
    else:
        head_sigma = ca.MX.ones(K)
    values = {
        "start_ee": ees[:, 0],
        "nominal_ee": ca.vec(ees[:, 1:]),
        "human_means": means,
        "human_precisions": ca.vec(precisions),
        "head_sigma": head_sigma,
        "human_covs": covs,
    }
    data = ca.vertcat(means, covs)
    nonfinite = data.numel() - ca.sum1(ca.fabs(data) < ca.inf)  # |NaN| < inf is false, as |Inf| < inf
    return ca.Function(
        "window_parameters",
        [q, nominal, means, covs],
        [ca.densify(v) for v in (*(values[name] for name in names), ca.mmin(all_minors), nonfinite)],
        ["q", "nominal", "means", "covs"],
        [*names, "pd", "nonfinite"],
    )
