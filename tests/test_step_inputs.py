"""Planner.step's inputs checked like sensor data: every bad input gets its outcome (or, for misuse, a ConfigError
that leaves the planner as it was), and the next command still satisfies the safety invariant."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from casadi_hri import ARM4, ConfigError, Forecast, Planner, Task, load_robot
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import WindowSolver
from casadi_hri.planner.held_plan import HeldPlan
from casadi_hri.planner.outcome import Outcome
from casadi_hri.planner.task import PlannerSettings
from casadi_hri.safety.limits import invariant_violations
from tests.test_planner_api import SPEC, START, TARGET, WEIGHTS, _forecast

DT = SPEC.dt
BUDGET = 1.0  # [s] a step's time budget (SolverOptions.max_wall_time); the solves here take milliseconds


@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


@pytest.fixture(scope="module")
def solver(robot):
    return WindowSolver(Problem(robot, SPEC))


def _planner(robot, solver, **settings) -> Planner:
    return Planner(robot, ARM4, SPEC, Task.between(robot, START, TARGET), WEIGHTS, PlannerSettings(**settings), solver)


def _safe(robot, step) -> None:
    assert not invariant_violations(step.X, step.U, robot.lower, robot.upper, robot.velocity_limit, DT)


def _next_is_safe(robot, planner: Planner, step, t: float) -> None:
    """The next step, with good inputs two knots later, solves and emits a plan within the limits."""
    later = planner.step(step.X[2], t + 2 * DT, _forecast(t + 2 * DT))
    assert later.outcome is Outcome.SOLVED and later.status == "Solve_Succeeded" and later.success
    _safe(robot, later)


def _started(robot, solver, **settings):
    planner = _planner(robot, solver, **settings)
    first = planner.step(START, 0.0, _forecast(0.0))
    assert first.outcome is Outcome.SOLVED
    return planner, first


@pytest.mark.parametrize("age", [2.0, -5.0])  # made 2 s before t, or stamped 5 s after it
def test_a_stale_or_future_forecast_is_not_used(robot, solver, age):
    planner, first = _started(robot, solver)
    step = planner.step(first.X[2], 0.5, _forecast(0.5 - age))
    assert step.outcome is Outcome.STALE_FORECAST and step.status.startswith("stale_forecast: the forecast starts at")
    assert "forecast_age 0.5 s" in step.reason and step.fallback == "shifted_plan" and step.human_means is None
    np.testing.assert_allclose(step.X[:-2], first.X[2:], atol=1e-12)  # the held plan, shifted
    _safe(robot, step)
    _next_is_safe(robot, planner, step, 0.5)


def test_the_forecast_age_is_a_setting(robot, solver):
    planner, first = _started(robot, solver, forecast_age=3.0)
    assert planner.step(first.X[2], 0.5, _forecast(-1.5)).outcome is Outcome.SOLVED  # 2 s old, within 3 s
    assert _planner(robot, solver).step(START, 0.5, _forecast(0.3)).outcome is Outcome.SOLVED  # 0.2 s old: fresh


def test_a_state_jump_replans_from_the_measured_state_with_a_limited_first_command(robot, solver):
    planner, first = _started(robot, solver, jump_acceleration=0.4)  # the first command within 0.1 rad/s of the last
    jumped = first.X[2].copy()
    jumped[3] += 0.2  # a joint the plan hardly moves: 0.2 rad off its path
    step = planner.step(jumped, 0.5, _forecast(0.5))
    assert step.outcome is Outcome.STATE_JUMP
    assert step.status.startswith("state_jump: q_measured is 0.191 rad from the held plan's path")
    assert step.fallback == "none" and step.plan.status == "Solve_Succeeded" and not step.terminal
    np.testing.assert_array_equal(step.X[0], jumped)  # replanned from the measured state
    assert np.max(np.abs(step.U[0] - first.U[1])) <= 0.4 * DT + 1e-12  # first.U[1]: the last command executed
    assert np.max(np.abs(step.plan.U[0] - first.U[1])) > 0.4 * DT  # the limit acted
    _safe(robot, step)
    _next_is_safe(robot, planner, step, 0.5)


def test_an_arm_held_back_on_its_path_is_no_jump(robot, solver):
    """Slowed or stopped by the monitor, the arm is behind the plan but on its path: not a state jump."""
    planner, first = _started(robot, solver, jump_tolerance=0.01)
    behind = 0.5 * (first.X[0] + first.X[1])  # two knots executed, the arm half-way through the first
    assert np.linalg.norm(behind - first.X[2]) > 0.01
    step = planner.step(behind, 0.5, _forecast(0.5), executed=2)
    assert step.outcome is Outcome.SOLVED
    _safe(robot, step)


@pytest.mark.parametrize("value", [np.nan, np.inf, -1e4])
def test_an_invalid_measurement_decelerates_on_the_held_plan(robot, solver, value):
    planner, first = _started(robot, solver)
    q = first.X[2].copy()
    q[4] = value
    start = time.perf_counter()
    step = planner.step(q, 0.5, _forecast(0.5))
    assert time.perf_counter() - start < BUDGET
    assert step.outcome is Outcome.INVALID_MEASUREMENT and step.plan is None and step.iterations == -1
    assert step.status.startswith("invalid_measurement: q_measured joint 'panda_joint5' = ")
    assert step.fallback == "decelerate"
    np.testing.assert_array_equal(step.X[0], first.X[2])  # the state the held plan implies
    np.testing.assert_allclose(step.U[0], 0.5 * first.U[2], atol=1e-12)  # along the plan, ramped down (stop_knots 2)
    assert not np.any(step.U[1:])
    _safe(robot, step)
    _next_is_safe(robot, planner, step, 0.5)


def test_an_invalid_first_measurement_holds_at_the_task_start(robot, solver):
    planner = _planner(robot, solver)
    step = planner.step(np.full(robot.nq, np.nan), 0.0, _forecast(0.0))
    assert step.outcome is Outcome.INVALID_MEASUREMENT
    np.testing.assert_array_equal(step.X, np.tile(START, (SPEC.knots, 1)))
    _safe(robot, step)
    _next_is_safe(robot, planner, step, 0.0)


def test_a_state_outside_the_limits_says_so_and_plans_from_it_clamped(robot, solver):
    planner, first = _started(robot, solver)
    q = first.X[2].copy()
    q[3] = robot.lower[3] - 1.0
    step = planner.step(q, 0.5, _forecast(0.5))
    assert step.outcome is Outcome.OUTSIDE_LIMITS and step.fallback == "none"
    assert step.status.startswith("outside_limits: q_measured joint 'panda_joint4' = ")
    assert "is 1 below its lower limit" in step.reason and "then" not in step.reason
    assert step.X[0][3] == robot.lower[3]
    _safe(robot, step)
    _next_is_safe(robot, planner, step, 0.5)


def test_a_measurement_note_keeps_a_later_failure_in_its_reason(robot, solver):
    planner, first = _started(robot, solver)
    q = first.X[2].copy()
    q[3], q[5] = robot.upper[3] + 0.5, robot.lower[5] - 0.1
    step = planner.step(q, 0.5, None, missing_reason="tracker lost the person")
    assert step.outcome is Outcome.OUTSIDE_LIMITS and step.fallback == "shifted_plan"
    assert "'panda_joint4' = 0.4302 is 0.5 above its upper limit -0.0698 (and 1 more joint(s))" in step.reason
    assert step.reason.endswith("; then prediction_failed: tracker lost the person")
    _safe(robot, step)


def test_clock_jitter_is_accepted_up_to_the_tolerance(robot, solver):
    planner, first = _started(robot, solver)
    step = planner.step(first.X[2], 0.5, _forecast(0.5))
    jittered = planner.step(step.X[0], 0.5 - 0.9e-3, _forecast(0.5 - 0.9e-3))  # 0.9 ms back: 0 knots executed
    assert jittered.outcome is Outcome.SOLVED
    _safe(robot, jittered)
    with pytest.raises(ConfigError, match=r"time went backwards: .* \(clock_tolerance 0.001 s\)"):
        planner.step(step.X[0], 0.5 - 2e-3, _forecast(0.5))
    loose = _planner(robot, solver, clock_tolerance=0.01)
    loose.step(START, 1.0, _forecast(1.0))
    assert loose.step(START, 1.0 - 5e-3, _forecast(1.0 - 5e-3)).outcome is Outcome.SOLVED


def test_a_backwards_time_with_executed_is_rejected_and_changes_nothing(robot, solver):
    planner, first = _started(robot, solver)
    with pytest.raises(ConfigError, match="time went backwards"):
        planner.step(first.X[2], -0.5, _forecast(-0.5), executed=2)
    _next_is_safe(robot, planner, first, 0.0)


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"t": np.nan}, r"t must be a finite time \[s\], got nan"),
        ({"t": np.inf}, r"t must be a finite time \[s\], got inf"),
        ({"t": "0.5"}, r"t must be a finite time \[s\], got '0.5'"),
        ({"t": 10**400}, r"t must be a finite time \[s\], got 1000"),
        ({"q_measured": [10**400] * 7}, r"q_measured must be 7 numbers \[rad\], got \[1000"),
        ({"t": 10**5000}, r"t must be a finite time \[s\], got <int too large to show>"),
        ({"executed": np.nan}, r"executed must be None or an integer >= 0 \(knots\), got nan"),
        ({"executed": -1}, r"executed must be None or an integer >= 0 \(knots\), got -1"),
        ({"executed": 2.0}, r"executed must be None or an integer >= 0 \(knots\), got 2.0"),
        ({"q_measured": ["a"] * 7}, r"q_measured must be 7 numbers \[rad\], got \['a'"),
        ({"q_measured": np.zeros(7, complex)}, r"q_measured must be 7 numbers \[rad\], got array\(\[0\.\+0\.j"),
        ({"q_measured": np.zeros(6)}, r"q_measured has shape \(6,\); robot 'panda' has 7 joints"),
        (
            {"forecast": {"times": [0.0]}},
            r"forecast must be a casadi_hri.Forecast, None or a sequence of them \(one per person\), got dict",
        ),
        ({"x_terminal": np.zeros(3)}, r"x_terminal has shape \(3,\); robot 'panda' has 7 joints"),
        ({"x_terminal": TARGET + np.nan}, r"x_terminal joint 'panda_joint1' = nan must be within its limits"),
        ({"x_terminal": TARGET + 4.0 * np.eye(7)[0]}, r"x_terminal joint 'panda_joint1' = 3.6586 must be within"),
        ({"retreat": "yes"}, r"missing_reason must be a str and retreat a bool, got 'no forecast', 'yes'"),
    ],
)
def test_misuse_is_a_config_error_that_leaves_the_planner_as_it_was(robot, solver, arguments, message):
    planner, first = _started(robot, solver)
    given = {"q_measured": first.X[2], "t": 0.5, "forecast": _forecast(0.5), **arguments}
    start = time.perf_counter()
    with pytest.raises(ConfigError, match=message):
        planner.step(given.pop("q_measured"), given.pop("t"), given.pop("forecast"), **given)
    assert time.perf_counter() - start < BUDGET
    _next_is_safe(robot, planner, first, 0.0)


def test_a_one_row_forecast_is_a_clear_error(robot, solver):
    planner, first = _started(robot, solver)
    with pytest.raises(ConfigError, match="row"):  # (Forecast itself may refuse it)
        planner.step(first.X[2], 0.5, Forecast(np.full(1, 0.5), _forecast(0.5).means[:1], _forecast(0.5).covs[:1]))
    _next_is_safe(robot, planner, first, 0.0)


def test_forecast_times_that_do_not_increase_are_refused_before_the_step_changes_anything(robot, solver):
    planner, first = _started(robot, solver)
    backwards = _forecast(0.5)
    backwards.times[:] = backwards.times[::-1]
    with pytest.raises(ConfigError, match="forecast times must increase"):
        planner.step(first.X[2], 0.5, backwards)
    _next_is_safe(robot, planner, first, 0.0)


HANG_BOUND = 300.0  # [s] the subprocess below builds an interpreted solver; a step that never returns fails here


def test_values_of_1e160_return_within_the_budget():
    """A measured q or a terminal state of 1e160 kept fatrop running for ever (and deaf to Ctrl-C): the step refuses
    or degrades at once, and the solver refuses such a state itself. In a subprocess, so that a hang fails."""
    code = f"""
