"""The ROS 2 node: its logic without ROS (inputs checked like sensor data, hold and decelerate, the monitor on every
command), its parameters, and ``casadi-hri ros2`` end to end in a private network namespace.

The end-to-end test runs only when ``CASADI_HRI_ROS2_PYTHON`` names the python of a venv with ``.[ros2]`` (``.ci/run``
makes one): ``unshare -n`` with loopback only, the node and :mod:`casadi_hri.ros2.player` (a recorded UOLA scene on
/human/points, a kinematic robot integrated from /casadi_hri/command). It checks the goal, 0 monitor violations
recomputed from the robot's trace and the true person, and reports the message-to-command latency.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from casadi_hri.cli import main
from casadi_hri.core.kinematics import forward_kinematics, positions
from casadi_hri.exceptions import ConfigError
from casadi_hri.interpolation import interp_rows
from casadi_hri.metrics.safety import monitor_metrics
from casadi_hri.ros2.control import Controller, InputSettings
from casadi_hri.ros2.parameters import NodeParameters, build_controller, node_scenario
from casadi_hri.safety.monitor import NORMAL, STOPPED
from casadi_hri.safety.tick import Monitor

ROOT = Path(__file__).resolve().parents[1]
ROS2_PYTHON = os.environ.get("CASADI_HRI_ROS2_PYTHON", "")
SCENE = "uola-6012"  # a scene whose person slows the arm, then leaves (results/monitor_table.md)
# The node in the background of `sh -c`: a non-interactive shell starts it with SIGINT ignored; restore Ctrl-C.
NODE = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    'from casadi_hri.cli import main; sys.exit(main(["ros2", *sys.argv[1:]]))'
)
MAX_AGE = 0.2  # [s] the inputs' max_age: a shared, loaded CI machine delivers messages up to ~0.15 s late


@pytest.fixture(scope="module")
def built() -> tuple[Controller, object]:
    controller, scenario, _ = build_controller(NodeParameters())
    return controller, scenario


@pytest.fixture
def controller(built) -> Controller:
    """A fresh controller on the module's planner (compiled once)."""
    c, _ = built
    c.planner.reset()
    return Controller(c.planner, c.monitor, c.predictor, c.settings)


FAR = np.array([[5.0, 5.0, 1.0 + 0.05 * j] for j in range(11)])  # a person 7 m away, standing still
PERIOD = 0.01


def _run(c: Controller, t0: float, ticks: int, person=FAR, joint_states: bool = True, points: bool = True) -> list:
    """Ticks at 100 Hz from t0, a step every 50; the robot follows the commands exactly (returns the commands)."""
    commands = []
    for i in range(ticks):
        t = t0 + i * PERIOD
        q = c.governor.q if c._plan is not None else c.planner.task.start
        if joint_states:
            assert c.joint_state(t, t, c.robot.joint_names, q) == ""
        if points:
            assert c.points(t, t, "base", person) == ""
        if i % 50 == 0:
            c.replan(t)
        commands.append(c.tick(t))
    return commands


def test_the_arm_waits_for_both_inputs_then_moves_within_its_limits(controller: Controller) -> None:
    c = controller
    first = c.tick(0.0)
    assert first.position is None and first.status == "waiting: no joint_state yet" and first.state == STOPPED
    assert c.replan(0.0) is None
    start = c.planner.task.start
    assert c.joint_state(0.0, 0.0, c.robot.joint_names, start) == ""
    assert c.status(0.0) == "waiting: no points yet"
    held = c.tick(0.0)
    np.testing.assert_array_equal(held.position, start)
    commands = _run(c, 0.01, 150)
    robot = c.robot
    speeds = np.array([start * 0, *(cmd.velocity for cmd in commands)])
    assert np.all(np.abs(speeds) <= robot.velocity_limit + 1e-9)
    assert np.all(np.abs(np.diff(speeds, axis=0)) <= robot.acceleration_limit * PERIOD + 1e-9)
    path = np.array([cmd.position for cmd in commands])
    assert np.all(path >= robot.lower - 1e-9) and np.all(path <= robot.upper + 1e-9)
    assert commands[-1].state == NORMAL and commands[-1].scale == 1.0 and commands[-1].status == ""
    assert np.linalg.norm(path[-1] - start) > 0.1


