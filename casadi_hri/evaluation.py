"""Evaluation: NMPC, full-horizon and nominal side by side, the paper's Table I and the UOLA dev comparison.

Every method runs in one process on one machine, and is scored by :func:`casadi_hri.metrics.evaluate` as
../shared/PROTOCOL.md defines it: knots give Leg, Leg-goal and Nom; the knot span refined to 100 Hz (q and the
human interpolated linearly) gives Dst and Vis against the scene's ground truth (the stored means on the paper
scenes, the recording on the UOLA scenes, held at its last frame once the recording ends).

Our choices, stated in the outputs as well:

- **The paper's joint clamp as limits.** The original simulator clamped joints ``iiwa_joint_2/4/6`` to ±2.0594885
  rad and Nom's nominal starts from the start clamped that way (see :mod:`casadi_hri.metrics`). Every method
  here plans within those limits from that start (:func:`with_paper_limits`), so the metric's clamp changes
  nothing and the Nominal's Nom is exactly 0.
- **Latency** is the NMPC's per-replan latency (parameter packing, warm start and solve), measured with the
  compiled solver when :mod:`casadi_hri.codegen` is available, else with the interpreted one; the outputs say
  which. The full-horizon latency is its single planning call. The Nominal makes no planning call.
- **UOLA scenes** whose ground truth ends less than :data:`MIN_FUTURE_TRUTH` after the observation are skipped,
  with the reason written in the output.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca
import numpy as np

from casadi_hri.baselines import full_horizon, full_horizon_scenario, nominal, nominal_line
from casadi_hri.calibration import Calibration, calibrate
from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.human import joint_index, load_uola_scene, uola_dev_scenes
from casadi_hri.kinematics import forward_kinematics
from casadi_hri.metrics import (
    PAPER_CLAMP_LIMIT,
    PAPER_CLAMPED_JOINTS,
    SEPARATION_THRESHOLD,
    Metrics,
    clamp_paper_joints,
    evaluate,
    evaluation_frames,
    latency_stats,
    read_paper_latencies,
    read_paper_metrics,
    separation,
    summarize,
)
from casadi_hri.problem import Problem
from casadi_hri.result import RunResult
from casadi_hri.robot import Robot
from casadi_hri.scenario import PAPER_SCENES, Scenario, load_scenario, run_scenario, with_weights
from casadi_hri.solver import SolverOptions, WindowSolver

NMPC, FULL_HORIZON, NOMINAL = "NMPC", "Full-horizon", "Nominal"
METHODS: tuple[str, ...] = (NMPC, FULL_HORIZON, NOMINAL)
PAPER_WEIGHTS, CALIBRATED = "paper weights", "calibrated"  # the weight sets of the paper table
PLANNERS: tuple[str, ...] = (NMPC, FULL_HORIZON)


def weighted(method: str, label: str) -> str:
    """The column name of a planner run with a named weight set, e.g. "NMPC (calibrated)"."""
    return f"{method} ({label})"


PAPER_METHODS: tuple[str, ...] = (
    *(weighted(method, label) for method in PLANNERS for label in (PAPER_WEIGHTS, CALIBRATED)),
    NOMINAL,
)
PAPER_NMPC, PAPER_COMOTO = "Paper NMPC (quoted)", "Paper CoMOTO (quoted)"
PAPER_COLUMNS: dict[str, str] = {PAPER_NMPC: "Julia NMPC", PAPER_COMOTO: "CoMOTO"}  # -> read_paper_metrics keys
METRIC_ROWS: dict[str, str] = {"Dst": "dst", "Vis": "vis", "Leg": "leg", "Leg-goal": "leg_goal", "Nom": "nom"}
LAT_MEDIAN, LAT_MEAN = "Lat median [ms]", "Lat mean [ms]"
LATENCY_ROWS: dict[str, str] = {LAT_MEDIAN: "median", LAT_MEAN: "mean"}
ROWS: tuple[str, ...] = (*METRIC_ROWS, *LATENCY_ROWS)
LOWER_IS_BETTER = frozenset({"Nom", LAT_MEDIAN, LAT_MEAN})
ROW_FORMAT: dict[str, str] = {
    "Dst": ".3f",
    "Vis": ".3f",
    "Leg": ".4f",
    "Leg-goal": ".4f",
    "Nom": ".3f",
    LAT_MEDIAN: ".2f",
    LAT_MEAN: ".2f",
}
MISSING = "–"
COMPILED, INTERPRETED = "compiled", "interpreted"
PAPER_LATENCY_MS = 318.25  # [ms] the mean of paper-latencies-ms.txt, the paper's "318 ms"
MIN_FUTURE_TRUTH = 0.25  # [s] of ground truth after the observation that a UOLA scene needs (one knot)
UOLA_DEV = "uola-dev"
SCENE_SETS: tuple[str, ...] = (UOLA_DEV,)
PALM_JOINT = "right_palm"
SCHEMA = "casadi_hri.eval/1"
PAPER_COMMAND = "casadi-hri eval --paper --data-dir ../shared/data"
UOLA_COMMAND = "casadi-hri eval --scenes uola-dev --predictor {predictor} --data-dir ../shared/data --jobs {jobs}"
METHOD_COLORS: dict[str, str] = {
    NMPC: "tab:blue",
    FULL_HORIZON: "tab:orange",
    NOMINAL: "tab:gray",
    weighted(NMPC, PAPER_WEIGHTS): "tab:purple",
    weighted(NMPC, CALIBRATED): "tab:blue",
    weighted(FULL_HORIZON, PAPER_WEIGHTS): "tab:red",
    weighted(FULL_HORIZON, CALIBRATED): "tab:orange",
}

Cell = tuple[float, float] | None  # (mean, population std), or None when the method has no such value
Table = dict[str, dict[str, Cell]]  # row -> column -> cell


# --- set-up ------------------------------------------------------------------------------------------------------
def with_paper_limits(scenario: Scenario) -> Scenario:
    """The scenario with the paper's clamp of joints 2, 4, 6 as position limits and the start clamped the same way.

    A robot without the joints of :data:`PAPER_CLAMPED_JOINTS` is returned unchanged.

    Args:
        scenario: The scenario.

    Returns:
        A copy whose robot limits on those joints are within ±:data:`PAPER_CLAMP_LIMIT` [rad] and whose start is
        clamped into them.
    """
    robot = scenario.robot
    if not set(PAPER_CLAMPED_JOINTS) <= set(robot.joint_names):
        return scenario
    clamped = [robot.joint_names.index(name) for name in PAPER_CLAMPED_JOINTS]
    lower, upper = robot.lower.copy(), robot.upper.copy()
    lower[clamped] = np.maximum(lower[clamped], -PAPER_CLAMP_LIMIT)
    upper[clamped] = np.minimum(upper[clamped], PAPER_CLAMP_LIMIT)
    limited: Robot = replace(robot, lower=lower, upper=upper)
    start = clamp_paper_joints(scenario.task.start, robot.joint_names)
    limited.check_within_limits(scenario.task.target, "target")
    return replace(scenario, robot=limited, task=replace(scenario.task, start=start))


class SolverCache:
    """Ready solvers by problem structure: compiled through :mod:`casadi_hri.codegen` when it is available.

    Args:
        options: Solver options of every solver built.
        compiled: Use the compiled solver when :mod:`casadi_hri.codegen` is importable; False forces the
            interpreted one.
    """

    def __init__(self, options: SolverOptions, compiled: bool = True) -> None:
        self.options = options
        self.compiled = compiled
        self.modes: set[str] = set()
        self._solvers: dict[str, ca.Function] = {}

    def get(self, scenario: Scenario) -> ca.Function:
        """The solver of the scenario's window problem, built on first use."""
        problem = Problem(scenario.robot, scenario.spec)
        key = problem.structure_key(repr(self.options))
        if key not in self._solvers:
            self._solvers[key] = self._build(problem)
        return self._solvers[key]

    def _build(self, problem: Problem) -> ca.Function:
        if self.compiled:
            try:
                from casadi_hri.codegen import compiled_nlpsol
            except ImportError:
                pass
            else:
                self.modes.add(COMPILED)
                return compiled_nlpsol(problem, self.options)
        self.modes.add(INTERPRETED)
        return WindowSolver(problem, self.options).nlpsol

    @property
    def mode(self) -> str:
        """ "compiled", "interpreted" or both (joined by "+") for the solvers built so far."""
        return "+".join(sorted(self.modes)) or "none"


