"""What the planner is asked to do (:class:`Task`: start, target, goal set, object) and how its loop runs
(:class:`LoopSettings`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from casadi_hri.core.robot import Robot
from casadi_hri.core.separation import SeparationSettings
from casadi_hri.exceptions import ConfigError
from casadi_hri.limits import check_at_most
from casadi_hri.safety.monitor import MonitorSettings

NOMINAL_MODES = ("task", "window")
_LIMITS = {
    "replan_every": "MAX_HORIZON",
    "stop_knots": "MAX_STOP_KNOTS",
    "goal_tolerance": "MAX_GOAL_TOLERANCE",
    "rot_tolerance": "MAX_ROT_TOLERANCE",
    "rest_tolerance": "MAX_REST_TOLERANCE",
}
WARM_STARTS = ("shifted", "nominal")


@dataclass(frozen=True, eq=False)
class Task:
    """What the robot must do.

    Attributes:
        start: start joint positions (nq,) [rad], within the limits.
        target: joint target (nq,) [rad]; the goal pose is its EE pose.
        legible_goal: the true goal of the legibility term (3,) [m].
        other_goals: the other goal candidates (G-1, 3) [m].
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
        for name in ("start", "target", "legible_goal", "object"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        object.__setattr__(self, "other_goals", np.asarray(self.other_goals, dtype=float).reshape(-1, 3))
        if not isinstance(self.task_knots, int | np.integer) or isinstance(self.task_knots, bool):
            raise ConfigError(f"task_knots must be an integer >= 2, got {self.task_knots!r}")
        if self.task_knots < 2:
            raise ConfigError(f"task_knots must be an integer >= 2, got {self.task_knots!r}")
        for name in ("legible_goal", "object"):
            if getattr(self, name).shape != (3,):
                raise ConfigError(f"task.{name} must be a 3-vector [m], got shape {getattr(self, name).shape}")
        for name in ("start", "target", "legible_goal", "other_goals", "object"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ConfigError(f"task.{name} must be finite, got {getattr(self, name).tolist()}")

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
class LoopSettings:
    """Settings of the planner and of the simulated receding-horizon loop.

    Attributes:
        replan_every: knots R executed per window (1..N); the planner expects a step every R knots.
        windows: simulation: run exactly this many windows, executing the last plan to its end (the paper's
            protocol), or None.
        time_limit: simulation: stop after this much task time [s].
        goal_tolerance: position tolerance [m] of the goal check.
        rot_tolerance: orientation tolerance [rad] of the goal check.
        rest_tolerance: max |u| [rad/s] that counts as at rest.
        stop_knots: knots over which the decelerate fallback brings the arm to rest.
        target_in_last_window: with ``windows``, the last window fixes its final knot to the joint target (the
            paper's code does this: its final window is a CoMOTO problem with a goal constraint).
        nominal: "task" (track the task's joint line by absolute knot) or "window" (re-anchor it at each window).
        warm_start: initial guess of each window: "shifted" (the previous plan shifted by the executed knots) or
            "nominal" (the window's nominal joint path; each window starts afresh near the task's line instead of
            from the previous local optimum; more iterations).
        terminal_phase: without ``windows`` (run until the goal), fix each window's last knot to the joint target
            once the task's nominal reaches it within the window and the joint line from the measured state reaches
            it at <= :data:`TERMINAL_REACH` of the velocity limits (the paper protocol's terminal window, receding):
            the soft goal and nominal terms alone leave the EE ~3 cm and 0.4 rad off the goal pose.
        monitor: whether the speed-and-separation monitor acts (``--no-monitor`` sets False; it still observes).
        safety: the monitor's parameters (the scenario's ``[monitor]`` table).
        separation: the numbers of the NLP's chance-constrained separation (used when ``ProblemSpec.separation``).
    """

    replan_every: int = 2
    windows: int | None = None
    time_limit: float = 15.0
    goal_tolerance: float = 0.01
    rot_tolerance: float = 0.05
    rest_tolerance: float = 1e-3
    stop_knots: int = 2
    target_in_last_window: bool = False
    nominal: str = "task"
    warm_start: str = "shifted"
    terminal_phase: bool = True
    monitor: bool = True
    safety: MonitorSettings = field(default_factory=MonitorSettings)
    separation: SeparationSettings = field(default_factory=SeparationSettings)

    def __post_init__(self) -> None:
        if not isinstance(self.replan_every, int) or self.replan_every < 1:
            raise ConfigError(f"replan_every must be an integer >= 1, got {self.replan_every!r}")
        if self.windows is not None and (not isinstance(self.windows, int) or self.windows < 1):
            raise ConfigError(f"windows must be an integer >= 1 or absent, got {self.windows!r}")
        for name in ("goal_tolerance", "rot_tolerance", "rest_tolerance"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
        if not self.time_limit > 0:
            raise ConfigError(f"time_limit must be > 0 s, got {self.time_limit!r}")
        if self.warm_start not in WARM_STARTS:
            raise ConfigError(f"warm_start must be one of {list(WARM_STARTS)}, got {self.warm_start!r}")
        if self.nominal not in NOMINAL_MODES:
            raise ConfigError(f"nominal must be one of {list(NOMINAL_MODES)}, got {self.nominal!r}")
        if not isinstance(self.stop_knots, int) or self.stop_knots < 1:
            raise ConfigError(f"stop_knots must be an integer >= 1, got {self.stop_knots!r}")
        for name, limit in _LIMITS.items():  # the bounds of casadi_hri/limits.py
            check_at_most(getattr(self, name), limit, name)

    def check_horizon(self, horizon: int) -> None:
        """Raise ConfigError unless a window of ``horizon`` intervals holds the ``replan_every`` knots it executes."""
        if self.replan_every > horizon:
            raise ConfigError(f"replan_every ({self.replan_every}) must be <= the horizon ({horizon})")