import time, numpy as np
from casadi_hri import ConfigError, Outcome, Planner, Task, load_robot, ARM4
from tests.test_planner_api import SPEC, START, TARGET, WEIGHTS, _forecast
robot = load_robot("panda")
planner = Planner(robot, ARM4, SPEC, Task.between(robot, START, TARGET), WEIGHTS, codegen=False)
first = planner.step(START, 0.0, _forecast(0.0))
huge = first.X[2].copy()
huge[2] = 1e160
start = time.perf_counter()
step = planner.step(huge, 0.5, _forecast(0.5))
assert time.perf_counter() - start < {BUDGET} and step.outcome is Outcome.INVALID_MEASUREMENT, step.status
start = time.perf_counter()
try:
    planner.step(step.X[2], 1.0, _forecast(1.0), x_terminal=TARGET + 1e160 * np.eye(7)[2])
    raise AssertionError("x_terminal of 1e160 accepted")
except ConfigError as e:
    assert "x_terminal joint 'panda_joint3' = 1e+160 must be within" in str(e), e
assert time.perf_counter() - start < {BUDGET}
p = planner.pack(START, 0, _forecast(0.0).means, _forecast(0.0).covs)
for q, x_terminal in ((huge, None), (START, huge)):
    start = time.perf_counter()
    plan = planner.solver.solve(q, p, x_terminal=x_terminal)
    assert time.perf_counter() - start < {BUDGET}
    assert plan.status == "invalid_input: state or initial guess beyond +-1e+12" and not plan.success, plan.status
