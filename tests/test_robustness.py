"""Failure injection in the receding-horizon loop, and determinism.

Each case runs the built-in scenario (Panda, N = 5, interpreted Ipopt) for a few windows with one failure injected.
The loop must go on, the result (and its JSON) must record the status and the fallback of every window, and the
executed knots and every window's plan must satisfy the safety invariant (``safety.limits.invariant_violations``, 1e-9).
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casadi_hri.core import codegen
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.motion import JOINT_NAMES
from casadi_hri.safety.limits import invariant_violations
from casadi_hri.sim.loop import HumanSource, RecedingHorizon
from casadi_hri.sim.result import RunResult, load_result
from casadi_hri.sim.scenario import Scenario, load_scenario

IPOPT = SolverOptions(backend="ipopt")  # these tests were written against Ipopt's statuses

WINDOWS = 4  # windows per run (4 x 2 knots of 0.25 s)
FAIL_FROM = 1  # the window from which an injected failure starts (window 0 solves normally)
PALM = JOINT_NAMES.index("right_palm")
WRIST = JOINT_NAMES.index("right_wrist")


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    base = load_scenario("default")
    return replace(base, loop=replace(base.loop, windows=WINDOWS))


@pytest.fixture(scope="module")
def problem(scenario) -> Problem:
    return Problem(scenario.robot, scenario.spec)


@pytest.fixture(scope="module")
def nlpsol(problem) -> ca.Function:
    """The interpreted solver with the default options, built once for the module."""
    return ca.nlpsol("window", "ipopt", problem.nlp, IPOPT.nlpsol_options(True))


class FailingAfter:
    """An nlpsol stand-in: the first ``good`` solves go to ``solver``, later ones to ``failing`` (or raise).

    It offers what :class:`BoundFunction` uses of a ``casadi.Function``: the input and output names and sizes, and
    ``buffer()``, whose arguments and results are bound to the buffers of both solvers.
    """

    def __init__(self, solver: ca.Function, good: int, failing: ca.Function | None = None) -> None:
        self.solver, self.good, self.failing, self.calls = solver, good, failing, 0
        self.name_in, self.name_out = solver.name_in, solver.name_out
        self.nnz_in, self.nnz_out = solver.nnz_in, solver.nnz_out

    def buffer(self):
        buffers = {f: f.buffer() for f in (self.solver, self.failing) if f is not None}
        stand_in = self

        class Buffer:
            def set_arg(self, i, view):
                for buf, _ in buffers.values():
                    buf.set_arg(i, view)

            def set_res(self, i, view):
                for buf, _ in buffers.values():
                    buf.set_res(i, view)

            def stats(self):
                return buffers[stand_in.current][0].stats()

        def evaluate():
            self.calls += 1
            if self.calls <= self.good:
                self.current = self.solver
            elif self.failing is None:
                # What casadi raises when the compiled library of an external solver cannot be loaded.
                raise RuntimeError("/cache/window.so: cannot open shared object file: No such file or directory")
            else:
                self.current = self.failing
            buffers[self.current][1]()

        return Buffer(), evaluate


class FaultyPredictor:
    """Wraps a predictor; from window ``FAIL_FROM`` on, ``fault(means, covs, window)`` edits or replaces the output."""

    name = "faulty"

    def __init__(self, base, fault) -> None:
        self.base, self.fault, self.window = base, fault, -1

    def predict(self, history_times, history_joints, query_times):
        self.window += 1
        means, covs = self.base.predict(history_times, history_joints, query_times)
        if self.window >= FAIL_FROM:
            return self.fault(np.array(means), np.array(covs), self.window)
        return means, covs


def run(scenario: Scenario, problem: Problem, solver, human: HumanSource | None = None, **loop) -> RunResult:
    """Run the loop, check the invariant on the executed knots and every window's plan, return the result."""
    window_solver = solver if isinstance(solver, WindowSolver) else WindowSolver(problem, IPOPT, solver)
    settings = replace(scenario.loop, **loop)
    result = RecedingHorizon(window_solver, scenario.task, human or scenario.human, scenario.weights, settings).run(
        scenario.name
    )
    robot, dt = scenario.robot, window_solver.problem.spec.dt
    limits = (robot.lower, robot.upper, robot.velocity_limit, dt)
    assert invariant_violations(result.q, result.u, *limits) == []
    np.testing.assert_array_equal(result.q[0], scenario.task.start)
    for record in result.replans:
        plan = record.plan_q
        assert invariant_violations(plan, np.diff(plan, axis=0) / dt, *limits) == []
        np.testing.assert_allclose(plan[0], result.q[record.knot], atol=1e-12)  # no jump at a replan
    return result


def statuses(result: RunResult, tmp_path: Path) -> list[tuple[str, str]]:
    """(status, fallback) of each window, read back from the saved JSON."""
    result.save(tmp_path / "result.json")
    return [(r.status, r.fallback) for r in load_result(tmp_path / "result.json").replans]