# --- scoring -----------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class MethodEvaluation:
    """One method on one scene.

    Attributes:
        method: Method name (one of :data:`METHODS`).
        metrics: The PROTOCOL.md metrics.
        latencies: Per planning call [s] (empty for the Nominal).
        statuses: Solver status of each planning call.
        fallbacks: Number of planning calls that fell back (shifted plan or deceleration).
        frame_times: Evaluation frame times [s], shape (F,).
        separation: Robot-human separation at the frames [m], shape (F,).
        ee_knots: EE positions at the knots [m], shape (K, 3).
    """

    method: str
    metrics: Metrics
    latencies: tuple[float, ...]
    statuses: tuple[str, ...]
    fallbacks: int
    frame_times: np.ndarray
    separation: np.ndarray
    ee_knots: np.ndarray


@dataclass(frozen=True, eq=False)
class SceneEvaluation:
    """All methods on one scene.

    Attributes:
        scene: Scenario name.
        methods: By method name.
        palm_times: Times of the palm path [s], shape (F,).
        palm_path: The person's right palm (ground truth) at the evaluation frames [m], shape (F, 3).
        goals: The goal set [m], shape (G, 3); row 0 is the true goal.
    """

    scene: str
    methods: dict[str, MethodEvaluation]
    palm_times: np.ndarray
    palm_path: np.ndarray
    goals: np.ndarray


