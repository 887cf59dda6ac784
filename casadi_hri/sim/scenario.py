"""Scenarios: a robot, a human source and a task, declared in ``models/scenarios/*.toml``.

Names:
- ``default``: built in, needs no data (a Panda and a synthetic reaching person).
- ``paper-<N>`` for N in 120, 303, 524, 669: the paper's set-up, read from ``<data_dir>/comoto-paper``.
- ``uola-<N>`` for every recording N in ``<data_dir>/uola/dev``, placed at the paper's station.
- ``uola-train-<N>``: the same for a training recording ``<data_dir>/uola/train/traj_N.csv`` (for tuning and
  calibration on uola/train; no stored prediction).
- ``uola-<A>+<B>``: two people in one cell, recording A (the designated person, placed as ``uola-A``) and
  recording B across the table (:func:`casadi_hri.human.cell.opposite_side`); ``uola-<A>+<B>+walk<V>`` adds a
  passer-by walking behind the robot at V / 10 m/s, V in 10..16 (:func:`casadi_hri.human.cell.passer_by`). Each
  person has their own online predictor.
- or a path to a scenario TOML file.

A family file (``paper.toml``, ``uola.toml``) describes every member; the member's number selects its data.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from casadi_hri.core.ik import PoseGoal, solve_ik
from casadi_hri.core.problem import ProblemSpec
from casadi_hri.core.robot import Robot, load_robot
from casadi_hri.core.robot_files import MODELS_DIR
from casadi_hri.exceptions import ConfigError, DataFileError, LimitError, UnreachableGoal
from casadi_hri.human.cell import opposite_side, passer_by
from casadi_hri.human.model import UOLA_SKELETON
from casadi_hri.human.motion import (
    DEFAULT_OBSERVED_ROWS,
    DEFAULT_STATION,
    HumanMotion,
    StoredPrediction,
    load_uola_scene,
    read_fmt_prediction,
    uola_dev_scenes,
)
from casadi_hri.human.prediction import ConstantVelocityPredictor, RecordedPredictor, make_predictor
from casadi_hri.human.synthetic import minimum_jerk_reach
from casadi_hri.limits import MAX_RUN_TIME, check_at_least, check_at_most, check_run_length
from casadi_hri.metrics.run import knot_metrics, truth_at_knots
from casadi_hri.planner.people import people_spec
from casadi_hri.planner.planner import Planner
from casadi_hri.planner.task import PlannerSettings, Task
from casadi_hri.safety.monitor import MonitorSettings
from casadi_hri.sim.definition import Scenario
from casadi_hri.sim.loop import HumanSource, RecedingHorizon
from casadi_hri.sim.planners import check_fits, make_planner
from casadi_hri.sim.result import ReplanRecord, RunResult
from casadi_hri.sim.scenario_file import (
    PLANNER_KEYS,
    SIM_KEYS,
    SPEC_KEYS,
    planner_values,
    read_scenario_file,
    require,
    vector,
)
from casadi_hri.sim.settings import SimSettings

SCENARIOS_DIR = MODELS_DIR / "scenarios"
PAPER_SCENES = (120, 303, 524, 669)
FAMILIES = ("paper", "uola")
# Constant-velocity noise used when no data folder is given (the built-in scenario): the maximum-likelihood fit
# on uola/train (`casadi-hri train-predictor --kind cv`), rounded.
BUILTIN_CV = {"accel_psd": 0.187, "measurement_var": 3.19e-7, "initial_speed_var": 0.0504, "history_rows": 50}


def known_scenarios(data_dir: Path | None = None) -> tuple[str, ...]:
    """The scenario names available (the ``uola-N`` ones only when ``data_dir`` holds uola/dev)."""
    names = sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml") if p.stem not in FAMILIES)
    names += [f"paper-{n}" for n in PAPER_SCENES]
    if data_dir is not None and (Path(data_dir) / "uola" / "dev").is_dir():
        names += [f"uola-{n}" for n in uola_dev_scenes(Path(data_dir))]
    return tuple(names)


def _resolve(name: str, data_dir: Path | None) -> tuple[Path, str | None, int | None, str]:
    """The TOML file, family, member number and UOLA split of a scenario name or of an explicit ``.toml`` path.

    A name is one of :func:`known_scenarios` (ASCII letters, digits, ``-`` and ``_``) or ``uola-train-N``; anything
    else must be a path ending in ``.toml``, so that a name never reaches a file outside ``models/scenarios``.
    """
    if name.endswith(".toml"):
        return Path(name), None, None, "dev"
    train = re.fullmatch(r"uola-train-([0-9]+)", name)
    if train:
        return SCENARIOS_DIR / "uola.toml", "uola", int(train.group(1)), "train"
    match = re.fullmatch(r"(paper|uola)-([0-9]+)", name)
    if match:
        family, number = match.group(1), int(match.group(2))
        if family == "paper" and number not in PAPER_SCENES:
            raise ConfigError(f"unknown paper scenario {name!r}; known: {[f'paper-{n}' for n in PAPER_SCENES]}")
        return SCENARIOS_DIR / f"{family}.toml", family, number, "dev"
    if name not in {p.stem for p in SCENARIOS_DIR.glob("*.toml")} - set(FAMILIES):
        known = ", ".join(known_scenarios(data_dir))
        hint = "" if data_dir else " (uola-N scenarios need --data-dir)"
        raise ConfigError(f"unknown scenario {name[:100]!r}; known: {known}{hint}, or a path to a .toml file")
    return SCENARIOS_DIR / f"{name}.toml", None, None, "dev"


def _human_source(
    human: Mapping[str, Any],
    number: int | None,
    data_dir: Path | None,
    predictor: str | None,
    dt: float,
    where: str,
    split: str = "dev",
) -> HumanSource:
    source = human.get("source", "synthetic")
    kind = predictor or human.get("predictor", "cv")
    if source == "synthetic":
        return _synthetic(human, kind, data_dir, where)
    data_dir = Path(data_dir)
    if source == "paper":
        folder = data_dir / "comoto-paper"
        stored = read_fmt_prediction(folder / f"{number}-means-fmt.csv", folder / f"{number}-vars-fmt.csv", dt)
        truth = HumanMotion(times=stored.times, joints=stored.means)
        if kind != "recorded":
            raise ConfigError(
                f"the paper scenarios replay their stored prediction; predictor {kind!r} is not "
                "available there (use a uola-N scenario for online predictors)"
            )
        return HumanSource(truth=truth, predictor=RecordedPredictor(stored), start_time=0.0)
    if source == "uola":
        station = tuple(vector(human.get("station", DEFAULT_STATION), 3, f"{where}: human.station"))
        rows = human.get("observed_rows", DEFAULT_OBSERVED_ROWS)
        scene = load_uola_scene(data_dir, number, station=station, observed_rows=rows, split=split)
        if kind == "recorded":
            if scene.prediction is None:
                raise DataFileError(f"uola-{number}: no usable stored prediction ({scene.prediction_issue})")
            pred = RecordedPredictor(scene.prediction)
        else:
            pred = make_predictor(kind, data_dir)
        return HumanSource(truth=scene.motion, predictor=pred, start_time=scene.observed_until)
    raise ConfigError(f"{where}: unknown human.source {source!r}; allowed: ['synthetic', 'paper', 'uola']")


def _synthetic(human: Mapping[str, Any], kind: str, data_dir: Path | None, where: str) -> HumanSource:
    """A person who reaches in, holds, and withdraws along minimum-jerk paths (sampled at 100 Hz)."""
    keys = ("shoulder", "rest_palm", "reach_palm", "reach_start", "reach_duration", "hold", "duration")
    require(human, keys, f"{where}: [human] (source 'synthetic')")
    shoulder = vector(human["shoulder"], 3, f"{where}: human.shoulder")
    rest, reach = (vector(human[k], 3, f"{where}: human.{k}") for k in ("rest_palm", "reach_palm"))
    t_in, move, hold, duration = (float(human[k]) for k in ("reach_start", "reach_duration", "hold", "duration"))
    for key in ("reach_start", "hold"):
        if human[key] < 0:
            raise ConfigError(f"{where}: human.{key} = {human[key]!r}; expected >= 0 [s]")
    if not duration > 0:
        raise ConfigError(f"{where}: human.duration = {duration!r}; expected > 0 [s]")
    check_at_most(duration, "MAX_RUN_TIME", f"{where}: human.duration [s]")
    times = np.arange(0.0, duration + 1e-9, 0.01)
    going = minimum_jerk_reach(rest, reach, shoulder, t_in, move, times)
    back = minimum_jerk_reach(reach, rest, shoulder, t_in + move + hold, move, times)
    joints = np.where((times < t_in + move + hold)[:, None, None], going.joints, back.joints)
    truth = HumanMotion(times=times, joints=joints)
    if kind == "recorded":
        # Replaying the ground truth as a perfect forecast, with the smallest admissible covariance.
        eye = np.broadcast_to(np.eye(3) * 1e-4, (*joints.shape[:2], 3, 3)).copy()
        return HumanSource(truth, RecordedPredictor(StoredPrediction(times, joints, eye)), 0.0)
    if kind == "cv" and data_dir is None:
        return HumanSource(truth, ConstantVelocityPredictor(**BUILTIN_CV), 0.0)
    return HumanSource(truth, make_predictor(kind, data_dir), 0.0)


def load_scenario(
    name: str,
    data_dir: Path | None = None,
    *,
    robot: str | None = None,
    predictor: str | None = None,
    weights: Mapping[str, float] | None = None,
    clamp_start: bool | None = None,
    monitor: bool = True,
) -> Scenario:
    """Build a scenario by name (see the module docstring) or TOML path.

    Args:
        name: scenario name or path to a TOML file.
        data_dir: the shared data folder (needed by paper-N, uola-N and the iiwa14 robot).
        robot: another robot than the scenario's (the scenario must declare a task for it).
        predictor: the predictor kind, overriding the scenario's ("recorded", "cv", "zero", "gmr").
        weights: weights by name, overriding the scenario's one by one.
        clamp_start: clamp a start outside the joint limits instead of refusing it.
        monitor: whether the speed-and-separation monitor acts (False: ``--no-monitor``; a scenario's
            ``[planner] monitor = false`` switches it off too).

    Raises:
        ConfigError, RobotNotFound, FrameNotFound, DataFileError, LimitError: with a message naming the problem.
    """
    cell = re.fullmatch(r"uola-([0-9]+)\+([0-9]+)(?:\+walk(1[0-6]))?", name)  # several people (the docstring)
    path, family, number, split = _resolve(f"uola-{cell.group(1)}" if cell else name, data_dir)
    data = read_scenario_file(path)
    where = name if family else str(path)
    source = data["human"].get("source", "synthetic")
    if source in FAMILIES and number is None:
        raise ConfigError(f"{where}: human.source {source!r} needs a scenario name {source}-N (the scene number)")
    if source != "synthetic" and data_dir is None:
        raise ConfigError(f"scenario {where} reads data: pass --data-dir (the folder holding comoto-paper/ and uola/)")
    meta, task_cfg, human, planner = data["scenario"], data["task"], data["human"], data["planner"]
    robot_name = robot or _scenario_relative(meta.get("robot", "panda"), path)
    rob = load_robot(robot_name, data_dir)
    per_robot = {k: v for k, v in task_cfg.items() if isinstance(v, dict)}
    task_cfg = {k: v for k, v in task_cfg.items() if not isinstance(v, dict)}
    if robot_name in per_robot:  # a per-robot table replaces the robot-independent EE poses
        task_cfg = {**{k: v for k, v in task_cfg.items() if k not in _POSE_KEYS}, **per_robot[robot_name]}
    start, target = _joint_task(task_cfg, rob, where, per_robot)
    clamp = meta.get("clamp_start", False) if clamp_start is None else clamp_start
    if clamp:
        start = rob.clamp(start)
    else:
        try:
            rob.check_within_limits(start, "start")
        except LimitError as e:
            raise LimitError(f"{e} (use --clamp-start to clamp it into the limits)") from None
    try:
        rob.check_within_limits(target, "target")
    except LimitError as e:
        raise UnreachableGoal(f"unreachable goal: {e}") from None
    goal_pos = rob.frame_pose(target, rob.ee_frame)[0]
    legible_goal = vector(task_cfg.get("legible_goal", goal_pos), 3, f"{where}: task.legible_goal")
    other_goals = np.asarray(task_cfg.get("other_goals", []), dtype=float).reshape(-1, 3)
    obj = vector(task_cfg.get("object", legible_goal), 3, f"{where}: task.object")
    task_knots = task_cfg.get("task_knots", 20)
    check_at_least(task_knots, "MIN_TASK_KNOTS", f"{where}: task.task_knots")
    check_at_most(task_knots, "MAX_TASK_KNOTS", f"{where}: task.task_knots")
    task = Task(start, target, legible_goal, other_goals, obj, task_knots)

    try:
        spec = ProblemSpec(
            n_goals=1 + len(other_goals),
            z_floor=planner.get("z_floor"),  # absent: no floor (TOML has no null), not ProblemSpec's 0.0
            **planner_values(planner, SPEC_KEYS),
        )
        if planner.get("body_spheres"):  # the rows screened from the scenarios' human model's sphere body
            spec = replace(spec, body_spheres=UOLA_SKELETON.body_spheres(spec.human_joints))
        planning = PlannerSettings(
            **planner_values(planner, PLANNER_KEYS),
            **({} if monitor else {"monitor": False}),
            safety=MonitorSettings.from_table(data.get("monitor", {}), where),
        )
        sim = SimSettings(**planner_values(planner, SIM_KEYS))
        planning.check_horizon(spec.horizon)  # checked here, before any solver is built, like the weights
        check_run_length(sim.windows, sim.time_limit, planning.replan_every, spec.horizon, spec.dt)
    except ConfigError as e:
        raise ConfigError(f"{where}: [planner] {e}") from None
    w = {**data.get("weights", {}), **(weights or {})}
    spec.weights_vector(w)
    source = _human_source(human, number, data_dir, predictor, spec.dt, where, split)
    if cell:
        source = _cell(source, human, cell, data_dir, predictor, spec.dt)
        spec = people_spec(spec, (UOLA_SKELETON,) * len(source.people))
        label = cell.group(0)
    elif family:
        label = name if split == "train" else f"{family}-{number}"
    else:
        label = path.stem if path.parent == SCENARIOS_DIR else str(path)
    return Scenario(label, str(meta.get("description", "")), rob, task, source, spec, planning, sim, w)


def _cell(
    source: HumanSource,
    human: Mapping[str, Any],
    cell: re.Match,
    data_dir: Path,
    predictor: str | None,
    dt: float,
) -> HumanSource:
    """The designated person's source with the second person (across the table) and, for ``+walk<V>``, a passer-by,
    each with their own online predictor (:mod:`casadi_hri.human.cell`)."""
    kind = predictor or human.get("predictor", "cv")
    if kind == "recorded":
        raise ConfigError(f"{cell.group(0)}: a scene of several people runs online predictors, not 'recorded'")
    second = int(cell.group(2))
    other = _human_source(human, second, data_dir, kind, dt, cell.group(0))
    people = [replace(other, truth=opposite_side(other.truth), person=f"uola-{second}")]
    if cell.group(3) is not None:
        speed = int(cell.group(3)) / 10
        duration = source.start_time + MAX_RUN_TIME  # past any run's time limit
        truth = passer_by(source.truth.joints[0], speed, source.start_time, duration)
        people.append(HumanSource(truth, make_predictor(kind, data_dir), person=f"walker-{speed:.1f}"))
    return replace(source, person=f"uola-{cell.group(1)}", others=tuple(people))


_POSE_KEYS = ("start_position", "start_rpy", "goal_position", "goal_rpy", "tool_direction")


def _scenario_relative(robot: str, scenario_path: Path) -> str:
    """A robot TOML named in a scenario file, relative to that file's folder (a known robot name as it is)."""
    if not robot.endswith(".toml") or Path(robot).is_absolute():
        return robot
    return str((scenario_path.parent / robot).resolve())


