"""Weight calibration: a per-term unit conversion between our smooth cost terms and the authors' formulas.

The paper's weights were tuned for the cost terms of the authors' code (sscheele/comoto.jl, ``src/costs.jl``).
Some of our terms are smooth surrogates with other units or scales (DESIGN.md, ``costs/``): the visibility
term is (1 − cos θ)/σ_head where the authors' code uses the bare angle θ, the goal term uses a pseudo-Huber
where theirs uses the distance, the distance term adds ε, and the legibility term uses plain distances where
theirs divides them by the remaining time. The paper's weight on such a term does not mean the same thing on
ours. This module measures, for each term t, the conversion

    s_t = mean |c_paper,t| / mean |c_ours,t|,

knot by knot over the same samples, and the calibrated weight is the paper's weight × s_t: a term then has, on
average over the data, the same weighted size as in the authors' code. The procedure is automatic and
deterministic, and it uses ``uola/train`` only (PROTOCOL.md: weights come from the paper or from such a procedure
on uola/train), so that neither uola/dev nor the paper scenes that the evaluation scores took part in it. It is run
once by ``casadi-hri calibrate`` and stored as the weight set ``models/weights/calibrated.toml``; ``eval`` reads it.

- **Scenes**: the ``uola-train-N`` scenarios (a training recording placed at the paper's station, the paper's
  iiwa14 task, :mod:`casadi_hri.sim.scenario`) whose ground truth lasts at least one knot after the observation and has
  no motion-capture jump (:func:`casadi_hri.human.future_truth_issue`).
- **Robot**: the task's straight joint line from the start (joints 2, 4, 6 clamped to ±2.0594885 rad, as the
  evaluation does) to the target over the task's 20 knots, cut into the NMPC's windows (6 knots, a new window
  every 2 knots, 8 windows). Each window is scored as the NMPC would see it: the legibility start is the EE at
  the window's first knot, and the authors' legibility uses the window length (their sliding window does too).
  The control at knot k is the line's velocity; knot N of a window has none (our problem gives it u = 0; the
  authors' code has no legibility or smoothness term there, so those two terms are compared on knots 0..N−1).
- **Human**: the ground truth at the knot times as the means (held at its last frame after the recording
  ends); the covariances are those of the constant-velocity predictor ("cv", fitted on ``uola/train``) made at
  the window's start from the history so far, as in the online NMPC. The recorded UOLA prediction is not used:
  it is one forecast from the end of the observation (not one per window), and some scenes have none usable.

A term that vanishes on every sample under both formulas (our nominal term along the nominal path) gets s = 1:
the two formulas agree there, and for the nominal and smoothness terms they are the same formula anyway.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca
import numpy as np

from casadi_hri.core import costs
from casadi_hri.core.costs import TERM_NAMES
from casadi_hri.core.kinematics import forward_kinematics
from casadi_hri.core.problem import HEAD_JOINT
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.motion import (
    HumanMotion,
    future_truth_issue,
    joint_index,
    load_uola_scene,
    uola_train_scenes,
)
from casadi_hri.interpolation import interp_rows
from casadi_hri.metrics.paper import clamp_paper_joints
from casadi_hri.progress import bar
from casadi_hri.sim.scenario import Scenario, load_scenario

PREDICTOR = "cv"
"""Predictor whose covariances the calibration uses."""
MIN_FUTURE_TRUTH = 0.25
"""Ground truth [s] that a scene needs after the observation (one knot), as in the evaluation."""
VANISHING = 1e-12
"""A mean |cost| at or below this counts as zero [-]."""
VISIBILITY_EPS = 1e-3  # [m^2] the authors' code: acos(a·b / (|a||b| + 0.001))
LEGIBILITY_EPS = 1e-4  # [-] the authors' code: goal_weight / (total_weight + 0.0001)
STAGE_TERMS = frozenset({"legibility", "smoothness"})
"""Terms that the authors' code has on knots 0..N−1 of a window only (none at the last knot)."""


@dataclass(frozen=True, eq=False)
class Samples:
    """Knot samples of the robot task against the human, stacked over windows and scenes (S samples).

    Attributes:
        q: Joint positions [rad], shape (S, nq).
        u: Joint velocities [rad/s], shape (S, nq) (0 at a window's last knot).
        step: Knot index within its window, shape (S,).
        window_knots: Knots per window T = N + 1 [-].
        dt: Knot spacing [s].
        start_ee: EE position at the window's first knot [m], shape (S, 3).
        nominal_ee: EE position on the nominal path at the knot [m], shape (S, 3).
        means: Human joint positions [m], shape (S, 11, 3).
        covs: Predicted human joint covariances [m^2], shape (S, 11, 3, 3).
    """

    q: np.ndarray
    u: np.ndarray
    step: np.ndarray
    window_knots: int
    dt: float
    start_ee: np.ndarray
    nominal_ee: np.ndarray
    means: np.ndarray
    covs: np.ndarray