def _fk_points(fk: ca.Function, q: np.ndarray, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Distance-point origins (F, m, 3) [m] and EE positions (F, 3) [m] of F configurations (F, nq)."""
    points, ee, _ = fk.map(len(q))(q.T)
    points = np.asarray(points).reshape(3, n_points, len(q), order="F").transpose(2, 1, 0)
    return points, np.asarray(ee).T


def evaluate_result(method: str, result: RunResult, scenario: Scenario) -> MethodEvaluation:
    """Score one result against the scenario's ground truth (PROTOCOL.md).

    Args:
        method: Method name, for the record.
        result: The trajectory; its ``human_truth`` is the ground truth.
        scenario: The scenario it was planned for (robot, task and goal set).

    Returns:
        The evaluation.

    Raises:
        DataFileError: If the result carries no ground truth.
    """
    if result.human_truth is None:
        raise DataFileError(f"result of {method} on {result.scenario!r} has no human_truth; expected the truth")
    robot, task = scenario.robot, scenario.task
    fk = forward_kinematics(robot)
    knot_times, q = np.asarray(result.times), np.asarray(result.q)
    truth_times = np.asarray(result.human_truth["times"])
    truth_joints = np.asarray(result.human_truth["joints"])
    frame_times, frame_q, frame_human = evaluation_frames(knot_times, q, truth_times, truth_joints)
    origins, ee_frames = _fk_points(fk, frame_q, len(robot.point_frames))
    _, ee_nominal = _fk_points(fk, nominal_line(task.start, task.target, len(q)), len(robot.point_frames))
    ee_knots = np.asarray(result.ee)
    metrics = evaluate(
        knot_times,
        q,
        ee_knots,
        ee_nominal,
        origins,
        ee_frames,
        frame_human,
        task.object,
        _goals(scenario),
        true_goal=0,
    )
    return MethodEvaluation(
        method=method,
        metrics=metrics,
        latencies=tuple(float(r.latency) for r in result.replans),
        statuses=tuple(r.status for r in result.replans),
        fallbacks=sum(r.fallback != "none" for r in result.replans),
        frame_times=frame_times,
        separation=separation(origins, frame_human),
        ee_knots=ee_knots,
    )


def _goals(scenario: Scenario) -> np.ndarray:
    return np.vstack([scenario.task.legible_goal, np.asarray(scenario.task.other_goals).reshape(-1, 3)])


def evaluate_scene(
    scenario: Scenario, solvers: SolverCache, weight_sets: Mapping[str, Mapping[str, float]] | None = None
) -> SceneEvaluation:
    """Run NMPC, full-horizon and nominal on one scenario (with the paper's limits) and score them.

    Args:
        scenario: The scenario, as loaded.
        solvers: Where the solvers come from (and are kept for the next scene).
        weight_sets: Named weight overrides (e.g. :data:`PAPER_WEIGHTS`: {}, :data:`CALIBRATED`: {...}); each
            runs the NMPC and the full-horizon, named by :func:`weighted`. None: the scenario's weights, methods
            named as :data:`METHODS`.

    Returns:
        The evaluation of the methods.
    """
    scenario = with_paper_limits(scenario)
    variants = (
        {"": scenario}
        if weight_sets is None
        else {f" ({label})": with_weights(scenario, weights) for label, weights in weight_sets.items()}
    )
    results = {}
    for suffix, variant in variants.items():
        whole = full_horizon_scenario(variant)
        results[NMPC + suffix] = run_scenario(variant, solvers.options, solvers.get(variant))
        results[FULL_HORIZON + suffix] = full_horizon(variant, solvers.options, solvers.get(whole))
    results[NOMINAL] = nominal(scenario)
    methods = {method: evaluate_result(method, result, scenario) for method, result in results.items()}
    truth = scenario.human.truth
    frame_times = methods[NOMINAL].frame_times
    palm = truth.joints[:, joint_index(PALM_JOINT)]
    palm_path = np.stack([np.interp(frame_times, truth.times, palm[:, axis]) for axis in range(3)], axis=1)
    return SceneEvaluation(
        scene=scenario.name,
        methods=methods,
        palm_times=frame_times,
        palm_path=palm_path,
        goals=_goals(scenario),
    )


# --- tables ------------------------------------------------------------------------------------------------------
def scene_value(evaluation: MethodEvaluation, row: str) -> float | None:
    """The value of table row ``row`` for one method on one scene (None: a latency of the Nominal)."""
    if row in METRIC_ROWS:
        return getattr(evaluation.metrics, METRIC_ROWS[row])
    if row not in LATENCY_ROWS:
        raise ConfigError(f"unknown table row {row!r}; expected one of {list(ROWS)}")
    if not evaluation.latencies:
        return None
    return latency_stats(evaluation.latencies)[LATENCY_ROWS[row]]


def summary_table(scenes: Sequence[SceneEvaluation], methods: Sequence[str] = METHODS) -> Table:
    """Mean and population std over the scenes of each row, for each of our methods (columns ``methods``).

    Raises:
        ConfigError: If there are no scenes.
    """
    if not scenes:
        raise ConfigError("no scenes to summarise; expected at least one evaluated scene")
    table: Table = {}
    for row in ROWS:
        table[row] = {}
        for method in methods:
            values = [scene_value(scene.methods[method], row) for scene in scenes]
            table[row][method] = None if None in values else summarize(values)
    return table


def paper_columns(data_dir: Path) -> Table:
    """The paper's Table I columns, quoted from ``comoto-paper/paper-metrics.txt`` and ``paper-latencies-ms.txt``.

    The NMPC's per-scenario latencies go in the latency-mean row (their mean is the paper's 318 ms); the file
    does not say whether each is a mean or a median, so the median row stays empty, as do Leg-goal (not in the
    paper) and CoMOTO's latency (its file line states no unit).
    """
    folder = Path(data_dir) / "comoto-paper"
    quoted = read_paper_metrics(folder / "paper-metrics.txt")
    latencies = read_paper_latencies(folder / "paper-latencies-ms.txt")
    table: Table = {row: dict.fromkeys(PAPER_COLUMNS) for row in ROWS}
    for column, source in PAPER_COLUMNS.items():
        for row, value in quoted[source].items():
            table[row][column] = value
    table[LAT_MEAN][PAPER_NMPC] = summarize(list(latencies.values()))
    return table


def format_cell(row: str, cell: Cell) -> str:
    """``mean (std)`` with the row's precision, or :data:`MISSING`."""
    if cell is None:
        return MISSING
    spec = ROW_FORMAT[row]
    return f"{cell[0]:{spec}} ({cell[1]:{spec}})"


def markdown_table(table: Table, columns: Sequence[str]) -> str:
    """A markdown table with one row per :data:`ROWS` entry present in ``table`` and the given columns."""
    lines = ["| metric | " + " | ".join(columns) + " |", "|---|" + "---|" * len(columns)]
    for row in ROWS:
        if row in table:
            arrow = "↓" if row in LOWER_IS_BETTER else "↑"
            cells = [format_cell(row, table[row].get(column)) for column in columns]
            lines.append(f"| {row} {arrow} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def machine_description() -> str:
    """CPU model (from /proc/cpuinfo when readable), logical cores and OS."""
    model = platform.processor() or "unknown CPU"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return f"{model}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}"


def pooled_latency(scenes: Sequence[SceneEvaluation], method: str) -> dict[str, float]:
    """Lat statistics of a method over all its planning calls on all scenes [ms]."""
    return latency_stats([value for scene in scenes for value in scene.methods[method].latencies])


def comparison_notes(table: Table, nmpc: str = NMPC, full: str = FULL_HORIZON) -> list[str]:
    """The NMPC-versus-full-horizon check of the issue (Nom no worse, Dst no lower), stated with numbers.

    Args:
        table: The summary table.
        nmpc: The NMPC's column.
        full: The full-horizon's column.
    """
    nom_nmpc, nom_full = table["Nom"][nmpc][0], table["Nom"][full][0]
    dst_nmpc, dst_full = table["Dst"][nmpc][0], table["Dst"][full][0]
    nom_ok, dst_ok = nom_nmpc <= nom_full, dst_nmpc >= dst_full
    return [
        f"{nmpc} Nom {nom_nmpc:.3f} vs {full} {nom_full:.3f}: "
        + ("no worse." if nom_ok else f"worse by {nom_nmpc - nom_full:.3f}."),
        f"{nmpc} Dst {dst_nmpc:.3f} vs {full} {dst_full:.3f}: "
        + ("no lower." if dst_ok else f"lower by {dst_full - dst_nmpc:.3f}."),
    ]


def _solver_notes(
    scenes: Sequence[SceneEvaluation], mode: str, options: SolverOptions, planners: Sequence[str] = PLANNERS
) -> list[str]:
    calls = [s for scene in scenes for method in planners for s in scene.methods[method].statuses]
    failed = [s for s in calls if s != "Solve_Succeeded"]
    fallbacks = sum(scene.methods[method].fallbacks for scene in scenes for method in planners)
    return [
        f"Solver: {options.backend} ({mode}), max_iter {options.max_iter}, tol {options.tol:g}; one planning "
        "thread (Ipopt with MUMPS, serial).",
        f"Solver calls: {len(calls)}, not converged: {len(failed)} {sorted(set(failed))}; fallbacks: {fallbacks}.",
    ]


def _choices_notes() -> list[str]:
    return [
        "Our choices (PROTOCOL.md): Dst and Vis at 100 Hz frames against the ground truth (paper scenes: the "
        "stored means, row k at k·0.25 s); joints 2, 4, 6 limited to ±2.0594885 rad (the original simulator's "
        "clamp) for every method, start clamped the same way, so the Nominal's Nom is 0; Lat = pack + warm "
        "start + solve, build excluded.",
        "Full-horizon is the CoMOTO-style stand-in (same six terms and weights, whole task in one NLP, whole "
        "prediction known, target as terminal constraint); it is not CoMOTO. Paper columns are quoted, never "
        "re-measured; Leg-goal is not in the paper.",
    ]


def _json_table(table: Table) -> dict:
    return {
        row: {column: None if cell is None else {"mean": cell[0], "std": cell[1]} for column, cell in cells.items()}
        for row, cells in table.items()
    }


def _scenes_json(scenes: Sequence[SceneEvaluation]) -> dict:
    return {
        scene.scene: {
            method: {
                **evaluation.metrics.to_dict(),
                "latency_ms": latency_stats(evaluation.latencies) if evaluation.latencies else None,
                "statuses": list(evaluation.statuses),
                "fallbacks": evaluation.fallbacks,
                "min_separation": float(np.min(evaluation.separation)),
            }
            for method, evaluation in scene.methods.items()
        }
        for scene in scenes
    }


def _write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# --- plots -------------------------------------------------------------------------------------------------------
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, command: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, metadata={"Description": f"Made by: {command}", "Software": "casadi_hri"})
    _pyplot().close(fig)


def plot_spider(table: Table, path: Path, command: str, methods: Sequence[str] = METHODS) -> None:
    """A spider plot of our methods, each axis min-max normalised over them so that outward is better.

    The Nominal makes no planning call; it counts as 0 ms on the latency axis.
    """
    plt = _pyplot()
    axes_rows = [*METRIC_ROWS, LAT_MEDIAN]
    values = np.array([[(table[row][m] or (0.0, 0.0))[0] for row in axes_rows] for m in methods])
    low, high = values.min(axis=0), values.max(axis=0)
    span = np.where(high > low, high - low, 1.0)
    score = (values - low) / span
    flip = np.array([row in LOWER_IS_BETTER for row in axes_rows])
    score[:, flip] = 1.0 - score[:, flip]
    score = np.where(high > low, score, 1.0)
    angles = np.linspace(0.0, 2.0 * np.pi, len(axes_rows), endpoint=False)
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="polar")
    for method, row in zip(methods, score, strict=True):
        radius = 0.1 + 0.9 * row
        ax.plot(np.append(angles, angles[0]), np.append(radius, radius[0]), color=METHOD_COLORS[method], label=method)
        ax.fill(angles, radius, color=METHOD_COLORS[method], alpha=0.1)
    ax.set_xticks(angles, [row.replace(" [ms]", "") for row in axes_rows])
    ax.set_yticks([0.1, 0.55, 1.0], ["worst", "", "best"])
    ax.set_ylim(0.0, 1.05)
    ax.set_title("Paper scenes: outward is better (min-max over our methods;\nNominal latency = 0 ms)", fontsize=9)
    ax.legend(loc="lower right", bbox_to_anchor=(1.15, -0.1), fontsize=8)
    _save(fig, path, command)


