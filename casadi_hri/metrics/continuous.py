"""The continuous metrics that tell planners apart where the paper's saturate: separation statistics,
intrusion, gaze angle and task time (:class:`ContinuousMetrics`), and the mean/std over scenarios."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from casadi_hri.exceptions import ConfigError
from casadi_hri.metrics.checks import as_points, finite_vector, increasing_times, same_length
from casadi_hri.metrics.paper import SEPARATION_THRESHOLD

SEPARATION_PERCENTILE = 5.0  # [%] the low percentile of the separation
GAZE_PERCENTILE = 90.0  # [%] the high percentile of the gaze angle
GAZE_WITHIN_DEG: tuple[float, float] = (30.0, 60.0)  # [deg] thresholds of the gaze fractions


def separation_stats(sep: np.ndarray) -> dict[str, float]:
    """Separation over the evaluation frames: minimum, mean and 5th percentile [m] (negative: bodies overlap).

    Args:
        sep: Separation per frame [m], shape (F,) (:func:`separation`).

    Returns:
        ``{"min", "mean", "p5"}`` [m]; p5 is ``numpy.percentile`` with linear interpolation.
    """
    sep = finite_vector(sep, "sep")
    return {
        "min": float(np.min(sep)),
        "mean": float(np.mean(sep)),
        "p5": float(np.percentile(sep, SEPARATION_PERCENTILE)),
    }


def intrusion(times: np.ndarray, sep: np.ndarray, threshold: float = SEPARATION_THRESHOLD) -> float:
    """Intrusion: ∫ max(0, threshold − separation) dt over the frames, by the trapezoid rule [m·s].

    Args:
        times: Frame times [s], shape (F,), strictly increasing, F >= 2.
        sep: Separation per frame [m], shape (F,).
        threshold: d_safe [m].

    Returns:
        The integral [m·s] (0 when the separation never drops below ``threshold``); lower is safer.
    """
    times = increasing_times(times, "times")
    sep = finite_vector(sep, "sep")
    same_length(times=times, sep=sep)
    depth = np.maximum(0.0, threshold - sep)
    return float(np.sum(0.5 * (depth[1:] + depth[:-1]) * np.diff(times)))


def gaze_stats(angles: np.ndarray) -> dict[str, float]:
    """Gaze angle angle(EE − head, object − head) over the frames: mean and 90th percentile [rad], and the fraction
    of frames within 30° and within 60° (inclusive).

    Args:
        angles: Gaze angle per frame [rad], shape (F,) (:func:`visibility_angle`).

    Returns:
        ``{"mean", "p90", "within_30", "within_60"}``.
    """
    angles = finite_vector(angles, "angles")
    stats = {"mean": float(np.mean(angles)), "p90": float(np.percentile(angles, GAZE_PERCENTILE))}
    for degrees in GAZE_WITHIN_DEG:
        stats[f"within_{degrees:.0f}"] = float(np.mean(angles <= math.radians(degrees)))
    return stats


def settle_time(times: np.ndarray, ee: np.ndarray, goal: np.ndarray, tolerance: float) -> float:
    """Task time by position only: the first frame time from which the EE stays within ``tolerance`` of ``goal``.

    Args:
        times: Frame times [s], shape (F,), strictly increasing.
        ee: EE positions at the frames [m], shape (F, 3).
        goal: Goal position [m], shape (3,).
        tolerance: Goal tolerance [m], > 0.

    Returns:
        ``t - times[0]`` [s] (:func:`task_time` with the orientation left free), or ``math.inf`` when the EE is not
        within the tolerance at the last frame.

    Raises:
        ConfigError: If the shapes are wrong or the tolerance is not positive.
    """
    times = increasing_times(times, "times")
    ee = as_points(ee, "ee", leading=1)
    goal = as_points(goal, "goal", leading=0)
    same_length(times=times, ee=ee)
    if not (math.isfinite(tolerance) and tolerance > 0.0):
        raise ConfigError(f"tolerance = {tolerance}; expected a positive goal tolerance [m]")
    held = task_time(times, np.linalg.norm(ee - goal, axis=1), np.zeros(len(times)), tolerance, math.inf)
    return math.inf if math.isnan(held) else held


@dataclass(frozen=True)
class ContinuousMetrics:
    """The metrics beyond the paper's (PROTOCOL.md), which tell planners apart where Dst and Vis saturate.

    Attributes:
        sep_min: Minimum separation over the frames [m] (negative: the body models overlap).
        sep_mean: Mean separation [m].
        sep_p5: 5th percentile of the separation [m].
        intrusion: ∫ max(0, 0.20 m − separation) dt [m·s] (lower is safer).
        gaze_mean: Mean gaze angle [rad] (lower is better).
        gaze_p90: 90th percentile of the gaze angle [rad].
        gaze_within_30: Fraction of frames with a gaze angle within 30° [-].
        gaze_within_60: Fraction of frames with a gaze angle within 60° [-].
        task_time: :func:`task_time` [s] (inf when not reached).
    """

    sep_min: float
    sep_mean: float
    sep_p5: float
    intrusion: float
    gaze_mean: float
    gaze_p90: float
    gaze_within_30: float
    gaze_within_60: float
    task_time: float

    def to_dict(self) -> dict[str, float | None]:
        """The metrics as plain floats (None for an infinite task time), keyed by field name."""
        return {name: float(value) if math.isfinite(value) else None for name, value in asdict(self).items()}


def continuous_metrics(
    frame_times: np.ndarray,
    sep: np.ndarray,
    angles: np.ndarray,
    ee_frames: np.ndarray,
    goal: np.ndarray,
    tolerance: float,
) -> ContinuousMetrics:
    """The :class:`ContinuousMetrics` of one trajectory from its frame quantities.

    Args:
        frame_times: Evaluation frame times [s], shape (F,).
        sep: Separation at the frames [m], shape (F,).
        angles: Gaze angle at the frames [rad], shape (F,).
        ee_frames: EE positions at the frames [m], shape (F, 3).
        goal: EE goal position [m], shape (3,).
        tolerance: Goal tolerance of the task time [m].
    """
    separation_values, gaze = separation_stats(sep), gaze_stats(angles)
    return ContinuousMetrics(
        sep_min=separation_values["min"],
        sep_mean=separation_values["mean"],
        sep_p5=separation_values["p5"],
        intrusion=intrusion(frame_times, sep),
        gaze_mean=gaze["mean"],
        gaze_p90=gaze["p90"],
        gaze_within_30=gaze["within_30"],
        gaze_within_60=gaze["within_60"],
        task_time=settle_time(frame_times, ee_frames, goal, tolerance),
    )


def summarize(values: Sequence[float]) -> tuple[float, float]:
    """Mean and population standard deviation (ddof = 0), as the paper reports over its scenarios.

    Args:
        values: One metric value per scenario.

    Returns:
        (mean, population std).

    Raises:
        ConfigError: If there are no values or one is not finite.
    """
    values = finite_vector(np.asarray(values, dtype=float), "values")
    return float(np.mean(values)), float(np.std(values))


def task_time(
    times: np.ndarray,
    position_errors: np.ndarray,
    orientation_errors: np.ndarray,
    tolerance: float,
    rot_tolerance: float,
) -> float:
    """Task time: the first time, from the start, from which the EE stays within the goal tolerance.

    Args:
        times: Knot times [s], shape (K,).
        position_errors: EE position error to the goal at each knot [m], shape (K,).
        orientation_errors: EE orientation error at each knot [rad], shape (K,).
        tolerance: Position tolerance [m].
        rot_tolerance: Orientation tolerance [rad].

    Returns:
        ``times[i] - times[0]`` for the first knot i from which every knot is within both tolerances [s]; NaN when
        the last knot is not.
    """
    times = finite_vector(times, "times")
    within = (finite_vector(position_errors, "position_errors") <= tolerance) & (
        finite_vector(orientation_errors, "orientation_errors") <= rot_tolerance
    )
    same_length(times=times, within=within)
    if not within[-1]:
        return math.nan
    outside = np.flatnonzero(~within)
    first = outside[-1] + 1 if outside.size else 0
    return float(times[first] - times[0])
