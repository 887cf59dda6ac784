"""The one place that builds a window solver for a problem: compiled (from the codegen cache, with its helpers) or
interpreted, converged or real-time iteration; and the problem of a chosen structure that ``codegen`` compiles."""

from __future__ import annotations

from pathlib import Path

import casadi as ca

from casadi_hri.core.codegen import Artifact, build_artifact, compiled_library, load_nlpsol
from casadi_hri.core.problem import HEAD_JOINT, Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.core.rti_solver import RTISolver, sqp_options
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import UOLA_SKELETON


def human_joint_subset(count: int) -> tuple[str, ...]:
    """``count`` points of the UOLA skeleton preset: the head (the visibility term needs it), then the others in order.

    Raises:
        ConfigError: ``count`` is not between 1 and the preset's size.
    """
    names = UOLA_SKELETON.points
    if not 1 <= count <= len(names):
        raise ConfigError(f"the number of human joints must be in 1..{len(names)}, got {count}")
    others = [name for name in names if name != HEAD_JOINT]
    chosen = {HEAD_JOINT, *others[: count - 1]}
    return tuple(name for name in names if name in chosen)


def synthetic_problem(robot: str, horizon: int, dt: float, human_joints: int, data_dir: Path | None = None) -> Problem:
    """The problem of a robot with a chosen structure (no task needed): what ``codegen --robot`` compiles.

    Args:
        robot: robot name or TOML path (the iiwa14 needs ``data_dir``).
        horizon: number of intervals N.
        dt: knot spacing [s].
        human_joints: number of predicted human joints (see :func:`human_joint_subset`).
        data_dir: the shared data folder.
    """
    spec = ProblemSpec(horizon=horizon, dt=dt, human_joints=human_joint_subset(human_joints))
    return Problem(load_robot(robot, data_dir), spec)


def rti_nlpsol(problem: Problem, options: SolverOptions, artifact: Artifact | None = None) -> ca.Function:
    """The SQP Function of the real-time-iteration mode; with a compiled fatrop ``artifact``, its Jacobian and
    Hessian are that library's (loaded with ``casadi.external``), else casadi's from the expanded problem."""
    nlp = problem.solver_nlp("fatrop")
    opts = sqp_options(options.rti_steps)
    if artifact is not None:
        library = {
            name: ca.external(name, artifact.path) for name in ("nlp_f", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
        }
        x, p = nlp["x"], nlp["p"]
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp["g"].shape[0])
        g, jac = library["nlp_jac_g"](x, p)
        f, grad = library["nlp_f"](x, p), library["nlp_grad_f"](x, p)
        opts["jac_fg"] = ca.Function("jac_fg", [x, p], [f, grad, g, jac], ["x", "p"], ["f", "grad_f_x", "g", "jac_g_x"])
        hess = library["nlp_hess_l"](x, p, lam_f, lam_g)[1]
        names = ["x", "p", "lam_f", "lam_g"]
        opts["hess_lag"] = ca.Function("hess_lag", [x, p, lam_f, lam_g], [hess], names, ["hess_gamma_x_x"])
    return ca.nlpsol("rti", "sqpmethod", nlp, opts)


def make_solver(problem: Problem, options: SolverOptions | None = None, codegen: bool = True, **kw) -> WindowSolver:
    """The window solver of ``problem``: the one factory every floor above the core gets its solvers from (through
    :class:`~casadi_hri.planner.planner.Planner`).

    Args:
        problem: the symbolic problem.
        options: solver options (default :class:`SolverOptions`); ``rti_steps`` makes an :class:`RTISolver`.
        codegen: compiled (from the codegen cache, built on first use, its helpers loaded from the same library), or
            interpreted (the expanded SX problem, the helpers on casadi's virtual machine).
        kw: the keyword arguments of :func:`~casadi_hri.core.codegen.build_artifact` (flags, compiler, cache_dir,
            progress).

    Raises:
        CodegenError: no compiler, the compiler failed, or the artifact does not load.
    """
    options = options or SolverOptions()
    if not options.rti_steps:
        if not codegen:
            return WindowSolver(problem, options)
        nlpsol, artifact = compiled_library(problem, options, **kw)
        return WindowSolver(problem, options, nlpsol, artifact.path)
    if not codegen:
        return RTISolver(problem, options, WindowSolver(problem, options), rti_nlpsol(problem, options))
    artifact, _ = build_artifact(problem, options, **kw)
    converged = WindowSolver(problem, options, load_nlpsol(problem, options, artifact), artifact.path)
    return RTISolver(problem, options, converged, rti_nlpsol(problem, options, artifact), artifact.path)