def _pose(task: Mapping[str, Any], which: str, where: str) -> PoseGoal:
    """The EE pose ``<which>_position`` with ``<which>_rpy`` (full rotation) or ``tool_direction`` (tool axis)."""
    position = vector(task[f"{which}_position"], 3, f"{where}: task.{which}_position")
    if f"{which}_rpy" in task:
        rpy = vector(task[f"{which}_rpy"], 3, f"{where}: task.{which}_rpy")
        return PoseGoal(position, rotation=pin.rpy.rpyToMatrix(*rpy))
    if "tool_direction" in task:
        return PoseGoal(position, tool_direction=vector(task["tool_direction"], 3, f"{where}: task.tool_direction"))
    return PoseGoal(position)


def _joint_task(
    task: Mapping[str, Any], robot: Robot, where: str, per_robot: Mapping[str, Any]
) -> tuple[np.ndarray, np.ndarray]:
    """Start and target joint positions (nq,) [rad], given as joints (``start``/``target``) or as EE poses
    (``start_position``/``goal_position``, solved by IK; the target from the start, so that it stays near it)."""
    for joints, pose in (("start", "start_position"), ("target", "goal_position")):
        if joints in task and pose in task:
            raise ConfigError(
                f"{where}: [task] gives both {joints!r} (joints) and {pose!r} (EE pose); give one of them"
            )
        if joints not in task and pose not in task:
            has = f"; it has per-robot tasks for {sorted(per_robot)}" if per_robot else ""
            raise ConfigError(
                f"{where}: [task] has no task for robot {robot.name!r}: give {joints!r} (joint positions) or "
                f"{pose!r} (an EE pose){has}"
            )
    for which in ("start", "goal"):
        if f"{which}_rpy" in task and f"{which}_position" not in task:
            raise ConfigError(f"{where}: task.{which}_rpy needs {which}_position")
    if "start" in task:
        start = vector(task["start"], robot.nq, f"{where}: task.start")
    else:
        start = solve_ik(robot, _pose(task, "start", where), what="start")
    if "target" in task:
        return start, vector(task["target"], robot.nq, f"{where}: task.target")
    return start, solve_ik(robot, _pose(task, "goal", where), seed=robot.clamp(start), what="goal")