@dataclass(frozen=True)
class Calibration:
    """The result of :func:`calibrate`.

    Attributes:
        scales: s_t by term [-] (units of the authors' term per unit of ours).
        paper_means: mean |c_paper,t| by term.
        ours_means: mean |c_ours,t| by term.
        paper_weights: The paper's weights by term.
        weights: The calibrated weights, paper weight × s_t, by term.
        scenes: The uola/train recordings used (the N of ``uola-train-N``).
        samples: Knot samples per term (the stage terms have fewer).
        predictor: The predictor kind of the covariances.
    """

    scales: dict[str, float]
    paper_means: dict[str, float]
    ours_means: dict[str, float]
    paper_weights: dict[str, float]
    weights: dict[str, float]
    scenes: tuple[int, ...]
    samples: dict[str, int]
    predictor: str

    def to_dict(self) -> dict:
        """Plain JSON-ready fields."""
        return {
            "scales": self.scales,
            "paper_means": self.paper_means,
            "ours_means": self.ours_means,
            "paper_weights": self.paper_weights,
            "weights": self.weights,
            "scenes": list(self.scenes),
            "samples": self.samples,
            "predictor": self.predictor,
        }


# --- samples ----------------------------------------------------------------------------------------------------
def calibration_scenes(data_dir: Path) -> tuple[int, ...]:
    """The uola/train recordings usable as scenes: recorded motion (padding excluded, no motion-capture jump) lasting
    :data:`MIN_FUTURE_TRUTH` after the observation (:func:`human.future_truth_issue`)."""
    return tuple(
        number
        for number in uola_train_scenes(Path(data_dir))
        if not future_truth_issue(load_uola_scene(Path(data_dir), number, split="train"), MIN_FUTURE_TRUTH)
    )


def _truth_at(truth: HumanMotion, times: np.ndarray) -> np.ndarray:
    """The ground truth interpolated linearly at ``times`` and held at its ends [m], shape (K, 11, 3)."""
    return interp_rows(times, truth.times, truth.joints)


def scenario_samples(scenario: Scenario) -> Samples:
    """The knot samples of one scenario: its task's joint line cut into the NMPC's windows (see the module doc).

    Args:
        scenario: A scenario with a joint task of ``task_knots`` knots, windows and a predictor.

    Returns:
        The samples of every window.

    Raises:
        ConfigError: If the scenario's loop does not fix the number of windows.
    """
    spec, windows, task, human = scenario.spec, scenario.sim.windows, scenario.task, scenario.human
    if windows is None:
        raise ConfigError(f"scenario {scenario.name!r} has windows = None; expected a fixed number of windows")
    task = replace(task, start=clamp_paper_joints(task.start, scenario.robot.joint_names))
    fk = forward_kinematics(scenario.robot)
    parts: dict[str, list[np.ndarray]] = {name: [] for name in ("q", "u", "step", "start_ee", "means", "covs")}
    steps = np.arange(spec.knots)
    for window in range(windows):
        knots = window * scenario.planning.replan_every + steps
        q = task.nominal_at(knots)
        u = np.vstack([np.diff(q, axis=0) / spec.dt, np.zeros((1, len(task.start)))])
        times = human.start_time + spec.dt * knots
        history_times, history_joints = human.history(float(times[0]))
        _, covs = human.predictor.predict(history_times, history_joints, times)
        parts["q"].append(q)
        parts["u"].append(u)
        parts["step"].append(steps)
        parts["start_ee"].append(np.repeat(np.asarray(fk(q[0])[1]).reshape(1, 3), len(steps), axis=0))
        parts["means"].append(_truth_at(human.truth, times))
        parts["covs"].append(np.asarray(covs, dtype=float))
    stacked = {name: np.concatenate(values) for name, values in parts.items()}
    return Samples(window_knots=spec.knots, dt=spec.dt, nominal_ee=_ee(fk, stacked["q"]), **stacked)


def _ee(fk: ca.Function, q: np.ndarray) -> np.ndarray:
    return np.asarray(fk.map(len(q))(q.T)[1]).T


def _concatenate(samples: Sequence[Samples]) -> Samples:
    first = samples[0]
    fields = ("q", "u", "step", "start_ee", "nominal_ee", "means", "covs")
    return Samples(
        window_knots=first.window_knots,
        dt=first.dt,
        **{name: np.concatenate([getattr(s, name) for s in samples]) for name in fields},
    )


