"""The public per-tick monitor (Monitor.check -> Verdict) for any human model, the acceleration-limited tracker and
Step.sample / Step.trajectory, the acceleration limits of a robot file, and the bounds of the monitor settings."""

from __future__ import annotations

import re
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from casadi_hri import ARM4, UOLA_SKELETON, HumanModel, Monitor, MonitorSettings, Verdict, load_robot
from casadi_hri.cli import main
from casadi_hri.core.robot import ACCELERATION_LIMIT
from casadi_hri.exceptions import ConfigError, LimitError
from casadi_hri.planner.outcome import Outcome
from casadi_hri.planner.step import Step, Tracking
from casadi_hri.planner.task import PlannerSettings
from casadi_hri.safety.monitor import NORMAL, STOPPED
from casadi_hri.safety.tracker import JointLimits, track
from casadi_hri.sim.settings import SimSettings

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def monitor(panda):
    return Monitor(panda, UOLA_SKELETON)


def _q0(robot):
    return np.clip(np.zeros(robot.nq), robot.lower, robot.upper)


def test_verdict_far_near_and_moving_away(panda, monitor) -> None:
    q = _q0(panda)
    tip = monitor.origins(q)[-1]
    qd = 0.5 * panda.velocity_limit
    far = monitor.check(q, qd, np.tile([10.0, 0.0, 1.0], (11, 1)), np.zeros((11, 3)))
    assert isinstance(far, Verdict) and (far.scale, far.state, far.violation) == (1.0, NORMAL, False)
    assert far.separation > 9.0 and far.margin > 0.0
    # a person 5 cm above the tip: inside S_p even at rest; the command toward it is stopped, rest is allowed
    person = np.tile(tip + [0.0, 0.0, 0.05], (11, 1))
    toward = monitor.origins(q + 0.01 * qd)[-1] - tip
    sign = 1.0 if toward[2] > 0 else -1.0
    near = monitor.check(q, sign * qd, person, np.zeros((11, 3)))
    assert near.state == STOPPED and near.scale == 0.0 and near.violation
    assert near.capsule[1] in panda.point_frames and near.region  # the binding pair and its region
    still = monitor.check(q, np.zeros(panda.nq), person, np.zeros((11, 3)))
    assert still.state == NORMAL and not still.violation


def test_any_human_model_with_its_regions(panda) -> None:
    """A 2-point model without segments: one sphere per point, the region declared per point; an undeclared model
    counts as the face (no contact permitted)."""
    hands = HumanModel("hands", ("left", "right"), (0.1, 0.1), regions=("hand_finger", "hand_finger"))
    plain = HumanModel("plain", ("left", "right"), (0.1, 0.1))
    q = _q0(panda)
    points = np.tile(Monitor(panda, hands).origins(q)[-1] + [0.0, 0.0, 0.3], (2, 1))
    verdicts = [Monitor(panda, m).check(q, np.zeros(panda.nq), points, np.zeros((2, 3))) for m in (hands, plain)]
    assert verdicts[0].region == "hand_finger" and verdicts[1].region == "skull_forehead"
    assert verdicts[0].part in ("left", "right")
    arm = Monitor(panda, ARM4).check(q, np.zeros(panda.nq), np.tile(points[0], (4, 1)), np.zeros((4, 3)))
    assert arm.region in ARM4.regions and "-" in arm.part
    assert Monitor(panda, UOLA_SKELETON).rule.permitted.shape == (170,)


def test_several_people(panda, monitor) -> None:
    q = _q0(panda)
    tip = monitor.origins(q)[-1]
    people = np.stack([np.tile([10.0, 0.0, 1.0], (11, 1)), np.tile(tip + [0.0, 0.0, 0.4], (11, 1))])
    verdict = monitor.check(q, np.zeros(panda.nq), people, np.zeros_like(people))
    assert verdict.person == 1 and verdict.separation < 0.3


def test_check_errors_and_lost_person(panda, monitor) -> None:
    q, zero = _q0(panda), np.zeros((11, 3))
    with pytest.raises(ConfigError, match="person_points has shape"):
        monitor.check(q, q, np.zeros((4, 3)), np.zeros((4, 3)))
    with pytest.raises(ConfigError, match="qd_command has shape"):
        monitor.check(q, q[:3], zero, zero)
    with pytest.raises(ConfigError, match="person_velocities"):
        monitor.check(q, q, zero, np.zeros((2, 11, 3)))
    lost = monitor.check(q, q, np.full((11, 3), np.nan), zero)
    assert lost.state == STOPPED and lost.scale == 0.0
    with pytest.raises(ConfigError, match="HumanModel"):
        Monitor(panda, "uola11")
    with pytest.raises(ConfigError, match="MonitorSettings"):
        Monitor(panda, UOLA_SKELETON, {"rate": 100})


