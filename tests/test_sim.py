"""The simulated loop: the safety filter, the scenarios, the default and paper runs, results on disk."""

from __future__ import annotations

import json

import numpy as np
import pytest

from casadi_hri.core.robot import load_robot
from casadi_hri.exceptions import ConfigError, LimitError
from casadi_hri.planner.step import decelerate
from casadi_hri.safety.limits import enforce_limits
from casadi_hri.sim.result import load_result
from casadi_hri.sim.scenario import known_scenarios, load_scenario, run_scenario

PAPER_WEIGHTS = {"legibility": 2.0, "visibility": 1.5, "distance": 1.5, "nominal": 20.0, "smoothness": 0.1, "goal": 1.5}


@pytest.fixture(scope="module")
def default_run():
    return run_scenario(load_scenario("default"))


# --- safety filter ------------------------------------------------------------------------------------------------
def test_enforce_limits_clips_velocity_and_position():
    lower, upper, vmax = np.array([-1.0, -np.inf]), np.array([1.0, np.inf]), np.array([2.0, 1.0])
    U = np.array([[10.0, -5.0], [10.0, np.nan], [-0.5, 0.5]])
    X, Uc = enforce_limits(np.array([0.5, 0.0]), U, lower, upper, vmax, dt=0.25)
    assert np.all(np.abs(Uc) <= vmax + 1e-12)
    assert np.all(X[:, 0] <= 1.0 + 1e-12) and np.all(X[:, 0] >= -1.0 - 1e-12)
    np.testing.assert_allclose(X[1:], X[:-1] + 0.25 * Uc, atol=1e-12)
    np.testing.assert_allclose(Uc[0], [2.0, -1.0])  # 0.5 + 0.25 * 2 = 1.0 reaches the limit exactly
    np.testing.assert_allclose(Uc[1], [0.0, 0.0])  # at the limit, NaN -> 0
    np.testing.assert_allclose(Uc[2], [-0.5, 0.5])


def test_enforce_limits_keeps_a_plan_that_overshoots_by_the_solver_tolerance():
    """Ipopt's solutions touch a limit within its bound tolerance (~2e-8 rad on the paper scenes): the knots are
    clipped onto the limit and the velocities follow, changing by the overshoot over dt."""
    lower, upper, vmax, dt = np.array([-1.0, -1.0]), np.array([1.0, 1.0]), np.array([3.0, 3.0]), 0.25
    U = np.array([[2.0 + 8e-8, 0.4], [0.0, 0.4], [-1.0, 0.4]])  # knots 1 and 2 end 2e-8 above the limit of joint 0
    X, Uc = enforce_limits(np.array([0.5, 0.0]), U, lower, upper, vmax, dt)
    assert np.all(X <= upper) and np.all(X >= lower) and np.all(np.abs(Uc) <= vmax)
    np.testing.assert_allclose(X[1:], X[:-1] + dt * Uc, atol=1e-15)
    assert X[1, 0] == 1.0 and X[2, 0] == 1.0
    assert X[3, 0] == pytest.approx(0.75 + 2e-8, abs=1e-15)  # the plan's own knot (the loop would give 0.75)
    np.testing.assert_allclose(Uc, U, atol=1e-7)


def test_decelerate_ramps_to_zero():
    v = np.array([1.0, -2.0])
    np.testing.assert_allclose(decelerate(v, 4, 2), [[0.5, -1.0], [0, 0], [0, 0], [0, 0]])


# --- scenarios ----------------------------------------------------------------------------------------------------
def test_known_scenarios_and_errors(tmp_path):
    assert {"default", "paper-120", "paper-669"} <= set(known_scenarios())
    with pytest.raises(ConfigError, match="unknown scenario 'nope'; known: default"):
        load_scenario("nope")
    with pytest.raises(ConfigError, match="unknown paper scenario 'paper-1'"):
        load_scenario("paper-1")
    with pytest.raises(ConfigError, match="--data-dir"):
        load_scenario("paper-120")
    assert load_scenario("default", robot="kinova").robot.name == "kinova"  # the default task is EE poses (IK)
    joints_only = tmp_path / "joints_only.toml"  # the default scenario without its EE poses: only per-robot joints
    text = (load_scenario.__globals__["SCENARIOS_DIR"] / "default.toml").read_text()
    joints_only.write_text(text.replace("start_position = ", "# ").replace("goal_position = ", "# "))
    with pytest.raises(ConfigError, match="no task for robot 'kinova'.*per-robot tasks for"):
        load_scenario(str(joints_only), robot="kinova")
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario]\nrobot = 'panda'\ncolour = 'red'\n")
    with pytest.raises(ConfigError, match=r"unknown key 'colour' in \[scenario\]"):
        load_scenario(str(bad))
    bad.write_text("[scenario\n")
    with pytest.raises(ConfigError, match="malformed TOML"):
        load_scenario(str(bad))
    with pytest.raises(ConfigError, match=r"unknown weight name\(s\) \['speed'\]"):
        load_scenario("default", weights={"speed": 1.0})


