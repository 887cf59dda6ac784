"""The safety package: geometry against hand-computed cases and the metric, the monitor's formulas, the filter."""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from casadi_hri.core import codegen, nlp_functions
from casadi_hri.core.kinematics import forward_kinematics
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.core.screening import SCREEN_SOLVES, SphereScreen
from casadi_hri.core.separation import (
    SIGMA_EPS,
    SLACK_UNIT,
    SOFT_MIN_BETA,
    SeparationSettings,
    pair_margins,
    required_distances,
    screen_values,
    sigma_bound,
    soft_min,
)
from casadi_hri.core.solver import SEPARATION_UNVERIFIED, SolverOptions, WindowSolver
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import UOLA_SKELETON
from casadi_hri.human.motion import human_spheres
from casadi_hri.metrics import continuous, safety
from casadi_hri.safety.filter import SafetyFilter
from casadi_hri.safety.geometry import capsule_separation, closest_on_segments, sphere_separation
from casadi_hri.safety.monitor import (
    NORMAL,
    SLOWED,
    STOPPED,
    Assessment,
    MonitorSettings,
    SeparationRule,
    permitted_speed,
)

RNG = np.random.default_rng(3)


def test_capsule_separation_hand_computed() -> None:
    origins = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    centres = np.array([[0.5, 1.0, 0.0], [2.0, 0.0, 0.0], [-1.0, 0.0, 1.0]])
    sep, normal, t = capsule_separation(origins, 0.15, centres, np.array([0.1, 0.2, 0.1]))
    np.testing.assert_allclose(sep[0], [1.0 - 0.25, 1.0 - 0.35, math.sqrt(2) - 0.25])
    np.testing.assert_allclose(t[0], [0.5, 1.0, 0.0])
    np.testing.assert_allclose(normal[0, 0], [0.0, 1.0, 0.0])


def test_capsules_bound_the_metric_spheres_from_below() -> None:
    """The capsules contain the PROTOCOL robot spheres: capsule separation <= metric separation, within 1 cm."""
    for _ in range(20):
        origins = RNG.normal(size=(5, 3))
        joints = RNG.normal(size=(11, 3)) + np.array([1.5, 0.0, 0.0])
        centres, radii = human_spheres(joints)
        capsule = float(np.min(capsule_separation(origins, 0.15, centres, radii)[0]))
        spheres = sphere_separation(origins, centres, radii)
        assert capsule <= spheres + 1e-12
        assert spheres - capsule < 0.5 * np.max(np.linalg.norm(np.diff(origins, axis=0), axis=1))


def test_closest_on_degenerate_segment() -> None:
    t, points = closest_on_segments(np.zeros((2, 3)), np.array([[1.0, 0.0, 0.0]]))
    assert t[0, 0] == 0.0 and np.allclose(points, 0.0)


def test_permitted_speed_annex_a() -> None:
    # hand: F = 2 x 140 N, k = 75 N/mm, m_H = 0.6 kg, m_R = 15 kg -> 280 / sqrt(mu 75000)
    mu = 1.0 / (1 / 0.6 + 1 / 15.0)
    assert permitted_speed("hand_finger", 15.0) == pytest.approx(280.0 / math.sqrt(mu * 75000.0))
    assert permitted_speed("skull_forehead", 15.0) == 0.0
    with pytest.raises(ConfigError, match="unknown body region"):
        permitted_speed("knee", 15.0)


def test_permitted_speed_pressure_based() -> None:
    # chest, m_R = 15 kg: mu = (1/40 + 1/15)^-1 = 10.909 kg, k = 25 N/mm. Force-based 2 x 140 N -> 0.5362 m/s;
    # pressure-based (sternum 120 N/cm^2, x 2, A = 1 cm^2 -> 240 N) -> 0.4596 m/s: the lower one binds.
    assert permitted_speed("chest", 15.0, 1.0) == pytest.approx(0.459565, abs=1e-6)
    assert permitted_speed("chest", 15.0) == pytest.approx(0.536159, abs=1e-6)
    # back/shoulders: 2 x 160 N/cm^2 x 1 cm^2 = 320 N < 2 x 210 N; k = 35 N/mm -> 0.5179 m/s instead of 0.6797
    assert permitted_speed("back_shoulders", 15.0, 1.0) == pytest.approx(0.517871, abs=1e-6)
    # hand, A = 1 cm^2: 2 x 190 = 380 N > 280 N, the force binds (1.3461 m/s); A = 0.5 cm^2: 190 N -> 0.9134 m/s
    assert permitted_speed("hand_finger", 15.0, 1.0) == pytest.approx(1.346072, abs=1e-6)
    assert permitted_speed("hand_finger", 15.0, 0.5) == pytest.approx(0.913406, abs=1e-6)
    assert permitted_speed("skull_forehead", 15.0, 10.0) == 0.0
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match="contact_area"):
            permitted_speed("chest", 15.0, bad)


