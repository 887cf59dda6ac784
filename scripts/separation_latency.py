"""Compiled latency with and without the chance-constrained separation, side by side in one process.

The paper's 4 scenes in the receding horizon (warm starts), for each backend, with ``ProblemSpec.separation`` off and
on, interleaved: every repeat runs each scene once with every (backend, separation) solver, so that all of them share
the machine's noise; the first (cold) window of each run is left out. Also what the constraints do to the plans (the
first repeat; the plans do not depend on timing): the PROTOCOL minimum separation, Nom and the iterations per scene.
Writes results/separation_latency.md.

Usage: python scripts/separation_latency.py [--data-dir ../shared/data] [--out-dir results] [--backends ipopt fatrop]
    [--repeats 2]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from casadi_hri.sim.scenario import PAPER_SCENES, load_scenario
from casadi_hri.studies.bench_report import separation_markdown
from casadi_hri.studies.scoring import evaluate_result
from casadi_hri.studies.separation_bench import separation_latency

REPO = Path(__file__).resolve().parents[1]


def _commit() -> str:
    out = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return out.stdout.strip() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--out-dir", type=Path, default=REPO / "results")
    parser.add_argument("--backends", nargs="+", default=["ipopt", "fatrop"])
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    scenarios = [load_scenario(f"paper-{number}", args.data_dir) for number in PAPER_SCENES]
    plans = []

    def on_run(backend: str, variant: str, scenario, result) -> None:
        evaluation = evaluate_result(backend, result, scenario)
        its = [r.iterations for r in result.replans]
        plans.append(
            f"| {scenario.name} | {backend} | {variant} | "
            f"{evaluation.continuous.sep_min:+.3f} | {evaluation.metrics.dst:.3f} | "
            f"{evaluation.metrics.nom:.3f} | {np.median(its):.1f} | {max(its)} |"
        )

    report = separation_latency(
        scenarios, backends=args.backends, repeats=args.repeats, progress=lambda m: print(m, flush=True), on_run=on_run
    )
    plan_lines = [
        "| scene | backend | separation | min separation [m] | Dst | Nom [m] | median iterations | max iterations |",
        "|---|---|---|---|---|---|---|---|",
        *sorted(plans),
    ]
    command = " ".join(["python scripts/separation_latency.py", *sys.argv[1:]])
    text = (
        "# Compiled latency with the chance-constrained separation\n\n"
        f"Made by `{command}` at commit {_commit()}; paper scenes, {args.repeats} repeats interleaved, first window "
        f"of each run left out, on {os.cpu_count()} cores (a machine shared by several engineers): compare the rows "
        "of one backend with each other, not with other files.\n\n"
        + "\n".join(separation_markdown(report))
        + "\n\n## The plans (PROTOCOL sphere model, evaluation frames)\n\n"
        "Min separation and Dst as in the paper table; Nom: the EE distance to the nominal path summed over the "
        "knots.\n\n" + "\n".join(plan_lines) + "\n"
    )
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "separation_latency.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
