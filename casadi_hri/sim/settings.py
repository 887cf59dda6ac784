"""What a simulated run adds to the planner's settings: when it stops and when the goal counts as reached."""

from __future__ import annotations

import math
from dataclasses import dataclass

from casadi_hri.exceptions import ConfigError
from casadi_hri.limits import check_at_most

_LIMITS = {
    "goal_tolerance": "MAX_GOAL_TOLERANCE",
    "rot_tolerance": "MAX_ROT_TOLERANCE",
    "rest_tolerance": "MAX_REST_TOLERANCE",
}


@dataclass(frozen=True)
class SimSettings:
    """Settings of the simulated receding-horizon loop (the planner's are
    :class:`~casadi_hri.planner.task.PlannerSettings`).

    Attributes:
        windows: run exactly this many windows, executing the last plan to its end (the paper's protocol), or None
            (run until the goal is held or the time limit).
        time_limit: stop after this much task time [s].
        goal_tolerance: position tolerance [m] of the goal check.
        rot_tolerance: orientation tolerance [rad] of the goal check.
        rest_tolerance: max |u| [rad/s] that counts as at rest.
        target_in_last_window: with ``windows``, the last window fixes its final knot to the joint target (the
            paper's code does this: its final window is a CoMOTO problem with a goal constraint).
        retreat: after an executed segment that ends in a protective stop, plan a retreat window
            (``Planner.step(retreat=True)``); False: plan toward the goal again from where the arm stopped.
    """

    windows: int | None = None
    time_limit: float = 15.0
    goal_tolerance: float = 0.01
    rot_tolerance: float = 0.05
    rest_tolerance: float = 1e-3
    target_in_last_window: bool = False
    retreat: bool = True

    def __post_init__(self) -> None:
        if self.windows is not None and (not isinstance(self.windows, int) or self.windows < 1):
            raise ConfigError(f"windows must be an integer >= 1 or absent, got {self.windows!r}")
        for name in ("goal_tolerance", "rot_tolerance", "rest_tolerance"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
            check_at_most(value, _LIMITS[name], name)
        if not isinstance(self.retreat, bool):
            raise ConfigError(f"retreat must be true or false, got {self.retreat!r}")
        if not self.time_limit > 0:
            raise ConfigError(f"time_limit must be > 0 s, got {self.time_limit!r}")
