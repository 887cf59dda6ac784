"""The per-tick command: the plan followed along its path at the monitor's scale, within the acceleration limits.

One :meth:`Governor.tick` per control period (``MonitorSettings.rate``):

1. the reference is the plan's piecewise-linear joint path at the path time tau (its knots at tau = k dt);
2. the acceleration-limited tracker (:func:`casadi_hri.safety.tracker.track`) gives the full-speed command, and the
   monitor (:meth:`casadi_hri.safety.tick.Monitor.check`) its scale from the measured person;
3. the scaled command is checked again, as it will be executed (the chord of the tick), against the monitor and the
   workspace guard, and near the person (:data:`LOOK_AHEAD_MARGIN`) so is the stop that could follow it (braking to
   rest at the acceleration limits, against the person moving on at their measured velocity), so that a protective
   stop stays possible; a command that fails has its scale halved, and after
   :data:`MAX_HALVINGS` halvings the arm brakes at its acceleration limits (scale 0, a protective stop);
4. tau advances by scale x the tick.

The simulator's executor (:meth:`casadi_hri.safety.filter.SafetyFilter.execute`) and a robot's own loop
(``Planner.command``) run this same tick, so every command, solved, fallback or retreat, keeps the position,
velocity and acceleration limits: a plan never starts with a velocity jump beyond a_max x one control period.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from casadi_hri.safety.monitor import NORMAL, SLOWED, STOPPED
from casadi_hri.safety.tick import Monitor, Verdict
from casadi_hri.safety.tracker import JointLimits, track

MAX_HALVINGS = 4
# [m] below this S - S_p of the full-speed command (or when the monitor slows it), a command is taken only if the arm
# can still brake to rest from it without breaking the rule: the rule's S_p assumes a straight stop, the arm's path
# curves. Above it, S_p's own stopping distance covers the stop.
LOOK_AHEAD_MARGIN = 0.1
# [m] the stop looked ahead keeps S >= S_p + this wherever it approaches faster than permitted: the person's measured
# velocity changes from tick to tick (a recorded person's does by ~1 cm/s), which moves S_p by a few mm.
LOOK_AHEAD_SLACK = 0.02


@dataclass(frozen=True, eq=False)
class Command:
    """The command of one control tick.

    Attributes:
        q: the joint positions to reach at the end of the tick [rad] (nq,).
        qd: the joint velocities there [rad/s] (nq,).
        qdd: the constant acceleration over the tick [rad/s^2] (nq,).
        scale: the path-speed scale applied, in [0, 1].
        state: "normal", "slowed" or "stopped".
        verdict: the monitor's verdict on the full-speed command.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    scale: float
    state: str
    verdict: Verdict


