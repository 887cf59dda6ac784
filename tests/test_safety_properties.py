"""Property test (hypothesis) of the safety invariant at every control step of the simulated loop.

Random human motions (a palm thrust at 2 m/s straight at the arm, a person walking into the cell, a person drifting
at a random velocity), random tasks, and solver failures injected at random windows: at every 100 Hz control step
the executed motion stays within the joint limits, no distance point goes below the table, and no step is inside
the protective separation distance faster than the permitted speed (the monitor's invariant, recomputed from the
executed positions by the metric). Small problem (Panda, N = 3, interpreted Ipopt, 1.5 s runs, few examples).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from casadi_hri.core.kinematics import positions
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.human.model import UOLA_SKELETON
from casadi_hri.human.motion import HumanMotion, complete_skeleton
from casadi_hri.planner.planner import Planner
from casadi_hri.planner.task import PlannerSettings, Task
from casadi_hri.safety.limits import invariant_violations
from casadi_hri.sim.loop import HumanSource, RecedingHorizon
from casadi_hri.sim.settings import SimSettings

EXAMPLES = 8
RATE = 100.0  # [Hz]
DURATION = 1.5  # [s] of task time per example
READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])  # Panda "ready" pose [rad]
COMMON = {"deadline": None, "database": None, "suppress_health_check": [HealthCheck.function_scoped_fixture]}


class FlakySolver:
    """The window solver, failing (raising as a broken compiled library does) at the windows in ``failing``."""

    def __init__(self, solver: WindowSolver, failing: set[int]) -> None:
        self.solver, self.failing, self.calls = solver, failing, 0
        self.problem, self.options = solver.problem, solver.options

    def solve(self, *args, **kwargs):
        self.calls += 1
        if self.calls - 1 in self.failing:
            raise RuntimeError("injected solver failure")
        return self.solver.solve(*args, **kwargs)

    def cost_breakdown(self, plan, p):
        return self.solver.cost_breakdown(plan, p)


class HeldPredictor:
    """Forecasts the last observation, held, with a 5 cm isotropic standard deviation."""

    name = "held"

    def predict(self, history_times, history_joints, query_times):
        k = len(query_times)
        return np.repeat(history_joints[-1:], k, axis=0), np.broadcast_to(0.05**2 * np.eye(3), (k, 11, 3, 3)).copy()


def _motion(kind: str, ee: np.ndarray, rng: np.random.Generator) -> HumanMotion:
    """A 100 Hz skeleton motion over the run, in the robot base frame."""
    times = np.arange(0.0, DURATION + 0.5, 1.0 / RATE)
    direction = np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a), 0.0])
    if kind == "thrust":  # the arm stands 0.9 m from the EE and the palm thrusts at it at 2 m/s from t0
        shoulder = ee + 0.9 * direction + np.array([0.0, 0.0, 0.2])
        t0 = rng.uniform(0.0, 0.8)
        rest = np.array([shoulder, shoulder - [0, 0, 0.3], shoulder - [0, 0, 0.55], shoulder - [0, 0, 0.65]])
        toward = (ee - rest[3]) / np.linalg.norm(ee - rest[3])
        travel = np.minimum(2.0 * np.clip(times - t0, 0.0, None), np.linalg.norm(ee - rest[3]))
        arm = rest[None] + np.array([0, 0.5, 0.85, 1.0])[None, :, None] * travel[:, None, None] * toward
    else:
        speed = {"walk": rng.uniform(1.0, 1.6), "drift": rng.uniform(0.0, 1.0)}[kind]
        start = 2.5 * direction + np.array([0.0, 0.0, 1.4]) if kind == "walk" else rng.uniform(-1, 1, 3) + [0, 0, 1]
        heading = -direction if kind == "walk" else rng.normal(size=3) * [1, 1, 0.2]
        heading /= max(np.linalg.norm(heading), 1e-9)
        shoulder = start[None] + speed * times[:, None] * heading[None]
        arm = shoulder[:, None, :] - np.array([[0, 0, 0], [0, 0, 0.3], [0, 0, 0.55], [0, 0, 0.65]])[None]
    return HumanMotion(times=times, joints=complete_skeleton(arm))


@pytest.fixture(scope="module")
def window_solver() -> WindowSolver:
    problem = Problem(load_robot("panda"), ProblemSpec(horizon=3, n_goals=2, z_floor=0.0))
    return WindowSolver(problem, SolverOptions(max_iter=40))


@settings(max_examples=EXAMPLES, **COMMON)
@given(
    kind=st.sampled_from(["thrust", "walk", "drift"]),
    offset=st.lists(st.floats(-0.4, 0.4), min_size=14, max_size=14),
    failing=st.sets(st.integers(0, 3), max_size=3),
    seed=st.integers(0, 2**16),
)
def test_safety_invariant_at_every_control_step(window_solver, kind, offset, failing, seed):
    problem = window_solver.problem
    robot = problem.robot
    start = robot.clamp(READY + np.asarray(offset[:7]))
    target = robot.clamp(READY + np.asarray(offset[7:]))
    origins, ee = positions(problem.fk, np.vstack([start, target]))
    assume(np.min(origins[:, :, 2]) > 0.0)  # the task starts and ends above the table
    rng = np.random.default_rng(seed)
    goal = ee[1]
    task = Task(start, target, goal, goal[None, :] + [0.0, 0.3, 0.0], goal, 6)
    human = HumanSource(truth=_motion(kind, ee[0], rng), predictor=HeldPredictor())
    weights = {"goal": 10.0, "smoothness": 0.1, "nominal": 1.0, "distance": 0.1}
    solver = FlakySolver(window_solver, failing)
    planner = Planner(robot, UOLA_SKELETON, problem.spec, task, weights, PlannerSettings(replan_every=2), solver)
    loop = RecedingHorizon(planner, human, SimSettings(time_limit=DURATION))
    result = loop.run()
    metrics = loop.safety_metrics(result)
    dt, dtc = problem.spec.dt, 1.0 / RATE
    limits = (robot.lower, robot.upper, robot.velocity_limit)
    assert invariant_violations(result.q, np.reshape(result.u, (-1, robot.nq)), *limits, dt) == []
    q = np.asarray(result.monitor["q"])
    assert invariant_violations(q, np.diff(q, axis=0) / dtc, *limits, dtc, tol=1e-7) == []
    v = np.vstack([np.zeros((1, robot.nq)), np.diff(q, axis=0) / dtc])  # at rest before the first tick
    assert np.all(np.abs(np.diff(v, axis=0)) / dtc <= robot.acceleration_limit * (1 + 1e-9))  # every plan, any path
    points, _ = positions(problem.fk, q)
    assert np.min(points[:, :, 2]) >= -1e-9
    assert metrics["violations"] == 0
    if failing & set(range(len(result.replans))):  # a failure was injected into a window that ran
        assert any(r.status.startswith("solve_failed") for r in result.replans)
    assert len(result.monitor["state"]) == len(q) == round(RATE * (result.times[-1] - result.times[0])) + 1
    assert set(result.monitor["state"]) <= {"normal", "slowed", "stopped"}


def test_thrust_violates_without_the_monitor_and_stops_with_it(window_solver):
    """The property is not vacuous: the same palm thrust, with the monitor off, approaches faster than permitted
    inside S_p; with it on, the arm makes a protective stop and no step violates."""
    problem = window_solver.problem
    start, target = READY, problem.robot.clamp(READY + 0.4)
    _, ee = positions(problem.fk, np.vstack([start, target]))
    task = Task(start, target, ee[1], ee[1][None, :] + [0.0, 0.3, 0.0], ee[1], 6)
    out = {}
    for monitor in (False, True):
        human = HumanSource(truth=_motion("thrust", ee[0], np.random.default_rng(1)), predictor=HeldPredictor())
        weights, solver = {"goal": 10.0, "smoothness": 0.1}, FlakySolver(window_solver, {1})
        settings = PlannerSettings(monitor=monitor)
        planner = Planner(problem.robot, UOLA_SKELETON, problem.spec, task, weights, settings, solver)
        loop = RecedingHorizon(planner, human, SimSettings(time_limit=DURATION))
        out[monitor] = loop.safety_metrics(loop.run())
    assert out[False]["violations"] > 0 and out[False]["stop_time"] == 0.0
    assert out[True]["violations"] == 0 and out[True]["stops"] >= 1 and out[True]["stop_time"] > 0.0
