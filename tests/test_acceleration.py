"""Acceleration limits (issue 24 item 3): the NLP's rows |u_k - u_{k-1}| <= a_max dt, the first against the measured
velocity (Ipopt and fatrop, interpreted and compiled), the measured velocity through Planner.step, and the executed
trajectory at the control rate on a monitored scene with protective stops, retreats and fallbacks."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from casadi_hri.core import codegen, nlp_functions
from casadi_hri.core.kinematics import positions
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import ARM4, UOLA_SKELETON
from casadi_hri.human.motion import HumanMotion, complete_skeleton
from casadi_hri.planner.outcome import Outcome
from casadi_hri.planner.planner import Planner
from casadi_hri.planner.task import PlannerSettings, Task
from casadi_hri.safety.monitor import STOPPED
from casadi_hri.sim.loop import HumanSource, RecedingHorizon
from casadi_hri.sim.settings import SimSettings
from tests.test_planner_api import SPEC as ARM_SPEC
from tests.test_planner_api import START, TARGET, WEIGHTS, _forecast
from tests.test_safety import SEP_SPEC, UR5_Q0, screened, sep_parameters
from tests.test_safety_properties import READY, FlakySolver, HeldPredictor

FAST_FLAGS = ("-O0",)
SPEC = dataclasses.replace(SEP_SPEC, separation=False, acceleration_limits=True)  # ur5, N = 3, 2 human points
BOTH = dataclasses.replace(SEP_SPEC, acceleration_limits=True)  # with the separation rows too
V0 = np.full(6, -2.9)  # [rad/s] moving away from the goal (UR5_Q0 + 0.3) at 0.9 of the velocity limits
ROW_TOL = 1e-6  # [rad/s] a row's violation at the solvers' tolerance


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="module")
def problem(ur5) -> Problem:
    return Problem(ur5, SPEC)


def _jumps(U: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """|u_k - u_{k-1}| (N, nq) [rad/s], u_{-1} = v0."""
    return np.abs(np.diff(np.vstack([v0, U]), axis=0))


def _parameters(problem: Problem) -> np.ndarray:
    """The separation tests' window (goal 0.3 rad away in every joint) without the separation's entries."""
    full = Problem(problem.robot, SEP_SPEC)
    values = full.layout.unpack(sep_parameters(full, 0.6))
    return problem.layout.pack(**{name: values[name] for name in problem.layout.names})


def test_the_rows_hold_at_every_stage_and_against_the_measured_velocity(problem: Problem, ur5, tmp_path) -> None:
    """From a fast motion away from the goal, the plain plan turns back at once; with the rows every stage's change
    stays within a_max dt, the first against v0, and several rows bind. fatrop (interpreted and compiled, whose
    solver sees the rows stage by stage) finds Ipopt's optimum."""
    step = ur5.acceleration_limit * SPEC.dt
    plain_problem = Problem(ur5, dataclasses.replace(SPEC, acceleration_limits=False))
    plain = WindowSolver(plain_problem, SolverOptions(backend="ipopt")).solve(UR5_Q0, _parameters(plain_problem))
    assert plain.success and np.max(_jumps(plain.U, V0) - step) > 0.5  # the rows are not vacuous
    p = _parameters(problem)
    fatrop_options = SolverOptions(backend="fatrop", tol=1e-8)
    nlpsol = codegen.compiled_nlpsol(problem, fatrop_options, flags=FAST_FLAGS, cache_dir=tmp_path)
    plans = {
        "ipopt": WindowSolver(problem, SolverOptions(backend="ipopt", tol=1e-10)).solve(UR5_Q0, p, v0=V0),
        "fatrop": WindowSolver(problem, fatrop_options).solve(UR5_Q0, p, v0=V0),
        "fatrop (compiled)": WindowSolver(problem, fatrop_options, nlpsol).solve(UR5_Q0, p, v0=V0),
    }
    for name, plan in plans.items():
        assert plan.success, name
        assert np.all(_jumps(plan.U, V0) <= step + ROW_TOL), name
        assert np.sum(_jumps(plan.U, V0) >= step - 1e-4) >= 6, name  # binding, at more than the first stage
        np.testing.assert_allclose(plan.X[1:] - plan.X[:-1], SPEC.dt * plan.U, atol=1e-9)
    for name in ("fatrop", "fatrop (compiled)"):
        assert plans[name].cost == pytest.approx(plans["ipopt"].cost, rel=1e-6), name
        np.testing.assert_allclose(plans[name].U, plans["ipopt"].U, atol=1e-4)
    rest = WindowSolver(problem, SolverOptions(backend="ipopt")).solve(UR5_Q0, p)  # v0 by default 0: at rest
    assert rest.success and np.all(_jumps(rest.U, np.zeros(6)) <= step + ROW_TOL)


