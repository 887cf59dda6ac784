"""The ``casadi-hri`` command line: run, codegen, replay, eval, calibrate, tune, bench, train-predictor.

User mistakes (a :class:`CasadiHriError`) print one line on stderr and exit with status 2, never a traceback.
Warnings (the library's ``casadi_hri`` logger, and a degraded run) print one line each, ``casadi-hri: warning: ...``.
A ``run`` whose goal was not reached warns; one in which more than :data:`MAX_FALLBACK_SHARE` of the windows fell
back (their solve or prediction failed) warns and exits with status 1, after writing its result.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from casadi_hri.exceptions import CasadiHriError, ConfigError
from casadi_hri.progress import activity, write
from casadi_hri.version import __version__

MAX_FALLBACK_SHARE = 0.5  # a run whose windows fell back more often than this exits with status 1
log = logging.getLogger("casadi_hri")

# codegen.DEFAULT_FLAGS, written out so that --help does not import CasADi (a test keeps the two equal).
CALIBRATE_OUT = Path("results/calibrated_weights.md")
FLAGS_HELP = 'compiler flags, e.g. --flags "-O2 -g" (default: -O3 -march=native, see results/codegen_flags.md)'
HOST_HELP = "address the viewer's web server listens on (default: 127.0.0.1, this machine only)"
# solver.BACKENDS (+ the real-time-iteration mode) and solver.DEFAULT_BACKEND, written out for the same reason (a
# test keeps them equal).
SOLVER_CHOICES = ("ipopt", "fatrop", "rti")
DEFAULT_SOLVER = "fatrop"
SOLVER_HELP = "NLP solver (default: fatrop; ipopt for the reference; rti: --rti-steps SQP steps per window)"


# --- validators for numeric and structured options -----------------------------------------------------------
def _integer_at_least(minimum: int, what: str) -> Callable[[str], int]:
    """An argparse type: an integer >= minimum, described as ``what`` in the error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected a {what} integer, got {text!r}")
        return value

    return parse


_positive_int = _integer_at_least(1, "positive")
_non_negative_int = _integer_at_least(0, "non-negative")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text!r}")
    return value


def _weights(text: str) -> dict[str, float]:
    """Parse ``k=v,k=v`` into weights by name (names are checked against the terms later)."""
    weights = {}
    for item in filter(None, text.split(",")):
        name, sep, value = item.partition("=")
        try:
            weights[name.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"weights must look like name=value,...; got {item!r}") from None
        if not sep or not math.isfinite(weights[name.strip()]) or weights[name.strip()] < 0:
            raise argparse.ArgumentTypeError(f"weights must look like name=value with value >= 0; got {item!r}")
    return weights


def _names(text: str) -> tuple[str, ...]:
    """Comma-separated names, e.g. ``paper,calibrated``."""
    names = tuple(name.strip() for name in text.split(",") if name.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated names such as paper,calibrated; got {text!r}")
    return names


def _flags(text: str) -> tuple[str, ...]:
    """Compiler flags separated by spaces; each must start with '-'."""
    flags = tuple(text.split())
    bad = [f for f in flags if not f.startswith("-")]
    if not flags or bad:
        raise argparse.ArgumentTypeError(f"compiler flags must look like -O2 -march=native; got {text!r}")
    return flags


def _existing_dir(text: str) -> Path:
    path = Path(text)
    if not os.path.isdir(path):  # False, not an error, for a name too long for the file system
        raise argparse.ArgumentTypeError(f"data folder {text!r} does not exist")
    return path


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"casadi-hri: error: {message}\n")
        sys.exit(2)


# --- subcommands ------------------------------------------------------------------------------------------------
def _solver_options(args: argparse.Namespace):
    """The SolverOptions of ``--solver`` (``rti``: fatrop for the converged windows, ``--rti-steps`` SQP steps)."""
    from casadi_hri.core.solver import SolverOptions

    if args.solver == "rti":
        return SolverOptions(backend="fatrop", rti_steps=args.rti_steps)
    return SolverOptions(backend=args.solver)


def _window_solver(args: argparse.Namespace, scenario):
    """The window solver of ``run``: compiled (cached) unless ``--no-codegen``."""
    from casadi_hri.core.codegen import make_solver
    from casadi_hri.core.problem import Problem

    problem = Problem(scenario.robot, scenario.spec)
    if args.no_codegen:
        return make_solver(problem, _solver_options(args), codegen=False)
    with activity("compiling the solver (first use of this structure; cached afterwards)"):
        return make_solver(problem, _solver_options(args), flags=args.flags, compiler=args.compiler, progress=write)


