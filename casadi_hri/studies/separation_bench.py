"""The compiled latency of the plain problem, with the chance-constrained separation (issue 14), with the
speed-and-separation rule (``ProblemSpec.ssm``, issue 24) and with the acceleration rows
(``ProblemSpec.acceleration_limits``) side by side: fatrop and Ipopt, each variant, interleaved
on the bench scenarios; printed by ``casadi-hri bench`` (``--quick``: fatrop, one repeat) and
``scripts/separation_latency.py``."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace

import numpy as np

from casadi_hri.core.factory import make_solver
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.solver import SolverOptions
from casadi_hri.sim.loop import RecedingHorizon
from casadi_hri.sim.planners import make_planner
from casadi_hri.sim.scenario import Scenario
from casadi_hri.studies.bench import DEFAULT_REPEATS, per_iteration_ms

SEPARATION_BACKENDS = ("fatrop", "ipopt")
VARIANTS = {
    "off": {},
    "on": {"separation": True},
    "ssm": {"ssm": True},
    "acceleration": {"acceleration_limits": True},
}
"""The compared structures by name: the plain problem, the chance-constrained separation, the SSM rule (which
includes the separation rows) and the acceleration rows: the :class:`ProblemSpec` fields each sets (the others
off)."""


class WindowTimes:
    """The timed windows of runs (the first, cold window of each left out, unless it is the only one): latencies [s],
    iterations and solver times [s]; and the fallbacks of all windows."""

    def __init__(self) -> None:
        self.latencies: list[float] = []
        self.iterations: list[int] = []
        self.solver_times: list[float] = []
        self.fallbacks = 0

    def add(self, result) -> None:
        """Add a run's :class:`~casadi_hri.sim.result.RunResult`."""
        timed = result.replans[1:] or result.replans  # a one-window run keeps its window
        self.latencies += [r.latency for r in timed]
        self.iterations += [r.iterations for r in timed]
        self.solver_times += [r.solver_time for r in timed]
        self.fallbacks += sum(r.fallback != "none" for r in result.replans)

    def row(self, reference: WindowTimes) -> dict:
        """The latency median, ratio of the median to ``reference``'s, p95 and max [ms], the median iterations and
        solver time per iteration [ms], the windows and the fallbacks."""
        ms = 1e3 * np.asarray(self.latencies)
        return {
            "median_ms": float(np.median(ms)),
            "ratio": float(np.median(ms) / (1e3 * np.median(reference.latencies))),
            "p95_ms": float(np.percentile(ms, 95)),
            "max_ms": float(ms.max()),
            "median_iterations": float(np.median(self.iterations)),
            "per_iteration_ms": per_iteration_ms(self.solver_times, self.iterations),
            "windows": len(ms),
            "fallbacks": self.fallbacks,
        }


def interleaved(
    configs: Sequence, scenarios: Sequence[Scenario], repeats: int, loads: list[float], log: Callable[[str], None]
) -> Iterator[tuple[int, Scenario, object]]:
    """Every (repeat, scenario, config) to time, side by side: each repeat runs every scenario with every config, its
    first config one later than the previous repeat's; ``loads`` gets the 1-minute load average before the first
    and after each repeat."""
    loads.append(os.getloadavg()[0])
    for repeat in range(repeats):
        for scenario in scenarios:
            shift = repeat % len(configs)
            for config in [*configs[shift:], *configs[:shift]]:
                yield repeat, scenario, config
        loads.append(os.getloadavg()[0])
        log(f"repeat {repeat + 1}/{repeats} done")


def variant_spec(spec: ProblemSpec, variant: str) -> ProblemSpec:
    """``spec`` with the separation, the SSM rule and the acceleration rows as :data:`VARIANTS` names them."""
    off = {"separation": False, "ssm": False, "acceleration_limits": False}
    return replace(spec, **{**off, **VARIANTS[variant]})


def separation_latency(
    scenarios: Sequence[Scenario],
    *,
    backends: Sequence[str] = SEPARATION_BACKENDS,
    repeats: int = DEFAULT_REPEATS,
    flags: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
    on_run: Callable[[str, str, Scenario, object], None] | None = None,
    variants: Sequence[str] = tuple(VARIANTS),
) -> dict:
    """Compiled latency of the :data:`VARIANTS` (plain, ``ProblemSpec.separation``, ``ProblemSpec.ssm``), per
    backend, side by side: every repeat plans each scenario once with every (backend, variant) solver, in a rotating
    order; the first (cold) window of each run is left out (unless it is the only one).

    Args:
        scenarios: the scenarios (one structure; the compiled solvers come from the shared cache).
        backends: the backends to compare.
        repeats: times each solver plans each scenario.
        flags: compiler flags (default ``casadi_hri.core.codegen.DEFAULT_FLAGS``).
        progress: called with one-line progress messages.
        on_run: called as ``on_run(backend, variant, scenario, result)`` after each run of the first repeat.
        variants: the :data:`VARIANTS` to compare ("off", the reference of the ratios, among them).

    Returns:
        ``rows``: per (backend, variant) the latency median, p95 and max [ms], the ratio of the median to the
        backend's plain problem, the median iterations and the median solver time per iteration [ms]
        (:func:`~casadi_hri.studies.bench.per_iteration_ms`), the windows and the fallbacks (``separation``: whether the
        separation rows are on); ``load_average``: the 1-minute load average before the first and after each repeat.
    """
    log = progress or (lambda _message: None)
    configs = [(backend, variant) for backend in backends for variant in variants]
    solvers = {}
    for backend, variant in configs:
        problem = Problem(scenarios[0].robot, variant_spec(scenarios[0].spec, variant))
        options = SolverOptions(backend=backend)
        solvers[backend, variant] = make_solver(problem, options, flags=flags, progress=log)
    times, loads = {config: WindowTimes() for config in configs}, []
    for repeat, scenario, (backend, variant) in interleaved(configs, scenarios, repeats, loads, log):
        run = replace(scenario, spec=variant_spec(scenario.spec, variant))
        result = RecedingHorizon(make_planner(run, solvers[backend, variant]), run.human, run.sim).run(run.name)
        times[backend, variant].add(result)
        if repeat == 0 and on_run is not None:
            on_run(backend, variant, run, result)
    rows = [
        {
            "backend": backend,
            "variant": variant,
            "separation": variant != "off",
            **times[backend, variant].row(times[backend, "off"]),
        }
        for backend, variant in configs
    ]
    return {"rows": rows, "load_average": loads}