def plot_scene(scene: SceneEvaluation, path: Path, command: str) -> None:
    """Separation over time (with the 0.2 m line) and the EE paths from above and from the side, with the palm."""
    plt = _pyplot()
    fig, (sep_ax, top_ax, side_ax) = plt.subplots(1, 3, figsize=(15, 4.5))
    for method, evaluation in scene.methods.items():
        color = METHOD_COLORS[method]
        sep_ax.plot(evaluation.frame_times, evaluation.separation, color=color, label=method)
        for ax, (first, second) in ((top_ax, (0, 1)), (side_ax, (0, 2))):
            path_xy = evaluation.ee_knots[:, [first, second]]
            ax.plot(*path_xy.T, "o-", color=color, markersize=3, label=f"{method} EE")
    sep_ax.axhline(SEPARATION_THRESHOLD, color="red", linestyle="--", label=f"{SEPARATION_THRESHOLD} m")
    sep_ax.set(xlabel="time [s]", ylabel="separation [m]", title=f"{scene.scene}: robot-human separation")
    for ax, (first, second), view in ((top_ax, (0, 1), "from above"), (side_ax, (0, 2), "from the side")):
        ax.plot(*scene.palm_path[:, [first, second]].T, color="tab:green", label="human right palm")
        ax.scatter(*scene.goals[:, [first, second]].T, marker="*", s=120, color="k", label="goal set")
        ax.set(xlabel="xyz"[first] + " [m]", ylabel="xyz"[second] + " [m]", title=f"EE paths {view}")
        ax.set_aspect("equal", adjustable="datalim")
    sep_ax.legend(fontsize=8)
    top_ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path, command)


