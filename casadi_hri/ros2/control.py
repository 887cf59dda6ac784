"""The ROS 2 node's logic in plain Python: the latest inputs and their checks, the planner step, the per-tick command.

No rclpy here: :mod:`casadi_hri.ros2.node` turns messages into calls of :class:`Controller` and its answers into
messages, so that everything below is tested without ROS. Times are seconds on the node's clock (the glue subtracts
its start time from the ROS clock and from the message stamps).

- **Inputs.** :meth:`Controller.joint_state` and :meth:`Controller.points` check a message like sensor data and
  return "" or why it was rejected: the wrong joints or number of points, a value that is not finite, another frame,
  a stamp further than ``max_lead`` ahead of the clock (``invalid_*``), older than ``max_age`` or older than the
  previous message (``late_*``). A rejected message is dropped; the status stays until a good one arrives.
- **Steps.** :meth:`Controller.replan` calls :meth:`Planner.step` from the commanded position (or from the measured
  one when they differ by more than ``track_tolerance``: ``state_jump``), with a forecast of the online predictor
  fed by the points received; no fresh joint state: no step, the held plan goes on. As in the simulator, a plan
  whose last knot is the target runs to its end (no step meanwhile, unless the monitor stopped the arm, which
  then plans a retreat, or the state jumped).
- **Ticks.** :meth:`Controller.tick` advances along the plan's piecewise-linear joint path (the path of
  :meth:`SafetyFilter.execute`), at a path speed in [0, 1]: the monitor's scale (``Monitor.check`` of the
  full-speed step from the commanded position, against the person extrapolated to now), capped by a ramp that falls
  to 0 over ``stop_time`` while an input is missing, stale or rejected and rises back over ``stop_time`` once all
  are good (hold and decelerate, along the held plan). The step as taken is checked again (monitor and table) and
  halved until it passes, as in the simulator. Positions stay on the filtered plan's path, so the command keeps the
  joint limits and the monitor's rule whatever the inputs do.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from casadi_hri.exceptions import CasadiHriError, ConfigError
from casadi_hri.human.prediction import Predictor
from casadi_hri.planner.forecast import Forecast
from casadi_hri.planner.planner import Planner
from casadi_hri.planner.step import Step
from casadi_hri.safety.filter import MAX_HALVINGS
from casadi_hri.safety.monitor import NORMAL, SLOWED, STOPPED
from casadi_hri.safety.tick import Monitor

JOINT_STATE, POINTS = "joint_state", "points"
MAX_HISTORY_ROWS = 1000  # person observations kept for the predictor, at most
TABLE_TOLERANCE = 1e-9  # [m]


@dataclass(frozen=True)
class InputSettings:
    """How the node checks its inputs and how it stops without them.

    Attributes:
        max_age: a message stamped longer ago than this is late, and the latest one goes stale after it [s].
        max_lead: a message stamped further ahead of the node's clock than this is refused [s].
        stop_time: the path speed falls from 1 to 0 over this time while an input is bad, and rises back over it [s].
        track_tolerance: a step plans from the commanded position unless the measured one is further than this
            from it in some joint [rad] (then from the measured one: ``state_jump``).
        history: person observations kept for the predictor [s].
        frame: the frame_id the person's points must have.
    """

    max_age: float = 0.1
    max_lead: float = 0.05
    stop_time: float = 0.25
    track_tolerance: float = 0.05
    history: float = 1.0
    frame: str = "base"

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "frame":
                continue
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not (math.isfinite(value) and value > 0)
            ):
                raise ConfigError(f"{f.name} = {value!r}; expected a finite number > 0")


@dataclass(frozen=True, eq=False)
class Command:
    """One tick's command and what the monitor saw.

    Attributes:
        time: the tick [s].
        position: the position to reach by the next tick (nq,) [rad], or None before the first joint state.
        velocity: the velocity of that step (nq,) [rad/s].
        state: "normal" (full path speed), "slowed" or "stopped" (held).
        scale: the path speed applied [-].
        separation: S of the binding pair [m] (NaN without a person).
        protective: S_p of that pair [m] (NaN without a person).
        status: "" when every input is good, else why the arm decelerates or holds.
    """

    time: float
    position: np.ndarray | None
    velocity: np.ndarray
    state: str
    scale: float
    separation: float
    protective: float
    status: str


class Controller:
    """The node's state machine: latest inputs, planner steps and per-tick commands.

    Args:
        planner: the planner (its robot, task and settings).
        monitor: the per-tick monitor (its rate is the control rate).
        predictor: the online predictor fed by the received points.
        settings: the input checks.
    """

    def __init__(self, planner: Planner, monitor: Monitor, predictor: Predictor, settings: InputSettings) -> None:
        self.planner, self.monitor, self.predictor, self.settings = planner, monitor, predictor, settings
        self.robot = planner.robot
        self.period = monitor.period
        self._q: np.ndarray | None = None  # the latest good joint state and its stamp
        self._q_stamp = -math.inf
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=MAX_HISTORY_ROWS)
        self._rejected = {JOINT_STATE: "", POINTS: ""}
        self._plan: Step | None = None
        self._tau = 0.0  # time along the plan's path [s]
        self._q_cmd: np.ndarray | None = None
        self._cap = 0.0  # the input ramp's path-speed cap
        self._stopped = False  # the monitor stopped the arm at the last tick: the next step plans a retreat
        self.jumped = False  # the last step planned from the measured state (state_jump)

    # --- inputs -------------------------------------------------------------------------------------------------
    def _stamp_problem(self, kind: str, now: float, stamp: float, previous: float) -> str:
        s = self.settings
        if not math.isfinite(stamp) or stamp > now + s.max_lead:
            return f"invalid_{kind}: stamped {stamp - now:+.3f} s from now (at most +{s.max_lead} s)"
        if stamp < now - s.max_age:
            return f"late_{kind}: stamped {now - stamp:.3f} s ago (max_age {s.max_age} s)"
        if stamp <= previous:
            return f"late_{kind}: stamped {previous - stamp:.3f} s before the previous one"
        return ""

    def _take(self, kind: str, problem: str) -> str:
        self._rejected[kind] = problem
        return problem

    def joint_state(self, now: float, stamp: float, names: Sequence[str], positions: Sequence[float]) -> str:
        """Take a joint state message: "" or why it was rejected.

        Args:
            now: the node's clock [s].
            stamp: the message's stamp [s].
            names: its joint names (extra joints are ignored; empty: the robot's joints in order).
            positions: its positions [rad], one per name.
        """
        joints = self.robot.joint_names
        positions = np.asarray(positions, dtype=float).ravel()
        if len(names) and len(names) != len(positions):
            return self._take(JOINT_STATE, f"invalid_joint_state: {len(names)} names, {len(positions)} positions")
        if len(names):
            missing = [j for j in joints if j not in names]
            if missing:
                return self._take(JOINT_STATE, f"invalid_joint_state: no joint(s) {missing}")
            index = {name: i for i, name in enumerate(names)}
            positions = positions[[index[j] for j in joints]]
        elif len(positions) != len(joints):
            return self._take(
                JOINT_STATE, f"invalid_joint_state: {len(positions)} unnamed positions, {len(joints)} joints"
            )
        if not np.isfinite(positions).all():
            return self._take(JOINT_STATE, "invalid_joint_state: positions not finite")
        problem = self._stamp_problem(JOINT_STATE, now, stamp, self._q_stamp)
        if not problem:
            self._q, self._q_stamp = positions, stamp
        return self._take(JOINT_STATE, problem)

    def points(self, now: float, stamp: float, frame: str, points: np.ndarray) -> str:
        """Take the person's points (J, 3) [m] in ``frame``: "" or why they were rejected."""
        points = np.asarray(points, dtype=float)
        human = self.monitor.human
        if points.shape != (human.size, 3):
            return self._take(
                POINTS, f"invalid_points: {points.size // 3} points, human model {human.name!r} has {human.size}"
            )
        if not np.isfinite(points).all():
            return self._take(POINTS, "invalid_points: positions not finite")
        if frame != self.settings.frame:
            return self._take(POINTS, f"invalid_points: frame {frame!r}, expected {self.settings.frame!r}")
        previous = self._history[-1][0] if self._history else -math.inf
        problem = self._stamp_problem(POINTS, now, stamp, previous)
        if not problem:
            self._history.append((stamp, points))
            while self._history[0][0] < stamp - self.settings.history:
                self._history.popleft()
        return self._take(POINTS, problem)

    def status(self, now: float) -> str:
        """ "" when both inputs are good at ``now``, else why not (the joint state's problem first)."""
        latest = {JOINT_STATE: self._q_stamp, POINTS: self._history[-1][0] if self._history else -math.inf}
        for kind in (JOINT_STATE, POINTS):
            if self._rejected[kind]:
                return self._rejected[kind]
            if latest[kind] == -math.inf:
                return f"waiting: no {kind} yet"
            if now - latest[kind] > self.settings.max_age:
                return f"stale_{kind}: the latest is {now - latest[kind]:.3f} s old (max_age {self.settings.max_age} s)"
        return ""

    def _person(self, now: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The person's points extrapolated to ``now`` (by at most max_age) and their velocity, or None."""
        if not self._history:
            return None
        stamp, points = self._history[-1]
        velocity = np.zeros_like(points)
        if len(self._history) > 1:
            before, old = self._history[-2]
            velocity = (points - old) / (stamp - before)
        ahead = min(max(now - stamp, 0.0), self.settings.max_age)
        return points + ahead * velocity, velocity

    # --- planner steps ------------------------------------------------------------------------------------------
    def _forecast(self, now: float) -> tuple[Forecast | None, str]:
        problem = self._rejected[POINTS] or ("" if self._history else "waiting: no points yet")
        if problem:
            return None, problem
        times = now + self.planner.spec.dt * np.arange(self.planner.spec.knots)
        history_t = np.array([t for t, _ in self._history])
        history_j = np.array([p for _, p in self._history])
        try:
            means, covs = self.predictor.predict(history_t, history_j, times)
        except CasadiHriError as e:
            return None, str(e)
        return Forecast(times, means, covs), ""

    def replan(self, now: float) -> Step | None:
        """A planner step at ``now`` from the commanded (or measured) state; None without a good joint state."""
        if self._q is None or self._rejected[JOINT_STATE] or now - self._q_stamp > self.settings.max_age:
            return None
        q = self._q
        jumped = self._q_cmd is not None and bool(np.max(np.abs(q - self._q_cmd)) > self.settings.track_tolerance)
        plan = self._plan
        if plan is not None and plan.terminal and self._tau < self._end() and not (jumped or self._stopped):
            return None  # a plan that ends at the target runs to its end, as in the simulator
        self.jumped = jumped
        start = q if self._q_cmd is None or jumped else self._q_cmd
        forecast, reason = self._forecast(now)
        executed = (
            None if self._plan is None else min(int(self._tau / self.planner.spec.dt + 1e-9), self.planner.spec.horizon)
        )
        step = self.planner.step(start, now, forecast, executed=executed, missing_reason=reason, retreat=self._stopped)
        self._plan, self._tau = step, 0.0
        if self._q_cmd is None or self.jumped:
            self._q_cmd = step.X[0].copy()
        return step

    # --- ticks --------------------------------------------------------------------------------------------------
    def _end(self) -> float:
        """The duration of the current plan [s]."""
        return self.planner.spec.dt * (len(self._plan.X) - 1)

    def _path(self, tau: float) -> np.ndarray:
        """The plan's piecewise-linear joint path at time tau [s] along it."""
        X, dt = self._plan.X, self.planner.spec.dt
        s = min(max(tau / dt, 0.0), len(X) - 1)
        k = min(int(s), len(X) - 2)
        return X[k] + (s - k) * (X[k + 1] - X[k])

    def _table_ok(self, new: np.ndarray, old: np.ndarray) -> bool:
        z_floor = self.planner.spec.z_floor
        return z_floor is None or bool(np.min(new[:, 2]) >= min(z_floor, np.min(old[:, 2])) - TABLE_TOLERANCE)

    def tick(self, now: float) -> Command:
        """The command of the tick at ``now`` (one control period)."""
        status = self.status(now)
        ramp = self.period / self.settings.stop_time
        self._cap = max(self._cap - ramp, 0.0) if status else min(self._cap + ramp, 1.0)
        person = self._person(now)
        q0, nq = self._q_cmd, self.robot.nq
        if self._plan is None or q0 is None or person is None:
            held = q0 if q0 is not None else self._q
            return Command(now, held, np.zeros(nq), STOPPED, 0.0, math.nan, math.nan, status or "waiting: no plan yet")
        points, velocities = person
        period, end = self.period, self._end()
        verdict = self.monitor.check(q0, (self._path(self._tau + period) - q0) / period, points, velocities)
        self._stopped = verdict.state == STOPPED
        sdot = min(verdict.scale, self._cap)
        old = self.monitor.origins(q0)
        q_new = q0
        for _ in range(MAX_HALVINGS + 1):
            if sdot == 0.0 or self._tau >= end:
                break
            q_new = self._path(self._tau + sdot * period)
            step_ok = not self.monitor.check(q0, (q_new - q0) / period, points, velocities).violation
            if step_ok and self._table_ok(self.monitor.origins(q_new), old):
                break
            sdot *= 0.5
        else:
            sdot = 0.0
        if sdot == 0.0 or self._tau >= end:
            sdot, q_new = 0.0, q0
        state = NORMAL if sdot == 1.0 or self._tau >= end else SLOWED if sdot > 0.0 else STOPPED
        self._tau = min(self._tau + sdot * period, end)
        self._q_cmd = q_new
        velocity = (q_new - q0) / period
        return Command(now, q_new.copy(), velocity, state, sdot, verdict.separation, verdict.protective, status)