def _cmd_run(args: argparse.Namespace) -> int:
    from casadi_hri.sim.scenario import load_scenario, run_scenario
    from casadi_hri.storage import check_target

    if args.out is not None:
        check_target(args.out)  # before the run, not after it

    scenario = load_scenario(
        args.scenario,
        args.data_dir,
        robot=args.robot,
        predictor=args.predictor,
        weights=args.weights,
        clamp_start=args.clamp_start or None,
        monitor=not args.no_monitor,
    )
    print(f"scenario {scenario.name}: {scenario.description}")
    print(
        f"robot {scenario.robot.name} ({scenario.robot.nq} joints), N={scenario.spec.horizon}, "
        f"dt={scenario.spec.dt} s, replan every {scenario.loop.replan_every} knots"
    )
    solver = _window_solver(args, scenario)
    kind = "interpreted (SX)" if args.no_codegen else "compiled"
    rti = f" RTI, {solver.options.rti_steps} SQP steps per window" if solver.options.rti_steps else ""
    print(f"solver: {kind} {solver.options.backend}{rti}")
    viewer = None
    if args.viz:
        from casadi_hri.viz.live import LiveViewer

        viewer = LiveViewer(scenario.robot, scenario.task.to_dict(), scenario.spec.human_joints, host=args.host)
    print(f"{'window':>6} {'t [s]':>7} {'latency [ms]':>13} {'iter':>5}  status / fallback")

    def report(record, q) -> None:
        fallback = "" if record.fallback == "none" else f" -> {record.fallback}"
        print(
            f"{record.knot // scenario.loop.replan_every:>6} {record.time:>7.2f} {1e3 * record.latency:>13.2f} "
            f"{record.iterations:>5}  {record.status}{fallback}",
            flush=True,
        )
        if viewer is not None:
            viewer.update(record, q)

    result = run_scenario(scenario, on_window=report, solver=solver)
    lat = 1e3 * result.latencies
    task = result.task
    if len(lat):
        print(f"latency [ms]: median {np.median(lat):.2f}, max {np.max(lat):.2f} over {len(lat)} replans")
    else:
        print("no replan: the start already satisfies the goal")
    print(
        f"final EE position error {1e3 * result.metrics['final_position_error']:.2f} mm, "
        f"orientation error {result.metrics['final_orientation_error']:.4f} rad "
        f"(goal {np.round(task['goal_pos'], 3).tolist()} m)"
    )
    from casadi_hri.metrics.paper import CLEARANCE_DEFINITION, SEPARATION_DEFINITION

    knots = f"at the {len(result.times)} executed knots"
    print(f"min clearance  {result.metrics['min_point_distance']:.3f} m {knots} ({CLEARANCE_DEFINITION})")
    print(f"min separation {result.metrics['min_separation']:+.3f} m {knots} ({SEPARATION_DEFINITION})")
    if args.out:
        result.save(args.out)
        print(f"wrote {args.out}")
    status = _report_degradation(result, scenario.loop)
    if viewer is not None:
        from casadi_hri.viz.live import keep_serving, send
        from casadi_hri.viz.replay import build_scene

        viewer.vis.delete()
        send(viewer.vis, build_scene(result, args.data_dir).commands)
        try:
            keep_serving(viewer.vis)
        except KeyboardInterrupt:
            print("stopped")
    return status


def _report_degradation(result, loop) -> int:
    """Warn when the run did not reach its goal or fell back in too many windows; the exit status (0 or 1)."""
    fell_back = sum(record.fallback != "none" for record in result.replans)
    share = fell_back / len(result.replans) if result.replans else 0.0
    position, rotation = result.metrics["final_position_error"], result.metrics["final_orientation_error"]
    if not (position <= loop.goal_tolerance and rotation <= loop.rot_tolerance):
        log.warning(
            f"the goal was not reached: EE {1e3 * position:.1f} mm from the goal (tolerance "
            f"{1e3 * loop.goal_tolerance:.1f} mm), orientation error {rotation:.3f} rad "
            f"(tolerance {loop.rot_tolerance} rad)"
        )
    if share > MAX_FALLBACK_SHARE:
        log.warning(
            f"{fell_back} of {len(result.replans)} windows ({100 * share:.0f}%) fell back (solve or prediction "
            f"failed; the limit is {100 * MAX_FALLBACK_SHARE:.0f}%): exit status 1"
        )
        return 1
    return 0


