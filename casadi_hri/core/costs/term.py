"""The form every cost term takes: a named ``casadi.Function`` of named inputs with one 1x1 output ``"cost"``."""

from __future__ import annotations

import casadi as ca


def term_function(name: str, cost: ca.SX, **inputs: ca.SX) -> ca.Function:
    """``casadi.Function(name, inputs, [cost])`` with the inputs named by their keywords, in their order."""
    return ca.Function(name, list(inputs.values()), [cost], list(inputs), ["cost"])
