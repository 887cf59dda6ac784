"""What the solver call itself costs: a plain ``nlpsol(**args)`` call against the planner's bound call, and Ipopt's
default options against the planner's -> results/call_overhead.md.

The windows are those of the paper configuration (4 paper scenarios, receding horizon with warm starts), recorded
once with the planner's compiled Ipopt. Then every variant solves every recorded window, interleaved window by
window in one process, for interpreted (expanded SX) and compiled Ipopt:

- call: ``plain`` converts NumPy arrays to ``casadi.DM`` and back at each call; ``bound`` is
  :class:`casadi_hri.core.bound_function.BoundFunction` (a ``casadi.FunctionBuffer`` bound to NumPy arrays);
- options: ``defaults`` leaves casadi and Ipopt at their defaults for what the planner sets since (lam_p computed
  except in the compiled library, which holds no ``nlp_grad``; Ipopt's intermediate callback at every iteration;
  ``min_refinement_steps`` 1); ``planner`` is :meth:`SolverOptions.nlpsol_options`.

Usage: python scripts/call_overhead.py [--data-dir ../shared/data] [--out results/call_overhead.md] [--repeats 5]
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import casadi as ca
import numpy as np

from casadi_hri.core import codegen
from casadi_hri.core.bound_function import BoundFunction
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import SolverOptions, WindowSolver, problem_nlpsol_options
from casadi_hri.provenance import machine_description
from casadi_hri.sim.loop import RecedingHorizon
from casadi_hri.sim.planners import make_planner
from casadi_hri.studies.bench import bench_scenarios

REPO = Path(__file__).resolve().parents[1]
KINDS = ("interpreted", "compiled")
CALLS = ("plain", "bound")
OPTIONS = ("defaults", "planner")


def defaults(opts: dict, compiled: bool) -> dict:
    """The planner's nlpsol options with the casadi/Ipopt defaults back where the planner overrides them."""
    opts = copy.deepcopy(opts)
    del opts["iteration_callback_step"], opts["ipopt"]["min_refinement_steps"]
    opts["calc_lam_p"] = not compiled
    return opts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--out", type=Path, default=REPO / "results" / "call_overhead.md")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    command = f"python scripts/call_overhead.py --data-dir {args.data_dir} --repeats {args.repeats}"

    scenarios = bench_scenarios(args.data_dir if args.data_dir.is_dir() else None)
    problem = Problem(scenarios[0].robot, scenarios[0].spec)
    options = SolverOptions(backend="ipopt")
    artifact = codegen.build_artifact(problem, options, progress=lambda line: print(line, flush=True))[0]
    planner = {
        "interpreted": problem_nlpsol_options(problem, options, True),
        "compiled": codegen.compiled_options(problem, options),
    }

    # The windows: the bound inputs of every solve of the planner's compiled Ipopt (the solver leaves them as set).
    recorder = WindowSolver(problem, options, codegen.load_nlpsol(problem, options, artifact))
    windows: list[dict[str, np.ndarray]] = []
    for scenario in scenarios:
        loop = RecedingHorizon(
            make_planner(scenario, recorder),
            scenario.human,
            scenario.sim,
            on_window=lambda _record, _q: windows.append({k: v.copy() for k, v in recorder.last_inputs.items()}),
        )
        loop.run(scenario.name)

    solvers: dict[tuple[str, str, str], ca.Function] = {}
    for kind in KINDS:
        nlp = problem.solver_nlp("ipopt") if kind == "interpreted" else artifact.path
        for option in OPTIONS:
            opts = planner[kind] if option == "planner" else defaults(planner[kind], kind == "compiled")
            function = ca.nlpsol("window", "ipopt", nlp, opts)
            for call in CALLS:
                solvers[(kind, call, option)] = BoundFunction(function) if call == "bound" else function

    times: dict[tuple[str, str, str], list[float]] = {name: [] for name in solvers}
    costs: dict[tuple[str, str, str], list[float]] = {name: [] for name in solvers}
    for _ in range(args.repeats):
        for window in windows:
            for name, solver in solvers.items():
                if isinstance(solver, BoundFunction):
                    start = time.perf_counter()
                    for key, value in window.items():
                        solver.inputs[key][:] = value
                    solver()
                    x, f = solver.outputs["x"].copy(), float(solver.outputs["f"][0])
                else:
                    start = time.perf_counter()
                    sol = solver(**window)
                    x, f = np.asarray(sol["x"]).ravel(), float(sol["f"])
                times[name].append(time.perf_counter() - start)
                costs[name].append(f)
                assert np.all(np.isfinite(x))

    lines = [
        "# The solver call: call path and options",
        "",
        f"Made by `{command}`.",
        "",
        f"- Machine: {machine_description()}; one thread. The machine is shared: compare the rows of this table with "
        "each other (one run, variants interleaved window by window), not with other runs.",
        f"- Windows: {len(windows)} windows of {', '.join(s.name for s in scenarios)} ({problem.robot.name}, "
        f"{problem.spec.knots} knots), recorded once; {args.repeats} repeats, {args.repeats * len(windows)} solves "
        "per variant. Time: from the NumPy inputs to the NumPy solution (conversions included).",
        "",
        "| Ipopt | call | options | median [ms] | mean [ms] | vs plain, defaults | max cost diff |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind in KINDS:
        reference = (kind, "plain", "defaults")
        for call in CALLS:
            for option in OPTIONS:
                name = (kind, call, option)
                diff = np.max(np.abs(np.array(costs[name]) - np.array(costs[reference])))
                lines.append(
                    f"| {kind} | {call} | {option} | {1e3 * np.median(times[name]):.2f} | "
                    f"{1e3 * np.mean(times[name]):.2f} | "
                    f"{np.median(times[reference]) / np.median(times[name]):.2f}x | {diff:.1e} |"
                )
    best = {kind: np.median(times[(kind, "bound", "planner")]) for kind in KINDS}
    before = {kind: np.median(times[(kind, "plain", "defaults")]) for kind in KINDS}
    lines += [
        "",
        f"Interpreted / compiled (median): {before['interpreted'] / before['compiled']:.2f}x with plain calls and "
        f"defaults, {best['interpreted'] / best['compiled']:.2f}x with the planner's call and options.",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
