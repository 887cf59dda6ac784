"""The benchmark's page (``bench.md``, ``bench.json``, the previous numbers beside the new ones) and the
``casadi-hri bench`` command: run, print, write."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from casadi_hri.core import factory
from casadi_hri.core.problem import Problem
from casadi_hri.provenance import command_line, machine_description, provenance
from casadi_hri.storage import atomic_write, make_folder
from casadi_hri.studies.bench import (
    DEFAULT_SOLVER,
    QUICK_SOLVERS,
    REFERENCE,
    SCHEMA,
    TIGHT_TOL,
    WINDOW_KINDS,
    bench_scenarios,
    run_bench,
)
from casadi_hri.studies.people_bench import CELLS, FAR, WALK_SPEED, people_latency
from casadi_hri.studies.planner_overhead import planner_overhead
from casadi_hri.studies.separation_bench import separation_latency
from casadi_hri.tables import pipe_table

BENCH_FILES = ("bench.md", "bench.json")  # what ``casadi-hri bench`` writes into its --out-dir
PEOPLE_FILES = ("bench_people.md", "bench_people.json")  # what ``casadi-hri bench --people`` writes


def separation_markdown(report: dict) -> list[str]:
    """The markdown lines of a :func:`separation_latency` report."""
    loads = report["load_average"]
    header = ["backend", "variant", "median [ms]", "ratio to off", "p95 [ms]", "max [ms]", "median iterations"]
    header += ["solver per iteration [ms]"]
    rows = [
        [
            row["backend"],
            row["variant"],
            *(f"{row[k]:.2f}" for k in ("median_ms", "ratio", "p95_ms", "max_ms")),
            f"{row['median_iterations']:.1f}",
            f"{row['per_iteration_ms']:.3f}",
            row["windows"],
            row["fallbacks"],
        ]
        for row in report["rows"]
    ]
    lines = pipe_table([*header, "windows", "fallbacks"], rows)
    return [f"Load average {min(loads):.1f}-{max(loads):.1f} during these runs.", "", *lines]


def _fmt(value: float | None, scale: float = 1.0, digits: int = 2) -> str:
    return "–" if value is None else f"{scale * value:.{digits}f}"


def format_markdown(report: dict, command: str, previous: dict | None = None) -> str:
    """The report as a markdown page, with the command and the machine in its header; ``previous`` (an earlier
    report) adds its latencies beside the new ones."""
    cfg, machine = report["config"], report["machine"]
    reference = cfg.get("reference", REFERENCE)
    lines = [
        "# Solver benchmark",
        "",
        f"Made by `{command}`.",
        "",
        f"- Machine: {machine['description']}; {machine['cores']} cores; the solvers run on {machine['threads_used']} "
        f"thread (the process holds {machine['process_threads']}: BLAS/OpenMP pools; "
        f"{', '.join(f'{k}={v}' for k, v in machine['thread_env'].items())}); load average at the end "
        f"{', '.join(f'{v:.2f}' for v in machine['load_average_at_end'])} "
        "(the machine is shared with other engineers' jobs: compare the solvers within this run, not across runs). "
        f"CasADi {machine['casadi']}.",
        f"- Set-up: {', '.join(cfg['scenarios'])}; {cfg['robot']}, {cfg['knots']} knots, dt {cfg['dt']} s, "
        f"{cfg['human_joints']} human joints, receding horizon with warm starts; {cfg['repeats']} repeats, "
        f"{cfg['replans_per_solver']} replans per solver, solvers interleaved. Compiler flags "
        f"`{' '.join(cfg['flags'])}`. Default solver: {DEFAULT_SOLVER}.",
        "- Latency: PROTOCOL.md Lat (prediction available to plan returned, packing, warm start and the limit filter "
        "included), split into Python (latency minus the solver call), the NLP functions (f, g, their derivatives "
        "and the Hessian, from the solver's own timers) and the solver's own work (linear algebra, line search, "
        "bookkeeping). Task: the sum of the latencies of one run of a scenario.",
        "",
    ]
    header = ["solver", "median [ms]", "p95", "p99", "max", "vs compiled Ipopt (median)", "Python median [ms]"]
    header += ["NLP functions median", "solver's own median", "task total median [ms]", "iterations (mean / max)"]
    header += ["solver per iteration [ms]"]
    lines += pipe_table(
        [*header, "fallbacks", "limit or table violations"],
        [
            [
                name,
                *(f"{s['latency_ms'][k]:.2f}" for k in ("median", "p95", "p99", "max")),
                f"{s['vs_compiled_ipopt_median']:.2f}x",
                f"{s['python_ms']['median']:.3f}",
                f"{s['function_ms']['median']:.2f}",
                f"{s['solver_own_ms']['median']:.2f}",
                f"{s['task_total_ms']['median']:.1f} ({s['windows_per_task']:.0f} windows)",
                f"{s['iterations_mean']:.1f} / {s['iterations_max']}",
                f"{s['per_iteration_ms']:.3f}",
                s["fallbacks"],
                s["violations"],
            ]
            for name, s in report["solvers"].items()
        ],
    )
    lines += [
        "",
        f"Speed-up over {reference} (median): "
        + ", ".join(f"{name} {s['speedup_median']:.1f}x" for name, s in report["solvers"].items())
        + ".",
        "",
        "## By window kind",
        "",
        "first: the cold first window of a run; terminal: the last window, x_N fixed to the target; middle: the rest.",
        "",
    ]
    lines += pipe_table(
        ["solver", "kind", "median [ms]", "p99", "max", "iterations (mean)"],
        [
            [name, kind, *(f"{lat[k]:.2f}" for k in ("median", "p99", "max")), f"{s['iterations_by_kind'][kind]:.1f}"]
            for name, s in report["solvers"].items()
            for kind, lat in s["by_kind_ms"].items()
        ],
    )
    lines += [
        "",
        "## Cost gap to converged Ipopt, on the same inputs",
        "",
        f"Each window a solver planned (first repeat) is solved again by compiled Ipopt at tol {TIGHT_TOL:g}; gap = "
        "(cost - reference) / |reference|. Mean: of the mean costs. Negative: a lower cost than Ipopt's.",
        "",
    ]
    rows = []
    for name, s in report["solvers"].items():
        gap = s["cost_gap"]
        by_kind = [gap["by_kind"].get(kind) for kind in WINDOW_KINDS]
        cells = [("–" if k is None else f"{k['mean_pct']:+.3f} / {k['max_pct']:+.3f}") for k in by_kind]
        rows.append([name, f"{gap['mean_pct']:+.3f}", f"{gap['max_pct']:+.3f}", *cells])
    kinds = [f"{kind} mean / max [%]" for kind in WINDOW_KINDS]
    lines += pipe_table(["solver", "mean gap [%]", "worst window [%]", *kinds], rows)
    if previous is not None:
        lines += [
            "",
            "## Against the previous results/bench.md",
            "",
            f"Previous: `{previous.get('command', '?')}` (load average at its end "
            f"{', '.join(f'{v:.2f}' for v in previous['machine']['load_average_at_end'])}). Different runs on a shared "
            "machine: the ratios within each run are the comparable numbers.",
            "",
        ]
        rows = []
        for name, s in report["solvers"].items():
            old = previous["solvers"].get(name)
            if old is None:
                continue
            o, n = old["latency_ms"], s["latency_ms"]
            rows.append(
                [name, *(f"{o[k]:.2f} / {n[k]:.2f}" for k in ("median", "p95", "max"))]
                + [f"{old['iterations_mean']:.1f} / {s['iterations_mean']:.1f}"]
            )
        header = ["solver", "median [ms] previous / now", "p95 previous / now", "max previous / now"]
        lines += pipe_table([*header, "iterations (mean) previous / now"], rows)
    lines += [
        "",
        "## One-time costs",
        "",
        f"Symbolic problem build: {report['build_time']:.2f} s.",
        "",
    ]
    rows = []
    for name, s in report["solvers"].items():
        one = s["one_time"]
        size = None if one["so_size"] is None else one["so_size"] / 1e6
        rows.append(
            [name, _fmt(one["setup"], digits=3), _fmt(one["generate"], digits=1), _fmt(one["cold_compile"], digits=1)]
            + [_fmt(one["cached_load"], digits=3), one["c_lines"] or "–", _fmt(size)]
        )
    header = ["solver", "solver set-up [s]", "generate C [s]", "cold compile [s]", "cached load [s]", "C lines"]
    lines += pipe_table([*header, ".so [MB]"], rows)
    scenarios = cfg["scenarios"]
    lines += [
        "",
        "## Latency median per scenario [ms]",
        "",
    ]
    solvers = report["solvers"]
    lines += pipe_table(
        ["solver", *scenarios],
        [[name, *(f"{v['per_scenario_median_ms'][n]:.2f}" for n in scenarios)] for name, v in solvers.items()],
    )
    if report.get("separation"):
        lines += [
            "",
            "## With the chance constraints, the speed-and-separation rule and the acceleration rows",
            "",
            "Compiled, from the shared cache, in the same run: the plain problem (off), `ProblemSpec.separation` (on, "
            "`[planner] separation = true`), `ProblemSpec.ssm` (ssm, the monitor's rule in the NLP, `[planner] ssm = "
            "true`), `ProblemSpec.acceleration_limits` (acceleration, |u_k - u_{k-1}| <= a_max dt and against the "
            "measured velocity, `[planner] acceleration_limits = true`), interleaved, the first window of each run "
            "left out (studies/separation_bench.py).",
            "",
            *separation_markdown(report["separation"]),
        ]
    overhead = report.get("planner_overhead")
    if overhead:
        lines += [
            "",
            "## Planner.step over the bare loop",
            "",
            f"The {overhead['windows']} windows above, replayed in lockstep on the default compiled solver by the loop "
            "body as it was before the planner API (pack, solve, limit filter in NumPy, shift), by `Planner.step` "
            "(forecast checks, the limit and table rules in one generated call, bookkeeping) and by the bare loop "
            "with the step's generated filter (studies/planner_overhead.py), rotating which goes first; all emit the "
            f"same plans (max difference {overhead['max_plan_difference']:.1e} rad).",
            "",
        ]
        keys = ("bare_median", "step_median", "overhead_median", "overhead_of_medians_per_window")
        keys += ("bare_generated_filter_median", "bookkeeping_of_medians_per_window")
        header = ["bare loop median [ms]", "Planner.step median [ms]", "difference of the medians [ms]"]
        header += ["median of the per-window differences [ms]", "bare loop with the generated filter [ms]"]
        lines += pipe_table(
            [*header, "step minus it, median per window [ms]"],
            [[f"{1e3 * overhead.get(k, np.nan):.3f}" for k in keys]],
        )
    return "\n".join(lines) + "\n"


def write_report(report: dict, out_dir: Path, command: str) -> tuple[Path, Path]:
    """Write ``bench.md`` and ``bench.json`` into ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    make_folder(out_dir)
    md, js = (out_dir / name for name in BENCH_FILES)
    previous = None
    try:
        old = json.loads(js.read_text())
        if old.get("schema") in (SCHEMA, "casadi_hri.bench/1"):
            previous = old
    except (OSError, ValueError):
        pass  # no previous report (or not one of ours): nothing to put beside the new numbers
    atomic_write(md, format_markdown(report, command, previous))
    record = provenance(report.get("data_dir"))
    atomic_write(js, json.dumps({"command": command, "provenance": record, **report}, indent=1) + "\n")
    return md, js