@pytest.mark.parametrize("missing", ["joint_states", "points"])
def test_inputs_that_stop_arriving_decelerate_the_arm_to_a_hold(controller: Controller, missing: str) -> None:
    c = controller
    _run(c, 0.0, 100)
    flags = {"joint_states": missing != "joint_states", "points": missing != "points"}
    commands = _run(c, 1.0, 60, **flags)
    kind = "joint_state" if missing == "joint_states" else "points"
    age = int(c.settings.max_age / PERIOD)
    assert commands[age - 2].status == "" and commands[age + 2].status.startswith(f"stale_{kind}")
    speeds = np.array([np.max(np.abs(cmd.velocity)) for cmd in commands])
    assert np.all(np.diff(speeds[age:]) <= 1e-12)  # brakes, never speeds up
    assert all(cmd.scale == 0.0 for cmd in commands[age + 2 :])
    assert np.all(speeds[-10:] == 0.0) and commands[-1].state == STOPPED
    if missing == "joint_states":
        assert c.replan(1.6) is None  # no step without a fresh joint state: the held plan goes on
    resumed = _run(c, 1.6, 40)
    assert resumed[-1].status == "" and resumed[-1].scale == 1.0


def test_the_joint_states_velocities_reach_the_planner(controller: Controller, monkeypatch) -> None:
    """A joint state's velocities, in the robot's joint order, are the step's v_measured; without any, None."""
    c, seen = controller, []
    step = c.planner.step
    monkeypatch.setattr(c.planner, "step", lambda *a, **kw: seen.append(kw["v_measured"]) or step(*a, **kw))
    names, q = list(reversed(c.robot.joint_names)), c.planner.task.start
    assert c.points(0.0, 0.0, "base", FAR) == ""
    assert c.joint_state(0.0, 0.0, names, q[::-1], np.arange(7.0)[::-1] * 0.01) == ""
    c.replan(0.0)
    assert c.joint_state(0.5, 0.5, names, q[::-1]) == "" and c.points(0.5, 0.5, "base", FAR) == ""
    c.replan(0.5)
    np.testing.assert_array_equal(seen[0], np.arange(7.0) * 0.01)
    assert seen[1] is None


def test_a_step_plans_from_the_joint_state_extrapolated_to_now(controller: Controller, monkeypatch) -> None:
    """A joint state stamped 0.05 s ago is moved on by 0.05 s at its own velocities, else at the commanded ones."""
    c, seen = controller, []
    step = c.planner.step
    monkeypatch.setattr(c.planner, "step", lambda q, *a, **kw: seen.append(q.copy()) or step(q, *a, **kw))
    q, v = c.planner.task.start, np.linspace(-0.2, 0.2, 7)
    assert c.points(0.05, 0.05, "base", FAR) == "" and c.joint_state(0.05, 0.0, c.robot.joint_names, q, v) == ""
    c.replan(0.05)
    np.testing.assert_allclose(seen[0], q + 0.05 * v, rtol=0, atol=1e-15)
    c.tick(0.05)
    commanded = c.governor.v.copy()
    assert np.max(np.abs(commanded)) > 0 and c.joint_state(0.55, 0.5, c.robot.joint_names, q) == ""
    assert c.points(0.55, 0.55, "base", FAR) == ""
    c.replan(0.55)
    np.testing.assert_allclose(seen[1], q + 0.05 * commanded, rtol=0, atol=1e-15)


def test_once_a_plan_ends_at_the_target_the_arm_holds_the_goal(controller: Controller) -> None:
    """No new window from the goal (it would leave the goal and come back): no steps, the arm at rest on it."""
    c = controller
    commands = _run(c, 0.0, 1200)
    target = c.planner.task.target
    held = next(i for i, cmd in enumerate(commands) if np.max(np.abs(cmd.position - target)) < 1e-9)
    assert held < 900, "the goal was not reached within 9 s"
    after = np.array([cmd.position for cmd in commands[held + 100 :]])
    np.testing.assert_allclose(after, np.tile(target, (len(after), 1)), rtol=0, atol=1e-9)
    assert all(np.max(np.abs(cmd.velocity)) < 1e-9 for cmd in commands[held + 100 :])
    assert c.replan(12.0) is None


@pytest.mark.parametrize(
    ("message", "status"),
    [
        ({"names": ["a", "b"]}, "invalid_joint_state: 2 names, 7 positions"),
        ({"names": [f"j{i}" for i in range(7)]}, "invalid_joint_state: no joint(s)"),
        ({"names": [], "positions": np.zeros(6)}, "invalid_joint_state: 6 unnamed positions, 7 joints"),
        ({"positions": np.full(7, math.nan)}, "invalid_joint_state: positions or velocities not finite"),
        ({"velocities": np.full(7, math.inf)}, "invalid_joint_state: positions or velocities not finite"),
        ({"velocities": np.zeros(3)}, "invalid_joint_state: 3 velocities, 7 positions"),
        ({"stamp": 6.01}, "invalid_joint_state: stamped +5.000 s from now"),
        ({"stamp": 0.01}, "late_joint_state: stamped 1.000 s ago"),
        ({"stamp": 0.995}, "late_joint_state: stamped 0.005 s before the previous one"),
    ],
)
def test_a_malformed_or_late_joint_state_is_refused_and_the_arm_decelerates(controller, message, status) -> None:
    c = controller
    _run(c, 0.0, 101)  # the last joint state is stamped 1.0 s
    names = message.get("names", c.robot.joint_names)
    positions, velocities = message.get("positions", c.governor.q), message.get("velocities", ())
    problem = c.joint_state(1.01, message.get("stamp", 1.01), names, positions, velocities)
    assert problem.startswith(status), problem
    assert c.points(1.01, 1.01, "base", FAR) == ""
    for i in range(1, 40):
        command = c.tick(1.0 + i * PERIOD)
        assert command.status == problem
    assert command.scale == 0.0 and np.all(command.velocity == 0.0)
    assert c.replan(1.4) is None


