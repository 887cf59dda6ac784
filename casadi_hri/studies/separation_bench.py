"""The compiled latency with and without a structure option of the problem, side by side: fatrop and Ipopt, the
option off and on, interleaved on the bench scenarios. For the chance-constrained separation (issue 14,
``ProblemSpec.separation``) and the acceleration rows (issue 24, ``ProblemSpec.acceleration_limits``); printed by
``casadi-hri bench`` and ``scripts/separation_latency.py``."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from casadi_hri.core import codegen
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.sim.loop import RecedingHorizon
from casadi_hri.sim.planners import make_planner
from casadi_hri.sim.scenario import Scenario
from casadi_hri.studies.bench import DEFAULT_REPEATS

SEPARATION_BACKENDS = ("fatrop", "ipopt")


def separation_latency(
    scenarios: Sequence[Scenario],
    *,
    backends: Sequence[str] = SEPARATION_BACKENDS,
    repeats: int = DEFAULT_REPEATS,
    flags: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
    on_run: Callable[[str, bool, Scenario, object], None] | None = None,
    field: str = "separation",
) -> dict:
    """Compiled latency with and without a structure option, ``ProblemSpec.<field>`` (by default the
    chance-constrained separation), per backend, side by side: every repeat plans each scenario once with every
    (backend, option) solver, in a rotating order; the first (cold) window of each run is left out (unless it is the
    only one).

    Args:
        scenarios: the scenarios (one structure; the compiled solvers come from the shared cache).
        backends: the backends to compare.
        repeats: times each solver plans each scenario.
        flags: compiler flags (default ``codegen.DEFAULT_FLAGS``).
        progress: called with one-line progress messages.
        on_run: called as ``on_run(backend, on, scenario, result)`` after each run of the first repeat.
        field: the boolean field of :class:`~casadi_hri.core.spec.ProblemSpec` switched off and on.

    Returns:
        ``rows``: per (backend, option) the latency median, p95 and max [ms], the ratio of the median to the
        backend's without the option, the median iterations, the windows and the fallbacks (each row names the
        option's value under ``field``); ``load_average``: the 1-minute load average before the first and after each
        repeat; ``field``.
    """
    log = progress or (lambda _message: None)
    configs = [(backend, separation) for backend in backends for separation in (False, True)]
    solvers = {}
    for backend, separation in configs:
        spec = replace(scenarios[0].spec, **{field: separation})
        problem = Problem(scenarios[0].robot, spec)
        options = SolverOptions(backend=backend)
        solvers[backend, separation] = WindowSolver(
            problem, options, codegen.compiled_nlpsol(problem, options, flags=flags, progress=log)
        )
    latencies: dict = {config: [] for config in configs}
    iterations: dict = {config: [] for config in configs}
    fallbacks = dict.fromkeys(configs, 0)
    loads = [os.getloadavg()[0]]
    for repeat in range(repeats):
        for scenario in scenarios:
            shift = repeat % len(configs)
            for backend, separation in configs[shift:] + configs[:shift]:
                run = replace(scenario, spec=replace(scenario.spec, **{field: separation}))
                loop = RecedingHorizon(make_planner(run, solvers[backend, separation]), run.human, run.sim)
                result = loop.run(run.name)
                timed = result.replans[1:] or result.replans  # a one-window run keeps its window
                latencies[backend, separation] += [r.latency for r in timed]
                iterations[backend, separation] += [r.iterations for r in timed]
                fallbacks[backend, separation] += sum(r.fallback != "none" for r in result.replans)
                if repeat == 0 and on_run is not None:
                    on_run(backend, separation, run, result)
        loads.append(os.getloadavg()[0])
        log(f"{field} latency: repeat {repeat + 1}/{repeats} done")
    rows = []
    for backend, separation in configs:
        ms = 1e3 * np.asarray(latencies[backend, separation])
        rows.append(
            {
                "backend": backend,
                field: separation,
                "median_ms": float(np.median(ms)),
                "ratio": float(np.median(ms) / (1e3 * np.median(latencies[backend, False]))),
                "p95_ms": float(np.percentile(ms, 95)),
                "max_ms": float(ms.max()),
                "median_iterations": float(np.median(iterations[backend, separation])),
                "windows": len(ms),
                "fallbacks": fallbacks[backend, separation],
            }
        )
    return {"rows": rows, "load_average": loads, "field": field}