def solver_bench(
    data_dir: Path | None,
    out_dir: Path,
    repeats: int,
    flags: str | None,
    windows: int | None = None,
    quick: bool = False,
) -> int:
    """``casadi-hri bench [solver]``: run the benchmark, print the table, write the files.

    Args:
        data_dir: The shared data folder (None: the scenarios that need none).
        out_dir: Where ``bench.md`` and ``bench.json`` go.
        repeats: Timed repeats of each scenario.
        flags: The C compiler flags of the compiled solvers (None: the default flags).
        windows: Replans per scenario (None: the scenario's own).
        quick: Compiled Ipopt and fatrop from the shared cache, one repeat; prints, writes nothing.

    Returns:
        The exit status, 0.
    """
    command = command_line()
    scenarios = bench_scenarios(data_dir)
    if windows is not None:
        scenarios = [replace(s, sim=replace(s.sim, windows=windows)) for s in scenarios]
    log = lambda message: print(message, flush=True)  # noqa: E731
    if quick:
        report = run_bench(scenarios, repeats=1, flags=flags, solvers=QUICK_SOLVERS, progress=log, fresh_cache=False)
        log("compiled fatrop latency: plain, chance constraints, SSM rule, acceleration rows")
        report["separation"] = separation_latency(scenarios, backends=("fatrop",), repeats=1, flags=flags, progress=log)
        print(format_markdown(report, command), end="")
        return 0
    report = run_bench(scenarios, repeats=repeats, flags=flags, progress=log)
    log("Planner.step against the bare loop (default solver, from the cache)")
    default = factory.make_solver(Problem(scenarios[0].robot, scenarios[0].spec), flags=flags)
    report["planner_overhead"] = planner_overhead(default, scenarios, repeats=repeats)
    log("compiled latency: plain, chance constraints, SSM rule, acceleration rows")
    report["separation"] = separation_latency(scenarios, repeats=repeats, flags=flags, progress=log)
    report["data_dir"] = str(Path(data_dir).resolve()) if data_dir is not None else None
    md, js = write_report(report, out_dir, command)
    print(md.read_text(), end="")
    print(f"wrote {md} and {js}")
    return 0


