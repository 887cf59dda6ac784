"""What one :meth:`Planner.step` returns (:class:`Step`) and the deceleration ramp of the fallback chain."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from casadi_hri.core.solver import PlanResult
from casadi_hri.exceptions import ConfigError
from casadi_hri.planner.forecast import Forecast
from casadi_hri.planner.outcome import Outcome
from casadi_hri.safety.governor import follow
from casadi_hri.safety.tracker import JointLimits

TIME_TOLERANCE = 1e-9  # [s] of a sample time at the ends of the horizon


@dataclass(frozen=True, eq=False)
class Tracking:
    """What :meth:`Step.sample` needs beyond the plan: the limits, the control rate and the velocity at the start.

    Attributes:
        limits: the joint limits the reference keeps.
        rate: the control rate [Hz] of the acceleration-limited reference.
        velocity: the commanded joint velocity when the step starts [rad/s] (nq,).
    """

    limits: JointLimits
    rate: float
    velocity: np.ndarray


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A step's reference at a control rate, the shape of a ROS ``trajectory_msgs/JointTrajectory``.

    Attributes:
        time_from_start: sample times from the step's time (n,) [s].
        positions: (n, nq) [rad]. velocities: (n, nq) [rad/s]. accelerations: (n, nq) [rad/s^2].
    """

    time_from_start: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray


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
        fallback: "none" (the solved plan; for a ``truncated`` outcome, as the safety filter cut it), "shifted_plan"
            or "decelerate".
        iterations: solver iterations (-1 when no solve ran).
        timings: wall times [s]: "pack", "solve", "filter" and "total" (from forecast to emitted plan).
        cost: the weighted cost of each term [-] of a solved plan (empty for a fallback); computed on first access,
            so that a control loop that never reads it does not pay for it.
        human_means: the forecast used at the knots, the spec's points (N+1, J, 3) [m], or None.
        human_covs: its covariances (N+1, J, 3, 3) [m^2], or None.
        others: with several people, the forecasts used of those present besides the designated one, at the knots
            (of all their model's points, with their ids).
        plan: the solver's raw result, or None.
        terminal: whether the plan's last knot was fixed to the joint target (``x_terminal`` or the terminal phase).
        breakdown: what computes ``cost`` (the solver's per-term breakdown of this plan), or None.
        tracking: the limits, rate and start velocity of :meth:`sample` (set by the planner), or None.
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
    others: tuple[Forecast, ...] = ()
    plan: PlanResult | None = field(default=None, repr=False)
    terminal: bool = False
    breakdown: Callable[[], dict[str, float]] | None = field(default=None, repr=False)
    tracking: Tracking | None = field(default=None, repr=False)

    @cached_property
    def cost(self) -> dict[str, float]:
        return self.breakdown() if self.breakdown is not None else {}

    @cached_property
    def _ticks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The acceleration-limited reference at the control rate: positions at the tick starts (n + 1, nq), the
        velocity of each tick (n + 1, nq; row 0 the start velocity) and the acceleration at its start (n, nq)."""
        if self.tracking is None:
            raise ConfigError("this Step has no tracking limits (it was not made by Planner.step)")
        tracking, dt = self.tracking, float(self.times[1] - self.times[0])
        period, n = 1.0 / tracking.rate, round((self.times[-1] - self.time) * tracking.rate)
        q, v = np.empty((n + 1, self.X.shape[1])), np.empty((n + 1, self.X.shape[1]))
        a = np.empty((n, self.X.shape[1]))
        q[0], v[0] = self.X[0], tracking.velocity
        for i in range(n):
            tick = (i * period, (i + 1) * period)
            q[i + 1], v[i + 1], a[i] = follow(self.X, dt, *tick, q[i], v[i], tracking.limits, period)
        return q, v, a

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The plan as an acceleration-limited reference at time t [s] inside the horizon [time, times[-1]].

        The reference is what the per-tick governor (``Planner.command``) commands at full speed: the tracker of
        :mod:`casadi_hri.safety.tracker` following the plan's joint path at the control rate (``tracking.rate``),
        from the velocity commanded when the step started: one velocity per tick, which changes at the tick's start
        by at most a_max / rate (``qdd`` is that change over the tick). It keeps the position, velocity and
        acceleration limits. The monitor's scale is applied per tick by ``Planner.command``.

        Returns:
            q [rad], qd [rad/s], qdd [rad/s^2], each (nq,).

        Raises:
            ConfigError: t outside the horizon or not finite, or a Step without ``tracking``.
        """
        number = isinstance(t, int | float | np.floating) and not isinstance(t, bool)
        if not (number and self.time - TIME_TOLERANCE <= t <= self.times[-1] + TIME_TOLERANCE):
            raise ConfigError(f"t = {t!r} s is outside the step's horizon [{self.time}, {self.times[-1]}] s")
        q, v, a = self._ticks
        rate = self.tracking.rate
        i = min(max(int(np.floor((t - self.time) * rate + 1e-6)), 0), len(a) - 1)  # a tick's start is in it
        tau = min(max(t - self.time - i / rate, 0.0), 1.0 / rate)
        return q[i] + v[i + 1] * tau, v[i + 1].copy(), a[i].copy()

    def trajectory(self, rate: float) -> Trajectory:
        """The reference of :meth:`sample` at ``rate`` [Hz] over the horizon (a JointTrajectory's points).

        Raises:
            ConfigError: a rate that is not a finite number in [1, 10000] Hz.
        """
        if not (isinstance(rate, int | float) and not isinstance(rate, bool) and 1.0 <= rate <= 10_000.0):
            raise ConfigError(f"rate = {rate!r}; expected a number of Hz in [1, 10000]")
        span = float(self.times[-1] - self.time)
        offsets = np.arange(int(np.floor(span * rate + 1e-9)) + 1) / rate
        samples = [self.sample(self.time + dt) for dt in offsets]
        q, qd, qdd = (np.array(part) for part in zip(*samples, strict=True))
        return Trajectory(offsets, q, qd, qdd)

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
