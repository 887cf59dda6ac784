"""The human forecast a planner plans against: means and covariances of the body model's points at any times."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from casadi_hri.exceptions import ConfigError


@dataclass(frozen=True, eq=False)
class Forecast:
    """A probabilistic forecast of the person's points.

    Attributes:
        times: absolute times of the rows (K,) [s], increasing.
        means: point means (K, J, 3) [m], J = the human model's points, in its order.
        covs: point covariances (K, J, 3, 3) [m^2], symmetric positive definite.
    """

    times: np.ndarray
    means: np.ndarray
    covs: np.ndarray

    def __post_init__(self) -> None:
        for name in ("times", "means", "covs"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        K = len(self.times) if self.times.ndim == 1 else -1
        J = self.means.shape[1] if self.means.ndim == 3 else -1
        if K < 1 or self.means.shape != (K, J, 3) or self.covs.shape != (K, J, 3, 3):
            raise ConfigError(
                f"forecast shapes times {self.times.shape}, means {self.means.shape}, covs {self.covs.shape}; "
                "expected (K,), (K, J, 3), (K, J, 3, 3)"
            )

    def is_at(self, times: np.ndarray) -> bool:
        """Whether the forecast's rows are at ``times`` [s] (to 1 ns): then :meth:`at` returns them as they are."""
        return times.shape == self.times.shape and bool(np.abs(times - self.times).max() <= 1e-9)

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Means and covariances linearly interpolated at ``times`` [s], held beyond the forecast's ends."""
        if self.is_at(times):
            return self.means, self.covs
        if np.any(np.diff(self.times) <= 0):
            raise ConfigError(f"forecast times must increase, got {self.times.tolist()}")
        hi = np.clip(np.searchsorted(self.times, times, side="right"), 1, max(len(self.times) - 1, 1))
        lo = hi - 1
        span = np.where(len(self.times) > 1, self.times[hi] - self.times[lo], 1.0)
        w = np.clip((times - self.times[lo]) / span, 0.0, 1.0) if len(self.times) > 1 else np.zeros(len(times))
        means = (1 - w)[:, None, None] * self.means[lo] + w[:, None, None] * self.means[hi]
        covs = (1 - w)[:, None, None, None] * self.covs[lo] + w[:, None, None, None] * self.covs[hi]
        return means, covs


def positive_definite(covs: np.ndarray) -> bool:
    """Whether every symmetric part of the 3x3 matrices covs (..., 3, 3) is positive definite (Sylvester's
    criterion on the leading minors; a few microseconds where a batched eigvalsh takes tens)."""
    a, d, f = covs[..., 0, 0], covs[..., 1, 1], covs[..., 2, 2]
    b = 0.5 * (covs[..., 0, 1] + covs[..., 1, 0])
    c = 0.5 * (covs[..., 0, 2] + covs[..., 2, 0])
    e = 0.5 * (covs[..., 1, 2] + covs[..., 2, 1])
    minor2 = a * d - b * b
    det = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c)
    return bool(np.all(a > 0) and np.all(minor2 > 0) and np.all(det > 0))
