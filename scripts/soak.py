"""Soak test: 10,000 consecutive replans of the built-in scenario with the compiled default solver (fatrop).

The scenario (Panda, N = 5, dt = 0.25 s, replanning every 2 knots, constant-velocity forecast of a synthetic reach)
is looped: when a run ends (goal reached at rest, or its time limit), the next one restarts from the start. The
script records every replan's latency, status and fallback, checks the safety invariant on every window's plan and
on every executed trajectory (``safety.limits.invariant_violations``, 1e-9), and samples the resident memory (psutil).
Memory growth is measured from the end of the warm-up to the end of the run.

Writes results/soak.md. Usage: python scripts/soak.py [--replans 10000] [--warmup 1000] [--no-codegen]
"""

from __future__ import annotations

import argparse
import gc
import platform
import sys
import time
from collections import Counter
from pathlib import Path

import casadi as ca
import numpy as np
import psutil

from casadi_hri.core.factory import make_solver
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import SolverOptions
from casadi_hri.provenance import machine_description
from casadi_hri.safety.limits import invariant_violations
from casadi_hri.sim.loop import RecedingHorizon
from casadi_hri.sim.planners import make_planner
from casadi_hri.sim.result import ReplanRecord
from casadi_hri.sim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
MEMORY_LIMIT_MB = 20.0  # allowed RSS growth after warm-up (issue 7)
RSS_PERIOD = 100  # replans between memory samples
PERCENTILES = (50, 90, 95, 99, 99.9)


class Soak:
    """Counts replans and checks each window's plan against the safety invariant as the loop emits it."""

    def __init__(self, problem: Problem, warmup: int) -> None:
        robot = problem.robot
        self.limits = (robot.lower, robot.upper, robot.velocity_limit, problem.spec.dt)
        self.warmup = warmup
        self.records: list[tuple[float, float, str, str]] = []  # latency, solver time [s], status, fallback
        self.violations: list[str] = []
        self.rss: list[tuple[int, float]] = []  # (replans done, RSS [MB])
        self.process = psutil.Process()

    def on_window(self, record: ReplanRecord, executed_q: np.ndarray) -> None:
        plan = record.plan_q
        for problem in invariant_violations(plan, np.diff(plan, axis=0) / self.limits[-1], *self.limits):
            self.violations.append(f"replan {len(self.records)}: plan {problem}")
        self.records.append((record.latency, record.solver_time, record.status, record.fallback))
        done = len(self.records)
        if done % RSS_PERIOD == 0 or done == self.warmup:
            self.rss.append((done, self.process.memory_info().rss / 2**20))


def run(replans: int, warmup: int, codegen: bool) -> tuple[Soak, dict]:
    scenario = load_scenario("default")
    problem = Problem(scenario.robot, scenario.spec)
    options = SolverOptions()  # the defaults a user gets
    start = time.perf_counter()
    solver = make_solver(problem, options, codegen, progress=lambda line: print(line, flush=True))
    build_time = time.perf_counter() - start
    soak = Soak(problem, warmup)
    loop = RecedingHorizon(make_planner(scenario, solver), scenario.human, scenario.sim, soak.on_window)
    runs, start = 0, time.perf_counter()
    while len(soak.records) < replans:
        result = loop.run(scenario.name)
        runs += 1
        for problem_ in invariant_violations(result.q, result.u, *soak.limits):
            soak.violations.append(f"run {runs}: executed trajectory {problem_}")
        del result
        if runs == 1 or runs % 50 == 0:
            print(f"run {runs}: {len(soak.records)} replans, RSS {soak.process.memory_info().rss / 2**20:.1f} MB")
    gc.collect()
    soak.rss.append((len(soak.records), soak.process.memory_info().rss / 2**20))
    info = {
        "scenario": scenario.name,
        "robot": scenario.robot.name,
        "horizon": scenario.spec.horizon,
        "solver": "compiled (factory.make_solver)" if codegen else "interpreted (expanded SX)",
        "backend": options.backend,
        "iteration_limit": options.iteration_limit(problem.spec),
        "build_time": build_time,
        "wall_time": time.perf_counter() - start,
        "runs": runs,
    }
    return soak, info