def people_bench(data_dir: Path | None, out_dir: Path, repeats: int, flags: str | None, windows: int | None) -> int:
    """``casadi-hri bench --people``: the compiled latency with one, two and three people side by side
    (:func:`~casadi_hri.studies.people_bench.people_latency`); writes :data:`PEOPLE_FILES` into ``out_dir``."""
    command = command_line()
    scenarios = bench_scenarios(data_dir)
    if windows is not None:
        scenarios = [replace(s, sim=replace(s.sim, windows=windows)) for s in scenarios]
    report = people_latency(scenarios, repeats=repeats, flags=flags, progress=lambda m: print(m, flush=True))
    machine = machine_description()
    loads = report["load_average"]
    header = ["people", "the added ones", "median [ms]", "ratio to one", "p95 [ms]", "max [ms]", "median iterations"]
    header += ["solver per iteration [ms]", "windows", "fallbacks"]
    rows = [
        [row["people"], row["where"] if row["people"] > 1 else "–"]
        + [f"{row[k]:.2f}" for k in ("median_ms", "ratio", "p95_ms", "max_ms")]
        + [f"{row['median_iterations']:.1f}", f"{row['per_iteration_ms']:.3f}", row["windows"], row["fallbacks"]]
        for row in report["rows"]
    ]
    text = "\n".join(
        [
            "# Latency with several people in the cell",
            "",
            f"Made by `{command}`; {machine}; load average {min(loads):.1f}-{max(loads):.1f} during the runs.",
            "",
            f"Compiled fatrop, the chance-constrained separation on, screening K = {report['screened_spheres']} "
            f"spheres per knot for everyone; scenarios {', '.join(s.name for s in scenarios)}, {repeats} repeats, the "
            f"{len(CELLS)} cells interleaved, the first window of each run left out. People: the scene's own, the "
            "same motion across the table (casadi_hri/human/cell.py, opposite_side), a passer-by behind the robot "
            f"at {WALK_SPEED} m/s (passer_by); far: the same motions {abs(FAR[0]):g} m further behind the robot, "
            "where no separation row binds (what the formulation costs, apart from how hard the cell makes the "
            "window); the added ones predicted by the built-in constant-velocity filter (studies/people_bench.py).",
            "",
            *pipe_table(header, rows),
            "",
        ]
    )
    make_folder(Path(out_dir))
    md, js = (Path(out_dir) / name for name in PEOPLE_FILES)
    atomic_write(md, text)
    payload = {"command": command, "machine": machine, "provenance": provenance(data_dir), **report}
    atomic_write(js, json.dumps(payload, indent=1) + "\n")
    print(text, end="")
    print(f"wrote {md} and {js}")
    return 0
