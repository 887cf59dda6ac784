"""The library API: Planner.step as a live loop calls it, its up-front checks and its degraded mode."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from casadi_hri import (
    ARM4,
    UOLA_SKELETON,
    ConfigError,
    Forecast,
    HumanModel,
    Monitor,
    Outcome,
    Planner,
    ProblemSpec,
    Task,
    load_robot,
)
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import WindowSolver
from casadi_hri.exceptions import LimitError
from casadi_hri.planner import planner as planner_module
from casadi_hri.planner.task import PlannerSettings
from casadi_hri.safety.limits import invariant_violations

START = np.array([0.3412, 0.3242, 0.4986, -1.7535, -0.1711, 2.0346, 1.6803])
TARGET = np.array([-0.3414, 0.3241, -0.4985, -1.7535, 0.1711, 2.0346, -0.1094])
ARM = np.array([[0.25, 1.0, 0.5], [0.3, 0.8, 0.35], [0.4, 0.6, 0.25], [0.45, 0.5, 0.22]])  # shoulder .. palm [m]
WEIGHTS = {"distance": 1.5, "nominal": 20.0, "smoothness": 0.1, "goal": 5.0}
SPEC = ProblemSpec(human_joints=ARM4.points, head=None, n_goals=1, terms=tuple(WEIGHTS))


@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


@pytest.fixture(scope="module")
def solver(robot):
    return WindowSolver(Problem(robot, SPEC))


def _forecast(t: float, points: np.ndarray = ARM, knots: int = SPEC.knots, dt: float = SPEC.dt) -> Forecast:
    times = t + dt * np.arange(knots)
    J = len(points)
    return Forecast(times, np.repeat(points[None], knots, 0), np.tile(0.01 * np.eye(3), (knots, J, 1, 1)))


def _planner(robot, solver, **kw) -> Planner:
    task = kw.pop("task", Task.between(robot, START, TARGET))
    return Planner(robot, ARM4, SPEC, task, kw.pop("weights", WEIGHTS), solver=solver, **kw)


def test_a_four_point_model_plans_with_every_step_converged(robot, solver):
    planner = _planner(robot, solver)
    q, t, executed = START.copy(), 0.0, [START.copy()]
    for _ in range(12):
        step = planner.step(q, t, _forecast(t))
        assert step.outcome is Outcome.SOLVED and step.reason == step.status == "Solve_Succeeded"
        assert step.fallback == "none" and step.success
        assert np.array_equal(step.command, step.U[0])
        assert step.times[0] == t and len(step.X) == SPEC.knots
        assert set(step.cost) == set(WEIGHTS)
        assert step.timings["total"] >= step.timings["solve"] > 0
        assert not invariant_violations(step.X, step.U, robot.lower, robot.upper, robot.velocity_limit, SPEC.dt)
        q, t = step.X[2], t + 2 * SPEC.dt  # a live loop: two knots executed, time measured
        executed.append(q)
    final = planner.problem.fk(q)[1]
    assert np.linalg.norm(np.asarray(final).ravel() - planner.goal_pos) < 0.05


def test_an_eleven_point_forecast_to_a_four_point_model_raises(robot, solver):
    planner = _planner(robot, solver)
    skeleton = np.zeros((11, 3)) + ARM[0]
    with pytest.raises(ConfigError, match="the forecast has 11 points per row but the human model 'arm4' has 4"):
        planner.step(START, 0.0, _forecast(0.0, skeleton))


def test_a_goal_set_of_another_size_raises_at_construction(robot, solver):
    three_goals = replace(ProblemSpec(), human_joints=ARM4.points, head=None, terms=tuple(WEIGHTS))
    with pytest.raises(ConfigError, match=r"the task has 1 goal\(s\) .* n_goals = 3"):
        Planner(robot, ARM4, three_goals, Task.between(robot, START, TARGET), WEIGHTS, codegen=False)


def test_spec_points_outside_the_human_model_raise(robot, solver):
    spec = ProblemSpec(n_goals=1)  # the 11 UOLA points, against the 4-point model
    with pytest.raises(ConfigError, match=r"are not points of the human model 'arm4'"):
        Planner(robot, ARM4, spec, Task.between(robot, START, TARGET), {}, codegen=False)


def test_unknown_weights_and_a_start_outside_the_limits_raise(robot, solver):
    with pytest.raises(ConfigError, match=r"unknown weight name\(s\) \['visibility'\]"):
        _planner(robot, solver, weights={**WEIGHTS, "visibility": 1.0})
    outside = START.copy()
    outside[3] = robot.lower[3] - 0.1
    with pytest.raises(LimitError, match="start joint 'panda_joint4'"):
        _planner(robot, solver, task=Task.between(robot, outside, TARGET))


def test_a_solver_of_another_structure_raises(robot, solver):
    other = ProblemSpec(horizon=4, human_joints=ARM4.points, head=None, n_goals=1, terms=tuple(WEIGHTS))
    with pytest.raises(ConfigError, match="the solver was built for"):
        Planner(robot, ARM4, other, Task.between(robot, START, TARGET), WEIGHTS, solver=solver)


def test_visibility_without_a_head_raises():
    with pytest.raises(ConfigError, match="the visibility term needs its head point"):
        ProblemSpec(human_joints=ARM4.points, head=None)


def test_unusable_forecasts_degrade_with_a_status(robot, solver):
    planner = _planner(robot, solver)
    first = planner.step(START, 0.0, _forecast(0.0))
    assert first.success
    bad = _forecast(0.5)
    bad.means[2, 1, 0] = np.nan
    step = planner.step(first.X[2], 0.5, bad)
    assert step.outcome is Outcome.PREDICTION_FAILED and step.reason == "prediction contains NaN or Inf"
    assert step.status == "prediction_failed: prediction contains NaN or Inf"
    assert step.fallback == "shifted_plan" and step.human_means is None
    np.testing.assert_allclose(step.X[:-2], first.X[2:], atol=1e-12)  # the previous plan, shifted by 2 knots
    missing = planner.step(step.X[2], 1.0, None, missing_reason="tracker lost the person")
    assert missing.outcome is Outcome.PREDICTION_FAILED and missing.reason == "tracker lost the person"
    assert missing.status == "prediction_failed: tracker lost the person"
    assert missing.fallback == "decelerate"
    for s in (step, missing):
        assert not invariant_violations(s.X, s.U, robot.lower, robot.upper, robot.velocity_limit, SPEC.dt)


class _StandIn:
    """A solver of one's own (not a WindowSolver): it passes every call on to a real one."""

    def __init__(self, solver) -> None:
        self.problem, self.options, self._solver = solver.problem, solver.options, solver

    def solve(self, *args, **kwargs):
        return self._solver.solve(*args, **kwargs)

    def cost_breakdown(self, plan, p):
        return self._solver.cost_breakdown(plan, p)


