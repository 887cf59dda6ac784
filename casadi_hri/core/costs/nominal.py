"""The "nominal" term: follow the nominal end-effector path.

c = |p_ee − p*_ee|². The paper writes the distance itself; the authors' code squares it, and so does this
module, which also makes the term smooth where the EE is exactly on the nominal point (the norm has a kink
there).
"""

import casadi as ca

from casadi_hri.core.costs.term import CostTerm, term_function

SPACE_DIM = 3
"""Dimension of the Cartesian space [-]."""


def nominal_cost() -> ca.Function:
    """Build the nominal-path cost.

    Returns:
        Function "nominal" with inputs ``ee_pos`` (3) [m] and ``ee_nominal`` (3) [m], and one output ``cost``
        (1x1) [m^2].
    """
    ee_pos = ca.SX.sym("ee_pos", SPACE_DIM)
    ee_nominal = ca.SX.sym("ee_nominal", SPACE_DIM)
    cost = ca.sumsqr(ee_pos - ee_nominal)
    return term_function("nominal", cost, ee_pos=ee_pos, ee_nominal=ee_nominal)


NOMINAL = CostTerm("nominal", lambda knot: nominal_cost()(knot.ee_pos, knot["nominal_ee"]))
"""The term: the EE against the window's nominal EE path (a per-window parameter)."""
