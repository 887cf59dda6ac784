"""The simulated receding-horizon loop on top of :meth:`casadi_hri.planner.planner.Planner.step`.

It adds only what a simulation adds: the ground truth, the predictor called on the observed history, execution of
the emitted plans at the control rate through the planner's safety filter (the speed-and-separation monitor against
the measured person, the ground truth interpolated; ``RunResult.monitor`` holds that trace, and the executed knots
are its positions at the knot times) and the :class:`~casadi_hri.sim.result.RunResult`. Planning, the fallback
chain and the safety filter are the planner's (see :mod:`casadi_hri.planner.planner` for the degraded-mode policy).

Three rules of the loop itself: a plan whose last knot is the joint target (the paper protocol's last window, or the
planner's terminal phase when running until the goal) is executed to its end, and the run stops once the arm holds
there; when running until the goal, a terminal plan that the monitor slowed is re-timed: the loop goes on along it,
one knot's time at a time, instead of planning a whole new window; and when an executed segment ends in a
protective stop, the next step asks the planner for a retreat (``Planner.step(retreat=True)``, unless
``SimSettings.retreat`` is off), so that a person who stays in the arm's way does not hold it stopped for good.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import numpy as np

from casadi_hri.core.costs import orientation_error
from casadi_hri.core.kinematics import positions
from casadi_hri.exceptions import CasadiHriError, ConfigError
from casadi_hri.human.motion import HumanMotion
from casadi_hri.human.prediction import Predictor
from casadi_hri.interpolation import interp_rows
from casadi_hri.metrics.run import trace_metrics
from casadi_hri.planner.forecast import Forecast
from casadi_hri.planner.planner import Planner
from casadi_hri.planner.step import Step
from casadi_hri.safety.filter import Execution
from casadi_hri.safety.monitor import STOPPED
from casadi_hri.sim.result import ReplanRecord, RunResult
from casadi_hri.sim.settings import SimSettings


@dataclass(frozen=True, eq=False)
class HumanSource:
    """Where the human comes from: the designated person (the one the task is for) and any other people in the cell.

    Attributes:
        truth: the ground-truth motion (for the paper scenes, the stored means).
        predictor: makes each window's forecast from the history observed so far.
        start_time: time at which planning starts [s] (the observation before it is history).
        person: the person's id ("" for a single unnamed person).
        others: the other people in the cell, each a source of its own (its own truth, predictor and id; their
            ``start_time`` and ``others`` unused), on the same clock.
    """

    truth: HumanMotion
    predictor: Predictor
    start_time: float = 0.0
    person: str = ""
    others: tuple[HumanSource, ...] = ()

    @property
    def people(self) -> tuple[HumanSource, ...]:
        """Every person, the designated first."""
        return (self, *self.others)

    def measure(self, t: float) -> np.ndarray:
        """The measured people at time t [s]: the ground truth, linearly interpolated, (11, 3) [m] for one person,
        (P, 11, 3) for several (the designated first)."""
        own = interp_rows(np.array([t]), self.truth.times, self.truth.joints)[0]
        if not self.others:
            return own
        return np.stack([own, *(other.measure(t) for other in self.others)])

    def history(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Observed times (T,) and joints (T, 11, 3) up to time t [s]."""
        n = int(np.searchsorted(self.truth.times, t + 1e-9, side="right"))
        return self.truth.times[: max(n, 1)], self.truth.joints[: max(n, 1)]


