"""The speed-and-separation rule in the NLP (``ProblemSpec.ssm``, core/ssm.py): against the monitor's own S_p and
violation test, its derivatives, compiled against interpreted, a window that slows for a person, and its wiring."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from casadi_hri.core import codegen, nlp_functions
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.core.screening import SCREEN_SOLVES, SphereScreen
from casadi_hri.core.separation import SLACK_UNIT, SeparationSettings, pair_margins, required_distances
from casadi_hri.core.solver import SolverOptions, WindowSolver, problem_nlpsol_options
from casadi_hri.core.ssm import (
    PERMITTED_RAMP,
    SPEED_EPS,
    SPHERE_ROWS,
    SSM_VALUES,
    STOP_BETA,
    allowance,
    point_motion,
    ssm_pairs,
    stop_time,
)
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import ARM4, UOLA_SKELETON
from casadi_hri.planner.people import People
from casadi_hri.planner.ssm import point_permitted_speeds, separation_values, ssm_vector
from casadi_hri.planner.task import PlannerSettings
from casadi_hri.safety.monitor import MonitorSettings, SeparationRule, permitted_speed
from casadi_hri.safety.tick import Monitor

RNG = np.random.default_rng(24)
ROBOT = load_robot("ur5")
SPEC = ProblemSpec(horizon=4, human_joints=("right_wrist", "head"), n_goals=2, z_floor=-1.0, ssm=True)
ROWS = UOLA_SKELETON.rows(SPEC.human_joints)
RADII = np.array(UOLA_SKELETON.radii)[ROWS]
REGIONS = ("lower_arm_wrist", "skull_forehead")  # the monitor's regions of the two points in the tests
Q0 = np.array([0.0, -1.0, 1.0, -1.0, -1.0, 0.0])
MONITOR = MonitorSettings()
FAST_FLAGS = ("-O0",)


@pytest.fixture(scope="module")
def problem() -> Problem:
    return Problem(ROBOT, SPEC)


def _ssm_values(problem: Problem, monitor: MonitorSettings = MONITOR) -> dict[str, np.ndarray]:
    settings = PlannerSettings(safety=monitor)
    return separation_values(problem, settings, ROBOT, People(UOLA_SKELETON, problem.spec))


def window(problem: Problem, speed: float = 0.4, monitor: MonitorSettings = MONITOR) -> tuple[np.ndarray, np.ndarray]:
    """A goal 0.5 rad away in every joint, the head 0.45 m beyond the goal EE on the way, walking toward the start at
    ``speed`` [m/s], the wrist far to the side: the packed parameters and the human means (knots, 2, 3)."""
    K = problem.spec.knots
    _, ee, rot = (np.asarray(v).squeeze() for v in problem.fk(Q0 + 0.5))
    ee0 = np.asarray(problem.fk(Q0)[1]).ravel()
    way = (ee - ee0) / np.linalg.norm(ee - ee0)
    human = np.zeros((K, 2, 3))
    human[:, 1] = ee + 0.45 * way - speed * problem.spec.dt * np.arange(K)[:, None] * way
    human[:, 0] = ee + 0.45 * way + [0.0, 1.5, 0.0]
    sigma = 0.02
    cov = np.broadcast_to(sigma**2 * np.eye(3), (K, 2, 3, 3))
    values = dict(
        weights=problem.spec.weights_vector({"goal": 10.0, "smoothness": 0.01}),
        goal_pos=ee,
        goal_rot=rot,
        legible_goal=ee,
        other_goals=ee[None, :] + [0.0, 0.3, 0.0],
        object=ee,
        start_ee=ee0,
        nominal_ee=np.linspace(ee0, ee, K),
        human_means=human,
        human_precisions=np.linalg.inv(cov),
        head_sigma=np.full(K, sigma),
        human_covs=cov,
        separation_spheres=np.zeros(problem.layout.shape("separation_spheres")),  # the solver writes them
        **(_ssm_values(problem, monitor) if problem.spec.ssm else {}),
    )
    if not problem.spec.ssm:
        values |= {"human_radii": RADII, "separation": SeparationSettings().vector()}
    return problem.layout.pack(**values), human


def monitor_view(X: np.ndarray, U: np.ndarray, human: np.ndarray, dt: float) -> list:
    """The monitor's assessments of a plan against the predicted person: at knot k with u_k and at knot k+1 with
    u_k, for every stage k (the robot's point velocities J(q) u by central differences, the person's the means'
    finite differences, the stop at the joints' acceleration limits)."""
    rule, monitor = SeparationRule(MONITOR, ROBOT.body_radius, REGIONS), Monitor(ROBOT, settings=MONITOR)
    velocity = np.gradient(human, dt, axis=0)
    out = []
    for k in range(len(U)):
        for knot in (k, k + 1):
            h = 1e-6
            moving = (monitor.origins(X[knot] + h * U[k]) - monitor.origins(X[knot] - h * U[k])) / (2 * h)
            stop = monitor.stop_time(U[k])
            out.append(rule.assess(monitor.origins(X[knot]), moving, human[knot], RADII, velocity[knot], stop))
    return out


def _pair_function(n_spheres: int) -> ca.Function:
    q, u = ca.SX.sym("q", 6), ca.SX.sym("u", 6)
    spheres, params = ca.SX.sym("spheres", SPHERE_ROWS, n_spheres), ca.SX.sym("ssm", len(SSM_VALUES))
    d_min, stop = ca.SX.sym("d_min"), ca.SX.sym("stop", 6)
    points, velocities = point_motion(Problem(ROBOT, SPEC).fk, 6)(q, u)
    lengths = Problem(ROBOT, SPEC)._axis_lengths()
    h, s_p, chance = ssm_pairs(points, velocities, lengths, spheres, stop_time(u, stop), d_min, params)
    reference = pair_margins(points, lengths, spheres[:4, :])
    return ca.Function("pairs", [q, u, spheres, d_min, params, stop], [h, s_p, chance - reference])


@pytest.mark.parametrize("human_speed", [None, 1.6])
def test_rule_is_the_monitors_protective_distance_and_implies_no_violation(human_speed: float | None) -> None:
    """On random motions near random spheres: the rule's S_p is never below the monitor's (SeparationRule.assess,
    with the stop at the joints' limits) and at most the smoothing's bound above where the robot approaches; a pair
    whose value h >= 0 is never a monitor violation, whatever the permitted speed (pairs that do not overlap)."""
    monitor = dataclasses.replace(MONITOR, human_speed=human_speed)
    pairs, J = _pair_function(4), 4
    params, d_min = ssm_vector(monitor), 0.05
    fk = Monitor(ROBOT, settings=monitor)
    regions = ("hand_finger", "skull_forehead", "chest", "lower_arm_wrist")
    rule = SeparationRule(monitor, ROBOT.body_radius, regions, ROBOT.contact_area)
    checked = 0
    for _ in range(40):
        q, u = Q0 + RNG.normal(size=6), RNG.normal(size=6) * 2.0
        origins = fk.origins(q)
        moving = (fk.origins(q + 1e-6 * u) - fk.origins(q - 1e-6 * u)) / 2e-6
        means = origins[RNG.integers(1, len(origins), J)] + RNG.normal(size=(J, 3)) * 0.8
        mean_velocity = RNG.normal(size=(J, 3))
        radii, sigma = RNG.uniform(0.05, 0.15, J), RNG.uniform(0.0, 0.05, J)
        chance = ROBOT.body_radius + radii + d_min + 1.645 * sigma
        spheres = np.vstack([means.T, chance, mean_velocity.T, rule.permitted])
        values = pairs(q, u, spheres, d_min, params, 1 / ROBOT.acceleration_limit)
        h, s_p, chance_error = (np.asarray(v).reshape(-1, J) for v in values)
        assert np.abs(chance_error).max() < 1e-12  # the chance values from the same geometry
        view = rule.assess(origins, moving, means, radii, mean_velocity, fk.stop_time(u))
        apart = view.separation > 0  # (overlapping, n is shortened by DIRECTION_EPS; the row fails on distance)
        assert np.all((s_p >= view.protective * (1 - 1e-6) - 1e-9)[apart])
        approaching = (view.v_r > 0.05) & apart
        bound = (np.maximum(view.v_h, 0.0) + view.v_r) * (np.log(12) / STOP_BETA + 1e-3) + 2 * SPEED_EPS
        assert np.all((s_p - view.protective)[approaching] <= bound[approaching])
        cleared = h >= 0  # then S >= kappa sigma + S_p g(v_r) with S the monitor's separation
        assert not np.any(view.violations & cleared)
        checked += int(np.sum(cleared & (view.v_r > view.permitted)))
    assert checked > 5  # pairs that approach faster than permitted and clear: the rule made them keep S_p


def test_the_annex_a_allowance_is_continuous_and_conservative() -> None:
    """g = 1 (the full S_p) from v_perm on, 0 below v_perm - PERMITTED_RAMP, monotone and C1 between; with v_perm
    = 0 (the head) the full S_p for every v >= 0: the conservative rule."""
    v, permitted = ca.SX.sym("v"), ca.SX.sym("permitted")
    g = ca.Function("g", [v, permitted], [allowance(v, permitted), ca.gradient(allowance(v, permitted), v)])
    speeds = np.linspace(0.0, 2.0, 401)
    for vp in (0.0, 0.05, 0.5, 1.3):
        values, slopes = (np.asarray(x).ravel() for x in g(speeds, vp))
        assert np.all(values[speeds >= vp] == 1.0) and np.all(values[speeds <= vp - PERMITTED_RAMP - 1e-9] < 1e-15)
        assert np.all(np.diff(values) >= 0) and np.all(np.abs(np.diff(values)) < 0.1) and np.all(slopes >= 0)
        assert abs(float(g(vp, vp)[1])) < 1e-12 and abs(float(g(vp - PERMITTED_RAMP, vp)[1])) < 1e-12


def test_row_gradient_matches_finite_differences(problem: Problem) -> None:
    row = problem.ssm_row
    values = problem.layout.unpack(window(problem)[0])
    args = [values["separation"], values["ssm"], values["ssm_stop"]]
    inputs = row.sx_in()
    h = row(*inputs)
    grad = ca.Function("grad", inputs, [ca.vertcat(ca.gradient(h, inputs[0]), ca.gradient(h, inputs[1]))])
    for _ in range(10):
        x, u = Q0 + 0.3 * RNG.normal(size=6), RNG.normal(size=6)
        spheres = RNG.normal(size=(2, SPHERE_ROWS, problem.n_spheres)) * 0.3
        spheres[:, :3] += np.asarray(problem.fk(x)[1])
        spheres[:, 3], spheres[:, 7] = 0.3, [[0.0, 1.0]]
        here, ahead = (s.T.ravel() for s in spheres)
        z, step = np.concatenate([x, u]), 1e-6
        fd = [
            (float(row(*np.split(z + e, 2), here, ahead, *args)) - float(row(*np.split(z - e, 2), here, ahead, *args)))
            / (2 * step)
            for e in step * np.eye(12)
        ]
        np.testing.assert_allclose(np.asarray(grad(x, u, here, ahead, *args)).ravel(), fd, rtol=1e-5, atol=1e-6)


def test_each_stage_holds_both_ends_of_its_segment(problem: Problem) -> None:
    """Stage k's row is ssm_row(x_k, u_k, spheres of knot k, of knot k+1) plus the slack's share; screening writes
    every knot 0..N (knot 0 from the measured state's own forecast, not a copy of knot 1's)."""
    p, _ = window(problem)
    U = RNG.normal(size=(SPEC.horizon, 6))
    X = np.vstack([Q0, Q0 + np.cumsum(SPEC.dt * U, axis=0)])
    S = np.abs(RNG.normal(size=(SPEC.horizon, 1)))
    w = problem.decision.join(X, U, S)
    SphereScreen(problem, problem.screen_function).select(w, p)
    values = problem.layout.unpack(p)
    spheres = values["separation_spheres"]
    assert not np.allclose(spheres[0], spheres[1])
    np.testing.assert_allclose(spheres[:, :, :3], values["human_means"][:, [0, 1]], atol=1e-12)  # K = J: in order
    np.testing.assert_allclose(spheres[:, :, 4:7], np.gradient(values["human_means"], SPEC.dt, axis=0), atol=1e-12)
    assert np.allclose(spheres[:, 1, 7], 0.0) and np.allclose(spheres[:, 0, 7], values["human_permitted"][0])
    g = ca.Function("g", [problem.nlp["x"], problem.nlp["p"]], [problem.nlp["g"]])
    rows = np.asarray(g(w, p)).reshape(SPEC.horizon, -1)[:, -1]
    params = [values["separation"], values["ssm"], values["ssm_stop"]]
    for k in range(SPEC.horizon):
        h = float(problem.ssm_row(X[k], U[k], spheres[k].ravel(), spheres[k + 1].ravel(), *params))
        assert rows[k] == pytest.approx(h + SLACK_UNIT * S[k, 0], abs=1e-12)


@pytest.mark.parametrize("backend", ["ipopt", "fatrop"])
def test_stage_derivatives_match_ad(problem: Problem, backend: str) -> None:
    """The stage-wise gradient, Jacobian and Hessian of the compiled solver's functions equal AD of the whole NLP."""
    funcs = nlp_functions.solver_functions(problem, backend)
    nlp = problem.solver_nlp(backend)
    w, p = nlp["x"], nlp["p"]
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp["g"].numel())
    lagrangian = lam_f * nlp["f"] + ca.dot(lam_g, nlp["g"])
    reference = ca.Function("ref", [w, p, lam_f, lam_g], [ca.hessian(lagrangian, w)[0]]).expand()
    U = RNG.normal(size=(SPEC.horizon, 6))
    X = np.vstack([Q0, Q0 + np.cumsum(SPEC.dt * U, axis=0)])
    wv = problem.decision.join(X, U, np.abs(RNG.normal(size=(SPEC.horizon, 1))))
    pv, lg = window(problem)[0], RNG.normal(size=nlp["g"].numel())
    SphereScreen(problem, problem.screen_function).select(wv, pv)
    hess = np.asarray(ca.densify(reference(wv, pv, 0.7, lg)))
    hess_l = funcs["nlp_hess_l"](wv, pv, 0.7, lg)
    hess_l = hess_l if backend == "ipopt" else hess_l[1]
    np.testing.assert_allclose(np.asarray(ca.densify(hess_l)), np.triu(hess) if backend == "ipopt" else hess, atol=1e-7)


