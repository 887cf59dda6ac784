"""The weight-sweep study: speed-up of the Ray sweep from 1 to 2 workers, and the tuned weights against the paper
and calibrated ones on uola/dev (never used for tuning) and on the paper scenes.

The sweep itself is ``casadi-hri tune --data-dir DATA --trials 240 --scenes 8 --workers 2 --engine ray
--population 20 --seed 0 --out-dir results [--planner NAME=VALUE ...]`` (results/tune.md, tune_front.json,
tune_pareto.png, models/weights/tuned.toml); give this script the same ``--planner`` options. With the monitored run
in every trial a trial costs about 3.5x the CPU time of the 5-objective one (paper weights, 8 scenes: 43 s against
12 s, load 3.2-3.5 on 2 cores), so the 240-trial sweep takes about 45 min on 2 idle cores (it took 12.4 min with 5
objectives) and about 2 h on the shared machine. This script reads models/weights/{paper,calibrated,tuned}.toml and
writes:

- results/tune_speedup.md/.json: the same short sweep (``--speedup-trials`` trials on ``--speedup-scenes`` scenes)
  on local Ray with 1 and then 2 workers, each in a fresh study;
- results/tune_compare.md/.json: the NMPC with each weight set on the usable uola/dev scenes (cv predictor, as in
  the tuning) and on the 4 paper scenes (their stored prediction), the 7 objectives (the 5 of the fixed-window
  run, and the time lost and frames in contact under the monitor) as mean (population std) over the scenes, and the
  must-show verdict (better on >= 3 of 7, <= 10 % worse on any other).

Usage: python scripts/tune_study.py [--data-dir ../shared/data] [--out-dir results] [--skip-speedup]
[--planner NAME=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

from casadi_hri.core.solver import SolverOptions
from casadi_hri.exceptions import ConfigError
from casadi_hri.sim.scenario import PAPER_SCENES
from casadi_hri.storage import atomic_write
from casadi_hri.studies.engine import Engine
from casadi_hri.studies.evaluation import uola_dev_selection
from casadi_hri.studies.tuning import SweepSettings, steady_rate, tune, tuning_scenes
from casadi_hri.studies.tuning_objectives import (
    PlanningOptions,
    beats,
    compare_weight_sets,
    comparison_markdown,
    parse_planning_option,
    run_trial,
    summarize_sets,
    verdict,
)
from casadi_hri.studies.weight_sets import load_weight_set
from casadi_hri.tables import pipe_table

REPO = Path(__file__).resolve().parents[1]
SETS = ("paper", "calibrated", "tuned")


def speedup(
    data_dir: Path, out_dir: Path, trials: int, scenes: int, command: str, repeats: int, planning: PlanningOptions
) -> None:
    """The same sweep with 1 and 2 workers on local Ray, alternating (1, 2, 1, 2, ...): trials/min overall and once
    the workers are up, and the median wall time of one trial inside its worker (CPU contention shows there)."""
    rows, runs = [], []
    for repeat in range(repeats):
        for workers in (1, 2):
            scene_names = tuning_scenes(data_dir, scenes)
            settings = SweepSettings(trials=trials, scenes=scene_names, workers=workers, seed=1, planning=planning)
            with tempfile.TemporaryDirectory() as tmp:
                result = tune(settings, data_dir, Path(tmp), command, weights_dir=Path(tmp), log=lambda _: None)
            run = {
                "repeat": repeat,
                "workers": workers,
                "wall_time_s": result.wall_time,
                "trials_per_min": 60.0 * result.trials_run / result.wall_time,
                "steady_trials_per_min": steady_rate(result.records, result.wall_time),
                "median_trial_s": statistics.median(r["seconds"] for r in result.records if r["seconds"]),
            }
            runs.append(run)
            rows.append(
                f"| {repeat + 1} | {workers} | {run['wall_time_s']:.1f} | {run['trials_per_min']:.2f} | "
                f"{run['steady_trials_per_min']:.2f} | {run['median_trial_s']:.2f} |"
            )
            print(rows[-1], flush=True)

    def mean(workers: int, key: str) -> float:
        return statistics.mean(run[key] for run in runs if run["workers"] == workers)

    overall = mean(2, "trials_per_min") / mean(1, "trials_per_min")
    steady = mean(2, "steady_trials_per_min") / mean(1, "steady_trials_per_min")
    payload = {"command": command, "data_dir": str(data_dir), "trials": trials, "scenes": scenes, "runs": runs}
    payload |= {"speedup_overall": overall, "speedup_steady": steady, "load_average": os.getloadavg()}
    text = "\n".join(
        [
            f"<!-- Made by: {command}; data folder: {data_dir} -->",
            f"# Weight sweep on local Ray: 1 vs 2 workers ({trials} trials, {scenes} uola/train scenes, each run a "
            "fresh study)",
            "",
            "| repeat | workers | wall time [s] | trials/min (with Ray start) | trials/min (first to last finished) "
            "| median trial [s] |",
            "|---|---|---|---|---|---|",
            *rows,
            "",
            f"Speed-up from 1 to 2 workers (means over the repeats): {overall:.2f}x overall, {steady:.2f}x once the "
            f"workers are up. The machine has 2 logical cores shared with about 6 engineers; load average at the end "
            f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}: the numbers are noisy.",
            "",
        ]
    )
    atomic_write(out_dir / "tune_speedup.md", text)
    atomic_write(out_dir / "tune_speedup.json", json.dumps(payload, indent=1) + "\n")


def compare(data_dir: Path, out_dir: Path, command: str, planning: PlanningOptions) -> None:
    """The NMPC with each stored weight set on uola/dev and the paper scenes; the verdicts of tuned."""
    weight_sets = {name: load_weight_set(name).weights for name in SETS}
    dev, _ = uola_dev_selection(data_dir, "cv")
    groups = {
        f"uola/dev, {len(dev)} scenes, cv predictor (never used for tuning)": ([f"uola-{n}" for n in dev], "cv"),
        "paper scenes (4, stored prediction)": ([f"paper-{n}" for n in PAPER_SCENES], "recorded"),
    }
    sections, payload = [], {"command": command, "data_dir": str(data_dir), "weight_sets": weight_sets, "groups": {}}
    for title, (scenes, predictor) in groups.items():
        per_set = compare_weight_sets(weight_sets, scenes, data_dir, predictor, planning=planning)
        summary = summarize_sets(per_set)
        verdicts = {ref: verdict(summary, "tuned", ref) for ref in ("paper", "calibrated")}
        sections.append(comparison_markdown(title, summary, verdicts))
        payload["groups"][title] = {"scenes": scenes, "per_scene": per_set, "summary": summary, "verdicts": verdicts}
        print(sections[-1], flush=True)
    tuned = load_weight_set("tuned")
    text = "\n".join(
        [
            f"<!-- Made by: {command}; data folder: {data_dir} -->",
            "# Tuned vs paper vs calibrated weights (NMPC, receding horizon)",
            "",
            f"- tuned: {tuned.description} (made by: {tuned.command}).",
            "- Cells: mean (population std) over the scenes; change = relative to the reference, + is better.",
            "- Task time: the first time from which the EE stays within 1 cm of the goal, counted from the first knot.",
            "- time_lost: protective-stop + slowed time [s], contact_frames: 100 Hz frames with separation < 0, of the "
            "NMPC run until the goal under the speed-and-separation monitor (the others: the fixed-window run without "
            "it).",
            "- Planning options: "
            + (", ".join(f"{name}={value!r}" for name, value in planning) or "the scenes' own")
            + ".",
            "",
            *sections,
        ]
    )
    atomic_write(out_dir / "tune_compare.md", text)
    atomic_write(out_dir / "tune_compare.json", json.dumps(payload, indent=1) + "\n")


def front_check(
    data_dir: Path, out_dir: Path, command: str, workers: int, max_worse: float, planning: PlanningOptions
) -> None:
    """The Pareto-front points of results/tune_front.json that, on the tuning scenes, beat both references on >= 3
    objectives and are at most ``max_worse`` (relative) worse on the others, run on uola/dev and the paper scenes (a
    diagnostic only: the pick was made on uola/train; picking by these numbers would tune on uola/dev)."""
    sweep = json.loads((out_dir / "tune_front.json").read_text())
    trials = {t["number"]: t for t in sweep["trials"]}
    references = {name: load_weight_set(name).weights for name in ("paper", "calibrated")}
    train = {t["reference"]: t["values"] for t in sweep["trials"] if t["reference"]}
    near = [
        n
        for n in sweep["front"]
        if all(
            beats(trials[n]["values"], ref)[0] >= 3 and beats(trials[n]["values"], ref)[1] >= -max_worse
            for ref in train.values()
        )
    ]
    candidates = {f"trial {n}": trials[n]["weights"] for n in near}
    dev, _ = uola_dev_selection(data_dir, "cv")
    groups = {
        "uola/dev": ([f"uola-{n}" for n in dev], "cv"),
        "paper": ([f"paper-{n}" for n in PAPER_SCENES], "recorded"),
    }
    payload = {"command": command, "data_dir": str(data_dir), "groups": {}}
    lines = [
        f"<!-- Made by: {command}; data folder: {data_dir} -->",
        f"# {len(candidates)} of the {len(sweep['front'])} Pareto-front points of the sweep on held-out scenes "
        "(diagnostic)",
        "",
        f"Checked: the front points that on the tuning scenes beat both references on >= 3 objectives and are at most "
        f"{100 * max_worse:.0f} % worse on the others ({', '.join(candidates)}); running the whole front did not fit "
        "the time on the loaded machine (about 1 h at the CPU share Ray's workers got).",
        "",
        "The pick (tuned) was made on uola/train; these numbers are not used to pick. A point passes when it is better "
        "than both the paper and the calibrated weights on >= 3 of 7 objectives (scene means) and <= 10 % worse on "
        "every other.",
        "",
    ]
    for group, (scenes, predictor) in groups.items():
        sets = {**references, **candidates}
        values: dict[str, dict] = {}
        with Engine("ray", workers) as engine:
            for name, weights in sets.items():
                args = (weights, tuple(scenes), str(data_dir), predictor, SolverOptions(), planning)
                engine.submit(name, run_trial, *args)
            while engine.pending:
                done = engine.next_done()
                values[done.key] = done.value["per_scene"] if not done.error else None
        summary = summarize_sets({k: v for k, v in values.items() if v is not None})
        verdicts = {
            name: {ref: verdict(summary, name, ref) for ref in references} for name in candidates if name in summary
        }
        passing = [name for name, v in verdicts.items() if all(r["passes"] for r in v.values())]
        strict = [
            name
            for name in passing
            if all(sum(change >= 0.01 for change in r["changes"].values()) >= 3 for r in verdicts[name].values())
        ]
        payload["groups"][group] = {"scenes": scenes, "summary": summary, "verdicts": verdicts, "passing": passing}
        lines += [
            f"## {group} ({len(scenes)} scenes, predictor {predictor})",
            "",
            f"- Front points that pass against both references: {len(passing)} of {len(verdicts)}"
            + (f" ({', '.join(passing[:12])}{' ...' if len(passing) > 12 else ''})" if passing else "")
            + f"; of those, better by >= 1 % on >= 3 objectives against both: {len(strict)}.",
            f"- tuned (trial {sweep['chosen']}): "
            + ("passes" if f"trial {sweep['chosen']}" in passing else "does not pass")
            + ".",
            *_candidate_rows(summary, verdicts, list(references)),
            "- References: "
            + "; ".join(
                f"{ref} " + ", ".join(f"{o} {summary[ref][o][0]:.4g}" for o in summary[ref]) for ref in references
            )
            + ".",
            "",
        ]
        print("\n".join(lines[-6:]), flush=True)
    atomic_write(out_dir / "tune_front_check.md", "\n".join(lines))
    atomic_write(out_dir / "tune_front_check.json", json.dumps(payload, indent=1) + "\n")


def _candidate_rows(summary: dict, verdicts: dict, references: list[str]) -> list[str]:
    """A table of each checked point's scene means and its verdicts (better count, worst change) per reference."""
    objectives = list(next(iter(summary.values())))
    rows = []
    for name in [*references, *verdicts]:
        cells = [f"{summary[name][o][0]:.4g} ({summary[name][o][1]:.2g})" for o in objectives]
        if name in verdicts:
            cells += [f"{v['better']}, {100 * v['worst']:+.0f}%" for v in verdicts[name].values()]
        else:
            cells += ["–"] * len(references)
        rows.append([name, *cells])
    header = ["point", *objectives, *(f"vs {r}: better, worst" for r in references)]
    return ["", *pipe_table(header, rows), ""]


