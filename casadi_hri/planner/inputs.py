"""What :meth:`Planner.step` is given, checked like sensor data.

Misuse (a wrong type, shape or a time that goes backwards) raises :class:`~casadi_hri.exceptions.ConfigError`
naming the argument, its value and what is expected, before the planner's state changes. A measurement that is
merely bad gets an :class:`~casadi_hri.planner.outcome.Outcome` and a safe behaviour instead (:func:`measure`,
:func:`forecast_window`). :class:`StepClock` keeps the steps' times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np

from casadi_hri.core.robot import Robot
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import HumanModel
from casadi_hri.limits import MAX_JOINT_POSITION
from casadi_hri.planner.forecast import Forecast, positive_definite
from casadi_hri.planner.held_plan import HeldPlan
from casadi_hri.planner.outcome import Outcome
from casadi_hri.planner.task import PlannerSettings

LIMIT_TOLERANCE = 1e-9  # [rad] a measured state beyond a position limit by at most this is within it (rounding)
NOT_FINITE = "prediction contains NaN or Inf"  # reasons of Outcome.PREDICTION_FAILED
NOT_POSITIVE_DEFINITE = "prediction has a covariance that is not positive definite"
TERMINAL_TOLERANCE = 1e-6  # [rad] an x_terminal beyond a position limit by at most this is within it (a solver's plan)


def _shown(value: object) -> str:
    """A value for a message: its repr, at most 200 characters (an integer of thousands of digits has none)."""
    try:
        return repr(value)[:200]
    except ValueError:
        return f"<{type(value).__name__} too large to show>"


def _vector(value: object, name: str, robot: Robot) -> np.ndarray:
    """``value`` as a joint vector (nq,) of floats; ConfigError naming ``name`` otherwise."""
    try:
        if getattr(getattr(value, "dtype", None), "kind", "") == "c":  # NumPy would drop the imaginary parts
            raise TypeError
        q = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{name} must be {robot.nq} numbers [rad], got {_shown(value)}") from None
    if q.shape != (robot.nq,):
        raise ConfigError(f"{name} has shape {q.shape}; robot {robot.name!r} has {robot.nq} joints")
    return q


def state_argument(q_measured: object, robot: Robot) -> np.ndarray:
    """The measured state as a float vector (nq,) [rad] (not copied); its values are checked by :func:`measure`.

    Raises:
        ConfigError: not numbers, or not one per joint.
    """
    return _vector(q_measured, "q_measured", robot)


def velocity_argument(v_measured: object, robot: Robot) -> np.ndarray | None:
    """The measured joint velocity as a float vector (nq,) [rad/s], or None; its values are checked by
    :func:`measure`.

    Raises:
        ConfigError: not numbers, or not one per joint.
    """
    return None if v_measured is None else _vector(v_measured, "v_measured", robot)


def time_argument(t: object) -> float:
    """The step's time [s] as a float.

    Raises:
        ConfigError: not a finite real number.
    """
    try:
        finite = type(t) is float or (not isinstance(t, bool) and isinstance(t, Real))
        finite = finite and math.isfinite(t)
    except OverflowError:  # an integer beyond the floats
        finite = False
    if not finite:
        raise ConfigError(f"t must be a finite time [s], got {_shown(t)}")
    return float(t)


def executed_argument(executed: object) -> int | None:
    """The knots executed since the previous step: None (from the elapsed time) or an integer >= 0.

    Raises:
        ConfigError: anything else (a float, NaN, a negative count).
    """
    if executed is None or (type(executed) is int and executed >= 0):
        return executed
    if isinstance(executed, bool) or not isinstance(executed, Integral) or executed < 0:
        raise ConfigError(f"executed must be None or an integer >= 0 (knots), got {_shown(executed)}")
    return int(executed)


def forecast_argument(forecast: object, points: int, model: str) -> Forecast | None:
    """The forecast, checked against the human model's structure (its data are checked by the step).

    Args:
        forecast: a :class:`Forecast` or None.
        points: the human model's number of points.
        model: its name, for the message.

    Raises:
        ConfigError: not a Forecast, times that do not increase (edited after Forecast checked them), or another
            number of points than the model has.
    """
    if forecast is None:
        return None
    if not isinstance(forecast, Forecast):
        raise ConfigError(f"forecast must be a casadi_hri.Forecast or None, got {type(forecast).__name__}")
    if not (forecast.times[1:] > forecast.times[:-1]).all():  # rows: Forecast has >= 2; its arrays may be edited
        raise ConfigError(f"forecast times must increase, got {_shown(forecast.times.tolist())}")
    J = forecast.means.shape[1]
    if J != points:
        raise ConfigError(f"the forecast has {J} points per row but the human model {model!r} has {points}")
    return forecast


def terminal_argument(x_terminal: object, robot: Robot) -> np.ndarray | None:
    """The terminal state [rad] (nq,), or None.

    Raises:
        ConfigError: not numbers, the wrong shape, not finite, or outside the joint position limits.
    """
    if x_terminal is None:
        return None
    x = _vector(x_terminal, "x_terminal", robot)
    outside = ~(np.abs(x) <= MAX_JOINT_POSITION) | (x < robot.lower - TERMINAL_TOLERANCE)
    outside |= x > robot.upper + TERMINAL_TOLERANCE
    if outside.any():
        j = int(np.argmax(outside))
        raise ConfigError(
            f"x_terminal joint {robot.joint_names[j]!r} = {x[j]:g} must be within its limits "
            f"[{robot.lower[j]:g}, {robot.upper[j]:g}] (and |x| <= MAX_JOINT_POSITION = {MAX_JOINT_POSITION:g})"
        )
    return x


def check_flags(missing_reason: object, retreat: object) -> None:
    """Raise ConfigError unless ``missing_reason`` is a str and ``retreat`` a bool."""
    if not isinstance(missing_reason, str) or not isinstance(retreat, (bool, np.bool_)):
        raise ConfigError(
            f"missing_reason must be a str and retreat a bool, got {_shown(missing_reason)}, {_shown(retreat)}"
        )


class StepClock:
    """The times of the steps since the task started (:meth:`Planner.reset`).

    Args:
        dt: the knot spacing [s].
        tolerance: a step this much earlier than the previous one [s] is clock jitter and accepted.
    """

    def __init__(self, dt: float, tolerance: float) -> None:
        self.dt, self.tolerance = dt, tolerance
        self.start: float | None = None  # time of the task's knot 0 [s]
        self.last: float | None = None  # time of the previous step [s]

    def check(self, t: float) -> None:
        """Raise ConfigError if t [s] is before the previous step by more than the jitter tolerance."""
        if self.last is not None and t < self.last - self.tolerance:
            raise ConfigError(
                f"time went backwards: step at t = {t} s after a step at t = {self.last} s "
                f"(clock_tolerance {self.tolerance:g} s)"
            )

    def advance(self, t: float, executed: int | None) -> tuple[int, int]:
        """Record a step at t [s] (checked by :meth:`check`); return the knots executed since the previous step
        (``executed``, default the elapsed time over dt, rounded; 0 at the first step) and the task's knot at t."""
        if self.start is None:
            self.start, executed = t, 0
        elif executed is None:
            executed = max(round((t - self.last) / self.dt), 0)
        self.last = t
        return executed, round((t - self.start) / self.dt)