@pytest.mark.parametrize("backend", ["ipopt", "fatrop"])
def test_stage_wise_derivatives_with_the_rows_match_casadi_ad(ur5, backend: str) -> None:
    """The compiled functions (stage blocks over (q, v, u, s)) equal CasADi's AD of the whole NLP, with the
    separation rows beside the acceleration rows."""
    problem = Problem(ur5, BOTH)
    funcs = nlp_functions.solver_functions(problem, backend)
    nlp = problem.solver_nlp(backend)
    w, p = nlp["x"], nlp["p"]
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp["g"].numel())
    lagrangian = lam_f * nlp["f"] + ca.dot(lam_g, nlp["g"])
    outputs = [ca.gradient(nlp["f"], w), ca.jacobian(nlp["g"], w), ca.hessian(lagrangian, w)[0], nlp["g"]]
    reference = ca.Function("ref", [w, p, lam_f, lam_g], outputs).expand()
    rng = np.random.default_rng(3)
    X, U = UR5_Q0 + 0.1 * rng.normal(size=(BOTH.knots, 6)), rng.normal(size=(BOTH.horizon, 6))
    wv = problem.decision.join(X, U, np.abs(rng.normal(size=(BOTH.horizon, 1))), v0=rng.normal(size=6))
    pv = screened(problem, sep_parameters(problem, 0.1), X, U)
    lf, lg = 0.7, rng.normal(size=nlp["g"].numel())
    grad, jac, hess, g = (np.asarray(ca.densify(v)) for v in reference(wv, pv, lf, lg))
    if backend == "ipopt":
        grad_f, hess_l, hess = funcs["nlp_grad_f"](wv, pv)[1], funcs["nlp_hess_l"](wv, pv, lf, lg), np.triu(hess)
    else:
        grad_f, (_, hess_l) = funcs["nlp_grad_f"](wv, pv), funcs["nlp_hess_l"](wv, pv, lf, lg)
    np.testing.assert_allclose(np.asarray(funcs["nlp_g"](wv, pv)).ravel(), g.ravel(), atol=1e-12)
    np.testing.assert_allclose(np.asarray(grad_f).ravel(), grad.ravel(), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(ca.densify(funcs["nlp_jac_g"](wv, pv)[1])), jac, atol=1e-10)
    np.testing.assert_allclose(np.asarray(ca.densify(hess_l)), hess, atol=1e-7)


def test_the_layout_and_the_key(ur5, problem: Problem) -> None:
    """split/join keep positions and controls; the state carries the previous control; the structure key changes
    only with the option (a problem without it keeps its key, ProblemSpec's repr is unchanged)."""
    rng = np.random.default_rng(0)
    X, U, v0 = rng.normal(size=(SPEC.knots, 6)), rng.normal(size=(SPEC.horizon, 6)), rng.normal(size=6)
    w = problem.decision.join(X, U, v0=v0)
    assert len(w) == problem.decision.size == SPEC.horizon * 18 + 12
    np.testing.assert_array_equal(problem.decision.split(w)[0], X)
    np.testing.assert_array_equal(problem.decision.split(w)[1], U)
    np.testing.assert_array_equal(problem.decision.velocities_of(w), np.vstack([v0, U]))
    plain = Problem(ur5, dataclasses.replace(SPEC, acceleration_limits=False))
    assert plain.decision.size == SPEC.horizon * 12 + 6 and plain.n_acc == 0
    assert repr(plain.spec) == repr(SPEC) and plain.spec != SPEC
    assert plain.structure_key() != problem.structure_key()
    lower, upper = problem.bounds(UR5_Q0, UR5_Q0 + 0.1, v0)
    velocities = problem.decision.velocities_of(np.arange(len(w))).astype(int)
    np.testing.assert_array_equal(lower[velocities[0]], v0)
    np.testing.assert_array_equal(upper[velocities[0]], v0)
    assert np.all(np.isinf(lower[velocities[1:]]))
    np.testing.assert_array_equal(lower[problem.terminal_slice], UR5_Q0 + 0.1)


def test_errors(problem: Problem) -> None:
    with pytest.raises(ConfigError, match="acceleration_limits must be True or False, got 1"):
        ProblemSpec(acceleration_limits=1)
    plan = WindowSolver(problem, SolverOptions(backend="ipopt")).solve(UR5_Q0, _parameters(problem), v0=V0 * np.nan)
    assert not plan.success and plan.status.startswith("invalid_input: non-finite")


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def arm_solver(panda) -> WindowSolver:
    return WindowSolver(Problem(panda, dataclasses.replace(ARM_SPEC, acceleration_limits=True)))


