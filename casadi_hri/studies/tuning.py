"""``casadi-hri tune``: a multi-objective search of the six cost weights, Optuna's NSGA-II driven by Ray tasks.

The procedure (automatic, on uola/train only, so that uola/dev and the paper scenes stay out of sample; the trial,
the objectives, the weight ranges and the pick rule are in :mod:`casadi_hri.studies.tuning_objectives`).
Over 400 lines because the sweep, its resumable study journal and its outputs are one procedure:

- **Scenes**: ``scenes`` uola/train recordings used as scenes (``uola-train-N``, placed like the ``uola-N`` scenes),
  taken evenly spaced from the usable ones (:func:`casadi_hri.studies.calibration.calibration_scenes`: 189 of 380).
- **Planner**: the receding-horizon NMPC of the evaluation (the paper's window, replanning every 2 knots, joints 2,
  4, 6 limited as in :func:`casadi_hri.studies.evaluation.with_paper_limits`), with the compiled solver from the cache.
- **Forecasts**: the constant-velocity predictor ("cv"). Its mean uses no data; its 3 noise parameters are a
  maximum-likelihood fit on all of uola/train (the tuning scenes among them: 3 scalars over 380 recordings). No
  learned model saw the scene it forecasts.
- **Search space**: each weight log-uniform over [w_paper / 100, w_paper × 100] (:data:`WEIGHT_RANGES`).
- **Planning options**: the scenes' own (ProblemSpec, PlannerSettings, SimSettings), with the sweep's
  ``planning`` overrides (``--planner NAME=VALUE``, e.g. ``separation=true``) in every run of every trial
  (:func:`~casadi_hri.studies.tuning_objectives.with_planning`).
- **Objectives** (:data:`OBJECTIVES`), means over the scenes: of the fixed-window run without the monitor, the
  continuous metrics (:class:`casadi_hri.metrics.continuous.ContinuousMetrics` and Leg-goal, Nom): intrusion ↓, gaze
  angle mean ↓, Leg-goal ↑, Nom ↓, task time ↓ (a scene whose EE never settles counts the run's whole span); of the
  run until the goal under the speed-and-separation monitor: time lost ↓ (protective-stop + slowed time) and frames
  in contact ↓ (:mod:`casadi_hri.studies.tuning_objectives` says why and how).
- **Sampler**: ``optuna.samplers.NSGAIISampler`` (population :data:`POPULATION`, seeded). The paper and calibrated
  weight sets are enqueued as the first two trials: they are measured on the same scenes, as references.
- **Engine**: Optuna's ask/tell on this process; each trial is an independent task on
  :class:`~casadi_hri.studies.engine.Engine` (Ray by default, local with ``workers`` CPUs, or a cluster
  ``address``), at most ``workers`` in flight. A trial that raises is told FAIL with its error recorded, and the
  sweep goes on. The study lives in a journal file, so an
  interrupted sweep resumes: trials left running by an interrupted run are marked failed ("interrupted").
- **The pick** (:func:`choose`): among the Pareto-front trials that beat both references on at least
  :data:`MIN_BETTER` of the 7 objectives and are at most :data:`MAX_WORSE` worse (relative) on every other, the one
  nearest the ideal point after min-max normalising each objective over the front; when none qualifies, the
  front's point nearest the ideal. A reference with 0 s lost or 0 frames in contact makes any loss or contact
  infinitely worse (relative), so such a point never qualifies. It is stored as the weight set ``tuned`` with the
  command that made it and the planning options.

Why Optuna driven by Ray tasks rather than ``ray.tune`` with ``OptunaSearch``: the same ``Engine`` runs ``eval
--engine ray``, a trial is one short function call (seconds to a minute) that needs no trial directories, checkpoints or
actors, a failing task comes back as a value, and Optuna's journal storage gives the resume.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from casadi_hri.core.costs import TERM_NAMES
from casadi_hri.core.solver import SolverOptions
from casadi_hri.core.spec import ProblemSpec
from casadi_hri.exceptions import ConfigError
from casadi_hri.planner.task import PlannerSettings
from casadi_hri.provenance import machine_description
from casadi_hri.sim.settings import SimSettings
from casadi_hri.storage import atomic_write, save_figure
from casadi_hri.studies.calibration import calibration_scenes
from casadi_hri.studies.engine import Engine
from casadi_hri.studies.tuning_objectives import (
    OBJECTIVES,
    WEIGHT_RANGES,
    PlanningOptions,
    choose,
    objective_label,
    replace_options,
    run_trial,
)
from casadi_hri.studies.weight_sets import (
    CALIBRATED,
    PAPER,
    TUNED,
    WEIGHTS_DIR,
    WeightSet,
    load_weight_set,
    write_weight_set,
)
from casadi_hri.tables import pipe_table

PREDICTOR = "cv"
SCHEMA = "casadi_hri.tune/2"
REFERENCES: tuple[str, ...] = (PAPER, CALIBRATED)
POPULATION = 20
MAX_TRIALS = 100_000
MAX_SCENES = 189
STUDY_FILE = "tune_study.journal"
INTERRUPTED = "interrupted: the sweep stopped while this trial ran (resumed run)"


# --- the sweep -----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepSettings:
    """What a sweep runs.

    Attributes:
        trials: Trials in total (a resumed sweep counts the earlier ones).
        scenes: Names of the tuning scenes (``uola-train-N``).
        workers: Trials in flight at once.
        engine: "ray" or "processes".
        address: Ray cluster address; None: Ray on this machine.
        seed: Sampler seed.
        population: NSGA-II population size.
        predictor: Forecasts of the trials.
        options: Solver options.
        extra_trials: Weight sets enqueued after the references (e.g. to check a particular set).
        planning: Planning options of every run, (name, value) pairs
            (:func:`~casadi_hri.studies.tuning_objectives.with_planning`); empty: the scenes' own.
    """

    trials: int
    scenes: tuple[str, ...]
    workers: int = 2
    engine: str = "ray"
    address: str | None = None
    seed: int = 0
    population: int = POPULATION
    predictor: str = PREDICTOR
    options: SolverOptions = SolverOptions()
    extra_trials: tuple[Mapping[str, float], ...] = ()
    planning: PlanningOptions = ()

    def __post_init__(self) -> None:
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or not 1 <= self.trials <= MAX_TRIALS:
            raise ConfigError(f"trials = {self.trials!r}; expected an integer in 1..{MAX_TRIALS}")
        if not 1 <= len(self.scenes) <= MAX_SCENES:
            raise ConfigError(f"{len(self.scenes)} scenes; expected 1..{MAX_SCENES}")
        if isinstance(self.population, bool) or not isinstance(self.population, int) or self.population < 2:
            raise ConfigError(f"population = {self.population!r}; expected an integer >= 2")
        object.__setattr__(self, "planning", tuple((str(name), value) for name, value in self.planning))
        replace_options((ProblemSpec(), PlannerSettings(), SimSettings()), self.planning)  # names, kinds, values

    def study_name(self) -> str:
        """A name that changes with everything a trial's values depend on (so a resume never mixes sweeps)."""
        key = json.dumps(
            [self.scenes, self.predictor, repr(self.options), WEIGHT_RANGES, list(OBJECTIVES), repr(self.planning)]
        )
        return "tune-" + hashlib.sha256(key.encode()).hexdigest()[:12]