def test_violates_is_the_verdicts_violation(panda, monitor) -> None:
    """Monitor.violates (the governor's look-ahead) answers check(...).violation, margin, lost person and misuse
    included."""
    rng = np.random.default_rng(4)
    q = _q0(panda)
    tip = monitor.origins(q)[-1]
    seen = set()
    for _ in range(40):
        qd = rng.normal(scale=1.0, size=panda.nq)
        person = tip + rng.normal(scale=0.3, size=(11, 3))
        velocity = rng.normal(scale=0.5, size=(11, 3))
        margin = float(rng.uniform(0.0, 0.1))
        expected = monitor.check(q, qd, person, velocity, margin).violation
        assert monitor.violates(q, qd, person, velocity, margin) is expected
        seen.add(expected)
    assert seen == {True, False}
    assert monitor.violates(q, q, np.full((11, 3), np.nan), np.zeros((11, 3)))
    with pytest.raises(ConfigError, match="person_velocities"):
        monitor.violates(q, q, np.zeros((11, 3)), np.zeros((2, 11, 3)))


def test_region_declarations_are_checked() -> None:
    with pytest.raises(ConfigError, match="unknown body region"):
        HumanModel("x", ("a",), (0.1,), regions=("knee",))
    with pytest.raises(ConfigError, match="1 points but 2 regions"):
        HumanModel("x", ("a",), (0.1,), regions=("chest", "chest"))
    assert len(UOLA_SKELETON.sphere_regions()) == len(UOLA_SKELETON.parts()) == 170


def test_stop_time_uses_the_acceleration_limits(panda, monitor) -> None:
    qd = np.zeros(panda.nq)
    qd[1] = 1.5
    assert monitor.stop_time(qd) == pytest.approx(1.5 / panda.acceleration_limit[1])


# --- the tracker --------------------------------------------------------------------------------------------------
LIMITS = JointLimits(np.array([-1.0]), np.array([1.0]), np.array([2.0]), np.array([10.0]))


def test_tracker_keeps_every_limit_against_a_reference_beyond_them() -> None:
    """A reference running through the upper limit at twice the velocity limit: the tracker stops at the limit."""
    q, v, dt = np.array([0.0]), np.array([0.0]), 0.01
    qs, vs, accs = [], [], []
    for i in range(200):
        q, v, a = track(q, v, np.array([4.0 * (i + 1) * dt]), np.array([4.0]), LIMITS, dt)
        qs.append(q[0]), vs.append(v[0]), accs.append(a[0])
    assert max(qs) <= 1.0 + 1e-12 and max(qs) > 0.99
    assert max(np.abs(vs)) <= 2.0 + 1e-12 and max(np.abs(accs)) <= 10.0 + 1e-9


def test_tracker_is_exact_on_the_path_where_no_limit_binds() -> None:
    q, v = np.array([0.1]), np.array([0.5])
    q_new, v_new, _ = track(q, v, np.array([0.105]), np.array([0.5]), LIMITS, 0.01)
    assert q_new[0] == pytest.approx(0.105, abs=1e-15) and v_new[0] == pytest.approx(0.5)


def test_tracker_brakes_along_its_direction() -> None:
    limits = JointLimits(-np.ones(2) * np.inf, np.ones(2) * np.inf, np.ones(2) * 3, np.array([10.0, 5.0]))
    v = np.array([1.0, 1.0])
    _, v_new, _ = track(np.zeros(2), v, np.zeros(2), np.zeros(2), limits, 0.01, brake=True)
    np.testing.assert_allclose(v_new, [0.95, 0.95])  # the slower joint sets the shared deceleration


def test_joint_limits_errors() -> None:
    with pytest.raises(ConfigError, match="acceleration limits"):
        JointLimits(np.zeros(1), np.ones(1), np.ones(1), np.zeros(1))


def _step(panda, X, velocity=None):
    N, dt = len(X) - 1, 0.25
    limits = JointLimits(panda.lower, panda.upper, panda.velocity_limit, panda.acceleration_limit)
    v0 = np.zeros(panda.nq) if velocity is None else velocity
    U = np.diff(X, axis=0) / dt
    return Step(
        time=1.0,
        times=1.0 + dt * np.arange(N + 1),
        X=X,
        U=U,
        command=U[0],
        outcome=Outcome.SOLVED,
        reason="Solve_Succeeded",
        fallback="none",
        iterations=1,
        timings={},
        tracking=Tracking(limits, 100.0, v0),
    )


def test_step_sample_and_trajectory(panda) -> None:
    mid = 0.5 * (panda.lower + panda.upper)
    X = mid + np.outer([0, 1, 2, 2, 2, 2], 0.25 * 0.8 * panda.velocity_limit)  # rest -> 0.8 v_max -> rest at once
    step = _step(panda, X)
    q, qd, qdd = step.sample(1.0)
    np.testing.assert_allclose(q, X[0])
    np.testing.assert_allclose(qd, qdd * 0.01)  # the first tick's velocity, one acceleration step from rest
    traj = step.trajectory(100.0)
    assert traj.positions.shape == (126, panda.nq) and traj.time_from_start[-1] == pytest.approx(1.25)
    assert np.all(np.abs(traj.accelerations) <= panda.acceleration_limit + 1e-9)
    assert np.all(np.abs(traj.velocities) <= panda.velocity_limit + 1e-9)
    jumps = np.abs(np.diff(traj.velocities, axis=0))
    assert np.all(jumps <= panda.acceleration_limit * 0.01 + 1e-9)  # no jump beyond a_max in one control step
    mid = step.sample(1.013)  # inside a tick: the tick's velocity
    q_a, qd_a, _ = step.sample(1.01)
    np.testing.assert_allclose(mid[0], q_a + qd_a * 0.003)
    assert np.max(np.abs(step.sample(2.25)[0] - X[-1])) < 0.05  # it follows the plan