@dataclass(frozen=True, eq=False)
class Measurement:
    """The state a step plans from.

    Attributes:
        q: the state (nq,) [rad]: the measured one clamped into the limits, or for an invalid measurement the state
            the held plan implies.
        outcome: None (as measured), or INVALID_MEASUREMENT, OUTSIDE_LIMITS or STATE_JUMP.
        reason: why, for the status.
        jumped: whether q is further than ``jump_tolerance`` from the held plan's path (the first command is then
            acceleration-limited).
        v: the joint velocity (nq,) [rad/s] the plan's first acceleration row is against: the measured one clipped
            to the velocity limits, else the last commanded one.
    """

    q: np.ndarray
    outcome: Outcome | None = None
    reason: str = ""
    jumped: bool = False
    v: np.ndarray | None = None

    @property
    def invalid(self) -> bool:
        """Whether there is no usable measurement (no solve runs)."""
        return self.outcome is Outcome.INVALID_MEASUREMENT


def measure(
    q: np.ndarray,
    robot: Robot,
    held: HeldPlan,
    start: np.ndarray,
    settings: PlannerSettings,
    implied: np.ndarray | None = None,
    velocity: np.ndarray | None = None,
    commanded: np.ndarray | None = None,
) -> Measurement:
    """Check a measured state (nq,) [rad] and velocity against the limits and the held plan.

    Args:
        q: the measured state (from :func:`state_argument`).
        robot: the robot (limits, joint names).
        held: the plan executed since the previous step (shifted by the executed knots).
        start: the state to assume when the measurement is invalid before any plan (the task's start) [rad].
        settings: ``jump_tolerance``.
        implied: the state the last command implies [rad] (the governor's, once a control loop ticked along the
            held plan: :meth:`Planner.command` or the simulator), or None: then a state off the held plan's path.
        velocity: the measured velocity [rad/s] (from :func:`velocity_argument`), or None: then ``commanded``.
        commanded: the last commanded velocity [rad/s] (the governor's; default 0, at rest).
    """
    names = robot.joint_names
    magnitude = np.abs(q)
    state = held.state if not held.empty else start
    if not magnitude.max() <= MAX_JOINT_POSITION:  # NaN, Inf and beyond
        j = int(np.argmax(~(magnitude <= MAX_JOINT_POSITION)))
        return Measurement(
            state.copy(),
            Outcome.INVALID_MEASUREMENT,
            f"q_measured joint {names[j]!r} = {q[j]:g} is not a finite value within +-{MAX_JOINT_POSITION:g} "
            "(MAX_JOINT_POSITION); decelerating on the held plan",
        )
    if velocity is None:
        v = np.zeros(robot.nq) if commanded is None else np.asarray(commanded, dtype=float).copy()
    elif not np.isfinite(velocity).all():
        j = int(np.argmax(~np.isfinite(velocity)))
        reason = f"v_measured joint {names[j]!r} = {velocity[j]:g} is not finite; decelerating on the held plan"
        return Measurement(state.copy(), Outcome.INVALID_MEASUREMENT, reason)
    else:  # beyond the limits: the arm cannot be commanded faster, and the first row would be infeasible
        v = np.minimum(np.maximum(velocity, -robot.velocity_limit), robot.velocity_limit)
    clamped = np.minimum(np.maximum(q, robot.lower), robot.upper)  # np.clip without its Python overhead
    outcome, reason = None, ""
    beyond = np.abs(q - clamped)
    if beyond.max() > LIMIT_TOLERANCE:
        j = int(np.argmax(beyond))
        side, limit = ("below its lower", robot.lower[j]) if q[j] < clamped[j] else ("above its upper", robot.upper[j])
        others = int(np.count_nonzero(beyond > LIMIT_TOLERANCE)) - 1
        reason = f"q_measured joint {names[j]!r} = {q[j]:.6g} is {beyond[j]:.3g} {side} limit {limit:.6g}"
        reason += f" (and {others} more joint(s))" if others else ""
        outcome, reason = Outcome.OUTSIDE_LIMITS, reason + "; planned from the state clamped into the limits"
    jumped, expected = False, held.state if implied is None else implied
    off = clamped - expected if expected is not None else None
    if off is not None and math.sqrt(off @ off) > settings.jump_tolerance:
        # Without ticks, the arm may have been slowed or stopped by a monitor: it is still on the held plan's path.
        distance = held.path_distance(clamped) if implied is None else math.sqrt(off @ off)
        jumped = distance > settings.jump_tolerance
        if jumped and outcome is None:
            outcome = Outcome.STATE_JUMP
            where = "the held plan's path" if implied is None else "the state the last command implies"
            reason = (
                f"q_measured is {distance:.3g} rad from {where} (jump_tolerance "
                f"{settings.jump_tolerance:g} rad); replanned from it, the first command within jump_acceleration "
                f"{settings.jump_acceleration:g} rad/s^2 of the last"
            )
    return Measurement(clamped, outcome, reason, jumped, v)