def test_start_outside_limits_is_refused_unless_clamped(tmp_path):
    text = (load_scenario.__globals__["SCENARIOS_DIR"] / "default.toml").read_text()
    text = text.replace("start = [0.3412,", "start = [3.5,")
    path = tmp_path / "outside.toml"
    path.write_text(text)
    with pytest.raises(LimitError, match=r"panda_joint1.*2\.89.*--clamp-start"):
        load_scenario(str(path))
    scenario = load_scenario(str(path), clamp_start=True)
    assert scenario.task.start[0] == pytest.approx(scenario.robot.upper[0])


# --- the default run end to end -----------------------------------------------------------------------------------
def test_default_run_reaches_goal_within_limits(default_run):
    robot = load_robot("panda")
    q, u = default_run.q, default_run.u
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
    assert np.all(np.abs(u) <= robot.velocity_limit + 1e-9)
    np.testing.assert_allclose(q[1:], q[:-1] + 0.25 * u, atol=1e-9)
    assert default_run.metrics["final_position_error"] <= 0.01
    assert default_run.metrics["final_orientation_error"] <= 0.05
    assert all(r.fallback == "none" for r in default_run.replans)


def test_human_awareness_is_measurable():
    """With the paper weights the arm keeps farther from the person than with the human-aware terms off."""
    aware = run_scenario(load_scenario("default", weights=PAPER_WEIGHTS))
    blind = run_scenario(
        load_scenario("default", weights={**PAPER_WEIGHTS, "distance": 0.0, "visibility": 0.0, "legibility": 0.0})
    )
    assert blind.metrics["min_point_distance"] < 0.2
    assert aware.metrics["min_point_distance"] > blind.metrics["min_point_distance"] + 0.05


def test_result_json_round_trip(default_run, tmp_path):
    path = tmp_path / "run.json"
    default_run.save(path)
    data = json.loads(path.read_text())
    assert data["schema"] == "casadi_hri.result/1"
    for key in ("times", "q", "u", "ee", "replans", "settings", "task", "metrics", "human_truth"):
        assert key in data
    record = data["replans"][0]
    assert {"latency", "status", "fallback", "cost", "human_means", "predictor"} <= set(record)
    assert set(record["cost"]) == set(PAPER_WEIGHTS)
    loaded = load_result(path)
    np.testing.assert_array_equal(loaded.q, default_run.q)


def test_paper_120_runs_eight_windows_and_reaches_target(data_dir):
    result = run_scenario(load_scenario("paper-120", data_dir))
    assert len(result.replans) == 8
    assert len(result.q) == 20
    assert result.metrics["final_position_error"] <= 0.02
    robot = load_robot("iiwa14", data_dir)
    q = result.q
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)


@pytest.mark.parametrize("kind", ["recorded", "cv", "zero", "gmr"])
def test_uola_scene_runs_online_with_each_predictor(data_dir, tmp_path, kind):
    """uola-120 replans against a fresh forecast each window; the result records the predictor of every window."""
    from dataclasses import replace

    from casadi_hri.human.prediction import make_predictor
    from casadi_hri.human.prediction.base import TrainingSettings

    scenario = load_scenario("uola-120", data_dir, predictor="recorded")
    if kind != "recorded":  # a small model keeps the test fast; `casadi-hri train-predictor` fits the full one
        tiny = TrainingSettings(max_files=20, max_samples=800, n_components=3)
        predictor = make_predictor(kind, data_dir, settings=tiny, cache_dir=tmp_path)
        scenario = replace(scenario, human=replace(scenario.human, predictor=predictor))
    result = run_scenario(scenario)
    assert len(result.replans) == 8
    assert {r.predictor for r in result.replans} == {kind}
    assert result.times[0] == pytest.approx(scenario.human.start_time)
    robot = scenario.robot
    q = result.q
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)