def _cmd_codegen(args: argparse.Namespace) -> int:
    """Build (or find in the cache) a compiled solver and print its key, path, size, C lines and compile time."""
    import time

    from casadi_hri.core.codegen import build_artifact, load_nlpsol, synthetic_problem
    from casadi_hri.core.problem import Problem
    from casadi_hri.core.solver import SolverOptions
    from casadi_hri.sim.scenario import load_scenario

    shape = {"--horizon": (args.horizon, 5), "--dt": (args.dt, 0.25), "--human-joints": (args.human_joints, 11)}
    if args.robot:
        horizon, dt, joints = (default if value is None else value for value, default in shape.values())
        problem = synthetic_problem(args.robot, horizon, dt, joints, args.data_dir)
    else:
        given = [name for name, (value, _) in shape.items() if value is not None]
        if given:
            raise ConfigError(f"{', '.join(given)}: only with --robot; a scenario fixes its own N, dt and human joints")
        scenario = load_scenario(args.scenario or "default", args.data_dir, clamp_start=True)
        problem = Problem(scenario.robot, scenario.spec)
    spec = problem.spec
    print(
        f"structure: {problem.robot.name} ({problem.robot.nq} joints), N={spec.horizon}, dt={spec.dt} s, "
        f"{len(spec.human_joints)} human joints, solver {args.solver}"
    )
    options = SolverOptions(backend=args.solver)
    with activity("compiling the solver"):
        artifact, built = build_artifact(
            problem, options, flags=args.flags, compiler=args.compiler, progress=write, force=args.force
        )
    start = time.perf_counter()
    load_nlpsol(problem, options, artifact)
    load_time = time.perf_counter() - start
    print(f"key:          {artifact.key}")
    print(f"path:         {artifact.path}")
    print(f"size:         {artifact.size / 1e6:.2f} MB")
    print(f"C lines:      {artifact.c_lines}")
    print(f"compiler:     {artifact.compiler} {' '.join(artifact.flags)} ({artifact.compiler_version})")
    origin = "built now" if built else "from the cache (built earlier)"
    print(f"compile time: {artifact.compile_time:.1f} s, generate {artifact.generate_time:.1f} s, {origin}")
    print(f"load time:    {1e3 * load_time:.1f} ms")
    return 0


def _log(message: str) -> None:
    sys.stderr.write(message + "\n")
    sys.stderr.flush()


def _cmd_eval(args: argparse.Namespace) -> int:
    """``eval``: read the stored weight sets (never fit) and run the paper table or a scene set."""
    from casadi_hri.core.solver import SolverOptions
    from casadi_hri.studies.evaluation import load_weight_sets, paper_table, uola_dev

    weight_sets = load_weight_sets(args.weights_set)
    options = SolverOptions(backend=args.solver)
    if args.paper:
        paper_table(
            args.data_dir,
            args.out_dir,
            options,
            compiled=not args.interpreted,
            log=_log,
            weight_sets=weight_sets,
            monitored=not args.no_monitored,
        )
    else:
        uola_dev(
            args.data_dir,
            args.out_dir,
            args.predictor,
            args.jobs,
            options,
            compiled=not args.interpreted,
            log=_log,
            weight_sets=weight_sets,
            engine=args.engine,
            address=args.address,
            monitored=not args.no_monitored,
        )
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    """Calibrate the weights on uola/train; write the table of scales and weights and the weight set ``calibrated``."""
    from casadi_hri.studies.calibration import calibrate, markdown, write_calibration

    calibration = calibrate(args.data_dir, log=print)
    weight_set = write_calibration(calibration, args.out, data_dir=args.data_dir)
    print(markdown(calibration))
    print(f"wrote {args.out}, {args.out.with_suffix('.json')} and the weight set {weight_set}")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    """``tune``: the NSGA-II weight sweep on uola/train scenes (studies.tuning); stores the weight set ``tuned``."""
    from casadi_hri.studies.tuning import SweepSettings, tune, tuning_scenes

    command = (
        f"casadi-hri tune --data-dir {args.data_dir} --trials {args.trials} --scenes {args.scenes} "
        f"--workers {args.workers} --engine {args.engine} --population {args.population} --seed {args.seed} "
        f"--out-dir {args.out_dir}" + (f" --address {args.address}" if args.address else "")
    )
    settings = SweepSettings(
        trials=args.trials,
        scenes=tuning_scenes(args.data_dir, args.scenes),
        workers=args.workers,
        engine=args.engine,
        address=args.address,
        seed=args.seed,
        population=args.population,
    )
    result = tune(settings, args.data_dir, args.out_dir, command, log=_log)
    rate = 60.0 * result.trials_run / result.wall_time if result.wall_time else 0.0
    print(
        f"{result.trials_run} trials in {result.wall_time:.0f} s ({rate:.1f} trials/min); front {len(result.front)}; "
        f"tuned = trial {result.chosen['number']}: "
        + ", ".join(f"{term} {value:.4g}" for term, value in result.tuned.weights.items())
    )
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from casadi_hri.sim.result import load_result
    from casadi_hri.viz.live import serve
    from casadi_hri.viz.page import check_output_file, check_result_file, write_html
    from casadi_hri.viz.replay import build_scene

    if args.html is not None:
        check_output_file(args.html)
    scene = build_scene(load_result(check_result_file(args.result)), args.data_dir, args.speed)
    for note in scene.notes:
        print(f"note: {note}")
    if args.html:
        size = write_html(scene, args.html)
        print(f"wrote {args.html} ({size / 1e6:.1f} MB, {scene.frames} frames, {scene.duration:.2f} s)")
    if args.serve or not args.html:
        try:
            serve(scene, host=args.host)
        except KeyboardInterrupt:
            print("stopped")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    """Write a result's trajectories and replans as CSV files with headers."""
    from casadi_hri.export import export_csv
    from casadi_hri.sim.result import load_result
    from casadi_hri.viz.page import check_result_file

    for path in export_csv(load_result(check_result_file(args.result)), args.csv):
        print(f"wrote {path}")
    return 0


