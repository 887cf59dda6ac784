"""Prediction benchmark on the UOLA dev scenes (``casadi-hri bench predict``).

Definitions (arm joints only: right shoulder, elbow, wrist, palm; the rest of the skeleton is rigid):

- A prediction is made at an *origin* t0 from the recording observed up to and including t0.
- Two kinds of origins:
  - *observation end*: one per scene, t0 = ``UolaScene.observed_until`` (0.99 s, row 100 of the file). This is
    where planning starts and the only origin at which the stored UOLA prediction (``recorded``) exists.
  - *sliding*: every ``sliding_stride`` seconds from the observation end on, in every scene (not ``recorded``).
  - *sliding, whole recording*: every ``sliding_stride`` seconds from :data:`JUMP_GUARD` on (the observed part
    too), in every scene (not ``recorded``): more origins, since most dev scenes stop moving near 1 s.
- Data errors in the ground truth (the same rules as for training, stated in ``prediction.py``):
  - *padding*: trailing rows that repeat the previous row exactly are not measurements; the ground truth ends
    at the last changing row. A frozen recording (one row repeated throughout: scenes 524, 565, 604, 621,
    640, 669, 674) has no ground truth at all.
  - *jumps*: a row where an arm joint moves more than ``human.MOCAP_JUMP`` (0.5 m in 0.01 s) from the previous
    row is a mocap error (a marker swap between frames). The ground truth of an origin ends before the first
    jump after t0, and an origin with a jump in the :data:`JUMP_GUARD` before t0 (the history the predictors
    use) is skipped.
- An origin counts at horizon h only if its ground truth reaches t0 + h.
- ADE(h) [m]: mean Euclidean error of the predicted means over the 100 Hz ground-truth rows in (t0, t0 + h]
  and over the arm joints, averaged over the origins.
- FDE(h) [m]: the same error at t0 + h only.
- Coverage(h): fraction of (origin, arm joint) pairs at t0 + h whose squared Mahalanobis distance is at most
  7.815, the 95% quantile of chi-square with 3 degrees of freedom. Its 95% interval is Clopper-Pearson over the
  pairs taken as independent; the four joints of one origin are correlated, so the true interval is wider.
- NLL(h) [nats]: mean negative log-likelihood of the truth at t0 + h under the predicted 3-D Gaussian of each
  arm joint.
- Latency [ms]: wall-clock time of one ``predict`` call with the MPC's query times (6 knots, 0.25 s apart,
  starting at t0), over all origins.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from scipy.stats import beta

from casadi_hri.human.motion import (
    MOCAP_JUMP,
    N_ARM_JOINTS,
    UOLA_ROW_PERIOD,
    UolaScene,
    jump_rows,
    load_uola_scene,
    recorded_rows,
    uola_dev_scenes,
)
from casadi_hri.human.prediction import cached_predictor
from casadi_hri.human.prediction.base import CHI2_3DOF_95, Predictor, TrainingSettings
from casadi_hri.human.prediction.recorded import RecordedPredictor
from casadi_hri.progress import bar
from casadi_hri.provenance import command_line, machine_description, version
from casadi_hri.storage import atomic_write
from casadi_hri.tables import pipe_table

LATENCY_KNOTS = 6
LATENCY_KNOT_PERIOD = 0.25  # [s]
JUMP_GUARD = 0.2  # [s] history before an origin that must be free of jumps
ACCURACY_HEADER = (
    "predictor",
    "h [s]",
    "n",
    "scenes",
    "ADE [m]",
    "FDE [m]",
    "coverage",
    "coverage 95% interval",
    "NLL",
)
LATENCY_HEADER = ("predictor", "median [ms]", "p95 [ms]", "max [ms]")
BENCH_PREDICTORS: tuple[str, ...] = ("recorded", "zero", "cv", "gmr")
ORIGIN_MODES: tuple[str, ...] = ("observation_end", "sliding", "sliding_all")


def _horizon_key(horizon: float) -> str:
    return f"{horizon:g}"


def _errors_at_origin(
    predictor: Predictor, scene: UolaScene, origin_row: int, horizon_rows: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Errors of one prediction: per-row mean errors (H,), Mahalanobis^2 (H, 4), NLL (H, 4), latency [s]."""
    times, joints = scene.motion.times, scene.motion.joints
    history_times, history_joints = times[: origin_row + 1], joints[: origin_row + 1]
    query = times[origin_row + 1 : origin_row + 1 + horizon_rows]
    means, covs = predictor.predict(history_times, history_joints, query)
    knots = times[origin_row] + LATENCY_KNOT_PERIOD * np.arange(LATENCY_KNOTS)
    start = time.perf_counter()
    predictor.predict(history_times, history_joints, knots)
    latency = time.perf_counter() - start
    truth = joints[origin_row + 1 : origin_row + 1 + horizon_rows, :N_ARM_JOINTS]
    error = truth - means[:, :N_ARM_JOINTS]
    arm_covs = covs[:, :N_ARM_JOINTS]
    solved = np.linalg.solve(arm_covs, error[..., None])[..., 0]
    mahalanobis = np.sum(error * solved, axis=-1)
    _, log_det = np.linalg.slogdet(arm_covs)
    nll = 0.5 * (mahalanobis + log_det + 3 * np.log(2 * np.pi))
    return np.linalg.norm(error, axis=-1).mean(axis=1), mahalanobis, nll, latency


