"""Solver benchmark (``casadi-hri bench``): interpreted Ipopt, compiled Ipopt, compiled fatrop (the default) and the
real-time-iteration mode (1 and 2 SQP steps), side by side.

Set-up: the paper's configuration (iiwa14, 6 knots, 11 human joints, paper weights) on the 4 paper scenarios, each
planned in receding-horizon order with warm starts, exactly as ``run_scenario(load_scenario("paper-N", data_dir))``
does; without a data folder, the built-in ``default`` scenario. All solvers run in one process, interleaved: for
each scenario and repeat, every solver plans the scenario once, and the order of the solvers rotates from one repeat
to the next so that they share the machine's noise.

Per solver: the latency per replan (PROTOCOL.md Lat: from prediction available to plan returned, parameter packing
and warm start included) split into Python, the NLP functions and the solver's own work; p99 and max by window kind;
the task total; the iterations; the cost gap to converged Ipopt on the same inputs, window by window; the limit and
table violations of the emitted plans; the ratios against interpreted and compiled Ipopt. One-time costs: building
the symbolic problem, setting up the interpreted solver, the cold compile (into a fresh temporary cache) and the
cached load (a cache hit plus loading the library). The page and the command are in :mod:`.bench_report`, the
separation comparison in :mod:`.separation_bench`. Over 400 lines because the measurement is one procedure (set-up,
interleaved runs, recorded windows and their cost gaps, summary) whose parts share the solver table.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from casadi_hri.core import codegen, factory
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.exceptions import ConfigError
from casadi_hri.progress import manual
from casadi_hri.provenance import machine_description
from casadi_hri.sim.loop import RecedingHorizon
from casadi_hri.sim.planners import make_planner
from casadi_hri.sim.scenario import PAPER_SCENES, Scenario, load_scenario

SCHEMA = "casadi_hri.bench/2"
INTERPRETED_IPOPT = "ipopt (interpreted)"
COMPILED_IPOPT = "ipopt (compiled)"
COMPILED_FATROP = "fatrop (compiled)"
REFERENCE = INTERPRETED_IPOPT  # the ratios are against this one
RTI_1 = "rti, 1 step (compiled)"
RTI_2 = "rti, 2 steps (compiled)"
SOLVERS: dict[str, tuple[str, bool, int]] = {  # name -> (backend, compiled, RTI steps or 0)
    INTERPRETED_IPOPT: ("ipopt", False, 0),
    COMPILED_IPOPT: ("ipopt", True, 0),
    COMPILED_FATROP: ("fatrop", True, 0),
    RTI_1: ("fatrop", True, 1),
    RTI_2: ("fatrop", True, 2),
}
DEFAULT_SOLVER = COMPILED_FATROP  # what run, eval and the planner use by default
QUICK_SOLVERS = (COMPILED_IPOPT, COMPILED_FATROP, RTI_2)  # --quick: compiled solvers from the cache, one repeat
FALLBACK_SCENARIO = "default"
DEFAULT_REPEATS = 3
TIGHT_TOL = 1e-9  # the converged reference of the cost gaps: compiled Ipopt at this tolerance, on the same inputs
TABLE_TOL = 1e-6  # [m] a robot point below z_floor by more than this counts as a table violation
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")  # recorded: they set the BLAS/OpenMP pools


@dataclass(frozen=True)
class OneTime:
    """One-time costs of a solver [s] (None where they do not apply).

    Attributes:
        setup: building the solver object from the symbolic problem (interpreted: ``nlpsol`` with ``expand``).
        generate: generating the C code.
        cold_compile: compiling it in a fresh cache.
        cached_load: a cache hit plus loading the library into a solver.
        c_lines: lines of generated C.
        so_size: size of the shared object [bytes].
    """

    setup: float | None = None
    generate: float | None = None
    cold_compile: float | None = None
    cached_load: float | None = None
    c_lines: int | None = None
    so_size: int | None = None


def _process_threads() -> int | None:
    """Threads of this process (Linux), or None where /proc is missing."""
    tasks = Path("/proc/self/task")
    return len(list(tasks.iterdir())) if tasks.is_dir() else None


def bench_scenarios(data_dir: Path | None) -> list[Scenario]:
    """The paper scenarios when ``data_dir`` is given, else the built-in fallback."""
    if data_dir is None:
        return [load_scenario(FALLBACK_SCENARIO)]
    return [load_scenario(f"paper-{n}", data_dir) for n in PAPER_SCENES]


def _prepare(
    problem: Problem,
    name: str,
    flags: Sequence[str] | None,
    progress: Callable[[str], None],
    fresh_cache: bool = True,
) -> tuple[WindowSolver, OneTime]:
    """The window solver of one benchmarked solver, with its one-time costs (cold compile in a fresh cache unless
    ``fresh_cache`` is False: then the shared cache, and no compile time)."""
    backend, compiled, rti_steps = SOLVERS[name]
    options = SolverOptions(backend=backend, rti_steps=rti_steps)
    if rti_steps:  # the compiled fatrop library of the shared cache, plus the SQP: set-up time only
        start = time.perf_counter()
        solver = factory.make_solver(problem, options, flags=flags, progress=progress)
        return solver, OneTime(setup=time.perf_counter() - start)
    if not compiled:
        start = time.perf_counter()
        solver = WindowSolver(problem, options)
        return solver, OneTime(setup=time.perf_counter() - start)
    if not fresh_cache:
        start = time.perf_counter()
        solver = factory.make_solver(problem, options, flags=flags, progress=progress)
        return solver, OneTime(cached_load=time.perf_counter() - start)
    with tempfile.TemporaryDirectory(prefix="casadi_hri_bench_") as fresh:
        progress(f"{name}: cold compile in a fresh cache")
        artifact, _ = codegen.build_artifact(problem, options, flags=flags, cache_dir=Path(fresh), progress=progress)
        start = time.perf_counter()
        cached, built = codegen.build_artifact(problem, options, flags=flags, cache_dir=Path(fresh))
        nlpsol = codegen.load_nlpsol(problem, options, cached)
        cached_load = time.perf_counter() - start
        if built:
            raise ConfigError(f"the cache in {fresh} missed a key it had just built ({artifact.key})")
        start = time.perf_counter()
        solver = WindowSolver(problem, options, nlpsol, cached.path)
        setup = time.perf_counter() - start
    # The library is loaded in memory; the temporary cache folder may go.
    return solver, OneTime(
        setup=setup,
        generate=artifact.generate_time,
        cold_compile=artifact.compile_time,
        cached_load=cached_load,
        c_lines=artifact.c_lines,
        so_size=artifact.size,
    )


def run_bench(
    scenarios: Sequence[Scenario],
    *,
    repeats: int = DEFAULT_REPEATS,
    flags: Sequence[str] | None = None,
    solvers: Sequence[str] = tuple(SOLVERS),
    progress: Callable[[str], None] | None = None,
    fresh_cache: bool = True,
) -> dict:
    """Time the solvers side by side on the scenarios (see the module docstring).

    Args:
        scenarios: scenarios sharing one structure (robot and :class:`ProblemSpec`).
        repeats: times each solver plans each scenario.
        flags: compiler flags of the compiled solvers (default ``codegen.DEFAULT_FLAGS``).
        solvers: names from :data:`SOLVERS`; the first is the reference of the speed-ups (interpreted Ipopt in
            the full benchmark); compiled Ipopt must be among them (the reference of the cost gaps and the ratios).
        progress: called with one-line progress messages.
        fresh_cache: time a cold compile in a fresh cache (False: load the compiled solvers from the shared cache).

    Returns:
        The report as plain JSON values (schema :data:`SCHEMA`).

    Raises:
        ConfigError: no scenario, scenarios of different structures, unknown solver names or repeats < 1.
    """
    log = progress or (lambda _message: None)
    unknown = [name for name in solvers if name not in SOLVERS]
    if unknown or COMPILED_IPOPT not in solvers:
        raise ConfigError(f"solvers must be among {list(SOLVERS)} and include {COMPILED_IPOPT!r}; got {list(solvers)}")
    reference = solvers[0]
    if not scenarios or not isinstance(repeats, int) or repeats < 1:
        raise ConfigError(f"need at least one scenario and repeats >= 1; got {len(scenarios)}, {repeats!r}")
    first = scenarios[0]
    mixed = [s.name for s in scenarios if s.robot.name != first.robot.name or s.spec != first.spec]
    if mixed:
        raise ConfigError(f"scenarios {mixed} do not share the structure of {first.name!r}; bench them separately")

    start = time.perf_counter()
    problem = Problem(first.robot, first.spec)
    build_time = time.perf_counter() - start
    log(f"symbolic problem built in {build_time:.2f} s")
    prepared = {name: _prepare(problem, name, flags, log, fresh_cache) for name in solvers}
    # First repeat: the inputs and the plan's cost of every window each solver planned, for the cost gaps.
    windows: dict[str, list[tuple[Window, float]]] = {name: [] for name in solvers}

    runs: dict[str, list[dict]] = {name: [] for name in solvers}
    order = list(solvers)
    runs_bar = manual("bench runs", repeats * len(scenarios) * len(order), unit="run")
    for repeat in range(repeats):
        for scenario in scenarios:
            for name in order:
                runs_bar.update(1)
                solver = prepared[name][0]
                function_times: list[float] = []
                kinds: list[str] = []
                record_into = windows[name] if repeat == 0 else None
                loop = RecedingHorizon(
                    make_planner(scenario, solver),
                    scenario.human,
                    scenario.sim,
                    on_window=lambda record, _q, s=solver, f=function_times, k=kinds, w=record_into, n=scenario.name: (
                        f.append(_function_time(s) if record.iterations >= 0 else 0.0),
                        k.append(_keep_window(s, n, len(k), w, record)),
                    ),
                )
                result = loop.run(scenario.name)
                runs[name].append(
                    {
                        "scenario": scenario.name,
                        "repeat": repeat,
                        "latency": [r.latency for r in result.replans],
                        "solver_time": [r.solver_time for r in result.replans],
                        "function_time": function_times,
                        "iterations": [r.iterations for r in result.replans],
                        "cost": [float(sum(r.cost.values())) for r in result.replans],
                        "status": [r.status for r in result.replans],
                        "fallback": [r.fallback for r in result.replans],
                        "kind": kinds,
                        "violations": [_violations(problem, r.plan_q) for r in result.replans],
                    }
                )
            log(f"repeat {repeat + 1}/{repeats}, {scenario.name}: done")
            order = order[1:] + order[:1]
    runs_bar.close()

    per_solver = {name: _summary(runs[name]) for name in solvers}
    gaps = _cost_gaps(problem, windows, flags, log)
    ref_lat, ipopt_lat = per_solver[reference]["latency_ms"], per_solver[COMPILED_IPOPT]["latency_ms"]
    for name, summary in per_solver.items():
        lat = summary["latency_ms"]
        summary["speedup_median"] = ref_lat["median"] / lat["median"]
        summary["speedup_mean"] = ref_lat["mean"] / lat["mean"]
        summary["vs_compiled_ipopt_median"] = lat["median"] / ipopt_lat["median"]
        summary["cost_gap"] = gaps[name]
        summary["one_time"] = asdict(prepared[name][1])
    return {
        "schema": SCHEMA,
        "machine": {
            "description": machine_description(),
            "cores": os.cpu_count(),
            "threads_used": 1,
            "process_threads": _process_threads(),
            "thread_env": {name: os.environ.get(name) for name in THREAD_ENV},
            "load_average_at_end": list(os.getloadavg()),
            "casadi": ca.__version__,
        },
        "config": {
            "scenarios": [s.name for s in scenarios],
            "robot": first.robot.name,
            "knots": first.spec.knots,
            "dt": first.spec.dt,
            "human_joints": len(first.spec.human_joints),
            "weights": dict(first.weights),
            "repeats": repeats,
            "replans_per_solver": sum(len(run["latency"]) for run in runs[reference]),
            "reference": reference,
            "flags": list(codegen.DEFAULT_FLAGS if flags is None else flags),
        },
        "build_time": build_time,
        "solvers": per_solver,
        "runs": runs,
    }


WINDOW_KINDS = ("first", "middle", "terminal")


@dataclass(frozen=True, eq=False)
class Window:
    """The inputs of one window solve, replayable with any solver (the decision vector's order is the solvers').

    Attributes:
        scenario: the scenario's name.
        index: the window's index in its run.
        kind: "first" (cold start), "terminal" (x_N fixed to the target) or "middle".
        x0: measured state (nq,) [rad].
        p: packed parameters.
        guess: the (X, U) initial guess the loop gave.
        x_terminal: the fixed last knot (nq,) [rad], or None.
        v0: the measured velocity of the acceleration rows (nq,) [rad/s], or None (a problem without them).
    """

    scenario: str
    index: int
    kind: str
    x0: np.ndarray
    p: np.ndarray
    guess: tuple[np.ndarray, np.ndarray]
    x_terminal: np.ndarray | None
    v0: np.ndarray | None = None


def window_of(solver: WindowSolver, scenario: str, index: int, kind: str) -> Window:
    """The :class:`Window` of the solver's last solve (its inputs)."""
    inputs, problem, nq = solver.last_inputs, solver.problem, solver.problem.robot.nq
    lbx, ubx = inputs["lbx"], inputs["ubx"]
    X, U = problem.decision.split(inputs["x0"])
    terminal = ubx[problem.terminal_slice].copy() if kind == "terminal" else None
    v0 = lbx[nq : 2 * nq].copy() if problem.n_acc else None
    return Window(scenario, index, kind, lbx[:nq].copy(), inputs["p"].copy(), (X, U), terminal, v0)


