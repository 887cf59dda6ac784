"""The safety filter between any plan (solved or fallback) and the robot: limits, workspace, monitor.

1. :meth:`SafetyFilter.limits`: the joint position and velocity limits (the rules of :func:`.limits.enforce_limits`),
   and the workspace: a plan whose knot would put a distance point below the table plane ``z_floor`` (lower than it
   already is) is held at the knot before. Both in one call of :func:`casadi_hri.core.plan_filter.plan_filter_function`
   (compiled with the NLP library when the solver is).
2. :meth:`SafetyFilter.execute`: the plan is executed at the control rate (``MonitorSettings.rate``, 100 Hz) along its
   path, the piecewise-linear joint path through its knots, with a path parameter s advancing at sdot in [0, 1]
   times the planned speed. At every control step the speed-and-separation monitor chooses sdot from the *measured*
   person (the latest observation and its finite-difference velocity); the step taken is checked again, as executed
   (the chord from q to the next path point), against the monitor and the table; a step that fails either is halved,
   and after :data:`MAX_HALVINGS` halvings the arm holds (sdot = 0). Positions stay on the plan's path, so they stay
   within the position limits, and every chord is no faster than the plan's own velocities.

With ``enabled=False`` (``--no-monitor``) the same executor runs with sdot = 1 and only the table check; it still
records what the monitor sees (separation, S_p), so that an unmonitored run can be scored for violations.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from casadi_hri.core.bound_function import BoundFunction
from casadi_hri.core.plan_filter import RATE_TOLERANCE, plan_filter_function
from casadi_hri.core.robot import Robot
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import UOLA_SKELETON, HumanModel
from casadi_hri.safety.monitor import NORMAL, SLOWED, STOPPED, MonitorSettings
from casadi_hri.safety.tick import Monitor

MAX_HALVINGS = 4


@dataclass(frozen=True, eq=False)
class Execution:
    """The control steps of one executed plan segment.

    Attributes:
        times: control instants (n,) [s], the first one the segment's start.
        q: configuration at each instant (n, nq) [rad]; ``q_end`` follows the last.
        sdot: path-speed scale applied from each instant (n,).
        states: monitor state at each instant ("normal", "slowed", "stopped").
        separation: S of the binding pair (the one with the smallest S - S_p) (n,) [m].
        protective: S_p of the binding pair (n,) [m].
        q_end: configuration after the last step (nq,) [rad].
        s_end: path parameter reached, in knots of the plan.
    """

    times: np.ndarray
    q: np.ndarray
    sdot: np.ndarray
    states: tuple[str, ...]
    separation: np.ndarray
    protective: np.ndarray
    q_end: np.ndarray
    s_end: float


class SafetyFilter:
    """Limits, workspace and monitor for one robot.

    Args:
        robot: the robot (limits, body radius).
        fk: its forward kinematics (:func:`casadi_hri.core.kinematics.forward_kinematics`).
        dt: knot spacing of the plans [s].
        z_floor: table plane [m] for every distance point, or None.
        monitor: the monitor's settings.
        enabled: whether the monitor acts (False: it only observes; the table check stays).
        plan_filter: a ready :func:`~casadi_hri.core.plan_filter.plan_filter_function` of this robot, dt and
            z_floor (e.g. the compiled one of ``WindowSolver.helpers``) for plans of its length; plans of other
            lengths get one built on first use.
        human: the human body model the executor's ``observe`` measures (default the UOLA skeleton).
    """

    def __init__(
        self,
        robot: Robot,
        fk: ca.Function,
        dt: float,
        z_floor: float | None,
        monitor: MonitorSettings,
        enabled: bool = True,
        plan_filter: ca.Function | None = None,
        human: HumanModel = UOLA_SKELETON,
    ) -> None:
        self.robot, self.fk, self.dt, self.z_floor, self.enabled = robot, fk, float(dt), z_floor, enabled
        self.monitor = Monitor(robot, human, monitor, fk)
        self.rate = monitor.rate
        steps = self.dt * self.rate
        if abs(steps - round(steps)) > RATE_TOLERANCE or round(steps) < 1:
            raise ConfigError(f"the knot spacing {dt} s must be a whole number of control steps at {self.rate} Hz")
        self.steps_per_knot = round(steps)
        self._filters: dict[int, BoundFunction] = {}  # the limit and table rules, by plan length
        self._filter_views: dict[int, tuple[np.ndarray, ...]] = {}  # its x0, U inputs and X, U_safe outputs, 2-D
        if plan_filter is not None:
            self._bind_filter(plan_filter)

    def _bind_filter(self, function: ca.Function) -> BoundFunction:
        """Bind a plan filter Function with the robot's limits written once."""
        call = BoundFunction(function)
        r = self.robot
        call.inputs["lower"][:], call.inputs["upper"][:], call.inputs["vmax"][:] = r.lower, r.upper, r.velocity_limit
        N, nq = function.size2_in(1), self.robot.nq
        self._filters[N] = call
        # (N, nq) in C order = (nq, N) column-major: 2-D views of the flat buffers, made once.
        inputs, outputs = call.inputs, call.outputs
        shapes = ((nq,), (N, nq), (N + 1, nq), (N, nq))
        arrays = (inputs["x0"], inputs["U"], outputs["X"], outputs["U_safe"])
        self._filter_views[N] = tuple(a.reshape(shape) for a, shape in zip(arrays, shapes, strict=True))
        return call

    def origins(self, q: np.ndarray) -> np.ndarray:
        """Distance-point positions (m, 3) [m] of configuration q."""
        return self.monitor.origins(q)

    def _table_ok(self, new: np.ndarray, old: np.ndarray) -> bool:
        """No distance point below the table, or lower than it already was."""
        if self.z_floor is None:
            return True
        return bool(np.min(new[:, 2]) >= min(self.z_floor, np.min(old[:, 2])) - RATE_TOLERANCE)

    def limits(
        self, x0: np.ndarray, U: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The plan from x0 with controls U (N, nq), clipped to the joint limits and held before the table.

        Args:
            x0: the measured state (nq,) [rad].
            U: the controls (N, nq) [rad/s].
            out: arrays (N+1, nq) and (N, nq) to write X and U into (default: new arrays).

        Returns:
            X (N+1, nq), U (N, nq) with x[k+1] = x[k] + dt u[k] (``out`` when given).
        """
        nq, N = self.robot.nq, len(U)
        call = self._filters.get(N)
        if call is None:
            call = self._bind_filter(plan_filter_function(self.fk, nq, N, self.dt, self.z_floor))
        x0_in, U_in, X_out, U_out = self._filter_views[N]
        x0_in[:] = x0
        U_in[:] = U
        call.evaluate()
        if out is None:
            return X_out.copy(), U_out.copy()
        out[0][...], out[1][...] = X_out, U_out
        return out

    def execute(self, X: np.ndarray, t0: float, n_steps: int, observe: Callable[[float], np.ndarray]) -> Execution:
        """Execute plan knots X (N+1, nq) from X[0] for n_steps control steps, from time t0 [s].

        Args:
            X: the filtered plan (from :meth:`limits`).
            t0: time of X[0] [s].
            n_steps: control steps to execute.
            observe: the measured person at a time: the points of the human model (J, 3) [m]; their velocity is the
                finite difference over one control step.
        """
        dtc, N = 1.0 / self.rate, len(X) - 1
        ds = dtc / self.dt  # path parameter advance of one full-speed step [knots]
        q, s = X[0].copy(), 0.0
        points = self.origins(q)
        times = t0 + dtc * np.arange(n_steps)
        out_q, sdots, states = np.empty((n_steps, len(q))), np.empty(n_steps), []
        separation, protective = np.empty(n_steps), np.empty(n_steps)
        previous = np.asarray(observe(t0 - dtc), dtype=float)
        for i, t in enumerate(times):
            current = np.asarray(observe(t), dtype=float)
            velocity = (current - previous) / dtc
            previous = current
            full = self._at(X, min(s + ds, N))
            verdict = self.monitor.check(q, (full - q) / dtc, current, velocity)
            separation[i], protective[i] = verdict.separation, verdict.protective
            sdot, state = (verdict.scale, verdict.state) if self.enabled else (1.0, NORMAL)
            for _ in range(MAX_HALVINGS + 1):
                if sdot == 0.0 or s >= N:
                    break
                q_new = self._at(X, min(s + sdot * ds, N))
                new_points = self.origins(q_new)
                ok = self._table_ok(new_points, points)
                if ok and self.enabled:
                    ok = not self.monitor.check(q, (q_new - q) / dtc, current, velocity).violation
                if ok:
                    break
                sdot, state = 0.5 * sdot, SLOWED
            else:
                sdot = 0.0
            if sdot == 0.0 or s >= N:
                sdot, state = 0.0, (STOPPED if s < N else state)
                q_new, new_points = q, points
            out_q[i], sdots[i] = q, sdot
            states.append(state)
            s = min(s + sdot * ds, N)
            q, points = q_new, new_points
        return Execution(times, out_q, sdots, tuple(states), separation, protective, q, s)

    @staticmethod
    def _at(X: np.ndarray, s: float) -> np.ndarray:
        """The plan's piecewise-linear joint path at path parameter s in [0, N] [knots]."""
        k = min(int(np.floor(s)), len(X) - 2)
        return X[k] + (s - k) * (X[k + 1] - X[k])
