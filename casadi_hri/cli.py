"""The ``casadi-hri`` command line: run, codegen, replay, eval, calibrate, tune, bench, train-predictor.

User mistakes (a :class:`CasadiHriError`) print one line on stderr and exit with status 2, never a traceback.
Warnings (the library's ``casadi_hri`` logger, and a degraded run) print one line each, ``casadi-hri: warning: ...``.
This module holds the parser and the dispatch; the subcommands live in :mod:`casadi_hri.commands`.
Over 400 lines because the parser is one table: every subcommand's options with their checked argument types
(build_parser, 155 lines), beside the entry points (main, and console for the executable's exit).
"""

from __future__ import annotations

import argparse
import atexit
import logging
import math
import os
import re
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from casadi_hri.commands import printable
from casadi_hri.commands.results import cmd_export, cmd_replay
from casadi_hri.commands.ros2 import cmd_ros2
from casadi_hri.commands.run import cmd_codegen, cmd_run
from casadi_hri.commands.studies import cmd_bench, cmd_calibrate, cmd_eval, cmd_train_predictor, cmd_tune
from casadi_hri.exceptions import CasadiHriError
from casadi_hri.version import __version__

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
# Options that name a command's input files (no file the command writes may replace one) and input folders (none
# may land inside one).
INPUT_FILES = ("result", "scenario", "robot")
INPUT_FOLDERS = ("data_dir",)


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


def _at_most(parse: Callable[[str], float], limit: str) -> Callable[[str], float]:
    """An argparse type: ``parse`` (e.g. :func:`_positive_int`), then at most ``limit`` (a casadi_hri.limits name)."""

    def parse_bounded(text: str) -> float:
        from casadi_hri import limits

        value = parse(text)
        if value > getattr(limits, limit):
            raise argparse.ArgumentTypeError(
                f"{text} is beyond the limit {limit} = {getattr(limits, limit)} (casadi_hri/limits.py)"
            )
        return value

    return parse_bounded


_seed = _at_most(_non_negative_int, "MAX_SEED")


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


def _scene_numbers(text: str) -> tuple[int, ...]:
    """Comma-separated scene numbers, e.g. ``120,303`` (each checked against the scene set later)."""
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items or not all(re.fullmatch(r"[0-9]{1,9}", item) for item in items):
        raise argparse.ArgumentTypeError(f"expected comma-separated scene numbers such as 120,303; got {text!r}")
    return tuple(dict.fromkeys(int(item) for item in items))


def _ray_address(text: str) -> str:
    """A Ray cluster address (studies.engine.check_address), checked while parsing: before Ray starts."""
    from casadi_hri.studies.engine import check_address

    try:
        return check_address(text)
    except CasadiHriError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("--address ")) from None