def tuning_scenes(data_dir: Path, count: int) -> tuple[str, ...]:
    """``count`` uola/train scenes, evenly spaced over the usable recordings (``uola-train-N`` names).

    Raises:
        ConfigError: If ``count`` is outside 1..(number of usable recordings).
    """
    usable = calibration_scenes(data_dir)
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= len(usable):
        raise ConfigError(f"scenes = {count!r}; expected an integer in 1..{len(usable)} (usable uola/train recordings)")
    picks = np.unique(np.round(np.linspace(0, len(usable) - 1, count)).astype(int))
    return tuple(f"uola-train-{usable[index]}" for index in picks)


def _optuna():
    try:
        import optuna
    except ImportError:
        raise ConfigError("casadi-hri tune needs Optuna and Ray: pip install '.[sweep]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _open_study(settings: SweepSettings, journal: Path, reference_sets: Mapping[str, Mapping[str, float]]):
    """Create or resume the study; a new one gets the reference and extra weight sets enqueued."""
    optuna = _optuna()
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    journal.parent.mkdir(parents=True, exist_ok=True)
    storage = JournalStorage(JournalFileBackend(str(journal)))
    sampler = optuna.samplers.NSGAIISampler(population_size=settings.population, seed=settings.seed)
    study = optuna.create_study(
        study_name=settings.study_name(),
        storage=storage,
        directions=list(OBJECTIVES.values()),
        sampler=sampler,
        load_if_exists=True,
    )
    if not study.trials:
        for name, weights in reference_sets.items():
            study.enqueue_trial(dict(weights), user_attrs={"reference": name})
        for weights in settings.extra_trials:
            study.enqueue_trial(dict(weights), user_attrs={"reference": ""}, skip_if_exists=False)
    for trial in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study._storage.set_trial_user_attr(trial._trial_id, "error", INTERRUPTED)
        study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
    return study


def _progress(done: int, failed: int, total: int, start: float, front: int) -> str:
    elapsed = time.perf_counter() - start
    bar = "#" * round(20 * done / total)
    return f"[{bar:<20}] {done}/{total} trials ({failed} failed), front {front}, elapsed {elapsed:.0f} s"


def sweep(
    settings: SweepSettings,
    data_dir: Path,
    journal: Path,
    log: Callable[[str], None] = print,
    trial_fn: Callable[..., dict] = run_trial,
):
    """Run (or resume) the sweep until the study holds ``settings.trials`` finished trials.

    Args:
        settings: What to run.
        data_dir: The shared data folder.
        journal: The study's journal file (created, or resumed when it exists).
        log: Where progress lines go.
        trial_fn: The trial task (module-level, picklable); :func:`run_trial`.

    Returns:
        (the Optuna study, wall time of this run [s], trials finished in this run).
    """
    optuna = _optuna()
    references = {name: load_weight_set(name).weights for name in REFERENCES}
    study = _open_study(settings, journal, references)
    finished_states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)

    def finished() -> list:
        trials = study.get_trials(deepcopy=False, states=finished_states)
        return [trial for trial in trials if trial.user_attrs.get("error") != INTERRUPTED]

    done_before = count = len(finished())
    start = time.perf_counter()
    running: dict[int, object] = {}
    with Engine(settings.engine, settings.workers, settings.address) as engine:
        while True:
            while len(running) < settings.workers and count + len(running) < settings.trials:
                trial = study.ask()
                weights = {term: trial.suggest_float(term, *WEIGHT_RANGES[term], log=True) for term in TERM_NAMES}
                running[trial.number] = trial
                args = (weights, settings.scenes, str(data_dir), settings.predictor, settings.options)
                args += (settings.planning,)
                engine.submit(trial.number, trial_fn, *args)
            if not running:
                break
            outcome = engine.next_done()
            trial = running.pop(outcome.key)
            count += 1
            trial.set_user_attr("finished_at", time.perf_counter() - start)
            if outcome.error:
                trial.set_user_attr("error", outcome.error)
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
                log(f"trial {outcome.key} failed (recorded, the sweep goes on): {outcome.error}")
            else:
                trial.set_user_attr("per_scene", outcome.value["per_scene"])
                trial.set_user_attr("seconds", outcome.value["seconds"])
                study.tell(trial, [outcome.value["values"][name] for name in OBJECTIVES])
            failed = sum(t.state == optuna.trial.TrialState.FAIL for t in finished())
            log(_progress(count, failed, settings.trials, start, len(study.best_trials)))
    return study, time.perf_counter() - start, count - done_before


