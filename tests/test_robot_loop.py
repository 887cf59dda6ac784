"""Issue 25's first must-show: a user's own 100 Hz loop drives a kinematic plant (a double integrator with the Panda's
limits) from the planner's per-tick commands, with a person walking into the cell at 1.6 m/s and leaving again.
Measured on the plant: 0 monitor violations, 0 position, velocity or acceleration limit violations, and the goal
reached once the person has left. The default scenario's robot (Panda) and a synthetic person: no data needed."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_hri import UOLA_SKELETON, Forecast, Monitor, Planner
from casadi_hri.core.costs import orientation_error
from casadi_hri.sim.scenario import load_scenario

WALK = 1.6  # [m/s] ISO 13855 walking speed
TOL = 1e-9


def person_at(template: np.ndarray, t: float) -> np.ndarray:
    """The standing person shifted along +y: from 2.5 m away, walks in at 1.6 m/s to 0.7 m nearer than the template
    (right shoulder at y = 0.3 m, in the arm's way: it starts at y = 0.45 m), stands 1.5 s, walks out at 1.6 m/s."""
    t_in = (2.5 + 0.7) / WALK
    offset = np.interp(t, [0.0, t_in, t_in + 1.5, 2 * t_in + 1.5], [2.5, -0.7, -0.7, 2.5])
    return template + np.array([0.0, offset, 0.0])


@pytest.fixture(scope="module")
def scene():
    return load_scenario("default")


def run_user_loop(scene, seconds: float = 14.0):
    """The user's loop (under 40 lines): plan every 0.5 s, command every 10 ms, integrate the plant."""
    robot, spec, template = scene.robot, scene.spec, scene.human.truth.joints[0]
    planner = Planner(robot, UOLA_SKELETON, spec, scene.task, scene.weights, scene.loop)
    rate = planner.settings.safety.rate  # 100 Hz
    period, replan = 1.0 / rate, round(planner.settings.replan_every * spec.dt * rate)
    q, v = scene.task.start.astype(float), np.zeros(robot.nq)  # the plant's state
    log = {"q": [q], "v": [v], "a": [], "state": [], "person": [], "velocity": []}
    for tick in range(round(seconds * rate)):
        t = tick * period
        person = person_at(template, t)
        velocity = (person - person_at(template, t - period)) / period  # finite difference of the measurement
        if tick % replan == 0:  # constant-velocity forecast of the measured person
            times = t + spec.dt * np.arange(spec.knots)
            means = person[None] + (times - t)[:, None, None] * velocity[None]
            covs = np.tile(0.01 * np.eye(3), (spec.knots, len(template), 1, 1))
            planner.step(q, t, Forecast(times, means, covs))
        command = planner.command(person, velocity)
        a = (command.qd - v) / period  # the plant: a double integrator following the commanded acceleration
        q, v = q + (v + command.qd) * period / 2, v + a * period
        for key, value in zip(log, (q, v, a, command.state, person, velocity), strict=True):
            log[key].append(value)
    return planner, {key: np.array(value) for key, value in log.items()}


@pytest.fixture(scope="module")
def loop(scene):
    return run_user_loop(scene)


def test_the_plant_keeps_every_limit(scene, loop) -> None:
    robot, (_, log) = scene.robot, loop
    assert np.all(log["q"] >= robot.lower - TOL) and np.all(log["q"] <= robot.upper + TOL)
    assert np.all(np.abs(log["v"]) <= robot.velocity_limit + TOL)
    assert np.all(np.abs(log["a"]) <= robot.acceleration_limit + 1e-6)


def test_no_monitor_violation_and_the_monitor_acted(scene, loop) -> None:
    planner, log = loop
    monitor = Monitor(scene.robot, UOLA_SKELETON, planner.settings.safety)
    q, period = log["q"], monitor.period
    violations = sum(
        monitor.check(q[i], (q[i + 1] - q[i]) / period, log["person"][i], log["velocity"][i]).violation
        for i in range(len(log["state"]))
    )
    assert violations == 0
    assert {"slowed", "stopped"} & set(log["state"]), "the person never made the monitor act"


def test_the_goal_is_reached_once_the_person_left(scene, loop) -> None:
    """Held within the goal tolerances over the last second, nearly at rest (the replans still trim the pose)."""
    planner, log = loop
    for q in log["q"][-100:]:
        _, ee, rot = planner.problem.fk(q)
        assert np.linalg.norm(np.asarray(ee).ravel() - planner.goal_pos) <= planner.settings.goal_tolerance
        assert orientation_error(np.asarray(rot), planner.goal_rot) <= planner.settings.rot_tolerance
    assert np.max(np.abs(log["v"][-100:])) <= 0.01  # [rad/s]
