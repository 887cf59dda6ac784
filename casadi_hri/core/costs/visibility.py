"""The "visibility" term: keep the end effector near the person's line of sight to the object.

The paper penalises θ/σ_head with θ = angle(object − head, EE − head). The angle has a kink at θ = 0, exactly
where the EE sits at the goal, and it stalls Ipopt (DESIGN.md: 3000 iterations against 8–12). This module uses
the smooth (1 − cos θ)/σ_head instead, which has the same minimiser and grows monotonically with θ. The cosine
is computed as a·b / sqrt(|a|²|b|² + tiny): the small offset keeps value, gradient and Hessian finite (no NaN)
when the EE coincides with the head, at a relative error of tiny / (|a|²|b|²) elsewhere. The metric still uses
the angle.
"""

import math

import casadi as ca

from casadi_hri.core.costs.term import CostTerm, Knot, term_function
from casadi_hri.core.layout import COORDINATE_RANGE, Parameter
from casadi_hri.exceptions import ConfigError

SPACE_DIM = 3
"""Dimension of the Cartesian space [-]."""


def visibility_cost(tiny: float = 1e-10) -> ca.Function:
    """Build the visibility cost.

    Args:
        tiny: Regularisation of the cosine's denominator [m^4], > 0.

    Returns:
        Function "visibility" with inputs ``ee_pos`` (3) [m], ``head`` (3) [m], ``object`` (3) [m] and
        ``head_sigma`` (1x1) [m], and one output ``cost`` (1x1) [1/m], equal to (1 − cos θ)/head_sigma.

    Raises:
        ConfigError: If ``tiny`` is not a finite positive number.
    """
    if not math.isfinite(tiny) or tiny <= 0.0:
        raise ConfigError(f"visibility_cost: tiny must be a finite number > 0, got {tiny!r}")

    ee_pos = ca.SX.sym("ee_pos", SPACE_DIM)
    head = ca.SX.sym("head", SPACE_DIM)
    target = ca.SX.sym("object", SPACE_DIM)
    head_sigma = ca.SX.sym("head_sigma")

    to_object = target - head
    to_ee = ee_pos - head
    cos_theta = ca.dot(to_object, to_ee) / ca.sqrt(ca.sumsqr(to_object) * ca.sumsqr(to_ee) + tiny)
    cost = (1.0 - cos_theta) / head_sigma

    return term_function("visibility", cost, ee_pos=ee_pos, head=head, object=target, head_sigma=head_sigma)


def _at_knot(knot: Knot) -> ca.SX:
    head = knot["human_means"][:, knot.spec.human_joints.index(knot.spec.head)]
    return visibility_cost()(knot.ee_pos, head, knot["object"], knot["head_sigma"])


VISIBILITY = CostTerm(
    "visibility",
    _at_knot,
    (
        Parameter("object", (3,), valid=COORDINATE_RANGE, from_task=lambda task, fk: task.object),  # [m]
    ),
)
"""The term: the EE against the line from the head (``ProblemSpec.head``'s mean) to the task's object."""
