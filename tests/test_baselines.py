"""The baselines: the nominal joint line and the full-horizon (CoMOTO-style) optimisation, on a short task."""

from dataclasses import replace

import numpy as np
import pytest

from casadi_hri.exceptions import ConfigError
from casadi_hri.sim.scenario import load_scenario
from casadi_hri.studies.baselines import FULL_HORIZON, full_horizon, full_horizon_scenario, nominal, nominal_line

SHORT_TASK_KNOTS = 8


@pytest.fixture(scope="module")
def short_scenario():
    """The built-in Panda scenario, shortened to an 8-knot task (no data needed)."""
    scenario = load_scenario("default")
    return replace(scenario, task=replace(scenario.task, task_knots=SHORT_TASK_KNOTS))


def test_nominal_line_is_even_from_start_to_target():
    q = nominal_line(np.zeros(2), np.array([1.0, -2.0]), 5)
    np.testing.assert_allclose(q[:, 0], [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(q[:, 1], [0.0, -0.5, -1.0, -1.5, -2.0])


@pytest.mark.parametrize(
    ("start", "target", "knots"),
    [(np.zeros(2), np.zeros(3), 5), (np.zeros(2), np.zeros(2), 1), (np.array([np.nan, 0.0]), np.zeros(2), 5)],
)
def test_nominal_line_rejects_bad_input(start, target, knots):
    with pytest.raises(ConfigError):
        nominal_line(start, target, knots)


def test_full_horizon_scenario_is_one_window_over_the_task(short_scenario):
    whole = full_horizon_scenario(short_scenario)
    assert whole.spec.horizon == SHORT_TASK_KNOTS - 1
    assert whole.sim.windows == 1
    assert whole.planning.replan_every == SHORT_TASK_KNOTS - 1
    assert whole.sim.target_in_last_window


def test_full_horizon_scenario_rejects_a_one_knot_task(short_scenario):
    with pytest.raises(ConfigError, match="task_knots"):
        full_horizon_scenario(replace(short_scenario, task=replace(short_scenario.task, task_knots=1)))


def test_nominal_result_is_the_line_with_pinocchio_ee(short_scenario):
    result = nominal(short_scenario)
    q = result.q
    task = short_scenario.task
    np.testing.assert_allclose(q, nominal_line(task.start, task.target, SHORT_TASK_KNOTS))
    middle = SHORT_TASK_KNOTS // 2
    ee, _ = short_scenario.robot.frame_pose(q[middle], short_scenario.robot.ee_frame)
    np.testing.assert_allclose(result.ee[middle], ee, atol=1e-10)
    assert result.replans == []
    assert result.points.shape == (SHORT_TASK_KNOTS, len(short_scenario.robot.point_frames), 3)


def test_full_horizon_reaches_the_target_within_the_limits(short_scenario):
    result = full_horizon(short_scenario)
    robot, task = short_scenario.robot, short_scenario.task
    q, u = result.q, result.u
    assert q.shape == (SHORT_TASK_KNOTS, robot.nq)
    np.testing.assert_allclose(q[0], task.start)
    np.testing.assert_allclose(q[-1], task.target, atol=1e-8)
    np.testing.assert_allclose(q[1:], q[:-1] + short_scenario.spec.dt * u, atol=1e-12)
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
    assert np.all(np.abs(u) <= robot.velocity_limit + 1e-9)
    assert [r.fallback for r in result.replans] == ["none"]  # converged (the status string is the solver's)
    assert result.settings["method"] == FULL_HORIZON
