"""What the planner is asked to do (:class:`Task`: start, target, goal set, object) and how it plans
(:class:`PlannerSettings`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from casadi_hri.arguments import integer, numbers
from casadi_hri.core.robot import Robot
from casadi_hri.core.separation import SeparationSettings
from casadi_hri.exceptions import ConfigError
from casadi_hri.limits import MAX_TASK_KNOTS, check_at_most
from casadi_hri.safety.monitor import MonitorSettings

NOMINAL_MODES = ("task", "window")
_LIMITS = {
    "replan_every": "MAX_HORIZON",
    "stop_knots": "MAX_STOP_KNOTS",
}
WARM_STARTS = ("shifted", "nominal")


def _goal_rows(value: object) -> np.ndarray:
    """``other_goals`` as (G-1, 3) [m]: rows of 3 numbers, one goal as (3,), or none (an empty sequence)."""
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):  # ragged: numbers() names it
        array = np.zeros((1, 1))
    if array.size == 0 and array.dtype.kind in "iuf":
        return np.zeros((0, 3))
    shape = (3,) if array.ndim == 1 else ("G-1", 3)
    return numbers(value, "task.other_goals [m]", shape).reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class Task:
    """What the robot must do.

    Attributes:
        start: start joint positions (nq,) [rad], within the limits.
        target: joint target (nq,) [rad]; the goal pose is its EE pose.
        legible_goal: the true goal of the legibility term (3,) [m].
        other_goals: the other goal candidates (G-1, 3) [m] (one goal may be given as (3,), none as ``[]``).
        object: the object the person looks at (3,) [m].
        task_knots: the task's duration in knots; the nominal path reaches the target at this knot.
    """

    start: np.ndarray
    target: np.ndarray
    legible_goal: np.ndarray
    other_goals: np.ndarray
    object: np.ndarray
    task_knots: int

    def __post_init__(self) -> None:
        for name in ("start", "target"):
            joints = numbers(getattr(self, name), f"task.{name} [rad]", ("nq",))
            check_at_most(float(np.abs(joints).max(initial=0.0)), "MAX_JOINT_COORDINATE", f"|task.{name}| [rad]")
            object.__setattr__(self, name, joints)
        if self.start.size < 1 or self.target.shape != self.start.shape:
            raise ConfigError(
                f"task.start has shape {self.start.shape} and task.target {self.target.shape}; expected the same "
                "shape (nq,), nq >= 1"
            )
        object.__setattr__(self, "other_goals", _goal_rows(self.other_goals))
        check_at_most(self.n_goals, "MAX_GOALS", "n_goals (the goal set: task.legible_goal and task.other_goals)")
        for name in ("legible_goal", "object"):
            object.__setattr__(self, name, numbers(getattr(self, name), f"task.{name} [m]", (3,)))
        for name in ("legible_goal", "other_goals", "object"):
            largest = float(np.abs(getattr(self, name)).max(initial=0.0))
            check_at_most(largest, "MAX_WORKSPACE", f"the largest coordinate of task.{name} [m]")
        object.__setattr__(self, "task_knots", integer(self.task_knots, "task.task_knots", 2, MAX_TASK_KNOTS))

    @classmethod
    def between(
        cls,
        robot: Robot,
        start: np.ndarray,
        target: np.ndarray,
        task_knots: int = 20,
        other_goals: np.ndarray = np.zeros((0, 3)),  # noqa: B008 (read only)
        object: np.ndarray | None = None,  # noqa: A002 (the field's name)
    ) -> Task:
        """A task from joint-space start and target [rad]: the true goal is the target's EE position, and the person
        looks at it unless ``object`` [m] says otherwise."""
        goal = robot.frame_pose(np.asarray(target, dtype=float), robot.ee_frame)[0]
        return cls(start, target, goal, other_goals, goal if object is None else object, task_knots)

    @property
    def n_goals(self) -> int:
        """Size of the goal set, the true goal included."""
        return 1 + len(self.other_goals)

    def nominal_at(self, knots: np.ndarray) -> np.ndarray:
        """The task's straight joint line from start to target over ``task_knots``, at the given knot indices, held
        at the target after its last knot: (len(knots), nq) [rad]."""
        frac = np.minimum(np.asarray(knots, dtype=float) / max(self.task_knots - 1, 1), 1.0)
        return self.start[None, :] + frac[:, None] * (self.target - self.start)[None, :]

    def to_dict(self) -> dict:
        return {k: np.asarray(v).tolist() if isinstance(v, np.ndarray) else v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class PlannerSettings:
    """Settings of the planner: how often it replans, its fallback, nominal and warm start, its terminal phase and
    its safety filter (what a simulation adds is :class:`casadi_hri.sim.settings.SimSettings`).

    Attributes:
        replan_every: knots R executed per window (1..N); the planner expects a step every R knots.
        stop_knots: knots over which the decelerate fallback brings the arm to rest.
        nominal: "task" (track the task's joint line by absolute knot) or "window" (re-anchor it at each window).
        warm_start: initial guess of each window: "shifted" (the previous plan shifted by the executed knots) or
            "nominal" (the window's nominal joint path; each window starts afresh near the task's line instead of
            from the previous local optimum; more iterations).
        terminal_phase: fix each window's last knot to the joint target once the task's nominal reaches it within the
            window and the joint line from the measured state reaches it at <= ``TERMINAL_REACH`` of the velocity
            limits (the paper protocol's terminal window, receding): the soft goal and nominal terms alone leave the
            EE ~3 cm and 0.4 rad off the goal pose. A run of a fixed window count (the paper protocol) has its own
            terminal window and switches this off.
        monitor: whether the speed-and-separation monitor acts (``--no-monitor`` sets False; it still observes).
        safety: the monitor's parameters (the scenario's ``[monitor]`` table).
        separation: the numbers of the NLP's chance-constrained separation (used when ``ProblemSpec.separation``).
        forecast_age: a forecast whose first row (the time it was made) is further than this from the step's t [s],
            before or after it, is stale: the step does not use it (status ``stale_forecast``).
        clock_tolerance: a step up to this much earlier than the previous one [s] is clock jitter and accepted;
            earlier is a ConfigError.
        jump_tolerance: a measured state further than this [rad] (joint-space distance) from the held plan's path is
            a state jump (status ``state_jump``): the step replans from it.
        jump_acceleration: after a state jump, the first command differs from the last one by at most this times dt
            in each joint [rad/s^2] (a planner setting until the robot declares acceleration limits).
    """

    replan_every: int = 2
    stop_knots: int = 2
    nominal: str = "task"
    warm_start: str = "shifted"
    terminal_phase: bool = True
    monitor: bool = True
    safety: MonitorSettings = field(default_factory=MonitorSettings)
    separation: SeparationSettings = field(default_factory=SeparationSettings)
    forecast_age: float = 0.5
    clock_tolerance: float = 1e-3
    jump_tolerance: float = 0.1
    jump_acceleration: float = 5.0

    def __post_init__(self) -> None:
        if not isinstance(self.replan_every, int) or self.replan_every < 1:
            raise ConfigError(f"replan_every must be an integer >= 1, got {self.replan_every!r}")
        if self.warm_start not in WARM_STARTS:
            raise ConfigError(f"warm_start must be one of {list(WARM_STARTS)}, got {self.warm_start!r}")
        if self.nominal not in NOMINAL_MODES:
            raise ConfigError(f"nominal must be one of {list(NOMINAL_MODES)}, got {self.nominal!r}")
        if not isinstance(self.stop_knots, int) or self.stop_knots < 1:
            raise ConfigError(f"stop_knots must be an integer >= 1, got {self.stop_knots!r}")
        for name in ("forecast_age", "clock_tolerance", "jump_tolerance", "jump_acceleration"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
        for name, limit in _LIMITS.items():  # the bounds of casadi_hri/limits.py
            check_at_most(getattr(self, name), limit, name)

    def check_horizon(self, horizon: int) -> None:
        """Raise ConfigError unless a window of ``horizon`` intervals holds the ``replan_every`` knots it executes."""
        if self.replan_every > horizon:
            raise ConfigError(f"replan_every ({self.replan_every}) must be <= the horizon ({horizon})")