def path_at(X: np.ndarray, dt: float, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """The piecewise-linear joint path through knots X (N+1, nq) spaced dt [s] at path time tau [s]: position [rad]
    and velocity [rad/s] (the last knot held, at rest, from tau = N dt on)."""
    N = len(X) - 1
    s = min(max(tau / dt, 0.0), float(N))
    if abs(s - round(s)) < 1e-9:  # on a knot (ticks divide the knot spacing): exactly it
        s = float(round(s))
    if s >= N:
        return X[N].copy(), np.zeros(X.shape[1])
    k = min(int(np.floor(s)), N - 1)
    return X[k] + (s - k) * (X[k + 1] - X[k]), (X[k + 1] - X[k]) / dt


def follow(
    X: np.ndarray,
    dt: float,
    tau: float,
    tau_next: float,
    q: np.ndarray,
    v: np.ndarray,
    limits: JointLimits,
    period: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One tick of the tracker from (q [rad], v [rad/s]) along the path through knots X (spaced dt [s]) from path
    time tau to tau_next [s], over ``period`` [s]: q_new, v_new and the tick's acceleration
    (:func:`~casadi_hri.safety.tracker.track`)."""
    now, target = path_at(X, dt, tau)[0], path_at(X, dt, tau_next)[0]
    return track(q, v, target, (target - now) / period, limits, period)


class Governor:
    """Follows one plan at a time, tick by tick (see the module docstring).

    Args:
        monitor: the per-tick monitor (its rate is the tick).
        limits: the joint limits every command keeps.
        dt: the plans' knot spacing [s].
        enabled: whether the monitor acts (False: scale 1; the verdict is still computed).
        guard: optional workspace check of a tick, (q_from, q_to) -> ok (e.g. the table plane).
    """

    def __init__(
        self,
        monitor: Monitor,
        limits: JointLimits,
        dt: float,
        enabled: bool = True,
        guard: Callable[[np.ndarray, np.ndarray], bool] | None = None,
    ) -> None:
        self.monitor, self.limits, self.dt, self.enabled, self.guard = monitor, limits, float(dt), enabled, guard
        self.period = monitor.period
        self.reset()

    def reset(self) -> None:
        """Forget the plan; the arm is at rest."""
        nq = self.monitor.robot.nq
        self.X = np.zeros((0, nq))
        self.q, self.v = np.zeros(nq), np.zeros(nq)
        self.tau, self.state = 0.0, NORMAL
        self.ticks = 0  # ticks since the plan started: with any, ``q`` is the state the last command implies

    @property
    def active(self) -> bool:
        """Whether a plan is being followed."""
        return len(self.X) > 0

    @property
    def knots_done(self) -> float:
        """How far along the current plan the reference is, in knots."""
        return self.tau / self.dt

    def start(self, X: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """Follow plan knots X (N+1, nq) from X[0] (the measured state), keeping the commanded velocity (or
        ``velocity`` [rad/s])."""
        self.X = np.asarray(X, dtype=float)
        self.q = self.X[0].copy()
        if velocity is not None:
            self.v = np.asarray(velocity, dtype=float).copy()
        self.tau, self.ticks = 0.0, 0

    def _candidate(self, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tick at path-speed scale ``scale`` (0: brake to rest)."""
        if scale == 0.0:
            return track(self.q, self.v, self.q, self.v, self.limits, self.period, brake=True)
        tau_next = self.tau + scale * self.period
        return follow(self.X, self.dt, self.tau, tau_next, self.q, self.v, self.limits, self.period)

    def _can_stop(self, q: np.ndarray, v: np.ndarray, points: np.ndarray, velocities: np.ndarray) -> bool:
        """Whether braking from (q, v) to rest keeps the rule, against the person moving on at their measured
        velocity (checked at the ticks 1, 2, 3, 4, 6, 8, 12, 16, ... of the stop and its last)."""
        points, velocities = np.asarray(points, dtype=float), np.asarray(velocities, dtype=float)
        ticks = int(np.ceil(np.max(np.abs(v) / (self.limits.acceleration * self.period)) + 1e-9))
        checked = {1, 2, 3, ticks} | {k for n in range(2, 12) for k in (2**n, 3 * 2 ** (n - 1))}
        for k in range(1, ticks + 1):
            q_next, v, _ = track(q, v, q, v, self.limits, self.period, brake=True)
            ahead = points + k * self.period * velocities
            if k in checked and self._violates(q, q_next, ahead, velocities, LOOK_AHEAD_SLACK):
                return False
            q = q_next
        return True

    def _violates(
        self, q0: np.ndarray, q1: np.ndarray, points: np.ndarray, velocities: np.ndarray, margin: float = 0.0
    ) -> bool:
        return self.monitor.violates(q0, (q1 - q0) / self.period, points, velocities, margin)

    def tick(self, person_points: np.ndarray, person_velocities: np.ndarray) -> Command:
        """The command of the next tick, from the person measured now (the monitor's ``check`` arguments)."""
        full = self._candidate(1.0)
        verdict = self.monitor.check(self.q, (full[0] - self.q) / self.period, person_points, person_velocities)
        scale, state = (verdict.scale, verdict.state) if self.enabled else (1.0, NORMAL)
        candidate = None
        for _ in range(MAX_HALVINGS + 1):
            if scale == 0.0:
                break
            candidate = full if scale == 1.0 else self._candidate(scale)
            if self._admissible(candidate, scale, verdict, person_points, person_velocities):
                break
            candidate, scale, state = None, 0.5 * scale, SLOWED
        if candidate is None:
            scale, state, candidate = 0.0, STOPPED, self._candidate(0.0)
        q_new, v_new, a = candidate
        end = (len(self.X) - 1) * self.dt
        scale = scale if self.tau < end else 0.0  # past its end the path does not advance (the arm holds there)
        self.q, self.v, self.state = q_new, v_new, state
        self.tau = min(self.tau + scale * self.period, end)
        self.ticks += 1
        return Command(q_new, v_new, a, scale, state, verdict)

    def brake(self, person_points: np.ndarray, person_velocities: np.ndarray) -> Command:
        """The next tick of a protective stop whatever the monitor says (an input is missing): braking to rest at the
        acceleration limits along the arm's direction, the path held (tau does not advance); the verdict is the
        monitor's on that tick."""
        q_new, v_new, a = self._candidate(0.0)
        verdict = self.monitor.check(self.q, (q_new - self.q) / self.period, person_points, person_velocities)
        self.q, self.v, self.state = q_new, v_new, STOPPED
        self.ticks += 1
        return Command(q_new, v_new, a, 0.0, STOPPED, verdict)

    def _admissible(
        self, candidate: tuple, scale: float, verdict: Verdict, points: np.ndarray, velocities: np.ndarray
    ) -> bool:
        """The workspace guard, the rule on the tick as executed, and (near the person) a possible stop after it."""
        q_new, v_new, _ = candidate
        if self.guard is not None and not self.guard(self.q, q_new):
            return False
        if not self.enabled:
            return True
        # At full speed the candidate is the tick the verdict was made on: its check is the verdict's.
        if verdict.violation if scale == 1.0 else self._violates(self.q, q_new, points, velocities):
            return False
        if scale < 1.0 or verdict.margin < LOOK_AHEAD_MARGIN:
            return self._can_stop(q_new, v_new, points, velocities)
        return True