def test_nominal_warm_start_runs_within_limits():
    from dataclasses import replace

    from casadi_hri.planner.task import PlannerSettings

    with pytest.raises(ConfigError, match=r"warm_start must be one of \['shifted', 'nominal'\]"):
        PlannerSettings(warm_start="previous")
    scenario = load_scenario("default")
    scenario = replace(
        scenario, planning=replace(scenario.planning, warm_start="nominal"), sim=replace(scenario.sim, windows=4)
    )
    result = run_scenario(scenario)
    robot = scenario.robot
    q, u = result.q, result.u
    assert len(result.replans) == 4 and all(r.fallback == "none" for r in result.replans)
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
    assert np.all(np.abs(u) <= robot.velocity_limit + 1e-9)


def test_family_source_needs_a_member_name(data_dir, tmp_path):
    text = (load_scenario.__globals__["SCENARIOS_DIR"] / "uola.toml").read_text()
    scenario_dir = tmp_path / "s"
    scenario_dir.mkdir()
    with pytest.raises(ConfigError, match="needs a scenario name uola-N"):
        path = scenario_dir / "u.toml"
        path.write_text(text)
        load_scenario(str(path), data_dir)


def test_absent_planner_keys_take_the_dataclass_defaults(tmp_path):
    """The [planner] table names fields of ProblemSpec, PlannerSettings and SimSettings; a key left out takes the
    dataclass's own default (one source of truth), except z_floor: absent means no floor; and body_spheres, a bool
    that fills ProblemSpec.body_spheres from the human model (tests/test_body_spheres.py)."""
    from dataclasses import fields

    from casadi_hri.core.problem import ProblemSpec
    from casadi_hri.planner.task import PlannerSettings
    from casadi_hri.sim.scenario import SCENARIOS_DIR
    from casadi_hri.sim.scenario_file import PLANNER_KEYS, SCHEMA, SIM_KEYS, SPEC_KEYS
    from casadi_hri.sim.settings import SimSettings

    assert set(SPEC_KEYS) | set(PLANNER_KEYS) | set(SIM_KEYS) | {"z_floor", "body_spheres"} == set(SCHEMA["planner"])
    assert set(SPEC_KEYS) <= {f.name for f in fields(ProblemSpec)}
    assert set(PLANNER_KEYS) <= {f.name for f in fields(PlannerSettings)}
    assert set(SIM_KEYS) <= {f.name for f in fields(SimSettings)}
    text = (SCENARIOS_DIR / "default.toml").read_text()
    planner = text.index("[planner]")
    bare = tmp_path / "bare.toml"
    bare.write_text(text[:planner] + "[planner]\n\n" + text[text.index("[weights]") :])
    scenario = load_scenario(str(bare))
    assert scenario.spec.z_floor is None
    for name in SPEC_KEYS:
        assert getattr(scenario.spec, name) == getattr(ProblemSpec(), name), name
    for name in PLANNER_KEYS:
        assert getattr(scenario.planning, name) == getattr(PlannerSettings(), name), name
    for name in SIM_KEYS:
        assert getattr(scenario.sim, name) == getattr(SimSettings(), name), name
    given = load_scenario("default")
    assert (given.spec.dt, given.sim.time_limit, given.spec.z_floor) == (0.25, 10.0, 0.0)
    assert isinstance(given.sim.time_limit, float)
    assert load_scenario("default", monitor=False).planning.monitor is False


# --- planners kept between runs -----------------------------------------------------------------------------------
def test_a_planner_reused_across_runs_plans_as_a_fresh_one():
    """One planner, run after run with other weights and an interrupted run in between (as the evaluation's and the
    tuning's caches reuse it), plans every run exactly as a fresh planner does, free and terminal windows alike
    (each pattern of fixed bounds keeps its own solver memory): the same knots, iterations and statuses."""
    from dataclasses import replace

    from casadi_hri.sim.planners import make_planner
    from casadi_hri.sim.scenario import with_weights

    base = load_scenario("default")
    scenario = replace(base, sim=replace(base.sim, windows=4, target_in_last_window=True))
    fresh = run_scenario(scenario)
    assert np.allclose(fresh.replans[-1].plan_q[-1], scenario.task.target)  # the last window is terminal
    planner = make_planner(scenario, codegen=False)
    first = run_scenario(scenario, planner)
    run_scenario(with_weights(scenario, {"distance": 0.0, "nominal": 1.0}), planner)
    run_scenario(replace(scenario, sim=replace(scenario.sim, windows=1)), planner)  # a terminal window only
    again = run_scenario(scenario, planner)
    for run in (first, again):
        np.testing.assert_array_equal(run.q, fresh.q)
        np.testing.assert_array_equal(run.u, fresh.u)
        assert [r.iterations for r in run.replans] == [r.iterations for r in fresh.replans]
        assert [r.status for r in run.replans] == [r.status for r in fresh.replans]


