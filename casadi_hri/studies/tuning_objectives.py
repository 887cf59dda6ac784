"""What a tuning trial measures and when one weight set beats another (:mod:`casadi_hri.studies.tuning` runs the
sweep).

- :func:`run_trial`: the NMPC with one weight set on the tuning scenes; the :data:`OBJECTIVES` are means over them.
  Each scene runs twice: the paper protocol's fixed window count without the monitor (the first five objectives, as
  the evaluation scores the NMPC), then until the goal under the speed-and-separation monitor
  (:func:`casadi_hri.studies.monitored.until_goal`, the "NMPC + monitor" column of the monitored comparison), which
  gives the two others:

  - **time lost** [s]: the protective-stop time + the slowed time of the monitored run (the control steps that the
    monitor held or scaled down; a slowed step counts whole). Not the task-time difference monitored − unmonitored:
    measured on 8 uola/train scenes, the paper weights' NMPC without the monitor takes 4.7–15 s to hold the goal when
    run until it (4.75 s in the fixed-window protocol), and 7 of the 8 monitored runs end at the time limit, so the
    difference mostly measured the unmonitored run's own pace (a set that is slow without the monitor "lost" less)
    and was cut off at the limit; the stop + slowed time is the monitor's doing alone and still ranks runs that all
    end at the limit. What it leaves out (a retreat window, the re-approach) shows as the monitored run's finish
    time, kept per scene as ``monitored_time``.
  - **frames in contact**: control frames (100 Hz) of the monitored run with separation < 0 (PROTOCOL spheres).

  The monitored run is bounded by the scene's time limit (``[planner] time_limit``, 15 s unless set; ``--planner
  time_limit=S`` shortens it) and every solve by its iteration and wall-clock limits.
- :func:`with_planning`: the planning options a sweep passes to every run of a trial (``casadi-hri tune --planner
  NAME=VALUE``: any scalar field of the scene's ``ProblemSpec``, ``PlannerSettings`` or ``SimSettings``, e.g.
  ``separation=true``); the scene's own options otherwise.
- The pick rule: :func:`relative_change`, :func:`beats`, :func:`qualifies`, :func:`choose` (see the tuning module).
- The check of a picked set on held-out scenes: :func:`compare_weight_sets`, :func:`summarize_sets`, :func:`verdict`
  and :func:`comparison_markdown`.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from casadi_hri.core.solver import SolverOptions
from casadi_hri.exceptions import ConfigError
from casadi_hri.metrics.continuous import ContinuousMetrics
from casadi_hri.sim.scenario import Scenario, load_scenario, run_scenario, with_weights
from casadi_hri.storage import tomllib  # the standard library's, or tomli before Python 3.11
from casadi_hri.studies.evaluation import PlannerCache, with_paper_limits
from casadi_hri.studies.monitored import until_goal
from casadi_hri.studies.scoring import evaluate_result
from casadi_hri.studies.variants import NMPC
from casadi_hri.studies.weight_sets import check_weights
from casadi_hri.tables import pipe_table

PAPER_WEIGHTS: dict[str, float] = {
    "distance": 1.5,
    "visibility": 1.5,
    "legibility": 2.0,
    "nominal": 20.0,
    "smoothness": 0.1,
    "goal": 1.5,
}
RANGE_FACTOR = 100.0  # [-] each weight spans [w_paper / 100, w_paper * 100]
WEIGHT_RANGES: dict[str, tuple[float, float]] = {
    term: (weight / RANGE_FACTOR, weight * RANGE_FACTOR) for term, weight in PAPER_WEIGHTS.items()
}
OBJECTIVES: dict[str, str] = {  # name -> "minimize" | "maximize"
    "intrusion": "minimize",
    "gaze_mean": "minimize",
    "leg_goal": "maximize",
    "nom": "minimize",
    "task_time": "minimize",
    "time_lost": "minimize",
    "contact_frames": "minimize",
}
UNITS: dict[str, str] = {
    "intrusion": "m·s",
    "gaze_mean": "rad",
    "leg_goal": "-",
    "nom": "m",
    "task_time": "s",
    "time_lost": "s",
    "contact_frames": "frames",
}
PlanningOptions = tuple[tuple[str, Any], ...]  # (name, value) pairs, hashable (a worker caches its scenes by them)
MIN_BETTER = 3  # of the 7 objectives (3 of the first 5 before the monitored two were added; kept, see choose())
MAX_WORSE = 0.10  # [-] relative


def objective_label(name: str) -> str:
    arrow = "↓" if OBJECTIVES[name] == "minimize" else "↑"
    return f"{name} [{UNITS[name]}] {arrow}"


# --- the planning options of a sweep -------------------------------------------------------------------------------
def _scalar_fields(settings: object) -> set[str]:
    """The fields of a settings dataclass that hold a bool, number, string or None."""
    return {f.name for f in fields(settings) if isinstance(getattr(settings, f.name), bool | int | float | str | None)}


def _same_kind(current: object, value: object) -> bool:
    """Whether ``value`` may replace ``current``: a bool for a bool, an integer for an integer, a number for a
    number or None, a string for a string."""
    if isinstance(current, bool) or isinstance(value, bool):
        return isinstance(current, bool) and isinstance(value, bool)
    if isinstance(current, int):
        return isinstance(value, int)
    if isinstance(current, float) or current is None:
        return isinstance(value, int | float)
    return isinstance(value, str)


def replace_options(settings: tuple, options: PlanningOptions) -> tuple:
    """``settings`` (dataclass instances) with scalar fields replaced by name, each in the first that has it; the
    dataclasses validate the new values.

    Raises:
        ConfigError: If a name is no scalar field of any of them, or a value is of another kind than the field's.
    """
    changes: list[dict[str, Any]] = [{} for _ in settings]
    for name, value in options:
        owner = next((i for i, obj in enumerate(settings) if name in _scalar_fields(obj)), None)
        if owner is None:
            allowed = sorted(set().union(*(_scalar_fields(obj) for obj in settings)))
            raise ConfigError(f"unknown planning option {name!r}; allowed: {allowed}")
        current = getattr(settings[owner], name)
        if not _same_kind(current, value):
            raise ConfigError(f"planning option {name} = {value!r}; expected a value like {current!r}")
        changes[owner][name] = float(value) if isinstance(current, float) else value
    return tuple(replace(obj, **change) for obj, change in zip(settings, changes, strict=True))


def parse_planning_option(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` as (name, value), the value read as a TOML value (``true``, ``11``, ``10.0``, ``"task"``).

    Raises:
        ConfigError: If the text has no ``=``, no name, or a value that is not one TOML bool, number or string.
    """
    name, sep, value = text.partition("=")
    name = name.strip()
    try:
        parsed = tomllib.loads(f"value = {value.strip()}")["value"] if sep and name else None
    except tomllib.TOMLDecodeError:
        parsed = None
    if not isinstance(parsed, bool | int | float | str):
        raise ConfigError(
            f"planning option {text!r}; expected NAME=VALUE with a TOML bool, number or quoted string "
            "(e.g. separation=true, time_limit=10.0)"
        )
    return name, parsed