def _origin_rows(scene: UolaScene, mode: str, stride_rows: int) -> list[int]:
    """Origin rows of a scene for an origin mode (see the module docstring)."""
    first = int(round(scene.observed_until / UOLA_ROW_PERIOD))
    if mode == "observation_end":
        return [first]
    if mode == "sliding_all":
        first = int(round(JUMP_GUARD / UOLA_ROW_PERIOD))
    return list(range(first, len(scene.motion.times) - 1, stride_rows))


def _ground_truth_rows(scene: UolaScene) -> tuple[int, np.ndarray]:
    """Rows of real ground truth (padding removed) and the rows that end a jump (see the module docstring)."""
    arm = scene.motion.joints[:, :N_ARM_JOINTS]
    return recorded_rows(arm), jump_rows(arm)


def _usable_future_rows(row: int, real_rows: int, jumps: np.ndarray, horizon_rows: int) -> int:
    """Future rows of ground truth of an origin (0 when the origin is skipped)."""
    guard_rows = int(round(JUMP_GUARD / UOLA_ROW_PERIOD))
    if np.any((jumps > row - guard_rows) & (jumps <= row)):
        return 0
    later = jumps[jumps > row]
    end = min(real_rows, int(later[0]) if later.size else real_rows)
    return max(0, min(horizon_rows, end - 1 - row))


def _summarise(records: list, horizons: tuple[float, ...]) -> dict:
    """Metrics per horizon from per-origin records (row errors (H,), Mahalanobis^2 (H, 4), NLL (H, 4), scene)."""
    metrics = ("n_origins", "n_scenes", "ade", "fde", "coverage", "coverage_ci", "nll")
    summary: dict = {metric: {} for metric in metrics}
    for horizon in horizons:
        rows = int(round(horizon / UOLA_ROW_PERIOD))
        usable = [record for record in records if len(record[0]) >= rows]
        key = _horizon_key(horizon)
        summary["n_origins"][key] = len(usable)
        summary["n_scenes"][key] = len({record[3] for record in usable})
        if not usable:
            for metric in ("ade", "fde", "coverage", "nll"):
                summary[metric][key] = float("nan")
            summary["coverage_ci"][key] = [float("nan"), float("nan")]
            continue
        summary["ade"][key] = float(np.mean([record[0][:rows].mean() for record in usable]))
        summary["fde"][key] = float(np.mean([record[0][rows - 1] for record in usable]))
        inside = np.concatenate([record[1][rows - 1] <= CHI2_3DOF_95 for record in usable])
        summary["coverage"][key] = float(np.mean(inside))
        summary["coverage_ci"][key] = coverage_interval(int(inside.sum()), inside.size)
        summary["nll"][key] = float(np.mean([record[2][rows - 1] for record in usable]))
    return summary


def coverage_interval(inside: int, total: int, level: float = 0.95) -> list[float]:
    """Clopper-Pearson interval [low, high] of a coverage of ``inside`` out of ``total`` pairs."""
    tail = (1.0 - level) / 2.0
    low = float(beta.ppf(tail, inside, total - inside + 1)) if inside > 0 else 0.0
    high = float(beta.ppf(1.0 - tail, inside + 1, total - inside)) if inside < total else 1.0
    return [low, high]