# --- the two sets of formulas -----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Geometry:
    """Robot and task quantities at the samples."""

    points: np.ndarray  # (S, m, 3) [m]
    ee: np.ndarray  # (S, 3) [m]
    rot: np.ndarray  # (S, 3, 3)
    goal_pos: np.ndarray  # (3,) [m]
    goal_rot: np.ndarray  # (3, 3)
    goals: np.ndarray  # (G, 3) [m], row 0 the true goal
    object: np.ndarray  # (3,) [m]
    head: np.ndarray  # (S, 3) [m]


def _geometry(scenario: Scenario, samples: Samples) -> _Geometry:
    fk = forward_kinematics(scenario.robot)
    count = len(samples.q)
    points, ee, rot = fk.map(count)(samples.q.T)
    n_points = len(scenario.robot.point_frames)
    _, goal_pos, goal_rot = fk(scenario.task.target)
    task = scenario.task
    return _Geometry(
        points=np.asarray(points).reshape(3, count, n_points).transpose(1, 2, 0),
        ee=np.asarray(ee).T,
        rot=np.asarray(rot).reshape(3, count, 3).transpose(1, 0, 2),
        goal_pos=np.asarray(goal_pos).ravel(),
        goal_rot=np.asarray(goal_rot),
        goals=np.vstack([task.legible_goal, np.asarray(task.other_goals).reshape(-1, 3)]),
        object=np.asarray(task.object, dtype=float),
        head=samples.means[:, joint_index(HEAD_JOINT)],
    )


