"""The plan a robot executes between two steps (:class:`HeldPlan`): the warm start and the fallback come from it."""

from __future__ import annotations

import numpy as np

from casadi_hri.planner.step import decelerate


class HeldPlan:
    """The last emitted plan, held at its last state after its end, and how far the robot has executed it.

    Args:
        nq: joints.
        horizon: controls N of a plan.

    Attributes:
        X: the held plan's knots (N+1, nq) [rad] ((0, nq) before the first plan).
        U: its controls (N, nq) [rad/s].
        duals: the multipliers (lam_x, lam_g) of its solve, or None (not solved, or not yet a plan).
        last_command: the last control executed (nq,) [rad/s] (zero before any).
    """

    def __init__(self, nq: int, horizon: int) -> None:
        self._horizon = horizon
        self.X, self.U = np.zeros((0, nq)), np.zeros((0, nq))
        self._X_held, self._U_held = self.X, self.U  # X then N copies of X[N]; U then N zeros
        self._executed = 0  # knots executed since the plan was emitted (at most N)
        self._solved = 0  # how many leading knots of U come from a solved plan (the rest: a deceleration ramp)
        self.duals: tuple[np.ndarray, np.ndarray] | None = None
        self.last_command = np.zeros(nq)

    @property
    def empty(self) -> bool:
        """Whether no plan has been emitted yet."""
        return not len(self.X)

    def shift(self, executed: int) -> None:
        """Advance by ``executed`` knots (>= 0; at most to the plan's end); the last of them is the last command."""
        reached = min(self._executed + executed, len(self.U))
        if reached > self._executed:
            self.last_command = self.U[reached - 1]
        self._executed = reached

    def replace(self, X: np.ndarray, U: np.ndarray, solved: int, duals: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Hold a newly emitted plan (copied): knots X (N+1, nq) [rad], controls U (N, nq) [rad/s], whose first
        ``solved`` controls come from a solved plan, with the multipliers of its solve (or None)."""
        N, nq = len(U), U.shape[1]
        # Followed by N copies of the last state and N zero controls, so that every shifted guess is a slice.
        self._X_held, self._U_held = np.empty((2 * N + 1, nq)), np.zeros((2 * N, nq))
        self._X_held[: N + 1], self._X_held[N + 1 :], self._U_held[:N] = X, X[N], U
        self.X, self.U = self._X_held[: N + 1], self._U_held[:N]
        self._executed, self._solved, self.duals = 0, solved, duals

    @property
    def pending(self) -> np.ndarray:
        """The controls not executed yet (N - executed, nq) [rad/s]."""
        return self.U[self._executed :]

    @property
    def solved_knots(self) -> int:
        """How many of the pending controls come from a solved plan."""
        return max(self._solved - self._executed, 0)

    @property
    def state(self) -> np.ndarray | None:
        """The state the executed knots reach (nq,) [rad], or None before the first plan."""
        return None if self.empty else self.X[self._executed]

    def guess(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The plan shifted by the executed knots, holding its last state: X (N+1, nq), U (N, nq) (views), or None
        before the first plan."""
        if self.empty:
            return None
        k, N = self._executed, self._horizon
        return self._X_held[k : k + N + 1], self._U_held[k : k + N]

    def fallback(self, stop_knots: int) -> np.ndarray:
        """N controls (N, nq) [rad/s]: the pending ones, then the last of them (or the last command) ramped to rest
        over ``stop_knots`` knots."""
        pending = self.pending
        last = pending[-1] if len(pending) else self.last_command
        return np.vstack([pending, decelerate(last, self._horizon, stop_knots)])[: self._horizon]

    def ramp_down(self, stop_knots: int) -> np.ndarray:
        """N controls (N, nq) [rad/s] that follow the held plan while ramping its speed to rest over ``stop_knots``
        knots: the pending controls (then the last command, held) scaled by the ramp."""
        N, pending = self._horizon, self.pending
        last = pending[-1] if len(pending) else self.last_command
        controls = np.vstack([pending, np.tile(last, (N, 1))])[:N]
        return decelerate(np.ones(1), N, stop_knots) * controls

    def limit_first(self, U: np.ndarray, change: float) -> tuple[np.ndarray, bool]:
        """U (N, nq) [rad/s] with its first command within ``change`` [rad/s] of the last command in each joint (a
        new array), and whether that changed it."""
        limited = U.copy()
        limited[0] = np.clip(U[0], self.last_command - change, self.last_command + change)
        return limited, not np.array_equal(limited[0], U[0])

    def path_distance(self, q: np.ndarray) -> float:
        """The distance [rad] of q (nq,) from the held plan's path, the polyline through its knots (inf before the
        first plan)."""
        if self.empty:
            return float("inf")
        start, step = self.X[:-1], np.diff(self.X, axis=0)
        length2 = np.einsum("ij,ij->i", step, step)
        along = np.einsum("ij,ij->i", q - start, step) / np.where(length2 > 0, length2, 1.0)
        nearest = start + np.clip(along, 0.0, 1.0)[:, None] * step
        return float(np.min(np.linalg.norm(nearest - q, axis=1)))
