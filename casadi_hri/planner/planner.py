"""The planner as a library: ``Planner.step(q_measured, t, forecast) -> Step``, called by a robot's own loop.

Over 400 lines because :class:`Planner` is one state machine (pending plan, warm start, fallback chain, filter)
whose checks at construction and at the first step belong beside the state they protect.

A :class:`Planner` owns everything between a measured joint state plus a human forecast and the command sent to
the robot: parameter packing, the warm start, the pending plan, the fallback chain and the safety filter. The
simulated loop (:mod:`casadi_hri.sim.loop`) calls the same ``step``.

Degraded mode (the safety invariant of DESIGN.md):

1. A step whose forecast is missing or unusable (NaN, a covariance that is not positive definite: status
   ``prediction_failed: ...``) or whose solve fails (any non-converged status, or the solver call raises:
   ``solve_failed: ...``) reuses the previous solved plan, shifted by the knots executed since (fallback
   ``shifted_plan``).
2. When that plan runs out, the arm decelerates: its velocity falls linearly to zero over ``stop_knots`` knots,
   then holds at rest (fallback ``decelerate``).
3. Every plan, solved or fallback, passes the safety filter (:class:`~casadi_hri.safety.filter.SafetyFilter`,
   ``Planner.filter``): the rules of ``safety.limits.enforce_limits`` clip each velocity to the velocity limits and
   to what keeps the next knot inside the position limits, then integrate from the measured state, and a plan that
   would take a distance point below the table plane is held before it (one generated call, compiled with the
   solver's library: :mod:`casadi_hri.core.plan_filter`). Between steps, the robot's control loop runs the
   speed-and-separation monitor on the emitted plan at the control rate, from the measured person, within the
   acceleration limits (:meth:`Planner.command` each tick; the simulated loop runs the same governor).

Structural mistakes (a forecast of the wrong number of points, a goal set of the wrong size, unknown weights, a
start outside the limits) can never succeed: they raise :class:`~casadi_hri.exceptions.ConfigError` at once.
Interrupts (Ctrl-C) are never turned into a status.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from functools import partial

import numpy as np

from casadi_hri.core.bound_function import BoundFunction
from casadi_hri.core.codegen import make_solver
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import Robot
from casadi_hri.core.solver import SolverOptions, WindowSolver, helper_functions
from casadi_hri.exceptions import CasadiHriError, ConfigError, ParameterError
from casadi_hri.human.model import HumanModel
from casadi_hri.planner.forecast import Forecast, positive_definite
from casadi_hri.planner.step import Step, Tracking, decelerate
from casadi_hri.planner.task import LoopSettings, Task
from casadi_hri.safety.filter import SafetyFilter
from casadi_hri.safety.governor import Command
from casadi_hri.safety.monitor import STOPPED

NOT_FINITE = "prediction_failed: prediction contains NaN or Inf"
NOT_POSITIVE_DEFINITE = "prediction_failed: prediction has a covariance that is not positive definite"
RETREAT_TERMS = ("distance", "smoothness")  # the cost terms of a retreat plan (Planner.step(retreat=True))
NOMINAL_TABLE_KNOTS = 10_000  # a task of at most this many knots (plus N) keeps its nominal line as a table
TERMINAL_REACH = 0.5  # the terminal phase starts when the joint line to the target needs <= this share of the limits


def _interrupted(error: BaseException) -> bool:
    """Whether an error raised through the solver's C code carries a Ctrl-C."""
    chained = (error.__cause__, error.__context__)
    return any(isinstance(e, KeyboardInterrupt) for e in chained) or "KeyboardInterrupt" in str(error)


