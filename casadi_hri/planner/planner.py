"""The planner as a library: ``Planner.step(q_measured, t, forecast) -> Step``, called by a robot's own loop.

Over 400 lines because, beside its one sequence ``step``, :class:`Planner` holds the checks at construction and
the parameter packing that the step's stages share. ``step`` runs forecast -> parameters -> solve -> choose ->
filter on two pieces of runtime state, the :class:`~casadi_hri.planner.held_plan.HeldPlan` (the plan being
executed: warm start and fallback) and the :class:`~casadi_hri.planner.inputs.StepClock`; what happened is an
:class:`~casadi_hri.planner.outcome.Outcome` with a reason. Inputs are checked like sensor data
(:mod:`casadi_hri.planner.inputs`): misuse raises ConfigError before the state changes; a measured state outside the
limits is planned from clamped (``outside_limits``), one far from the held plan's path is replanned from with an
acceleration-limited first command (``state_jump``), a NaN decelerates on the held plan (``invalid_measurement``), a
forecast too old or from the future is unused
(``stale_forecast``). The simulated loop (:mod:`casadi_hri.sim.loop`) calls the same ``step``.

Degraded mode (the safety invariant of DESIGN.md):

1. A step whose forecast is missing or unusable (``PREDICTION_FAILED``, ``STALE_FORECAST``) or whose solve fails
   (``NOT_CONVERGED``, ``SOLVE_FAILED``) reuses the previous solved plan, shifted (fallback ``shifted_plan``).
2. When it runs out, the velocity falls linearly to zero over ``stop_knots`` knots (``decelerate``).
3. Every plan, solved or fallback, passes the safety filter (``Planner.filter``): velocity and position limits, and
   the table plane (one generated call: :mod:`casadi_hri.core.plan_filter`). Between steps, :meth:`Planner.command`
   runs each control tick the speed-and-separation monitor on the measured person, within the acceleration limits
   (the simulated loop runs the same governor).

Structural mistakes (a forecast of another human model, a goal set of the wrong size, unknown weights, a start
outside the limits) raise :class:`~casadi_hri.exceptions.ConfigError` at once. Ctrl-C is never turned into a status.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from functools import partial

import numpy as np

from casadi_hri.core.bound_function import BoundFunction
from casadi_hri.core.factory import make_solver
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import Robot
from casadi_hri.core.solver import PlanResult, SolverOptions, WindowSolver, helper_functions, interrupted
from casadi_hri.exceptions import ConfigError, ParameterError
from casadi_hri.human.model import HumanModel
from casadi_hri.planner.forecast import Forecast, positive_definite
from casadi_hri.planner.held_plan import HeldPlan
from casadi_hri.planner.inputs import (
    NOT_FINITE,
    NOT_POSITIVE_DEFINITE,
    StepClock,
    check_flags,
    check_parts,
    checked_forecast,
    executed_argument,
    measure,
    state_argument,
    terminal_argument,
    time_argument,
    velocity_argument,
)
from casadi_hri.planner.outcome import Outcome, measured_first, truncated
from casadi_hri.planner.people import People
from casadi_hri.planner.ssm import separation_values
from casadi_hri.planner.step import Step, Tracking
from casadi_hri.planner.task import PlannerSettings, Task
from casadi_hri.safety.filter import SafetyFilter
from casadi_hri.safety.governor import Command
from casadi_hri.safety.monitor import STOPPED

RETREAT_TERMS = ("distance", "smoothness")  # the cost terms of a retreat plan (Planner.step(retreat=True))
NOMINAL_TABLE_KNOTS = 10_000  # a task of at most this many knots (plus N) keeps its nominal line as a table
TERMINAL_REACH = 0.5  # the terminal phase starts when the joint line to the target needs <= this share of the limits


class Planner:
    """A receding-horizon planner for one robot, human model and problem structure.

    Args:
        robot: the robot.
        human: the human body model; a forecast holds its points, in its order. Several people: one model per person
            the spec is built for (``spec.people``, :func:`~casadi_hri.planner.people.people_spec`), the designated
            person's (the one the task is for) first (:mod:`casadi_hri.planner.people`).
        spec: the NLP structure (its ``human_joints`` are points of ``human``).
        task: the task (its goal set has ``spec.n_goals`` goals).
        weights: cost weights by term name (unknown names are rejected, missing ones are 0).
        settings: planner settings (replanning period, fallback, nominal and warm start modes, terminal phase,
            safety filter).
        solver: a ready window solver for ``Problem(robot, spec)``; default: built with
            :func:`~casadi_hri.core.factory.make_solver` (compiled and cached, or interpreted with ``codegen=False``).
        options, codegen: solver options, and whether to compile, when ``solver`` is None.
        progress: called with each line of a first compile (also logged at INFO by ``casadi_hri.core.codegen``).

    Attributes:
        held: the plan the robot executes since the last step (:class:`HeldPlan`; read it, ``step`` writes it).
        clock: the times of the steps since the task started (:class:`StepClock`).

    Raises:
        ConfigError, LimitError: the parts do not fit together (the message names both sides).
    """

    def __init__(
        self,
        robot: Robot,
        human: HumanModel | Sequence[HumanModel],
        spec: ProblemSpec,
        task: Task,
        weights: Mapping[str, float],
        settings: PlannerSettings | None = None,
        solver: WindowSolver | None = None,
        *,
        options: SolverOptions | None = None,
        codegen: bool = True,
        progress: Callable[[str], None] | None = None,
    ) -> None:
        check_parts(
            robot=(robot, Robot, "a Robot (load_robot)"),
            spec=(spec, ProblemSpec, "a ProblemSpec"),
            weights=(weights, Mapping, "a mapping of term names to weights"),
            settings=(settings, PlannerSettings | None, "a PlannerSettings or None"),
            options=(options, SolverOptions | None, "a SolverOptions or None"),
        )
        self.people = People(human, spec)
        self.robot, self.human, self.spec = robot, self.people.models[0], spec
        self.settings = settings or PlannerSettings()
        self.settings.check_horizon(spec.horizon)
        self._check_task(task)
        spec.weights_vector(weights)
        if solver is not None:
            if solver.problem.spec != spec or solver.problem.robot.name != robot.name:
                raise ConfigError(
                    f"the solver was built for robot {solver.problem.robot.name!r} and {solver.problem.spec}, "
                    f"not for robot {robot.name!r} and {spec}"
                )
        else:
            solver = make_solver(Problem(robot, spec), options, codegen=codegen, progress=progress)
        self.solver = solver
        # A WindowSolver refuses NaN, Inf and out-of-range parameters itself: the planner names one after a failure.
        self._solver_checks = isinstance(solver, WindowSolver)
        self.problem: Problem = solver.problem
        self._rows = self.people.rows[0]  # the designated person's spec points in their forecast
        self._all_rows = self.people.single and self.people.whole[0]  # the forecast's rows are the spec's points
        layout = self.problem.layout
        self._p = np.zeros(layout.size)  # the parameter vector: constants written by set_weights and set_task
        # The window's parameters, written into their slices of _p by one call.
        window = {name: self._p[layout.slice(name)] for name in self.problem.window_entries}
        # A solver without helpers (a stand-in of one's own) gets the problem's interpreted ones.
        helpers = getattr(solver, "helpers", None) or helper_functions(self.problem)
        self._window = BoundFunction(helpers["window_parameters"], outputs=window)
        self._present = self._p[layout.slice("people_present")] if spec.people else np.zeros(1)
        K, J = spec.knots, len(spec.human_joints)  # the forecast's inputs as views of their shape, made once
        self._means_in = self._window.inputs["means"].reshape(K, J, 3)
        self._covs_in = self._window.inputs["covs"].reshape(K, J, 3, 3)
        self._knot_offsets = spec.dt * np.arange(spec.knots)
        s = self.settings
        self.filter = SafetyFilter(
            robot, self.problem.fk, spec.dt, spec.z_floor, s.safety, s.monitor, helpers["plan_filter"], self.human
        )
        for name, value in separation_values(self.problem, s, robot, self.people).items():
            self._p[layout.slice(name)] = value
        self.set_weights(weights)
        self.set_task(task)

    # --- configuration ----------------------------------------------------------------------------------------
    def set_weights(self, weights: Mapping[str, float]) -> None:
        """Replace the cost weights (by term name); takes effect at the next step, no recompilation."""
        check_parts(weights=(weights, Mapping, "a mapping of term names to weights"))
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
        for name, value in self.problem.task_parameters(task).items():  # the terms' own (Parameter.from_task)
            self._p[layout.slice(name)] = value.ravel()
        # The task's nominal line at knots 0 .. task_knots - 1 + N, flat in C order: a window's nominal is a slice.
        rows = task.task_knots + self.spec.horizon
        self._nominal_table = (
            task.nominal_at(np.arange(rows)).ravel()
            if self.settings.nominal == "task" and rows <= NOMINAL_TABLE_KNOTS
            else None
        )
        self.reset()

    def _check_task(self, task: Task) -> None:
        check_parts(task=(task, Task, "a Task"))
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
        """Forget the held plan (and with it the warm start) and the clock: the next step starts the task (its knot
        0)."""
        self.held = HeldPlan(self.robot.nq, self.spec.horizon)
        self.clock = StepClock(self.spec.dt, self.settings.clock_tolerance)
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
        (N+1, J, 3[, 3]) of the (designated) human model's points (a new array; any other person absent).

        Raises:
            ParameterError: a parameter is NaN or Inf (e.g. the precisions of a near-singular covariance overflow).
        """
        self._write_window(q, knot, [(means, covs)] + [None] * (len(self.people.models) - 1))
        self._check_finite()
        return self._p.copy()

    def _write_window(self, q: np.ndarray, knot: int, windows: list) -> str:
        """Write the window's parameters into ``_p`` (one call of the solver's ``window_parameters``) from each
        person's forecast at the knots (None: absent); "" or why the data of the spec's points are unusable (NaN or
        Inf; a covariance that is not positive definite)."""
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
            self._means_in[:], self._covs_in[:] = windows[0]
        else:
            self._present[:] = self.people.write(self._means_in, self._covs_in, windows)
        window.evaluate()
        if window.outputs["nonfinite"][0]:
            return NOT_FINITE
        return "" if window.outputs["pd"][0] > 0 else NOT_POSITIVE_DEFINITE

    def _check_finite(self) -> None:
        if not np.isfinite(self._p).all():
            layout = self.problem.layout
            bad = next(name for name in layout.names if not np.isfinite(self._p[layout.slice(name)]).all())
            raise ParameterError(f"parameter {bad!r} contains NaN or Inf")

    def check_forecast(self, forecast: Forecast, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
        """The forecast at the knot ``times`` [s], and "" or why its data are unusable (NaN or Inf, a covariance that
        is not positive definite).

        Raises:
            ConfigError: not a Forecast of the human model's points (structural).
        """
        return checked_forecast(forecast, times, self.human)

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
        v_measured: np.ndarray | None = None,
    ) -> Step:
        """Plan the next window from the measured state at time t and return the plan to execute.

        The step runs forecast -> parameters -> solve -> choose -> filter; a stage that fails hands the fallback
        chain what it has (see the module's degraded mode). Its :class:`~casadi_hri.planner.outcome.Outcome` says
        what happened.

        Args:
            q_measured: measured joint positions (nq,) [rad]. Outside the limits: planned from it clamped into them
                (``outside_limits``); far from the held plan's path: ``state_jump``; NaN, Inf or beyond
                ``MAX_JOINT_POSITION``: ``invalid_measurement``, no solve.
            t: the current time [s]; knot k of the plan is at t + k dt. Earlier than the previous step's by up to
                ``clock_tolerance`` is accepted (jitter).
            forecast: the human forecast (any times; interpolated at the knots), or None when there is none. Its first
                row is the time it was made: further than ``forecast_age`` from t, it is not used (``stale_forecast``).
                Several people: a sequence of forecasts, one per person in ``human`` order, None for one absent
                (masked; :mod:`casadi_hri.planner.people`).
            executed: knots of the previous plan executed since the previous step; default: the elapsed time over
                dt, rounded.
            x_terminal: fix the plan's last knot to these joint positions [rad] (a terminal constraint).
            missing_reason: why ``forecast`` is None, for the reason.
            retreat: plan a retreat: pass True while the speed-and-separation monitor holds the arm in a protective
                stop. The window then weighs only :data:`RETREAT_TERMS` (the distance weight at least 1), starts
                from holding still and has no terminal knot, so that the plan moves the arm away from the
                predicted person, the motion the monitor allows; the next step plans toward the goal again.
            v_measured: measured joint velocities (nq,) [rad/s], which the first control's acceleration row is
                against (``spec.acceleration_limits``); None: the last commanded one (the governor's; 0 at rest).
                Beyond the velocity limits: clipped into them; NaN or Inf: ``invalid_measurement``, no solve.

        Returns:
            The :class:`Step`; its plan satisfies the joint limits whatever the solver, the forecast or the
            measurement did.

        Raises:
            ConfigError: misuse, before the planner's state changes: an argument of the wrong type or shape, a
                non-finite t, a t before the previous step's (beyond ``clock_tolerance``), a negative ``executed``, a
                forecast of another human model or of one row, more people than the spec's, an ``x_terminal``
                outside the limits.
        """
        t0 = time.perf_counter()
        robot = self.robot
        q, v = state_argument(q_measured, robot), velocity_argument(v_measured, robot)
        t, executed = time_argument(t), executed_argument(executed)
        forecasts = self.people.arguments(forecast)
        x_terminal = terminal_argument(x_terminal, robot)
        check_flags(missing_reason, retreat)
        self.clock.check(t)
        governor = self.filter.governor  # once command() ticks, it says how far the plan got and where the arm is
        if executed is None and self._commanded:
            executed = int(governor.knots_done + 1e-9)
        retreat = retreat or (self._commanded and self.settings.monitor and governor.state == STOPPED)
        executed, knot = self.clock.advance(t, executed)
        self.held.shift(executed)
        implied = governor.q if governor.ticks else None
        measured = measure(q, robot, self.held, self.task.start, self.settings, implied, v, governor.v)
        q, times = measured.q, t + self._knot_offsets
        if retreat:
            x_terminal = None
        elif x_terminal is None and self._terminal_phase(q, knot):
            x_terminal = self.task.target

        # forecast -> parameters -> solve (a stage that fails says why and skips the rest)
        window, failure = None, (measured.outcome, measured.reason) if measured.invalid else None
        if failure is None:
            window, failure = self.people.windows(forecasts, times, self.settings.forecast_age, missing_reason)
        start = time.perf_counter()
        p, plan, t_pack, t_solve = None, None, 0.0, 0.0
        if failure is None:
            window, p, failure = self._parameters(q, knot, window, retreat)
        if failure is None:
            guess, duals = self._warm_start(q, knot, retreat)
            t_pack = time.perf_counter() - start
            plan, failure = self._solve(q, p, guess, duals, x_terminal, measured.v)
            t_solve = time.perf_counter() - start - t_pack
        # choose -> filter
        start = time.perf_counter()
        U, fallback, solved, duals = self._choose(plan, failure)
        outcome, reason = failure or (Outcome.SOLVED, plan.status)
        limited = False
        if measured.jumped:
            U, limited = self.held.limit_first(U, self.settings.jump_acceleration * self.spec.dt)
        planned, (X, U) = U, self.filter.limits(q, U)
        outcome, reason = truncated(outcome, reason, q, planned, X, self.spec.dt, self.spec.z_floor, x_terminal, U)
        self.held.replace(X, U, solved, duals)
        tracking = Tracking(self.filter.limits_of_joints, self.filter.rate, self.filter.governor.v.copy())
        self.filter.governor.start(X)  # command() follows this plan from now on
        outcome, reason = measured_first(measured.outcome, measured.reason, outcome, reason)
        t_filter = time.perf_counter() - start
        rows, designated = self._rows, window[0] if window is not None else None
        means, covs = designated if designated is not None else (None, None)
        return Step(
            time=t,
            times=times,
            X=X,
            U=U,
            command=U[0].copy(),
            outcome=outcome,
            reason=reason,
            fallback=fallback,
            iterations=plan.iterations if plan is not None else -1,
            timings={"pack": t_pack, "solve": t_solve, "filter": t_filter, "total": time.perf_counter() - t0},
            breakdown=partial(self.solver.cost_breakdown, plan, p.copy()) if fallback == "none" else None,
            human_means=means if means is None or self._all_rows else means[:, rows],
            human_covs=covs if covs is None or self._all_rows else covs[:, rows],
            others=self.people.others(forecasts, window, times),
            plan=plan,
            terminal=x_terminal is not None and fallback == "none" and not limited,
            tracking=tracking,
        )

    def _parameters(
        self, q: np.ndarray, knot: int, window: list, retreat: bool
    ) -> tuple[list | None, np.ndarray | None, tuple[Outcome, str] | None]:
        """The forecasts used (None when their data are unusable), the window's parameter vector (weighed by the
        retreat terms on a retreat) and why there is none. The finite and positive-definite tests of the spec's points
        come with the parameters (the models' other points: NumPy)."""
        problem = self._write_window(q, knot, window)
        if not (problem or self._all_rows or all(positive_definite(w[1]) for w in window if w is not None)):
            problem = NOT_POSITIVE_DEFINITE
        if problem:
            return None, None, (Outcome.PREDICTION_FAILED, problem)
        try:
            if not self._solver_checks:
                self._check_finite()
        except ParameterError as e:  # finite data whose precisions overflow (a near-singular covariance)
            return window, None, (Outcome.SOLVE_FAILED, f"ParameterError: {e}")
        if not retreat:
            return window, self._p, None
        p = self._p.copy()
        p[self.problem.layout.slice("weights")] = self._retreat_weights
        return window, p, None

    def _warm_start(self, q: np.ndarray, knot: int, retreat: bool) -> tuple[tuple | None, tuple | None]:
        """The initial guess (X, U) and the multipliers of the solve (None: the solver's defaults, holding still)."""
        if retreat:
            return None, None  # from holding still at q
        if self.settings.warm_start == "nominal":
            return self._nominal_guess(q, knot), None
        return self.held.guess(), self.held.duals  # the held plan, shifted by the knots executed since

    def _solve(
        self, q: np.ndarray, p: np.ndarray, guess: tuple | None, duals: tuple | None, x_terminal, v: np.ndarray
    ) -> tuple[PlanResult | None, tuple[Outcome, str] | None]:
        """The solver's plan, and None when it converged or why it did not (a Ctrl-C inside it is raised)."""
        try:
            velocity = {"v0": v} if self.problem.n_acc else {}  # (a stand-in solver without the rows need not take it)
            plan = self.solver.solve(q, p, guess, duals, x_terminal, **velocity)
            if not plan.success and self._solver_checks:  # refused or failed: name a NaN or Inf parameter
                self._check_finite()
        except ParameterError as e:  # finite data whose precisions overflow (a near-singular covariance)
            return None, (Outcome.SOLVE_FAILED, f"ParameterError: {e}")
        except (RuntimeError, SystemError) as e:  # what casadi raises when a solver call fails
            if interrupted(e):
                raise KeyboardInterrupt from e
            return None, (Outcome.SOLVE_FAILED, f"{type(e).__name__}: {e}")
        return plan, None if plan.success else (Outcome.NOT_CONVERGED, plan.status)

    def _choose(
        self, plan: PlanResult | None, failure: tuple[Outcome, str] | None
    ) -> tuple[np.ndarray, str, int, tuple | None]:
        """The controls to emit, the fallback's name, how many of them come from a solved plan and their multipliers:
        the solved plan; else the held plan shifted, then ramped to rest (``shifted_plan`` while it holds
        ``replan_every`` solved knots, else ``decelerate``); after an invalid measurement, the held plan ramped down."""
        s = self.settings
        if failure is None:
            return plan.U, "none", self.spec.horizon, (plan.lam_x, plan.lam_g)
        if failure[0] is Outcome.INVALID_MEASUREMENT:
            return self.held.ramp_down(s.stop_knots), "decelerate", 0, None
        solved = self.held.solved_knots
        fallback = "shifted_plan" if solved >= s.replan_every else "decelerate"
        return self.held.fallback(s.stop_knots), fallback, solved, None

    def command(self, person_points: np.ndarray, person_velocities: np.ndarray, brake: bool = False) -> Command:
        """The command of the next control tick (once per ``1 / settings.safety.rate`` s) along the last step's plan:
        the speed-and-separation monitor applied to the measured person, within the position, velocity and
        acceleration limits (:class:`~casadi_hri.safety.governor.Governor`; ``settings.monitor=False``: observe only);
        the next :meth:`step` then knows what was executed, where the arm is, and retreats after a protective stop.

        Args:
            person_points: the measured points of the human model (J, 3) [m], or of several people (P, J, 3).
            person_velocities: their velocities, the same shape [m/s].
            brake: a protective stop whatever the monitor says (an input is missing): the arm brakes to rest at its
                acceleration limits along its direction (:meth:`~casadi_hri.safety.governor.Governor.brake`).
        Raises:
            ConfigError: no step yet, or a wrong shape.
        """
        if not self.filter.governor.active:
            raise ConfigError("Planner.command() follows a plan: call Planner.step() first")
        self._commanded = True
        governor = self.filter.governor
        return (governor.brake if brake else governor.tick)(person_points, person_velocities)

    def _terminal_phase(self, q: np.ndarray, knot: int) -> bool:
        """Whether the window starting at ``knot`` from q fixes its last knot to the target (see
        ``PlannerSettings.terminal_phase``)."""
        s, N = self.settings, self.spec.horizon
        if not s.terminal_phase or knot + N < self.task.task_knots - 1:
            return False
        need = np.abs(self.task.target - q) / (self.robot.velocity_limit * N * self.spec.dt)
        return float(np.max(need)) <= TERMINAL_REACH

    def _nominal_guess(self, q: np.ndarray, knot: int) -> tuple[np.ndarray, np.ndarray]:
        """The window's nominal joint path, started at q, as an initial guess (X, U)."""
        X = self.nominal(q, knot)
        X[0] = q
        return X, np.diff(X, axis=0) / self.spec.dt
