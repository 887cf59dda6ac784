"""Checks of the public API's arguments (issue 28): numeric arrays of a shape, finite where asked, and integers in a
range. Each raises ConfigError naming the argument, its value and what is expected."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from casadi_hri.exceptions import ConfigError

_SHOWN = 200  # characters of a value in a message
_KINDS = {"b": "boolean", "c": "complex", "U": "string", "S": "bytes", "O": "non-numeric", "M": "date", "m": "time"}


def show(value: Any) -> str:
    """``value`` for a message: its repr (an array as a list), cut to 200 characters."""
    text = repr(value.tolist() if isinstance(value, np.ndarray) else value)
    return text if len(text) <= _SHOWN else text[:_SHOWN] + "..."


def _shape_text(shape: tuple[int | str | None, ...]) -> str:
    names = ["n" if size is None else str(size) for size in shape]
    return f"({names[0]},)" if len(names) == 1 else f"({', '.join(names)})"


def numbers(value: Any, what: str, shape: tuple[int | str | None, ...], *, finite: bool = True) -> np.ndarray:
    """``value`` as a float array of ``shape``.

    Args:
        value: a sequence or array of real numbers (not strings, booleans, complex numbers or objects).
        what: the argument's name, for the message.
        shape: the expected shape; an int fixes an axis, None or a name (e.g. "K") leaves it free.
        finite: whether NaN and Inf are refused.

    Returns:
        A new float array.

    Raises:
        ConfigError: another type, shape, or a value that is not finite.
    """
    shown = " finite" if finite else ""
    expected = f"expected{shown} numbers of shape {_shape_text(shape)}"
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):  # a ragged sequence
        raise ConfigError(f"{what} = {show(value)}; {expected}") from None
    if array.dtype.kind not in "iuf":
        kind = _KINDS.get(array.dtype.kind, array.dtype.name)
        raise ConfigError(f"{what} = {show(value)} holds {kind} values; {expected}")
    fits = array.ndim == len(shape) and all(
        not isinstance(size, int) or got == size for got, size in zip(array.shape, shape, strict=True)
    )
    if not fits:
        raise ConfigError(f"{what} = {show(value)} has shape {array.shape}; {expected}")
    array = array.astype(float)
    if finite and not np.all(np.isfinite(array)):
        raise ConfigError(f"{what} = {show(value)} is not finite; {expected}")
    return array


def integer(value: Any, what: str, minimum: int, maximum: int | None = None) -> int:
    """``value`` as an int in [minimum, maximum] (a bool is no integer here), or ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ConfigError(f"{what} = {show(value)} is a {type(value).__name__}; expected an integer >= {minimum}")
    if value < minimum or (maximum is not None and value > maximum):
        bound = f" and <= {maximum}" if maximum is not None else ""
        raise ConfigError(f"{what} = {value}; expected an integer >= {minimum}{bound}")
    return int(value)


def real(value: Any, what: str, *, minimum: float = -math.inf) -> float:
    """``value`` as a finite float >= minimum (a bool or a string is no number here), or ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ConfigError(f"{what} = {show(value)} is a {type(value).__name__}; expected a finite number")
    if not (math.isfinite(value) and value >= minimum):
        bound = f" >= {minimum:g}" if minimum > -math.inf else ""
        raise ConfigError(f"{what} = {show(value)}; expected a finite number{bound}")
    return float(value)