def test_nominal_run_has_no_fallback(scenario, problem, nlpsol, tmp_path):
    result = run(scenario, problem, nlpsol)
    assert statuses(result, tmp_path) == [("Solve_Succeeded", "none")] * WINDOWS


def test_iteration_limit(scenario, problem, tmp_path):
    """max_iter = 1 on every window: the arm never had a plan, so it holds still at the start."""
    solver = WindowSolver(problem, SolverOptions(backend="ipopt", max_iter=1))
    result = run(scenario, problem, solver)
    assert statuses(result, tmp_path) == [("Maximum_Iterations_Exceeded", "decelerate")] * WINDOWS
    assert all(r.iterations == 1 for r in result.replans)
    np.testing.assert_allclose(result.q, np.tile(scenario.task.start, (len(result.q), 1)))


def test_iteration_limit_midway_shifts_then_decelerates(scenario, problem, nlpsol, tmp_path):
    """After one good window, the shifted plan covers one more window (N - R = 3 >= R = 2 knots), then the arm
    decelerates to rest within stop_knots and stays there."""
    one_iteration = ca.nlpsol(
        "window", "ipopt", problem.nlp, SolverOptions(backend="ipopt", max_iter=1).nlpsol_options(True)
    )
    result = run(scenario, problem, FailingAfter(nlpsol, FAIL_FROM, one_iteration))
    assert statuses(result, tmp_path) == [
        ("Solve_Succeeded", "none"),
        ("Maximum_Iterations_Exceeded", "shifted_plan"),
        ("Maximum_Iterations_Exceeded", "decelerate"),
        ("Maximum_Iterations_Exceeded", "decelerate"),
    ]
    plan0 = np.asarray(result.replans[0].plan_q)
    robot = scenario.robot  # the shifted plan, knot by knot, within the acceleration-limited tracker's lag
    lag = float(np.max(robot.velocity_limit**2 / robot.acceleration_limit))
    assert np.max(np.abs(result.q[: len(plan0)] - plan0)) <= lag
    assert np.max(np.abs(result.u[-2:])) <= 1e-6  # at rest after the plan and its ramp ran out, and it stays there


def test_infeasible_floor(scenario, problem, tmp_path):
    """Every distance point above z = 5 m: out of reach, Ipopt reports infeasibility."""
    spec = replace(scenario.spec, z_floor=5.0)
    solver = WindowSolver(Problem(scenario.robot, spec), SolverOptions(backend="ipopt", max_iter=100))
    result = run(scenario, problem, solver)
    records = statuses(result, tmp_path)
    assert all(status != "Solve_Succeeded" and fallback == "decelerate" for status, fallback in records)
    assert "Infeasible_Problem_Detected" in {status for status, _ in records}


def test_infeasible_terminal_target(scenario, tmp_path):
    """A terminal target that the velocity limits cannot reach in one window (dt = 0.05 s, N = 5: 0.54 rad)."""
    spec = ProblemSpec(horizon=scenario.spec.horizon, dt=0.05, n_goals=scenario.spec.n_goals, z_floor=0.0)
    problem = Problem(scenario.robot, spec)
    solver = WindowSolver(problem, SolverOptions(backend="ipopt", max_iter=100))
    result = run(scenario, problem, solver, windows=1, target_in_last_window=True)
    [(status, fallback)] = statuses(result, tmp_path)
    assert status != "Solve_Succeeded" and fallback == "decelerate"
    assert len(result.q) == spec.knots  # the last window executes its whole (hold-still) plan


def test_compiled_artifact_missing_halfway(scenario, problem, nlpsol, tmp_path):
    """The solver call raises (its library is gone): recorded as solve_failed, then shifted plan, then decelerate."""
    result = run(scenario, problem, FailingAfter(nlpsol, FAIL_FROM))
    records = statuses(result, tmp_path)
    assert records[0] == ("Solve_Succeeded", "none")
    assert all(s.startswith("solve_failed: RuntimeError: /cache/window.so: cannot open") for s, _ in records[1:])
    assert [f for _, f in records[1:]] == ["shifted_plan", "decelerate", "decelerate"]


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler (gcc) to build the compiled solver")
def test_compiled_artifact_deleted_halfway(tmp_path):
    """The cached library is deleted after window 0: the loaded solver keeps working and the loop finishes.

    (A solver call that raises instead is covered by test_compiled_artifact_missing_halfway.)
    """
    base = load_scenario("default", robot="ur5")
    scenario = replace(
        base, spec=replace(base.spec, human_joints=("right_palm", "head")), loop=replace(base.loop, windows=WINDOWS)
    )
    problem = Problem(scenario.robot, scenario.spec)
    artifact, built = codegen.build_artifact(problem, IPOPT, flags=("-O0",), cache_dir=tmp_path / "cache")
    solver = WindowSolver(problem, IPOPT, codegen.load_nlpsol(problem, IPOPT, artifact))

    def delete_artifact(record, executed_q) -> None:
        for path in (tmp_path / "cache").glob(f"{artifact.key}.*"):
            path.unlink()

    loop = RecedingHorizon(solver, scenario.task, scenario.human, scenario.weights, scenario.loop, delete_artifact)
    result = loop.run(scenario.name)
    assert built and not Path(artifact.path).exists()
    robot = scenario.robot
    limits = (robot.lower, robot.upper, robot.velocity_limit, problem.spec.dt)
    assert invariant_violations(result.q, result.u, *limits) == []
    assert statuses(result, tmp_path) == [("Solve_Succeeded", "none")] * WINDOWS


