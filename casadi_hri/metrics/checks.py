"""Input checks shared by the metrics: point arrays, equal lengths, finite vectors, increasing times."""

from __future__ import annotations

import numpy as np

from casadi_hri.exceptions import ConfigError

_POINT_DIM = 3


def as_points(array: np.ndarray, name: str, leading: int | None = None) -> np.ndarray:
    """Return ``array`` as floats of shape (..., 3), checking finiteness and the number of leading axes."""
    array = np.asarray(array, dtype=float)
    if array.ndim < 1 or array.shape[-1] != _POINT_DIM or (leading is not None and array.ndim != leading + 1):
        expected = "(..., 3)" if leading is None else "(" + ", ".join(["n"] * leading + ["3"]) + ")"
        raise ConfigError(f"{name} has shape {array.shape}; expected {expected} [m]")
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"{name} contains non-finite values; expected finite positions [m]")
    return array


def same_length(**arrays: np.ndarray) -> int:
    """Check that all arrays have the same first dimension and return it."""
    lengths = {name: len(array) for name, array in arrays.items()}
    if len(set(lengths.values())) != 1:
        raise ConfigError(f"inconsistent lengths {lengths}; expected the same number of rows in each")
    return next(iter(lengths.values()))


def finite_vector(values: np.ndarray, name: str) -> np.ndarray:
    """Return ``values`` as a non-empty finite 1-D float array."""
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)):
        raise ConfigError(f"{name} must be a non-empty 1-D array of finite values; got shape {values.shape}")
    return values


def increasing_times(times: np.ndarray, name: str) -> np.ndarray:
    times = finite_vector(times, name)
    if len(times) < 2 or np.any(np.diff(times) <= 0.0):
        raise ConfigError(f"{name} = {times}; expected at least 2 strictly increasing times [s]")
    return times
