"""What one :meth:`Planner.step` returns (:class:`Step`) and the deceleration ramp of the fallback chain."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from casadi_hri.core.solver import PlanResult
from casadi_hri.planner.outcome import Outcome


@dataclass(frozen=True, eq=False)
class Step:
    """The outcome of one :meth:`Planner.step`.

    Attributes:
        time: the step's time t [s] (the plan's first knot).
        times: the plan's knot times (N+1,) [s].
        X: the emitted plan's positions (N+1, nq) [rad], X[0] the measured state clamped into the limits (for an
            invalid measurement, the state the held plan implies).
        U: the emitted plan's velocities (N, nq) [rad/s]; it satisfies the limits (the safety filter ran).
        command: the velocity to send now, U[0] [rad/s].
        outcome: what the step did (:class:`~casadi_hri.planner.outcome.Outcome`).
        reason: why: the solver's status for a solve that ran, else what went wrong.
        fallback: "none" (the solved plan), "shifted_plan" or "decelerate".
        iterations: solver iterations (-1 when no solve ran).
        timings: wall times [s]: "pack", "solve", "filter" and "total" (from forecast to emitted plan).
        cost: the weighted cost of each term [-] of a solved plan (empty for a fallback); computed on first access,
            so that a control loop that never reads it does not pay for it.
        human_means: the forecast used at the knots, the spec's points (N+1, J, 3) [m], or None.
        human_covs: its covariances (N+1, J, 3, 3) [m^2], or None.
        plan: the solver's raw result, or None.
        terminal: whether the plan's last knot was fixed to the joint target (``x_terminal`` or the terminal phase).
        breakdown: what computes ``cost`` (the solver's per-term breakdown of this plan), or None.
    """

    time: float
    times: np.ndarray
    X: np.ndarray
    U: np.ndarray
    command: np.ndarray
    outcome: Outcome
    reason: str
    fallback: str
    iterations: int
    timings: dict[str, float]
    human_means: np.ndarray | None = None
    human_covs: np.ndarray | None = None
    plan: PlanResult | None = field(default=None, repr=False)
    terminal: bool = False
    breakdown: Callable[[], dict[str, float]] | None = field(default=None, repr=False)

    @cached_property
    def cost(self) -> dict[str, float]:
        return self.breakdown() if self.breakdown is not None else {}

    @property
    def status(self) -> str:
        """The status of a result file, made from the outcome and the reason: the solver's status for a solve that
        ran ("Solve_Succeeded"), else "<outcome>: <reason>" ("prediction_failed: no forecast")."""
        return self.outcome.status(self.reason)

    @property
    def success(self) -> bool:
        """Whether the emitted plan is this step's solved plan (no fallback)."""
        return self.fallback == "none"


def decelerate(v: np.ndarray, n: int, stop_knots: int) -> np.ndarray:
    """n controls that ramp velocity v linearly to zero over stop_knots knots, then hold zero: (n, nq)."""
    scale = np.clip(1.0 - np.arange(1, n + 1) / stop_knots, 0.0, 1.0)
    return scale[:, None] * v[None, :]