def run_prediction_bench(
    data_dir: Path,
    out_md: Path | None = None,
    horizons: tuple[float, ...] = (0.25, 0.5, 1.0, 1.25),
    seed: int = 0,
    settings: TrainingSettings | None = None,
    cache_dir: Path | None = None,
    sliding_stride: float = 0.1,
) -> dict:
    """Benchmark the predictors on every uola/dev scene (definitions in the module docstring).

    Args:
        data_dir: The shared data folder.
        out_md: Where to write the markdown table, or None.
        horizons: Horizons [s].
        seed: Training seed of the learned predictors.
        settings: Their training settings (defaults when None).
        cache_dir: Model cache folder (default cache when None).
        sliding_stride: Time between sliding origins [s].

    Returns:
        ``{"scenes": [...], "latency_ms": {predictor: {...}}, "observation_end": {predictor: summary},
        "sliding": {...}, "sliding_all": {...}}`` where a summary maps each metric to ``{horizon: value}``.
    """
    scenes = [load_uola_scene(data_dir, scene) for scene in uola_dev_scenes(data_dir)]
    learned = {kind: cached_predictor(kind, data_dir, seed, settings, cache_dir) for kind in ("zero", "cv", "gmr")}
    horizon_rows = int(round(max(horizons) / UOLA_ROW_PERIOD))
    stride_rows = max(1, int(round(sliding_stride / UOLA_ROW_PERIOD)))
    result: dict = {
        "scenes": [scene.scene for scene in scenes],
        "command": command_line(),
        "data_dir": str(Path(data_dir).resolve()),
        "latency_ms": {},
    }
    latencies: dict[str, list[float]] = {kind: [] for kind in BENCH_PREDICTORS}
    for mode in ORIGIN_MODES:
        result[mode] = {}
        for kind in BENCH_PREDICTORS:
            if kind == "recorded" and mode != "observation_end":
                continue
            records = []
            for scene in bar(scenes, f"bench predict: {kind}, {mode.replace('_', ' ')}", unit="scene"):
                if kind == "recorded" and scene.prediction is None:
                    continue
                predictor = RecordedPredictor(scene.prediction) if kind == "recorded" else learned[kind]
                real_rows, jumps = _ground_truth_rows(scene)
                for row in _origin_rows(scene, mode, stride_rows):
                    available = _usable_future_rows(row, real_rows, jumps, horizon_rows)
                    if available < 1:
                        continue
                    *errors, latency = _errors_at_origin(predictor, scene, row, available)
                    records.append((*errors, scene.scene))
                    latencies[kind].append(latency)
            result[mode][kind] = _summarise(records, horizons)
    for kind, values in latencies.items():
        milliseconds = np.asarray(values) * 1e3
        result["latency_ms"][kind] = {
            "median": float(np.median(milliseconds)),
            "p95": float(np.percentile(milliseconds, 95)),
            "max": float(np.max(milliseconds)),
            "mean": float(np.mean(milliseconds)),
            "calls": len(values),
        }
    if out_md is not None:
        Path(out_md).parent.mkdir(parents=True, exist_ok=True)  # a study creates its output folder
        atomic_write(Path(out_md), format_markdown(result, horizons))
    return result


def format_markdown(result: dict, horizons: tuple[float, ...]) -> str:
    """The benchmark as markdown tables (one per origin kind, plus latency)."""
    lines = [
        f"Made by `{result.get('command', command_line())}` ({len(result['scenes'])} uola/dev scenes; data folder "
        f"{result.get('data_dir')}; casadi_hri {version()}; {machine_description()}). Definitions: "
        "`casadi_hri/prediction_bench.py`. Errors over the 4 right-arm joints; coverage of the 95% ellipsoid "
        f"(chi-square 3 dof, {CHI2_3DOF_95}); n = origins whose ground truth reaches the horizon, scenes = the scenes "
        "they come from. Ground truth "
        f"ends at trailing padding (frozen scenes have none) and before mocap jumps > {MOCAP_JUMP} m/row; origins "
        f"with a jump in the {JUMP_GUARD} s before them are skipped. Models trained on uola/train only.",
        "",
    ]
    titles = {
        "observation_end": "Origin at the observation end (one per scene, t0 = 0.99 s)",
        "sliding": "Sliding origins (every 0.1 s from the observation end on, in every scene)",
        "sliding_all": f"Sliding origins over the whole recording (every 0.1 s from {JUMP_GUARD} s on)",
    }
    for mode in ORIGIN_MODES:
        rows = [
            [
                kind,
                key,
                summary["n_origins"][key],
                summary["n_scenes"][key],
                f"{summary['ade'][key]:.4f}",
                f"{summary['fde'][key]:.4f}",
                f"{summary['coverage'][key]:.3f}",
                f"{summary['coverage_ci'][key][0]:.2f}–{summary['coverage_ci'][key][1]:.2f}",
                f"{summary['nll'][key]:.2f}",
            ]
            for kind, summary in result[mode].items()
            for key in map(_horizon_key, horizons)
        ]
        lines += [f"### {titles[mode]}", "", *pipe_table(ACCURACY_HEADER, rows), ""]
    latency = [
        [kind, f"{stats['median']:.3f}", f"{stats['p95']:.3f}", f"{stats['max']:.3f}"]
        for kind, stats in result["latency_ms"].items()
    ]
    lines += ["### Latency per predict call (6 query times)", "", *pipe_table(LATENCY_HEADER, latency)]
    return "\n".join(lines) + "\n"
