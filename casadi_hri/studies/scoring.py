"""Scoring: each method on each scene against the ground truth (PROTOCOL.md), the summary table, and why a cell of
it is missing ("–": :func:`missing_notes`, the footnotes under the eval pages' tables)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from casadi_hri.core.kinematics import forward_kinematics, positions
from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.human.motion import joint_index
from casadi_hri.metrics.continuous import ContinuousMetrics, continuous_metrics, summarize
from casadi_hri.metrics.paper import (
    Metrics,
    evaluate,
    evaluation_frames,
    latency_stats,
    nominal_drift,
    separation,
    visibility_angle,
)
from casadi_hri.metrics.paper_files import read_paper_latencies, read_paper_metrics
from casadi_hri.planner.outcome import Outcome
from casadi_hri.sim.result import RunResult
from casadi_hri.sim.scenario import Scenario
from casadi_hri.studies.baselines import nominal_line
from casadi_hri.studies.variants import METHODS
from casadi_hri.tables import footnotes

PAPER_NMPC, PAPER_COMOTO = "Paper NMPC (quoted)", "Paper CoMOTO (quoted)"
PAPER_COLUMNS: dict[str, str] = {PAPER_NMPC: "Julia NMPC", PAPER_COMOTO: "CoMOTO"}  # -> read_paper_metrics keys
METRIC_ROWS: dict[str, str] = {"Dst": "dst", "Vis": "vis", "Leg": "leg", "Leg-goal": "leg_goal", "Nom": "nom"}
INTRUSION, GAZE_MEAN, TASK_TIME = "Intrusion [m·s]", "Gaze mean [rad]", "Task time [s]"
CONTINUOUS_ROWS: dict[str, str] = {  # row -> ContinuousMetrics field
    "Sep min [m]": "sep_min",
    "Sep mean [m]": "sep_mean",
    "Sep p5 [m]": "sep_p5",
    INTRUSION: "intrusion",
    GAZE_MEAN: "gaze_mean",
    "Gaze p90 [rad]": "gaze_p90",
    "Gaze within 30°": "gaze_within_30",
    "Gaze within 60°": "gaze_within_60",
    TASK_TIME: "task_time",
}
LAT_MEDIAN, LAT_MEAN = "Lat median [ms]", "Lat mean [ms]"
LATENCY_ROWS: dict[str, str] = {LAT_MEDIAN: "median", LAT_MEAN: "mean"}
ROWS: tuple[str, ...] = (*METRIC_ROWS, *CONTINUOUS_ROWS, *LATENCY_ROWS)
LOWER_IS_BETTER = frozenset({"Nom", INTRUSION, GAZE_MEAN, "Gaze p90 [rad]", TASK_TIME, LAT_MEDIAN, LAT_MEAN})
DISCRIMINATES = 1e-6  # a row whose methods differ by no more than this on every scene tells them apart nowhere
ROW_FORMAT: dict[str, str] = {
    "Dst": ".3f",
    "Vis": ".3f",
    "Leg": ".4f",
    "Leg-goal": ".4f",
    "Nom": ".3f",
    **dict.fromkeys(CONTINUOUS_ROWS, ".3f"),
    INTRUSION: ".4f",
    LAT_MEDIAN: ".2f",
    LAT_MEAN: ".2f",
}
PALM_JOINT = "right_palm"
SMOOTHNESS = "smoothness"  # the cost term of the last-window diagnostic


Cell = tuple[float, float] | None  # (mean, population std), or None when the method has no such value
Table = dict[str, dict[str, Cell]]  # row -> column -> cell


@dataclass(frozen=True, eq=False)
class MethodEvaluation:
    """One method on one scene.

    Attributes:
        method: Method name (one of :data:`METHODS`).
        metrics: The PROTOCOL.md metrics of the paper.
        continuous: The PROTOCOL.md metrics beyond the paper's.
        latencies: Per planning call [s] (empty for the Nominal).
        statuses: Solver status of each planning call.
        fallbacks: Number of planning calls that fell back (shifted plan or deceleration).
        frame_times: Evaluation frame times [s], shape (F,).
        separation: Robot-human separation at the frames [m], shape (F,).
        ee_knots: EE positions at the knots [m], shape (K, 3).
        knot_times: Knot times [s], shape (K,).
        joint_drift: ‖q − q_nom‖ at the knots [rad], shape (K,), q_nom the task's nominal joint line.
        null_drift: The part of ``q − q_nom`` in the null space of the EE position Jacobian at q_nom [rad],
            shape (K,) (linearised: a joint offset there leaves the EE where it is).
        ee_drift: ‖EE(q) − EE(q_nom)‖ at the knots [m], shape (K,); its sum is Nom.
        smoothness: Weighted smoothness cost w·‖u‖² of each executed control [-], shape (K − 1,).
        window_knots: First knot of each planning call.
        window_smoothness: Weighted smoothness cost of each planning call's plan [-] (its cost breakdown).
        unconverged: Status of each planning call whose plan was not a success (``PlanResult.success``: the loop fell
            back); fatrop's return codes are named as Ipopt's (solver.WindowSolver._status).
    """

    @property
    def truncated(self) -> int:
        """Planning calls whose solved plan the safety filter cut short (status ``truncated: ...``)."""
        return sum(status.startswith(f"{Outcome.TRUNCATED.value}:") for status in self.statuses)

    method: str
    metrics: Metrics
    continuous: ContinuousMetrics
    latencies: tuple[float, ...]
    statuses: tuple[str, ...]
    fallbacks: int
    frame_times: np.ndarray
    separation: np.ndarray
    ee_knots: np.ndarray
    knot_times: np.ndarray
    joint_drift: np.ndarray
    null_drift: np.ndarray
    ee_drift: np.ndarray
    smoothness: np.ndarray
    window_knots: tuple[int, ...]
    window_smoothness: tuple[float, ...]
    unconverged: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class SceneEvaluation:
    """All methods on one scene.

    Attributes:
        scene: Scenario name.
        methods: By method name.
        palm_times: Times of the palm path [s], shape (F,).
        palm_path: The person's right palm (ground truth) at the evaluation frames [m], shape (F, 3).
        goals: The goal set [m], shape (G, 3); row 0 is the true goal.
        monitored: The columns under the speed-and-separation monitor, run until the goal
            (:func:`casadi_hri.studies.monitored.monitored_scene`): {column: metrics}, or None when not run.
    """

    scene: str
    methods: dict[str, MethodEvaluation]
    palm_times: np.ndarray
    palm_path: np.ndarray
    goals: np.ndarray
    monitored: dict | None = None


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
    knot_times, q = result.times, result.q
    truth_times, truth_joints = result.human_truth["times"], result.human_truth["joints"]
    frame_times, frame_q, frame_human = evaluation_frames(knot_times, q, truth_times, truth_joints)
    origins, ee_frames = positions(fk, frame_q)
    q_nominal = nominal_line(task.start, task.target, len(q))
    _, ee_nominal = positions(fk, q_nominal)
    ee_knots = result.ee
    weight = float(result.settings.get("weights", scenario.weights).get(SMOOTHNESS, 0.0))
    u = result.u
    frame_separation = separation(origins, frame_human)
    gaze = visibility_angle(ee_frames, frame_human[:, joint_index("head")], task.object)
    goal = np.asarray(fk(task.target)[1]).ravel()
    metrics = evaluate(
        knot_times,
        q,
        ee_knots,
        ee_nominal,
        origins,
        ee_frames,
        frame_human,
        task.object,
        goal_set(scenario),
        true_goal=0,
    )
    return MethodEvaluation(
        method=method,
        metrics=metrics,
        continuous=continuous_metrics(
            frame_times, frame_separation, gaze, ee_frames, goal, scenario.sim.goal_tolerance
        ),
        latencies=tuple(float(r.latency) for r in result.replans),
        statuses=tuple(r.status for r in result.replans),
        fallbacks=sum(r.fallback != "none" for r in result.replans),
        unconverged=tuple(r.status for r in result.replans if r.fallback != "none"),
        frame_times=frame_times,
        separation=frame_separation,
        ee_knots=ee_knots,
        knot_times=knot_times,
        joint_drift=np.linalg.norm(q - q_nominal, axis=1),
        null_drift=_null_space_drift(fk, q_nominal, q - q_nominal),
        ee_drift=nominal_drift(ee_knots, ee_nominal),
        smoothness=weight * np.sum(u**2, axis=1),
        window_knots=tuple(r.knot for r in result.replans),
        window_smoothness=tuple(float(r.cost.get(SMOOTHNESS, np.nan)) for r in result.replans),
    )


def _null_space_drift(fk: ca.Function, q_nominal: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """‖(I − J⁺J) Δq‖ per knot [rad]: the joint offsets Δq (K, nq) projected on the null space of the EE position
    Jacobian J at the nominal configurations q_nominal (K, nq)."""
    q_sym = ca.SX.sym("q", q_nominal.shape[1])
    jacobian = ca.Function("ee_jacobian", [q_sym], [ca.jacobian(fk(q_sym)[1], q_sym)])
    drift = np.empty(len(q_nominal))
    for k, (q_k, dq) in enumerate(zip(q_nominal, offset, strict=True)):
        jac = np.asarray(jacobian(q_k))
        drift[k] = np.linalg.norm(dq - np.linalg.pinv(jac) @ (jac @ dq))
    return drift


def goal_set(scenario: Scenario) -> np.ndarray:
    return np.vstack([scenario.task.legible_goal, np.asarray(scenario.task.other_goals).reshape(-1, 3)])


def scene_value(evaluation: MethodEvaluation, row: str) -> float | None:
    """The value of table row ``row`` for one method on one scene (None: a latency of the Nominal, or a task time
    never reached)."""
    if row in METRIC_ROWS:
        return getattr(evaluation.metrics, METRIC_ROWS[row])
    if row in CONTINUOUS_ROWS:
        value = getattr(evaluation.continuous, CONTINUOUS_ROWS[row])
        return value if np.isfinite(value) else None  # a task time never reached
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


def pooled_latency(scenes: Sequence[SceneEvaluation], method: str) -> dict[str, float]:
    """Lat statistics of a method over all its planning calls on all scenes [ms]."""
    return latency_stats([value for scene in scenes for value in scene.methods[method].latencies])


def discriminating_rows(scenes: Sequence[SceneEvaluation], methods: Sequence[str]) -> list[str]:
    """The metric rows (paper and continuous) that tell the methods apart: on at least one scene, two methods
    differ by more than :data:`DISCRIMINATES` (e.g. Vis, 1.000 for every method, is left out)."""
    rows = []
    for row in (*METRIC_ROWS, *CONTINUOUS_ROWS):
        spreads = []
        for scene in scenes:
            values = [scene_value(scene.methods[m], row) for m in methods]
            finite = [v for v in values if v is not None]
            spreads.append(max(finite) - min(finite) if finite else 0.0)
        if max(spreads, default=0.0) > DISCRIMINATES:
            rows.append(row)
    return rows


NOT_QUOTED = "not in the paper's Table I (comoto-paper/paper-metrics.txt; quoted, never re-measured)"
NO_UNIT = "the execution times of paper-metrics.txt name neither method nor unit, so they are not quoted"
MEAN_OR_MEDIAN = "paper-latencies-ms.txt does not say whether its per-scenario values are means or medians"
NO_PLANNING = "no planning call (a fixed joint line: no latency)"


def _reason(row: str, column: str, scenes: Sequence[SceneEvaluation]) -> str:
    """Why ``table[row][column]`` is missing."""
    if column in PAPER_COLUMNS:
        if row in LATENCY_ROWS:
            return MEAN_OR_MEDIAN if (row, column) == (LAT_MEDIAN, PAPER_NMPC) else NO_UNIT
        return NOT_QUOTED
    if row in LATENCY_ROWS and all(not scene.methods[column].latencies for scene in scenes):
        return NO_PLANNING
    names = ", ".join(scene.scene for scene in scenes if scene_value(scene.methods[column], row) is None)
    if row == TASK_TIME:
        return f"the goal was not held within the tolerance on {names}; a mean over the scenes needs every scene"
    return f"no value on {names}; a mean over the scenes needs every scene"


def missing_notes(table: Table, columns: Sequence[str], scenes: Sequence[SceneEvaluation]) -> list[str]:
    """The footnote lines (:func:`casadi_hri.tables.footnotes`) of the missing cells of ``table`` in ``columns``:
    one line per reason, naming the cells ("Task time [s] in Full-horizon (calibrated)") and, for a method's own
    missing value, the scenes that lack it."""
    missing: dict[str, dict[str, list[str]]] = {}  # reason -> column -> rows
    for row in ROWS:
        for column in columns:
            if row in table and table[row].get(column) is None:
                missing.setdefault(_reason(row, column, scenes), {}).setdefault(column, []).append(row)
    cells: dict[str, list[str]] = {}
    for reason, by_column in missing.items():
        columns: dict[tuple[str, ...], list[str]] = {}  # the same rows missing in several columns: one group
        for column, rows in by_column.items():
            columns.setdefault(tuple(rows), []).append(column)
        cells[reason] = [f"{', '.join(rows)} in {' and '.join(names)}" for rows, names in columns.items()]
    return footnotes(cells)
