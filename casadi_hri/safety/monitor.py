"""The ISO/TS 15066 (clause 5.5.4) speed-and-separation monitor, with the Annex A transient-contact speeds.

For every pair of a robot body capsule and a human body sphere (:mod:`casadi_hri.safety.geometry`), with separation
S, robot speed toward the person v_r (the closest capsule point's velocity along the separation direction) and the
person's speed toward the robot v_h, the protective separation distance is (Marvel & Norcross 2017, eq. 2-7, with
constant speeds over the stopping interval)::

    S_p = S_h + S_r + S_s + C + Z_d + Z_r
    S_h = v_h (T_r + T_s)     S_r = v_r T_r     S_s = v_r^2 / (2 a)     T_s = v_r / a

A pair is a *violation* when S < S_p and v_r exceeds the permitted transient-contact speed v_perm of the person's
body region (ISO/TS 15066 Annex A): the lower of the force-based and the pressure-based speed
(:func:`permitted_speed`). The monitor scales the speed along the planned path by sdot in [0, 1] so that
no pair is a violation: sdot = 1 (``normal``) when the full speed is safe; otherwise the largest sdot that keeps
S >= S_p(sdot v_r), or that keeps sdot v_r <= v_perm once S_p is within reach (``slowed``); and sdot = 0, a
protective stop (``stopped``), when the person is inside S_p even of the stopped robot and the path approaches
faster than v_perm. Each control step re-evaluates this, so the arm resumes as soon as S >= S_p again.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from casadi_hri.exceptions import ConfigError
from casadi_hri.human.regions import BODY_REGIONS, NO_CONTACT_REGIONS
from casadi_hri.limits import check_at_least, check_at_most
from casadi_hri.safety.geometry import capsule_separation

NORMAL, SLOWED, STOPPED = "normal", "slowed", "stopped"
STATES = (NORMAL, SLOWED, STOPPED)
TRANSIENT_FACTOR = 2.0  # Annex A: transient contact limit = 2 x the quasi-static force (and pressure)
# ISO/TS 15066:2016 Annex A, Table A.2: maximum permissible quasi-static pressure p [N/cm^2] per body region, the
# lowest of the region's body locations (skull: temple 110; neck: neck muscle 140; back/shoulders: shoulder joint 160;
# chest: sternum 120; upper arm: deltoid 190; lower arm: forearm muscle / arm nerve 180; hand: back of the
# non-dominant hand 190). Transient contact allows twice these (Table A.2, note to the transient column).
BODY_PRESSURES: dict[str, float] = {
    "skull_forehead": 110.0,
    "neck": 140.0,
    "back_shoulders": 160.0,
    "chest": 120.0,
    "upper_arm_elbow": 190.0,
    "lower_arm_wrist": 180.0,
    "hand_finger": 190.0,
}
ISO_13855_SPEED = 1.6  # [m/s] ISO 13855 walking speed (the documented constant alternative to the measured speed)
SPEED_TOLERANCE = 1e-9  # [m/s] slack of the violation test, for rounding
DISTANCE_TOLERANCE = 1e-9  # [m] slack of the violation test, for rounding


def permitted_speed(region: str, robot_mass: float, contact_area: float | None = None) -> float:
    """ISO/TS 15066 Annex A permitted transient-contact speed [m/s] of a body region: the lower of the force- and
    the pressure-based speed.

    Force-based: v_F = F_T / sqrt(mu k); pressure-based: v_p = p_T A / sqrt(mu k) (eq. A.6: the contact force is
    p A); with the two-body reduced mass mu = (1/m_H + 1/m_R)^-1 (eq. A.2-A.5), F_T = 2 F and p_T = 2 p the
    transient limits of Table A.2. 0 for a region where contact is not permitted.

    Args:
        region: A key of :data:`BODY_REGIONS`.
        robot_mass: Effective robot mass m_R = M/2 + m_payload [kg] (Annex A eq. A.5).
        contact_area: A [cm^2], the smaller of the robot's and the body part's contact surface (Annex A.3.5); None
            uses the force-based speed only.

    Raises:
        ConfigError: an unknown region, or a contact area that is not a finite number > 0.
    """
    if region not in BODY_REGIONS:
        raise ConfigError(f"unknown body region {region!r}; expected one of {sorted(BODY_REGIONS)}")
    if contact_area is not None and not (
        isinstance(contact_area, int | float) and math.isfinite(contact_area) and contact_area > 0
    ):
        raise ConfigError(f"contact_area = {contact_area!r}; expected a finite number > 0 [cm^2]")
    if region in NO_CONTACT_REGIONS:
        return 0.0
    force, k_n_per_mm, human_mass = BODY_REGIONS[region]
    if contact_area is not None:
        force = min(force, BODY_PRESSURES[region] * contact_area)  # [N]: p [N/cm^2] x A [cm^2]
    mu = 1.0 / (1.0 / human_mass + 1.0 / robot_mass)
    return TRANSIENT_FACTOR * force / math.sqrt(mu * k_n_per_mm * 1000.0)


# The limits of casadi_hri/limits.py that bound each setting (lower, upper).
_BOUNDS = {
    "reaction_time": (None, "MAX_REACTION_TIME"),
    "max_deceleration": ("MIN_DECELERATION", "MAX_DECELERATION"),
    "human_speed": (None, "MAX_HUMAN_SPEED"),
    "intrusion": (None, "MAX_MONITOR_DISTANCE"),
    "human_uncertainty": (None, "MAX_MONITOR_DISTANCE"),
    "robot_uncertainty": (None, "MAX_MONITOR_DISTANCE"),
    "robot_mass": (None, "MAX_ROBOT_MASS"),
    "rate": ("MIN_CONTROL_RATE", "MAX_CONTROL_RATE"),
}


@dataclass(frozen=True)
class MonitorSettings:
    """Parameters of the monitor (scenario TOML table ``[monitor]``, same key names).

    Attributes:
        reaction_time: T_r [s], sensing plus command latency. Default 0.1 s: one 100 Hz cycle of sensing and one
            of commanding, the order of the sensor and processing latencies Marvel & Norcross (2017, sec. 3)
            discuss; set it from the measured system.
        max_deceleration: a [m/s^2], the Cartesian deceleration of a protective stop, giving T_s = v_r / a and
            S_s = v_r^2 / (2 a). Default 2.0 m/s^2, an assumption; ISO 10218-1 Annex B stopping data of the robot
            should replace it.
        human_speed: v_h [m/s]; None uses the measured speed of each body sphere toward the robot (what the issue
            asks for), a number a constant speed, e.g. :data:`ISO_13855_SPEED` = 1.6 m/s (ISO 13855, and
            ISO/TS 15066 5.5.4 when the speed is not monitored).
        intrusion: C [m], the intrusion distance. Default 0: the tracked skeleton's body spheres already cover the
            limbs, so no body part reaches past what is sensed (ISO 13855's C = 8 (d - 14) mm is for light curtains
            of detection capability d).
        human_uncertainty: Z_d [m], the person's position uncertainty. Default 0.02 m, an assumed skeleton
            tracker accuracy (marker-based capture is better).
        robot_uncertainty: Z_r [m], the robot's position uncertainty. Default 0.001 m (encoder and repeatability
            error of an industrial arm, e.g. the iiwa's +-0.1 mm, rounded up).
        robot_mass: m_R [kg], the effective robot mass of Annex A (M/2 + payload). Default 15 kg: half the
            iiwa 14's ~30 kg.
        rate: control rate [Hz] at which the monitor runs in simulation. Default 100 Hz.
    """

    reaction_time: float = 0.1
    max_deceleration: float = 2.0
    human_speed: float | None = None
    intrusion: float = 0.0
    human_uncertainty: float = 0.02
    robot_uncertainty: float = 0.001
    robot_mass: float = 15.0
    rate: float = 100.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "human_speed" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ConfigError(f"monitor.{f.name} = {value!r}; expected a finite number")
            positive = f.name in ("max_deceleration", "robot_mass", "rate")
            if value < 0 or (positive and value == 0):
                raise ConfigError(f"monitor.{f.name} = {value!r}; expected a number {'>' if positive else '>='} 0")
            low, high = _BOUNDS[f.name]
            if low is not None:
                check_at_least(value, low, f"monitor.{f.name}")
            check_at_most(value, high, f"monitor.{f.name}")
            object.__setattr__(self, f.name, float(value))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], where: str) -> MonitorSettings:
        """Settings from a TOML ``[monitor]`` table; unknown keys are rejected."""
        known = [f.name for f in fields(cls)]
        unknown = [key for key in table if key not in known]
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {unknown} in [monitor]; allowed: {known}")
        return cls(**table)

    @property
    def margin(self) -> float:
        """C + Z_d + Z_r [m]."""
        return self.intrusion + self.human_uncertainty + self.robot_uncertainty

    def protective_distance(self, v_r: np.ndarray, v_h: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """S_p [m] for robot speeds toward the person v_r and the person's speeds toward the robot v_h [m/s].

        Negative speeds (moving apart) count as 0. ``a``: the stop's deceleration of each pair [m/s^2] (default
        ``max_deceleration``).
        """
        v_r, v_h = np.maximum(v_r, 0.0), np.maximum(v_h, 0.0)
        a, t_r = self.max_deceleration if a is None else a, self.reaction_time
        return v_h * (t_r + v_r / a) + v_r * t_r + v_r**2 / (2.0 * a) + self.margin

    def allowed_speed(self, separation: np.ndarray, v_h: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """The largest v_r >= 0 with S_p(v_r) <= S [m/s]; NaN where even S_p(0) > S.

        Solves v_r^2 / (2a) + (T_r + v_h / a) v_r + (v_h T_r + C + Z_d + Z_r - S) = 0 for its positive root (the
        discriminant is >= b^2 >= 0 where the room is >= 0; elsewhere no root is taken).
        """
        v_h = np.maximum(v_h, 0.0)
        a = self.max_deceleration if a is None else a
        b = self.reaction_time + v_h / a
        room = separation - v_h * self.reaction_time - self.margin
        room_ = np.maximum(room, 0.0)
        # a (-b + sqrt(b^2 + 2 room / a)), written without the cancellation of a large b
        root = 2.0 * room_ / np.maximum(b + np.sqrt(b**2 + 2.0 * room_ / a), 1e-300)
        return np.where(room >= 0, root, np.nan)


@dataclass(frozen=True)
class Assessment:
    """The monitor's view of one instant, over all capsule-sphere pairs (shape (m - 1, S) arrays).

    Attributes:
        separation: S [m].
        v_r: robot speed toward the person [m/s] (closest capsule point along the separation direction).
        v_h: the person's speed toward the robot [m/s] (measured, or the constant of the settings).
        protective: S_p(v_r, v_h) [m].
        permitted: Annex A permitted speed of each pair's body region [m/s].
        deceleration: the stop's deceleration of each pair [m/s^2], or None for ``max_deceleration``.
    """

    separation: np.ndarray
    v_r: np.ndarray
    v_h: np.ndarray
    protective: np.ndarray
    permitted: np.ndarray
    deceleration: np.ndarray | None = None

    @property
    def violations(self) -> np.ndarray:
        """Pairs inside S_p that approach faster than permitted (bool)."""
        return self.violations_within(0.0)

    def violations_within(self, margin: float) -> np.ndarray:
        """Pairs inside S_p + margin [m] that approach faster than permitted (bool)."""
        inside = self.separation < self.protective + margin - DISTANCE_TOLERANCE
        return inside & (self.v_r > self.permitted + SPEED_TOLERANCE)

    @property
    def violated(self) -> bool:
        return bool(np.any(self.violations))


class SeparationRule:
    """The speed-and-separation rule for one robot body and one human sphere model (the per-tick
    :class:`~casadi_hri.safety.tick.Monitor` applies it to a configuration and a measured person).

    Args:
        settings: the parameters.
        body_radius: robot capsule radius [m].
        regions: the Annex A body region of each human sphere (S,) (``HumanModel.sphere_regions()``).
        contact_area: the robot's Annex A contact area A [cm^2] (robot TOML ``contact_area``), or None for the
            force-based permitted speeds only.
    """

    def __init__(
        self,
        settings: MonitorSettings,
        body_radius: float,
        regions: Sequence[str],
        contact_area: float | None = None,
    ) -> None:
        self.settings = settings
        self.body_radius = float(body_radius)
        self.contact_area = contact_area
        speeds = {r: permitted_speed(r, settings.robot_mass, contact_area) for r in set(regions)}
        self.permitted = np.array([speeds[r] for r in regions])  # (S,) in the sphere order of the human model
        self._permitted: dict[tuple[int, int], np.ndarray] = {}  # per pair shape, read-only (assess runs per tick)

    def assess(
        self,
        origins: np.ndarray,
        origin_velocity: np.ndarray,
        centres: np.ndarray,
        radii: np.ndarray,
        centre_velocity: np.ndarray,
        stop_time: float | None = None,
    ) -> Assessment:
        """Assess one instant.

        Args:
            origins: robot link origins (m, 3) [m]; capsules between consecutive ones.
            origin_velocity: their velocities (m, 3) [m/s].
            centres: human sphere centres (S, 3) [m] (the measured person).
            radii: human sphere radii (S,) [m].
            centre_velocity: the measured sphere velocities (S, 3) [m/s].
            stop_time: T_s [s] of the robot's stop from this motion at its joint acceleration limits, or None. Each
                pair's deceleration is then v_r / T_s (a stop that keeps the path decelerates every point in the same
                time), at most ``max_deceleration``; None: ``max_deceleration``.
        """
        sep, normal, t = capsule_separation(origins, self.body_radius, centres, radii)
        v_a, v_b = origin_velocity[:-1], origin_velocity[1:]
        v_point = v_a[:, None, :] + t[..., None] * (v_b - v_a)[:, None, :]  # (m-1, S, 3)
        v_r = np.einsum("msi,msi->ms", v_point, normal)
        if self.settings.human_speed is None:
            v_h = -np.einsum("si,msi->ms", centre_velocity, normal)
        else:
            v_h = np.full(sep.shape, self.settings.human_speed)
        permitted = self._permitted.get(sep.shape)
        if permitted is None:
            people = sep.shape[1] // len(self.permitted)  # several people: their spheres one after the other
            permitted = np.broadcast_to(np.tile(self.permitted, people)[None, :], sep.shape)
            self._permitted[sep.shape] = permitted
        a = None
        if stop_time is not None:
            cap = self.settings.max_deceleration
            a = np.where(v_r * cap > 0.0, np.minimum(cap, np.maximum(v_r, 0.0) / max(stop_time, 1e-12)), cap)
            a = np.where(a > 0.0, a, cap)
        return Assessment(sep, v_r, v_h, self.settings.protective_distance(v_r, v_h, a), permitted, a)

    def scale(self, assessment: Assessment) -> tuple[float, str]:
        """The path-speed scale sdot in [0, 1] and the state for an assessment made at full path speed."""
        v_r = assessment.v_r
        approaching = v_r > SPEED_TOLERANCE
        if not np.any(approaching):
            return 1.0, NORMAL
        allowed = self.settings.allowed_speed(assessment.separation, assessment.v_h, assessment.deceleration)
        # Within reach of S_p: the SSM speed, or the permitted contact speed if larger. Inside S_p(0): the path may
        # go on only if it approaches no faster than permitted; otherwise a protective stop.
        limit = np.where(np.isnan(allowed), np.where(v_r <= assessment.permitted, np.inf, 0.0), allowed)
        limit = np.where(np.isnan(allowed), limit, np.maximum(limit, assessment.permitted))
        ratio = np.where(approaching, limit / np.where(approaching, v_r, 1.0), np.inf)
        sdot = float(min(1.0, np.min(ratio)))
        if sdot >= 1.0:
            return 1.0, NORMAL
        return (sdot, SLOWED) if sdot > 0.0 else (0.0, STOPPED)