class _StraightTo(_StandIn):
    """A stand-in whose converged plan is the straight joint line to the terminal knot (into the table, if asked)."""

    def solve(self, x0, p, guess=None, duals=None, x_terminal=None):
        plan = self._solver.solve(x0, p, guess, duals)
        N, dt = self.problem.spec.horizon, self.problem.spec.dt
        U = np.tile((x_terminal - x0) / (N * dt), (N, 1))
        return replace(plan, X=np.vstack([x0, x0 + dt * np.cumsum(U, axis=0)]), U=U)


def test_a_solved_plan_the_table_filter_holds_short_of_the_target_is_truncated(robot, solver):
    """Issue 24: a converged plan whose knots would go below the table plane is held by the filter before it; the
    step says so (not "Solve_Succeeded") and how far its last knot is from the target."""
    below = START.copy()
    below[1] = 1.5  # the arm reaches down: its lowest distance point at z = -0.21 m
    planner = _planner(robot, _StraightTo(solver))
    step = planner.step(START, 0.0, _forecast(0.0), x_terminal=below)
    assert step.outcome is Outcome.TRUNCATED and step.fallback == "none"
    held = int(np.argmax(np.all(step.X == step.X[-1], axis=1)))  # the knot the rest of the plan holds
    miss = np.linalg.norm(step.X[-1] - below)
    assert 1 <= held < 5 and miss > 0.1
    assert step.status == (
        f"truncated: Solve_Succeeded; the safety filter held the plan at knot {held} of 5 (knot {held + 1} would put "
        f"a distance point below the table plane z = 0 m): its last knot is {miss:.3f} rad from the target"
    )
    planner.reset()
    reached = planner.step(START, 0.0, _forecast(0.0), x_terminal=TARGET)  # above the table: the plan as solved
    assert reached.outcome is Outcome.SOLVED and reached.status == "Solve_Succeeded"
    np.testing.assert_allclose(reached.X[-1], TARGET, atol=1e-12)


def test_a_terminal_knot_on_the_table_plane_is_never_a_plain_success(robot, solver):
    """The issue's mechanism with the real solver: a target whose lowest distance point lies 3 nm below the table
    (inside the solver's tolerance, beyond the filter's) converges, and the filter holds the last step. Whatever the
    solver does, a step whose plan misses its terminal knot does not report "Solve_Succeeded"."""
    monitor = Monitor(robot, ARM4)
    lowest = lambda j: monitor.origins(np.array([*START[:1], j, *START[2:]]))[:, 2].min()  # noqa: E731
    above, below = START[1], 1.0  # the arm's lowest point at +0.30 m and -0.05 m
    for _ in range(60):
        middle = 0.5 * (above + below)
        above, below = (middle, below) if lowest(middle) > -3e-9 else (above, middle)
    target = np.array([*START[:1], below, *START[2:]])
    step = _planner(robot, solver).step(START, 0.0, _forecast(0.0), x_terminal=target)
    miss = np.linalg.norm(step.X[-1] - target)
    assert miss > 0.1  # held before the table (converged) or decelerating (not converged)
    assert step.status != "Solve_Succeeded"
    if step.plan.success:
        assert step.outcome is Outcome.TRUNCATED and step.status.startswith("truncated: Solve_Succeeded; the safety")


