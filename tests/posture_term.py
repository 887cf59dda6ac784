"""A test-only seventh cost term, "posture": stay near the task's start posture, c = |x - q_rest|^2 [rad^2].

Adding it touches nothing but this file and its registration (the one ``register_term`` call at the end): it declares
its parameter, ``rest_posture`` (nq,) [rad], global, in :data:`REST_RANGE`, filled from the task's start.
"""

from __future__ import annotations

import casadi as ca

from casadi_hri.core.costs import CostTerm, Knot, register_term
from casadi_hri.core.layout import Parameter

REST_RANGE = (-100.0, 100.0)  # [rad]


def _posture(knot: Knot) -> ca.SX:
    return ca.sumsqr(knot.x - knot["rest_posture"])


POSTURE = CostTerm(
    "posture",
    _posture,
    (Parameter("rest_posture", ("nq",), valid=REST_RANGE, from_task=lambda task, fk: task.start),),
)

register_term(POSTURE)