def with_planning(scenario: Scenario, options: PlanningOptions) -> Scenario:
    """The scenario with the planning options ``options`` ((name, value) pairs) replaced in its ``spec``,
    ``planning`` or ``sim`` (:func:`replace_options`, in that order)."""
    spec, planning, sim = replace_options((scenario.spec, scenario.planning, scenario.sim), options)
    return replace(scenario, spec=spec, planning=planning, sim=sim)


# --- one trial (runs in a worker) ----------------------------------------------------------------------------------
@functools.lru_cache(maxsize=4)
def _scenes(names: tuple[str, ...], data_dir: str, predictor: str, planning: PlanningOptions) -> tuple[Scenario, ...]:
    """The scenes of a worker, loaded once per process (with the paper's limits, as the evaluation plans, and the
    sweep's planning options)."""
    return tuple(
        with_planning(with_paper_limits(load_scenario(name, Path(data_dir), predictor=predictor)), planning)
        for name in names
    )


@functools.lru_cache(maxsize=4)
def _planners(options: SolverOptions) -> PlannerCache:
    """The compiled planners of a worker, built once per process (their solvers from the codegen cache) and given
    each trial's weights."""
    return PlannerCache(options, compiled=True)


def finish_time(metrics: Mapping[str, Any], time_limit: float) -> float:
    """The task time of a run until the goal [s] (``RunResult.metrics``), or ``time_limit`` [s] when it did not
    succeed."""
    return float(metrics["task_time"]) if metrics["success"] else float(time_limit)


def monitored_values(metrics: Mapping[str, Any], time_limit: float) -> dict[str, float]:
    """The monitored objectives of a run until the goal under the monitor, from its metrics (``RunResult.metrics``:
    :func:`casadi_hri.metrics.run.trace_metrics`).

    Returns:
        ``time_lost`` [s] and ``contact_frames`` (module docstring), and as diagnostics the finish time
        ``monitored_time`` [s] (:func:`finish_time`), ``stop_time``, ``slow_time`` [s] and ``violations``.
    """
    return {
        "time_lost": float(metrics["stop_time"] + metrics["slow_time"]),
        "contact_frames": float(metrics["contact_frames"]),
        "monitored_time": finish_time(metrics, time_limit),
        **{key: float(metrics[key]) for key in ("stop_time", "slow_time", "violations")},
    }


