"""The solver benchmark: a tiny run through the CLI (fallback scenario, one window, -O0) and its error paths."""

from __future__ import annotations

import json
import shlex
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from casadi_hri.cli import main
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.exceptions import ConfigError
from casadi_hri.sim.scenario import load_scenario
from casadi_hri.studies import bench, separation_bench


def test_bench_cli_writes_the_side_by_side_report(tmp_path: Path, capsys):
    args = ["bench", "--out-dir", str(tmp_path), "--repeats", "1", "--windows", "1", "--flags=-O0"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "cold compile in a fresh cache" in out and f"wrote {tmp_path / 'bench.md'}" in out
    report = json.loads((tmp_path / "bench.json").read_text())
    assert report["schema"] == bench.SCHEMA and report["command"] == shlex.join(["casadi-hri", *args])
    assert report["provenance"]["machine"] and report["provenance"]["casadi_hri"]
    assert report["config"]["scenarios"] == [bench.FALLBACK_SCENARIO] and report["config"]["flags"] == ["-O0"]
    assert report["machine"]["cores"] >= 1 and report["machine"]["description"]
    solvers = report["solvers"]
    assert list(solvers) == list(bench.SOLVERS)
    assert solvers[bench.REFERENCE]["speedup_median"] == pytest.approx(1.0)
    assert abs(solvers[bench.COMPILED_IPOPT]["cost_gap"]["mean_pct"]) < 1e-3
    assert solvers[bench.COMPILED_FATROP]["vs_compiled_ipopt_median"] > 0
    for name, summary in solvers.items():
        assert set(summary["latency_ms"]) == {"median", "p95", "p99", "max", "mean"}
        assert summary["violations"] == 0 and summary["python_ms"]["median"] > 0
        assert set(summary["by_kind_ms"]) == {"first"} and summary["task_total_ms"]["median"] > 0  # one window
        assert summary["cost_gap"]["max_pct"] <= 1.0, name
        assert summary["fallbacks"] == 0, name
        # The solver call splits into the NLP functions and the solver's own work; both take time.
        assert 0 < summary["function_ms"]["median"] < summary["solver_ms"]["max"]
        assert summary["solver_own_ms"]["median"] > 0
        # what one iteration costs: the solver call over its iterations (one window here)
        assert summary["per_iteration_ms"] == pytest.approx(summary["solver_ms"]["median"] / summary["iterations_mean"])
        one = summary["one_time"]
        if bench.SOLVERS[name][2]:  # RTI: the shared cache's fatrop library, set-up only
            assert one["setup"] > 0 and one["cold_compile"] is None
        elif bench.SOLVERS[name][1]:  # compiled
            assert one["cold_compile"] > 0 and one["c_lines"] > 0 and one["cached_load"] < 0.5
        else:
            assert one["cold_compile"] is None and one["setup"] > 0
    md = (tmp_path / "bench.md").read_text()
    assert md.startswith("# Solver benchmark") and report["command"] in md and "cold compile" in md
    assert (
        "NLP functions median" in md
        and "solver per iteration [ms]" in md
        and "## By window kind" in md
        and "## Cost gap to converged Ipopt" in md
    )
    rows = report["separation"]["rows"]  # compiled latency with the chance constraints, side by side
    expected = [(b, v) for b in separation_bench.SEPARATION_BACKENDS for v in ("off", "on", "ssm", "acceleration")]
    assert [(r["backend"], r["variant"]) for r in rows] == expected
    assert all(r["median_ms"] > 0 and r["windows"] == 1 for r in rows)
    assert all(0 < r["per_iteration_ms"] < r["median_ms"] for r in rows)
    # Ipopt on the SSM rule at -O0 may reach its 1 s wall-clock bound on a loaded machine (then a fallback).
    assert all(r["fallbacks"] == 0 for r in rows if (r["backend"], r["variant"]) != ("ipopt", "ssm"))
    assert [r["ratio"] for r in rows if not r["separation"]] == [1.0, 1.0]
    assert "## With the chance constraints, the speed-and-separation rule" in md and "| fatrop | ssm |" in md
    assert "| fatrop | on |" in md and "| fatrop | acceleration |" in md


def test_per_iteration_cost_is_the_median_over_the_windows_that_iterated():
    assert bench.per_iteration_ms([0.004, 0.010, 0.001], [4, 5, 0]) == pytest.approx(1.5)  # 1 and 2 ms per iteration
    assert np.isnan(bench.per_iteration_ms([0.001], [0]))


def test_bench_rejects_bad_configurations():
    scenario = load_scenario(bench.FALLBACK_SCENARIO)
    with pytest.raises(ConfigError, match="solvers must be among"):
        bench.run_bench([scenario], solvers=("ipopt (compiled)", "acados"))
    with pytest.raises(ConfigError, match="include 'ipopt \\(compiled\\)'"):
        bench.run_bench([scenario], solvers=("fatrop (compiled)",))
    with pytest.raises(ConfigError, match="repeats >= 1"):
        bench.run_bench([scenario], repeats=0)
    other = replace(scenario, name="shorter", spec=replace(scenario.spec, horizon=4))
    with pytest.raises(ConfigError, match=r"\['shorter'\] do not share the structure"):
        bench.run_bench([scenario, other])


def test_bench_scenarios_fall_back_without_data():
    assert [s.name for s in bench.bench_scenarios(None)] == [bench.FALLBACK_SCENARIO]


@pytest.fixture(scope="module")
def recorded_windows() -> list[bench.Window]:
    """Six windows of the built-in scenario, the last one terminal, recorded with interpreted Ipopt."""
    scenario = load_scenario(bench.FALLBACK_SCENARIO)
    scenario = replace(scenario, sim=replace(scenario.sim, windows=6, target_in_last_window=True))
    problem = Problem(scenario.robot, scenario.spec)
    return bench.record_windows(WindowSolver(problem, SolverOptions(backend="ipopt")), [scenario])


def test_recorded_windows_cover_every_kind(recorded_windows: list[bench.Window]):
    assert [w.kind for w in recorded_windows] == ["first", *["middle"] * 4, "terminal"]
    assert [w.index for w in recorded_windows] == list(range(6))
    assert recorded_windows[-1].x_terminal is not None and recorded_windows[0].x_terminal is None


def test_default_fatrop_is_within_one_percent_of_converged_ipopt(recorded_windows: list[bench.Window]):
    """The default solver (fatrop with its tuned options) against Ipopt converged to 1e-9, window by window on the
    same inputs: every window within 1 % of Ipopt's cost, the mean within 0.1 % (the rule of issue 16)."""
    scenario = load_scenario(bench.FALLBACK_SCENARIO)
    problem = Problem(scenario.robot, scenario.spec)
    reference = WindowSolver(problem, SolverOptions(backend="ipopt", tol=1e-9))
    default = WindowSolver(problem, SolverOptions())
    ipopt = np.array([bench.solve_window(reference, w).cost for w in recorded_windows])
    plans = [bench.solve_window(default, w) for w in recorded_windows]
    assert all(plan.success for plan in plans)
    fatrop = np.array([plan.cost for plan in plans])
    assert np.max((fatrop - ipopt) / np.abs(ipopt)) <= 1e-2
    assert abs(fatrop.mean() - ipopt.mean()) <= 1e-3 * abs(ipopt.mean())


def test_bench_quick_prints_without_writing(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("CASADI_HRI_CACHE", str(tmp_path / "cache"))
    args = ["bench", "--quick", "--windows", "1", "--flags=-O0", "--out-dir", str(tmp_path / "out")]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "--quick" in out and "| fatrop (compiled) |" in out and "interpreted" not in out.split("## By window")[0]
    assert "| fatrop | off |" in out and "| fatrop | on |" in out and "| fatrop | ssm |" in out
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("steps, codegen", [(1, False), (2, False), (2, True)])
def test_rti_mode_steps_the_middle_windows_and_converges_the_others(
    recorded_windows: list[bench.Window], steps, codegen
):
    """RTI: the first and terminal windows are solved to convergence (fatrop), the others take exactly ``steps`` SQP
    steps from their warm start; every plan is usable and its cost gap to converged Ipopt is measured, not hidden.
    Compiled, the SQP's steps evaluate the library's Hessian: they are still counted by the SQP's statistics."""
    from casadi_hri.core.factory import make_solver

    scenario = load_scenario(bench.FALLBACK_SCENARIO)
    problem = Problem(scenario.robot, scenario.spec)
    rti = make_solver(problem, SolverOptions(rti_steps=steps), codegen=codegen)
    reference = WindowSolver(problem, SolverOptions(backend="ipopt", tol=1e-9))
    for window in recorded_windows:
        guess = None if window.kind == "first" else window.guess
        plan = rti.solve(window.x0, window.p, guess, None, window.x_terminal)
        assert plan.success, window.kind
        if window.kind == "middle":
            assert plan.iterations == steps and plan.status == "Maximum_Iterations_Exceeded"
        else:
            assert plan.iterations > steps and plan.status == "Solve_Succeeded"  # fatrop, converged
            assert plan.cost == pytest.approx(bench.solve_window(reference, window).cost, rel=1e-2)
    with pytest.raises(ConfigError, match="rti_steps must be"):
        SolverOptions(rti_steps=3)
    with pytest.raises(ConfigError, match="with fatrop"):
        SolverOptions(backend="ipopt", rti_steps=1)


def test_planner_overhead_replays_the_same_plans_as_the_bare_loop():
    from dataclasses import replace

    from casadi_hri.core.problem import Problem
    from casadi_hri.core.solver import WindowSolver
    from casadi_hri.sim.scenario import load_scenario
    from casadi_hri.studies.planner_overhead import planner_overhead

    scenario = load_scenario("default")
    scenario = replace(scenario, sim=replace(scenario.sim, windows=4))
    report = planner_overhead(WindowSolver(Problem(scenario.robot, scenario.spec)), [scenario], repeats=1)
    assert report["windows"] == 4
    assert report["max_plan_difference"] == 0.0
    assert report["bare_median"] > 0 and report["step_median"] > 0
