"""``casadi-hri eval``, ``calibrate``, ``tune``, ``train-predictor`` and ``bench``: the studies behind the stored
weights, models and result pages."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from casadi_hri.commands import stderr_line
from casadi_hri.exceptions import ConfigError
from casadi_hri.storage import check_outputs


def cmd_eval(args: argparse.Namespace) -> int:
    """``eval``: read the stored weight sets (never fit) and run the paper table or a scene set."""
    from casadi_hri.core.solver import SolverOptions
    from casadi_hri.sim.scenario import PAPER_SCENES
    from casadi_hri.studies.evaluation import load_weight_sets, paper_table, uola_dev
    from casadi_hri.studies.report import paper_files, uola_files

    if args.only is not None and args.scenes != "uola-dev":
        raise ConfigError("--only selects UOLA dev scenes: use it with --scenes uola-dev")
    check_outputs(args.out_dir, paper_files(PAPER_SCENES) if args.paper else uola_files(args.scenes))  # before runs
    weight_sets = load_weight_sets(args.weights_set)
    options = SolverOptions(backend=args.solver)
    common = {
        "compiled": not args.interpreted,
        "log": stderr_line,
        "weight_sets": weight_sets,
        "monitored": not args.no_monitored,
    }
    if args.paper:
        paper_table(args.data_dir, args.out_dir, options, **common)
    else:
        uola_dev(
            args.data_dir,
            args.out_dir,
            args.predictor,
            args.jobs,
            options,
            engine=args.engine,
            address=args.address,
            scenes=args.only,
            scene_set=args.scenes,
            **common,
        )
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Calibrate the weights on uola/train; write the table of scales and weights and the weight set ``calibrated``."""
    from casadi_hri.studies.calibration import calibrate
    from casadi_hri.studies.calibration_report import markdown, write_calibration
    from casadi_hri.studies.weight_sets import CALIBRATED, WEIGHTS_DIR

    check_outputs(args.out.parent, (args.out.name, args.out.with_suffix(".json").name))  # before the calibration
    check_outputs(WEIGHTS_DIR, (f"{CALIBRATED}.toml",))
    calibration = calibrate(args.data_dir, log=print)
    weight_set = write_calibration(calibration, args.out, data_dir=args.data_dir)
    print(markdown(calibration))
    print(f"wrote {args.out}, {args.out.with_suffix('.json')} and the weight set {weight_set}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """``tune``: the NSGA-II weight sweep on uola/train scenes (studies.tuning); stores the weight set ``tuned``."""
    from casadi_hri.studies.tuning import STUDY_FILE, SweepSettings, tune, tuning_scenes
    from casadi_hri.studies.weight_sets import TUNED, WEIGHTS_DIR

    check_outputs(args.out_dir, ("tune_front.json", "tune_pareto.png", "tune.md", STUDY_FILE))  # before the sweep
    check_outputs(WEIGHTS_DIR, (f"{TUNED}.toml",))
    command = (
        f"casadi-hri tune --data-dir {args.data_dir} --trials {args.trials} --scenes {args.scenes} "
        f"--workers {args.workers} --engine {args.engine} --population {args.population} --seed {args.seed} "
        f"--out-dir {args.out_dir}"
        + (f" --address {args.address}" if args.address else "")
        + "".join(f" --planner {name}={json.dumps(value)}" for name, value in args.planner)
    )
    settings = SweepSettings(
        trials=args.trials,
        scenes=tuning_scenes(args.data_dir, args.scenes),
        workers=args.workers,
        engine=args.engine,
        address=args.address,
        seed=args.seed,
        population=args.population,
        planning=tuple(args.planner),
    )
    result = tune(settings, args.data_dir, args.out_dir, command, log=stderr_line)
    rate = 60.0 * result.trials_run / result.wall_time if result.wall_time else 0.0
    print(
        f"{result.trials_run} trials in {result.wall_time:.0f} s ({rate:.1f} trials/min); front {len(result.front)}; "
        f"tuned = trial {result.chosen['number']}: "
        + ", ".join(f"{term} {value:.4g}" for term, value in result.tuned.weights.items())
    )
    return 0


def cmd_train_predictor(args: argparse.Namespace) -> int:
    """Train (or load from the cache) a learned predictor and print its model file, size and training time."""
    import time

    from casadi_hri.human.prediction import cached_predictor, predictor_cache_path

    path = predictor_cache_path(args.kind, args.data_dir, args.seed)
    cached = path.is_file()
    start = time.perf_counter()
    cached_predictor(args.kind, args.data_dir, args.seed)
    elapsed = time.perf_counter() - start
    origin = "loaded from the cache" if cached else "trained"
    print(f"{args.kind} predictor {origin} in {elapsed:.1f} s: {path} ({path.stat().st_size / 1e3:.1f} kB)")
    return 0


def _bench_predict(args: argparse.Namespace) -> int:
    """``bench predict``: the prediction benchmark on uola/dev, written to ``--out``."""
    from casadi_hri.studies.prediction_bench import format_markdown, run_prediction_bench

    if args.data_dir is None:
        raise ConfigError("bench predict needs --data-dir (the shared data folder); got none")
    out = args.out or Path("results/prediction.md")
    check_outputs(out.parent, (out.name,))  # before the benchmark
    horizons = (0.25, 0.5, 1.0, 1.25)
    result = run_prediction_bench(args.data_dir, out, horizons, args.seed)
    print(format_markdown(result, horizons), end="")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """``bench [solver|predict]``: the solver benchmark (bench.py) or the prediction benchmark."""
    if args.what == "predict":
        return _bench_predict(args)
    from casadi_hri.studies.bench_report import BENCH_FILES, PEOPLE_FILES, people_bench, solver_bench

    if args.people:
        check_outputs(args.out_dir, PEOPLE_FILES)  # before the benchmark
        return people_bench(args.data_dir, args.out_dir, args.repeats, args.flags, args.windows)
    if not args.quick:  # --quick prints and writes nothing
        check_outputs(args.out_dir, BENCH_FILES)  # before the benchmark
    return solver_bench(args.data_dir, args.out_dir, args.repeats, args.flags, args.windows, args.quick)