def record_windows(solver: WindowSolver, scenarios: Sequence[Scenario]) -> list[Window]:
    """Every window that ``solver`` plans on the scenarios (receding horizon with warm starts, as ``run``)."""
    windows: list[Window] = []
    for scenario in scenarios:
        first = len(windows)

        def keep(_record, _q, name: str = scenario.name, first: int = first) -> None:
            index = len(windows) - first
            windows.append(window_of(solver, name, index, _window_kind(solver, index)))

        RecedingHorizon(make_planner(scenario, solver), scenario.human, scenario.sim, on_window=keep).run()
    return windows


def solve_window(solver: WindowSolver, window: Window):
    """Solve a recorded window: the :class:`~casadi_hri.core.solver.PlanResult`."""
    velocity = {} if window.v0 is None else {"v0": window.v0}
    return solver.solve(window.x0, window.p, window.guess, None, window.x_terminal, **velocity)


def _function_time(solver: WindowSolver) -> float:
    """Wall time [s] the last solve spent evaluating the NLP functions (f, g, their derivatives, the Hessian)."""
    return float(sum(value for key, value in solver.stats.items() if key.startswith("t_wall_nlp_")))


def _window_kind(solver: WindowSolver, index: int) -> str:
    """The kind of the window just solved: "terminal" (x_N fixed), "first" (index 0) or "middle"."""
    inputs, terminal = solver.last_inputs, solver.problem.terminal_slice
    if inputs and np.all(inputs["lbx"][terminal] == inputs["ubx"][terminal]):
        return "terminal"
    return "first" if index == 0 else "middle"


