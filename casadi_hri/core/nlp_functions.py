"""The functions a compiled window solver loads by name: the NLP's cost, constraints and derivatives, built from
per-knot SX derivatives of :attr:`Problem.stage` mapped over the horizon (so the generated C holds one stage's
derivatives, whatever N is, and the Hessian is as cheap as the expanded (SX) one), plus the solver's helpers."""

from __future__ import annotations

import casadi as ca
import numpy as np

from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import OUTPUT_BOUND, helper_attributes


def bounded(expr: ca.SX | ca.MX) -> ca.SX | ca.MX:
    """``expr`` with each nonzero clipped to [-OUTPUT_BOUND, OUTPUT_BOUND] and NaN mapped to -OUTPUT_BOUND (C fmax)."""
    if isinstance(expr, ca.SX):  # on the nonzeros only: the structural zeros stay structural
        return ca.SX(expr.sparsity(), ca.fmin(ca.fmax(expr.nz[:], -OUTPUT_BOUND), OUTPUT_BOUND))
    return ca.fmin(ca.fmax(expr, -OUTPUT_BOUND), OUTPUT_BOUND)


def solver_functions(problem: Problem, backend: str) -> dict[str, ca.Function]:
    """The functions a compiled solver of ``backend`` loads by name, built stage-wise.

    ``nlp`` (the oracle), ``nlp_f``, ``nlp_g``, ``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l`` (and for fatrop
    ``nlp_grad``), plus the window solver's helpers (:func:`~casadi_hri.core.solver.helper_attributes`), with the inputs
    and outputs the backend's CasADi interface expects (Ipopt: the upper triangle of the Hessian, and the cost with
    its gradient; fatrop: the full Hessian with the Lagrangian gradient). Every cost, gradient and Hessian value goes
    through :func:`bounded`, so that the solver never sees a NaN or an Inf. The Lagrangian Hessian is block diagonal
    (the dynamics are linear): each block is the SX Hessian of one knot's
    ``lam_f * (sum(terms) + penalty) + lam_path' path`` over (x, u, s), plus that of ``lam_sep * separation``, which
    depends on (x, u) through y = x + dt u only and is taken over y (nq variables, not 2 nq: about half the
    instructions), evaluated through ``map``, so the code does not grow with N. With the acceleration limits, a
    stage's variables are (q, v, u, s): no cost or nonlinear row depends on v, so its gradient and Hessian entries
    are structural zeros, and the acceleration rows are linear.

    Args:
        problem: the symbolic problem.
        backend: "ipopt" or "fatrop"; it also fixes the constraint order.
    """
    s, nq, n_path, n_sep, ns = problem.spec, problem.robot.nq, problem.n_path, problem.n_sep, problem.n_slack
    N, size, nx, n_acc = s.horizon, problem.decision.stage_size, problem.decision.n_state, problem.n_acc
    x, u, slack = ca.SX.sym("x", nq), ca.SX.sym("u", nq), ca.SX.sym("s", ns)
    v = ca.SX.sym("v", nx - nq)  # the previous control (with the acceleration limits): no stage function reads it
    p_knot = ca.SX.sym("p_knot", problem.stage.size1_in("p_knot"))
    p_global = ca.SX.sym("p_global", problem.stage.size1_in("p_global"))
    lam_f, lam_path, lam_sep = ca.SX.sym("lam_f"), ca.SX.sym("lam_path", n_path), ca.SX.sym("lam_sep", n_sep)
    terms, path, separation, penalty = problem.stage(x, u, slack, p_knot, p_global)
    z, cost = ca.vertcat(x, v, u, slack), ca.sum1(terms) + penalty
    stage_args = [x, u, slack, p_knot, p_global]
    grad_stage = ca.Function("stage_grad", stage_args, [bounded(cost), bounded(ca.gradient(cost, z))])
    path_stage = ca.Function("stage_path", [x], [path])
    sep_stage = ca.Function("stage_sep", stage_args, [separation, ca.jacobian(separation, z)])
    lagrangian = lam_f * cost + (ca.dot(lam_path, path) if n_path else 0)
    hess = ca.hessian(lagrangian, z)[0]
    if n_sep and s.ssm:  # the rule's row depends on x and u apart (core/ssm.py)
        hess = hess + ca.hessian(ca.dot(lam_sep, separation), z)[0]
    elif n_sep:  # the separation row is h(x + dt u) + linear in s: its Hessian is T' H_y T, H_y taken over y alone
        y = ca.SX.sym("y", nq)
        row = problem.separation_row(y, *problem.separation_inputs(p_knot, p_global))
        hess_y = ca.substitute(ca.hessian(lam_sep[0] * row, y)[0], y, x + s.dt * u)
        T = ca.horzcat(ca.SX.eye(nq), ca.SX(nq, nx - nq), s.dt * ca.SX.eye(nq), ca.SX(nq, ns))
        hess = hess + ca.mtimes([T.T, hess_y, T])
    hess_stage = ca.Function("stage_hess", [*stage_args, lam_f, lam_path, lam_sep], [bounded(hess)])

    nlp = problem.solver_nlp(backend)
    w, p = nlp["x"], nlp["p"]
    lam_f_mx, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", len(problem.lbg))
    X, U, S, P_knot, P_global = problem.stage_inputs(w, p)
    order = problem.constraint_order(backend).tolist()

    costs, grads = grad_stage.map(s.knots, "serial")(X, U, S, P_knot, P_global)
    f = ca.sum2(costs)
    grad = ca.vertcat(ca.vec(grads[:, :N]), grads[:nx, N])  # stage order: (x_k, u_k, s_k) for k < N, then x_N

    gaps, accel = problem.linear_rows(w)
    # The gaps, path bounds and acceleration rows, then the separation rows with their stage-wise Jacobian blocks (AD
    # through the map would seed every decision variable), stacked and permuted into the problem's, then the
    # backend's, order.
    g_linear = ca.vec(ca.vertcat(gaps, path_stage.map(s.knots, "serial")(X)[:, 1:], accel))
    seps, sep_jacs = sep_stage.map(N, "serial")(X[:, :N], U[:, :N], S[:, :N], P_knot[:, :N], P_global[:, :N])
    sep_jac = (
        ca.horzcat(ca.diagcat(*ca.horzsplit(sep_jacs, size)), ca.MX(N * n_sep, nx)) if n_sep else ca.MX(0, w.numel())
    )
    width = nx + n_path + n_acc
    stacked = np.concatenate(
        [
            np.concatenate(
                [
                    k * width + np.arange(nx + n_path),
                    N * width + k * n_sep + np.arange(n_sep),
                    k * width + nx + n_path + np.arange(n_acc),
                ]
            )
            for k in range(N)
        ]
    )[order].tolist()  # problem row -> stacked row, in the backend's order
    g = ca.vertcat(g_linear, ca.vec(seps))[stacked]
    jac = ca.vertcat(ca.jacobian(g_linear, w), sep_jac)[stacked, :]

    lam_problem = ca.MX.zeros(len(order))
    lam_problem[order] = lam_g  # back to the problem's order: per stage k, gap k, path of knot k+1, separation k
    lam_rows = ca.reshape(lam_problem, nx + n_path + n_sep + n_acc, N)
    lam_knots = ca.horzcat(ca.MX.zeros(n_path, 1), lam_rows[nx : nx + n_path, :])
    lam_seps = ca.horzcat(lam_rows[nx + n_path : nx + n_path + n_sep, :], ca.MX.zeros(n_sep, 1))  # none at knot N
    lam_args = ca.repmat(lam_f_mx, 1, s.knots), lam_knots, lam_seps
    blocks = ca.horzsplit(hess_stage.map(s.knots, "serial")(X, U, S, P_knot, P_global, *lam_args), size)
    hess = ca.diagcat(*blocks[:N], blocks[N][:nx, :nx])

    xp, hess_in = ["x", "p"], ["x", "p", "lam_f", "lam_g"]
    functions = [
        ca.Function("nlp", [w, p], [nlp["f"], nlp["g"]], xp, ["f", "g"]),
        ca.Function("nlp_f", [w, p], [f], xp, ["f"]),
        ca.Function("nlp_g", [w, p], [g], xp, ["g"]),
        ca.Function("nlp_jac_g", [w, p], [g, jac], xp, ["g", "jac_g_x"]),
    ]
    if backend == "ipopt":
        functions += [
            ca.Function("nlp_grad_f", [w, p], [f, grad], xp, ["f", "grad_f_x"]),
            ca.Function("nlp_hess_l", [w, p, lam_f_mx, lam_g], [ca.triu(hess)], hess_in, ["triu_hess_gamma_x_x"]),
        ]
    else:
        grad_lagrangian = bounded(lam_f_mx * grad + ca.mtimes(jac.T, lam_g))
        grad_p = ca.gradient(lam_f_mx * nlp["f"] + ca.dot(lam_g, nlp["g"]), p)
        outputs = ["grad_gamma_x", "hess_gamma_x_x"]
        functions += [
            ca.Function("nlp_grad_f", [w, p], [grad], xp, ["grad_f_x"]),
            ca.Function("nlp_hess_l", [w, p, lam_f_mx, lam_g], [grad_lagrangian, hess], hess_in, outputs),
            # fatrop calls nlp_grad after the solve (for the multipliers).
            ca.Function(
                "nlp_grad",
                [w, p, lam_f_mx, lam_g],
                [f, g, grad_lagrangian, grad_p],
                hess_in,
                ["f", "g", "grad_gamma_x", "grad_gamma_p"],
            ),
        ]
    functions += [getattr(problem, attribute) for attribute in helper_attributes(problem).values()]
    return {function.name(): function for function in functions}
