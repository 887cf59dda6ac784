"""What a cost term is: its name, the parameters it declares, and its cost at one knot; and the registry of terms.

A term is a :class:`CostTerm`. Its ``cost`` reads the symbols of one knot (:class:`Knot`): the state, the control,
the robot's distance points and EE pose, and the stage's view of the parameters, those the problem computes per
window (:data:`casadi_hri.core.window.WINDOW_PARAMETERS`) and the term's own. The term declares its own
parameters (:class:`~casadi_hri.core.layout.Parameter`: name, shape, per knot or global, valid range, how the
planner fills it from a task); the problem assembles its parameter layout, its stage inputs and the range checks of
its solves from the declarations of its terms. Adding a term is one module that defines it plus one call of
:func:`register_term`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca

from casadi_hri.core.layout import Parameter
from casadi_hri.exceptions import ConfigError


def term_function(name: str, cost: ca.SX, **inputs: ca.SX) -> ca.Function:
    """``casadi.Function(name, inputs, [cost])`` with the inputs named by their keywords, in their order."""
    return ca.Function(name, list(inputs.values()), [cost], list(inputs), ["cost"])


@dataclass(frozen=True)
class Knot:
    """The SX symbols of one knot that a term's cost reads.

    Attributes:
        spec: the problem's :class:`~casadi_hri.core.spec.ProblemSpec`.
        x: joint positions (nq,) [rad].
        u: joint velocities (nq,) [rad/s] (0 at knot N, which has no control).
        points: the robot's distance points (3, n_points) [m].
        ee_pos: the EE position (3,) [m].
        ee_rot: the EE rotation (3, 3), from the EE frame to the base [-].
        parameters: the stage's view of each parameter at this knot, by name
            (:meth:`~casadi_hri.core.layout.Parameter.stage_symbol`).
    """

    spec: Any
    x: ca.SX
    u: ca.SX
    points: ca.SX
    ee_pos: ca.SX
    ee_rot: ca.SX
    parameters: Mapping[str, ca.SX]

    def __getitem__(self, name: str) -> ca.SX:
        """The parameter ``name`` at this knot."""
        if name not in self.parameters:
            raise ConfigError(f"no parameter {name!r} at a knot; declared: {list(self.parameters)}")
        return self.parameters[name]


@dataclass(frozen=True)
class CostTerm:
    """A stage-cost term.

    Attributes:
        name: the term's name: its weight's name and its entry of ``ProblemSpec.terms``.
        cost: ``Knot -> SX`` (1x1), the term's unweighted cost at one knot [-].
        parameters: the parameters the term declares (its own, besides the problem's per-window ones).
    """

    name: str
    cost: Callable[[Knot], ca.SX]
    parameters: tuple[Parameter, ...] = ()

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name.isidentifier()):
            raise ConfigError(f"a cost term's name must be an identifier, got {self.name!r}")
        if not all(isinstance(p, Parameter) for p in self.parameters):
            raise ConfigError(f"cost term {self.name!r}: parameters must be Parameter declarations")

    def at(self, knot: Knot) -> ca.SX:
        """The term's cost at ``knot``, checked to be 1x1."""
        value = self.cost(knot)
        if not (isinstance(value, ca.SX) and value.shape == (1, 1)):
            shape = getattr(value, "shape", type(value).__name__)
            raise ConfigError(f"cost term {self.name!r} must return a 1x1 casadi.SX, got {shape}")
        return value


TERMS: dict[str, CostTerm] = {}
"""Every registered cost term by name, in registration order (the order of their parameters in the layout)."""


def register_term(term: CostTerm) -> None:
    """Make ``term`` available to ``ProblemSpec.terms`` by its name.

    Raises:
        ConfigError: it is not a :class:`CostTerm`, or a term of its name is registered already.
    """
    if not isinstance(term, CostTerm):
        raise ConfigError(f"register_term takes a CostTerm, got {type(term).__name__}")
    if term.name in TERMS:
        raise ConfigError(f"a cost term named {term.name!r} is registered already")
    TERMS[term.name] = term
