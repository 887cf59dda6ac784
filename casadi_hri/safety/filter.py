"""The safety filter between any plan (solved or fallback) and the robot: limits, workspace, monitor.

1. :meth:`SafetyFilter.limits`: the joint position and velocity limits (the rules of :func:`.limits.enforce_limits`),
   and the workspace: a plan whose knot would put a distance point below the table plane ``z_floor`` (lower than it
   already is) is held at the knot before. Both in one call of :func:`casadi_hri.core.plan_filter.plan_filter_function`
   (compiled with the NLP library when the solver is).
2. :meth:`SafetyFilter.execute`: the plan is executed at the control rate (``MonitorSettings.rate``, 100 Hz) by the
   per-tick :class:`~casadi_hri.safety.governor.Governor` (``SafetyFilter.governor``), the same one a robot's own loop
   runs: it follows the plan's piecewise-linear joint path at the scale that the speed-and-separation monitor chooses
   from the *measured* person (the latest observation and its finite-difference velocity), re-checks the tick as
   executed against the monitor and the table (halving the scale, then braking), and keeps the joint position,
   velocity and acceleration limits (``robot.acceleration_limit``) on every tick.

With ``enabled=False`` (``--no-monitor``) the same executor runs at scale 1 with only the table check; it still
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
from casadi_hri.safety.governor import Governor
from casadi_hri.safety.monitor import MonitorSettings
from casadi_hri.safety.tick import Monitor
from casadi_hri.safety.tracker import JointLimits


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
        v_end: the executed velocity of the last step (nq,) [rad/s] (what the next plan starts from).
    """

    times: np.ndarray
    q: np.ndarray
    sdot: np.ndarray
    states: tuple[str, ...]
    separation: np.ndarray
    protective: np.ndarray
    q_end: np.ndarray
    s_end: float
    v_end: np.ndarray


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
        self.limits_of_joints = JointLimits(robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit)
        guard = None if z_floor is None else lambda q0, q1: self._table_ok(self.origins(q1), self.origins(q0))
        self.governor = Governor(self.monitor, self.limits_of_joints, self.dt, enabled, guard)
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

    def execute(
        self, X: np.ndarray, t0: float, n_steps: int, observe: Callable[[float], np.ndarray], resume: bool = False
    ) -> Execution:
        """Execute plan knots X (N+1, nq) from X[0] for n_steps control steps, from time t0 [s], one
        :meth:`~casadi_hri.safety.governor.Governor.tick` per step (the velocity carries over from the previous
        execution; :meth:`reset` starts at rest). ``resume``: go on along the plan being followed from where the
        last execution left it (X must be that plan).

        Args:
            X: the filtered plan (from :meth:`limits`).
            t0: time of X[0] [s].
            n_steps: control steps to execute.
            observe: the measured person at a time: the points of the human model (J, 3) [m]; their velocity is the
                finite difference over one control step.
        """
        dtc, governor = 1.0 / self.rate, self.governor
        if not resume:
            governor.start(X)
        times = t0 + dtc * np.arange(n_steps)
        out_q, sdots, states = np.empty((n_steps, X.shape[1])), np.empty(n_steps), []
        separation, protective = np.empty(n_steps), np.empty(n_steps)
        previous = np.asarray(observe(t0 - dtc), dtype=float)
        for i, t in enumerate(times):
            current = np.asarray(observe(t), dtype=float)
            out_q[i] = governor.q
            command = governor.tick(current, (current - previous) / dtc)
            previous = current
            separation[i], protective[i] = command.verdict.separation, command.verdict.protective
            sdots[i] = command.scale
            states.append(command.state)
        q_end, s_end, v_end = governor.q.copy(), governor.knots_done, governor.v.copy()
        return Execution(times, out_q, sdots, tuple(states), separation, protective, q_end, s_end, v_end)

    def reset(self) -> None:
        """The arm at rest, no plan (the start of a run)."""
        self.governor.reset()