def report(soak: Soak, info: dict, command: str) -> tuple[str, bool]:
    latency = 1e3 * np.array([r[0] for r in soak.records])
    solver_time = 1e3 * np.array([r[1] for r in soak.records])
    outcomes = Counter((r[2], r[3]) for r in soak.records)
    after_warmup = [mb for done, mb in soak.rss if done >= soak.warmup]
    growth = after_warmup[-1] - after_warmup[0]
    peak_growth = max(after_warmup) - after_warmup[0]
    ok = not soak.violations and growth <= MEMORY_LIMIT_MB

    def row(name: str, values: np.ndarray) -> str:
        cells = " | ".join(f"{np.percentile(values, p):.2f}" for p in PERCENTILES)
        return f"| {name} | {cells} | {values.max():.2f} | {values.mean():.2f} |"

    lines = [
        "# Soak test: consecutive replans of the built-in scenario",
        "",
        f"Made by `{command}`.",
        "",
        f"- Scenario `{info['scenario']}` ({info['robot']}, N = {info['horizon']}), looped: {info['runs']} runs, "
        f"**{len(soak.records)} consecutive replans** in {info['wall_time']:.0f} s.",
        f"- Solver: {info['solver']}, {info['backend']}, {info['iteration_limit']} iterations max; build/load "
        f"{info['build_time']:.1f} s (cache hit or build; not counted).",
        f"- Machine: {machine_description()} (shared), one thread; Python {platform.python_version()}, "
        f"CasADi {ca.__version__}.",
        "",
        "## Latency [ms] (prediction available to plan returned)",
        "",
        "| | " + " | ".join(f"p{p:g}" for p in PERCENTILES) + " | max | mean |",
        "|---|" + "---|" * (len(PERCENTILES) + 2),
        row("latency", latency),
        row("solver call", solver_time),
        "",
        "## Outcomes (status, fallback)",
        "",
        "| status | fallback | replans |",
        "|---|---|---|",
        *[f"| {status} | {fallback} | {count} |" for (status, fallback), count in outcomes.most_common()],
        "",
        "## Safety invariant",
        "",
        f"Invariant violations (every window's plan and every executed trajectory, 1e-9): **{len(soak.violations)}**.",
        *[f"- {v}" for v in soak.violations[:20]],
        "",
        "## Resident memory",
        "",
        f"- RSS after the warm-up ({soak.warmup} replans): {after_warmup[0]:.1f} MB; at the end: "
        f"{after_warmup[-1]:.1f} MB.",
        f"- **Growth after warm-up: {growth:+.2f} MB** (peak {peak_growth:+.2f} MB; limit {MEMORY_LIMIT_MB:g} MB).",
        f"- Samples every {RSS_PERIOD} replans: min {min(after_warmup):.1f} MB, max {max(after_warmup):.1f} MB.",
        "",
        f"Result: **{'PASS' if ok else 'FAIL'}**.",
        "",
    ]
    return "\n".join(lines), ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replans", type=int, default=10_000, help="consecutive replans to run (default 10000)")
    parser.add_argument("--warmup", type=int, default=1_000, help="replans before memory is measured (default 1000)")
    parser.add_argument("--no-codegen", action="store_true", help="use the interpreted solver")
    parser.add_argument("--out", type=Path, default=REPO / "results" / "soak.md")
    args = parser.parse_args()
    if not 0 < args.warmup < args.replans:
        parser.error(f"need 0 < --warmup < --replans, got {args.warmup} and {args.replans}")
    soak, info = run(args.replans, args.warmup, not args.no_codegen)
    command = " ".join(["python", "scripts/soak.py", *sys.argv[1:]])
    text, ok = report(soak, info, command)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
