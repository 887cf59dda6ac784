"""The window solver and the bound call against a plain nlpsol call."""

from __future__ import annotations

import numpy as np

from casadi_hri.core.problem import Problem
from casadi_hri.sim.scenario import load_scenario


def test_window_solver_matches_a_plain_call_and_reports_per_solve_stats():
    """The FunctionBuffer path returns what a plain ``nlpsol(**args)`` call returns, and its stats are per solve
    (casadi accumulates the buffer's call counters and timers over solves)."""
    from casadi_hri.core.solver import WindowSolver
    from casadi_hri.sim.loop import RecedingHorizon
    from casadi_hri.sim.planners import make_planner

    scenario = load_scenario("default")
    problem = Problem(scenario.robot, scenario.spec)
    solver = WindowSolver(problem)
    loop = RecedingHorizon(make_planner(scenario, solver), scenario.human, scenario.sim)
    q = np.asarray(scenario.task.start, dtype=float)
    p = loop.pack(q, 0, *loop.predict(scenario.human.start_time))
    first = solver.solve(q, p)
    first_stats = dict(solver.stats)
    second = solver.solve(q, p)
    assert first.success and second.success and first.iterations == second.iterations > 0
    for key in ("n_call_nlp_f", "n_call_nlp_hess_l"):
        assert solver.stats[key] == first_stats[key] > 0
    functions = sum(v for k, v in solver.stats.items() if k.startswith("t_wall_nlp_"))
    assert 0 < functions < second.wall_time

    lbx, ubx = problem.bounds(q, None)
    plain = solver.nlpsol(
        x0=np.clip(problem.decision.join(*solver.initial_guess(q)), lbx, ubx),
        p=p,
        lbx=lbx,
        ubx=ubx,
        lbg=problem.lbg[problem.constraint_order(solver.options.backend)],
        ubg=problem.ubg[problem.constraint_order(solver.options.backend)],
    )
    np.testing.assert_array_equal(problem.decision.join(second.X, second.U), np.asarray(plain["x"]).ravel())
    assert second.cost == float(plain["f"])


def test_bound_function_matches_a_plain_call():
    import casadi as ca

    from casadi_hri.core.bound_function import BoundFunction

    x, y = ca.SX.sym("x", 2, 3), ca.SX.sym("y")
    f = ca.Function("f", [x, y], [x * y, ca.sum1(x)], ["x", "y"], ["a", "b"])
    bound = BoundFunction(f)
    X = np.arange(6.0).reshape(2, 3)
    bound.inputs["x"][:] = X.ravel(order="F")  # column-major
    for y_value in (2.0, 3.0):  # the arrays stay bound: a second call sees the new input
        bound.inputs["y"][:] = y_value
        bound()
        np.testing.assert_array_equal(bound.outputs["a"].reshape(3, 2).T, np.asarray(f(X, y_value)[0]))
        np.testing.assert_array_equal(bound.outputs["b"], X.sum(axis=0))