def test_monitor_uses_the_contact_area() -> None:
    regions = UOLA_SKELETON.sphere_regions()
    force_only = SeparationRule(MonitorSettings(), 0.15, regions)
    pressure = SeparationRule(MonitorSettings(), 0.15, regions, 1.0)
    assert np.all(pressure.permitted <= force_only.permitted)
    assert np.min(pressure.permitted[pressure.permitted > 0]) == pytest.approx(0.459565, abs=1e-6)  # the chest


def test_protective_distance_terms() -> None:
    s = MonitorSettings(reaction_time=0.1, max_deceleration=2.0, intrusion=0.05, human_uncertainty=0.02)
    # S_h = 1.6 (0.1 + 1/2) = 0.96, S_r = 0.1, S_s = 1/4, margin 0.05 + 0.02 + 0.001
    assert s.protective_distance(np.array(1.0), np.array(1.6)) == pytest.approx(0.96 + 0.1 + 0.25 + 0.071)
    assert s.protective_distance(np.array(-1.0), np.array(-1.0)) == pytest.approx(0.071)
    allowed = s.allowed_speed(np.array([0.96 + 0.1 + 0.25 + 0.071, 0.0]), np.array([1.6, 1.6]))
    assert allowed[0] == pytest.approx(1.0) and np.isnan(allowed[1])


def test_settings_errors() -> None:
    with pytest.raises(ConfigError, match="monitor.max_deceleration"):
        MonitorSettings(max_deceleration=0.0)
    with pytest.raises(ConfigError, match="monitor.reaction_time"):
        MonitorSettings(reaction_time=float("nan"))
    with pytest.raises(ConfigError, match="unknown key"):
        MonitorSettings.from_table({"reaction": 0.1}, "x.toml")
    assert MonitorSettings.from_table({"human_speed": 1.6}, "x.toml").human_speed == 1.6


def _one_pair(sep: float, v_r: float, v_h: float = 0.0, permitted: float = 0.5) -> Assessment:
    s = MonitorSettings()
    a = np.array([[sep]])
    return Assessment(a, np.array([[v_r]]), np.array([[v_h]]), s.protective_distance(v_r, v_h), np.array([[permitted]]))


def test_scale_states() -> None:
    monitor = SeparationRule(MonitorSettings(), 0.15, UOLA_SKELETON.sphere_regions())
    assert monitor.scale(_one_pair(2.0, 1.0)) == (1.0, NORMAL)  # far: full speed
    assert monitor.scale(_one_pair(0.0, -1.0)) == (1.0, NORMAL)  # moving away
    sdot, state = monitor.scale(_one_pair(0.3, 1.0))
    s_allowed = float(MonitorSettings().allowed_speed(np.array(0.3), np.array(0.0)))
    assert state == SLOWED and sdot == pytest.approx(max(s_allowed, 0.5))
    assert monitor.scale(_one_pair(0.0, 1.0)) == (0.0, STOPPED)  # inside S_p(0), faster than permitted
    assert monitor.scale(_one_pair(0.0, 0.4)) == (1.0, NORMAL)  # inside, but no faster than permitted
    for sep, v in [(0.3, 1.0), (0.15, 2.0), (0.6, 3.0)]:
        sdot, _ = monitor.scale(_one_pair(sep, v))
        assert not _one_pair(sep, sdot * v).violated


@pytest.fixture(scope="module")
def panda_filter():
    robot = load_robot("panda")
    return robot, SafetyFilter(robot, forward_kinematics(robot), 0.25, 0.0, MonitorSettings())


def test_filter_slows_and_stops_for_a_person(panda_filter) -> None:
    robot, filt = panda_filter
    q0 = np.clip(np.zeros(robot.nq), robot.lower, robot.upper)
    X, _ = filt.limits(q0, np.tile(0.5 * robot.velocity_limit, (5, 1)))
    far = np.array([10.0, 0.0, 1.0])
    tip = filt.origins(q0)[-1]
    filt.reset()
    free = filt.execute(X, 0.0, 50, lambda t: np.tile(far, (11, 1)))
    assert set(free.states) == {NORMAL} and free.s_end == pytest.approx(2.0)
    filt.reset()
    near = filt.execute(X, 0.0, 50, lambda t: np.tile(tip + np.array([0.0, 0.0, 0.3]), (11, 1)))
    assert STOPPED in near.states and near.s_end < 2.0
    np.testing.assert_array_equal(near.sdot[np.array(near.states) == STOPPED], 0.0)