@pytest.mark.parametrize(
    ("points", "frame", "status"),
    [
        (FAR[:4], "base", "invalid_points: 4 points, human model 'uola11' has 11"),
        (np.full((11, 3), math.nan), "base", "invalid_points: positions not finite"),
        (FAR, "camera", "invalid_points: frame 'camera', expected 'base'"),
    ],
)
def test_malformed_points_are_refused_and_the_arm_decelerates(controller, points, frame, status) -> None:
    c = controller
    _run(c, 0.0, 100)
    assert c.points(1.0, 1.0, frame, points) == status
    assert c.joint_state(1.0, 1.0, c.robot.joint_names, c.governor.q) == ""
    assert c.status(1.0) == status
    commands = [c.tick(1.0 + i * PERIOD) for i in range(40)]
    speeds = [np.max(np.abs(cmd.velocity)) for cmd in commands]
    assert commands[-1].scale == 0.0 and speeds[-1] == 0.0 and np.all(np.diff(speeds) <= 1e-12)
    assert c.points(1.4, 1.4, "base", FAR) == "" and c.joint_state(1.4, 1.4, c.robot.joint_names, c.governor.q) == ""
    assert c.status(1.4) == ""  # a good message clears it


def test_a_person_walking_into_the_arm_stops_it_and_no_command_violates_the_rule(controller) -> None:
    c = controller
    commands = _run(c, 0.0, 50)
    before, tip = (c.monitor.origins(q)[-1] for q in (commands[-2].position, c.governor.q))
    ahead = (tip - before) / np.linalg.norm(tip - before)  # where the hand is going
    body = tip + 1.0 * ahead + np.linspace(-0.3, 0.3, 11)[:, None] * np.array([0.0, 0.0, 1.0])
    velocity = np.tile(-1.0 * ahead, (11, 1))  # walking at the hand at 1 m/s
    states = []
    assert c.points(0.495, 0.495, "base", body - 0.005 * velocity) == ""  # measured walking already
    for i in range(100):  # it appears 1 m ahead of the hand: time to brake at the acceleration limits
        t = 0.5 + i * PERIOD
        person = body + (t - 0.5) * velocity
        assert c.joint_state(t, t, c.robot.joint_names, c.governor.q) == "" and c.points(t, t, "base", person) == ""
        if i % 50 == 0:
            c.replan(t)
        q0 = c.governor.q
        command = c.tick(t)
        assert not c.monitor.check(q0, (command.position - q0) / PERIOD, person, velocity).violation
        states.append(command.state)
    assert states[0] == NORMAL and "slowed" in states and STOPPED in states


def test_the_predictor_failing_degrades_to_the_planner_fallback(controller, monkeypatch) -> None:
    from casadi_hri.exceptions import PredictorError

    c = controller
    _run(c, 0.0, 60)

    def fail(*args):
        raise PredictorError("the predictor failed")

    monkeypatch.setattr(c.predictor, "predict", fail)
    step = c.replan(0.6)
    assert step.status == "prediction_failed: the predictor failed" and step.fallback != "none"


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"predictor": "lstm"}, "parameter predictor = 'lstm'"),
        ({"solver": "osqp"}, "parameter solver = 'osqp'"),
        ({"control_rate": -1.0}, "parameter control_rate = -1.0"),
        ({"duration": "10"}, "parameter duration = '10'; expected a float"),
        ({"max_age": 0.0}, "max_age = 0.0; expected a finite number > 0"),
        ({"weights": "distance=-1"}, "parameter weights: 'distance=-1'"),
        ({"weights": "smoothness"}, "parameter weights: 'smoothness'"),
        ({"replan_period": 5.0}, "parameter replan_period = 5.0 s; the plan covers 1.25 s"),
    ],
)
def test_bad_parameters_are_one_clear_error(values, message) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        params = NodeParameters(**values)
        params.input_settings()
        params.weight_values()
        build_controller(replace(params, codegen=False))