def plot_boxes(scenes: Sequence[SceneEvaluation], path: Path, command: str, title: str) -> None:
    """Box plots of each metric's distribution over the scenes, one box per method."""
    plt = _pyplot()
    rows = [*METRIC_ROWS, LAT_MEDIAN]
    fig, axes = plt.subplots(1, len(rows), figsize=(3 * len(rows), 4))
    for ax, row in zip(axes, rows, strict=True):
        methods = [m for m in METHODS if all(scene_value(s.methods[m], row) is not None for s in scenes)]
        data = [[scene_value(s.methods[m], row) for s in scenes] for m in methods]
        ax.boxplot(data, tick_labels=methods)
        ax.set_title(row + (" ↓" if row in LOWER_IS_BETTER else " ↑"))
        ax.tick_params(axis="x", labelrotation=30)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path, command)


# --- the paper table ---------------------------------------------------------------------------------------------
def paper_table(
    data_dir: Path,
    out_dir: Path,
    options: SolverOptions | None = None,
    compiled: bool = True,
    scenes: Sequence[int] = PAPER_SCENES,
    command: str = PAPER_COMMAND,
    log: Callable[[str], None] = print,
    calibration: Calibration | None = None,
) -> Table:
    """Run the methods on the paper scenes and write ``paper_table.md/.json``, the spider and scene plots.

    The NMPC and the full-horizon run twice: with the paper's weights and with the calibrated ones
    (:mod:`casadi_hri.calibration`, computed on uola/dev without the paper's recordings); columns
    :data:`PAPER_METHODS`.

    Args:
        data_dir: The shared data folder.
        out_dir: Where the files go (``results/``).
        options: Solver options; default :class:`SolverOptions`.
        compiled: Use the compiled solver when available.
        scenes: Paper scenario numbers.
        command: The command named in the files' headers.
        log: Where progress lines go.
        calibration: The calibrated weights; default: :func:`casadi_hri.calibration.calibrate` on ``data_dir``.

    Returns:
        The table: our five columns and the two quoted paper columns.
    """
    options = options or SolverOptions()
    calibration = calibration or calibrate(data_dir, log=log)
    weight_sets = {PAPER_WEIGHTS: {}, CALIBRATED: calibration.weights}
    solvers = SolverCache(options, compiled)
    evaluations, paper_weights = [], {}
    for number in scenes:
        start = time.perf_counter()
        scenario = load_scenario(f"paper-{number}", data_dir)
        paper_weights = scenario.weights
        evaluations.append(evaluate_scene(scenario, solvers, weight_sets))
        log(f"paper-{number}: done in {time.perf_counter() - start:.1f} s")
    table = summary_table(evaluations, PAPER_METHODS)
    for row, cells in paper_columns(data_dir).items():
        table[row].update(cells)
    out_dir = Path(out_dir)
    machine = machine_description()
    nmpc_columns = [weighted(NMPC, label) for label in weight_sets]
    latencies = {column: pooled_latency(evaluations, column) for column in nmpc_columns}
    planners = [weighted(method, label) for method in PLANNERS for label in weight_sets]
    notes = [
        f"Machine: {machine}.",
        *_solver_notes(evaluations, solvers.mode, options, planners),
    ]
    for column, lat in latencies.items():
        notes += [
            f"{column} latency over all {sum(len(e.methods[column].latencies) for e in evaluations)} replans [ms]: "
            f"median {lat['median']:.2f}, p95 {lat['p95']:.2f}, max {lat['max']:.2f}, mean {lat['mean']:.2f} "
            f"({solvers.mode}).",
            f"The paper's 318 ms (mean of paper-latencies-ms.txt, {PAPER_LATENCY_MS} ms, Julia, another machine) / "
            f"our {column} median {lat['median']:.2f} ms = {PAPER_LATENCY_MS / lat['median']:.1f}x.",
        ]
    for label in weight_sets:
        nmpc, full = weighted(NMPC, label), weighted(FULL_HORIZON, label)
        notes += [*comparison_notes(table, nmpc, full), per_scene_note(evaluations, nmpc, full)]
    notes += [
        "Weights: paper weights "
        + _weights_text(paper_weights)
        + "; calibrated "
        + _weights_text(calibration.weights)
        + " = paper weight × s_t with s_t "
        + _weights_text(calibration.scales)
        + " (results/calibrated_weights.md, "
        f"casadi-hri calibrate: a per-term unit conversion to the authors' cost terms, measured on "
        f"{len(calibration.scenes)} uola/dev scenes; the paper's 4 recordings held out, no paper scenario used).",
        *_choices_notes(),
    ]
    columns = [*PAPER_METHODS, *PAPER_COLUMNS]
    text = "\n".join(
        [
            f"<!-- Made by: {command} (scripts/paper_table.py runs the same). -->",
            "# Paper Table I, remade: scenarios " + ", ".join(str(n) for n in scenes),
            "",
            "Cells: mean (population std) over the scenarios. ↑ higher is better, ↓ lower is better.",
            "",
            markdown_table(table, columns),
            "",
            "## Notes",
            "",
            *[f"- {note}" for note in notes],
            "",
        ]
    )
    _write_text(out_dir / "paper_table.md", text)
    payload = {
        "schema": SCHEMA,
        "command": command,
        "machine": machine,
        "solver": {"mode": solvers.mode, "backend": options.backend, "max_iter": options.max_iter, "tol": options.tol},
        "columns": columns,
        "table": _json_table(table),
        "scenes": _scenes_json(evaluations),
        "weights": {PAPER_WEIGHTS: dict(paper_weights), CALIBRATED: calibration.weights},
        "calibration": calibration.to_dict(),
        "nmpc_latency_ms": latencies,
        "paper_latency_ratio": {column: PAPER_LATENCY_MS / lat["median"] for column, lat in latencies.items()},
        "notes": notes,
    }
    _write_text(out_dir / "paper_table.json", json.dumps(payload, indent=1) + "\n")
    plot_spider(table, out_dir / "paper_spider.png", command, PAPER_METHODS)
    for evaluation in evaluations:
        plot_scene(evaluation, out_dir / f"paper_{evaluation.scene.removeprefix('paper-')}.png", command)
    log(f"wrote {out_dir / 'paper_table.md'}, .json, paper_spider.png and {len(evaluations)} scene plots")
    return table