def test_a_planner_built_for_another_scenario_is_refused():
    from dataclasses import replace

    from casadi_hri.sim.planners import make_planner

    scenario = load_scenario("default")
    planner = make_planner(scenario, codegen=False)
    lower = scenario.robot.lower.copy()
    lower[0] += 0.01
    other_limits = replace(scenario, robot=replace(scenario.robot, lower=lower))
    with pytest.raises(ConfigError, match="the planner was built for robot 'panda'.*needs robot 'panda'"):
        run_scenario(other_limits, planner)
    with pytest.raises(ConfigError, match="the planner was built for"):
        run_scenario(replace(scenario, planning=replace(scenario.planning, warm_start="nominal")), planner)


def test_a_fixed_window_count_has_no_terminal_phase():
    """The simulator, not the planner, knows the window count: a scenario's planner of a fixed-window run has its
    terminal phase off, and a loop of a fixed window count refuses a planner whose terminal phase is on."""
    from dataclasses import replace

    from casadi_hri.sim.loop import RecedingHorizon
    from casadi_hri.sim.planners import make_planner, planner_settings

    scenario = load_scenario("default")
    assert planner_settings(scenario).terminal_phase
    fixed = replace(scenario, sim=replace(scenario.sim, windows=3))
    assert not planner_settings(fixed).terminal_phase and fixed.planning.terminal_phase
    planner = make_planner(scenario, codegen=False)
    with pytest.raises(ConfigError, match="a run of 3 windows has its own last window"):
        RecedingHorizon(planner, fixed.human, fixed.sim)


@pytest.mark.parametrize(
    ("settings", "kwargs", "message"),
    [
        ("planner", {"replan_every": 0}, "replan_every must be an integer >= 1, got 0"),
        ("planner", {"stop_knots": 1.5}, "stop_knots must be an integer >= 1, got 1.5"),
        ("planner", {"nominal": "line"}, r"nominal must be one of \['task', 'window'\], got 'line'"),
        ("sim", {"windows": 0}, "windows must be an integer >= 1 or absent, got 0"),
        ("sim", {"goal_tolerance": -1.0}, "goal_tolerance must be a finite number >= 0, got -1.0"),
        ("sim", {"rest_tolerance": float("nan")}, "rest_tolerance must be a finite number >= 0, got nan"),
        ("sim", {"time_limit": 0.0}, "time_limit must be > 0 s, got 0.0"),
    ],
)
def test_settings_name_the_bad_value(settings, kwargs, message):
    from casadi_hri.planner.task import PlannerSettings
    from casadi_hri.sim.settings import SimSettings

    with pytest.raises(ConfigError, match=message):
        (PlannerSettings if settings == "planner" else SimSettings)(**kwargs)
    if settings == "planner":
        with pytest.raises(ConfigError, match=r"replan_every \(3\) must be <= the horizon \(2\)"):
            PlannerSettings(replan_every=3).check_horizon(2)


def test_a_planner_is_not_shared_across_base_poses_or_acceleration_limits() -> None:
    """planner_key covers every robot field the planner's solver and filter are built from."""
    from dataclasses import replace

    from casadi_hri.sim.planners import planner_key

    scenario = load_scenario("default")
    robot = scenario.robot
    moved = np.eye(4)
    moved[0, 3] = 0.1
    slower = robot.acceleration_limit / 2
    keys = {
        planner_key(scenario),
        planner_key(replace(scenario, robot=replace(robot, base_pose=moved))),
        planner_key(replace(scenario, robot=replace(robot, acceleration_limit=slower))),
    }
    assert len(keys) == 3


def test_a_planner_is_not_shared_across_the_spec_fields_out_of_its_repr() -> None:
    """The SSM rows, the acceleration rows, K and the body spheres shape the solver but are out of repr(spec)."""
    from dataclasses import replace

    from casadi_hri.sim.planners import planner_key

    scenario = load_scenario("default")
    chance = replace(scenario.spec, separation=True)
    specs = [
        chance,
        replace(chance, ssm=True),
        replace(chance, acceleration_limits=True),
        replace(chance, separation_spheres=3),
        replace(chance, body_spheres=((0, 1, 0.5, 0.1),)),
    ]
    assert len({planner_key(replace(scenario, spec=spec)) for spec in specs}) == len(specs)
