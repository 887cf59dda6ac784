"""The per-tick speed-and-separation monitor a robot's loop calls: ``Monitor.check(q, qd, points, velocities)``.

:class:`Monitor` applies the ISO/TS 15066 rule of :mod:`casadi_hri.safety.monitor` to one configuration, one
commanded joint velocity and the measured person (any :class:`~casadi_hri.human.model.HumanModel`, one or several
people), and returns a :class:`Verdict`: the speed scale in [0, 1] to apply to the command, the state, and the
binding robot-capsule/person pair with its body region. The simulator's executor
(:meth:`casadi_hri.safety.filter.SafetyFilter.execute`) and the evaluation call the same ``check``.

The robot's capsule velocities are those of the command over one control period: the chord from the distance points
at q to those at q + qd / rate, divided by the period (what the arm moves in one tick at that command). The stopping
model uses the joints' acceleration limits: the stop of the command takes T_s = max_j |qd_j| / a_max_j (all joints
slowed together, so the arm stays on its path), and each pair's deceleration is v_r / T_s, at most
``settings.max_deceleration``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from casadi_hri.core.bound_function import BoundFunction
from casadi_hri.core.kinematics import forward_kinematics
from casadi_hri.core.robot import Robot
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import UOLA_SKELETON, HumanModel
from casadi_hri.safety.monitor import STOPPED, Assessment, MonitorSettings, SeparationRule


@dataclass(frozen=True)
class Verdict:
    """The monitor's answer for one tick.

    Attributes:
        scale: the factor in [0, 1] to apply to the commanded velocity (1: full speed).
        state: "normal" (scale 1), "slowed" (0 < scale < 1) or "stopped" (scale 0, a protective stop).
        separation: S of the binding pair [m] (the pair with the smallest S - S_p: the nearest one when nothing
            moves); NaN when the measurement was not finite.
        protective: S_p of that pair at the command as given [m].
        capsule: the robot capsule of the pair, as its two distance-point frames (base side first).
        part: the person's body part of the pair: ``"from-to"`` of its segment, or its point.
        region: that part's ISO/TS 15066 Annex A body region (sets its permitted contact speed).
        person: which person of the measurement (0 for a single one).
        violation: whether the command as given (unscaled) breaks the rule: some pair inside S_p approaches faster
            than its region's permitted speed.
    """

    scale: float
    state: str
    separation: float
    protective: float
    capsule: tuple[str, str]
    part: str
    region: str
    person: int
    violation: bool

    @property
    def margin(self) -> float:
        """S - S_p of the binding pair [m] (negative: inside the protective separation distance)."""
        return self.separation - self.protective


class Monitor:
    """The ISO/TS 15066 speed-and-separation monitor of one robot and one human body model, per control tick.

    Args:
        robot: the robot (distance points, capsule radius, Annex A contact area).
        human: the human body model of the measured points (its body regions set the permitted speeds); default
            the UOLA skeleton.
        settings: the monitor's parameters (``settings.rate`` is the control rate of a tick).
        fk: the robot's forward kinematics (:func:`~casadi_hri.core.kinematics.forward_kinematics`), if already
            built.
    """

    def __init__(
        self,
        robot: Robot,
        human: HumanModel = UOLA_SKELETON,
        settings: MonitorSettings | None = None,
        fk: ca.Function | None = None,
    ) -> None:
        if not isinstance(robot, Robot):
            raise ConfigError(f"robot = {robot!r}; expected a casadi_hri.Robot (load_robot)")
        if not isinstance(human, HumanModel):
            raise ConfigError(f"human = {human!r}; expected a casadi_hri.HumanModel")
        settings = MonitorSettings() if settings is None else settings
        if not isinstance(settings, MonitorSettings):
            raise ConfigError(f"settings = {settings!r}; expected a MonitorSettings")
        self.robot, self.human, self.settings = robot, human, settings
        self.period = 1.0 / settings.rate
        self.rule = SeparationRule(settings, robot.body_radius, human.sphere_regions(), robot.contact_area)
        self._parts = human.parts()
        self._regions = human.sphere_regions()
        self._radii = human.sphere_radii()
        fk = forward_kinematics(robot) if fk is None else fk
        q = ca.SX.sym("q", robot.nq)
        self._points = BoundFunction(ca.Function("points", [q], [fk(q)[0]], ["q"], ["points"]))

    def origins(self, q: np.ndarray) -> np.ndarray:
        """Distance-point positions (m, 3) [m] of configuration q [rad]."""
        self._points.inputs["q"][:] = q
        self._points()
        return self._points.outputs["points"].reshape(-1, 3).copy()

    def _vector(self, value: np.ndarray, what: str) -> np.ndarray:
        value = np.asarray(value, dtype=float)
        if value.shape != (self.robot.nq,):
            raise ConfigError(f"{what} has shape {value.shape}; robot {self.robot.name!r} has {self.robot.nq} joints")
        return value

    def _person(self, points: np.ndarray, what: str) -> np.ndarray:
        """(P, J, 3) from one person (J, 3) or several (P, J, 3)."""
        points = np.asarray(points, dtype=float)
        shape = (self.human.size, 3)
        if points.shape == shape:
            return points[None]
        if points.ndim != 3 or points.shape[1:] != shape:
            raise ConfigError(
                f"{what} has shape {points.shape}; expected ({self.human.size}, 3) or (people, {self.human.size}, 3) "
                f"for the points of human model {self.human.name!r}"
            )
        return points

    def assess(
        self, q: np.ndarray, qd_command: np.ndarray, person_points: np.ndarray, person_velocities: np.ndarray
    ) -> Assessment:
        """The rule's view of every capsule-sphere pair ((m - 1, P S) arrays) for a command (see :meth:`check`)."""
        q, qd = self._vector(q, "q"), self._vector(qd_command, "qd_command")
        points = self._person(person_points, "person_points")
        velocities = self._person(person_velocities, "person_velocities")
        if velocities.shape != points.shape:
            raise ConfigError(f"person_velocities has shape {velocities.shape}; person_points {points.shape}")
        return self._assess(q, qd, points, velocities)

    def _assess(self, q: np.ndarray, qd: np.ndarray, points: np.ndarray, velocities: np.ndarray) -> Assessment:
        """:meth:`assess` of checked arrays (q, qd (nq,); points, velocities (P, J, 3))."""
        origins = self.origins(q)
        moved = self.origins(q + self.period * qd)
        centres, _ = self.human.spheres(points)
        centre_velocity, _ = self.human.spheres(velocities)
        people = len(points)
        return self.rule.assess(
            origins,
            (moved - origins) / self.period,
            centres.reshape(-1, 3),
            np.tile(self._radii, people),
            centre_velocity.reshape(-1, 3),
            self.stop_time(qd),
        )

    def stop_time(self, qd: np.ndarray) -> float:
        """T_s [s] of a stop from joint velocity qd [rad/s] that keeps the path: every joint decelerates in the time
        the slowest one needs at its acceleration limit (``robot.acceleration_limit``), as the tracker brakes."""
        return float(np.max(np.abs(qd) / self.robot.acceleration_limit))

    def check(
        self,
        q: np.ndarray,
        qd_command: np.ndarray,
        person_points: np.ndarray,
        person_velocities: np.ndarray,
        margin: float = 0.0,
    ) -> Verdict:
        """Check one tick: the robot at q [rad] about to move at qd_command [rad/s], the person measured now.

        Args:
            q: joint positions (nq,) [rad].
            qd_command: the joint velocity about to be commanded (nq,) [rad/s].
            person_points: the measured points of the human model (J, 3) [m], or of several people (P, J, 3), in
                the robot's base frame.
            person_velocities: their velocities, the same shape [m/s] (e.g. finite differences of the points).
            margin: a pair inside S_p + margin [m] that approaches faster than permitted counts as a ``violation``
                (the scale is the rule's, without it).

        Returns:
            The :class:`Verdict`. A measurement that is not finite (q, command or person) gives a protective stop:
            a person the sensor lost is not a person who left.

        Raises:
            ConfigError: a wrong shape (misuse, not data).
        """
        arrays = self._checked(q, qd_command, person_points, person_velocities)
        if arrays is None:
            capsule = (self.robot.point_frames[0], self.robot.point_frames[-1])
            return Verdict(0.0, STOPPED, float("nan"), float("nan"), capsule, "", "", 0, True)
        assessment = self._assess(*arrays)
        scale, state = self.rule.scale(assessment)
        capsule_index, sphere = np.unravel_index(
            np.argmin(assessment.separation - assessment.protective), assessment.separation.shape
        )
        person, sphere = divmod(int(sphere), len(self._radii))
        frames = self.robot.point_frames
        return Verdict(
            scale=scale,
            state=state,
            separation=float(assessment.separation[capsule_index, person * len(self._radii) + sphere]),
            protective=float(assessment.protective[capsule_index, person * len(self._radii) + sphere]),
            capsule=(frames[capsule_index], frames[capsule_index + 1]),
            part=self._parts[sphere],
            region=self._regions[sphere],
            person=person,
            violation=bool(np.any(assessment.violations_within(margin))),
        )

    def violates(
        self,
        q: np.ndarray,
        qd_command: np.ndarray,
        person_points: np.ndarray,
        person_velocities: np.ndarray,
        margin: float = 0.0,
    ) -> bool:
        """``check(...).violation`` without the scale and the binding pair (the governor's look-ahead asks only this).

        Raises:
            ConfigError: a wrong shape.
        """
        arrays = self._checked(q, qd_command, person_points, person_velocities)
        return arrays is None or bool(np.any(self._assess(*arrays).violations_within(margin)))

    def _checked(
        self, q: np.ndarray, qd_command: np.ndarray, person_points: np.ndarray, person_velocities: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """The arguments of :meth:`check` as arrays ((nq,), (nq,), (P, J, 3), (P, J, 3)); None when one is not
        finite.

        Raises:
            ConfigError: a wrong shape.
        """
        arrays = (
            self._vector(q, "q"),
            self._vector(qd_command, "qd_command"),
            self._person(person_points, "person_points"),
            self._person(person_velocities, "person_velocities"),
        )
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return None
        if arrays[3].shape != arrays[2].shape:
            raise ConfigError(f"person_velocities has shape {arrays[3].shape}; person_points {arrays[2].shape}")
        return arrays