def test_overflowing_precisions_are_named_with_a_window_solver_and_with_a_stand_in(robot, solver):
    """A positive-definite covariance whose inverse overflows (diag(1, 1, 1e-309)): the WindowSolver refuses the
    parameters itself and the planner then names them; a stand-in solver never sees them. Both fall back."""
    for used in (solver, _StandIn(solver)):
        planner = _planner(robot, used)
        first = planner.step(START, 0.0, _forecast(0.0))
        assert first.success
        bad = _forecast(0.5)
        bad.covs[3, 2] = np.diag([1.0, 1.0, 1e-309])
        step = planner.step(first.X[2], 0.5, bad)
        assert step.outcome is Outcome.SOLVE_FAILED
        assert step.status == "solve_failed: ParameterError: parameter 'human_precisions' contains NaN or Inf"
        assert step.fallback == "shifted_plan" and step.plan is None


def test_the_nominal_table_packs_as_the_task_line(robot, solver, monkeypatch):
    """The task's nominal line kept as a table gives the parameters the line computed per window gives, bit for
    bit, at knots before, at and beyond the task's last knot."""
    task = Task.between(robot, START, TARGET, task_knots=9)
    tabled = _planner(robot, solver, task=task)
    monkeypatch.setattr(planner_module, "NOMINAL_TABLE_KNOTS", 0)
    computed = _planner(robot, solver, task=task)
    assert tabled._nominal_table is not None and computed._nominal_table is None
    forecast = _forecast(0.0)
    for knot in (0, 1, 5, 7, 8, 9, 15, 40):
        p = tabled.pack(START, knot, forecast.means, forecast.covs)
        assert np.array_equal(p, computed.pack(START, knot, forecast.means, forecast.covs)), knot


class _Interrupted:
    """A solver stand-in whose call is interrupted by Ctrl-C inside casadi's C code (it surfaces as SystemError)."""

    def __init__(self, solver) -> None:
        self.problem, self.options = solver.problem, solver.options

    def solve(self, *args, **kwargs):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as e:
            raise SystemError("<built-in function Function_call> returned a result with an exception set") from e


def test_ctrl_c_inside_the_solver_is_not_swallowed(robot, solver):
    planner = _planner(robot, solver)
    planner.solver = _Interrupted(solver)
    with pytest.raises(KeyboardInterrupt):
        planner.step(START, 0.0, _forecast(0.0))


def test_weights_and_task_change_between_steps_without_a_new_solver(robot, solver):
    planner = _planner(robot, solver)
    planner.step(START, 0.0, _forecast(0.0))
    planner.set_weights({**WEIGHTS, "goal": 0.0, "nominal": 0.0})
    still = planner.step(START, 0.5, _forecast(0.5))
    assert still.cost["goal"] == 0.0 and still.cost["nominal"] == 0.0
    planner.set_task(Task.between(robot, TARGET, START))
    back = planner.step(TARGET, 7.0, _forecast(7.0))
    assert planner.solver is solver and back.success
    np.testing.assert_allclose(planner.goal_pos, robot.frame_pose(START, robot.ee_frame)[0], atol=1e-12)


def test_time_going_backwards_raises(robot, solver):
    planner = _planner(robot, solver)
    planner.step(START, 1.0, _forecast(1.0))
    with pytest.raises(ConfigError, match="time went backwards"):
        planner.step(START, 0.5, _forecast(0.5))


def test_a_forecast_at_other_times_is_interpolated_at_the_knots():
    times = np.array([0.0, 1.0])
    means = np.stack([np.zeros((1, 3)), np.ones((1, 3))])
    covs = np.stack([np.eye(3)[None], 3 * np.eye(3)[None]])
    got_means, got_covs = Forecast(times, means, covs).at(np.array([-1.0, 0.25, 0.5, 2.0]))
    np.testing.assert_allclose(got_means[:, 0, 0], [0.0, 0.25, 0.5, 1.0])
    np.testing.assert_allclose(got_covs[:, 0, 1, 1], [1.0, 1.5, 2.0, 3.0])