def test_the_rule_slows_for_a_person_walking_up_where_the_plain_plan_rushes(problem: Problem) -> None:
    """The head (no contact permitted) walks toward the arm's way: the chance-constrained plan rushes at it and the
    monitor would flag it; the rule's plan approaches slower near the person and the monitor flags nothing, on the
    predicted person (Ipopt and fatrop alike)."""
    chance = Problem(ROBOT, dataclasses.replace(SPEC, ssm=False, separation=True))
    p_plain, human = window(chance)
    plain = WindowSolver(chance, SolverOptions()).solve(Q0, p_plain)
    p_rule, _ = window(problem)
    plans = [WindowSolver(problem, SolverOptions(backend=b)).solve(Q0, p_rule) for b in ("ipopt", "fatrop")]
    assert plain.success and all(plan.success for plan in plans)
    before = monitor_view(plain.X, plain.U, human, SPEC.dt)
    assert sum(int(a.violations.sum()) for a in before) > 0
    for plan in plans:
        after = monitor_view(plan.X, plan.U, human, SPEC.dt)
        assert sum(int(a.violations.sum()) for a in after) == 0
        near = [a.v_r[:, 1].max() for a in after if a.separation[:, 1].min() < 0.5]
        rushed = [a.v_r[:, 1].max() for a in before if a.separation[:, 1].min() < 0.5]
        assert near and max(near) < 0.6 * max(rushed)
        assert plan.cost == pytest.approx(plans[0].cost, rel=1e-3)