def _planning_option(text: str) -> tuple:
    """A tune ``--planner NAME=VALUE`` (studies.tuning_objectives.parse_planning_option), checked while parsing."""
    from casadi_hri.studies.tuning_objectives import parse_planning_option

    try:
        return parse_planning_option(text)
    except CasadiHriError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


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
    run.set_defaults(func=cmd_run)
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
    gen.set_defaults(func=cmd_codegen)
    # [bench subcommand: bench.py]
    # [train-predictor subcommand and bench predict: prediction.py]
    train = sub.add_parser("train-predictor", help="train a learned human predictor on uola/train (cached)")
    train.add_argument("--data-dir", type=_existing_dir, required=True, help="the shared data folder")
    train.add_argument("--kind", choices=("gmr", "cv", "zero"), default="gmr", help="predictor (default: gmr)")
    train.add_argument("--seed", type=_seed, default=0, help="training seed (default: 0)")
    train.set_defaults(func=cmd_train_predictor)
    bench = sub.add_parser("bench", help="benchmarks: solver latency (default) or human prediction (predict)")
    bench.add_argument("what", nargs="?", choices=("solver", "predict"), default="solver", help="what to benchmark")
    bench.add_argument("--data-dir", type=_existing_dir, help="the shared data folder (needed by predict)")
    bench.add_argument("--seed", type=_seed, default=0, help="predict: training seed")
    bench.add_argument("--out", type=Path, help="predict: markdown output (default: results/prediction.md)")
    bench.set_defaults(func=cmd_bench)
    # bench solver options (bench.py)
    bench.add_argument("--out-dir", type=Path, default=Path("results"), help="solver: output folder (default: results)")
    bench.add_argument("--repeats", type=_positive_int, default=3, help="solver: runs of each scenario (default: 3)")
    bench.add_argument("--flags", type=_flags, help="solver: " + FLAGS_HELP)
    bench.add_argument(
        "--windows",
        type=_at_most(_positive_int, "MAX_BENCH_WINDOWS"),
        help="solver: plan only this many windows per scenario (at most 100)",
    )
    bench.add_argument(
        "--quick",
        action="store_true",
        help="solver: compiled Ipopt and fatrop from the cache, one repeat, and compiled fatrop plain, with the "
        "separation and with the SSM rule (~10 s once compiled)",
    )
    bench.add_argument(
        "--people",
        action="store_true",
        help="solver: only the latency with one, two and three people in the cell -> bench_people.md",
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
    replay.set_defaults(func=cmd_replay)
    export = sub.add_parser("export", help="write a result JSON as CSV files (--csv) or a ROS 2 bag (--bag)")
    export.add_argument("result", type=Path, help="the result JSON (casadi-hri run --out)")
    export.add_argument("--csv", type=Path, help="output folder (created when missing)")
    export.add_argument("--bag", type=Path, help="a new folder for a ROS 2 bag of the node's topics (extra .[bag])")
    export.set_defaults(func=cmd_export)
    ros2 = sub.add_parser("ros2", help="the ROS 2 node: /joint_states, /human/points in; plan, command, monitor out")
    ros2.add_argument(
        "--ros-args",
        dest="ros_args",
        nargs=argparse.REMAINDER,
        default=[],
        help="e.g. --ros-args -p scenario:=uola-120",
    )
    ros2.set_defaults(func=cmd_ros2)
    # [eval subcommand: evaluation.py]
    evaluate = sub.add_parser("eval", help="NMPC vs full-horizon vs nominal: the paper table or the UOLA dev scenes")
    which = evaluate.add_mutually_exclusive_group(required=True)
    which.add_argument("--paper", action="store_true", help="the 4 paper scenarios -> results/paper_table.md")
    which.add_argument(
        "--scenes",
        choices=("uola-dev", "uola-pairs"),
        help="a scene set run online -> results/uola_dev.md (uola-pairs: two and three people -> uola_pairs.md)",
    )
    evaluate.add_argument("--data-dir", type=_existing_dir, required=True, help="the shared data folder")
    evaluate.add_argument("--predictor", choices=("gmr", "cv", "recorded"), default="gmr", help="for --scenes")
    evaluate.add_argument("--jobs", type=_positive_int, default=1, help="scenes in parallel processes (--scenes)")
    evaluate.add_argument(
        "--only", type=_scene_numbers, help="with --scenes: run only these scene numbers, e.g. --only 120,303"
    )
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
    evaluate.add_argument(
        "--address", type=_ray_address, help="with --engine ray: a Ray cluster address (default: Ray on this machine)"
    )
    evaluate.add_argument(
        "--no-monitored", action="store_true", help="skip the columns under the speed-and-separation monitor"
    )
    evaluate.set_defaults(func=cmd_eval)
    # [calibrate subcommand: calibration.py]
    calibrate = sub.add_parser(
        "calibrate", help="calibrate the weights on uola/train -> models/weights/calibrated.toml and results/"
    )
    calibrate.add_argument("--data-dir", type=_existing_dir, required=True, help="the shared data folder")
    calibrate.add_argument("--out", type=Path, default=CALIBRATE_OUT, help="markdown output (and .json beside it)")
    calibrate.set_defaults(func=cmd_calibrate)
    # [tune subcommand: tuning.py]
    tune = sub.add_parser("tune", help="multi-objective weight sweep (NSGA-II on Ray) -> models/weights/tuned.toml")
    tune.add_argument("--data-dir", type=_existing_dir, required=True, help="the shared data folder")
    tune.add_argument("--trials", type=_positive_int, default=200, help="trials in total (default: 200)")
    tune.add_argument("--scenes", type=_positive_int, default=8, help="uola/train scenes per trial (default: 8)")
    tune.add_argument("--workers", type=_positive_int, default=2, help="trials in parallel (default: 2)")
    tune.add_argument("--engine", choices=("ray", "processes"), default="ray", help="where trials run (default: ray)")
    tune.add_argument("--address", type=_ray_address, help="a Ray cluster address (default: Ray on this machine)")
    tune.add_argument("--population", type=_positive_int, default=20, help="NSGA-II population (default: 20)")
    tune.add_argument("--seed", type=_seed, default=0, help="sampler seed (default: 0)")
    tune.add_argument(
        "--planner",
        type=_planning_option,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a planning option of every trial run (a ProblemSpec, PlannerSettings or SimSettings field, e.g. "
        "separation=true or time_limit=10.0; repeatable; default: the scenes' own)",
    )
    tune.add_argument("--out-dir", type=Path, default=Path("results"), help="output folder (default: results)")
    tune.set_defaults(func=cmd_tune)
    return parser


class _WarningLine(logging.Handler):
    """Writes each warning of the ``casadi_hri`` logger as one line on the current stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        sys.stderr.write(f"casadi-hri: warning: {printable(record.getMessage())}\n")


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
    in_main_thread = threading.current_thread() is threading.main_thread()
    handler = signal.signal(signal.SIGTERM, _terminated) if in_main_thread else None
    try:
        return _dispatch(argv)
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, handler)
        set_command(previous)
        set_quiet(False)


def _terminated(signum: int, _frame: object) -> None:
    """SIGTERM: leave like an exception (status 143), so that cleanups run: a viewer server and process workers
    are ended, a temporary file is removed."""
    sys.stderr.write("casadi-hri: terminated\n")
    raise SystemExit(128 + signum)


def _dispatch(argv: list[str]) -> int:
    """Parse and run one command; user mistakes become one line on stderr and exit status 2."""
    from casadi_hri.progress import set_quiet
    from casadi_hri.storage import command_inputs

    args = build_parser().parse_args(argv)
    set_quiet(args.quiet)
    func: Callable[[argparse.Namespace], int] = args.func
    files = [getattr(args, name, None) for name in INPUT_FILES]
    inputs = [p for p in files if isinstance(p, str | Path) and os.path.isfile(p)]
    inputs += [getattr(args, name) for name in INPUT_FOLDERS if getattr(args, name, None) is not None]
    try:
        with command_inputs(inputs):
            return func(args)
    except CasadiHriError as e:
        sys.stderr.write(f"casadi-hri: error: {printable(str(e))}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("casadi-hri: interrupted\n")
        return 130


def console() -> None:
    """The ``casadi-hri`` executable: :func:`main`, then exit with its status. After Ctrl-C the process ends once
    the exit handlers have run, without Python's teardown of every loaded module (0.8-1.0 s with Ray, CasADi and
    Optuna loaded, on 2 busy cores): the command has already cleaned up and said so."""
    status = main()
    if status == 130:
        atexit._run_exitfuncs()  # what a normal exit runs first: logging flushed, temporary folders removed
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)


if __name__ == "__main__":  # pragma: no cover
    console()