def _keep_window(
    solver: WindowSolver, scenario: str, index: int, into: list[tuple[Window, float]] | None, record
) -> str:
    """The kind of the window just solved; with ``into``, append its inputs and its plan's cost there when the plan
    was emitted (no fallback)."""
    kind = _window_kind(solver, index)
    if into is not None and record.fallback == "none":
        into.append((window_of(solver, scenario, index, kind), float(sum(record.cost.values()))))
    return kind


def _violations(problem: Problem, plan_q: list) -> int:
    """Knots of an emitted plan that break the joint limits (1e-9 rad) or put a robot point under the table."""
    q = np.asarray(plan_q, dtype=float)
    robot = problem.robot
    bad = np.any((q < robot.lower - 1e-9) | (q > robot.upper + 1e-9), axis=1)
    if problem.spec.z_floor is not None:
        z = np.array([np.asarray(problem.fk(knot)[0])[2] for knot in q])
        bad |= np.any(z < problem.spec.z_floor - TABLE_TOL, axis=1)
    return int(np.sum(bad))


def _cost_gaps(
    problem: Problem,
    windows: dict[str, list[tuple[Window, float]]],
    flags: Sequence[str] | None,
    log: Callable[[str], None],
) -> dict[str, dict]:
    """Per solver, the relative cost gap of its plans to compiled Ipopt converged to :data:`TIGHT_TOL` on the same
    inputs, window by window (the windows each solver planned in the first repeat): mean and max, overall and by
    kind."""
    options = SolverOptions(backend="ipopt", tol=TIGHT_TOL)
    reference = factory.make_solver(problem, options, flags=flags, progress=log)
    log("cost gaps: converged Ipopt on every recorded window")
    gaps: dict[str, dict] = {}
    for name, recorded in windows.items():
        solver_costs = np.array([cost for _, cost in recorded])
        ref = np.array([solve_window(reference, window).cost for window, _ in recorded])
        gap = (solver_costs - ref) / np.abs(ref)
        kinds = np.array([window.kind for window, _ in recorded])
        gaps[name] = {
            "windows": [f"{window.scenario}#{window.index}" for window, _ in recorded],
            "gaps_pct": (100 * gap).tolist(),  # window by window, in the order of ``windows``
            "mean_pct": float(100 * (solver_costs.mean() - ref.mean()) / abs(ref.mean())) if len(ref) else np.nan,
            "max_pct": float(100 * np.max(gap)) if len(gap) else np.nan,
            "by_kind": {
                kind: {
                    "mean_pct": float(100 * np.mean(gap[kinds == kind])),
                    "max_pct": float(100 * np.max(gap[kinds == kind])),
                }
                for kind in WINDOW_KINDS
                if np.any(kinds == kind)
            },
        }
    return gaps