def test_the_planner_plans_against_the_measured_velocity(panda, arm_solver) -> None:
    """Planner.step's v_measured is the first row's v0 (clipped into the velocity limits); None: the governor's (0
    at rest); NaN: invalid_measurement (no solve, decelerate); the wrong shape: ConfigError."""
    spec = arm_solver.problem.spec
    planner = Planner(panda, ARM4, spec, Task.between(panda, START, TARGET), WEIGHTS, solver=arm_solver)
    step = panda.acceleration_limit * spec.dt
    rest = planner.step(START, 0.0, _forecast(0.0))
    assert rest.fallback == "none" and np.all(_jumps(rest.U, np.zeros(7)) <= step + ROW_TOL)
    planner.reset()
    away = -0.98 * panda.velocity_limit * np.sign(rest.U[0])  # [rad/s] against the plan from rest, near the limits
    moving = planner.step(START, 0.0, _forecast(0.0), v_measured=away)
    assert moving.fallback == "none" and np.all(_jumps(moving.U, away) <= step + ROW_TOL)
    assert np.max(_jumps(rest.U, away) - step) > 0.1  # the plan from rest would break the rows from ``away``
    planner.reset()
    fast = planner.step(START, 0.0, _forecast(0.0), v_measured=away * 100.0)  # beyond the limits: clipped
    clipped = np.clip(away * 100.0, -panda.velocity_limit, panda.velocity_limit)
    assert fast.fallback == "none" and np.all(_jumps(fast.U, clipped) <= step + ROW_TOL)
    bad = planner.step(START, 0.25, _forecast(0.25), v_measured=np.full(7, np.nan))
    assert bad.outcome is Outcome.INVALID_MEASUREMENT and "v_measured joint" in bad.reason
    assert bad.fallback == "decelerate"
    with pytest.raises(ConfigError, match="v_measured has shape"):
        planner.step(START, 0.5, _forecast(0.5), v_measured=np.zeros(3))


def _visit(middle: np.ndarray, near: float = 0.3, leave: float = 2.5) -> HumanMotion:
    """A person walking at 1.2 m/s toward the arm's way (its shoulder down to ``near`` [m] from ``middle``, the EE
    path's midpoint), staying until ``leave`` [s], walking back (100 Hz, 6 s)."""
    times = np.arange(0.0, 6.0, 0.01)
    distance = np.maximum(2.0 - 1.2 * times, near) + 1.2 * np.clip(times - leave, 0.0, None)
    shoulder = middle[None] + distance[:, None] * np.array([0.0, 1.0, 0.0]) + [0.0, 0.0, 0.2]
    arm = shoulder[:, None, :] - np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.3], [0.0, 0.0, 0.55], [0.0, 0.0, 0.65]])
    return HumanMotion(times=times, joints=complete_skeleton(arm))


def test_executed_motion_keeps_the_acceleration_limits_through_stops_retreats_and_fallbacks(panda) -> None:
    """A person who walks into the arm's way and stays (the monitor's slow-downs and protective stops, then retreat
    windows) and injected solver failures (fallback plans), with the acceleration rows: sampled at the control rate,
    no tick's acceleration exceeds a_max (0 violations), the first tick of every plan changes the velocity by at most
    a_max / rate, and every solved plan keeps its rows against the velocity executed when it starts."""
    spec = ProblemSpec(horizon=3, n_goals=2, z_floor=0.0, acceleration_limits=True)
    problem = Problem(panda, spec)
    start, target = READY, panda.clamp(READY + 0.6)
    _, ee = positions(problem.fk, np.vstack([start, target]))
    task = Task(start, target, ee[1], ee[1][None, :] + [0.0, 0.3, 0.0], ee[1], 8)
    human = HumanSource(truth=_visit(0.5 * (ee[0] + ee[1])), predictor=HeldPredictor())
    solver = FlakySolver(WindowSolver(problem, SolverOptions(max_iter=40)), {1})
    planner = Planner(panda, UOLA_SKELETON, spec, task, {"goal": 10.0, "smoothness": 0.1}, PlannerSettings(), solver)
    steps = []
    loop = RecedingHorizon(planner, human, SimSettings(time_limit=4.0), on_window=lambda r, _q: steps.append(r))
    result = loop.run()
    rate, states = planner.settings.safety.rate, result.monitor["state"]
    times = np.asarray(result.monitor["times"])
    starts = [int(np.argmin(np.abs(times - record.time))) for record in steps]  # each plan's first tick
    assert any(states[i - 1] == STOPPED for i in starts[1:])  # a segment ended stopped: the next step retreats
    assert any(r.status.startswith("solve_failed") for r in steps) and {r.fallback for r in steps} > {"none"}
    q = np.asarray(result.monitor["q"])
    v = np.vstack([np.zeros((1, 7)), np.diff(q, axis=0) * rate])  # at rest before the first tick
    a = np.diff(v, axis=0) * rate
    assert np.sum(np.abs(a) > panda.acceleration_limit * (1 + 1e-9)) == 0
    assert np.max(np.abs(a) / panda.acceleration_limit) > 0.99  # the limits bind (stops, starts)
    for i, record in zip(starts, steps, strict=True):
        assert np.all(np.abs(v[i + 1] - v[i]) <= panda.acceleration_limit / rate * (1 + 1e-9))
        if record.fallback == "none":
            U = np.diff(record.plan_q, axis=0) / spec.dt
            assert np.all(_jumps(U, v[i]) <= panda.acceleration_limit * spec.dt + ROW_TOL)
