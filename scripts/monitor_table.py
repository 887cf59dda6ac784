"""Side by side under the speed-and-separation monitor: the columns of casadi_hri.studies.monitored (Oracle, the
anticipatory NMPC + SSM rule, NMPC, Nominal, Full-horizon and NMPC + chance constraints, all + monitor, and the NMPC
without the monitor), on the 4 paper scenes and the usable uola/dev scenes, each scene with its class.

Writes results/monitor_table.md/.json. Every run plans with a planner of the default backend (fatrop), one per
structure, kept between the scenes of a worker (``PlannerCache``): compiled, but the oracle's interpreted Ipopt (one
structure per plan length, each compile minutes; :data:`~casadi_hri.studies.oracle.ORACLE_OPTIONS`).

With ``--from-eval``, the scenes are not run again but read from the ``monitored`` key of eval JSONs (e.g.
results/paper_table.json and results/uola_dev.json, which ran the same columns).

Usage: python scripts/monitor_table.py [--data-dir ../shared/data] [--out-dir results] [--uola N ...] [--jobs 2]
       python scripts/monitor_table.py --from-eval results/paper_table.json results/uola_dev.json
       python scripts/monitor_table.py --from-eval results/uola_pairs.json --name monitor_table_people
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from casadi_hri.core.solver import SolverOptions
from casadi_hri.sim.scenario import PAPER_SCENES, load_scenario
from casadi_hri.studies.engine import Engine
from casadi_hri.studies.evaluation import PlannerCache, uola_dev_selection
from casadi_hri.studies.monitored import monitored_scene
from casadi_hri.studies.monitored_table import (
    classes,
    markdown,
    notes,
    people_markdown,
    scene_markdown,
    section,
    summary,
)
from casadi_hri.studies.oracle import ORACLE_OPTIONS

REPO = Path(__file__).resolve().parents[1]
_PLANNERS: dict[str, PlannerCache] = {}  # per worker process: the planners kept between its scenes


def scene(name: str, data_dir: Path) -> dict:
    """The monitored columns of one scene (in a worker): compiled window planners, interpreted oracle ones (one
    structure per plan length)."""
    planners = _PLANNERS.setdefault("compiled", PlannerCache(SolverOptions()))
    oracle_planners = _PLANNERS.setdefault("oracle", PlannerCache(ORACLE_OPTIONS, compiled=False))
    return monitored_scene(load_scenario(name, data_dir), planners.get, oracle_planners.get)


def run(args: argparse.Namespace) -> dict[str, dict]:
    """The paper scenes and the uola/dev ones, each in a worker: {name: monitored columns}, in that order."""
    uola = args.uola if args.uola is not None else uola_dev_selection(args.data_dir, "gmr")[0]
    names = [f"paper-{n}" for n in PAPER_SCENES] + [f"uola-{n}" for n in uola]
    if uola:
        load_scenario(f"uola-{uola[0]}", args.data_dir)  # trains (or loads) the predictor once
    start, scenes = time.perf_counter(), {}
    with Engine("processes", args.jobs) as runner:
        for name in names:
            runner.submit(name, scene, name, args.data_dir)
        while runner.pending:
            done = runner.next_done()
            if done.error:
                raise SystemExit(f"{done.key} failed: {done.error}")
            scenes[done.key] = done.value
            print(f"{done.key} ({time.perf_counter() - start:.0f} s):", json.dumps(done.value), flush=True)
    return {name: scenes[name] for name in names}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--out-dir", type=Path, default=REPO / "results")
    parser.add_argument("--uola", type=int, nargs="*", help="uola/dev scene numbers (default: every usable one)")
    parser.add_argument("--jobs", type=int, default=2, help="parallel worker processes")
    parser.add_argument("--from-eval", type=Path, nargs="+", help="read the scenes from these eval JSONs")
    parser.add_argument("--name", default="monitor_table", help="the output files' stem (default: monitor_table)")
    args = parser.parse_args()
    start = time.perf_counter()
    if args.from_eval:
        scenes = {
            k: v for path in args.from_eval for k, v in json.loads(path.read_text())["monitored"]["scenes"].items()
        }
        names, made = list(scenes), f"--from-eval {' '.join(str(p) for p in args.from_eval)}"
        made += f" --name {args.name}" if args.name != "monitor_table" else ""
    else:
        scenes = run(args)
        names, made = list(scenes), f"--jobs {args.jobs}"
    table, by_class, per_person = summary(list(scenes.values())), classes(scenes), people_markdown(scenes)
    lines = notes(table, len(names), by_class)
    text = (
        f"# Under the speed-and-separation monitor ({', '.join(names)})\n\n"
        f"{lines[0]}\n\n"
        f"Made by `python scripts/monitor_table.py {made}` on {platform.processor() or platform.machine()} "
        f"({(time.perf_counter() - start) / 60:.0f} min). Every column runs until the goal is held or the 15 s time "
        "limit.\n\n"
        + markdown(table, len(names))
        + "\n\n"
        + scene_markdown(scenes)
        + "\n\n"
        + (per_person + "\n\n" if per_person else "")
        + "".join(f"- {note}\n" for note in lines[1:])
    )
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / f"{args.name}.md").write_text(text)
    payload = section(scenes)[1]  # the eval JSONs' "monitored" payload (NaN as null)
    (args.out_dir / f"{args.name}.json").write_text(json.dumps(payload, indent=1))
    print(text)


if __name__ == "__main__":
    main()