def _nan(means, covs, window):
    means[window % len(means), PALM, 1] = np.nan
    return means, covs


def _raise(means, covs, window):
    raise ValueError(f"tracker lost the person at window {window}")


def _not_positive_definite(means, covs, window):
    covs[:, WRIST] = -covs[:, WRIST]
    return means, covs


def _tiny_covariance(means, covs, window):
    """Degenerate: its determinant underflows to 0, so the forecast check refuses it as not positive definite."""
    covs[:, PALM] = 1e-320 * np.eye(3)
    return means, covs


def _wrong_shape(means, covs, window):
    return means[:, :4], covs[:, :4]


@pytest.mark.parametrize(
    ("fault", "status"),
    [
        (_nan, "prediction_failed: prediction contains NaN or Inf"),
        (_raise, "prediction_failed: ValueError: tracker lost the person at window"),
        (_not_positive_definite, "prediction_failed: prediction has a covariance that is not positive definite"),
        (_tiny_covariance, "prediction_failed: prediction has a covariance that is not positive definite"),
    ],
)
def test_prediction_faults(scenario, problem, nlpsol, tmp_path, fault, status):
    human = replace(scenario.human, predictor=FaultyPredictor(scenario.human.predictor, fault))
    result = run(scenario, problem, nlpsol, human)
    records = statuses(result, tmp_path)
    assert records[0] == ("Solve_Succeeded", "none")
    assert all(s.startswith(status) for s, _ in records[1:]), records
    assert [f for _, f in records[1:]] == ["shifted_plan", "decelerate", "decelerate"]
    assert all(r.iterations == -1 for r in result.replans[1:])


def test_a_forecast_of_another_human_model_raises(scenario, problem, nlpsol):
    """A forecast of 4 points given to the 11-point model can never succeed: it raises instead of falling back."""
    human = replace(scenario.human, predictor=FaultyPredictor(scenario.human.predictor, _wrong_shape))
    with pytest.raises(ConfigError, match="the forecast has 4 points per row but the human model 'uola11' has 11"):
        run(scenario, problem, nlpsol, human)


class PalmOnRobot:
    """A forecast whose right palm and wrist sit exactly on the robot's EE and wrist point, where the arm is now."""

    name = "palm-on-robot"

    def __init__(self, base, problem: Problem, start: np.ndarray) -> None:
        self.base, self.problem, self.q = base, problem, start

    def observe(self, record, executed_q: np.ndarray) -> None:
        self.q = executed_q[-1]

    def predict(self, history_times, history_joints, query_times):
        means, covs = self.base.predict(history_times, history_joints, query_times)
        points, ee, _ = self.problem.fk(self.q)
        means = np.array(means)
        means[:, PALM] = np.asarray(ee).ravel()
        means[:, WRIST] = np.asarray(points)[:, -3]
        return means, covs


def test_palm_through_the_robot(scenario, problem, nlpsol, tmp_path):
    """The loop goes on and stays within the limits, with finite costs, and the arm still moves."""
    predictor = PalmOnRobot(scenario.human.predictor, problem, scenario.task.start)
    human = replace(scenario.human, predictor=predictor)
    solver = WindowSolver(problem, IPOPT, nlpsol)
    result = RecedingHorizon(solver, scenario.task, human, scenario.weights, scenario.loop, predictor.observe).run()
    robot = scenario.robot
    limits = (robot.lower, robot.upper, robot.velocity_limit, problem.spec.dt)
    assert invariant_violations(result.q, result.u, *limits) == []
    assert len(statuses(result, tmp_path)) == WINDOWS
    assert all(np.all(np.isfinite(list(r.cost.values()))) for r in result.replans)
    assert np.max(np.abs(result.u)) > 0


def test_deterministic(scenario, problem):
    """The same inputs give the same plan to 1e-9, with fresh solvers and with one solver run twice."""
    first, second = (
        run(scenario, problem, WindowSolver(problem, SolverOptions(backend="ipopt", warm_start_duals=True)))
        for _ in range(2)
    )
    solver = WindowSolver(problem, SolverOptions(backend="ipopt", warm_start_duals=True))
    third, fourth = run(scenario, problem, solver), run(scenario, problem, solver)
    for other in (second, third, fourth):
        np.testing.assert_allclose(other.q, first.q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(other.u, first.u, rtol=0, atol=1e-9)
        for a, b in zip(first.replans, other.replans, strict=True):
            assert (a.status, a.fallback, a.iterations) == (b.status, b.fallback, b.iterations)
            np.testing.assert_allclose(a.plan_q, b.plan_q, rtol=0, atol=1e-9)