def test_forecast_and_human_model_shapes_are_checked():
    with pytest.raises(ConfigError, match=r"forecast covs = .* has shape \(3, 4, 3\); expected .*\(3, 4, 3, 3\)"):
        Forecast(np.zeros(3), np.zeros((3, 4, 3)), np.zeros((3, 4, 3)))
    with pytest.raises(ConfigError, match="has 2 points but 1 radii"):
        HumanModel("bad", ("a", "b"), (0.1,))
    with pytest.raises(ConfigError, match="has no point 'hand'"):
        HumanModel("bad", ("a", "b"), (0.1, 0.1), segments=(("a", "hand", 2, 0.1),))


def test_the_uola_preset_is_the_protocol_sphere_model():
    centres, radii = UOLA_SKELETON.spheres(np.zeros((2, 11, 3)))
    assert centres.shape == (2, 170, 3) and radii.shape == (170,)
    assert np.count_nonzero(radii == 0.20) == 20 and np.count_nonzero(radii == 0.10) == 150
    assert UOLA_SKELETON.head == "head" and ARM4.head is None


def test_the_positive_definite_check_agrees_with_eigenvalues():
    from casadi_hri.planner.forecast import positive_definite

    rng = np.random.default_rng(0)
    for _ in range(200):
        A = rng.normal(size=(3, 3))
        S = A @ A.T + rng.uniform(-1.0, 1.0) * np.eye(3)
        assert positive_definite(S[None]) == bool(np.all(np.linalg.eigvalsh(S) > 0))


def test_every_public_name_resolves_and_none_is_missing():
    import casadi_hri

    assert set(casadi_hri.__all__) == {*casadi_hri._EXPORTS, "__version__"}
    for name in casadi_hri.__all__:
        assert getattr(casadi_hri, name) is not None
    with pytest.raises(AttributeError, match="has no attribute 'Nope'"):
        casadi_hri.Nope  # noqa: B018


def test_the_terminal_phase_fixes_the_last_knot_once_the_nominal_arrives(robot, solver):
    """Run until the goal: once the task's nominal reaches the target within the window (knot + N >= task_knots - 1)
    and the target is within reach, the window's last knot is the joint target; not before, not when switched off."""
    target = START + 0.5 * (TARGET - START)  # within reach of one window at half the velocity limits
    task = Task.between(robot, START, target, task_knots=8)
    N, far = SPEC.horizon, np.array([[5.0, 5.0, 5.0]] * 4)
    early = _planner(robot, solver, task=task).step(START, 0.0, _forecast(0.0, far))
    assert not early.terminal and not np.allclose(early.X[-1], target)
    planner = _planner(robot, solver, task=task)
    planner.step(START, 0.0, _forecast(0.0, far))
    t = (task.task_knots - 1 - N) * SPEC.dt  # the first window whose nominal reaches the target
    late = planner.step(START, t, _forecast(t, far))
    assert late.terminal and np.allclose(late.X[-1], target, atol=1e-6)
    off = _planner(robot, solver, task=task, settings=PlannerSettings(terminal_phase=False))
    off.step(START, 0.0, _forecast(0.0, far))
    assert not off.step(START, t, _forecast(t, far)).terminal
    # START -> TARGET needs 0.55 of joint 7's limit over one window (> TERMINAL_REACH): out of reach, no terminal knot
    out_of_reach = Task.between(robot, START, TARGET, task_knots=2)
    assert not _planner(robot, solver, task=out_of_reach).step(START, 0.0, _forecast(0.0, far)).terminal


def test_a_retreat_moves_the_arm_away_from_the_person(robot, solver):
    """retreat=True (the monitor holds the arm in a protective stop): no terminal knot even in the terminal phase, and
    the plan increases the distance of every distance point to the person instead of heading for the goal."""
    target = START + 0.5 * (TARGET - START)
    task = Task.between(robot, START, target, task_knots=2)  # the terminal phase from the first step
    planner = _planner(robot, solver, task=task)
    points = np.asarray(planner.problem.fk(START)[0]).reshape(3, -1, order="F").T
    person = points[-2:] + np.array([0.0, 0.05, 0.0])  # the person's arm next to the arm's last two points
    person = np.vstack([person, person + 0.02])
    step = planner.step(START, 0.0, _forecast(0.0, person), retreat=True)
    assert step.success and not step.terminal

    def clearance(q: np.ndarray) -> float:
        p = np.asarray(planner.problem.fk(q)[0]).reshape(3, -1, order="F").T
        return float(np.min(np.linalg.norm(p[:, None] - person[None], axis=-1)))

    assert clearance(step.X[-1]) > clearance(START) + 0.05
    toward = _planner(robot, solver, task=task).step(START, 0.0, _forecast(0.0, person))
    assert toward.terminal and np.allclose(toward.X[-1], target, atol=1e-6)