def _trace_product(goal_rot: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """tr(R_goalᵀ R) for each sample, shape (S,)."""
    return np.einsum("ij,sij->s", goal_rot, rot)


def paper_terms(samples: Samples, geometry: _Geometry) -> dict[str, np.ndarray]:
    """The authors' cost terms (sscheele/comoto.jl ``src/costs.jl``) at each sample, unweighted, shape (S,) each."""
    diff = np.abs(geometry.points[:, :, None, :] - samples.means[:, None, :, :])  # their code takes abs.(·)
    precisions = np.linalg.inv(samples.covs)
    mahalanobis_sq = np.einsum("smja,sjab,smjb->smj", diff, precisions, diff)
    to_object = geometry.object[None, :] - geometry.head
    to_ee = geometry.ee - geometry.head
    cosine = np.sum(to_object * to_ee, axis=1) / (
        np.linalg.norm(to_object, axis=1) * np.linalg.norm(to_ee, axis=1) + VISIBILITY_EPS
    )
    window_time = samples.dt * (samples.window_knots - 1)  # [s]
    remaining = samples.dt * (samples.window_knots - samples.step)  # [s]
    from_start = (geometry.goals[None, :, :] - samples.start_ee[:, None, :]) / window_time
    from_ee = (geometry.goals[None, :, :] - geometry.ee[:, None, :]) / remaining[:, None, None]
    goal_weights = np.exp(np.sum(from_start**2, axis=2) - np.sum(from_ee**2, axis=2))  # (S, G)
    legibility = 1.0 - goal_weights[:, 0] / (np.sum(goal_weights, axis=1) + LEGIBILITY_EPS)
    orientation = 1.0 - (1.0 + _trace_product(geometry.goal_rot, geometry.rot)) / 4.0
    return {
        "distance": np.sum(1.0 / mahalanobis_sq, axis=(1, 2)),
        "visibility": np.arccos(cosine),
        "legibility": legibility,
        "nominal": np.sum((geometry.ee - samples.nominal_ee) ** 2, axis=1),
        "smoothness": np.sum(samples.u**2, axis=1),
        "goal": np.linalg.norm(geometry.goal_pos[None, :] - geometry.ee, axis=1) + orientation,
    }


def our_terms(scenario: Scenario, samples: Samples, geometry: _Geometry) -> dict[str, np.ndarray]:
    """Our cost terms (:mod:`casadi_hri.core.costs`, with the scenario's spec) at each sample, unweighted, (S,) each."""
    spec, count = scenario.spec, len(samples.q)
    n_points, n_goals = geometry.points.shape[1], len(geometry.goals)
    rows = [joint_index(name) for name in spec.human_joints]
    means = samples.means[:, rows]
    precisions = np.linalg.inv(samples.covs[:, rows])
    precisions = 0.5 * (precisions + np.swapaxes(precisions, -1, -2))
    head_cov = samples.covs[:, joint_index(HEAD_JOINT)]
    head_sigma = np.sqrt(np.trace(head_cov, axis1=-2, axis2=-1) / 3.0)

    def columns(values: np.ndarray) -> np.ndarray:
        """(S, n, d) -> (d, S·n): the horizontal concatenation of the per-sample (d, n) matrices."""
        return values.reshape(-1, values.shape[-1]).T

    def stacked_rot(values: np.ndarray) -> np.ndarray:
        """(S, 3, 3) -> (3, 3·S): the horizontal concatenation of the per-sample matrices."""
        return values.transpose(1, 0, 2).reshape(3, -1)

    def run(function: ca.Function, *args: np.ndarray) -> np.ndarray:
        return np.asarray(function.map(count)(*args)).ravel()

    ee, repeat = geometry.ee.T, lambda value: np.repeat(np.asarray(value).reshape(-1, 1), count, axis=1)
    other_goals = columns(np.broadcast_to(geometry.goals[1:], (count, n_goals - 1, 3)))
    return {
        "distance": run(
            costs.distance_cost(n_points, len(rows), spec.distance_eps),
            columns(geometry.points),
            columns(means),
            columns(precisions.reshape(count, len(rows), 9)),
        ),
        "visibility": run(costs.visibility_cost(), ee, geometry.head.T, repeat(geometry.object), head_sigma[None, :]),
        "legibility": run(
            costs.legibility_cost(n_goals), ee, samples.start_ee.T, repeat(geometry.goals[0]), other_goals
        ),
        "nominal": run(costs.nominal_cost(), ee, samples.nominal_ee.T),
        "smoothness": run(costs.smoothness_cost(samples.u.shape[1]), samples.u.T),
        "goal": run(
            costs.goal_cost(spec.goal_delta),
            ee,
            stacked_rot(geometry.rot),
            repeat(geometry.goal_pos),
            stacked_rot(np.broadcast_to(geometry.goal_rot, (count, 3, 3))),
        ),
    }


# --- the procedure ----------------------------------------------------------------------------------------------
def term_scale(term: str, paper_mean: float, ours_mean: float) -> float:
    """s = paper_mean / ours_mean, or 1 when both vanish.

    Raises:
        ConfigError: If only our term vanishes (no finite conversion exists).
    """
    if ours_mean > VANISHING:
        return paper_mean / ours_mean
    if paper_mean <= VANISHING:
        return 1.0
    raise ConfigError(
        f"cannot calibrate term {term!r}: our mean |cost| is {ours_mean:.3g} but the paper's is {paper_mean:.3g}; "
        "expected both to vanish or ours to be > 0"
    )


def calibrate(
    data_dir: Path,
    scenes: Sequence[int] | None = None,
    log: Callable[[str], None] | None = None,
) -> Calibration:
    """Run the calibration of the module docstring on uola/train recordings used as scenes.

    Args:
        data_dir: The shared data folder (``uola/train``: the scenes and the cv predictor's fit).
        scenes: uola/train recording numbers (default: :func:`calibration_scenes`).
        log: Where progress lines go (default: nowhere).

    Returns:
        The scales, the means behind them and the calibrated weights.

    Raises:
        ConfigError: If ``scenes`` is empty.
        DataFileError: If a scene is unknown.
    """
    scenes = calibration_scenes(data_dir) if scenes is None else tuple(scenes)
    if not scenes:
        raise ConfigError("no scene to calibrate on; expected at least one uola/train recording")
    scenarios = [load_scenario(f"uola-train-{number}", data_dir, predictor=PREDICTOR) for number in scenes]
    samples = _concatenate([scenario_samples(s) for s in bar(scenarios, "calibrate: sampling scenes", unit="scene")])
    reference = scenarios[0]  # every uola-N scenario has the same robot, task and spec
    geometry = _geometry(reference, samples)
    paper, ours = paper_terms(samples, geometry), our_terms(reference, samples, geometry)
    stage = samples.step < samples.window_knots - 1
    scales, paper_means, ours_means, counts = {}, {}, {}, {}
    for term in TERM_NAMES:
        used = stage if term in STAGE_TERMS else np.ones(len(stage), dtype=bool)
        paper_means[term] = float(np.mean(np.abs(paper[term][used])))
        ours_means[term] = float(np.mean(np.abs(ours[term][used])))
        scales[term] = term_scale(term, paper_means[term], ours_means[term])
        counts[term] = int(np.count_nonzero(used))
    paper_weights = {term: float(reference.weights.get(term, 0.0)) for term in TERM_NAMES}
    if log is not None:
        log(f"calibrated on {len(scenes)} uola/train recordings, {len(stage)} knot samples")
    return Calibration(
        scales=scales,
        paper_means=paper_means,
        ours_means=ours_means,
        paper_weights=paper_weights,
        weights={term: paper_weights[term] * scales[term] for term in TERM_NAMES},
        scenes=scenes,
        samples=counts,
        predictor=PREDICTOR,
    )
