"""Side by side under the speed-and-separation monitor (issue 14): the columns of casadi_hri.studies.monitored
(NMPC + monitor, Nominal + monitor, Full-horizon + monitor, NMPC + chance constraints + monitor, NMPC without the
monitor), on the 4 paper scenes (and uola/dev scenes given with --uola).

Writes results/monitor_table.md/.json. Every run plans with a compiled planner of the default backend (fatrop), one
per structure, kept between runs (``PlannerCache``).

Usage: python scripts/monitor_table.py [--data-dir ../shared/data] [--out-dir results] [--uola 1 2 ...]
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

from casadi_hri.core.solver import SolverOptions
from casadi_hri.sim.scenario import PAPER_SCENES, load_scenario
from casadi_hri.studies.evaluation import PlannerCache
from casadi_hri.studies.monitored import markdown, monitored_scene, notes, summary

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--out-dir", type=Path, default=REPO / "results")
    parser.add_argument("--uola", type=int, nargs="*", default=[])
    args = parser.parse_args()
    names = [f"paper-{n}" for n in PAPER_SCENES] + [f"uola-{n}" for n in args.uola]
    scenes, planners = {}, PlannerCache(SolverOptions())
    for name in names:
        scenario = load_scenario(name, args.data_dir)
        scenes[name] = monitored_scene(scenario, planners.get)
        print(name, json.dumps(scenes[name]), flush=True)
    table = summary(list(scenes.values()))
    text = (
        f"# Under the speed-and-separation monitor ({', '.join(names)})\n\n"
        f"Made by `python scripts/monitor_table.py` on {platform.processor() or platform.machine()} "
        "(a loaded shared machine). Every column runs until the goal is held or the 15 s time limit.\n\n"
        + markdown(table, len(names))
        + "\n\n"
        + "".join(f"- {note}\n" for note in notes(table, len(names)))
    )
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "monitor_table.md").write_text(text)
    payload = {"summary": table, "notes": notes(table, len(names)), "scenes": scenes}
    (args.out_dir / "monitor_table.json").write_text(json.dumps(payload, indent=1))
    print(text)


if __name__ == "__main__":
    main()