def _planning_option(text: str) -> tuple:
    """``--planner NAME=VALUE`` (parse_planning_option), a usage error when malformed."""
    try:
        return parse_planning_option(text)
    except ConfigError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--out-dir", type=Path, default=REPO / "results")
    parser.add_argument("--speedup-trials", type=int, default=16)
    parser.add_argument("--speedup-scenes", type=int, default=4)
    parser.add_argument("--speedup-repeats", type=int, default=2)
    parser.add_argument("--skip-speedup", action="store_true")
    parser.add_argument("--skip-compare", action="store_true")
    parser.add_argument("--front-check", action="store_true", help="also run every front point on the held-out scenes")
    parser.add_argument("--workers", type=int, default=2, help="--front-check: Ray workers")
    parser.add_argument("--front-max-worse", type=float, default=0.5, help="--front-check: filter on the tuning scenes")
    parser.add_argument(
        "--planner", type=_planning_option, action="append", default=[], help="NAME=VALUE, as casadi-hri tune's"
    )
    args = parser.parse_args()
    command = ("python scripts/tune_study.py " + " ".join(sys.argv[1:])).strip()
    planning = tuple(args.planner)
    if not args.skip_compare:
        compare(args.data_dir, args.out_dir, command, planning)
    if not args.skip_speedup:
        counts = (args.speedup_trials, args.speedup_scenes)
        speedup(args.data_dir, args.out_dir, *counts, command, args.speedup_repeats, planning)
    if args.front_check:
        front_check(args.data_dir, args.out_dir, command, args.workers, args.front_max_worse, planning)


if __name__ == "__main__":
    main()
