"""Evaluation: NMPC, full-horizon and nominal side by side, the paper's Table I and the UOLA dev comparison.

Over 400 lines because it states the evaluation's choices in full; the code is the run only (scoring, diagnostics,
report and plots are their own modules).

Every method runs in one process on one machine, and is scored by :func:`casadi_hri.metrics.paper.evaluate` as
../shared/PROTOCOL.md defines it: knots give Leg, Leg-goal and Nom; the knot span refined to 100 Hz (q and the
human interpolated linearly) gives Dst and Vis against the scene's ground truth (the stored means on the paper
scenes, the recording on the UOLA scenes, held at its last frame once the recording ends).

Our choices, stated in the outputs as well:

- **The paper's joint clamp as limits.** The original simulator clamped joints ``iiwa_joint_2/4/6`` to ±2.0594885
  rad and Nom's nominal starts from the start clamped that way (see :mod:`casadi_hri.metrics.paper`). Every method
  here plans within those limits from that start (:func:`with_paper_limits`), so the metric's clamp changes
  nothing and the Nominal's Nom is exactly 0.
- **Evaluation never fits on what it scores.** The weights are named sets stored in ``models/weights``
  (:mod:`casadi_hri.studies.weight_sets`: ``paper``, ``calibrated`` from ``casadi-hri calibrate``, ``tuned`` from
  ``casadi-hri tune``, both fitted on uola/train); the evaluation only reads them.
- **Variants** (:class:`Variant`): each column of a planner is one named variant, a stored weight set plus
  overrides of the loop settings (e.g. the nominal warm start). A variant that changes only the loop runs
  no full-horizon of its own: it is compared with the full-horizon of the variant it names.
- **Latency** is the NMPC's per-replan latency (parameter packing, warm start and solve), measured with the
  compiled solver when :mod:`casadi_hri.core.codegen` is available, else with the interpreted one; the outputs say
  which. The full-horizon latency is its single planning call. The Nominal makes no planning call.
- **Why the NMPC loses** (:func:`diagnostic_notes`): on the scenes where its Nom is worse or its Dst lower than
  the full-horizon's, both trajectories are split at the first knot of the NMPC's last window (the one with the
  joint target as a terminal constraint) and measured there: joint-space distance to the nominal joint line (and
  its null-space part), Nom and Dst on each side, and the smoothness cost of that window against the others. The
  cause stated in the notes follows from those numbers (thresholds :data:`CAUSE_RATIO`, :data:`NULL_SHARE`).
- **Under the monitor** (``monitored``, on by default): the columns of :mod:`casadi_hri.studies.monitored` (NMPC +
  monitor, Nominal + monitor, Full-horizon + monitor, NMPC + chance constraints + monitor, NMPC without the
  monitor), run until the goal is held or the time limit, with the first variant's weights (the paper set by
  default) and the paper's limits, in a section of their own: the paper-protocol columns above them are not changed
  by it.
- **UOLA scenes** whose ground truth ends less than :data:`MIN_FUTURE_TRUTH` after the observation are skipped,
  with the reason written in the output.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from casadi_hri.core.robot import Robot
from casadi_hri.core.solver import SolverOptions
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.motion import future_truth_issue, joint_index, load_uola_scene, uola_dev_scenes
from casadi_hri.interpolation import interp_rows
from casadi_hri.metrics.paper import PAPER_CLAMP_LIMIT, PAPER_CLAMPED_JOINTS, clamp_paper_joints
from casadi_hri.planner.planner import Planner
from casadi_hri.progress import bar, manual
from casadi_hri.provenance import command_line
from casadi_hri.sim.planners import make_planner, planner_key
from casadi_hri.sim.scenario import PAPER_SCENES, Scenario, load_scenario, run_scenario, with_weights
from casadi_hri.studies.baselines import full_horizon, full_horizon_scenario, nominal
from casadi_hri.studies.engine import Engine
from casadi_hri.studies.monitored import monitored_scene
from casadi_hri.studies.plots import (
    plot_boxes,
    plot_scene,
    plot_spider,
)
from casadi_hri.studies.report import (
    UolaRun,
    write_paper_table,
    write_uola,
)
from casadi_hri.studies.scoring import (
    PALM_JOINT,
    SceneEvaluation,
    Table,
    discriminating_rows,
    evaluate_result,
    goal_set,
    paper_columns,
    summary_table,
)
from casadi_hri.studies.variants import (
    DEFAULT_WEIGHT_SETS,
    FULL_HORIZON,
    NMPC,
    NOMINAL,
    Variant,
    check_variants,
    load_weight_sets,
    paper_variants,
    variant_columns,
    weighted,
)
from casadi_hri.studies.weight_sets import WeightSet

COMPILED, INTERPRETED = "compiled", "interpreted"
MIN_FUTURE_TRUTH = 0.25  # [s] of ground truth after the observation that a UOLA scene needs (one knot)
UOLA_DEV = "uola-dev"
UOLA_PAIRS = "uola-pairs"
SCENE_SETS: tuple[str, ...] = (UOLA_DEV, UOLA_PAIRS)
PAIR_SCENES = 12  # uola-pairs: two people ...
WALK_SPEEDS = (10, 12, 14, 16)  # ... and, on its first pairs, a passer-by at these speeds [dm/s] (three people)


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


class PlannerCache:
    """Planners by what they are built for (:func:`~casadi_hri.sim.planners.planner_key`), each made once by
    :func:`~casadi_hri.sim.planners.make_planner` (the compiled solver with its helpers, as a user gets it) and
    reused run after run: :func:`~casadi_hri.sim.scenario.run_scenario` gives it the scenario's task and weights.

    Args:
        options: Solver options of every planner built.
        compiled: Use the compiled solver; False: the interpreted one.
    """

    def __init__(self, options: SolverOptions, compiled: bool = True) -> None:
        self.options = options
        self.compiled = compiled
        self.modes: set[str] = set()
        self._planners: dict[str, Planner] = {}

    def get(self, scenario: Scenario) -> Planner:
        """The planner of the scenario, built on first use."""
        key = planner_key(scenario)
        if key not in self._planners:
            self.modes.add(COMPILED if self.compiled else INTERPRETED)
            self._planners[key] = make_planner(scenario, options=self.options, codegen=self.compiled)
        return self._planners[key]

    @property
    def mode(self) -> str:
        """ "compiled", "interpreted" or both (joined by "+") for the planners built so far."""
        return "+".join(sorted(self.modes)) or "none"


def evaluate_scene(
    scenario: Scenario, planners: PlannerCache, variants: Sequence[Variant] | None = None, monitored: bool = False
) -> SceneEvaluation:
    """Run NMPC, full-horizon and nominal on one scenario (with the paper's limits) and score them.

    Args:
        scenario: The scenario, as loaded.
        planners: Where the planners come from (and are kept for the next scene).
        variants: Named variants (e.g. :func:`paper_variants`); each runs the NMPC, and the full-horizon unless it
            names another variant's, in columns named by :func:`weighted`. None: the scenario as loaded, methods
            named as :data:`METHODS`.
        monitored: also run the columns under the monitor (``SceneEvaluation.monitored``), with the first variant's
            weights.

    Returns:
        The evaluation of the methods.

    Raises:
        ConfigError: If two variants share a label or one names a full-horizon that no variant runs.
    """
    scenario = with_paper_limits(scenario)
    if variants is None:
        results = {
            NMPC: run_scenario(scenario, planners.get(scenario)),
            FULL_HORIZON: full_horizon(scenario, planners.get(full_horizon_scenario(scenario))),
        }
    else:
        check_variants(variants)
        results = {}
        for variant in variants:
            weighted_scenario = with_weights(scenario, variant.weights)
            looped = replace(weighted_scenario, planning=replace(weighted_scenario.planning, **variant.loop))
            results[weighted(NMPC, variant.label)] = run_scenario(looped, planners.get(looped))
            if variant.full_horizon is None:
                whole = full_horizon_scenario(weighted_scenario)
                results[variant.baseline] = full_horizon(weighted_scenario, planners.get(whole))
    results[NOMINAL] = nominal(scenario)
    methods = {method: evaluate_result(method, result, scenario) for method, result in results.items()}
    truth = scenario.human.truth
    frame_times = methods[NOMINAL].frame_times
    palm = truth.joints[:, joint_index(PALM_JOINT)]
    palm_path = interp_rows(frame_times, truth.times, palm)
    under_monitor = None
    if monitored:
        weighted_scenario = with_weights(scenario, variants[0].weights) if variants else scenario
        under_monitor = monitored_scene(weighted_scenario, planners.get)
    return SceneEvaluation(
        scene=scenario.name,
        methods=methods,
        palm_times=frame_times,
        palm_path=palm_path,
        goals=goal_set(scenario),
        monitored=under_monitor,
    )


# --- the paper table ---------------------------------------------------------------------------------------------
def paper_table(
    data_dir: Path,
    out_dir: Path,
    options: SolverOptions | None = None,
    compiled: bool = True,
    scenes: Sequence[int] = PAPER_SCENES,
    command: str | None = None,
    log: Callable[[str], None] = print,
    weight_sets: Sequence[WeightSet] | None = None,
    monitored: bool = True,
) -> Table:
    """Run the methods on the paper scenes and write ``paper_table.md/.json``, the spider and scene plots.

    The NMPC and the full-horizon run in the variants of :func:`paper_variants` of the stored weight sets (default
    paper and calibrated, the latter fitted on uola/train by ``casadi-hri calibrate``): columns
    :data:`PAPER_METHODS` by default.

    Args:
        data_dir: The shared data folder.
        out_dir: Where the files go (``results/``).
        options: Solver options; default :class:`SolverOptions`.
        compiled: Use the compiled solver when available.
        scenes: Paper scenario numbers.
        command: The command named in the files' headers (default: this process's command line).
        log: Where progress lines go.
        weight_sets: The stored weight sets to run (default: :data:`DEFAULT_WEIGHT_SETS`).
        monitored: also run the columns under the monitor (:func:`evaluate_scene`).

    Returns:
        The table: our columns and the two quoted paper columns.
    """
    command = command or command_line()
    options = options or SolverOptions()
    weight_sets = tuple(weight_sets or load_weight_sets(DEFAULT_WEIGHT_SETS))
    variants = paper_variants({ws.name: ws.weights for ws in weight_sets})
    planners = PlannerCache(options, compiled)
    evaluations = []
    for number in bar(scenes, "eval --paper", unit="scene"):
        start = time.perf_counter()
        scenario = load_scenario(f"paper-{number}", data_dir)
        evaluations.append(evaluate_scene(scenario, planners, variants, monitored))
        log(f"paper-{number}: done in {time.perf_counter() - start:.1f} s")
    table = summary_table(evaluations, variant_columns(variants))
    for row, cells in paper_columns(data_dir).items():
        table[row].update(cells)
    out_dir = Path(out_dir)
    write_paper_table(
        evaluations, table, scenes, out_dir, command, data_dir, planners.mode, options, weight_sets, variants
    )
    columns_run = variant_columns(variants)
    plot_spider(
        table, out_dir / "paper_spider.png", command, columns_run, discriminating_rows(evaluations, columns_run)
    )
    for evaluation in evaluations:
        plot_scene(evaluation, out_dir / f"paper_{evaluation.scene.removeprefix('paper-')}.png", command)
    log(f"wrote {out_dir / 'paper_table.md'}, .json, paper_spider.png and {len(evaluations)} scene plots")
    return table


# --- the UOLA dev scenes -----------------------------------------------------------------------------------------
def uola_dev_selection(data_dir: Path, predictor: str) -> tuple[list[int], dict[int, str]]:
    """The UOLA dev scenes usable for an online run, and the reason each other one is skipped.

    A scene is skipped when its recorded motion (padding excluded) gives less than :data:`MIN_FUTURE_TRUTH` of
    ground truth after the observation, or has a motion-capture jump there (:func:`human.future_truth_issue`), or
    (predictor "recorded") when it has no usable stored prediction.
    """
    usable, skipped = [], {}
    for number in uola_dev_scenes(Path(data_dir)):
        scene = load_uola_scene(Path(data_dir), number)
        issue = future_truth_issue(scene, MIN_FUTURE_TRUTH)
        if issue:
            skipped[number] = issue
        elif predictor == "recorded" and scene.prediction is None:
            skipped[number] = f"no usable stored prediction ({scene.prediction_issue})"
        else:
            usable.append(number)
    return usable, skipped


def uola_pairs(usable: Sequence[int]) -> list[str]:
    """The scenes of ``eval --scenes uola-pairs`` from the usable dev scenes (in order, n of them): the pairs
    ``uola-A+B`` with B k places after A (cyclically), for k = 1, 2, ..., the first :data:`PAIR_SCENES` of them,
    then the first pairs again with a passer-by at each of :data:`WALK_SPEEDS` (``uola-A+B+walkV``)."""
    n = len(usable)
    pairs = [(usable[i], usable[(i + k) % n]) for k in range(1, n) for i in range(n)][:PAIR_SCENES]
    three = [f"uola-{a}+{b}+walk{v}" for (a, b), v in zip(pairs, WALK_SPEEDS, strict=False)]
    return [f"uola-{a}+{b}" for a, b in pairs] + three


def _uola_scene(
    name: str,
    data_dir: Path,
    predictor: str,
    options: SolverOptions,
    compiled: bool,
    variants: Sequence[Variant],
    monitored: bool = True,
):
    """Evaluate one UOLA scene in a worker process (its own planners); returns (evaluation, solver mode)."""
    planners = PlannerCache(options, compiled)
    scenario = load_scenario(name, data_dir, predictor=predictor)
    return evaluate_scene(scenario, planners, variants, monitored), planners.mode


def uola_dev(
    data_dir: Path,
    out_dir: Path,
    predictor: str = "gmr",
    jobs: int = 1,
    options: SolverOptions | None = None,
    compiled: bool = True,
    scenes: Sequence[int] | None = None,
    log: Callable[[str], None] = print,
    weight_sets: Sequence[WeightSet] | None = None,
    engine: str = "processes",
    address: str | None = None,
    command: str | None = None,
    monitored: bool = True,
    scene_set: str = UOLA_DEV,
) -> Table:
    """Run the methods online on the UOLA dev scenes; write ``uola_dev.md/.json`` and ``uola_dev.png`` (with
    ``scene_set`` :data:`UOLA_PAIRS`, on the scenes of several people of :func:`uola_pairs`: ``uola_pairs.*``).

    As in :func:`paper_table`, the NMPC and the full-horizon run in the variants of :func:`paper_variants` of the
    stored weight sets. Nothing is fitted here: the weight sets are read from ``models/weights`` (fitted on
    uola/train), and a learned predictor is trained on ``data_dir``/uola/train (or loaded from its cache).

    Args:
        data_dir: The shared data folder.
        out_dir: Where the files go (``results/``).
        predictor: Predictor kind of the NMPC and of the full-horizon's one prediction ("gmr", "cv", "recorded").
        jobs: Scenes evaluated in parallel (1: in this process; more: on ``engine``).
        options: Solver options; default :class:`SolverOptions`.
        compiled: Use the compiled solver when available.
        scenes: Scene numbers to run (default: every usable dev scene).
        log: Where progress lines go.
        weight_sets: The stored weight sets to run (default: :data:`DEFAULT_WEIGHT_SETS`).
        engine: Where the scenes run when ``jobs`` > 1: "processes" or "ray" (``studies.engine.Engine``).
        address: A Ray cluster address (engine "ray"); None: Ray on this machine.
        command: The command named in the outputs (default: this process's command line).
        monitored: also run the columns under the monitor (:func:`evaluate_scene`).
        scene_set: :data:`UOLA_DEV` (one person) or :data:`UOLA_PAIRS` (two and three people; ``scenes`` None).

    Returns:
        The table of our columns (:data:`PAPER_METHODS` with the default weight sets).

    Raises:
        ConfigError: If ``jobs`` < 1, a requested scene is not usable, or an unknown ``scene_set``.
    """
    if not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"jobs = {jobs!r}; expected an integer >= 1")
    options = options or SolverOptions()
    if scene_set not in SCENE_SETS:
        raise ConfigError(f"unknown scene set {scene_set!r}; known: {list(SCENE_SETS)}")
    usable, skipped = uola_dev_selection(data_dir, predictor)
    if scenes is not None:
        bad = sorted(set(scenes) - set(usable))
        if bad or scene_set != UOLA_DEV:
            raise ConfigError(f"UOLA dev scenes {bad} are not usable; usable: {usable}; skipped: {skipped}")
        usable = list(scenes)
    if not usable:
        raise ConfigError(f"no usable UOLA dev scene in {data_dir}; skipped: {skipped}")
    names = [f"uola-{number}" for number in usable] if scene_set == UOLA_DEV else uola_pairs(usable)
    weight_sets = tuple(weight_sets or load_weight_sets(DEFAULT_WEIGHT_SETS))
    variants = paper_variants({ws.name: ws.weights for ws in weight_sets})
    command = command or command_line()
    load_scenario(f"uola-{usable[0]}", data_dir, predictor=predictor)  # trains (or loads) the model once
    start = time.perf_counter()
    evaluations: dict[str, SceneEvaluation] = {}
    modes: set[str] = set()
    what = f"eval --scenes {scene_set}"
    if jobs == 1:
        planners = PlannerCache(options, compiled)
        for name in bar(names, what, unit="scene"):
            scenario = load_scenario(name, data_dir, predictor=predictor)
            evaluations[name] = evaluate_scene(scenario, planners, variants, monitored)
            log(f"{name}: done ({len(evaluations)}/{len(names)}, {time.perf_counter() - start:.0f} s)")
        modes |= planners.modes
    else:
        scenes_bar = manual(what, len(names), unit="scene")
        with Engine(engine, jobs, address) as runner:
            for name in names:
                runner.submit(
                    name, _uola_scene, name, Path(data_dir), predictor, options, compiled, variants, monitored
                )
            while runner.pending:
                done = runner.next_done()
                if done.error:
                    raise ConfigError(f"{done.key} failed on the {engine} engine: {done.error}")
                evaluations[done.key], mode = done.value
                modes |= set(mode.split("+"))
                scenes_bar.update(1)
                elapsed = time.perf_counter() - start
                log(f"{done.key}: done ({len(evaluations)}/{len(names)}, {elapsed:.0f} s)")
        scenes_bar.close()
    ordered = [evaluations[name] for name in names]
    table = summary_table(ordered, variant_columns(variants))
    run = UolaRun(
        predictor=predictor,
        mode="+".join(sorted(modes)),
        options=options,
        command=command,
        data_dir=str(Path(data_dir).resolve()),
        weight_sets=weight_sets,
        variants=variants,
        skipped=skipped,
        scene_set=scene_set,
    )
    write_uola(ordered, table, run, Path(out_dir))
    stem = run.stem
    title = f"{run.title}, {len(ordered)} scenes, online {predictor} predictor ({command})"
    plot_boxes(ordered, Path(out_dir) / f"{stem}.png", command, title, variant_columns(variants))
    log(f"wrote {Path(out_dir) / stem}.md, .json and {stem}.png ({time.perf_counter() - start:.0f} s)")
    return table
