"""The limit and table rules of the safety filter as one Function, compiled with the NLP library.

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
    """Function ``(x0, U, lower, upper, vmax) -> (X, U_safe)`` of the rules above.

    Args:
        fk: the robot's forward kinematics (its first output: the distance points (3, m) [m]).
        nq: joints.
        horizon: controls N per plan.
        dt: knot spacing [s].
        z_floor: the table plane [m], or None for no table rule.

    Inputs and outputs are flattened in C order: x0 (nq,), U (N, nq) [rad/s], the position limits (nq,) (+-inf
    allowed) and the velocity limits (nq,) > 0; X (N+1, nq) [rad], U_safe (N, nq) [rad/s]. The knots' forward
    kinematics is one SX Function mapped over them, so that the generated code stays small (it runs between solver
    calls, with cold caches).
    """
    args = ca.SX.sym("x0", nq), ca.SX.sym("U", nq, horizon), *(ca.SX.sym(n, nq) for n in ("lower", "upper", "vmax"))
    X, U = _limits(*args, horizon, dt)
    names = ["x0", "U", "lower", "upper", "vmax"]
    limits = ca.Function("plan_limits", list(args), [X, U], names, ["X", "U_safe"])
    mx = [ca.MX.sym(n, *a.shape) for n, a in zip(names, args, strict=True)]
    X_mx, U_mx = limits(*mx)
    if z_floor is not None:
        q = ca.SX.sym("q", nq)
        lowest = ca.Function("lowest_point", [q], [ca.mmin(fk(q)[0][2, :])]).map(horizon + 1, "serial")(X_mx)
        Xs, Us, low = ca.SX.sym("X", nq, horizon + 1), ca.SX.sym("U", nq, horizon), ca.SX.sym("lowest", 1, horizon + 1)
        table = ca.Function("plan_table", [Xs, Us, low], list(_table(Xs, Us, low, horizon, z_floor)))
        X_mx, U_mx = table(X_mx, U_mx, lowest)
    return ca.Function("plan_filter", mx, [ca.vec(X_mx), ca.vec(U_mx)], names, ["X", "U_safe"])


def _limits(x0: ca.SX, U_in: ca.SX, lower: ca.SX, upper: ca.SX, vmax: ca.SX, horizon: int, dt: float):
    """Rules 1 and 2: the plan X (nq, N+1) and controls (nq, N) within the joint limits."""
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
    return ca.horzcat(*X_out), ca.horzcat(*U_out)


def _table(X: ca.SX, U: ca.SX, lowest: ca.SX, horizon: int, z_floor: float) -> tuple[ca.SX, ca.SX]:
    """Rule 3 on knots X (nq, N+1) with their lowest points (1, N+1) [m] and controls U (nq, N)."""
    X_out, U_out = [X[:, k] for k in range(horizon + 1)], [U[:, k] for k in range(horizon)]
    held = ca.SX(0)
    for k in range(1, horizon + 1):
        refused = lowest[k] < ca.fmin(z_floor, lowest[k - 1]) - RATE_TOLERANCE
        held = ca.logic_or(held, refused)
        X_out[k] = ca.if_else(held, X_out[k - 1], X_out[k])
        U_out[k - 1] = ca.if_else(held, 0, U_out[k - 1])
    return ca.horzcat(*X_out), ca.horzcat(*U_out)
