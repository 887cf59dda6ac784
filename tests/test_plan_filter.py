"""The generated per-window functions against their NumPy references: the safety filter's limit and table rules
(core/plan_filter.py vs safety.limits.enforce_limits plus the table rule) and the window parameters
(Problem.window_function vs np.linalg.inv, the FK, the trace and the Sylvester test)."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_hri.core.plan_filter import RATE_TOLERANCE, plan_filter_function
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.planner.forecast import positive_definite
from casadi_hri.safety.limits import enforce_limits

SPEC = ProblemSpec(horizon=4, human_joints=("right_wrist", "head", "left_wrist"), n_goals=2, z_floor=0.05)


@pytest.fixture(scope="module")
def problem() -> Problem:
    return Problem(load_robot("ur5"), SPEC)


def reference_filter(problem: Problem, x0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """enforce_limits, then the first knot whose lowest point goes below the table (or lower than the knot before
    already was) and all after it held at the knot before."""
    r, dt = problem.robot, problem.spec.dt
    X, U = enforce_limits(x0, U, r.lower, r.upper, r.velocity_limit, dt)
    lowest = np.array([np.asarray(problem.fk(x)[0])[2].min() for x in X])
    refused = lowest[1:] < np.minimum(problem.spec.z_floor, lowest[:-1]) - RATE_TOLERANCE
    if refused.any():
        k = int(np.argmax(refused)) + 1
        U = U.copy()
        U[k - 1 :] = 0.0
        X = np.vstack([X[:k], np.repeat(X[k - 1 : k], len(X) - k, axis=0)])
    return X, U


def _plans(problem: Problem, count: int, seed: int = 0):
    """Random plans: inside the limits, far beyond the velocity limits, starting on a limit, with NaN and Inf,
    and overshooting a limit by about the solver's tolerance."""
    r, N, dt = problem.robot, problem.spec.horizon, problem.spec.dt
    lower, upper = np.maximum(r.lower, -2 * np.pi), np.minimum(r.upper, 2 * np.pi)
    rng = np.random.default_rng(seed)
    for i in range(count):
        x0 = rng.uniform(lower, upper)
        if i % 3 == 0:
            x0 = np.where(rng.random(r.nq) < 0.5, lower, upper)
        U = rng.normal(size=(N, r.nq)) * r.velocity_limit * rng.choice([0.01, 1.0, 3.0, 100.0])
        if i % 7 == 0:
            U[rng.integers(N), rng.integers(r.nq)] = rng.choice([np.nan, np.inf, -np.inf])
        if i % 5 == 1:  # a plan that touches a limit, overshooting it by ~1e-7 rad
            X = np.clip(x0 + np.cumsum(dt * U, axis=0), lower, upper)
            U = np.diff(np.vstack([x0, X]), axis=0) / dt + 1e-7 * rng.normal(size=U.shape)
        yield x0, U


