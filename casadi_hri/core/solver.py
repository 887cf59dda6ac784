"""Solving one planning window: initial guess, warm start, screening, status and per-term cost breakdown.

Over 400 lines because one window's solve (input checks, warm start, the separation's screening, statuses) is one
sequence that reads best in one place, with the options and parameter ranges it enforces.
"""

from __future__ import annotations

import ctypes
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from casadi_hri.core.bound_function import BoundFunction
from casadi_hri.core.problem import Problem
from casadi_hri.core.screening import SCREEN_SOLVES, SphereScreen
from casadi_hri.core.separation import SEPARATION_FATROP_OPTIONS
from casadi_hri.core.spec import ProblemSpec
from casadi_hri.exceptions import ConfigError

BACKENDS = ("ipopt", "fatrop")
DEFAULT_BACKEND = "fatrop"  # faster than compiled Ipopt at the same cost (results/bench.md)
# Per-backend defaults of the options left at None. fatrop's: the fewest iterations with the mean cost within 0.1 %
# of converged Ipopt and no window worse than 1 % on the paper windows (scripts/fatrop_options.py ->
# results/fatrop_options.md); None leaves the solver's own default.
BACKEND_DEFAULTS: dict[str, dict[str, float | None]] = {
    "ipopt": {"tol": 1e-6, "mu_init": None},
    "fatrop": {"tol": 1e-3, "mu_init": 1e-3},
}
_ACCUMULATED_STATS = ("n_call_", "t_wall_", "t_proc_")
# Every output of the compiled NLP functions is clipped to [-OUTPUT_BOUND, OUTPUT_BOUND] (NaN to the lower bound):
# fatrop's inertia correction never ends on a non-finite KKT matrix (issue 15). Legitimate values stay below 1e11.
OUTPUT_BOUND = 1e15
MAX_STATE = 1e12  # largest |entry| of a state, terminal state or initial guess a solve accepts [rad]
RTI_STEPS = (1, 2)  # SQP steps per window of the real-time-iteration mode
# What sqpmethod returns after its steps: the plan is a usable RTI plan (its limits are then enforced by the loop).
RTI_STATUSES = ("Solve_Succeeded", "Maximum_Iterations_Exceeded")
# The helper functions a window solver carries besides the NLP (compiled into the same library): the per-window
# parameters (Problem.window_function) and the safety filter's limit and table rules (Problem.filter_function).
HELPERS = {"window_parameters": "window_function", "plan_filter": "filter_function"}
# The compiled library counts the evaluations of its Lagrangian Hessian here, one per solver iteration
# (casadi_hri.core.codegen.generate_c; tests/test_codegen.py checks it against the solver's iter_count).
HESSIAN_COUNTER = "casadi_hri_hessians"
SEPARATION_UNVERIFIED = "separation_unverified"  # the status of a plan that screening could not verify
# fatrop's nlpsol raises (error_on_fail) when a solve does not converge.
NLPSOL_FAILED = "nlpsol process failed"
# casadi runs Ipopt's intermediate callback at the iterations that are multiples of this step: only at iteration 0.
_CALLBACK_STEP = 2**30


