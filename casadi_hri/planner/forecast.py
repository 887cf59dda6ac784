"""The human forecast a planner plans against: means and covariances of the body model's points at any times, of
one person (several people: one forecast each, :mod:`casadi_hri.planner.people`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from casadi_hri.arguments import numbers, show
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import HumanModel
from casadi_hri.limits import MAX_PERSON_ID_CHARS, check_at_most


@dataclass(frozen=True, eq=False)
class Forecast:
    """A probabilistic forecast of a person's points.

    Attributes:
        times: absolute times of the rows (K,) [s], finite and increasing, K >= 2.
        means: point means (K, J, 3) [m], J = the human model's points, in its order.
        covs: point covariances (K, J, 3, 3) [m^2], symmetric positive definite.
        person: the person's id (results and verdicts name them by it); "" for a single unnamed person.
        human: the person's body model, or None: the one the planner declared for them (checked by the planner:
            a forecast of another model is a ConfigError).
    """

    times: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    person: str = ""
    human: HumanModel | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.person, str) or len(self.person) > MAX_PERSON_ID_CHARS:
            raise ConfigError(
                f"forecast person = {show(self.person)}; expected an id, a string of <= {MAX_PERSON_ID_CHARS} "
                "characters (MAX_PERSON_ID_CHARS)"
            )
        if self.human is not None and not isinstance(self.human, HumanModel):
            raise ConfigError(f"forecast human = {show(self.human)}; expected a HumanModel or None")
        object.__setattr__(self, "times", numbers(self.times, "forecast times", ("K",)))
        if self.times.size < 2:
            raise ConfigError(
                f"forecast times = {self.times.tolist()} hold {self.times.size} rows; expected K >= 2 rows to "
                "interpolate between (the window's knots, e.g. t + dt * arange(N + 1))"
            )
        K = self.times.size
        means = numbers(self.means, "forecast means", (K, "J", 3), finite=False)  # not finite: a status at the step
        covs = numbers(self.covs, "forecast covs", (K, means.shape[1], 3, 3), finite=False)
        if means.shape[1] < 1:
            raise ConfigError(f"forecast means have shape {means.shape}; expected (K, J, 3) with J >= 1 points")
        if np.any(self.times[1:] <= self.times[:-1]):
            raise ConfigError(f"forecast times = {show(self.times)}; expected times [s] that increase")
        check_at_most(float(np.abs(self.times).max()), "MAX_ABS_TIME", "the largest |forecast time| [s]")
        if self.human is not None and means.shape[1] != self.human.size:
            raise ConfigError(
                f"forecast of {self.person or 'a person'!r} has {means.shape[1]} points per row but its human model "
                f"{self.human.name!r} has {self.human.size}"
            )
        object.__setattr__(self, "means", means)
        object.__setattr__(self, "covs", covs)

    def is_at(self, times: np.ndarray) -> bool:
        """Whether the forecast's rows are at ``times`` [s] (to 1 ns): then :meth:`at` returns them as they are."""
        return times.shape == self.times.shape and bool(np.abs(times - self.times).max() <= 1e-9)

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Means and covariances linearly interpolated at ``times`` [s], held beyond the forecast's ends."""
        if self.is_at(times):
            return self.means, self.covs
        hi = np.clip(np.searchsorted(self.times, times, side="right"), 1, len(self.times) - 1)
        lo = hi - 1
        with np.errstate(over="ignore"):  # rows 1e-300 s apart: the weight overflows to inf, clipped to 1
            w = np.clip((times - self.times[lo]) / (self.times[hi] - self.times[lo]), 0.0, 1.0)
        means = (1 - w)[:, None, None] * self.means[lo] + w[:, None, None] * self.means[hi]
        covs = (1 - w)[:, None, None, None] * self.covs[lo] + w[:, None, None, None] * self.covs[hi]
        return means, covs


def positive_definite(covs: np.ndarray) -> bool:
    """Whether every symmetric part of the 3x3 matrices covs (..., 3, 3) is positive definite (Sylvester's
    criterion on the leading minors; a few microseconds where a batched eigvalsh takes tens). Entries beyond ~1e150
    overflow the minors quietly: an infinite minor counts as positive, a NaN one (inf - inf) as not."""
    with np.errstate(over="ignore", invalid="ignore"):
        return _leading_minors_positive(np.asarray(covs, dtype=float))


def _leading_minors_positive(covs: np.ndarray) -> bool:
    a, d, f = covs[..., 0, 0], covs[..., 1, 1], covs[..., 2, 2]
    b = 0.5 * (covs[..., 0, 1] + covs[..., 1, 0])
    c = 0.5 * (covs[..., 0, 2] + covs[..., 2, 0])
    e = 0.5 * (covs[..., 1, 2] + covs[..., 2, 1])
    minor2 = a * d - b * b
    det = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c)
    return bool(np.all(a > 0) and np.all(minor2 > 0) and np.all(det > 0))
