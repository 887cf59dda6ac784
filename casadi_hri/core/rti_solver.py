"""The real-time-iteration window solver (``--solver rti``): one or two SQP steps per window from the warm start,
the first and the terminal windows solved to convergence."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np

from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import OUTPUT_BOUND, RTI_STATUSES, PlanResult, SolverOptions, WindowSolver


def sqp_options(steps: int) -> dict:
    """``casadi.nlpsol`` options of the real-time-iteration SQP: ``steps`` full steps of qrqp on the exact Hessian
    convexified by eigenvalue clipping (without it, the indefinite Hessian of these costs gives QP steps that raise
    the cost: scripts and numbers in results/bench.md)."""
    quiet = {"print_iter": False, "print_header": False, "error_on_fail": False}
    return {
        "print_time": False,
        "error_on_fail": False,
        "calc_lam_p": False,
        "expand": True,
        "qpsol": "qrqp",
        "qpsol_options": quiet,
        "max_iter": steps,
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "convexify_strategy": "eigen-clip",
        "convexify_margin": 1e-4,
    }


class RTISolver(WindowSolver):
    """Real-time iteration (SQP-RTI, as acados): ``options.rti_steps`` SQP steps from the warm start per window.

    The first window (no warm start) and a terminal window (x_N fixed) are solved to convergence by ``converged``.
    A plan is a success when the steps ended with a finite plan; the loop then filters it like any other plan.

    Args:
        problem: the symbolic problem.
        options: options with ``rti_steps`` set.
        converged: the converged window solver (fatrop).
        sqp: the SQP Function (``casadi.nlpsol`` "sqpmethod" with :func:`sqp_options`, constraints in fatrop's order).
        library: the compiled library of the helpers (see :class:`WindowSolver`).
    """

    def __init__(
        self,
        problem: Problem,
        options: SolverOptions,
        converged: WindowSolver,
        sqp: ca.Function,
        library: str | None = None,
    ) -> None:
        super().__init__(problem, options, sqp, library)
        self.converged = converged
        self._delegated = False  # whether the last window went to ``converged``

    @property
    def stats(self) -> dict:
        """The statistics of the last window's solve (the SQP's or the converged solver's)."""
        return self.converged.stats if self._delegated else super().stats

    def solve(self, x0: np.ndarray, p: np.ndarray, guess=None, duals=None, x_terminal=None, v0=None) -> PlanResult:
        """As :meth:`WindowSolver.solve`: converged without a guess or with ``x_terminal``, else the SQP steps."""
        if guess is None or x_terminal is not None:
            plan = self.converged.solve(x0, p, guess, duals, x_terminal, v0)
            self._delegated, self.last_inputs = True, self.converged.last_inputs
            return plan
        self._delegated = False
        plan = super().solve(x0, p, guess, duals, x_terminal, v0)
        usable = plan.status in RTI_STATUSES and bool(np.isfinite(plan.X).all()) and abs(plan.cost) < OUTPUT_BOUND
        return replace(plan, success=usable)