def _cmd_train_predictor(args: argparse.Namespace) -> int:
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
    horizons = (0.25, 0.5, 1.0, 1.25)
    result = run_prediction_bench(args.data_dir, args.out or Path("results/prediction.md"), horizons, args.seed)
    print(format_markdown(result, horizons), end="")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    """``bench [solver|predict]``: the solver benchmark (bench.py) or the prediction benchmark."""
    if args.what == "predict":
        return _bench_predict(args)
    from casadi_hri.studies.bench_report import solver_bench

    return solver_bench(args.data_dir, args.out_dir, args.repeats, args.flags, args.windows, args.quick)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``casadi-hri``."""
    parser = _Parser(prog="casadi-hri", description="Anticipatory human-aware motion planning (CasADi NMPC).")
    parser.add_argument("--version", action="version", version=f"casadi-hri {__version__}")
    parser.add_argument("--quiet", action="store_true", help="no progress bars (they are off anyway when not a TTY)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run the receding-horizon planner on a scenario")
    run.add_argument("--scenario", default="default", help="scenario name or TOML path (default: default)")
    run.add_argument("--robot", help="robot name (known: panda, ur5, xarm7, kinova, iiwa14) or any robot TOML path")
    run.add_argument("--data-dir", type=_existing_dir, help="the shared data folder (paper-N, uola-N, iiwa14)")
    run.add_argument("--predictor", choices=("recorded", "cv", "zero", "gmr"), help="human predictor")
    run.add_argument("--weights", type=_weights, help="override weights, e.g. distance=0,visibility=0")
    run.add_argument("--clamp-start", action="store_true", help="clamp a start outside the limits")
    run.add_argument(
        "--no-monitor", action="store_true", help="switch the speed-and-separation monitor off (recorded in the result)"
    )
    run.add_argument("--out", type=Path, help="write the result JSON here")
    run.set_defaults(func=_cmd_run)
    # [codegen subcommand + run --no-codegen/--solver: codegen.py]
    run.add_argument("--no-codegen", action="store_true", help="use the interpreted solver (SX, expanded)")
    run.add_argument("--solver", choices=SOLVER_CHOICES, default=DEFAULT_SOLVER, help=SOLVER_HELP)
    run.add_argument("--rti-steps", type=int, choices=(1, 2), default=2, help="SQP steps per window of --solver rti")
    run.add_argument("--flags", type=_flags, help=FLAGS_HELP)
    run.add_argument("--compiler", default="gcc", help="C compiler command (default: gcc)")
    gen = sub.add_parser("codegen", help="generate, compile and cache a compiled window solver")
    structure = gen.add_mutually_exclusive_group()
    structure.add_argument("--scenario", help="take the structure of this scenario (default: default)")
    structure.add_argument("--robot", help="or this robot, with --horizon, --dt and --human-joints")
    gen.add_argument("--horizon", type=_positive_int, help="with --robot: intervals N (default: 5)")
    gen.add_argument("--dt", type=_positive_float, help="with --robot: knot spacing [s] (default: 0.25)")
    gen.add_argument("--human-joints", type=_positive_int, help="with --robot: human joints (default: 11)")
    gen.add_argument(
        "--solver", choices=SOLVER_CHOICES[:2], default=DEFAULT_SOLVER, help="NLP solver (default: fatrop)"
    )
    gen.add_argument("--flags", type=_flags, help=FLAGS_HELP)
    gen.add_argument("--compiler", default="gcc", help="C compiler command (default: gcc)")
    gen.add_argument("--force", action="store_true", help="rebuild even when the cache holds a valid artifact")
    gen.add_argument("--data-dir", type=_existing_dir, help="the shared data folder (paper-N, uola-N, iiwa14)")
    gen.set_defaults(func=_cmd_codegen)
    # [bench subcommand: bench.py]
    # [train-predictor subcommand and bench predict: prediction.py]
    train = sub.add_parser("train-predictor", help="train a learned human predictor on uola/train (cached)")
    train.add_argument("--data-dir", type=_existing_dir, required=True, help="the shared data folder")
    train.add_argument("--kind", choices=("gmr", "cv", "zero"), default="gmr", help="predictor (default: gmr)")
    train.add_argument("--seed", type=_non_negative_int, default=0, help="training seed (default: 0)")
    train.set_defaults(func=_cmd_train_predictor)
    bench = sub.add_parser("bench", help="benchmarks: solver latency (default) or human prediction (predict)")
    bench.add_argument("what", nargs="?", choices=("solver", "predict"), default="solver", help="what to benchmark")
    bench.add_argument("--data-dir", type=_existing_dir, help="the shared data folder (needed by predict)")
    bench.add_argument("--seed", type=_non_negative_int, default=0, help="predict: training seed")
    bench.add_argument("--out", type=Path, help="predict: markdown output (default: results/prediction.md)")
    bench.set_defaults(func=_cmd_bench)
    # bench solver options (bench.py)
    bench.add_argument("--out-dir", type=Path, default=Path("results"), help="solver: output folder (default: results)")
    bench.add_argument("--repeats", type=_positive_int, default=3, help="solver: runs of each scenario (default: 3)")
    bench.add_argument("--flags", type=_flags, help="solver: " + FLAGS_HELP)
    bench.add_argument("--windows", type=_positive_int, help="solver: plan only this many windows per scenario")
    bench.add_argument(
        "--quick", action="store_true", help="solver: compiled Ipopt and fatrop from the cache, one repeat (~10 s)"
    )
    # [replay subcommand + run --viz: replay.py]
    run.add_argument("--viz", action="store_true", help="show the plan live in Meshcat (127.0.0.1), then replay it")
    run.add_argument("--host", default="127.0.0.1", help=HOST_HELP)
    replay = sub.add_parser("replay", help="replay a result JSON in Meshcat (browser)")
    replay.add_argument("result", type=Path, help="the result JSON (casadi-hri run --out)")
    replay.add_argument("--html", type=Path, help="write one self-contained HTML file (opens offline)")
    replay.add_argument("--serve", action="store_true", help="serve on 127.0.0.1 until Ctrl-C (default without --html)")
    replay.add_argument("--host", default="127.0.0.1", help=HOST_HELP)
    replay.add_argument("--speed", type=_positive_float, default=1.0, help="playback speed (default: 1, real time)")
    replay.add_argument("--data-dir", type=_existing_dir, help="the shared data folder (for the iiwa14)")
    replay.set_defaults(func=_cmd_replay)
    export = sub.add_parser("export", help="write a result JSON's trajectories and replans as CSV files")
    export.add_argument("result", type=Path, help="the result JSON (casadi-hri run --out)")
    export.add_argument("--csv", type=Path, required=True, help="output folder (created when missing)")
    export.set_defaults(func=_cmd_export)
    # [eval subcommand: evaluation.py]
    evaluate = sub.add_parser("eval", help="NMPC vs full-horizon vs nominal: the paper table or the UOLA dev scenes")
    which = evaluate.add_mutually_exclusive_group(required=True)
    which.add_argument("--paper", action="store_true", help="the 4 paper scenarios -> results/paper_table.md")
    which.add_argument("--scenes", choices=("uola-dev",), help="a scene set run online -> results/uola_dev.md")
    evaluate.add_argument("--data-dir", type=_existing_dir, required=True, help="the shared data folder")
    evaluate.add_argument("--predictor", choices=("gmr", "cv", "recorded"), default="gmr", help="for --scenes")
    evaluate.add_argument("--jobs", type=_positive_int, default=1, help="scenes in parallel processes (--scenes)")
    evaluate.add_argument("--out-dir", type=Path, default=Path("results"), help="output folder (default: results)")
    evaluate.add_argument("--interpreted", action="store_true", help="do not use the compiled solver")
    evaluate.add_argument(
        "--solver", choices=SOLVER_CHOICES[:2], default=DEFAULT_SOLVER, help="NLP solver (default: fatrop)"
    )
    evaluate.add_argument(
        "--weights-set",
        type=_names,
        default=("paper", "calibrated"),
        help="stored weight sets of models/weights to run, comma-separated (default: paper,calibrated)",
    )
    evaluate.add_argument(
        "--engine", choices=("processes", "ray"), default="processes", help="where --jobs > 1 scenes run"
    )
    evaluate.add_argument("--address", help="with --engine ray: a Ray cluster address (default: Ray on this machine)")
    evaluate.add_argument(
        "--no-monitored", action="store_true", help="skip the columns under the speed-and-separation monitor"
    )
    evaluate.set_defaults(func=_cmd_eval)
    # [calibrate subcommand: calibration.py]
    calibrate = sub.add_parser(
        "calibrate", help="calibrate the weights on uola/train -> models/weights/calibrated.toml and results/"
    )
    calibrate.add_argument("--data-dir", type=_existing_dir, required=True, help="the shared data folder")
    calibrate.add_argument("--out", type=Path, default=CALIBRATE_OUT, help="markdown output (and .json beside it)")
    calibrate.set_defaults(func=_cmd_calibrate)
    # [tune subcommand: tuning.py]
    tune = sub.add_parser("tune", help="multi-objective weight sweep (NSGA-II on Ray) -> models/weights/tuned.toml")
    tune.add_argument("--data-dir", type=_existing_dir, required=True, help="the shared data folder")
    tune.add_argument("--trials", type=_positive_int, default=200, help="trials in total (default: 200)")
    tune.add_argument("--scenes", type=_positive_int, default=8, help="uola/train scenes per trial (default: 8)")
    tune.add_argument("--workers", type=_positive_int, default=2, help="trials in parallel (default: 2)")
    tune.add_argument("--engine", choices=("ray", "processes"), default="ray", help="where trials run (default: ray)")
    tune.add_argument("--address", help="a Ray cluster address (default: Ray on this machine)")
    tune.add_argument("--population", type=_positive_int, default=20, help="NSGA-II population (default: 20)")
    tune.add_argument("--seed", type=_non_negative_int, default=0, help="sampler seed (default: 0)")
    tune.add_argument("--out-dir", type=Path, default=Path("results"), help="output folder (default: results)")
    tune.set_defaults(func=_cmd_tune)
    return parser


class _WarningLine(logging.Handler):
    """Writes each warning of the ``casadi_hri`` logger as one line on the current stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        sys.stderr.write(f"casadi-hri: warning: {record.getMessage()}\n")