class Planner:
    """A receding-horizon planner for one robot, human model and problem structure.

    Args:
        robot: the robot.
        human: the human body model; a forecast holds its points, in its order.
        spec: the NLP structure (its ``human_joints`` are points of ``human``).
        task: the task (its goal set has ``spec.n_goals`` goals).
        weights: cost weights by term name (unknown names are rejected, missing ones are 0).
        settings: loop settings (replanning period, fallback, nominal and warm start modes).
        solver: a ready window solver for ``Problem(robot, spec)``; default: built with :func:`make_solver`
            (compiled and cached, or interpreted with ``codegen=False``).
        options: solver options when ``solver`` is None.
        codegen: compile the solver when ``solver`` is None.

    Raises:
        ConfigError, LimitError: the parts do not fit together (the message names both sides).
    """

    def __init__(
        self,
        robot: Robot,
        human: HumanModel,
        spec: ProblemSpec,
        task: Task,
        weights: Mapping[str, float],
        settings: LoopSettings | None = None,
        solver: WindowSolver | None = None,
        *,
        options: SolverOptions | None = None,
        codegen: bool = True,
    ) -> None:
        self.robot, self.human, self.spec = robot, human, spec
        self.settings = settings or LoopSettings()
        self.settings.check_horizon(spec.horizon)
        missing = [name for name in spec.human_joints if name not in human.points]
        if missing:
            raise ConfigError(
                f"spec.human_joints {missing} are not points of the human model {human.name!r} "
                f"(its points: {list(human.points)})"
            )
        self._check_task(task)
        spec.weights_vector(weights)
        if solver is not None:
            if solver.problem.spec != spec or solver.problem.robot.name != robot.name:
                raise ConfigError(
                    f"the solver was built for robot {solver.problem.robot.name!r} and {solver.problem.spec}, "
                    f"not for robot {robot.name!r} and {spec}"
                )
        else:
            solver = make_solver(Problem(robot, spec), options, codegen=codegen)
        self.solver = solver
        # A WindowSolver refuses a NaN or Inf parameter itself (PARAMETER_RANGES, before its C call): the planner then
        # looks for one only after a solve that did not succeed, to name it; for other solvers, before each solve.
        self._solver_checks = isinstance(solver, WindowSolver)
        self.problem: Problem = solver.problem
        self._rows = human.rows(spec.human_joints)
        self._all_rows = self._rows == list(range(human.size))  # the forecast's rows are the spec's points
        layout = self.problem.layout
        self._p = np.zeros(layout.size)  # the parameter vector: constants written by set_weights and set_task
        # The window's parameters, written into their slices of _p by one call.
        window = {name: self._p[layout.slice(name)] for name in self.problem.window_entries}
        # A solver without helpers (a stand-in of one's own) gets the problem's interpreted ones.
        helpers = getattr(solver, "helpers", None) or helper_functions(self.problem)
        self._window = BoundFunction(helpers["window_parameters"], outputs=window)
        K, J = spec.knots, len(spec.human_joints)  # the forecast's inputs as views of their shape, made once
        self._means_in = self._window.inputs["means"].reshape(K, J, 3)
        self._covs_in = self._window.inputs["covs"].reshape(K, J, 3, 3)
        self._knot_offsets = spec.dt * np.arange(spec.knots)
        s = self.settings
        self.filter = SafetyFilter(
            robot, self.problem.fk, spec.dt, spec.z_floor, s.safety, s.monitor, helpers["plan_filter"], human
        )
        if spec.separation:
            self._p[layout.slice("human_radii")] = np.asarray(human.radii)[self._rows]
            self._p[layout.slice("separation")] = s.separation.vector()
        self.set_weights(weights)
        self.set_task(task)

    # --- configuration ----------------------------------------------------------------------------------------
    def set_weights(self, weights: Mapping[str, float]) -> None:
        """Replace the cost weights (by term name); takes effect at the next step, no recompilation."""
        self._weights = self.spec.weights_vector(weights)
        self.weights = dict(weights)
        self._p[self.problem.layout.slice("weights")] = self._weights
        retreat = {name: weights.get(name, 0.0) for name in RETREAT_TERMS if name in self.spec.terms}
        if "distance" in retreat:
            retreat["distance"] = max(retreat["distance"], 1.0)
        self._retreat_weights = self.spec.weights_vector(retreat)

    def set_task(self, task: Task) -> None:
        """Replace the task and start it afresh (see :meth:`reset`); no recompilation.

        Raises:
            ConfigError, LimitError: the task does not fit the robot or the spec.
        """
        self._check_task(task)
        self.task = task
        _, goal_pos, goal_rot = self.problem.fk(task.target)
        self.goal_pos = np.asarray(goal_pos).ravel()
        self.goal_rot = np.asarray(goal_rot)
        layout = self.problem.layout
        constants = {
            "goal_pos": self.goal_pos,
            "goal_rot": self.goal_rot,
            "legible_goal": task.legible_goal,
            "other_goals": task.other_goals,
            "object": task.object,
        }
        for name, value in constants.items():
            self._p[layout.slice(name)] = np.asarray(value, dtype=float).ravel()
        # The task's nominal line at knots 0 .. task_knots - 1 + N, flat in C order: a window's nominal is a slice.
        rows = task.task_knots + self.spec.horizon
        self._nominal_table = (
            task.nominal_at(np.arange(rows)).ravel()
            if self.settings.nominal == "task" and rows <= NOMINAL_TABLE_KNOTS
            else None
        )
        self.reset()

    def _check_task(self, task: Task) -> None:
        nq = self.robot.nq
        for name in ("start", "target"):
            if getattr(task, name).shape != (nq,):
                raise ConfigError(
                    f"task.{name} has {getattr(task, name).size} joints; robot {self.robot.name!r} has {nq}"
                )
        if task.n_goals != self.spec.n_goals:
            raise ConfigError(
                f"the task has {task.n_goals} goal(s) (legible_goal + {len(task.other_goals)} other_goals) but the "
                f"problem spec was built for n_goals = {self.spec.n_goals}"
            )
        self.robot.check_within_limits(task.start, "start")

    def reset(self) -> None:
        """Forget the pending plan and the warm start: the next step starts the task (its knot 0)."""
        nq = self.robot.nq
        self._X = np.zeros((0, nq))
        self._U = np.zeros((0, nq))
        # The last plan held at its end (step writes them; read only once a plan exists).
        self._X_held, self._U_held = self._X, self._U
        self._planned = 0  # how many knots of _U come from a solved plan (the rest is a deceleration ramp)
        self._duals: tuple[np.ndarray, np.ndarray] | None = None
        self._last_command = np.zeros(nq)
        self._t_prev: float | None = None
        self._t_start: float | None = None
        self._commanded = False  # whether the user's loop runs command(): then it knows what was executed
        self.filter.reset()

    # --- one step ---------------------------------------------------------------------------------------------
    def nominal(self, q: np.ndarray, knot: int) -> np.ndarray:
        """The nominal joint path of a window starting at ``knot`` from q: (N+1, nq) [rad], held at the target.

        ``nominal = "task"``: the task's straight joint line from the start to the target over ``task_knots``, at
        the window's absolute knots (the paper's code slices its nominal trajectory this way). ``"window"``: the line
        from q toward the target over the task's remaining knots (re-anchored at every window).
        """
        steps = np.arange(self.spec.knots)
        if self.settings.nominal == "task":
            return self.task.nominal_at(knot + steps)
        remaining = max(self.task.task_knots - 1 - knot, 1)
        frac = np.minimum(steps / remaining, 1.0)
        return q[None, :] + frac[:, None] * (self.task.target - q)[None, :]

    def pack(self, q: np.ndarray, knot: int, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
        """The parameter vector of the window starting at ``knot`` from q, for a forecast at its knots
        (N+1, J, 3[, 3]) of the human model's points (a new array).

        Raises:
            ParameterError: a parameter is NaN or Inf (e.g. the precisions of a near-singular covariance overflow).
        """
        self._write_window(q, knot, means, covs)
        self._check_finite()
        return self._p.copy()

    def _write_window(self, q: np.ndarray, knot: int, means: np.ndarray, covs: np.ndarray) -> str:
        """Write the window's parameters into ``_p`` (one call of the solver's ``window_parameters``); "" or why the
        data of the spec's points are unusable (NaN or Inf; a covariance that is not positive definite)."""
        window = self._window
        inputs = window.inputs
        inputs["q"][:] = q
        table = self._nominal_table
        if table is not None and knot >= 0:  # rows knot..knot+N of the task's line (held rows repeat at its end)
            start = min(knot, self.task.task_knots - 1) * len(q)
            inputs["nominal"][:] = table[start : start + len(inputs["nominal"])]
        else:
            inputs["nominal"][:] = self.nominal(q, knot).ravel()  # C order (N+1, nq) = column-major (nq, N+1)
        if self._all_rows:
            self._means_in[:], self._covs_in[:] = means, covs
        else:
            self._means_in[:], self._covs_in[:] = means[:, self._rows], covs[:, self._rows]
        window.evaluate()
        if window.outputs["nonfinite"][0]:
            return NOT_FINITE
        return "" if window.outputs["pd"][0] > 0 else NOT_POSITIVE_DEFINITE

    def _check_finite(self) -> None:
        if not np.isfinite(self._p).all():
            layout = self.problem.layout
            bad = next(name for name in layout.names if not np.isfinite(self._p[layout.slice(name)]).all())
            raise ParameterError(f"parameter {bad!r} contains NaN or Inf")

    def _check_points(self, forecast: Forecast) -> None:
        J = forecast.means.shape[1]
        if J != self.human.size:
            raise ConfigError(
                f"the forecast has {J} points per row but the human model {self.human.name!r} has "
                f"{self.human.size} ({list(self.human.points)})"
            )

    def _forecast_at(self, forecast: Forecast, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
        """The forecast at ``times``, and "" or why its data are not finite (ConfigError: another human model)."""
        self._check_points(forecast)
        if not (np.isfinite(forecast.means).all() and np.isfinite(forecast.covs).all()):
            return forecast.means, forecast.covs, NOT_FINITE
        means, covs = forecast.at(times)
        return means, covs, ""

    def check_forecast(self, forecast: Forecast, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
        """The forecast at the window's knot times, and "" or why its data are unusable.

        Raises:
            ConfigError: the forecast holds another number of points than the human model (structural).
        """
        means, covs, status = self._forecast_at(forecast, times)
        if not status and not positive_definite(covs):
            status = NOT_POSITIVE_DEFINITE
        return means, covs, status

    def step(
        self,
        q_measured: np.ndarray,
        t: float,
        forecast: Forecast | None,
        *,
        executed: int | None = None,
        x_terminal: np.ndarray | None = None,
        missing_reason: str = "no forecast",
        retreat: bool = False,
    ) -> Step:
        """Plan the next window from the measured state at time t and return the plan to execute.

        Args:
            q_measured: measured joint positions (nq,) [rad] (clamped into the limits).
            t: the current time [s]; knot k of the plan is at t + k dt.
            forecast: the human forecast (any times; interpolated at the knots), or None when there is none.
            executed: knots of the previous plan executed since the previous step; default: the elapsed time over
                dt, rounded.
            x_terminal: fix the plan's last knot to these joint positions [rad] (a terminal constraint).
            missing_reason: why ``forecast`` is None, for the status.
            retreat: plan a retreat: pass True while the speed-and-separation monitor holds the arm in a protective
                stop. The window then weighs only :data:`RETREAT_TERMS` (the distance weight at least 1), starts
                from holding still and has no terminal knot, so that the plan moves the arm away from the
                predicted person, the motion the monitor allows; the next step plans toward the goal again.

        Returns:
            The :class:`Step`; its plan satisfies the joint limits whatever the solver or the forecast did.

        Raises:
            ConfigError: a structural mismatch (wrong state size, forecast of another human model).
        """
        t0 = time.perf_counter()
        s, spec, robot = self.settings, self.spec, self.robot
        dt, N, nq = spec.dt, spec.horizon, robot.nq
        q = np.asarray(q_measured, dtype=float)
        if q.shape != (nq,):
            raise ConfigError(f"q_measured has shape {q.shape}; robot {robot.name!r} has {nq} joints")
        if not math.isfinite(q.sum()):  # NaN or Inf (or entries beyond ~1e306, far outside any limits)
            raise CasadiHriError(f"q_measured is not finite: {q.tolist()}")
        t = float(t)
        if self._t_prev is None:
            self._t_start, executed = t, 0
        elif executed is None:
            if t < self._t_prev - 1e-9:
                raise ConfigError(f"time went backwards: step at t = {t} s after a step at t = {self._t_prev} s")
            governor = self.filter.governor  # the ticks of command() say how far the plan got
            executed = int(governor.knots_done + 1e-9) if self._commanded else int(round((t - self._t_prev) / dt))
        executed = min(max(int(executed), 0), len(self._U))
        if executed:
            self._last_command = self._U[executed - 1]
        pending, planned = self._U[executed:], max(self._planned - executed, 0)
        knot = int(round((t - self._t_start) / dt))
        times = t + self._knot_offsets
        retreat = retreat or (self._commanded and s.monitor and self.filter.governor.state == STOPPED)
        if retreat:
            x_terminal = None
        elif x_terminal is None and self._terminal_phase(q, knot):
            x_terminal = self.task.target

        means = covs = plan = p = None
        status = f"prediction_failed: {missing_reason}"
        t_pack = t_solve = 0.0
        if forecast is not None:
            if self._all_rows and forecast.is_at(times):  # the window function sees all of it: it checks it
                self._check_points(forecast)
                means, covs, status = forecast.means, forecast.covs, ""
            else:
                means, covs, status = self._forecast_at(forecast, times)
        start = time.perf_counter()
        # The finite and positive-definite tests of the spec's points come with the parameters (other points: NumPy).
        if not status:
            status = self._write_window(q, knot, means, covs)
            if not (status or self._all_rows or positive_definite(covs)):
                status = NOT_POSITIVE_DEFINITE
        if status:
            means = covs = None
        else:
            try:
                if not self._solver_checks:
                    self._check_finite()
                p = self._p
                if retreat:  # the same window, weighed by the retreat terms only
                    p = p.copy()
                    p[self.problem.layout.slice("weights")] = self._retreat_weights
            except ParameterError as e:  # finite data whose precisions overflow (a near-singular covariance)
                p, status = None, f"solve_failed: ParameterError: {e}"
            if retreat:
                guess, self._duals = None, None  # from holding still at q
            elif s.warm_start == "nominal":
                guess, self._duals = self._nominal_guess(q, knot), None
            elif len(self._X):  # the previous plan, shifted by the knots executed since, holding its last state
                guess = self._X_held[executed : executed + N + 1], self._U_held[executed : executed + N]
            else:
                guess = None  # the solver's default: hold still at q
            t_pack = time.perf_counter() - start
            try:
                if p is not None:
                    plan = self.solver.solve(q, p, guess, self._duals, x_terminal)
                    status = plan.status
                    if not plan.success and self._solver_checks:  # refused or failed: name a NaN or Inf parameter
                        self._check_finite()
            except ParameterError as e:  # finite data whose precisions overflow (a near-singular covariance)
                plan, status = None, f"solve_failed: ParameterError: {e}"
            except (RuntimeError, SystemError) as e:  # what casadi raises when a solver call fails
                if _interrupted(e):
                    raise KeyboardInterrupt from e
                plan, status = None, f"solve_failed: {type(e).__name__}: {e}"
            t_solve = time.perf_counter() - start - t_pack

        start = time.perf_counter()
        if plan is not None and plan.success:
            U = plan.U
            fallback, self._planned = "none", N
            self._duals = (plan.lam_x, plan.lam_g)
        else:
            last_v = pending[-1] if len(pending) else self._last_command
            U = np.vstack([pending, decelerate(last_v, N, s.stop_knots)])[:N]
            fallback = "shifted_plan" if planned >= s.replan_every else "decelerate"
            self._planned = planned
            self._duals = None
        # The filtered plan followed by N copies of its last state and N zero controls, so that every shifted guess is
        # a slice: new arrays each step, whose heads the filter writes and the Step keeps.
        X_held, U_held = np.empty((2 * N + 1, nq)), np.zeros((2 * N, nq))
        X, U = self.filter.limits(q, U, out=(X_held[: N + 1], U_held[:N]))
        X_held[N + 1 :] = X[N]
        self._X, self._U, self._t_prev, self._X_held, self._U_held = X, U, t, X_held, U_held
        tracking = Tracking(self.filter.limits_of_joints, self.filter.rate, self.filter.governor.v.copy())
        self.filter.governor.start(X)  # command() follows this plan from now on
        t_filter = time.perf_counter() - start
        total = time.perf_counter() - t0
        rows = self._rows
        return Step(
            time=t,
            times=times,
            X=X,
            U=U,
            command=U[0].copy(),
            status=status,
            fallback=fallback,
            iterations=plan.iterations if plan is not None else -1,
            timings={"pack": t_pack, "solve": t_solve, "filter": t_filter, "total": total},
            breakdown=partial(self.solver.cost_breakdown, plan, p.copy()) if fallback == "none" else None,
            human_means=means if means is None or self._all_rows else means[:, rows],
            human_covs=covs if covs is None or self._all_rows else covs[:, rows],
            plan=plan,
            terminal=x_terminal is not None and fallback == "none",
            tracking=tracking,
        )

    def command(self, person_points: np.ndarray, person_velocities: np.ndarray) -> Command:
        """The command of the next control tick (once per ``1 / settings.safety.rate`` s) along the last step's plan:
        the speed-and-separation monitor applied to the measured person, within the position, velocity and
        acceleration limits (:class:`~casadi_hri.safety.governor.Governor`; ``settings.monitor=False``: observe only).
        Once it is called, the next :meth:`step` knows what was executed and plans a retreat after a protective stop.

        Args:
            person_points: the measured points of the human model (J, 3) [m], or of several people (P, J, 3).
            person_velocities: their velocities, the same shape [m/s].

        Raises:
            ConfigError: no step yet, or a wrong shape.
        """
        if not self.filter.governor.active:
            raise ConfigError("Planner.command() follows a plan: call Planner.step() first")
        self._commanded = True
        return self.filter.governor.tick(person_points, person_velocities)

    def _terminal_phase(self, q: np.ndarray, knot: int) -> bool:
        """Whether the window starting at ``knot`` from q fixes its last knot to the target (see
        ``LoopSettings.terminal_phase``)."""
        s, N = self.settings, self.spec.horizon
        if not s.terminal_phase or s.windows is not None or knot + N < self.task.task_knots - 1:
            return False
        need = np.abs(self.task.target - q) / (self.robot.velocity_limit * N * self.spec.dt)
        return float(np.max(need)) <= TERMINAL_REACH

    def _nominal_guess(self, q: np.ndarray, knot: int) -> tuple[np.ndarray, np.ndarray]:
        """The window's nominal joint path, started at q, as an initial guess (X, U)."""
        X = self.nominal(q, knot)
        X[0] = q
        return X, np.diff(X, axis=0) / self.spec.dt
