"""The evaluation metrics of ../shared/PROTOCOL.md: Dst, Vis, Leg, Leg-goal, Nom, Lat, the continuous ones
(separation statistics, intrusion, gaze angle, task time: :class:`ContinuousMetrics`) and the monitor's.

Dst, Vis, Leg and Nom follow the authors' CoMOTO evaluation code, which produced the paper's Table I.
Leg-goal is our addition (Dragan's goal-set legibility). Robot forward kinematics stays out of this module:
callers pass positions (link origins, end-effector positions) computed with their own kinematics.

Conventions that reproduce the paper's Leg = 0.2571164 ± 0.0059807 and Nom = 5.794378 ± 0.667071 from
``data/comoto-paper/paper-nmpc-joint-trajs.txt`` (checked in tests/test_metrics.py):

- Joints ``iiwa_joint_2``, ``iiwa_joint_4`` and ``iiwa_joint_6`` (1-based names, the ±120° joints of the
  iiwa) of every stored knot are clamped to ±:data:`PAPER_CLAMP_LIMIT` (:func:`clamp_paper_joints`). That
  limit is the URDF's ``soft_lower_limit``/``soft_upper_limit`` of those joints. Clamping 0-based indices
  2, 4, 6 instead, or not clamping, does not reproduce the paper.
- The EE is the origin of frame ``iiwa_link_ee``; K = 20 knots.
- Nom's nominal is ``linspace(start, joint_target, K)`` in joint space, where ``start`` is the 5-digit
  ``joint_start`` of data/README.md clamped the same way (joints 2, 4, 6 to ±2.0594885 rad). Clamping the
  start only into the URDF limits (±2.0944 rad) gives Nom = 5.787459 instead, which misses the paper.
- ``paper-cartesian-trajs.txt`` ("Julia 120") holds 21 points: the FK of the clamped start, then the FK of
  the 20 stored knots *unclamped*. It is not what the metric used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy.special import softmax

from casadi_hri.exceptions import ConfigError
from casadi_hri.human.motion import N_JOINTS, human_spheres, joint_index
from casadi_hri.interpolation import interp_rows
from casadi_hri.metrics.checks import as_points, finite_vector, increasing_times, same_length
from casadi_hri.safety.geometry import sphere_separation

SEPARATION_THRESHOLD = 0.20  # [m]
# The two distances every output names (run's summary, result metrics, replay, plots):
CLEARANCE_DEFINITION = (
    "clearance: minimum distance between the robot's distance points (link origins) and the person's joints, "
    "centre to centre [m]"
)
SEPARATION_DEFINITION = (
    "separation (PROTOCOL): minimum gap between the robot's spheres (0.15 m, 20 per link) and the person's spheres, "
    "[m]; negative = the spheres overlap, not a collision"
)
VISIBILITY_THRESHOLD = 1.4  # [rad]
PAPER_CLAMP_LIMIT = 2.0594885  # [rad]
PAPER_CLAMPED_JOINTS: tuple[str, ...] = ("iiwa_joint_2", "iiwa_joint_4", "iiwa_joint_6")
EVALUATION_RATE_HZ = 100.0  # [Hz]
LATENCY_PERCENTILE = 95.0


def clamp_paper_joints(q: np.ndarray, joint_names: Sequence[str]) -> np.ndarray:
    """Clamp the paper's joints 2, 4, 6 to ±2.0594885 rad, as the original simulator did.

    Args:
        q: Joint positions [rad], shape (..., n).
        joint_names: The n joint names, in column order; must include :data:`PAPER_CLAMPED_JOINTS`.

    Returns:
        A clamped copy of ``q`` [rad].

    Raises:
        ConfigError: If a clamped joint is missing from ``joint_names`` or the shapes disagree.
    """
    q = np.array(q, dtype=float)
    if q.ndim < 1 or q.shape[-1] != len(joint_names):
        raise ConfigError(f"q has shape {q.shape}; expected (..., {len(joint_names)}) for joints {joint_names}")
    missing = [name for name in PAPER_CLAMPED_JOINTS if name not in joint_names]
    if missing:
        raise ConfigError(f"joints {missing} not found; expected them among {list(joint_names)}")
    columns = [list(joint_names).index(name) for name in PAPER_CLAMPED_JOINTS]
    q[..., columns] = np.clip(q[..., columns], -PAPER_CLAMP_LIMIT, PAPER_CLAMP_LIMIT)
    return q


def separation(robot_origins: np.ndarray, human_joints: np.ndarray) -> np.ndarray:
    """Robot-human separation per frame: min over sphere pairs of (centre distance - r_human - r_robot).

    Args:
        robot_origins: Link origins [m], shape (F, m, 3).
        human_joints: 11-joint skeletons [m], shape (F, 11, 3).

    Returns:
        Separation [m], shape (F,). Negative when spheres overlap.

    Raises:
        ConfigError: If the shapes are wrong or the frame counts differ.
    """
    robot_origins = as_points(robot_origins, "robot origins", leading=2)
    human_joints = as_points(human_joints, "human joints", leading=2)
    same_length(robot_origins=robot_origins, human_joints=human_joints)
    human_centres, human_radii = human_spheres(human_joints)
    gaps = [
        sphere_separation(robot, human, human_radii) for robot, human in zip(robot_origins, human_centres, strict=True)
    ]
    return np.asarray(gaps)


def visibility_angle(ee: np.ndarray, head: np.ndarray, obj: np.ndarray) -> np.ndarray:
    """Angle at the head between the end effector and the object, angle(EE - head, object - head).

    Computed as ``atan2(|a x b|, a . b)``, which stays accurate near 0.

    Args:
        ee: End-effector positions [m], shape (F, 3).
        head: Head positions [m], shape (F, 3).
        obj: Object position [m], shape (3,).

    Returns:
        Angles [rad] in [0, pi], shape (F,).

    Raises:
        ConfigError: If the shapes are wrong, or the EE or the object coincides with the head (no angle).
    """
    ee = as_points(ee, "ee", leading=1)
    head = as_points(head, "head", leading=1)
    obj = as_points(obj, "obj", leading=0)
    same_length(ee=ee, head=head)
    to_ee = ee - head
    to_obj = obj[None, :] - head
    for name, vectors in (("ee", to_ee), ("obj", to_obj)):
        degenerate = np.flatnonzero(np.linalg.norm(vectors, axis=1) == 0.0)
        if degenerate.size:
            raise ConfigError(f"{name} coincides with the head at frames {degenerate.tolist()}; angle undefined")
    cross = np.linalg.norm(np.cross(to_ee, to_obj), axis=1)
    dot = np.einsum("fi,fi->f", to_ee, to_obj)
    return np.arctan2(cross, dot)


def dst(sep: np.ndarray) -> float:
    """Dst: the fraction of frames whose separation exceeds :data:`SEPARATION_THRESHOLD` (strictly).

    Args:
        sep: Separation per frame [m], shape (F,).

    Returns:
        Fraction in [0, 1]; higher is safer.
    """
    return float(np.mean(finite_vector(sep, "sep") > SEPARATION_THRESHOLD))


def vis(angles: np.ndarray) -> float:
    """Vis: the fraction of frames whose visibility angle is below :data:`VISIBILITY_THRESHOLD` (strictly).

    Args:
        angles: Visibility angle per frame [rad], shape (F,).

    Returns:
        Fraction in [0, 1]; higher is better.
    """
    return float(np.mean(finite_vector(angles, "angles") < VISIBILITY_THRESHOLD))


def _knots(ee_knots: np.ndarray) -> np.ndarray:
    ee_knots = as_points(ee_knots, "ee_knots", leading=1)
    if len(ee_knots) < 2:
        raise ConfigError(f"ee_knots has {len(ee_knots)} knots; expected at least 2")
    return ee_knots


def leg(ee_knots: np.ndarray) -> float:
    """Leg: the paper code's legibility, which uses no goal set.

    With knots E_0..E_{K-1}, s = E_0 and g = E_{K-1}: for i = 0..K-2,
    ``p_i = exp(-sum_{j<i} |E_{j+1} - E_j| - |g - E_{i+1}|) / exp(-|g - s|)`` with weight ``f_i = K - i``, and
    ``Leg = 1 - sum f_i p_i / sum f_i``. The travelled length leaves out step i (as the authors' code does),
    so a straight, evenly spaced path gives ``p_i = exp(|g - s| / (K - 1))`` and Leg < 0: the metric measures
    how indirect the path is.

    Args:
        ee_knots: End-effector positions at the K knots [m], shape (K, 3), K >= 2.

    Returns:
        Leg; higher is better.
    """
    ee_knots = _knots(ee_knots)
    n_knots = len(ee_knots)
    goal, start = ee_knots[-1], ee_knots[0]
    steps = np.linalg.norm(np.diff(ee_knots, axis=0), axis=1)
    travelled = np.concatenate(([0.0], np.cumsum(steps)[:-1]))  # sum_{j<i} |E_{j+1} - E_j|, i = 0..K-2
    remaining = np.linalg.norm(goal - ee_knots[1:], axis=1)  # |g - E_{i+1}|
    p = np.exp(np.linalg.norm(goal - start) - travelled - remaining)
    weights = n_knots - np.arange(n_knots - 1)
    return float(1.0 - np.sum(weights * p) / np.sum(weights))


def leg_goal(ee_knots: np.ndarray, goals: np.ndarray, true_goal: int) -> float:
    """Leg-goal: Dragan's goal-set legibility, averaged over the knots (our implementation choice).

    With S = E_0, Q = E_k, C(S->Q) the EE path length along the knots up to k, and C* the straight-line
    distance, ``P(G | S->Q) ∝ exp(-C(S->Q) - C*(Q->G)) / exp(-C*(S->G))``, normalised over the goal set
    (uniform prior). Leg-goal is the mean of ``P(G_true | S->E_k)`` over k = 1..K-1, with equal weights (the
    start, where every goal has probability 1/|goals|, is left out). This is our implementation choice; the
    paper does not report it.

    Args:
        ee_knots: End-effector positions at the K knots [m], shape (K, 3), K >= 2.
        goals: Candidate goal positions [m], shape (G, 3).
        true_goal: Index of the true goal in ``goals``.

    Returns:
        Leg-goal in (0, 1]; higher is better.

    Raises:
        ConfigError: If the shapes are wrong or ``true_goal`` is not a valid index.
    """
    ee_knots = _knots(ee_knots)
    goals = as_points(goals, "goals", leading=1)
    if isinstance(true_goal, bool) or not isinstance(true_goal, int | np.integer) or not 0 <= true_goal < len(goals):
        raise ConfigError(f"true_goal = {true_goal!r}; expected an integer in 0..{len(goals) - 1}")
    start = ee_knots[0]
    travelled = np.cumsum(np.linalg.norm(np.diff(ee_knots, axis=0), axis=1))  # C(S->E_k), k = 1..K-1
    to_goals = np.linalg.norm(ee_knots[1:, None, :] - goals[None, :, :], axis=2)  # C*(E_k->G)
    direct = np.linalg.norm(goals - start, axis=1)  # C*(S->G)
    log_scores = -travelled[:, None] - to_goals + direct[None, :]
    return float(np.mean(softmax(log_scores, axis=1)[:, true_goal]))


def nominal_drift(ee_knots: np.ndarray, ee_nominal: np.ndarray) -> np.ndarray:
    """``|EE(q_i) - EE(nom_i)|`` at each of the K knots [m], shape (K,): the terms of :func:`nom`.

    Args:
        ee_knots: End-effector positions at the knots [m], shape (K, 3).
        ee_nominal: End-effector positions of the nominal path at the same knots [m], shape (K, 3).
    """
    ee_knots = as_points(ee_knots, "ee_knots", leading=1)
    ee_nominal = as_points(ee_nominal, "ee_nominal", leading=1)
    same_length(ee_knots=ee_knots, ee_nominal=ee_nominal)
    return np.linalg.norm(ee_knots - ee_nominal, axis=1)


def nom(ee_knots: np.ndarray, ee_nominal: np.ndarray) -> float:
    """Nom: the sum over the K knots of ``|EE(q_i) - EE(nom_i)|`` (:func:`nominal_drift`; a sum, not a mean).

    Args:
        ee_knots: End-effector positions at the knots [m], shape (K, 3).
        ee_nominal: End-effector positions of the nominal path at the same knots [m], shape (K, 3).

    Returns:
        Nom [m]; lower is better.
    """
    return float(np.sum(nominal_drift(ee_knots, ee_nominal)))


def latency_stats(latencies_s: Sequence[float]) -> dict[str, float]:
    """Lat: statistics of the per-call planning latencies.

    Args:
        latencies_s: Wall-clock time of each planning call [s].

    Returns:
        ``{"median", "p95", "max", "mean"}`` in [ms]; p95 is ``numpy.percentile`` with linear interpolation.

    Raises:
        ConfigError: If there are no latencies, or one is negative or not finite.
    """
    latencies_ms = 1000.0 * finite_vector(np.asarray(latencies_s, dtype=float), "latencies_s")
    if np.any(latencies_ms < 0.0):
        raise ConfigError(f"negative latencies {latencies_ms[latencies_ms < 0.0] / 1000.0} [s]; expected >= 0")
    return {
        "median": float(np.median(latencies_ms)),
        "p95": float(np.percentile(latencies_ms, LATENCY_PERCENTILE)),
        "max": float(np.max(latencies_ms)),
        "mean": float(np.mean(latencies_ms)),
    }


def evaluation_frames(
    knot_times: np.ndarray,
    q_knots: np.ndarray,
    human_times: np.ndarray,
    human_joints: np.ndarray,
    rate_hz: float = EVALUATION_RATE_HZ,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluation frames: the knot time span refined to ``rate_hz``, q and the human linearly interpolated.

    Frames run from ``knot_times[0]`` every ``1 / rate_hz`` up to ``knot_times[-1]`` (inclusive when it falls
    on the grid). q is interpolated linearly between knots (velocity control makes it piecewise linear). The
    human is interpolated linearly between its samples and held at its first/last sample outside
    ``human_times``.

    Args:
        knot_times: Knot times [s], shape (K,), strictly increasing.
        q_knots: Joint positions at the knots [rad], shape (K, n).
        human_times: Times of the human samples [s], shape (H,), strictly increasing.
        human_joints: Human skeletons (e.g. predicted means) [m], shape (H, 11, 3).
        rate_hz: Frame rate [Hz].

    Returns:
        Frame times [s] (F,), q [rad] (F, n) and human joints [m] (F, 11, 3).

    Raises:
        ConfigError: If the times are not increasing, the shapes disagree or the rate is not positive.
    """
    knot_times = increasing_times(knot_times, "knot_times")
    human_times = increasing_times(human_times, "human_times")
    q_knots = np.asarray(q_knots, dtype=float)
    if q_knots.ndim != 2 or not np.all(np.isfinite(q_knots)):
        raise ConfigError(f"q_knots has shape {q_knots.shape}; expected finite (K, n) [rad]")
    human_joints = as_points(human_joints, "human_joints", leading=2)
    if human_joints.shape[1] != N_JOINTS:
        raise ConfigError(f"human_joints has shape {human_joints.shape}; expected (H, {N_JOINTS}, 3)")
    same_length(knot_times=knot_times, q_knots=q_knots)
    same_length(human_times=human_times, human_joints=human_joints)
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ConfigError(f"rate_hz = {rate_hz}; expected a positive frame rate [Hz]")
    n_frames = int(np.floor((knot_times[-1] - knot_times[0]) * rate_hz + 1e-9)) + 1
    times = knot_times[0] + np.arange(n_frames) / rate_hz
    return times, interp_rows(times, knot_times, q_knots), interp_rows(times, human_times, human_joints)


@dataclass(frozen=True)
class Metrics:
    """The metrics of one trajectory (PROTOCOL.md).

    Attributes:
        dst: Fraction of frames with separation > 0.20 m (higher is safer).
        vis: Fraction of frames with visibility angle < 1.4 rad (higher is better).
        leg: The paper code's legibility (higher is better).
        leg_goal: Dragan's goal-set legibility averaged over the knots (higher is better).
        nom: Sum over knots of the EE distance to the nominal path [m] (lower is better).
    """

    dst: float
    vis: float
    leg: float
    leg_goal: float
    nom: float

    def to_dict(self) -> dict[str, float]:
        """The metrics as plain floats, keyed by field name."""
        return {name: float(value) for name, value in asdict(self).items()}


def evaluate(
    knot_times: np.ndarray,
    q_knots: np.ndarray,
    ee_knots: np.ndarray,
    ee_nominal_knots: np.ndarray,
    origins_frames: np.ndarray,
    ee_frames: np.ndarray,
    human_frames: np.ndarray,
    obj: np.ndarray,
    goals: np.ndarray,
    true_goal: int,
) -> Metrics:
    """All metrics of one trajectory.

    Knot quantities (K rows) give Leg, Leg-goal and Nom; frame quantities (F rows, from
    :func:`evaluation_frames` plus the caller's FK) give Dst and Vis. ``knot_times`` and ``q_knots`` are only
    checked to have K rows, so that the knot arrays are known to belong together.

    Args:
        knot_times: Knot times [s], shape (K,).
        q_knots: Joint positions at the knots [rad], shape (K, n).
        ee_knots: EE positions at the knots [m], shape (K, 3).
        ee_nominal_knots: EE positions of the nominal path at the knots [m], shape (K, 3).
        origins_frames: Robot link origins at the frames [m], shape (F, m, 3).
        ee_frames: EE positions at the frames [m], shape (F, 3).
        human_frames: Human skeletons at the frames [m], shape (F, 11, 3).
        obj: The object the person looks at (the true goal) [m], shape (3,).
        goals: The goal set [m], shape (G, 3).
        true_goal: Index of the true goal in ``goals``.

    Returns:
        The :class:`Metrics`.

    Raises:
        ConfigError: If the shapes are wrong or inconsistent.
    """
    same_length(
        knot_times=np.asarray(knot_times),
        q_knots=np.asarray(q_knots),
        ee_knots=np.asarray(ee_knots),
        ee_nominal_knots=np.asarray(ee_nominal_knots),
    )
    human_frames = as_points(human_frames, "human_frames", leading=2)
    same_length(origins_frames=np.asarray(origins_frames), ee_frames=np.asarray(ee_frames), human_frames=human_frames)
    head = human_frames[:, joint_index("head"), :]
    return Metrics(
        dst=dst(separation(origins_frames, human_frames)),
        vis=vis(visibility_angle(ee_frames, head, obj)),
        leg=leg(ee_knots),
        leg_goal=leg_goal(ee_knots, goals, true_goal),
        nom=nom(ee_knots, ee_nominal_knots),
    )