def monitor_objectives(scenario: Scenario, planners: PlannerCache) -> dict[str, float]:
    """Run the NMPC on one (weighted) scene until the goal under the monitor: :func:`monitored_values`."""
    run = until_goal(scenario, monitor=True)
    return monitored_values(run_scenario(run, planners.get(run)).metrics, scenario.sim.time_limit)


def scene_objectives(scenario: Scenario, planners: PlannerCache) -> dict[str, float]:
    """Run the NMPC on one (weighted) scene and return its :data:`OBJECTIVES` plus the failed-solve count of the
    fixed-window run and the diagnostics of :func:`monitored_values`."""
    result = run_scenario(scenario, planners.get(scenario))
    evaluation = evaluate_result(NMPC, result, scenario)
    continuous: ContinuousMetrics = evaluation.continuous
    span = float(evaluation.frame_times[-1] - evaluation.frame_times[0])
    return {
        "intrusion": continuous.intrusion,
        "gaze_mean": continuous.gaze_mean,
        "leg_goal": evaluation.metrics.leg_goal,
        "nom": evaluation.metrics.nom,
        "task_time": continuous.task_time if math.isfinite(continuous.task_time) else span,
        "unsolved": float(sum(status != "Solve_Succeeded" for status in evaluation.statuses)),
        **monitor_objectives(scenario, planners),
    }


def run_trial(
    weights: Mapping[str, float],
    scenes: tuple[str, ...],
    data_dir: str,
    predictor: str,
    options: SolverOptions,
    planning: PlanningOptions = (),
) -> dict:
    """One trial: the NMPC with ``weights`` (and the planning options ``planning``, :func:`with_planning`) on every
    scene; the objectives are means over the scenes.

    Returns:
        ``{"values": {objective: mean}, "per_scene": {scene: {objective: value}}, "seconds": wall time [s]}``.

    Raises:
        ConfigError: If the weights are not the six terms, finite and >= 0.
    """
    start = time.perf_counter()
    check_weights(weights, "trial weights")
    planners = _planners(options)
    per_scene = {
        scenario.name: scene_objectives(with_weights(scenario, weights), planners)
        for scenario in _scenes(scenes, data_dir, predictor, tuple(planning))
    }
    values = {name: float(np.mean([scene[name] for scene in per_scene.values()])) for name in OBJECTIVES}
    return {"values": values, "per_scene": per_scene, "seconds": time.perf_counter() - start}


# --- the pick ------------------------------------------------------------------------------------------------------
def relative_change(name: str, value: float, reference: float) -> float:
    """How much better ``value`` is than ``reference`` on objective ``name``, relative to |reference| [-]
    (> 0 better, < 0 worse; ±inf when the reference is 0 and the value is not)."""
    gain = reference - value if OBJECTIVES[name] == "minimize" else value - reference
    if gain == 0.0:
        return 0.0
    return gain / abs(reference) if reference != 0.0 else math.copysign(math.inf, gain)


def beats(values: Mapping[str, float], reference: Mapping[str, float]) -> tuple[int, float]:
    """(objectives better than the reference, worst relative change over the others [-], 0 when none is worse)."""
    changes = [relative_change(name, values[name], reference[name]) for name in OBJECTIVES]
    better = sum(change > 0.0 for change in changes)
    return better, min([change for change in changes if change <= 0.0], default=0.0)


def qualifies(values: Mapping[str, float], references: Mapping[str, Mapping[str, float]]) -> bool:
    """Better than every reference on >= :data:`MIN_BETTER` objectives and <= :data:`MAX_WORSE` worse on any other."""
    return all(
        better >= MIN_BETTER and worst >= -MAX_WORSE
        for better, worst in (beats(values, reference) for reference in references.values())
    )