def _call(function, problem: Problem, x0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r, N = problem.robot, len(U)
    X, U_safe = function(x0, U.T, r.lower, r.upper, r.velocity_limit)
    return np.asarray(X).reshape(N + 1, r.nq), np.asarray(U_safe).reshape(N, r.nq)


def test_the_plan_filter_equals_enforce_limits_and_the_table_rule(problem: Problem):
    function = problem.filter_function
    held = clipped = 0
    for x0, U in _plans(problem, 600):
        X_ref, U_ref = reference_filter(problem, x0, U)
        X, U_safe = _call(function, problem, x0, U)
        np.testing.assert_array_equal(X, X_ref)
        np.testing.assert_array_equal(U_safe, U_ref)
        held += bool(np.any(U_ref[-1] == 0) and np.any(U[-1] != 0))
        clipped += bool(np.any(np.abs(U_ref - np.nan_to_num(U)) > 0))
    assert held > 20 and clipped > 100  # both rules were exercised


def test_the_plan_filter_without_a_table_is_enforce_limits(problem: Problem):
    r = problem.robot
    function = plan_filter_function(problem.fk, r.nq, SPEC.horizon, SPEC.dt, None)
    for x0, U in _plans(problem, 200, seed=1):
        X_ref, U_ref = enforce_limits(x0, U, r.lower, r.upper, r.velocity_limit, SPEC.dt)
        X, U_safe = _call(function, problem, x0, U)
        np.testing.assert_array_equal(X, X_ref)
        np.testing.assert_array_equal(U_safe, U_ref)


def _forecast(K: int, J: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(K, J, 3, 3))
    covs = 0.01 * A @ np.swapaxes(A, -1, -2) + 1e-4 * np.eye(3)
    return rng.normal(size=(K, J, 3)), covs


def test_the_window_function_matches_numpy(problem: Problem):
    r, K, J = problem.robot, SPEC.knots, len(SPEC.human_joints)
    rng = np.random.default_rng(2)
    head = SPEC.human_joints.index("head")
    for seed in range(10):
        means, covs = _forecast(K, J, seed)
        q, nominal = rng.uniform(-np.pi, np.pi, r.nq), rng.uniform(-np.pi, np.pi, (K, r.nq))
        function = problem.window_function
        out = dict(zip(function.name_out(), function(q, nominal.T, means.ravel(), covs.ravel()), strict=True))
        ee = np.array([np.asarray(problem.fk(x)[1]).ravel() for x in np.vstack([q, nominal])])
        inverse = np.linalg.inv(covs)
        precisions = 0.5 * (inverse + np.swapaxes(inverse, -1, -2))
        np.testing.assert_allclose(np.asarray(out["start_ee"]).ravel(), ee[0], atol=1e-14)
        np.testing.assert_allclose(np.asarray(out["nominal_ee"]).ravel(), ee[1:].ravel(), atol=1e-14)
        np.testing.assert_array_equal(np.asarray(out["human_means"]).ravel(), means.ravel())
        np.testing.assert_allclose(np.asarray(out["human_precisions"]).ravel(), precisions.ravel(), rtol=1e-11)
        sigma = np.sqrt(np.trace(covs[:, head], axis1=-2, axis2=-1) / 3)
        np.testing.assert_allclose(np.asarray(out["head_sigma"]).ravel(), sigma, rtol=1e-15)
        assert float(out["pd"]) > 0 and positive_definite(covs)


@pytest.mark.parametrize(
    "damage",
    [
        lambda c: -c,  # negative definite
        lambda c: c * np.array([1.0, 1.0, 0.0])[:, None] * np.array([1.0, 1.0, 0.0]),  # singular
        lambda c: np.diag([1.0, 1.0, -1e-3]),  # indefinite
        lambda c: 1e-320 * np.eye(3),  # its minors underflow
    ],
)
def test_the_window_function_flags_a_covariance_that_is_notpositive_definite(problem: Problem, damage):
    K, J = SPEC.knots, len(SPEC.human_joints)
    means, covs = _forecast(K, J, 5)
    covs[3, 1] = damage(covs[3, 1])
    function = problem.window_function
    pd = float(function(np.zeros(problem.robot.nq), np.zeros((problem.robot.nq, K)), means.ravel(), covs.ravel())[-1])
    assert not positive_definite(covs)
    assert not pd > 0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_the_window_function_counts_nan_and_inf(problem: Problem, bad: float):
    K, J = SPEC.knots, len(SPEC.human_joints)
    means, covs = _forecast(K, J, 6)
    args = [np.zeros(problem.robot.nq), np.zeros((problem.robot.nq, K))]
    assert float(problem.window_function(*args, means.ravel(), covs.ravel())[-1]) == 0
    means[2, 1, 0], covs[4, 2, 1, 1] = bad, bad
    assert float(problem.window_function(*args, means.ravel(), covs.ravel())[-1]) == 2
