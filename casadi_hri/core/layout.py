"""The layouts of the NLP's vectors: what a parameter entry declares (:class:`Parameter`), the named flat parameter
vector the entries form (:class:`ParameterLayout`) and the stage-wise decision vector (:class:`DecisionLayout`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from casadi_hri.exceptions import ConfigError, ParameterError
from casadi_hri.limits import MAX_COORDINATE

DEFAULT_RANGE = (-1e12, 1e12)
"""The valid range of an entry that declares none: any value the NLP functions stay finite on."""
COORDINATE_RANGE = (-MAX_COORDINATE, MAX_COORDINATE)
"""The valid range of a position's coordinates [m] (the legibility exponentials overflow beyond)."""

SIZES = ("nq", "points", "human", "other_goals", "spheres", "terms", "people")
"""The problem's sizes a shape may name: joints, distance points, human points (of every person), legibility goals
besides the true one, screened spheres per knot, cost terms, people."""


@dataclass(frozen=True)
class Parameter:
    """One named entry of the NLP parameter vector, as a cost term (or the problem) declares it.

    Attributes:
        name: the entry's name, unique within a problem.
        shape: its NumPy shape, at one knot when ``per_knot``; each size an integer or one of :data:`SIZES`.
        per_knot: one value per knot (the layout holds (N+1, *shape)) or one per window.
        valid: the (low, high) range of every element: a solve refuses a value outside it, so that every NLP
            function is finite on the bounded decision box.
        matrix: a global 2-D entry that the stage reads as that matrix (a rotation); otherwise the stage reads an
            entry of shape (n, ...) as n columns, a (size of ..., n) matrix (a point set), and a vector as a column.
        from_task: how the planner fills the entry from its task, ``(task, fk) -> value`` (a
            :class:`~casadi_hri.planner.task.Task` and the robot's forward kinematics); None for the entries
            computed per window or set by the planner and the solver themselves.
    """

    name: str
    shape: tuple[int | str, ...]
    per_knot: bool = False
    valid: tuple[float, float] = DEFAULT_RANGE
    matrix: bool = False
    from_task: Callable[[Any, ca.Function], Any] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name.isidentifier()):
            raise ConfigError(f"a parameter's name must be an identifier, got {self.name!r}")
        bad = [s for s in self.shape if not (s in SIZES or (isinstance(s, int) and not isinstance(s, bool) and s >= 0))]
        if not isinstance(self.shape, tuple) or bad:
            raise ConfigError(
                f"parameter {self.name!r}: shape {self.shape!r} must be a tuple of integers >= 0 or sizes {SIZES}"
            )
        low, high = self.valid
        if not low <= high:
            raise ConfigError(f"parameter {self.name!r}: valid range {self.valid} must have low <= high")
        if self.matrix and (len(self.shape) != 2 or self.per_knot):
            raise ConfigError(f"parameter {self.name!r}: a matrix entry is global and 2-D, got shape {self.shape}")

    def knot_shape(self, sizes: Mapping[str, int]) -> tuple[int, ...]:
        """The entry's shape at one knot (its whole shape when global), with the named sizes resolved."""
        return tuple(sizes[s] if isinstance(s, str) else s for s in self.shape)

    def layout_shape(self, sizes: Mapping[str, int], knots: int) -> tuple[int, ...]:
        """The entry's shape in the layout: (knots, *shape) when per knot."""
        return (knots, *self.knot_shape(sizes)) if self.per_knot else self.knot_shape(sizes)

    def stage_rows(self, sizes: Mapping[str, int]) -> int:
        """The rows of the stage's view of the entry (its columns are the first size of an entry of 2 or more)."""
        shape = self.knot_shape(sizes)
        if self.matrix:
            return shape[0]
        return int(np.prod(shape[1:] if len(shape) >= 2 else shape, dtype=int))

    def stage_symbol(self, sizes: Mapping[str, int]) -> ca.SX:
        """The SX symbol of the stage's view (a matrix, see ``matrix``); the stage's input holds its ``ca.vec``."""
        size = int(np.prod(self.knot_shape(sizes), dtype=int))
        rows = self.stage_rows(sizes)
        return ca.SX.sym(self.name, rows, size // rows if rows else 0)


@dataclass(frozen=True)
class ParameterLayout:
    """Named slices of the flat NLP parameter vector, with the valid range of each.

    Each entry has a NumPy shape; values are flattened in C order. ``pack`` checks shapes and finiteness, ``unpack``
    returns the named arrays, ``bounds`` the ranges a solve accepts. Never index the vector by stride: use the names.

    Attributes:
        entries: (name, shape) of each entry, in vector order.
        ranges: the (low, high) range of each entry by name; an entry missing here has :data:`DEFAULT_RANGE`.
    """

    entries: tuple[tuple[str, tuple[int, ...]], ...]
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    slices: Mapping[str, slice] = field(init=False, repr=False)
    size: int = field(init=False)

    def __post_init__(self) -> None:
        slices, total = {}, 0
        for name, shape in self.entries:
            if name in slices:
                raise ConfigError(f"parameter {name!r} is declared twice")
            size = int(np.prod(shape, dtype=int))
            slices[name] = slice(total, total + size)
            total += size
        object.__setattr__(self, "slices", slices)
        object.__setattr__(self, "size", total)
        unknown = [name for name in self.ranges if name not in slices]
        if unknown:
            raise ConfigError(f"ranges of unknown parameter(s) {unknown}; known: {list(slices)}")

    @classmethod
    def of(cls, parameters: tuple[Parameter, ...], sizes: Mapping[str, int], knots: int) -> ParameterLayout:
        """The layout of declared parameters, in their order, with their ranges."""
        return cls(
            tuple((p.name, p.layout_shape(sizes, knots)) for p in parameters), {p.name: p.valid for p in parameters}
        )

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.entries)

    def shape(self, name: str) -> tuple[int, ...]:
        """The NumPy shape of entry ``name``."""
        return dict(self.entries)[self._known(name)]

    def slice(self, name: str) -> slice:
        """The slice of entry ``name`` in the flat vector."""
        return self.slices[self._known(name)]

    def range(self, name: str) -> tuple[float, float]:
        """The (low, high) range that every element of entry ``name`` must lie in for a solve."""
        return self.ranges.get(self._known(name), DEFAULT_RANGE)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (size,) of the parameter vector: each entry's :meth:`range`."""
        lower, upper = np.empty(self.size), np.empty(self.size)
        for name in self.names:
            lower[self.slices[name]], upper[self.slices[name]] = self.range(name)
        return lower, upper

    def _known(self, name: str) -> str:
        if name not in self.slices:
            raise ParameterError(f"unknown parameter {name!r}; known: {list(self.names)}")
        return name

    def pack(self, **values: np.ndarray) -> np.ndarray:
        """Flatten named values into the parameter vector, checking names, shapes and finiteness."""
        if values.keys() != self.slices.keys():
            unknown = [n for n in values if n not in self.slices]
            if unknown:
                raise ParameterError(f"unknown parameter(s) {unknown}; known: {list(self.names)}")
            raise ParameterError(f"missing parameter(s) {[n for n in self.names if n not in values]}")
        p = np.empty(self.size)
        for name, shape in self.entries:
            value = np.asarray(values[name], dtype=float)
            if value.shape != shape:
                raise ParameterError(f"parameter {name!r} has shape {value.shape}, expected {shape}")
            p[self.slices[name]] = value.ravel()
        if not np.all(np.isfinite(p)):
            bad = [name for name in self.names if not np.all(np.isfinite(p[self.slices[name]]))]
            raise ParameterError(f"parameter {bad[0]!r} contains NaN or Inf")
        return p

    def unpack(self, p: np.ndarray) -> dict[str, np.ndarray]:
        """The named arrays of a flat parameter vector."""
        p = np.asarray(p, dtype=float).ravel()
        if p.size != self.size:
            raise ParameterError(f"parameter vector has {p.size} entries, expected {self.size}")
        return {name: p[self.slice(name)].reshape(shape) for name, shape in self.entries}

    def symbolic(self, p: ca.MX, name: str, rows: int) -> ca.MX:
        """Entry ``name`` of the symbolic vector ``p`` as a (rows, -1) matrix whose columns follow the C order.

        For an entry of NumPy shape (K, ...) with prod(...) == rows, column k is entry [k] flattened.
        """
        s = self.slice(name)
        return ca.reshape(p[s.start : s.stop], rows, (s.stop - s.start) // rows)


@dataclass(frozen=True)
class DecisionLayout:
    """Stage-wise layout of the decision vector: x0, u0, s0, x1, u1, s1, ..., x_{N-1}, u_{N-1}, s_{N-1}, xN.

    s_k are the ``n_slack`` slack variables of stage k (none without the separation constraints): the separation
    violation at knot k+1 they cover is ``SLACK_UNIT * s_k`` [m] (:mod:`casadi_hri.core.separation`).

    With ``velocities`` (the acceleration limits), the state of knot k is x_k = [q_k; v_k]: the joint positions and
    the previous control v_k [rad/s] (v_0 the measured velocity, v_{k+1} = u_k), so that each acceleration row
    involves one stage only. :meth:`split` and :meth:`join` still take positions and controls.
    """

    nq: int
    horizon: int
    n_slack: int = 0
    velocities: bool = False

    @property
    def n_state(self) -> int:
        """Entries of one knot's state: nq positions (and nq previous controls with ``velocities``)."""
        return 2 * self.nq if self.velocities else self.nq

    @property
    def stage_size(self) -> int:
        return self.n_state + self.nq + self.n_slack

    @property
    def size(self) -> int:
        return self.horizon * self.stage_size + self.n_state

    def join(
        self, X: np.ndarray, U: np.ndarray, S: np.ndarray | None = None, v0: np.ndarray | None = None
    ) -> np.ndarray:
        """Decision vector from positions X (N+1, nq), controls U (N, nq), slacks S (N, n_slack) (default 0) and,
        with ``velocities``, the measured velocity v0 (nq,) [rad/s] (default 0; then v_{k+1} = u_k)."""
        S = np.zeros((self.horizon, self.n_slack)) if S is None else S
        if not self.velocities:
            stages = np.hstack([X[: self.horizon], U, S])
            return np.concatenate([stages.ravel(), X[self.horizon]])
        V = np.vstack([np.zeros(self.nq) if v0 is None else v0, U])
        stages = np.hstack([X[: self.horizon], V[: self.horizon], U, S])
        return np.concatenate([stages.ravel(), X[self.horizon], V[self.horizon]])

    def _stages(self, w: np.ndarray) -> np.ndarray:
        w = np.asarray(w, dtype=float).ravel()
        return w[: self.horizon * self.stage_size].reshape(self.horizon, self.stage_size)

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions X (N+1, nq) and controls U (N, nq) of a decision vector."""
        stages, last = self._stages(w), np.asarray(w, dtype=float).ravel()[self.horizon * self.stage_size :]
        X = np.vstack([stages[:, : self.nq], last[: self.nq]])
        return X, stages[:, self.n_state : self.n_state + self.nq].copy()

    def velocities_of(self, w: np.ndarray) -> np.ndarray:
        """The previous controls V (N+1, nq) [rad/s] of a decision vector with ``velocities`` (v_0 the measured)."""
        stages, last = self._stages(w), np.asarray(w, dtype=float).ravel()[self.horizon * self.stage_size :]
        return np.vstack([stages[:, self.nq : self.n_state], last[self.nq : self.n_state]])

    def slacks(self, w: np.ndarray) -> np.ndarray:
        """The slacks (N, n_slack) of a decision vector."""
        return self._stages(w)[:, self.n_state + self.nq :].copy()