# --- outputs -------------------------------------------------------------------------------------------------------
def _trial_record(trial) -> dict:
    values = dict(zip(OBJECTIVES, trial.values, strict=True)) if trial.values else None
    return {
        "number": trial.number,
        "state": trial.state.name,
        "weights": dict(trial.params),
        "values": values,
        "reference": trial.user_attrs.get("reference", ""),
        "error": trial.user_attrs.get("error", ""),
        "seconds": trial.user_attrs.get("seconds"),
        "finished_at": trial.user_attrs.get("finished_at"),
        "per_scene": trial.user_attrs.get("per_scene"),
    }


def plot_front(records: Sequence[dict], front: Sequence[int], chosen: int, path: Path, command: str) -> None:
    """Pairwise trade-offs of the objectives: every completed trial, the Pareto front, the references and the pick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(OBJECTIVES)
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    complete = [r for r in records if r["values"]]
    columns = math.ceil(len(pairs) / 3)
    fig, axes = plt.subplots(3, columns, figsize=(4 * columns, 11))
    for ax in axes.ravel()[len(pairs) :]:
        ax.set_visible(False)
    for ax, (a, b) in zip(axes.ravel(), pairs, strict=False):
        ax.scatter([r["values"][a] for r in complete], [r["values"][b] for r in complete], s=8, c="0.75", label="trial")
        on_front = [r for r in complete if r["number"] in front]
        ax.scatter(
            [r["values"][a] for r in on_front], [r["values"][b] for r in on_front], s=14, c="tab:red", label="front"
        )
        for r in complete:
            if r["reference"]:
                ax.scatter(r["values"][a], r["values"][b], marker="s", s=60, label=r["reference"], edgecolor="k")
            if r["number"] == chosen:
                ax.scatter(r["values"][a], r["values"][b], marker="*", s=220, c="gold", edgecolor="k", label=TUNED)
        ax.set(xlabel=objective_label(a), ylabel=objective_label(b))
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", fontsize=8)
    fig.suptitle(f"Weight sweep on uola/train scenes: pairwise trade-offs ({command})", fontsize=9)
    fig.tight_layout(rect=(0, 0, 0.95, 0.96))
    save_figure(fig, path, dpi=100, metadata={"Description": f"Made by: {command}", "Software": "casadi_hri"})
    plt.close(fig)


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` made.

    Attributes:
        tuned: The chosen weight set (also written to the weights folder).
        chosen: Its trial record.
        front: Trial numbers of the Pareto front.
        records: Every trial, as written to the JSON.
        wall_time: Wall time of this run [s].
        trials_run: Trials finished in this run.
    """

    tuned: WeightSet
    chosen: dict
    front: tuple[int, ...]
    records: tuple[dict, ...]
    wall_time: float
    trials_run: int


