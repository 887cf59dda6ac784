"""The joint-limit part of the safety filter: clip a plan's velocities so that it respects the joint limits.

:func:`enforce_limits` is the NumPy statement of the rules; the planner runs them, with the table rule, as one
generated function (:mod:`casadi_hri.core.plan_filter`), which the tests compare with it.
"""

from __future__ import annotations

import numpy as np

from casadi_hri.core.plan_filter import SOLVER_OVERSHOOT


def enforce_limits(
    x0: np.ndarray, U: np.ndarray, lower: np.ndarray, upper: np.ndarray, vmax: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Clip controls so that the integrated plan from x0 respects the position and velocity limits.

    Args:
        x0: start positions (nq,), within [lower, upper].
        U: controls (N, nq) [rad/s]; non-finite entries become 0.
        lower, upper: position limits (nq,) (+-inf allowed).
        vmax: velocity limits (nq,) > 0.
        dt: knot spacing [s].

    Returns:
        X (N+1, nq) and U (N, nq) with x[k+1] = x[k] + dt u[k], |u| <= vmax and lower <= x <= upper.
    """
    U = np.clip(np.where(np.isfinite(U), U, 0.0), -vmax, vmax)
    x0 = np.clip(x0, lower, upper)
    X = np.cumsum(np.vstack([x0, dt * U]), axis=0)
    if np.all((X >= lower) & (X <= upper)):  # no position limit is active
        return X, U
    # The common case: the solver's plan touches a limit, overshooting by its bound tolerance (~2e-8 rad). Clipping
    # the knots then changes the velocities by that much over dt; keep it when they stay within their limits.
    clipped = np.clip(X, lower, upper)
    velocities = np.diff(clipped, axis=0) / dt
    if np.max(np.abs(clipped - X)) <= SOLVER_OVERSHOOT and np.all(np.abs(velocities) <= vmax):
        return clipped, velocities
    X = np.empty((len(U) + 1, len(x0)))
    X[0] = x0
    out = np.empty_like(U)
    for k, u in enumerate(U):
        lo = np.maximum(-vmax, (lower - X[k]) / dt)
        hi = np.minimum(vmax, (upper - X[k]) / dt)
        out[k] = np.clip(u, np.minimum(lo, 0.0), np.maximum(hi, 0.0))
        X[k + 1] = np.clip(X[k] + dt * out[k], lower, upper)
    return X, out


def invariant_violations(
    q: np.ndarray,
    u: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    vmax: np.ndarray,
    dt: float,
    tol: float = 1e-9,
) -> list[str]:
    """How knots q (K, nq) [rad] and controls u (K-1, nq) [rad/s] break the safety invariant; empty when they don't.

    The invariant: all numbers finite, lower <= q <= upper, |u| <= vmax and q[k+1] = q[k] + dt u[k], each to ``tol``.
    """
    q, u = np.asarray(q, dtype=float), np.asarray(u, dtype=float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(u))):
        return ["non-finite knot or control"]
    checks = {
        "position below the lower limit": np.max(lower - q, initial=-np.inf),
        "position above the upper limit": np.max(q - upper, initial=-np.inf),
        "velocity above its limit": np.max(np.abs(u) - vmax, initial=-np.inf),
        "knots not integrated from the controls": np.max(np.abs(np.diff(q, axis=0) - dt * u), initial=-np.inf),
    }
    return [f"{what} by {excess:.3g}" for what, excess in checks.items() if excess > tol]