def test_filter_lets_an_overlapped_arm_move_away_and_stops_it_moving_in(panda_filter) -> None:
    """No deadlock: with the person overlapping the arm (S < 0, inside S_p of the stopped robot), a plan that moves away
    from the person runs at full speed; the same path run toward the person stops."""
    robot, filt = panda_filter
    q0 = np.clip(np.zeros(robot.nq), robot.lower, robot.upper)
    X, _ = filt.limits(q0, np.tile(0.5 * robot.velocity_limit, (2, 1)))
    person = np.tile(filt.origins(X[-1])[-1] + np.array([0.0, 0.0, 0.05]), (11, 1))
    filt.reset()
    away = filt.execute(X[::-1].copy(), 0.0, 50, lambda t: person)
    assert away.separation[0] < 0.0 and set(away.states) == {NORMAL} and away.s_end == pytest.approx(2.0)
    filt.reset()
    toward = filt.execute(X, 0.0, 100, lambda t: person)  # from rest, at the acceleration limits
    assert STOPPED in toward.states and np.max(np.abs(toward.q_end - X[-1])) > 1e-3  # held short of the plan's end


def test_filter_holds_the_plan_above_the_table(panda_filter) -> None:
    robot, filt = panda_filter
    q0 = np.clip(np.zeros(robot.nq), robot.lower, robot.upper)
    U = np.zeros((5, robot.nq))
    U[:, 1] = robot.velocity_limit[1]  # shoulder down toward the table
    X, U2 = filt.limits(q0, U)
    assert all(np.min(filt.origins(x)[:, 2]) >= -1e-9 for x in X)
    assert np.all(np.isfinite(U2))


def test_filter_rejects_rate_mismatch(panda_filter) -> None:
    robot, _ = panda_filter
    with pytest.raises(ConfigError, match="whole number of control steps"):
        SafetyFilter(robot, forward_kinematics(robot), 0.255, 0.0, MonitorSettings())


def test_task_time_hand_computed() -> None:
    times = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    pos = np.array([0.5, 0.005, 0.02, 0.005, 0.0])
    rot = np.zeros(5)
    assert continuous.task_time(times, pos, rot, 0.01, 0.05) == pytest.approx(0.75)  # left the goal at 0.5 s
    assert continuous.task_time(times, np.zeros(5), rot, 0.01, 0.05) == 0.0
    assert math.isnan(continuous.task_time(times, pos[::-1], rot, 0.01, 0.05))
    assert math.isnan(continuous.task_time(times, np.zeros(5), np.full(5, 0.1), 0.01, 0.05))
    with pytest.raises(ConfigError, match="inconsistent lengths"):
        continuous.task_time(times, pos[:3], rot[:3], 0.01, 0.05)


def _line_robot(x: float) -> np.ndarray:
    return np.array([[x, 0.0, 0.0], [x, 0.0, 1.0]])


def test_monitor_metrics_hand_computed() -> None:
    """A vertical bar at x approaching a still person at x = 1 m, 0.1 m per 10 ms step (10 m/s): every step inside
    S_p and faster than any permitted speed is a violation; contact where the spheres overlap."""
    monitor = SeparationRule(MonitorSettings(), 0.15, UOLA_SKELETON.sphere_regions())
    xs = np.array([0.0, 0.1, 0.2, 0.3, 0.3, 0.3])
    origins = np.stack([_line_robot(x) for x in xs])
    person = np.tile(np.array([1.0, 0.0, 0.5]), (11, 1))
    human = np.tile(person, (5, 1, 1))
    states = ["normal", "slowed", "slowed", "stopped", "normal"]
    out = safety.monitor_metrics(origins, human, np.zeros_like(human), states, 0.01, monitor, UOLA_SKELETON)
    # separation of the PROTOCOL spheres at the first 5 frames: 1 - x - 0.15 - 0.20 (torso spheres at the point)
    assert out["min_separation_control"] == pytest.approx(1.0 - 0.3 - 0.35)
    assert out["contact_frames"] == 0
    # S_p at 10 m/s: 10 * 0.1 + 100 / 4 + margin >> 1 m: the three moving steps violate; the still ones do not
    assert out["violations"] == 3
    assert (out["stops"], out["stop_time"], out["slowdowns"], out["slow_time"]) == (1, 0.01, 1, 0.02)
    touching = np.stack([_line_robot(x) for x in [0.7, 0.7]])
    one = safety.monitor_metrics(touching, human[:1], 0 * human[:1], ["normal"], 0.01, monitor, UOLA_SKELETON)
    assert one["contact_frames"] == 1


