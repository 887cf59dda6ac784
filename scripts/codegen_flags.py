"""Compiler flags study: cold compile time against solve time for -O1, -O2 and -O3, each with and without
-march=native -> results/codegen_flags.md.

For each flag set and each compiled solver (Ipopt, fatrop), the paper configuration is generated and compiled into a
fresh temporary cache (cold compile); then all the builds plan the 4 paper scenarios in receding-horizon order with
warm starts, interleaved in one process (the order rotates every repeat), as ``casadi-hri bench`` does.

Usage: python scripts/codegen_flags.py [--data-dir ../shared/data] [--out results/codegen_flags.md] [--repeats 3]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from casadi_hri.core import codegen
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.provenance import machine_description
from casadi_hri.sim.loop import RecedingHorizon
from casadi_hri.sim.planners import make_planner
from casadi_hri.studies.bench import bench_scenarios

REPO = Path(__file__).resolve().parents[1]
FLAG_SETS = tuple((level, *native) for native in ((), ("-march=native",)) for level in ("-O1", "-O2", "-O3"))
BACKENDS = ("ipopt", "fatrop")
# Rule for the default: a higher level must cut the median latency of every solver by this fraction to be chosen,
# and the current default stays while its gain is within TIE of the best one (the same flags gained 12.5 % and
# 9.2 % in two runs of this study on one machine: closer gains are noise).
MIN_GAIN = 0.05
TIE = 0.02


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--out", type=Path, default=REPO / "results" / "codegen_flags.md")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    command = f"python scripts/codegen_flags.py --data-dir {args.data_dir} --repeats {args.repeats}"

    scenarios = bench_scenarios(args.data_dir if args.data_dir.is_dir() else None)
    problem = Problem(scenarios[0].robot, scenarios[0].spec)
    builds, solvers = {}, {}
    with tempfile.TemporaryDirectory(prefix="casadi_hri_flags_") as fresh:
        for backend in BACKENDS:
            options = SolverOptions(backend=backend)
            for flags in FLAG_SETS:
                name = (backend, " ".join(flags))
                print(f"compiling {backend} {' '.join(flags)}", flush=True)
                artifact, _ = codegen.build_artifact(problem, options, flags=flags, cache_dir=Path(fresh))
                builds[name] = artifact
                solvers[name] = WindowSolver(problem, options, codegen.load_nlpsol(problem, options, artifact))

    latency = {name: [] for name in solvers}
    solve = {name: [] for name in solvers}
    cost = {name: [] for name in solvers}
    order = list(solvers)
    for repeat in range(args.repeats):
        for scenario in scenarios:
            for name in order:
                loop = RecedingHorizon(make_planner(scenario, solvers[name]), scenario.human, scenario.sim)
                replans = loop.run(scenario.name).replans
                latency[name] += [1e3 * r.latency for r in replans]
                solve[name] += [1e3 * r.solver_time for r in replans]
                cost[name] += [sum(r.cost.values()) for r in replans]
            order = order[1:] + order[:1]
        print(f"repeat {repeat + 1}/{args.repeats} done", flush=True)

    lines = [
        "# Compiler flags: cold compile time against solve time",
        "",
        f"Made by `{command}`.",
        "",
        f"- Machine: {machine_description()}; solvers single-threaded. The machine is shared with other jobs: "
        "compare the rows of this table with each other (one run, builds interleaved), not with other runs.",
        f"- Set-up: {', '.join(s.name for s in scenarios)} ({problem.robot.name}, {problem.spec.knots} knots, "
        f"{len(problem.spec.human_joints)} human joints), receding horizon with warm starts, {args.repeats} repeats, "
        f"{len(latency[order[0]])} replans per build. Cold compile: gcc into a fresh cache.",
        "",
        "| solver | flags | cold compile [s] | .so [MB] | latency median [ms] | latency mean [ms] | "
        "solver median [ms] | max cost diff vs -O1 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (backend, flags), artifact in builds.items():
        reference = np.array(cost[(backend, " ".join(FLAG_SETS[0]))])
        diff = np.max(np.abs(np.array(cost[(backend, flags)]) - reference))
        lat = latency[(backend, flags)]
        lines.append(
            f"| {backend} | `{flags}` | {artifact.compile_time:.1f} | {artifact.size / 1e6:.2f} | "
            f"{np.median(lat):.2f} | {np.mean(lat):.2f} | {np.median(solve[(backend, flags)]):.2f} | {diff:.1e} |"
        )
    base = " ".join(FLAG_SETS[0])
    gains = {
        flags: min(1.0 - np.median(latency[(b, flags)]) / np.median(latency[(b, base)]) for b in BACKENDS)
        for flags in (" ".join(f) for f in FLAG_SETS)
    }
    chosen = max((f for f in gains if gains[f] >= MIN_GAIN), key=gains.get, default=base)
    default = " ".join(codegen.DEFAULT_FLAGS)
    if gains.get(default, -1.0) >= max(MIN_GAIN, gains[chosen] - TIE):
        chosen = default
    lines += [
        "",
        "Smallest gain in median latency over both solvers, against `"
        + base
        + "`: "
        + ", ".join(f"`{flags}` {100 * gain:+.1f}%" for flags, gain in gains.items())
        + f". Rule: choose other flags only if they gain at least {100 * MIN_GAIN:.0f}% for both solvers, "
        "since they compile longer (and -march=native builds only for this CPU; the cache key then holds the "
        f"resolved target); the current default stays while its gain is within {100 * TIE:.0f} points of the best. "
        f"Chosen: `{chosen}` (``codegen.DEFAULT_FLAGS`` is "
        f"`{' '.join(codegen.DEFAULT_FLAGS)}`).",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