class RecedingHorizon:
    """Runs a :class:`Planner` (its task, weights and settings) in a simulated receding horizon against a human
    source.

    Args:
        planner: the planner; each run starts its task afresh (:meth:`Planner.reset`).
        human: the human source (its predictor forecasts the points of the planner's human model).
        settings: the simulation's settings.
        on_window: optional callback called after each replan with (record, executed q so far).

    Raises:
        ConfigError: a run of a fixed window count with a planner whose terminal phase is on (the window count
            has its own terminal window: :class:`~casadi_hri.planner.task.PlannerSettings`).
    """

    def __init__(
        self,
        planner: Planner,
        human: HumanSource,
        settings: SimSettings | None = None,
        on_window: Callable[[ReplanRecord, np.ndarray], None] | None = None,
    ) -> None:
        self.settings = settings or SimSettings()
        if self.settings.windows is not None and planner.settings.terminal_phase:
            raise ConfigError(
                f"a run of {self.settings.windows} windows has its own last window: give the planner "
                "PlannerSettings(terminal_phase=False)"
            )
        self.planner, self.problem, self.human = planner, planner.problem, human
        self.on_window = on_window
        self.filter = planner.filter

    def pack(self, q: np.ndarray, knot: int, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
        """The parameter vector of a window (see :meth:`Planner.pack`)."""
        return self.planner.pack(q, knot, means, covs)

    def forecast(self, t: float) -> Forecast | list[Forecast]:
        """The predictor's forecast at the window's knot times t + k dt (no validation: the planner does it); with
        several people, each one's predictor on their own history, the designated first."""
        times = t + self.problem.spec.dt * np.arange(self.problem.spec.knots)
        forecasts = []
        for person in self.human.people:
            hist_t, hist_j = person.history(t)
            means, covs = person.predictor.predict(hist_t, hist_j, times)
            forecasts.append(Forecast(times, means, covs, person=person.person))
        return forecasts if self.human.others else forecasts[0]

    def predict(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The (designated person's) forecast at the window's knot times, validated as the planner does: means
        (N+1, J, 3), covs.

        Raises:
            ConfigError: the forecast does not fit the human model.
            CasadiHriError: its data are unusable (NaN, a covariance that is not positive definite).
        """
        forecast = self.forecast(t)
        forecast = forecast[0] if isinstance(forecast, list) else forecast  # the designated person's
        means, covs, problem = self.planner.check_forecast(forecast, forecast.times)
        if problem:
            raise CasadiHriError(problem)
        return means, covs

    def run(self, scenario: str = "") -> RunResult:
        """Run the loop until the goal is reached at rest, the window count or the time limit is hit."""
        s, spec, robot, planner = self.settings, self.problem.spec, self.problem.robot, self.planner
        dt, N, R = spec.dt, spec.horizon, planner.settings.replan_every
        planner.reset()
        q = np.asarray(planner.task.start, dtype=float)
        t = self.human.start_time
        Q, Uexec, records, executions = [q.copy()], [], [], []
        window, execute, arrived = 0, 0, False
        retiming: np.ndarray | None = None  # the terminal plan the loop goes on along (see the module docstring)
        spk = self.filter.steps_per_knot
        predictor_name = getattr(self.human.predictor, "name", type(self.human.predictor).__name__)
        while True:
            knot = len(Q) - 1
            if s.windows is not None and window >= s.windows:
                break
            timed_out = t - self.human.start_time >= s.time_limit - 1e-9
            if s.windows is None and (self._at_goal(q, Uexec, arrived) or timed_out):
                break
            if retiming is not None:  # one more knot's time along the slowed terminal plan, no new window
                run = self.filter.execute(retiming, t, spk, self.human.measure, resume=True)
                executions.append(run)
                arrived = run.s_end >= N
                Uexec.append((run.q_end - q) / dt)
                Q.append(run.q_end.copy())
                q, t, execute = run.q_end.copy(), t + dt, execute + 1
                retiming = None if arrived or run.states[-1] == STOPPED else retiming
                continue
            t_pred = time.perf_counter()
            forecast, reason = None, ""
            try:
                forecast = self.forecast(t)
            except CasadiHriError as e:
                reason = str(e)
            except (ValueError, ArithmeticError, LookupError, TypeError, RuntimeError) as e:  # a predictor is user code
                reason = f"{type(e).__name__}: {e}"
            predict_time = time.perf_counter() - t_pred
            last = s.windows is not None and window == s.windows - 1
            terminal = planner.task.target if last and s.target_in_last_window else None
            stopped = bool(executions) and executions[-1].states[-1] == STOPPED and planner.settings.monitor
            stopped = stopped and s.retreat
            velocity = executions[-1].v_end if executions else None  # the executed velocity (None: at rest)
            step = planner.step(
                q,
                t,
                forecast,
                executed=execute,
                x_terminal=terminal,
                missing_reason=reason,
                retreat=stopped,
                v_measured=velocity,
            )
            execute = N if last or step.terminal else R  # a terminal window is executed to its end
            run = self.filter.execute(step.X, t, execute * spk, self.human.measure)
            executions.append(run)
            arrived = step.terminal and run.s_end >= N  # at the end of a plan that stops at the target
            if step.terminal and not arrived and s.windows is None and run.states[-1] != STOPPED:
                retiming = step.X
            knots = np.vstack([run.q[spk::spk], run.q_end[None, :]])
            Uexec.extend(np.diff(np.vstack([q, knots]), axis=0) / dt)
            Q.extend(knots)
            q = run.q_end.copy()
            record = self._record(step, knot, predict_time, predictor_name)
            records.append(record)
            if self.on_window is not None:
                self.on_window(record, np.asarray(Q))
            t += execute * dt
            window += 1
        result = self._result(scenario, np.asarray(Q), np.asarray(Uexec).reshape(-1, robot.nq), records)
        return replace(result, monitor=_trace(executions, Q[-1], t))

    @staticmethod
    def _record(step: Step, knot: int, predict_time: float, predictor: str) -> ReplanRecord:
        plan = step.plan
        return ReplanRecord(
            time=step.time,
            knot=knot,
            latency=step.timings["total"],
            solver_time=plan.wall_time if plan is not None else 0.0,
            predict_time=predict_time,
            iterations=step.iterations,
            status=step.status,
            fallback=step.fallback,
            predictor=predictor,
            cost=step.cost,
            human_means=step.human_means if step.human_means is not None else np.zeros((0,)),
            human_covs=step.human_covs if step.human_covs is not None else np.zeros((0,)),
            plan_q=step.X,  # the record holds read-only copies of its arrays
            others=[{"id": f.person, "means": f.means, "covs": f.covs} for f in step.others],
        )

    def safety_metrics(self, result: RunResult) -> dict[str, float | bool | None]:
        """Task time, success and the monitor metrics of a run (:func:`casadi_hri.metrics.run.trace_metrics`)."""
        s, measure = self.settings, self.human.measure
        tolerances = (s.goal_tolerance, s.rot_tolerance)
        people = [person.person for person in self.human.people]
        return trace_metrics(result.monitor, measure, self.filter, self.goal_errors, tolerances, s.time_limit, people)

    def goal_errors(self, q: np.ndarray) -> tuple[float, float]:
        """EE position error [m] and orientation error [rad] of configuration q to the planner's goal pose."""
        _, ee, rot = self.problem.fk(q)
        return float(np.linalg.norm(np.asarray(ee).ravel() - self.planner.goal_pos)), orientation_error(
            np.asarray(rot), self.planner.goal_rot
        )

    def _at_goal(self, q: np.ndarray, Uexec: list, arrived: bool) -> bool:
        """At the goal pose and at rest: the last executed velocity is within the rest tolerance, or the arm has
        run a terminal plan (last knot fixed to the target) to its end and holds there."""
        pos_err, rot_err = self.goal_errors(q)
        at_rest = arrived or not Uexec or float(np.max(np.abs(Uexec[-1]))) <= self.settings.rest_tolerance
        return pos_err <= self.settings.goal_tolerance and rot_err <= self.settings.rot_tolerance and at_rest

    def _result(self, scenario: str, Q: np.ndarray, U: np.ndarray, records: list[ReplanRecord]) -> RunResult:
        spec, robot, planner = self.problem.spec, self.problem.robot, self.planner
        points, ee = positions(self.problem.fk, Q)
        truth = self.human.truth
        others = [
            {"id": o.person, "joints": interp_rows(truth.times, o.truth.times, o.truth.joints)}
            for o in self.human.others
        ]
        return RunResult(
            scenario=scenario,
            robot=robot.name,
            joint_names=list(robot.joint_names),
            human_joints=list(spec.human_joints[spec.person_slices[0]]),
            times=self.human.start_time + spec.dt * np.arange(len(Q)),
            q=Q,
            u=U,
            ee=ee,
            points=points,
            replans=records,
            settings={
                "problem": asdict(spec),
                "planner": asdict(planner.settings),
                "sim": asdict(self.settings),
                "solver": asdict(planner.solver.options),
                "weights": planner.weights,
                "human_model": planner.human.name,
            },
            task={
                **planner.task.to_dict(),
                "goal_pos": planner.goal_pos.tolist(),
                "goal_rot": planner.goal_rot.tolist(),
            },
            human_truth={"times": truth.times, "joints": truth.joints},
            others=others,
            people=[p.person for p in self.human.people] if self.human.others else [],
        )


def _trace(executions: list[Execution], q_end: np.ndarray, t_end: float) -> dict:
    """The control-rate trace of a run (RunResult.monitor), one entry per instant: times, q, and sdot, state,
    separation and protective_distance of the step that starts there (the last instant repeats the last step's)."""
    if not executions:
        return {
            "times": [t_end],
            "q": [np.asarray(q_end).tolist()],
            "sdot": [0.0],
            "state": ["normal"],
        }  # no step ran: nothing was assessed
    sdot = np.concatenate([e.sdot for e in executions])
    sep = np.concatenate([e.separation for e in executions])
    protective = np.concatenate([e.protective for e in executions])
    states = [state for e in executions for state in e.states]
    return {
        "times": np.concatenate([e.times for e in executions] + [[t_end]]).tolist(),
        "q": np.vstack([e.q for e in executions] + [q_end[None, :]]).tolist(),
        "sdot": np.append(sdot, sdot[-1]).tolist(),
        "state": [*states, states[-1]],
        "separation": np.append(sep, sep[-1]).tolist(),
        "protective_distance": np.append(protective, protective[-1]).tolist(),
    }