def per_scene_note(scenes: Sequence[SceneEvaluation], nmpc: str, full: str) -> str:
    """Per scene: how often the NMPC's Nom is no worse and its Dst no lower than the full-horizon's, and where the
    Dst gap is largest (with the numbers)."""
    nom_wins = sum(s.methods[nmpc].metrics.nom <= s.methods[full].metrics.nom for s in scenes)
    dst_wins = sum(s.methods[nmpc].metrics.dst >= s.methods[full].metrics.dst for s in scenes)
    worst = max(scenes, key=lambda s: s.methods[full].metrics.dst - s.methods[nmpc].metrics.dst)
    a, b = worst.methods[nmpc].metrics, worst.methods[full].metrics
    return (
        f"Per scene, {nmpc} vs {full}: Nom no worse in {nom_wins}/{len(scenes)}, Dst no lower in "
        f"{dst_wins}/{len(scenes)}; largest Dst gap on {worst.scene}: Dst {a.dst:.3f} vs {b.dst:.3f}, Nom {a.nom:.3f} "
        f"vs {b.nom:.3f}."
    )


def _weights_text(values: Mapping[str, float]) -> str:
    return "{" + ", ".join(f"{name} {value:.4g}" for name, value in values.items()) + "}"


# --- the UOLA dev scenes -----------------------------------------------------------------------------------------
def uola_dev_selection(data_dir: Path, predictor: str) -> tuple[list[int], dict[int, str]]:
    """The UOLA dev scenes usable for an online run, and the reason each other one is skipped.

    A scene is skipped when its ground truth ends less than :data:`MIN_FUTURE_TRUTH` after the observation, or
    (predictor "recorded") when it has no usable stored prediction.
    """
    usable, skipped = [], {}
    for number in uola_dev_scenes(Path(data_dir)):
        scene = load_uola_scene(Path(data_dir), number)
        future = float(scene.motion.times[-1]) - scene.observed_until
        if future < MIN_FUTURE_TRUTH:
            skipped[number] = (
                f"{len(scene.motion.times)} rows: {future:.2f} s of ground truth after the observation "
                f"(< {MIN_FUTURE_TRUTH} s)"
            )
        elif predictor == "recorded" and scene.prediction is None:
            skipped[number] = f"no usable stored prediction ({scene.prediction_issue})"
        else:
            usable.append(number)
    return usable, skipped