def test_compiled_rule_matches_interpreted(problem: Problem, tmp_path) -> None:
    """The compiled library's screen helper equals the SX Function, and its plan the interpreted solver's."""
    options = SolverOptions(backend="fatrop")
    nlpsol, artifact = codegen.compiled_library(problem, options, flags=FAST_FLAGS, cache_dir=tmp_path)
    fast = WindowSolver(problem, options, nlpsol, artifact.path)
    p, _ = window(problem)
    for _ in range(5):
        X = Q0 + 0.3 * RNG.normal(size=(SPEC.knots, 6))
        w = problem.decision.join(X, RNG.normal(size=(SPEC.horizon, 6)), np.abs(RNG.normal(size=(SPEC.horizon, 1))))
        for a, b in zip(fast.helpers["separation_screen"](w, p), problem.screen_function(w, p), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
    plan, reference = fast.solve(Q0, p), WindowSolver(problem, options).solve(Q0, p)
    assert plan.success and reference.success
    np.testing.assert_allclose(plan.X, reference.X, atol=1e-6)


def test_monitor_numbers_are_parameters_from_the_planner_settings(problem: Problem) -> None:
    """The planner fills the rule's entries from its MonitorSettings, the robot's acceleration limits and the human
    model's regions; other settings change the parameters only (the same solver plans with both)."""
    from casadi_hri.planner.planner import Planner
    from casadi_hri.planner.task import Task

    solver = WindowSolver(problem, SolverOptions())
    task = Task.between(ROBOT, Q0, Q0 + 0.5, other_goals=np.array([[0.5, 0.5, 0.5]]))
    weights = {"goal": 10.0}
    slow = MonitorSettings(reaction_time=0.3, max_deceleration=1.0, human_speed=1.6, intrusion=0.05)
    for monitor in (MONITOR, slow):
        planner = Planner(ROBOT, UOLA_SKELETON, SPEC, task, weights, PlannerSettings(safety=monitor), solver)
        values = problem.layout.unpack(planner._p)
        np.testing.assert_allclose(values["ssm"], ssm_vector(monitor))
        np.testing.assert_allclose(values["ssm_stop"], 1.0 / ROBOT.acceleration_limit)
        expected = [permitted_speed(r, monitor.robot_mass, ROBOT.contact_area) for r in REGIONS]
        np.testing.assert_allclose(values["human_permitted"], expected)
    np.testing.assert_allclose(ssm_vector(slow), [0.3, 1.0, 1.6, 0.0, 0.05 + 0.02 + 0.001])
    np.testing.assert_allclose(ssm_vector(MONITOR)[2:4], [0.0, 1.0])  # the forecast's speed


def test_point_permitted_speeds_take_the_lowest_region_touching_a_point() -> None:
    speeds = point_permitted_speeds(UOLA_SKELETON, 15.0, 1.0)
    by_name = dict(zip(UOLA_SKELETON.points, speeds, strict=True))
    assert by_name["head"] == 0.0 and by_name["neck"] == 0.0  # the neck touches the neck-head segment: the face's
    assert by_name["right_palm"] == permitted_speed("hand_finger", 15.0, 1.0)
    wrist = min(permitted_speed(r, 15.0, 1.0) for r in ("lower_arm_wrist", "hand_finger"))
    assert by_name["right_wrist"] == wrist
    np.testing.assert_allclose(point_permitted_speeds(ARM4, 15.0, None)[-1], permitted_speed("hand_finger", 15.0))
    bare = dataclasses.replace(ARM4, segments=(), regions=())
    assert np.all(point_permitted_speeds(bare, 15.0, None) == 0.0)  # no regions: the face's, no contact


def test_structure_keys_and_specs() -> None:
    """ssm is out of repr(spec), implies the separation, enters the key only when on (with SSM_VERSION); a spec
    without it keeps its key; a non-bool is refused."""
    from casadi_hri.core import problem as problem_module

    assert "ssm" not in repr(SPEC) and SPEC.separation and SPEC != dataclasses.replace(SPEC, ssm=False)
    chance = Problem(ROBOT, dataclasses.replace(SPEC, ssm=False))
    rule = Problem(ROBOT, SPEC)
    keys = chance.structure_key(), rule.structure_key()
    assert keys[0] != keys[1]
    problem_module.SSM_VERSION += 1
    try:
        assert chance.structure_key() == keys[0] and rule.structure_key() != keys[1]
    finally:
        problem_module.SSM_VERSION -= 1
    with pytest.raises(ConfigError, match="ProblemSpec.ssm must be True or False, got 'yes'"):
        ProblemSpec(ssm="yes")


def test_bad_settings_are_refused(problem: Problem) -> None:
    """A negative rule parameter never reaches the solver (its range); bad monitor numbers are refused where they
    are made."""
    p, _ = window(problem)
    values = problem.layout.unpack(p)
    values["ssm"][1] = -1.0
    plan = WindowSolver(problem, SolverOptions()).solve(Q0, problem.layout.pack(**values))
    assert not plan.success and "parameter 'ssm'" in plan.status
    with pytest.raises(ConfigError, match="max_deceleration"):
        MonitorSettings(max_deceleration=0.0)
    with pytest.raises(ConfigError, match="human_speed"):
        MonitorSettings(human_speed=-1.0)


def test_scenario_switches_the_rule(tmp_path) -> None:
    from casadi_hri.sim.scenario import SCENARIOS_DIR, load_scenario

    text = (SCENARIOS_DIR / "default.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(text.replace("[planner]", "[planner]\nssm = true"))
    scenario = load_scenario(str(path))
    assert scenario.spec.ssm and scenario.spec.separation
    path.write_text(text.replace("[planner]", "[planner]\nssm = 1"))
    with pytest.raises(ConfigError, match="planner.ssm must be a bool"):
        load_scenario(str(path))


def test_required_distance_of_the_chance_row_is_the_rules_base() -> None:
    """The sphere's R in the rule's spheres is the chance row's (d_min included): the rule takes d_min off."""
    covs, radii, params = ca.SX.sym("covs", 9, 1), ca.SX.sym("radii", 1), ca.SX.sym("params", 3)
    f = ca.Function("R", [covs, radii, params], [required_distances(0.1, covs, radii, params)])
    R = float(f(np.eye(3).ravel() * 0.01, 0.2, SeparationSettings().vector()))
    assert R == pytest.approx(0.1 + 0.2 + 0.05 + SeparationSettings().kappa * np.sqrt(0.01 + 1e-8))


def test_a_problem_with_the_rule_has_its_own_iteration_limit(problem: Problem) -> None:
    """``SolverOptions.ssm_max_iter`` bounds a window of the problem with the rule, ``max_iter`` every other one, in
    the solver and in the status it reports."""
    chance = Problem(ROBOT, dataclasses.replace(SPEC, ssm=False, separation=True))
    options = SolverOptions(backend="fatrop", max_iter=200, ssm_max_iter=2)
    assert options.iteration_limit(problem.spec) == 2 and options.iteration_limit(chance.spec) == 200
    assert problem_nlpsol_options(problem, options, True)["fatrop"]["max_iter"] == 2
    assert problem_nlpsol_options(chance, options, True)["fatrop"]["max_iter"] == 200
    p, _ = window(problem)
    bounded = WindowSolver(problem, options).solve(Q0, p)
    assert not bounded.success and bounded.iterations <= 3 * SCREEN_SOLVES  # fatrop counts iterations 0..max_iter
    assert bounded.status == "Maximum_Iterations_Exceeded"
    p_chance, _ = window(chance)
    assert WindowSolver(chance, options).solve(Q0, p_chance).success


@pytest.mark.parametrize("value", [0, -1, 2.5, True, None])
def test_a_bad_ssm_iteration_limit_is_refused(value) -> None:
    with pytest.raises(ConfigError, match="ssm_max_iter must be an integer >= 1"):
        SolverOptions(ssm_max_iter=value)