def steady_rate(records: Sequence[dict], run_seconds: float) -> float:
    """Trials per minute of a run once its workers are up: (n − 1) / (last − first finish time) × 60, over the
    trials this run finished (``finished_at`` <= ``run_seconds``); NaN with fewer than 2."""
    times = sorted(r["finished_at"] for r in records if r.get("finished_at") is not None)
    times = [t for t in times if t <= run_seconds + 1e-9]
    return 60.0 * (len(times) - 1) / (times[-1] - times[0]) if len(times) >= 2 and times[-1] > times[0] else math.nan


def tune(
    settings: SweepSettings,
    data_dir: Path,
    out_dir: Path,
    command: str,
    weights_dir: Path = WEIGHTS_DIR,
    log: Callable[[str], None] = print,
    trial_fn: Callable[..., dict] = run_trial,
) -> TuneResult:
    """Run (or resume) the sweep, pick one front point and store it as the weight set ``tuned``.

    Writes ``<out_dir>/tune_front.json`` (every trial, the front, the pick), ``tune_pareto.png``, ``tune.md`` and
    the journal ``<out_dir>/tune_study.journal`` (what a resumed run continues), and ``<weights_dir>/tuned.toml``.

    Raises:
        ConfigError: If no trial completed.
    """
    out_dir = Path(out_dir)
    study, wall_time, trials_run = sweep(settings, data_dir, out_dir / STUDY_FILE, log, trial_fn)
    records = [_trial_record(trial) for trial in study.trials if trial.state.name in ("COMPLETE", "FAIL")]
    front_trials = study.best_trials
    if not front_trials:
        raise ConfigError(f"no trial completed out of {len(records)}; errors: {[r['error'] for r in records][:3]}")
    by_number = {r["number"]: r for r in records}
    references = {r["reference"]: r["values"] for r in records if r["reference"] and r["values"]}
    front_values = [by_number[t.number]["values"] for t in front_trials]
    index, rule = choose(front_values, references)
    chosen = by_number[front_trials[index].number]
    front = tuple(t.number for t in front_trials)
    tuned = WeightSet(
        name=TUNED,
        weights={term: chosen["weights"][term] for term in TERM_NAMES},
        command=command,
        data_dir=str(data_dir),
        description=f"trial {chosen['number']} of the NSGA-II sweep ({out_dir / 'tune_front.json'}): {rule}",
        extra={
            "objectives_on_tuning_scenes": chosen["values"],
            "tuning": {"scenes": list(settings.scenes), **_planning_table(settings.planning)},
        },
    )
    write_weight_set(tuned, weights_dir)
    completed = [r for r in records if r["state"] == "COMPLETE"]
    failed = [r for r in records if r["state"] == "FAIL"]
    payload = {
        "schema": SCHEMA,
        "command": command,
        "data_dir": str(data_dir),
        "machine": machine_description(),
        "engine": settings.engine,
        "workers": settings.workers,
        "scenes": list(settings.scenes),
        "predictor": settings.predictor,
        "planning": dict(settings.planning),
        "weight_ranges": WEIGHT_RANGES,
        "objectives": OBJECTIVES,
        "sampler": {"name": "NSGAIISampler", "population": settings.population, "seed": settings.seed},
        "rule": rule,
        "front": list(front),
        "chosen": chosen["number"],
        "wall_time_s_this_run": wall_time,
        "trials_this_run": trials_run,
        "steady_trials_per_min_this_run": steady_rate(records[-trials_run:] if trials_run else [], wall_time),
        "trials": records,
    }
    atomic_write(out_dir / "tune_front.json", json.dumps(payload, indent=1) + "\n")
    plot_front(records, front, chosen["number"], out_dir / "tune_pareto.png", command)
    atomic_write(out_dir / "tune.md", _markdown(payload, completed, failed, references, chosen))
    log(f"wrote {out_dir / 'tune_front.json'}, tune_pareto.png, tune.md and {weights_dir / 'tuned.toml'}")
    return TuneResult(tuned, chosen, front, tuple(records), wall_time, trials_run)