def _uola_scene(number: int, data_dir: Path, predictor: str, options: SolverOptions, compiled: bool):
    """Evaluate one UOLA scene in a worker process (its own solvers); returns (evaluation, solver mode)."""
    solvers = SolverCache(options, compiled)
    evaluation = evaluate_scene(load_scenario(f"uola-{number}", data_dir, predictor=predictor), solvers)
    return evaluation, solvers.mode


def _progress(done: int, total: int, start: float) -> str:
    elapsed = time.perf_counter() - start
    left = elapsed / done * (total - done)
    bar = "#" * round(20 * done / total)
    return f"[{bar:<20}] {done}/{total} scenes, elapsed {elapsed:.0f} s, about {left:.0f} s left"


def uola_dev(
    data_dir: Path,
    out_dir: Path,
    predictor: str = "gmr",
    jobs: int = 1,
    options: SolverOptions | None = None,
    compiled: bool = True,
    scenes: Sequence[int] | None = None,
    log: Callable[[str], None] = print,
) -> Table:
    """Run the three methods online on the UOLA dev scenes; write ``uola_dev.md/.json`` and ``uola_dev.png``.

    Args:
        data_dir: The shared data folder.
        out_dir: Where the files go (``results/``).
        predictor: Predictor kind of the NMPC and of the full-horizon's one prediction ("gmr", "cv", "recorded").
        jobs: Scenes evaluated in parallel processes.
        options: Solver options; default :class:`SolverOptions`.
        compiled: Use the compiled solver when available.
        scenes: Scene numbers to run (default: every usable dev scene).
        log: Where progress lines go.

    Returns:
        The table of our three methods.

    Raises:
        ConfigError: If ``jobs`` < 1 or a requested scene is not usable.
    """
    if not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"jobs = {jobs!r}; expected an integer >= 1")
    options = options or SolverOptions()
    usable, skipped = uola_dev_selection(data_dir, predictor)
    if scenes is not None:
        bad = sorted(set(scenes) - set(usable))
        if bad:
            raise ConfigError(f"UOLA dev scenes {bad} are not usable; usable: {usable}; skipped: {skipped}")
        usable = list(scenes)
    if not usable:
        raise ConfigError(f"no usable UOLA dev scene in {data_dir}; skipped: {skipped}")
    if predictor != "recorded":  # train (or load) the model once, before any worker needs it
        load_scenario(f"uola-{usable[0]}", data_dir, predictor=predictor)
    start = time.perf_counter()
    evaluations: dict[int, SceneEvaluation] = {}
    modes: set[str] = set()
    if jobs == 1:
        solvers = SolverCache(options, compiled)
        for number in usable:
            scenario = load_scenario(f"uola-{number}", data_dir, predictor=predictor)
            evaluations[number] = evaluate_scene(scenario, solvers)
            log(_progress(len(evaluations), len(usable), start))
        modes |= solvers.modes
    else:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
            futures = {
                pool.submit(_uola_scene, number, Path(data_dir), predictor, options, compiled): number
                for number in usable
            }
            for future in as_completed(futures):
                evaluations[futures[future]], mode = future.result()
                modes |= set(mode.split("+"))
                log(_progress(len(evaluations), len(usable), start))
    ordered = [evaluations[number] for number in usable]
    table = summary_table(ordered)
    command = UOLA_COMMAND.format(predictor=predictor, jobs=jobs)
    _write_uola(ordered, table, skipped, predictor, "+".join(sorted(modes)), options, Path(out_dir), command)
    log(f"wrote {Path(out_dir) / 'uola_dev.md'}, .json and uola_dev.png ({time.perf_counter() - start:.0f} s)")
    return table