# --- the chance-constrained separation in the NLP -------------------------------------------------------------------
SEP_SPEC = ProblemSpec(horizon=3, human_joints=("right_wrist", "head"), n_goals=2, z_floor=-1.0, separation=True)
RADII = [UOLA_SKELETON.radii[i] for i in UOLA_SKELETON.rows(SEP_SPEC.human_joints)]
UR5_Q0 = np.array([0.0, -1.0, 1.0, -1.0, -1.0, 0.0])
FAST_FLAGS = ("-O0",)


@pytest.fixture(scope="module")
def sep_problem() -> Problem:
    return Problem(load_robot("ur5"), SEP_SPEC)


def sep_parameters(problem: Problem, offset: float, sigma: float = 0.05) -> np.ndarray:
    """Goal 0.3 rad away in every joint; both human points ``offset`` from the start EE, on the way."""
    K, J = SEP_SPEC.knots, len(SEP_SPEC.human_joints)
    target = UR5_Q0 + 0.3
    _, ee, rot = (np.asarray(v) for v in problem.fk(target))
    _, ee0, _ = (np.asarray(v) for v in problem.fk(UR5_Q0))
    mid = 0.5 * (ee0.ravel() + ee.ravel())
    human = np.tile(mid + [0.0, 0.0, offset], (K, J, 1))
    cov = np.broadcast_to(sigma**2 * np.eye(3), (K, J, 3, 3))
    return problem.layout.pack(
        weights=problem.spec.weights_vector({"goal": 10.0, "smoothness": 0.1}),
        goal_pos=ee.ravel(),
        goal_rot=rot,
        legible_goal=ee.ravel(),
        other_goals=ee.ravel()[None, :] + [0.0, 0.3, 0.0],
        object=ee.ravel(),
        start_ee=ee0.ravel(),
        nominal_ee=np.linspace(ee0.ravel(), ee.ravel(), K),
        human_means=human,
        human_precisions=np.linalg.inv(cov),
        head_sigma=np.full(K, sigma),
        human_covs=cov,
        human_radii=np.array(RADII),
        separation=SeparationSettings().vector(),
        separation_spheres=np.zeros(problem.layout.shape("separation_spheres")),  # the solver writes them
    )


def screened(problem: Problem, p: np.ndarray, X: np.ndarray, U: np.ndarray, S: np.ndarray | None = None) -> np.ndarray:
    """p with the spheres the window solver's screening selects at the plan (X, U)."""
    w = problem.decision.join(X, U, np.zeros((len(U), 1)) if S is None else S)
    p = p.copy()
    SphereScreen(problem, problem.screen_function).select(w, p)
    return p