def choose(front: Sequence[Mapping[str, float]], references: Mapping[str, Mapping[str, float]]) -> tuple[int, str]:
    """The index of the picked front point and a sentence saying which case.

    The rule, over all :data:`OBJECTIVES` (time lost and frames in contact are "minimize" like intrusion): among
    the front points that :func:`qualifies` (better than every reference on >= :data:`MIN_BETTER` objectives, at
    most :data:`MAX_WORSE` worse, relative, on every other), the one nearest the ideal point after min-max
    normalising each objective over the front (an objective equal over the front adds 0); when none qualifies, the
    front's point nearest the ideal. :data:`MIN_BETTER` stays 3 with 7 objectives: on scenes where no set is
    stopped or in contact the two monitored objectives tie (change 0, not worse), and a majority (4) would then ask
    for 4 of the 5 others. A reference with 0 s lost or 0 contact frames makes any loss or contact infinitely worse
    (:func:`relative_change`), so a point with contact where a reference has none never qualifies.

    Raises:
        ConfigError: If the front is empty.
    """
    if not front:
        raise ConfigError("empty Pareto front: no trial completed; expected at least one")
    values = np.array([[point[name] for name in OBJECTIVES] for point in front])
    values[:, [OBJECTIVES[name] == "maximize" for name in OBJECTIVES]] *= -1.0  # all "lower is better" now
    low, high = values.min(axis=0), values.max(axis=0)
    normalised = (values - low) / np.where(high > low, high - low, 1.0)
    distance = np.linalg.norm(normalised, axis=1)
    eligible = [index for index, point in enumerate(front) if qualifies(point, references)]
    if eligible:
        pick = min(eligible, key=lambda index: distance[index])
        return pick, (
            f"{len(eligible)} of {len(front)} front points beat {' and '.join(references)} on >= {MIN_BETTER} "
            f"objectives and are <= {100 * MAX_WORSE:.0f}% worse on the others (on the tuning scenes); of those, the "
            "nearest to the ideal point (objectives min-max normalised over the front)"
        )
    return int(np.argmin(distance)), (
        f"no front point beats {' and '.join(references)} on >= {MIN_BETTER} objectives while <= "
        f"{100 * MAX_WORSE:.0f}% worse on the others (on the tuning scenes); the front point nearest to the ideal "
        "point (objectives min-max normalised over the front)"
    )


# --- the check of the picked set on held-out scenes ----------------------------------------------------------------
def compare_weight_sets(
    weight_sets: Mapping[str, Mapping[str, float]],
    scenes: Sequence[str],
    data_dir: Path,
    predictor: str,
    options: SolverOptions | None = None,
    planning: PlanningOptions = (),
) -> dict[str, dict[str, dict[str, float]]]:
    """The :data:`OBJECTIVES` of the NMPC with each weight set on each scene (the trial code, in this process, with
    the planning options ``planning``).

    Returns:
        ``{set name: {scene: {objective: value}}}``.
    """
    options = options or SolverOptions()
    return {
        name: run_trial(weights, tuple(scenes), str(data_dir), predictor, options, planning)["per_scene"]
        for name, weights in weight_sets.items()
    }


def summarize_sets(per_set: Mapping[str, Mapping[str, Mapping[str, float]]]) -> dict[str, dict[str, tuple]]:
    """Mean and population std over the scenes of each objective: ``{set: {objective: (mean, std)}}``."""
    return {
        name: {
            objective: (
                float(np.mean([scene[objective] for scene in scenes.values()])),
                float(np.std([scene[objective] for scene in scenes.values()])),
            )
            for objective in OBJECTIVES
        }
        for name, scenes in per_set.items()
    }


def verdict(summary: Mapping[str, Mapping[str, tuple]], candidate: str, reference: str) -> dict:
    """The must-show test of ``candidate`` against ``reference`` on the scene means: better on >= :data:`MIN_BETTER`
    objectives and at most :data:`MAX_WORSE` worse (relative) on any other.

    Returns:
        ``{"changes": {objective: relative change (> 0 better)}, "better": n, "worst": worst change, "passes": bool}``.
    """
    means = {name: {o: summary[name][o][0] for o in OBJECTIVES} for name in (candidate, reference)}
    better, worst = beats(means[candidate], means[reference])
    changes = {o: relative_change(o, means[candidate][o], means[reference][o]) for o in OBJECTIVES}
    return {
        "changes": changes,
        "better": better,
        "worst": worst,
        "passes": better >= MIN_BETTER and worst >= -MAX_WORSE,
    }


def comparison_markdown(title: str, summary: Mapping[str, Mapping[str, tuple]], verdicts: Mapping[str, dict]) -> str:
    """A table of the objectives (mean (population std) over the scenes) per weight set, then each verdict."""
    names = list(summary)
    rows = (
        [
            objective_label(objective),
            *(f"{summary[n][objective][0]:.4g} ({summary[n][objective][1]:.3g})" for n in names),
            *(f"{100 * v['changes'][objective]:+.1f}%" for v in verdicts.values()),
        ]
        for objective in OBJECTIVES
    )
    header = ["objective", *names, *(f"change vs {ref}" for ref in verdicts)]
    lines = [f"## {title}", "", *pipe_table(header, rows), ""]
    for reference, result in verdicts.items():
        outcome = "passes" if result["passes"] else "fails"
        lines.append(
            f"- tuned vs {reference}: better on {result['better']} of {len(OBJECTIVES)} objectives, worst change on "
            f"the others {100 * result['worst']:+.1f}% (limit -{100 * MAX_WORSE:.0f}%): {outcome}."
        )
    return "\n".join([*lines, ""])