def _write_uola(
    scenes: Sequence[SceneEvaluation],
    table: Table,
    skipped: Mapping[int, str],
    predictor: str,
    mode: str,
    options: SolverOptions,
    out_dir: Path,
    command: str,
) -> None:
    machine = machine_description()
    lat = pooled_latency(scenes, NMPC)
    nom_wins = sum(s.methods[NMPC].metrics.nom <= s.methods[FULL_HORIZON].metrics.nom for s in scenes)
    dst_wins = sum(s.methods[NMPC].metrics.dst >= s.methods[FULL_HORIZON].metrics.dst for s in scenes)
    notes = [
        f"Machine: {machine}.",
        *_solver_notes(scenes, mode, options),
        f"NMPC latency over all replans [ms]: median {lat['median']:.2f}, p95 {lat['p95']:.2f}, max "
        f"{lat['max']:.2f}, mean {lat['mean']:.2f} ({mode}).",
        *comparison_notes(table),
        f"Per scene: NMPC Nom <= Full-horizon Nom in {nom_wins}/{len(scenes)} scenes, NMPC Dst >= Full-horizon "
        f"Dst in {dst_wins}/{len(scenes)}.",
        f"Online: predictor {predictor!r} for the NMPC at every replan; the Full-horizon gets one {predictor!r} "
        "prediction of the whole task from the observation (the first 100 rows, 1 s). Evaluation against the "
        "recorded ground truth, held at its last frame after the recording ends.",
        *_choices_notes(),
    ]
    skipped_lines = [f"- uola-{number}: {reason}" for number, reason in skipped.items()] or ["- none"]
    text = "\n".join(
        [
            f"<!-- Made by: {command} (scripts/uola_dev.py runs the same). -->",
            f"# UOLA dev scenes, online ({predictor} predictor): {len(scenes)} scenes",
            "",
            "Cells: mean (population std) over the scenes. ↑ higher is better, ↓ lower is better.",
            "",
            markdown_table(table, METHODS),
            "",
            "Scenes: " + ", ".join(scene.scene for scene in scenes) + ".",
            "",
            "## Skipped scenes",
            "",
            *skipped_lines,
            "",
            "## Notes",
            "",
            *[f"- {note}" for note in notes],
            "",
        ]
    )
    _write_text(out_dir / "uola_dev.md", text)
    payload = {
        "schema": SCHEMA,
        "command": command,
        "machine": machine,
        "predictor": predictor,
        "solver": {"mode": mode, "backend": options.backend, "max_iter": options.max_iter, "tol": options.tol},
        "columns": list(METHODS),
        "table": _json_table(table),
        "scenes": _scenes_json(scenes),
        "skipped": {str(number): reason for number, reason in skipped.items()},
        "nmpc_latency_ms": lat,
        "notes": notes,
    }
    _write_text(out_dir / "uola_dev.json", json.dumps(payload, indent=1) + "\n")
    title = f"UOLA dev, {len(scenes)} scenes, online {predictor} predictor ({command})"
    plot_boxes(scenes, out_dir / "uola_dev.png", command, title)