def test_step_sample_errors(panda) -> None:
    step = _step(panda, np.tile(_q0(panda), (6, 1)))
    for bad in (0.5, 2.5, float("nan"), "1.0"):
        with pytest.raises(ConfigError, match="outside the step's horizon"):
            step.sample(bad)
    with pytest.raises(ConfigError, match="rate"):
        step.trajectory(0.0)
    with pytest.raises(ConfigError, match="tracking"):
        replace(step, tracking=None).sample(1.0)


# --- the acceleration limits of a robot file ----------------------------------------------------------------------
def test_acceleration_limits_from_the_toml(panda, tmp_path) -> None:
    assert panda.acceleration_limit.tolist() == [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
    assert np.all(load_robot("ur5").acceleration_limit == ACCELERATION_LIMIT)
    text = (ROOT / "models/robots/ur5.toml").read_text()
    bad = tmp_path / "ur5.toml"
    errors = [("[1.0]", "has 1 values"), ("[0, 1, 1, 1, 1, 1]", "finite values > 0"), ('"x"', "list")]
    errors += [(f"[{v}, 1, 1, 1, 1, 1]", "finite values > 0") for v in ("nan", "inf", "-1")]
    errors += [("[true, 1, 1, 1, 1, 1]", "a list of numbers")]
    for value, match in errors:
        bad.write_text(text + f"acceleration_limit = {value}\n")
        with pytest.raises(ConfigError, match=match):
            load_robot(bad)


def test_shipped_robot_path_from_any_folder(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert load_robot("models/robots/ur5.toml").name == "ur5"


def test_readme_example_runs_from_any_folder(tmp_path) -> None:
    section = (ROOT / "README.md").read_text().split("## Use it from Python", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert len(done.stdout.splitlines()) == 20


# --- bounds of the monitor and loop settings (casadi_hri/limits.py) ------------------------------------------------
@pytest.mark.parametrize(
    ("key", "value", "limit"),
    [
        ("rate", 1e9, "MAX_CONTROL_RATE"),
        ("rate", 0.5, "MIN_CONTROL_RATE"),
        ("reaction_time", 1e200, "MAX_REACTION_TIME"),
        ("max_deceleration", 1e-9, "MIN_DECELERATION"),
        ("human_speed", 1e6, "MAX_HUMAN_SPEED"),
        ("intrusion", 1e6, "MAX_MONITOR_DISTANCE"),
        ("robot_mass", 1e9, "MAX_ROBOT_MASS"),
    ],
)
def test_monitor_settings_are_bounded(key, value, limit) -> None:
    with pytest.raises(ConfigError, match=limit):
        MonitorSettings(**{key: value})


@pytest.mark.parametrize(
    ("key", "value", "limit"),
    [
        ("goal_tolerance", 1e9, "MAX_GOAL_TOLERANCE"),
        ("stop_knots", 10**6, "MAX_STOP_KNOTS"),
        ("rest_tolerance", 1e9, "MAX_REST_TOLERANCE"),
    ],
)
def test_loop_settings_are_bounded(key, value, limit) -> None:
    settings = PlannerSettings if key == "stop_knots" else SimSettings
    with pytest.raises((ConfigError, LimitError), match=limit):
        settings(**{key: value})


def test_no_root_of_a_negative_at_the_largest_settings() -> None:
    settings = MonitorSettings(reaction_time=10.0, max_deceleration=0.01, human_speed=10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        allowed = settings.allowed_speed(np.array([-1.0, 0.5, 1e3]), np.array([10.0, 0.0, 10.0]))
    assert np.isnan(allowed[0]) and np.all(np.isfinite(allowed[1:])) and allowed[2] > 0


@pytest.mark.parametrize(("key", "value"), [("rate", "1e9"), ("reaction_time", "1e200")])
def test_cli_refuses_huge_monitor_settings(tmp_path, capsys, key, value) -> None:
    scenario = tmp_path / "s.toml"
    text = (ROOT / "models/scenarios/default.toml").read_text()
    scenario.write_text(text + f"\n[monitor]\n{key} = {value}\n")
    try:
        status = main(["run", "--scenario", str(scenario)])
    except SystemExit as exit_:
        status = exit_.code
    _, err = capsys.readouterr()
    assert status == 2 and len(err.strip().splitlines()) == 1 and "limits.py" in err