def with_weights(scenario: Scenario, weights: Mapping[str, float]) -> Scenario:
    """A copy of the scenario with some weights replaced."""
    return replace(scenario, weights={**scenario.weights, **weights})


def run_scenario(
    scenario: Scenario,
    planner: Planner | None = None,
    on_window: Callable[[ReplanRecord, np.ndarray], None] | None = None,
) -> RunResult:
    """Plan a whole scenario in a receding horizon; the result carries the final goal errors in ``metrics`` (and the
    clearance and separation at the knots to the nearest person).

    Args:
        scenario: the scenario.
        planner: a planner built for the scenario (:func:`~casadi_hri.sim.planners.make_planner`, or one kept
            from a scenario of the same :func:`~casadi_hri.sim.planners.planner_key`): it gets the scenario's task
            and weights and starts afresh. Default: an interpreted one.
        on_window: callback after each replan.

    Raises:
        ConfigError: the planner was built for another robot, human model, spec or settings.
    """
    if planner is None:
        planner = make_planner(scenario, codegen=False)
    else:
        check_fits(planner, scenario)
        planner.set_weights(scenario.weights)
        planner.set_task(scenario.task)
    loop = RecedingHorizon(planner, scenario.human, scenario.sim, on_window)
    robot = scenario.robot
    data_dir = None if robot.data_dir is None else str(robot.data_dir)
    run = loop.run(scenario.name)
    people = [run.human_truth["joints"], *(other["joints"] for other in run.others)]
    each = [
        knot_metrics(run.points, truth_at_knots(run.times, run.human_truth["times"], j), run.q[-1], loop.goal_errors)
        for j in people
    ]  # the clearance and separation to the nearest person
    at_knots = {**each[0], **{key: min(m[key] for m in each) for key in ("min_point_distance", "min_separation")}}
    metrics = {**run.metrics, **at_knots, **loop.safety_metrics(run)}
    return replace(run, metrics=metrics, robot_config=robot.config, data_dir=data_dir)
