"""The limit and table rules of the safety filter as one SX Function, compiled with the NLP library.

:func:`plan_filter_function` computes in one call what ``safety.limits.enforce_limits`` followed by the table rule
of :meth:`casadi_hri.safety.filter.SafetyFilter.limits` compute in NumPy (that pair stays the reference; the tests
compare them on random and adversarial plans):

1. non-finite controls become 0, every control is clipped to the velocity limits, the start into the position
   limits, and the plan is integrated from it;
2. if a knot leaves the position limits: when no knot is off by more than ``SOLVER_OVERSHOOT`` and the velocities
   of the knot-wise clipped plan stay within their limits, that clipped plan; else each velocity is clipped, knot by
   knot, to what keeps the next knot inside the limits;
3. with a table plane, the first knot k whose lowest distance point is below the plane, or lower than knot k-1's
   lowest point already was (beyond ``RATE_TOLERANCE``), and every knot after it, are held at knot k-1 (zero
   velocity from k-1 on).
"""

from __future__ import annotations

import casadi as ca

SOLVER_OVERSHOOT = 1e-6  # [rad] a plan beyond a position limit by at most this is clipped knot-wise
RATE_TOLERANCE = 1e-9  # tolerance of the table rule [m] (and of the safety filter's rate check [-])


def _clip(x: ca.SX, lower: ca.SX, upper: ca.SX) -> ca.SX:
    return ca.fmin(ca.fmax(x, lower), upper)


def plan_filter_function(fk: ca.Function, nq: int, horizon: int, dt: float, z_floor: float | None) -> ca.Function:
    """SX Function ``(x0, U, lower, upper, vmax) -> (X, U_safe)`` of the rules above.

    Args:
        fk: the robot's forward kinematics (its first output: the distance points (3, m) [m]).
        nq: joints.
        horizon: controls N per plan.
        dt: knot spacing [s].
        z_floor: the table plane [m], or None for no table rule.

    Inputs and outputs are flattened in C order: x0 (nq,), U (N, nq) [rad/s], the position limits (nq,) (+-inf
    allowed) and the velocity limits (nq,) > 0; X (N+1, nq) [rad], U_safe (N, nq) [rad/s].
    """
    x0, U_in = ca.SX.sym("x0", nq), ca.SX.sym("U", nq, horizon)
    lower, upper, vmax = ca.SX.sym("lower", nq), ca.SX.sym("upper", nq), ca.SX.sym("vmax", nq)
    # |u| < inf is false for NaN and +-inf
    U = _clip(ca.if_else(ca.fabs(U_in) < ca.inf, U_in, 0), -ca.repmat(vmax, 1, horizon), ca.repmat(vmax, 1, horizon))
    start = _clip(x0, lower, upper)
    X = [start]
    for k in range(horizon):
        X.append(X[k] + dt * U[:, k])
    inside = ca.SX(1)
    for x in X:
        inside = ca.logic_and(inside, ca.logic_and(ca.mmin(x - lower) >= 0, ca.mmin(upper - x) >= 0))
    # The solver's plan touching a limit, overshooting by its bound tolerance: clip the knots.
    clipped = [_clip(x, lower, upper) for x in X]
    velocities = [(clipped[k + 1] - clipped[k]) / dt for k in range(horizon)]
    overshoot = ca.mmax(ca.vertcat(*[ca.fabs(c - x) for c, x in zip(clipped, X, strict=True)]))
    slow = ca.mmax(ca.vertcat(*[ca.fabs(v) - vmax for v in velocities])) <= 0
    small = ca.logic_and(overshoot <= SOLVER_OVERSHOOT, slow)
    # Knot by knot: each velocity clipped to what keeps the next knot inside the limits.
    stepped, stepped_u = [start], []
    for k in range(horizon):
        lo = ca.fmax(-vmax, (lower - stepped[k]) / dt)
        hi = ca.fmin(vmax, (upper - stepped[k]) / dt)
        u = _clip(U[:, k], ca.fmin(lo, 0), ca.fmax(hi, 0))
        stepped_u.append(u)
        stepped.append(_clip(stepped[k] + dt * u, lower, upper))
    X_out = [ca.if_else(inside, x, ca.if_else(small, c, s)) for x, c, s in zip(X, clipped, stepped, strict=True)]
    U_out = [ca.if_else(inside, U[:, k], ca.if_else(small, velocities[k], stepped_u[k])) for k in range(horizon)]
    if z_floor is not None:
        lowest = [ca.mmin(fk(x)[0][2, :]) for x in X_out]
        held = ca.SX(0)
        for k in range(1, horizon + 1):
            refused = lowest[k] < ca.fmin(z_floor, lowest[k - 1]) - RATE_TOLERANCE
            held = ca.logic_or(held, refused)
            X_out[k] = ca.if_else(held, X_out[k - 1], X_out[k])
            U_out[k - 1] = ca.if_else(held, 0, U_out[k - 1])
    return ca.Function(
        "plan_filter",
        [x0, U_in, lower, upper, vmax],
        [ca.densify(ca.vertcat(*X_out)), ca.densify(ca.vertcat(*U_out))],
        ["x0", "U", "lower", "upper", "vmax"],
        ["X", "U_safe"],
    )