def join_option_values(argv: Sequence[str], options: Sequence[str] = ("--flags",)) -> list[str]:
    """``--flags -O2`` -> ``--flags=-O2``: argparse takes a value that starts with '-' for an option, so a value of
    these options is joined to it (unless it is itself a long option such as ``--solver``)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if arg in options and nxt is not None and nxt.startswith("-") and not re.fullmatch(r"--[\w-]+", nxt):
            out.append(f"{arg}={nxt}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``casadi-hri``; returns the exit status."""
    if not any(isinstance(handler, _WarningLine) for handler in log.handlers):
        log.addHandler(_WarningLine(logging.WARNING))
    from casadi_hri.progress import set_quiet
    from casadi_hri.provenance import set_command

    argv = join_option_values(sys.argv[1:] if argv is None else list(argv))
    previous = set_command(["casadi-hri", *argv])
    try:
        return _dispatch(argv)
    finally:
        set_command(previous)
        set_quiet(False)


def _dispatch(argv: list[str]) -> int:
    """Parse and run one command; user mistakes become one line on stderr and exit status 2."""
    from casadi_hri.progress import set_quiet

    args = build_parser().parse_args(argv)
    set_quiet(args.quiet)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except CasadiHriError as e:
        sys.stderr.write(f"casadi-hri: error: {e}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("casadi-hri: interrupted\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