@dataclass(frozen=True)
class SolverOptions:
    """Numerical options of the window solver.

    Attributes:
        backend: "ipopt" or "fatrop".
        max_iter: iteration limit per window.
        ssm_max_iter: iteration limit per window of a problem with the speed-and-separation rows
            (``ProblemSpec.ssm``). Its windows need more: the first terminal window of paper-120 (a 5.8 rad wrist
            turn under the rule) took 488 fatrop iterations; at 200 it and the next fell back, and the arm reached
            the goal 1 s later (5.75 s against 4.76 s).
        tol: convergence tolerance (None: the backend's default in :data:`BACKEND_DEFAULTS`).
        mu_init: initial barrier parameter (None: the backend's default in :data:`BACKEND_DEFAULTS`).
        warm_start_duals: pass the previous multipliers to Ipopt (``warm_start_init_point``).
        rti_steps: 0, or the SQP steps per window of the real-time-iteration mode (:class:`RTISolver`, backend
            fatrop for the windows it solves to convergence).
        max_wall_time: wall-clock limit of one Ipopt solve [s]. fatrop has no such option: its solves are bounded by
            ``max_iter`` (which it honours, see :class:`WindowSolver`) and by finite function values
            (:data:`OUTPUT_BOUND`, the layout's parameter ranges).
    """

    backend: str = DEFAULT_BACKEND
    max_iter: int = 200
    ssm_max_iter: int = 500
    tol: float | None = None
    warm_start_duals: bool = False
    max_wall_time: float = 1.0
    mu_init: float | None = None
    rti_steps: int = 0

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"unknown solver {self.backend!r}; allowed: {list(BACKENDS)}")
        for name, default in BACKEND_DEFAULTS[self.backend].items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)
        if self.mu_init is not None and not (isinstance(self.mu_init, int | float) and 0 < self.mu_init < math.inf):
            raise ConfigError(f"mu_init must be > 0, got {self.mu_init!r}")
        for name in ("max_iter", "ssm_max_iter"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        if not (isinstance(self.tol, int | float) and math.isfinite(self.tol) and self.tol > 0):
            raise ConfigError(f"tol must be > 0, got {self.tol!r}")
        if self.rti_steps not in (0, *RTI_STEPS):
            raise ConfigError(f"rti_steps must be 0 (off) or one of {list(RTI_STEPS)}, got {self.rti_steps!r}")
        if self.rti_steps and self.backend != "fatrop":
            raise ConfigError(
                f"the real-time-iteration mode solves its first and terminal windows with fatrop, not {self.backend!r}"
            )
        if not (isinstance(self.max_wall_time, int | float) and self.max_wall_time > 0):
            raise ConfigError(f"max_wall_time must be > 0 seconds, got {self.max_wall_time!r}")

    def iteration_limit(self, spec: ProblemSpec) -> int:
        """The iteration limit per window of a problem of this spec: ``ssm_max_iter`` with the SSM rows, else
        ``max_iter``."""
        return self.ssm_max_iter if spec.ssm else self.max_iter

    def nlpsol_options(self, expand: bool) -> dict:
        """The ``casadi.nlpsol`` options dict for this backend."""
        # The planner never uses the multipliers of the parameters: do not compute them.
        opts: dict = {"print_time": False, "error_on_fail": False, "calc_lam_p": False}
        if expand:
            opts["expand"] = True
        if self.backend == "ipopt":
            # Nor Ipopt's per-iteration callback, whose copies of the iterate feed only the iteration history.
            opts["iteration_callback_step"] = _CALLBACK_STEP
            opts["ipopt"] = {
                "print_level": 0,
                "sb": "yes",
                "max_iter": self.max_iter,
                "tol": self.tol,
                "max_wall_time": float(self.max_wall_time),
                "hessian_approximation": "exact",
                "warm_start_init_point": "yes" if self.warm_start_duals else "no",
                # Refine a linear solve only when its residual asks for it (max_refinement_steps still applies).
                "min_refinement_steps": 0,
            }
            solver = opts["ipopt"]
        else:
            opts["fatrop"] = solver = {"print_level": 0, "max_iter": self.max_iter, "tol": self.tol}
            opts["structure_detection"] = "auto"
            opts["error_on_fail"] = True  # a solve that does not converge raises (WindowSolver.solve catches it)
        if self.mu_init is not None:
            solver["mu_init"] = float(self.mu_init)
        return opts


def problem_nlpsol_options(problem: Problem, options: SolverOptions, expand: bool) -> dict:
    """``options.nlpsol_options`` with the problem's iteration limit (:meth:`SolverOptions.iteration_limit`),
    fatrop's ``equality`` flags (in its order) and SEPARATION_FATROP_OPTIONS if due."""
    opts = options.nlpsol_options(expand)
    opts[options.backend]["max_iter"] = options.iteration_limit(problem.spec)
    if options.backend == "fatrop":
        order = problem.constraint_order("fatrop")
        opts["equality"] = [bool(e) for e in (problem.lbg == problem.ubg)[order]]
        opts["fatrop"].update(SEPARATION_FATROP_OPTIONS if problem.spec.separation else {})
    return opts


@dataclass(frozen=True, eq=False)
class PlanResult:
    """The outcome of one window solve.

    Attributes:
        status: the solver's return status string.
        success: whether the solver converged.
        X: states (N+1, nq) [rad].
        U: controls (N, nq) [rad/s].
        cost: total weighted cost [-].
        iterations: solver iterations.
        wall_time: wall-clock time of the solver call [s].
        lam_x: bound multipliers (for warm starts).
        lam_g: constraint multipliers in the problem's constraint order (for warm starts).
    """

    status: str
    success: bool
    X: np.ndarray
    U: np.ndarray
    cost: float
    iterations: int
    wall_time: float
    lam_x: np.ndarray = field(repr=False)
    lam_g: np.ndarray = field(repr=False)


def helper_attributes(problem: Problem) -> dict[str, str]:
    """The problem's helper Functions by name: :data:`HELPERS`, with the separation also its ``separation_screen``."""
    return HELPERS | ({"separation_screen": "screen_function"} if problem.spec.separation else {})


def helper_functions(problem: Problem, library: str | None = None) -> dict[str, ca.Function]:
    """The :func:`helper_attributes` by name: loaded from a compiled ``library``, or the problem's SX Functions."""
    return {
        name: ca.external(name, library) if library is not None else getattr(problem, attribute)
        for name, attribute in helper_attributes(problem).items()
    }


def interrupted(error: BaseException) -> bool:
    """Whether an error raised through the solver's C code carries a Ctrl-C."""
    chained = (error.__cause__, error.__context__)
    return any(isinstance(e, KeyboardInterrupt) for e in chained) or "KeyboardInterrupt" in str(error)


def _evaluate(call: BoundFunction) -> bool:
    """Run the solver: False when fatrop's error_on_fail reports a solve that ran and did not converge."""
    try:
        call.evaluate()
        return True
    except RuntimeError as e:
        if NLPSOL_FAILED not in str(e) or "KeyboardInterrupt" in str(e):
            raise
        return False


class WindowSolver:
    """Solves the window NLP of a :class:`Problem` with Ipopt or fatrop.

    Each pattern of fixed bounds (x0 only, or x0 and a terminal x_N) gets its own bound call on ``nlpsol``: a fatrop
    memory that has solved with one pattern ignores every option (``max_iter``, ``tol``...) after it has solved with
    another (casadi 3.8 / fatrop 1.1.8, tests/test_solver.py), and one memory per pattern never switches. A solver
    therefore owns its ``nlpsol``: reuse the solver (or its :class:`~casadi_hri.planner.planner.Planner`) across
    runs, never its ``nlpsol`` in another solver.

    Args:
        problem: the symbolic problem.
        options: numerical options.
        nlpsol: a ready solver Function (for example a compiled one from :mod:`casadi_hri.core.codegen`); when None, an
            interpreted solver is built from the expanded (SX) problem.
        library: the compiled library the :data:`HELPERS` are loaded from (:mod:`casadi_hri.core.codegen` puts them
            beside the NLP functions; with that library's fatrop ``nlpsol``, also its Hessian counter); when None,
            they are the problem's SX Functions (casadi's virtual machine).

    Attributes:
        helpers: the :data:`HELPERS` Functions by name.
    """

    def __init__(
        self,
        problem: Problem,
        options: SolverOptions | None = None,
        nlpsol: ca.Function | None = None,
        library: str | None = None,
    ):
        self.problem = problem
        self.helpers = helper_functions(problem, library)
        screen = self.helpers.get("separation_screen")
        self._screen = SphereScreen(problem, screen) if screen is not None else None
        self.options = options or SolverOptions()
        backend, given = self.options.backend, nlpsol is not None
        if nlpsol is None:
            nlpsol = ca.nlpsol(
                "window", backend, problem.solver_nlp(backend), problem_nlpsol_options(problem, self.options, True)
            )
        self.nlpsol = nlpsol
        # fatrop from the compiled library: the library's Hessian counter gives the iterations of a converged solve
        # (not the RTI's SQP, whose steps evaluate the same Hessian).
        counted = library is not None and given and nlpsol.class_name() == "FatropInterface"
        self._hessians = ctypes.c_ulonglong.in_dll(ctypes.CDLL(library), HESSIAN_COUNTER) if counted else None
        self._order = problem.constraint_order(backend)  # the solver sees g[order]
        self._from_backend = np.argsort(self._order)  # g = g_backend[_from_backend]
        self._dual_guess: dict[bool, bool] = {}  # per bound call: whether its multiplier guesses may be nonzero
        self._breakdown = problem.breakdown.expand()
        self._calls: dict[bool, BoundFunction] = {}  # by pattern of fixed bounds: terminal knot fixed or not
        self._raw: dict[bool, dict] = {}  # per bound call: its statistics after its last solve (accumulated)
        self._last: tuple[dict, dict] = ({}, {})  # the raw statistics after and before the last solve
        self._pending: bool | None = None  # the bound call whose last solve's statistics were not fetched yet
        self._p_lower, self._p_upper = problem.layout.bounds()
        # Where X (N+1, nq) and U (N, nq) sit in the decision vector: copied in and out by index, without temporaries.
        index = np.arange(problem.decision.size)
        self._x_index, self._u_index = (part.astype(int) for part in problem.decision.split(index))
        # With the acceleration limits, the previous controls v_k (v_0 the measured velocity, v_{k+1} = u_k).
        self._v_index = problem.decision.velocities_of(index).astype(int) if problem.n_acc else None
        self._terminal = problem.terminal_slice
        self._nq = problem.robot.nq
        self.last_inputs: dict[str, np.ndarray] = {}  # the solver's inputs at the last call (overwritten by the next)

    @property
    def stats(self) -> dict:
        """The solver's statistics of the last solve (iterations, status, timers [s]); empty if it did not run.

        casadi adds a bound call's counters and timers up over its solves: this is the last solve's share (fetched on
        demand: a converged compiled-fatrop solve does not fetch them; read after it, they cover the solves of its
        bound call since they were last fetched).
        """
        if self._pending is not None:
            self._fetch(self._pending)
        raw, before = self._last
        return {**raw, **{k: v - before.get(k, 0) for k, v in raw.items() if k.startswith(_ACCUMULATED_STATS)}}

    def _fetch(self, terminal: bool) -> dict:
        """The raw (accumulated) statistics of a bound call, now; they become the last solve's."""
        stats = self._calls[terminal].stats()
        self._last, self._raw[terminal], self._pending = (stats, self._raw.get(terminal, {})), stats, None
        return stats

    def _call(self, terminal: bool) -> BoundFunction:
        """The bound call of one pattern of fixed bounds, its constant inputs written once (made on first use)."""
        call = self._calls.get(terminal)
        if call is None:
            call = self._calls[terminal] = BoundFunction(self.nlpsol)
            inputs, problem = call.inputs, self.problem
            inputs["lbx"][:], inputs["ubx"][:] = problem.bounds(np.zeros(self._nq))
            inputs["lbg"][:], inputs["ubg"][:] = problem.lbg[self._order], problem.ubg[self._order]
        return call

    def initial_guess(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A guess that holds the arm still at x0: X (N+1, nq), U (N, nq)."""
        N = self.problem.spec.horizon
        return np.tile(x0, (N + 1, 1)), np.zeros((N, len(x0)))

    def _invalid_input(
        self, w0: np.ndarray, p: np.ndarray, x_terminal: np.ndarray | None, p_in: np.ndarray, v0: np.ndarray | None
    ) -> str:
        """Why a solve must not start ("" when it may): a NaN or Inf, or a parameter out of its range (the layout's).

        Writes p into the solver's input ``p_in`` clipped into the ranges: p is inside them exactly when it comes out
        unchanged (a NaN stays NaN, which equals nothing).
        """
        # A sum is NaN or Inf when an entry is (or, conservatively, when finite entries beyond ~1e306 overflow it).
        if not (math.isfinite(w0.sum()) and (x_terminal is None or math.isfinite(x_terminal.sum()))):
            return "invalid_input: non-finite state or initial guess"
        if v0 is not None and not np.abs(v0).max() <= MAX_STATE:
            return f"invalid_input: the measured velocity v0 is not finite within +-{MAX_STATE:g}"
        # Beyond ~1e154, squares overflow inside fatrop, which then never returns (issue 28).
        if np.abs(w0).max() > MAX_STATE or (x_terminal is not None and np.abs(x_terminal).max() > MAX_STATE):
            return f"invalid_input: state or initial guess beyond +-{MAX_STATE:g}"
        if p is p_in:  # the solver's own input given back (last_inputs["p"]): compare against a copy
            p = p.copy()
        np.minimum(np.maximum(p, self._p_lower, out=p_in), self._p_upper, out=p_in)
        if (p_in == p).all():
            return ""
        inside = (p >= self._p_lower) & (p <= self._p_upper)  # False for NaN
        layout = self.problem.layout
        name = next(n for n in layout.names if not np.all(inside[layout.slice(n)]))
        low, high = layout.range(name)
        return f"invalid_input: parameter {name!r} is NaN or outside [{low:g}, {high:g}]"

    def solve(
        self,
        x0: np.ndarray,
        p: np.ndarray,
        guess: tuple[np.ndarray, np.ndarray] | None = None,
        duals: tuple[np.ndarray, np.ndarray] | None = None,
        x_terminal: np.ndarray | None = None,
        v0: np.ndarray | None = None,
    ) -> PlanResult:
        """Solve the window from the measured state x0 with packed parameters p.

        Inputs with a NaN or Inf, or parameters outside their ranges (``ParameterLayout.range``), are not given to
        the solver: the result then has ``success`` False and a status ``invalid_input: ...``.

        Args:
            x0: measured joint positions (nq,) [rad], within the position limits.
            p: packed parameter vector (``problem.layout.pack``).
            guess: (X, U) initial guess, e.g. the previous plan shifted; default: hold still.
            duals: (lam_x, lam_g) multipliers of a previous solve, used when ``warm_start_duals`` is set.
            x_terminal: when given, the last knot is fixed to it (a terminal constraint, through the bounds) [rad].
            v0: the measured joint velocity (nq,) [rad/s] that the first control's acceleration row is against
                (with ``ProblemSpec.acceleration_limits``; default 0, at rest; ignored without).
        """
        terminal = x_terminal is not None
        call = self._call(terminal)
        args, out, nq = call.inputs, call.outputs, self._nq
        lbx, ubx, w0 = args["lbx"], args["ubx"], args["x0"]
        if guess is None:
            w0[self._x_index], w0[self._u_index] = x0, 0.0
        else:
            w0[self._x_index], w0[self._u_index] = guess
            w0[:nq] = x0
        lbx[:nq] = ubx[:nq] = x0  # x0 leads the stage-wise vector ...
        if terminal:
            lbx[self._terminal] = ubx[self._terminal] = x_terminal  # ... and xN closes it
        if self._v_index is not None:  # v_0 = the measured velocity, v_{k+1} = u_k
            v0 = np.zeros(nq) if v0 is None else np.asarray(v0, dtype=float)
            lbx[nq : 2 * nq] = ubx[nq : 2 * nq] = w0[self._v_index[0]] = v0
            w0[self._v_index[1:]] = w0[self._u_index]
        else:
            v0 = None
        invalid = self._invalid_input(w0, p, x_terminal, args["p"], v0)  # (and writes p)
        if invalid:
            self._last, self._pending = ({}, {}), None
            w = np.clip(np.nan_to_num(w0), lbx, ubx)
            X, U = w[self._x_index], w[self._u_index]
            return PlanResult(invalid, False, X, U, math.nan, 0, 0.0, np.zeros(len(w)), np.zeros(len(self._order)))
        np.minimum(np.maximum(w0, lbx, out=w0), ubx, out=w0)  # np.clip without its Python overhead
        if duals is not None and self.options.warm_start_duals:
            args["lam_x0"][:], args["lam_g0"][:] = duals[0], np.asarray(duals[1])[self._order]
            self._dual_guess[terminal] = True
        elif self._dual_guess.get(terminal, True):  # zero (the bound call's arrays start at zero)
            args["lam_x0"].fill(0.0)
            args["lam_g0"].fill(0.0)
            self._dual_guess[terminal] = False
        self.last_inputs = args
        x = out["x"]
        x.fill(np.nan)  # a solver that fails before writing its result must not return the previous one
        screen, earlier, unverified = self._screen, 0, False  # earlier: iterations of the solves before the last
        if screen is not None:
            screen.select(w0, args["p"])
        hessians = self._hessians.value if self._hessians is not None else 0
        start = time.perf_counter()
        converged = _evaluate(call)
        for solves in range(1, SCREEN_SOLVES + 1 if screen is not None else 0):
            if not converged or screen.verified(x, args["p"]):
                break
            if solves == SCREEN_SOLVES:
                unverified = True
                break
            if self._hessians is not None:
                earlier = self._hessians.value - hessians
            else:
                earlier += int(self._fetch(terminal).get("iter_count", 0))
            screen.select(x, args["p"])  # the spheres nearest to this plan, from this plan
            w0[:] = x
            converged = _evaluate(call)
        wall = time.perf_counter() - start
        lam_g = out["lam_g"][self._from_backend]
        cost = float(out["f"][0])
        # A clipped objective (OUTPUT_BOUND) means the solver saw a NaN or an overflow: never a success.
        finite = abs(cost) < OUTPUT_BOUND and math.isfinite(x.sum())  # (a sum: see _invalid_input)
        if converged and finite and self._hessians is not None:
            self._pending = terminal
            success, iterations, status = True, self._hessians.value - hessians, "Solve_Succeeded"
        else:
            stats = self._fetch(terminal)
            success = bool(stats.get("success", False)) and finite
            iterations = earlier + int(stats.get("iter_count", -1))
            status = self._status(str(stats.get("return_status", "unknown")), success, iterations)
        if unverified:  # a sphere the rows left out is still nearer: not a plan of the constrained problem
            success, status = False, SEPARATION_UNVERIFIED
        return PlanResult(
            status=status,
            success=success,
            X=x[self._x_index],
            U=x[self._u_index],
            cost=cost,
            iterations=iterations,
            wall_time=wall,
            lam_x=out["lam_x"].copy(),
            lam_g=lam_g,
        )

    def _status(self, raw: str, success: bool, iterations: int) -> str:
        """The solver's status in Ipopt's words: fatrop reports bare return codes ("0" converged)."""
        if self.options.backend != "fatrop" or not raw.lstrip("-").isdigit():
            return raw
        if success:
            return "Solve_Succeeded"
        if iterations >= self.options.iteration_limit(self.problem.spec):
            return "Maximum_Iterations_Exceeded"
        return f"fatrop_return_code_{raw}"

    def cost_breakdown(self, plan: PlanResult, p: np.ndarray) -> dict[str, float]:
        """The weighted cost [-] of each term of a plan, by name (reporting only: not needed to emit the plan)."""
        terms = np.asarray(self._breakdown(self.problem.decision.join(plan.X, plan.U), p)).ravel()
        return {name: float(v) for name, v in zip(self.problem.spec.terms, terms, strict=True)}