def test_the_node_scenario_plans_until_the_goal_with_the_monitor_on() -> None:
    scenario = node_scenario(NodeParameters(control_rate=50.0, weights="distance=2"))
    assert scenario.sim.windows is None and scenario.planning.monitor and scenario.planning.safety.rate == 50.0
    assert scenario.weights["distance"] == 2.0
    assert scenario.planning.safety.human_uncertainty == pytest.approx(0.02 + 1.6 * InputSettings().max_age)
    assert InputSettings().frame == NodeParameters().frame


def test_without_the_ros2_wheels_the_command_says_which_extra(capsys) -> None:
    if importlib.util.find_spec("rclpy") is not None:
        pytest.skip("rclpy is importable here")
    assert main(["ros2", "--ros-args", "-p", "duration:=1.0"]) == 2
    assert "pip install 'casadi_hri[ros2]'" in capsys.readouterr().err


def test_another_missing_module_is_not_blamed_on_the_ros2_wheels(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "casadi_hri.ros2.node", None)  # its import fails: not a ROS module
    with pytest.raises(ModuleNotFoundError):
        main(["ros2"])


# --- end to end, in a private network namespace ------------------------------------------------------------------
def _violations(trace: dict, scenario) -> dict:
    """The monitor metrics of the robot's trace against the true person, recomputed here."""
    period = trace["period"]
    q = np.vstack([trace["q0"], trace["q"]])
    scene = scenario.human.truth
    times = trace["scene_start"] + np.asarray(trace["stamps"]) - trace["begin"]
    now = interp_rows(times, scene.times, scene.joints)
    before = interp_rows(times - period, scene.times, scene.joints)
    fk = forward_kinematics(scenario.robot)
    origins, _ = positions(fk, q)
    monitor = Monitor(scenario.robot, scenario.human_model, scenario.planning.safety, fk)
    states = [NORMAL] * len(times)
    return monitor_metrics(origins, now, (now - before) / period, states, period, monitor.rule, scenario.human_model)


@pytest.mark.skipif(not ROS2_PYTHON, reason="set CASADI_HRI_ROS2_PYTHON to the python of a venv with .[ros2]")
def test_the_node_drives_a_robot_to_the_goal_through_a_recorded_scene(data_dir: Path, tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    params = (
        f"-p scenario:={SCENE} -p data_dir:={data_dir} -p max_age:={MAX_AGE} -p duration:=300.0 "
        f"-p summary:={tmp_path / 'node.json'}"
    )
    script = (
        "ip link set lo up && "
        f"{ROS2_PYTHON} -c '{NODE}' --ros-args {params} > {tmp_path / 'node.log'} 2>&1 & node=$!; "
        f"{ROS2_PYTHON} -m casadi_hri.ros2.player --scenario {SCENE} --data-dir {data_dir} "
        f"--out {tmp_path / 'trace.json'} --timeout 90 --wait 400 > {tmp_path / 'player.log'} 2>&1; player=$?; "
        'kill -INT $node; wait $node; node_status=$?; echo "player $player node $node_status"'
    )
    done = subprocess.run(["unshare", "-n", "sh", "-c", script], env=env, capture_output=True, text=True, timeout=600)
    logs = "\n".join((tmp_path / name).read_text()[-3000:] for name in ("node.log", "player.log"))
    assert done.stdout.strip() == "player 0 node 130", done.stdout + done.stderr + logs
    trace = json.loads((tmp_path / "trace.json").read_text())
    summary = json.loads((tmp_path / "node.json").read_text())
    scenario = node_scenario(NodeParameters(scenario=SCENE, data_dir=str(data_dir)))
    position, rotation = trace["goal_error"]
    metrics = _violations(trace, scenario)
    latency = summary["latency_ms"]
    transport = 1e3 * np.asarray(trace["transport"])
    states = [state for _, state, _ in trace["monitor"]]
    print(
        f"ros2 end to end ({SCENE}): {len(trace['q'])} commands, EE {1e3 * position:.1f} mm / {rotation:.3f} rad "
        f"from the goal, {metrics['violations']} violations, min separation {metrics['min_separation_control']:.3f} m, "
        f"monitor states {dict(Counter(states))}; /joint_states -> command latency "
        f"median {latency['median']:.2f} ms, p99 {latency['p99']:.2f} ms ({summary['latency_samples']} samples); "
        f"command transport median {np.median(transport):.2f} ms, p99 {np.percentile(transport, 99):.2f} ms"
    )
    assert position <= scenario.sim.goal_tolerance and rotation <= scenario.sim.rot_tolerance, logs
    assert metrics["violations"] == 0
    assert summary["counts"]["plans"] > 5 and summary["counts"]["commands"] >= len(trace["q"])  # it ran on after
