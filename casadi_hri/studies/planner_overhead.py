"""What ``Planner.step`` costs over the bare loop it replaced, measured side by side on the same windows.

The bare loop is the receding-horizon body as it stood before the planner API: pack the parameters, solve with the
shifted warm start, filter the limits (``enforce_limits``, NumPy), shift the plan. ``Planner.step`` does the same plus
its bookkeeping (forecast checks, the table rule, the executed-knot shift, the fallback state, the ``Step``), with the
limit and table rules in one generated call (``SafetyFilter.limits``). A third variant, the bare loop with that same
filter call, isolates the bookkeeping. All replay the windows that one run of a scenario planned, in lockstep on one
solver, rotating which goes first; all must emit the same plans.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from casadi_hri.core.solver import WindowSolver
from casadi_hri.planner.forecast import Forecast
from casadi_hri.planner.planner import Planner
from casadi_hri.safety.limits import enforce_limits
from casadi_hri.sim.loop import RecedingHorizon
from casadi_hri.sim.planners import make_planner
from casadi_hri.sim.scenario import Scenario


@dataclass(frozen=True)
class _Window:
    q: np.ndarray
    t: float
    forecast: Forecast
    terminal: np.ndarray | None


def _record(solver: WindowSolver, scenario: Scenario) -> list[_Window]:
    """The windows (measured state, time, forecast, terminal knot) of one run of the scenario."""
    loop = RecedingHorizon(make_planner(scenario, solver), scenario.human, scenario.sim)
    windows: list[_Window] = []
    step = loop.planner.step

    def recording(q, t, forecast, **kw):
        windows.append(_Window(np.array(q), t, forecast, kw.get("x_terminal")))
        return step(q, t, forecast, **kw)

    loop.planner.step = recording
    loop.run(scenario.name)
    return windows


class _BareLoop:
    """The loop body before the planner API, on the planner's own solver and packing (successful windows only)."""

    def __init__(self, planner: Planner, generated_filter: bool = False) -> None:
        self.planner, self.guess, self.duals, self.generated_filter = planner, None, None, generated_filter

    def step(self, window: _Window, knot: int) -> tuple[float, np.ndarray]:
        planner, robot = self.planner, self.planner.robot
        R, dt = planner.settings.replan_every, planner.spec.dt
        start = time.perf_counter()
        means, covs = window.forecast.means, window.forecast.covs
        p = planner.pack(window.q, knot, means, covs)
        plan = planner.solver.solve(window.q, p, self.guess, self.duals, window.terminal)
        if self.generated_filter:
            X, U = planner.filter.limits(window.q, plan.U)
        else:
            X, U = enforce_limits(window.q, plan.U, robot.lower, robot.upper, robot.velocity_limit, dt)
        self.duals = (plan.lam_x, plan.lam_g)
        self.guess = (np.vstack([X[R:], np.repeat(X[-1:], R, 0)]), np.vstack([U[R:], np.zeros((R, robot.nq))]))
        return time.perf_counter() - start, X


def planner_overhead(solver: WindowSolver, scenarios: Sequence[Scenario], repeats: int = 3) -> dict:
    """Median latency per replan [s] of the bare loop, of ``Planner.step`` and of the bare loop with the step's
    generated filter on the same windows, and the differences; ``max_plan_difference`` [rad] checks that all emitted
    the same plans."""
    bare_times, step_times, filtered_times, differences = [], [], [], []
    for scenario in scenarios:
        windows = _record(solver, scenario)
        R = scenario.planning.replan_every
        for repeat in range(repeats):
            planner = make_planner(scenario, solver)
            bare, filtered = _BareLoop(planner), _BareLoop(planner, generated_filter=True)
            for index, window in enumerate(windows):
                knot = index * R
                executed = 0 if index == 0 else R
                results = {}
                for which in (np.arange(3) + index + repeat) % 3:
                    if which == 0:
                        results[0] = bare.step(window, knot)
                    elif which == 1:
                        results[1] = _timed_step(planner, window, executed)
                    else:
                        results[2] = filtered.step(window, knot)
                bare_times.append(results[0][0])
                step_times.append(results[1][0])
                filtered_times.append(results[2][0])
                differences.append(max(float(np.max(np.abs(results[0][1] - results[k][1]))) for k in (1, 2)))
    bare, step, filtered_median = (float(np.median(t)) for t in (bare_times, step_times, filtered_times))
    return {
        "windows": len(bare_times),
        "bare_median": bare,
        "step_median": step,
        "overhead_median": step - bare,
        "overhead_of_medians_per_window": float(np.median(np.subtract(step_times, bare_times))),
        "bare_generated_filter_median": filtered_median,
        "bookkeeping_of_medians_per_window": float(np.median(np.subtract(step_times, filtered_times))),
        "max_plan_difference": max(differences, default=0.0),
    }


def _timed_step(planner: Planner, window: _Window, executed: int) -> tuple[float, np.ndarray]:
    step = planner.step(window.q, window.t, window.forecast, executed=executed, x_terminal=window.terminal)
    return step.timings["total"], step.X