print("ok")
"""
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=HANG_BOUND, check=False, cwd=root
    )
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_new_settings_are_checked():
    for name in ("forecast_age", "clock_tolerance", "jump_tolerance", "jump_acceleration"):
        for bad in (0.0, -1.0, np.nan, True, "1"):
            with pytest.raises(ConfigError, match=f"{name} must be a finite number > 0"):
                PlannerSettings(**{name: bad})


def test_outcomes_make_the_status_strings_of_the_result_files():
    assert Outcome.SOLVED.status("Solve_Succeeded") == "Solve_Succeeded"
    assert Outcome.NOT_CONVERGED.status("fatrop_return_code_1") == "fatrop_return_code_1"
    assert Outcome.PREDICTION_FAILED.status("no forecast") == "prediction_failed: no forecast"
    assert Outcome.SOLVE_FAILED.status("RuntimeError: x") == "solve_failed: RuntimeError: x"


def test_the_held_plan_shifts_and_is_replaced():
    held = HeldPlan(nq=2, horizon=3)
    assert held.empty and held.guess() is None and held.state is None and held.path_distance(np.zeros(2)) == np.inf
    X = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    U = np.array([[4.0, 0.0], [4.0, 1.0], [4.0, 2.0]])
    held.replace(X, U, solved=3, duals=None)
    held.shift(2)
    np.testing.assert_array_equal(held.state, X[2])
    np.testing.assert_array_equal(held.last_command, U[1])
    np.testing.assert_array_equal(held.pending, U[2:])
    guess_X, guess_U = held.guess()
    np.testing.assert_array_equal(guess_X, [X[2], X[3], X[3], X[3]])  # held at its last state
    np.testing.assert_array_equal(guess_U, [U[2], [0.0, 0.0], [0.0, 0.0]])
    assert held.solved_knots == 1
    np.testing.assert_allclose(held.fallback(stop_knots=2), [U[2], 0.5 * U[2], [0.0, 0.0]])
    assert held.path_distance(np.array([2.5, 0.3])) == pytest.approx(0.3)
    limited, changed = held.limit_first(np.array([[0.0, 0.0], [9.0, 9.0], [9.0, 9.0]]), change=1.0)
    np.testing.assert_array_equal(limited, [[3.0, 0.0], [9.0, 9.0], [9.0, 9.0]])  # within 1 of the last, U[1]
    assert changed and not held.limit_first(limited, change=1.0)[1]
    held.shift(5)  # beyond its end: at the end
    np.testing.assert_array_equal(held.state, X[3])
    assert not len(held.pending) and held.solved_knots == 0
    still = HeldPlan(nq=2, horizon=3)
    still.replace(np.zeros((4, 2)), np.zeros((3, 2)), solved=3, duals=None)  # held still: segments of length 0
    assert still.path_distance(np.array([0.3, 0.4])) == pytest.approx(0.5)
    X[0] = 9.0  # the held plan is a copy
    held.replace(X, U, solved=0, duals=None)
    assert held.state[0] == 9.0 and held.solved_knots == 0
