"""The ROS 2 node's logic in plain Python: the latest inputs and their checks, the planner step, the per-tick command.

No rclpy here: :mod:`casadi_hri.ros2.node` turns messages into calls of :class:`Controller` and its answers into
messages, so that everything below is tested without ROS. Times are seconds on the node's clock (the glue subtracts
its start time from the ROS clock and from the message stamps).

- **Inputs.** :meth:`Controller.joint_state` and :meth:`Controller.points` check a message like sensor data and
  return "" or why it was rejected: the wrong joints or number of points, a value that is not finite, another frame,
  a stamp further than ``max_lead`` ahead of the clock (``invalid_*``), older than ``max_age`` or older than the
  previous message (``late_*``). A rejected message is dropped; the status stays until a good one arrives.
- **Steps.** :meth:`Controller.replan` calls :meth:`Planner.step` from the measured state (extrapolated to now at
  its velocity, else the commanded one, by at most ``max_age``), with a forecast of the online predictor fed by the
  points received; no fresh joint state: no step, the held plan goes on. As in the
  simulator, a plan whose last knot is the target runs to its end (no step meanwhile, unless the monitor stopped
  the arm: the next step then plans a retreat). Once it ended with the arm measured at the target (within
  :data:`GOAL_HOLD`), the arm holds the goal: no more steps. A new window from the goal would trade the pose for its
  other terms (it left the goal by up to 0.06 rad and came back, every 3 s) and, on a plant that integrates the
  commanded velocities from a measurement a few ms old, never settle (15 mm from the goal after 90 s).
- **Ticks.** :meth:`Controller.tick` is :meth:`Planner.command` (the per-tick governor: the plan followed along its
  path at the monitor's scale, ``Monitor.check`` against the person extrapolated to now, within the position,
  velocity and acceleration limits) while both inputs are good. While an input is missing, stale or rejected the
  arm brakes at its acceleration limits toward the held plan's path and holds (the governor's own protective stop,
  scale 0), with the input's status; it resumes along the plan, acceleration-limited, once both are good again.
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
from casadi_hri.safety.monitor import STOPPED
from casadi_hri.safety.tick import Monitor

JOINT_STATE, POINTS = "joint_state", "points"
MAX_HISTORY_ROWS = 1000  # person observations kept for the predictor, at most
GOAL_HOLD = 0.02  # [rad] a terminal plan run to its end with every joint measured this close to the target holds it


@dataclass(frozen=True)
class InputSettings:
    """How the node checks its inputs and how it stops without them.

    Attributes:
        max_age: a message stamped longer ago than this is late, and the latest one goes stale after it [s].
        max_lead: a message stamped further ahead of the node's clock than this is refused [s].
        history: person observations kept for the predictor [s].
        frame: the frame_id the person's points must have.
    """

    max_age: float = 0.1
    max_lead: float = 0.05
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
        scale: the path-speed scale applied [-] (0 while braking for a bad input).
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
        self._v: np.ndarray | None = None  # its velocities, when the message had them
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=MAX_HISTORY_ROWS)
        self._rejected = {JOINT_STATE: "", POINTS: ""}
        self.governor = planner.filter.governor  # Planner.command's: it follows the last step's plan
        self._plan: Step | None = None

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

    def joint_state(
        self,
        now: float,
        stamp: float,
        names: Sequence[str],
        positions: Sequence[float],
        velocities: Sequence[float] = (),
    ) -> str:
        """Take a joint state message: "" or why it was rejected.

        Args:
            now: the node's clock [s].
            stamp: the message's stamp [s].
            names: its joint names (extra joints are ignored; empty: the robot's joints in order).
            positions: its positions [rad], one per name.
            velocities: its velocities [rad/s], one per name, or none (the planner then plans against the last
                commanded velocity).
        """
        joints = self.robot.joint_names
        positions = np.asarray(positions, dtype=float).ravel()
        velocities = np.asarray(velocities, dtype=float).ravel()
        if len(names) and len(names) != len(positions):
            return self._take(JOINT_STATE, f"invalid_joint_state: {len(names)} names, {len(positions)} positions")
        if len(velocities) and len(velocities) != len(positions):
            return self._take(
                JOINT_STATE, f"invalid_joint_state: {len(velocities)} velocities, {len(positions)} positions"
            )
        if len(names):
            missing = [j for j in joints if j not in names]
            if missing:
                return self._take(JOINT_STATE, f"invalid_joint_state: no joint(s) {missing}")
            index = [{name: i for i, name in enumerate(names)}[j] for j in joints]
            positions, velocities = positions[index], velocities[index] if len(velocities) else velocities
        elif len(positions) != len(joints):
            return self._take(
                JOINT_STATE, f"invalid_joint_state: {len(positions)} unnamed positions, {len(joints)} joints"
            )
        if not (np.isfinite(positions).all() and np.isfinite(velocities).all()):
            return self._take(JOINT_STATE, "invalid_joint_state: positions or velocities not finite")
        problem = self._stamp_problem(JOINT_STATE, now, stamp, self._q_stamp)
        if not problem:
            self._q, self._q_stamp = positions, stamp
            self._v = velocities if len(velocities) else None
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

    def _ahead(self, now: float, stamp: float) -> float:
        """How far [s] a measurement stamped ``stamp`` is extrapolated to ``now``: its age, within 0..max_age."""
        return min(max(now - stamp, 0.0), self.settings.max_age)

    def _person(self, now: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The person's points extrapolated to ``now`` (by at most max_age) and their velocity, or None."""
        if not self._history:
            return None
        stamp, points = self._history[-1]
        velocity = np.zeros_like(points)
        if len(self._history) > 1:
            before, old = self._history[-2]
            velocity = (points - old) / (stamp - before)
        return points + self._ahead(now, stamp) * velocity, velocity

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
        """A planner step at ``now`` from the measured state; None without a good joint state, while a plan that
        ends at the target runs to its end, and once it holds the goal."""
        if self._q is None or self._rejected[JOINT_STATE] or now - self._q_stamp > self.settings.max_age:
            return None
        g, plan = self.governor, self._plan
        # The joint state extrapolated to now at its velocity (else the commanded one), as the person's points are:
        # a plan from where the arm was when it was measured moves the arm from where it is now, off by the lag.
        q = self._q + self._ahead(now, self._q_stamp) * (self._v if self._v is not None else g.v)
        if plan is not None and plan.terminal and g.state != STOPPED:
            if g.knots_done < len(plan.X) - 1:
                return None  # a plan that ends at the target runs to its end, as in the simulator
            if np.max(np.abs(q - self.planner.task.target)) <= GOAL_HOLD:
                return None  # ... and then holds it: a new window would leave it and come back
        forecast, reason = self._forecast(now)
        self._plan = self.planner.step(q, now, forecast, missing_reason=reason, v_measured=self._v)
        return self._plan

    # --- ticks --------------------------------------------------------------------------------------------------
    def tick(self, now: float) -> Command:
        """The command of the tick at ``now`` (one control period)."""
        status = self.status(now)
        person = self._person(now)
        if self._plan is None or person is None:
            held = self._q if self._plan is None else self.governor.q
            nq = self.robot.nq
            return Command(now, held, np.zeros(nq), STOPPED, 0.0, math.nan, math.nan, status or "waiting: no plan yet")
        # Braking for a bad input is the governor's own protective stop, with its bookkeeping (Governor.brake).
        command = self.planner.command(*person, brake=bool(status))
        verdict = command.verdict
        return Command(
            now,
            command.q.copy(),
            command.qd.copy(),
            command.state,
            command.scale,
            verdict.separation,
            verdict.protective,
            status,
        )