def _planning_table(planning: PlanningOptions) -> dict[str, list[str]]:
    """The sweep's planning options for the weight-set file (``planning = ["separation=true", ...]``), or none."""
    return {"planning": [f"{name}={json.dumps(value)}" for name, value in planning]} if planning else {}


def _markdown(payload: dict, completed: list, failed: list, references: Mapping, chosen: dict) -> str:
    rate = 60.0 * payload["trials_this_run"] / payload["wall_time_s_this_run"] if payload["wall_time_s_this_run"] else 0
    shown = {
        **{name: values for name, values in references.items()},
        f"{TUNED} (trial {chosen['number']})": chosen["values"],
    }
    rows = pipe_table(
        ["weights", *(objective_label(name) for name in OBJECTIVES)],
        ([name, *(f"{values[o]:.4g}" for o in OBJECTIVES)] for name, values in shown.items()),
    )
    errors = sorted({r["error"] for r in failed})
    lines = [
        f"<!-- Made by: {payload['command']}; data folder: {payload['data_dir']} -->",
        f"# Weight sweep (NSGA-II on {payload['engine']}): {len(completed)} completed, {len(failed)} failed trials",
        "",
        f"- Scenes ({len(payload['scenes'])}, uola/train): {', '.join(payload['scenes'])}; predictor "
        f"{payload['predictor']!r} (constant velocity; its noise fitted on uola/train); planning options: "
        + (", ".join(f"{k}={json.dumps(v)}" for k, v in payload["planning"].items()) or "the scenes' own")
        + ".",
        "- Objectives: intrusion, gaze_mean, leg_goal, nom and task_time of the NMPC without the monitor (the paper "
        "protocol's fixed window count); time_lost (protective-stop + slowed time [s]) and contact_frames (100 Hz "
        "frames with separation < 0) of the NMPC run until the goal under the speed-and-separation monitor (time "
        "limit included; casadi_hri.studies.tuning_objectives says why not the task-time difference).",
        "- Weights log-uniform over: "
        + ", ".join(f"{t} [{lo:g}, {hi:g}]" for t, (lo, hi) in payload["weight_ranges"].items())
        + ".",
        f"- This run: {payload['trials_this_run']} trials in {payload['wall_time_s_this_run']:.0f} s "
        f"({rate:.1f} trials/min including the start of Ray and its workers; "
        f"{payload['steady_trials_per_min_this_run']:.1f} trials/min from the first finished trial to the last), "
        f"{payload['workers']} workers; machine {payload['machine']} (shared with other engineers: loaded).",
        f"- Pareto front: {len(payload['front'])} trials. Pick: {payload['rule']}.",
        f"- Failed trials: {len(failed)}" + (f" ({'; '.join(errors)})" if errors else "") + ".",
        "",
        "Means over the tuning scenes (the references are trials 0 and 1 of the sweep):",
        "",
        *rows,
        "",
        "Chosen weights: " + ", ".join(f"{t} {chosen['weights'][t]:.4g}" for t in TERM_NAMES) + ".",
        "",
    ]
    return "\n".join(lines)