def _capsule_margins(problem: Problem, X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Min over knots 1..N (the constrained ones) of (capsule separation - kappa sigma - d_min) [m]."""
    values = problem.layout.unpack(p)
    sigma = np.sqrt(values["human_covs"][0, 0, 0, 0])
    settings = SeparationSettings()
    radii = np.array(RADII)
    out = []
    for k in range(1, len(X)):
        origins = np.asarray(problem.fk(X[k])[0]).T
        sep, _, _ = capsule_separation(origins, problem.robot.body_radius, values["human_means"][k], radii)
        out.append(np.min(sep) - settings.kappa * sigma - settings.d_min)
    return np.array(out)


@pytest.mark.parametrize("backend", ["ipopt", "fatrop"])
def test_separation_stage_derivatives_match_ad(sep_problem: Problem, backend: str) -> None:
    funcs = nlp_functions.solver_functions(sep_problem, backend)
    nlp = sep_problem.solver_nlp(backend)
    w, p = nlp["x"], nlp["p"]
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp["g"].numel())
    lagrangian = lam_f * nlp["f"] + ca.dot(lam_g, nlp["g"])
    reference = ca.Function(
        "ref", [w, p, lam_f, lam_g], [ca.gradient(nlp["f"], w), ca.jacobian(nlp["g"], w), ca.hessian(lagrangian, w)[0]]
    ).expand()
    X = UR5_Q0 + 0.1 * RNG.normal(size=(SEP_SPEC.knots, 6))
    wv = sep_problem.decision.join(X, RNG.normal(size=(3, 6)), np.abs(RNG.normal(size=(3, 1))))
    pv, lf, lg = sep_parameters(sep_problem, 0.1), 0.7, RNG.normal(size=nlp["g"].numel())
    pv = screened(sep_problem, pv, X, RNG.normal(size=(3, 6)))
    grad, jac, hess = (np.asarray(ca.densify(v)) for v in reference(wv, pv, lf, lg))
    if backend == "ipopt":
        grad_f, hess_l, hess = funcs["nlp_grad_f"](wv, pv)[1], funcs["nlp_hess_l"](wv, pv, lf, lg), np.triu(hess)
    else:
        grad_f = funcs["nlp_grad_f"](wv, pv)
        _, hess_l = funcs["nlp_hess_l"](wv, pv, lf, lg)
    np.testing.assert_allclose(np.asarray(grad_f).ravel(), grad.ravel(), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(ca.densify(funcs["nlp_jac_g"](wv, pv)[1])), jac, atol=1e-10)
    np.testing.assert_allclose(np.asarray(ca.densify(hess_l)), hess, atol=1e-7)


def test_separation_holds_when_feasible_and_stays_soft(sep_problem: Problem, tmp_path) -> None:
    """A person 0.4 m off the straight way: the unconstrained plan comes closer than the margin, the constrained one
    (Ipopt, compiled fatrop) keeps it at knots 1..N; an unavoidable margin: the NLP still converges (soft)."""
    p = sep_parameters(sep_problem, 0.4)
    ipopt = WindowSolver(sep_problem, SolverOptions()).solve(UR5_Q0, p)
    options = SolverOptions(backend="fatrop")
    nlpsol = codegen.compiled_nlpsol(sep_problem, options, flags=FAST_FLAGS, cache_dir=tmp_path)
    fatrop = WindowSolver(sep_problem, options, nlpsol).solve(UR5_Q0, p)
    assert ipopt.success and fatrop.success
    assert fatrop.cost == pytest.approx(ipopt.cost, abs=1e-5)
    for plan in (ipopt, fatrop):
        assert np.min(_capsule_margins(sep_problem, plan.X, p)) >= -1e-6
        assert np.min(_exact_margins(sep_problem, plan.X, p)) >= -1e-6
    free = WindowSolver(replace_spec(sep_problem), SolverOptions()).solve(UR5_Q0, _without_separation(p, sep_problem))
    assert np.min(_capsule_margins(sep_problem, free.X, p)) < -1e-3  # the constraint was active
    values = sep_problem.layout.unpack(p)  # anisotropic: the bound (largest variance) is above n' Sigma n
    values["human_covs"] = np.broadcast_to(np.diag([0.08, 0.02, 0.04]) ** 2, values["human_covs"].shape).copy()
    anisotropic = sep_problem.layout.pack(**values)
    plan = WindowSolver(sep_problem, options, nlpsol).solve(UR5_Q0, anisotropic)
    assert plan.success and np.min(_exact_margins(sep_problem, plan.X, anisotropic)) >= -1e-6
    p_on = sep_parameters(sep_problem, 0.0, sigma=2.0)  # kappa sigma = 3.3 m: no plan can keep it
    on = WindowSolver(sep_problem, SolverOptions()).solve(UR5_Q0, p_on)
    assert on.success and np.min(_capsule_margins(sep_problem, on.X, p_on)) < 0.0


ONE_SPHERE = dataclasses.replace(SEP_SPEC, separation_spheres=1)  # K = 1 of the 2 points: screening


def test_screen_selects_the_nearest_spheres_and_checks_the_left_out() -> None:
    """select writes, per knot 1..N, the sphere nearest to the robot of w (brute force over the pairs); verified is
    False at a plan where the left-out sphere is nearer, True once selected there; the spec rejects K < 1."""
    problem = Problem(load_robot("ur5"), ONE_SPHERE)
    p, screen = sep_parameters(problem, 0.3), SphereScreen(problem, problem.screen_function)
    values = problem.layout.unpack(p)
    values["human_means"][:, 1] += [0.0, 0.6, 0.0]  # the head 0.6 m to the side of the wrist
    p = problem.layout.pack(**values)
    settings, radius = SeparationSettings(), problem.robot.body_radius
    sigma = np.sqrt(values["human_covs"][0, 0, 0, 0] + SIGMA_EPS)  # isotropic: the bound is sigma itself
    required = radius + np.array(RADII) + settings.d_min + settings.kappa * sigma
    for X in (np.tile(UR5_Q0, (ONE_SPHERE.knots, 1)), UR5_Q0 + 0.4 * RNG.normal(size=(ONE_SPHERE.knots, 6))):
        U = np.zeros((ONE_SPHERE.horizon, 6))
        w = problem.decision.join(X, U, np.zeros((ONE_SPHERE.horizon, 1)))
        screen.select(w, p)
        chosen = problem.layout.unpack(p)["separation_spheres"]
        for k in range(1, ONE_SPHERE.knots):
            origins = np.asarray(problem.fk(X[k - 1])[0]).T  # knot k through x_{k-1} + dt u_{k-1}, u = 0
            sep = capsule_separation(origins, radius, values["human_means"][k], RADII)[0]
            margins = ((sep + required) ** 2 - required**2).min(axis=0) / (2 * required)
            nearest = int(np.argmin(margins))
            np.testing.assert_allclose(chosen[k, 0], [*values["human_means"][k, nearest], required[nearest]])
        assert screen.verified(w, p)
    far = problem.decision.join(np.tile(UR5_Q0, (ONE_SPHERE.knots, 1)), U, np.zeros((ONE_SPHERE.horizon, 1)))
    screen.select(far, p)
    moved = values["human_means"].copy()
    values["human_means"] = moved[:, ::-1]  # the two points swap: the left-out one is now the nearer
    assert not screen.verified(far, problem.layout.pack(**values))
    with pytest.raises(ConfigError, match="separation_spheres"):
        dataclasses.replace(SEP_SPEC, separation_spheres=0)


def test_compiled_screen_matches_interpreted(tmp_path) -> None:
    """The library of a separation problem holds its screen helper, equal to the SX Function; the compiled window
    solver screens with it (the same plan as the interpreted solver)."""
    problem = Problem(load_robot("ur5"), ONE_SPHERE)
    options = SolverOptions(backend="fatrop")
    nlpsol, artifact = codegen.compiled_library(problem, options, flags=FAST_FLAGS, cache_dir=tmp_path)
    fast = WindowSolver(problem, options, nlpsol, artifact.path)
    assert fast.helpers.keys() == {"window_parameters", "plan_filter", "separation_screen"}
    p = sep_parameters(problem, 0.3)
    for _ in range(10):
        X = UR5_Q0 + 0.3 * RNG.normal(size=(ONE_SPHERE.knots, 6))
        w = problem.decision.join(X, RNG.normal(size=(3, 6)), np.abs(RNG.normal(size=(3, 1))))
        for a, b in zip(fast.helpers["separation_screen"](w, p), problem.screen_function(w, p), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
    plan, reference = fast.solve(UR5_Q0, p), WindowSolver(problem, options).solve(UR5_Q0, p)
    assert plan.success and reference.success
    np.testing.assert_allclose(plan.X, reference.X, atol=1e-6)


def test_screened_solve_resolves_until_every_sphere_holds(monkeypatch) -> None:
    """K = 1 of 2 spheres on the way, one a third and one two thirds along: the spheres nearest to the held start
    leave the second out, the plan comes too near it, the solver selects again at the plan and solves again; the
    final plan keeps every pair. A plan that never verifies is not a success (SEPARATION_UNVERIFIED)."""
    problem = Problem(load_robot("ur5"), ONE_SPHERE)
    values = problem.layout.unpack(sep_parameters(problem, 0.0))
    start, goal = values["start_ee"], values["goal_pos"]
    values["human_means"][:, 0] = start + (goal - start) / 3 + [0.0, 0.0, 0.3]
    values["human_means"][:, 1] = start + 2 * (goal - start) / 3 + [0.0, 0.0, 0.3]
    p = problem.layout.pack(**values)
    selects = []
    original = SphereScreen.select
    monkeypatch.setattr(SphereScreen, "select", lambda self, w, p: selects.append(1) or original(self, w, p))
    plan = WindowSolver(problem, SolverOptions()).solve(UR5_Q0, p)
    assert plan.success and len(selects) >= 2
    assert np.min(_exact_margins(problem, plan.X, p)) >= -1e-6
    monkeypatch.setattr(SphereScreen, "verified", lambda self, w, p: False)
    selects.clear()
    plan = WindowSolver(problem, SolverOptions()).solve(UR5_Q0, p)
    assert not plan.success and plan.status == SEPARATION_UNVERIFIED and len(selects) == SCREEN_SOLVES


def _exact_margins(problem: Problem, X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Per knot 1..N, min over pairs of the exact chance constraint d - r_R - r_j - kappa sqrt(n' Sigma n) - d_min."""
    values, settings = problem.layout.unpack(p), SeparationSettings()
    out = []
    for k in range(1, len(X)):
        origins = np.asarray(problem.fk(X[k])[0]).T
        sep, normal, _ = capsule_separation(origins, problem.robot.body_radius, values["human_means"][k], RADII)
        sigma = np.sqrt(np.einsum("ijx,jxy,ijy->ij", normal, values["human_covs"][k], normal))
        out.append(np.min(sep - settings.kappa * sigma - settings.d_min))
    return np.array(out)


def test_sigma_bound_covers_every_direction() -> None:
    cov = ca.SX.sym("cov", 3, 3)
    bound = ca.Function("bound", [cov], [sigma_bound(cov)])
    for _ in range(200):
        a = RNG.normal(size=(3, 3)) * RNG.uniform(0.01, 0.3, size=3)
        sigma2 = a @ a.T
        n = RNG.normal(size=3)
        n /= np.linalg.norm(n)
        value = float(bound(sigma2))
        assert np.sqrt(np.max(np.linalg.eigvalsh(sigma2))) <= value + 1e-9 <= np.sqrt(np.trace(sigma2) + 1e-8) + 1e-9
        assert np.sqrt(n @ sigma2 @ n) <= value + 1e-9
    assert float(bound(0.04 * np.eye(3))) == pytest.approx(0.2, abs=1e-6)  # isotropic: exact


def test_pair_margins_keep_the_exact_zero_set_and_the_soft_min_is_below_the_min() -> None:
    """h_ij >= 0 exactly where the capsule distance clears R_ij; the soft minimum never exceeds the min; the
    screening margin of a sphere is its min over the capsules."""
    m, J = 4, 5
    points, means = ca.SX.sym("points", 3, m), ca.SX.sym("means", 3, J)
    covs, radii, params = ca.SX.sym("covs", 9, J), ca.SX.sym("radii", J), ca.SX.sym("params", 3)
    origins = RNG.normal(size=(m, 3)) * 0.4
    lengths = list(np.linalg.norm(np.diff(origins, axis=0), axis=1))
    spheres = ca.vertcat(means, required_distances(0.15, covs, radii, params).T)
    pairs = pair_margins(points, lengths, spheres)
    screen = screen_values(points, 0.15, lengths, means, covs, radii, params)[0]
    f = ca.Function("f", [points, means, covs, radii, params], [pairs, soft_min(pairs, SOFT_MIN_BETA), screen])
    settings = SeparationSettings()
    for _ in range(50):
        centres = RNG.normal(size=(J, 3)) * 0.5
        cov = np.stack([0.01 * np.diag(RNG.uniform(0.1, 1.0, 3)) for _ in range(J)])
        r = RNG.uniform(0.05, 0.2, J)
        h, agg, nearest = f(origins.T, centres.T, cov.reshape(J, 9).T, r, settings.vector())
        h = np.asarray(h).ravel()
        np.testing.assert_allclose(np.asarray(nearest).ravel(), h.reshape(m - 1, J).min(axis=0), atol=1e-12)
        sep, _, _ = capsule_separation(origins, 0.15, centres, r)
        sigma = np.sqrt(cov[:, [0, 1, 2], [0, 1, 2]].max(axis=1))  # diagonal: the bound is the largest variance
        margin = (sep - settings.kappa * sigma[None, :] - settings.d_min).ravel()
        assert np.array_equal(h >= 0, margin >= 0)
        assert float(agg) <= h.min() + 1e-12
        assert float(agg) >= h.min() - np.log(h.size) / SOFT_MIN_BETA - 1e-12


def test_separation_rows_are_the_next_knots(sep_problem: Problem) -> None:
    """Stage k's row is knot k+1's separation value plus the slack's share: knots 1..N are covered, N included."""
    p = sep_parameters(sep_problem, 0.2)
    U = RNG.normal(size=(SEP_SPEC.horizon, 6))
    X = np.vstack([UR5_Q0, UR5_Q0 + np.cumsum(SEP_SPEC.dt * U, axis=0)])  # dynamics hold
    S = np.abs(RNG.normal(size=(SEP_SPEC.horizon, 1)))
    p = screened(sep_problem, p, X, U, S)
    g = ca.Function("g", [sep_problem.nlp["x"], sep_problem.nlp["p"]], [sep_problem.nlp["g"]])
    rows = np.asarray(g(sep_problem.decision.join(X, U, S), p)).reshape(SEP_SPEC.horizon, -1)[:, -1]
    values = sep_problem.layout.unpack(p)
    for k in range(SEP_SPEC.horizon):
        h = float(sep_problem.separation_row(X[k + 1], values["separation_spheres"][k + 1].ravel()))
        assert rows[k] == pytest.approx(h + SLACK_UNIT * S[k, 0], abs=1e-12)


def test_separation_formulation_version_enters_the_cache_key(sep_problem: Problem, monkeypatch) -> None:
    """A cached library of an older formulation is never loaded; a problem without the constraints keeps its key."""
    from casadi_hri.core import problem as problem_module

    plain = replace_spec(sep_problem)
    keys = sep_problem.structure_key(), plain.structure_key()
    monkeypatch.setattr(problem_module, "SEPARATION_VERSION", problem_module.SEPARATION_VERSION + 1)
    assert sep_problem.structure_key() != keys[0] and plain.structure_key() == keys[1]


def test_fatrop_starts_the_separation_problem_at_its_bounds(sep_problem: Problem) -> None:
    """The separation problem's fatrop options (interpreted and compiled) carry SEPARATION_FATROP_OPTIONS; a problem
    without the constraints keeps fatrop's defaults, and Ipopt gets none of them."""
    from casadi_hri.core.codegen import compiled_options
    from casadi_hri.core.separation import SEPARATION_FATROP_OPTIONS
    from casadi_hri.core.solver import SolverOptions, problem_nlpsol_options

    fatrop, ipopt = SolverOptions(backend="fatrop"), SolverOptions(backend="ipopt")
    for opts in (problem_nlpsol_options(sep_problem, fatrop, True), compiled_options(sep_problem, fatrop)):
        assert SEPARATION_FATROP_OPTIONS.items() <= opts["fatrop"].items()
    plain = problem_nlpsol_options(replace_spec(sep_problem), fatrop, True)["fatrop"]
    assert not SEPARATION_FATROP_OPTIONS.keys() & plain.keys()
    assert not SEPARATION_FATROP_OPTIONS.keys() & problem_nlpsol_options(sep_problem, ipopt, True)["ipopt"].keys()


def replace_spec(problem: Problem) -> Problem:
    return Problem(problem.robot, dataclasses.replace(problem.spec, separation=False))


def _without_separation(p: np.ndarray, problem: Problem) -> np.ndarray:
    values = problem.layout.unpack(p)
    for name in ("human_covs", "human_radii", "separation", "separation_spheres"):
        values.pop(name)
    return replace_spec(problem).layout.pack(**values)


def test_scenario_switches_separation_and_monitor_parameters(tmp_path) -> None:
    from casadi_hri.sim.scenario import SCENARIOS_DIR, load_scenario

    text = (SCENARIOS_DIR / "default.toml").read_text()
    path = tmp_path / "s.toml"
    planner = "[planner]\nseparation = true\nseparation_spheres = 3"
    path.write_text(text.replace("[planner]", planner) + "\n[monitor]\nhuman_speed = 1.6\n")
    scenario = load_scenario(str(path), monitor=False)
    assert scenario.spec.separation and scenario.planning.safety.human_speed == 1.6 and not scenario.planning.monitor
    assert scenario.spec.separation_spheres == 3
    path.write_text(text + "\n[monitor]\nreaction = 0.1\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_scenario(str(path))


def test_no_monitor_is_recorded_and_fixed_plans_run_through_the_filter() -> None:
    from casadi_hri.sim.scenario import load_scenario, run_scenario
    from casadi_hri.studies.baselines import nominal_line
    from casadi_hri.studies.monitored import execute_plan

    scenario = load_scenario("default")
    off = run_scenario(load_scenario("default", monitor=False))
    assert off.settings["planner"]["monitor"] is False and off.settings["planner"]["safety"]["rate"] == 100.0
    for key in ("task_time", "success", "violations", "contact_frames", "stops", "stop_time", "slow_time"):
        assert key in off.metrics
    task = scenario.task
    fixed = execute_plan(scenario, nominal_line(task.start, task.target, task.task_knots))
    assert fixed["violations"] == 0 and fixed["success"] == (fixed["task_time"] is not None)


def test_monitored_scene_runs_each_planner_column_once(monkeypatch) -> None:
    """One closed-loop run per NMPC column (the rows are read from its metrics), fixed plans executed once each."""
    from casadi_hri.sim.scenario import load_scenario
    from casadi_hri.studies import monitored

    runs, executed = [], []

    class Run:
        def __init__(self, index: int) -> None:
            self.metrics = {row: float(index) for row in monitored.ROWS}
            self.replans = [type("Record", (), {"plan_q": np.zeros((3, 7))})()]

    def run_scenario(scenario, planner):
        runs.append(scenario)
        return Run(len(runs))

    monkeypatch.setattr(monitored, "run_scenario", run_scenario)
    monkeypatch.setattr(monitored, "full_horizon", lambda scenario, planner: Run(0))
    monkeypatch.setattr(monitored, "execute_plan", lambda scenario, X: executed.append(X) or Run(9).metrics)
    monkeypatch.setattr(monitored, "oracle", lambda scenario, execute, planners: {**Run(7).metrics, "knots": 20})
    out = monitored.monitored_scene(load_scenario("default"), planners=lambda scenario: None)
    assert len(runs) == 5 and len(executed) == 2
    columns = (monitored.ANTICIPATORY, monitored.RETREATING, monitored.NMPC_MONITOR, monitored.CHANCE_MONITOR)
    assert [out[c]["stops"] for c in (*columns, monitored.NMPC_FREE)] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert out[monitored.ORACLE]["stops"] == 7.0 and not runs[0].sim.retreat and runs[1].sim.retreat