def _percentiles(values_s: Sequence[float]) -> dict[str, float]:
    """median, p95, p99, max and mean [ms] of durations [s] (numpy percentiles, linear interpolation)."""
    ms = 1e3 * np.asarray(values_s, dtype=float)
    if not ms.size:
        return {key: float("nan") for key in ("median", "p95", "p99", "max", "mean")}
    median, p95, p99 = np.percentile(ms, [50, 95, 99])
    return {"median": median, "p95": p95, "p99": p99, "max": float(ms.max()), "mean": float(ms.mean())}


def per_iteration_ms(solver_time: Sequence[float], iterations: Sequence[int]) -> float:
    """The median over the windows that iterated of the solver call's time per iteration [ms] (from times [s]): what
    an iteration costs, apart from how many a window needs (NaN when no window iterated)."""
    time, count = np.asarray(solver_time, dtype=float), np.asarray(iterations)
    iterated = count > 0
    return float(np.median(1e3 * time[iterated] / count[iterated])) if iterated.any() else float("nan")


def _summary(runs: list[dict]) -> dict:
    def pooled(key: str) -> list:
        return [value for run in runs for value in run[key]]

    iterations = np.array(pooled("iterations"))
    statuses = pooled("status")
    latency, solver_time, function_time = (np.array(pooled(key)) for key in ("latency", "solver_time", "function_time"))
    kinds = np.array(pooled("kind"))
    return {
        "latency_ms": _percentiles(latency),
        "solver_ms": _percentiles(solver_time),
        "function_ms": _percentiles(function_time),
        "solver_own_ms": _percentiles(solver_time - function_time),
        "python_ms": _percentiles(latency - solver_time),
        "by_kind_ms": {kind: _percentiles(latency[kinds == kind]) for kind in WINDOW_KINDS if np.any(kinds == kind)},
        "iterations_by_kind": {
            kind: float(np.mean(iterations[kinds == kind])) for kind in WINDOW_KINDS if np.any(kinds == kind)
        },
        "task_total_ms": _percentiles([sum(run["latency"]) for run in runs]),
        "windows_per_task": float(np.mean([len(run["latency"]) for run in runs])),
        "iterations_mean": float(np.mean(iterations)),
        "iterations_max": int(np.max(iterations)),
        "per_iteration_ms": per_iteration_ms(solver_time, iterations),
        "cost_mean": float(np.mean(pooled("cost"))),
        "fallbacks": sum(f != "none" for f in pooled("fallback")),
        "violations": int(sum(pooled("violations"))),
        "statuses": {status: statuses.count(status) for status in sorted(set(statuses))},
        "per_scenario_median_ms": {
            name: float(1e3 * np.median([v for run in runs if run["scenario"] == name for v in run["latency"]]))
            for name in dict.fromkeys(run["scenario"] for run in runs)
        },
    }
