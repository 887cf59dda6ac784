"""The ``casadi-hri`` command line: run, codegen, replay, eval, bench, train-predictor.

User mistakes (a :class:`CasadiHriError`) print one line on stderr and exit with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from casadi_hri.exceptions import CasadiHriError


# --- validators for numeric and structured options -----------------------------------------------------------
def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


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


def _existing_dir(text: str) -> Path:
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"data folder {text!r} does not exist")
    return path


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"casadi-hri: error: {message}\n")
        sys.exit(2)


# --- subcommands ------------------------------------------------------------------------------------------------
def _cmd_run(args: argparse.Namespace) -> int:
    from casadi_hri.scenario import load_scenario, point_clearance, run_scenario

    scenario = load_scenario(
        args.scenario,
        args.data_dir,
        robot=args.robot,
        predictor=args.predictor,
        weights=args.weights,
        clamp_start=args.clamp_start or None,
    )
    print(f"scenario {scenario.name}: {scenario.description}")
    print(
        f"robot {scenario.robot.name} ({scenario.robot.nq} joints), N={scenario.spec.horizon}, "
        f"dt={scenario.spec.dt} s, replan every {scenario.loop.replan_every} knots"
    )
    print(f"{'window':>6} {'t [s]':>7} {'latency [ms]':>13} {'iter':>5}  status / fallback")

    def report(record, _q) -> None:
        fallback = "" if record.fallback == "none" else f" -> {record.fallback}"
        print(
            f"{record.knot // scenario.loop.replan_every:>6} {record.time:>7.2f} {1e3 * record.latency:>13.2f} "
            f"{record.iterations:>5}  {record.status}{fallback}",
            flush=True,
        )

    result = run_scenario(scenario, on_window=report)
    lat = 1e3 * result.latencies
    task = result.task
    print(f"latency [ms]: median {np.median(lat):.2f}, max {np.max(lat):.2f} over {len(lat)} replans")
    print(
        f"final EE position error {1e3 * result.metrics['final_position_error']:.2f} mm, "
        f"orientation error {result.metrics['final_orientation_error']:.4f} rad "
        f"(goal {np.round(task['goal_pos'], 3).tolist()} m)"
    )
    print(f"min distance from robot points to the human joints: {point_clearance(result):.3f} m")
    if args.out:
        result.save(args.out)
        print(f"wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``casadi-hri``."""
    parser = _Parser(prog="casadi-hri", description="Anticipatory human-aware motion planning (CasADi NMPC).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run the receding-horizon planner on a scenario")
    run.add_argument("--scenario", default="default", help="scenario name or TOML path (default: default)")
    run.add_argument("--robot", help="robot name (known: panda, ur5, xarm7, kinova, iiwa14) or TOML path")
    run.add_argument("--data-dir", type=_existing_dir, help="the shared data folder (paper-N, uola-N, iiwa14)")
    run.add_argument("--predictor", choices=("recorded", "cv", "zero", "gmr"), help="human predictor")
    run.add_argument("--weights", type=_weights, help="override weights, e.g. distance=0,visibility=0")
    run.add_argument("--clamp-start", action="store_true", help="clamp a start outside the limits")
    run.add_argument("--out", type=Path, help="write the result JSON here")
    run.set_defaults(func=_cmd_run)
    # [codegen subcommand + run --no-codegen/--solver: codegen.py]
    # [bench subcommand: bench.py]
    # [train-predictor subcommand and bench predict: prediction.py]
    # [replay subcommand + run --viz: replay.py]
    # [eval subcommand: evaluation.py]
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``casadi-hri``; returns the exit status."""
    args = build_parser().parse_args(argv)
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
