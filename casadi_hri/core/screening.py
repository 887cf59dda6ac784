"""Screening the separation rows: the K predicted spheres per knot that a window's NLP holds, and the check of a
plan against all of them (:mod:`casadi_hri.core.separation`)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from casadi_hri.core.bound_function import BoundFunction
from casadi_hri.core.problem import Problem

# Solves per window at most: the first with the spheres nearest to the initial guess, then again with the nearest to
# the plan while an unselected sphere is closer than the selected ones. On the paper windows with K = 5 of 11 the
# first solve was always verified (K = 3: 11 % of the windows needed a second solve, 3 % a third, and those 3 %
# stayed unverified).
SCREEN_SOLVES = 3
SCREEN_TOLERANCE = 1e-4  # [m] an unselected sphere may be this much closer than the selected ones


class SphereScreen:
    """Selects the spheres of a problem's separation rows and checks plans (one compiled call each).

    Args:
        problem: a problem with ``spec.separation``.
        function: its :attr:`Problem.screen_function` (compiled or interpreted).
    """

    def __init__(self, problem: Problem, function: ca.Function) -> None:
        self._call = BoundFunction(function)
        self._entry = problem.layout.slice("separation_spheres")
        self._J, self._K, self._rows = problem.n_candidates, problem.n_spheres, problem.sphere_rows
        self._first = 0 if problem.spec.ssm else 1  # the rule's rows hold knot 0 too (core/ssm.py)
        self._knots = problem.spec.knots - self._first
        self._selected = np.zeros((self._knots, self._J), dtype=bool)

    def _evaluate(self, w: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every candidate sphere's margin (knots, C) [m] at the screened knots of w (1..N; 0..N with the SSM rows),
        and its [mean, R] (knots, C, 4) [m] (with the SSM rows [mean, R, velocity, v_perm], (knots, C, 8)); C: the
        predicted points, or ``spec.body_spheres``."""
        call = self._call
        call.inputs["w"][:], call.inputs["p"][:] = w, p
        call.evaluate()
        knots, J = self._knots, self._J
        return call.outputs["margins"].reshape(knots, J), call.outputs["spheres"].reshape(knots, J, self._rows)

    def select(self, w: np.ndarray, p: np.ndarray) -> None:
        """Write into p's ``separation_spheres`` the K spheres of each screened knot nearest to the robot of the
        decision vector w (without the SSM rows, knot 0's entry, which no row uses, repeats knot 1's)."""
        margins, spheres = self._evaluate(w, p)
        knots, J, K = self._knots, self._J, self._K
        order = np.argpartition(margins, K - 1, axis=1)[:, :K] if K < J else np.tile(np.arange(J), (knots, 1))
        entry = p[self._entry].reshape(-1, K, self._rows)
        entry[self._first :] = np.take_along_axis(spheres, order[:, :, None], axis=1)
        if self._first:
            entry[0] = entry[1]
        self._selected.fill(False)
        np.put_along_axis(self._selected, order, True, axis=1)

    def verified(self, w: np.ndarray, p: np.ndarray) -> bool:
        """Whether at the plan w no sphere left out of the last :meth:`select` is closer than the selected ones at any
        knot (or than 0 where they all clear): then every pair holds wherever the rows hold."""
        if self._K >= self._J:
            return True
        margins = self._evaluate(w, p)[0]
        chosen = np.where(self._selected, margins, np.inf).min(axis=1)
        left_out = np.where(self._selected, np.inf, margins).min(axis=1)
        return bool(np.all(left_out >= np.minimum(chosen, 0.0) - SCREEN_TOLERANCE))