def forecast_window(
    forecast: Forecast | None, times: np.ndarray, max_age: float, whole: bool, missing_reason: str = "no forecast"
) -> tuple[tuple[np.ndarray, np.ndarray] | None, tuple[Outcome, str] | None]:
    """A forecast's means and covariances at the knot ``times`` [s], or why there are none.

    Args:
        forecast: the forecast, or None (then ``missing_reason`` says why).
        times: the window's knot times [s]; ``times[0]`` is the step's t.
        max_age: the largest distance of its first row from t [s] (``PlannerSettings.forecast_age``).
        whole: whether the window uses all of its points: then, at the knot times already, it is returned as it is
            and the window's parameter function checks its values.

    Returns:
        (means, covs) or None, and None or (PREDICTION_FAILED or STALE_FORECAST, the reason).
    """
    if forecast is None:
        return None, (Outcome.PREDICTION_FAILED, missing_reason)
    stale = forecast_age_problem(forecast, float(times[0]), max_age)
    if stale:
        return None, (Outcome.STALE_FORECAST, stale)
    if whole and forecast.is_at(times):
        return (forecast.means, forecast.covs), None
    if not (np.isfinite(forecast.means).all() and np.isfinite(forecast.covs).all()):
        return None, (Outcome.PREDICTION_FAILED, NOT_FINITE)
    return forecast.at(times), None


def forecast_age_problem(forecast: Forecast, t: float, max_age: float) -> str:
    """ "" or why a forecast whose first row is at ``forecast.times[0]`` (the time it was made) is unusable at t [s]:
    further than ``max_age`` [s] in the past (stale) or in the future."""
    age = t - float(forecast.times[0])
    if abs(age) <= max_age:
        return ""
    when = f"{age:g} s before" if age > 0 else f"{-age:g} s after"
    return f"the forecast starts at {forecast.times[0]:g} s, {when} t = {t:g} s (forecast_age {max_age:g} s)"


def checked_forecast(forecast: object, times: np.ndarray, human: HumanModel) -> tuple[np.ndarray, np.ndarray, str]:
    """:meth:`Planner.check_forecast <casadi_hri.planner.planner.Planner.check_forecast>` for the human model."""
    forecast = forecast_argument(forecast, human.size, human.name)
    window, failure = forecast_window(forecast, times, math.inf, whole=False)
    if failure is not None:
        return forecast.means, forecast.covs, failure[1]
    return *window, "" if positive_definite(window[1]) else NOT_POSITIVE_DEFINITE


def check_parts(**parts: tuple[object, type, str]) -> None:
    """ConfigError naming the first part of a Planner (argument name -> (value, type, what is expected)) of another
    type."""
    for name, (value, expected, wanted) in parts.items():
        if not isinstance(value, expected):
            raise ConfigError(f"Planner {name} = {value!r:.200} is a {type(value).__name__}; expected {wanted}")
