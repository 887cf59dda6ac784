"""Compiled solvers: stage-wise derivatives, compiled == interpreted, the cache, concurrent builds, errors, fatrop."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casadi_hri import storage
from casadi_hri.core import codegen, factory, nlp_functions, solver
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.exceptions import CodegenError

IPOPT = SolverOptions(backend="ipopt")  # these tests were written against Ipopt's statuses

FAST_FLAGS = ("-O0",)  # the tests check behaviour, not speed: compile as fast as possible
SPEC = ProblemSpec(horizon=2, human_joints=("right_wrist", "head"), n_goals=2, z_floor=-1.0)
Q0 = np.array([0.0, -1.0, 1.0, -1.0, -1.0, 0.0])
TARGET = Q0 + 0.3


@pytest.fixture(scope="module")
def problem() -> Problem:
    return Problem(load_robot("ur5"), SPEC)


def window_parameters(problem: Problem) -> np.ndarray:
    """A plausible window: goal at the target's EE pose, a person 0.6 m from the EE, every term weighted."""
    K, J = SPEC.knots, len(SPEC.human_joints)
    _, ee, rot = (np.asarray(v) for v in problem.fk(TARGET))
    _, ee0, _ = (np.asarray(v) for v in problem.fk(Q0))
    human = np.tile(ee0.ravel() + [0.0, 0.6, 0.2], (K, J, 1)) + np.linspace(0, 0.1, J)[None, :, None]
    return problem.layout.pack(
        weights=problem.spec.weights_vector({t: 1.0 for t in SPEC.terms}),
        goal_pos=ee.ravel(),
        goal_rot=rot,
        legible_goal=ee.ravel(),
        other_goals=ee.ravel()[None, :] + [0.0, 0.3, 0.0],
        object=ee.ravel(),
        start_ee=ee0.ravel(),
        nominal_ee=np.linspace(ee0.ravel(), ee.ravel(), K),
        human_means=human,
        human_precisions=np.broadcast_to(np.eye(3) / 0.01, (K, J, 3, 3)),
        head_sigma=np.full(K, 0.1),
    )


@pytest.fixture(scope="module")
def compiled(problem: Problem, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, codegen.Artifact]:
    folder = tmp_path_factory.mktemp("cache")
    artifact, built = codegen.build_artifact(problem, IPOPT, flags=FAST_FLAGS, cache_dir=folder)
    assert built
    return folder, artifact


@pytest.mark.parametrize("backend", ["ipopt", "fatrop"])
def test_stage_wise_derivatives_match_casadi_ad(problem: Problem, backend: str):
    """The hand-assembled gradient, Jacobian and Hessian equal CasADi's AD of the whole (expanded) NLP."""
    funcs = nlp_functions.solver_functions(problem, backend)
    nlp = problem.solver_nlp(backend)
    w, p = nlp["x"], nlp["p"]
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp["g"].numel())
    lagrangian = lam_f * nlp["f"] + ca.dot(lam_g, nlp["g"])
    reference = ca.Function(
        "ref", [w, p, lam_f, lam_g], [ca.gradient(nlp["f"], w), ca.jacobian(nlp["g"], w), ca.hessian(lagrangian, w)[0]]
    ).expand()
    rng = np.random.default_rng(1)
    X, U = Q0 + 0.1 * rng.normal(size=(SPEC.knots, 6)), rng.normal(size=(SPEC.horizon, 6))
    wv, pv = problem.decision.join(X, U), window_parameters(problem)
    lf, lg = 0.7, rng.normal(size=nlp["g"].numel())
    grad, jac, hess = (np.asarray(ca.densify(v)) for v in reference(wv, pv, lf, lg))
    if backend == "ipopt":
        grad_f = funcs["nlp_grad_f"](wv, pv)[1]
        hess_l = funcs["nlp_hess_l"](wv, pv, lf, lg)
        hess = np.triu(hess)
    else:
        grad_f = funcs["nlp_grad_f"](wv, pv)
        grad_l, hess_l = funcs["nlp_hess_l"](wv, pv, lf, lg)
        np.testing.assert_allclose(np.asarray(grad_l).ravel(), lf * grad.ravel() + jac.T @ lg, atol=1e-9)
    np.testing.assert_allclose(np.asarray(grad_f).ravel(), grad.ravel(), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(ca.densify(funcs["nlp_jac_g"](wv, pv)[1])), jac, atol=1e-12)
    np.testing.assert_allclose(np.asarray(ca.densify(hess_l)), hess, atol=1e-8)


def test_compiled_matches_interpreted(problem: Problem, compiled: tuple[Path, codegen.Artifact]):
    folder, artifact = compiled
    options = IPOPT
    p = window_parameters(problem)
    interpreted = WindowSolver(problem, options).solve(Q0, p)
    fast = WindowSolver(problem, options, codegen.load_nlpsol(problem, options, artifact)).solve(Q0, p)
    assert interpreted.success and fast.success
    np.testing.assert_allclose(fast.X, interpreted.X, atol=1e-6)
    np.testing.assert_allclose(fast.U, interpreted.U, atol=1e-6)
    assert fast.cost == pytest.approx(interpreted.cost, abs=1e-6)
    assert artifact.c_lines > 0 and artifact.size == Path(artifact.path).stat().st_size


def test_compiled_helpers_match_interpreted(problem: Problem, compiled: tuple[Path, codegen.Artifact]):
    """The window parameters and the safety filter's rules, from the library, equal their SX Functions."""
    _, artifact = compiled
    fast = WindowSolver(problem, IPOPT, codegen.load_nlpsol(problem, IPOPT, artifact), artifact.path).helpers
    slow = WindowSolver(problem, IPOPT).helpers
    assert fast.keys() == slow.keys() == {"window_parameters", "plan_filter"}
    r, K, J = problem.robot, SPEC.knots, len(SPEC.human_joints)
    rng = np.random.default_rng(3)
    for _ in range(20):
        A = rng.normal(size=(K, J, 3, 3))
        covs = 0.01 * A @ np.swapaxes(A, -1, -2) + 1e-4 * np.eye(3)
        args = [Q0 + rng.normal(size=6), rng.normal(size=(6, K)), rng.normal(size=K * J * 3), covs.ravel()]
        for a, b in zip(fast["window_parameters"](*args), slow["window_parameters"](*args), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
        U = rng.normal(size=(6, SPEC.horizon)) * r.velocity_limit[:, None] * rng.choice([0.1, 3.0])
        limits = (Q0 + 0.3 * rng.normal(size=6), r.lower, r.upper, r.velocity_limit)
        pairs = zip(
            fast["plan_filter"](limits[0], U, *limits[1:]), slow["plan_filter"](limits[0], U, *limits[1:]), strict=True
        )
        for a, b in pairs:
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)


def test_cache_hit_and_miss(problem: Problem, compiled: tuple[Path, codegen.Artifact]):
    folder, artifact = compiled
    again, built = codegen.build_artifact(problem, IPOPT, flags=FAST_FLAGS, cache_dir=folder)
    assert not built and again == artifact
    other_key = codegen.cache_key(problem, "ipopt", "gcc", artifact.compiler_version, ("-O2",))
    assert other_key != artifact.key and codegen.read_artifact(folder, other_key) is None
    assert codegen.cache_key(problem, "fatrop", "gcc", artifact.compiler_version, FAST_FLAGS) != artifact.key


def test_native_flags_key_the_cache_by_the_host_cpu(problem: Problem, monkeypatch: pytest.MonkeyPatch):
    """-march=native code may not run on another CPU: the resolved target enters the key, so a shared cache folder
    never gives one machine another's build."""
    assert codegen.native_target("gcc", ("-O1",)) == ""
    native = ("-O1", "-march=native")
    here = codegen.native_target("gcc", native)
    assert "-march=" in here and "native" not in here.split("-march=")[1].split()[0]  # resolved to a CPU name
    key = codegen.cache_key(problem, "ipopt", "gcc", "gcc 12", native, here)
    assert key == codegen.cache_key(problem, "ipopt", "gcc", "gcc 12", native, codegen.native_target("gcc", native))
    assert key != codegen.cache_key(problem, "ipopt", "gcc", "gcc 12", native, here + " -mavx512f")
    # A compiler that cannot print its target options: the CPU description of /proc/cpuinfo stands in.
    monkeypatch.setattr(codegen.subprocess, "run", lambda *a, **k: subprocess.CompletedProcess(a, 1, "", "no"))
    assert codegen.native_target("clang-like", native).strip()


def test_cli_help_names_the_default_flags():
    from casadi_hri.cli import FLAGS_HELP

    assert f"(default: {' '.join(codegen.DEFAULT_FLAGS)}," in FLAGS_HELP


def test_cli_solver_choices_match_the_solver_module():
    from casadi_hri.cli import DEFAULT_SOLVER, SOLVER_CHOICES
    from casadi_hri.core import solver

    assert SOLVER_CHOICES == (*solver.BACKENDS, "rti") and DEFAULT_SOLVER == solver.DEFAULT_BACKEND == "fatrop"
    assert SolverOptions().backend == "fatrop" and SolverOptions().tol == solver.BACKEND_DEFAULTS["fatrop"]["tol"]


def test_cache_dir_from_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    monkeypatch.setenv("CASADI_HRI_CACHE", str(tmp_path))
    assert storage.cache_dir() == tmp_path
    monkeypatch.delenv("CASADI_HRI_CACHE")
    assert storage.cache_dir() == Path.home() / ".cache" / "casadi_hri"


@pytest.mark.parametrize("damage", ["truncate_so", "garbage_so", "garbage_meta", "casadi_version"])
def test_damaged_artifact_is_rebuilt(problem: Problem, compiled: tuple[Path, codegen.Artifact], damage: str):
    folder, artifact = compiled
    so, meta = Path(artifact.path), folder / f"{artifact.key}.json"
    if damage == "truncate_so":
        so.write_bytes(so.read_bytes()[:1000])
    elif damage == "garbage_so":
        so.write_bytes(b"\0" * artifact.size)
    elif damage == "garbage_meta":
        meta.write_text("{not json")
    else:
        meta.write_text(json.dumps({**json.loads(meta.read_text()), "casadi_version": "0.0.1"}))
    assert codegen.read_artifact(folder, artifact.key) is None
    rebuilt, built = codegen.build_artifact(problem, IPOPT, flags=FAST_FLAGS, cache_dir=folder)
    assert built and codegen.read_artifact(folder, artifact.key) == rebuilt
    codegen.load_nlpsol(problem, IPOPT, rebuilt)  # loads


CONCURRENT_BUILD = """
import sys
from pathlib import Path
import numpy as np
from casadi_hri.core import codegen
from casadi_hri import storage
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.core.solver import SolverOptions
spec = ProblemSpec(horizon=2, human_joints=("right_wrist", "head"), n_goals=2, z_floor=-1.0)
problem = Problem(load_robot("ur5"), spec)
solver = codegen.compiled_nlpsol(problem, SolverOptions(backend="ipopt"), flags=["-O0"], cache_dir=Path(sys.argv[1]))
print(solver.name())
"""


def test_two_concurrent_builds_of_one_key_both_succeed(tmp_path: Path):
    procs = [
        subprocess.Popen([sys.executable, "-c", CONCURRENT_BUILD, str(tmp_path)], stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outputs = [proc.communicate(timeout=300)[0] for proc in procs]
    assert [proc.returncode for proc in procs] == [0, 0]
    assert all("window" in out for out in outputs)
    assert len(list(tmp_path.glob("*.so"))) == 1 and len(list(tmp_path.glob("*.json"))) == 1
    assert not list(tmp_path.glob(".build-*"))  # no temporary left behind


def test_missing_compiler_suggests_no_codegen(problem: Problem, tmp_path: Path):
    with pytest.raises(CodegenError, match="'no-such-cc' not found.*--no-codegen"):
        codegen.compiled_nlpsol(problem, IPOPT, compiler="no-such-cc", cache_dir=tmp_path)


def test_compiler_failure_is_reported(problem: Problem, tmp_path: Path):
    with pytest.raises(CodegenError, match="failed with status"):
        codegen.build_artifact(problem, IPOPT, flags=["--no-such-flag"], cache_dir=tmp_path)
    assert not list(tmp_path.glob("*.so"))


@pytest.fixture(scope="module")
def fatrop_cache(problem: Problem, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache folder holding the compiled fatrop solver of ``problem``."""
    folder = tmp_path_factory.mktemp("fatrop_cache")
    codegen.build_artifact(problem, SolverOptions(backend="fatrop"), flags=FAST_FLAGS, cache_dir=folder)
    return folder


def test_fatrop_matches_ipopt_cost(problem: Problem, fatrop_cache: Path):
    """On the same window, fatrop's optimum (interpreted and compiled) matches Ipopt's within 1e-5 in cost."""
    p = window_parameters(problem)
    fatrop_options = SolverOptions(backend="fatrop")
    ipopt = WindowSolver(problem, IPOPT).solve(Q0, p)
    fatrop = WindowSolver(problem, fatrop_options).solve(Q0, p)
    nlpsol = codegen.compiled_nlpsol(problem, fatrop_options, flags=FAST_FLAGS, cache_dir=fatrop_cache)
    compiled = WindowSolver(problem, fatrop_options, nlpsol).solve(Q0, p)
    assert ipopt.success and fatrop.success and compiled.success
    assert fatrop.cost == pytest.approx(ipopt.cost, abs=1e-5)
    assert compiled.cost == pytest.approx(ipopt.cost, abs=1e-5)
    np.testing.assert_allclose(compiled.X, ipopt.X, atol=1e-4)


CODEGEN_ARGS = ["codegen", "--robot", "ur5", "--horizon", "2", "--human-joints", "2", "--flags=-O0"]


def test_codegen_command_builds_then_hits_the_cache(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys):
    from casadi_hri.cli import main

    monkeypatch.setenv("CASADI_HRI_CACHE", str(tmp_path))
    assert main(CODEGEN_ARGS) == 0
    first = capsys.readouterr().out
    assert "built now" in first and "generated" in first and "C lines:" in first
    key = next(line.split()[-1] for line in first.splitlines() if line.startswith("key:"))
    assert (tmp_path / f"{key}.so").is_file() and (tmp_path / f"{key}.json").is_file()
    assert main(CODEGEN_ARGS) == 0
    second = capsys.readouterr().out
    assert "from the cache" in second and key in second


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--compiler", "no-such-cc"], "not found.*--no-codegen"),
        (["--human-joints", "12"], "human joints must be in 1..11, got 12"),
        (["--robot", "no-such-robot"], "no-such-robot"),
    ],
)
def test_codegen_command_errors(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys, extra: list, message: str):
    from casadi_hri.cli import main

    monkeypatch.setenv("CASADI_HRI_CACHE", str(tmp_path))
    assert main(CODEGEN_ARGS + extra) == 2
    err = capsys.readouterr().err
    assert err.startswith("casadi-hri: error:") and len(err.strip().splitlines()) == 1
    assert re.search(message, err)


def test_run_command_takes_the_compiler(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys):
    from casadi_hri.cli import main

    monkeypatch.setenv("CASADI_HRI_CACHE", str(tmp_path))
    assert main(["run", "--compiler", "no-such-cc"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and re.search("'no-such-cc' not found.*--no-codegen", err)


def test_codegen_command_rejects_structure_options_with_a_scenario(capsys):
    from casadi_hri.cli import main

    assert main(["codegen", "--scenario", "default", "--horizon", "8", "--dt", "0.1"]) == 2
    err = capsys.readouterr().err
    expected = "--horizon, --dt: only with --robot; a scenario fixes its own N, dt and human joints"
    assert err.strip() == f"casadi-hri: error: {expected}"


def test_compiled_fatrop_reports_its_iterations(problem: Problem, fatrop_cache: Path):
    """A converged compiled-fatrop solve counts its iterations with the library's Hessian counter (casadi's statistics
    are fetched on demand), free and terminal: they equal the statistics' iter_count; a solve that does not converge
    (fatrop's error_on_fail) gets its status and iterations from the statistics. Statistics read after two solves
    cover both (their call counters add up since the last fetch); after a refused solve there are none."""
    rng = np.random.default_rng(4)
    for max_iter, converges in ((200, True), (2, False)):
        options = SolverOptions(backend="fatrop", max_iter=max_iter)
        solver = factory.make_solver(problem, options, flags=FAST_FLAGS, cache_dir=fatrop_cache)
        for terminal in (None, TARGET, None, TARGET):
            p = window_parameters(problem)
            p[problem.layout.slice("human_means")] += (
                0.05 * rng.normal(size=problem.layout.shape("human_means")).ravel()
            )
            plan = solver.solve(Q0, p, x_terminal=terminal)
            assert plan.success == converges
            assert plan.status == ("Solve_Succeeded" if converges else "Maximum_Iterations_Exceeded")
            assert plan.iterations == solver.stats["iter_count"] > 0
            assert solver.stats["success"] == converges
    solver, p = (
        factory.make_solver(problem, SolverOptions(backend="fatrop"), cache_dir=fatrop_cache, flags=FAST_FLAGS),
        window_parameters(problem),
    )
    first, second = solver.solve(Q0, p), solver.solve(Q0, 1.01 * p)
    assert first.success and second.success and second.iterations == solver.stats["iter_count"]
    assert solver.stats["n_call_nlp_hess_l"] == first.iterations + second.iterations
    solver.solve(Q0, p)  # converged, its statistics not fetched: a refused solve after it has none
    assert solver.solve(np.full_like(Q0, np.nan), p).status.startswith("invalid_input") and solver.stats == {}


def test_human_joint_subset_keeps_the_head():
    assert factory.human_joint_subset(1) == ("head",)
    assert factory.human_joint_subset(2) == ("right_shoulder", "head")
    assert len(factory.human_joint_subset(11)) == 11


def test_fatrop_honours_its_options_after_a_terminal_window(problem: Problem):
    """max_iter still applies to a free window solved after a terminal one (fatrop loses its options when one memory
    switches between patterns of fixed bounds; the solver keeps one memory per pattern)."""
    p = window_parameters(problem)
    free = WindowSolver(problem, SolverOptions(backend="fatrop", tol=1e-8)).solve(Q0, p)
    assert free.success and free.iterations > 4  # a converged solve needs more than the cap below
    solver = WindowSolver(problem, SolverOptions(backend="fatrop", tol=1e-8, max_iter=3))
    first = solver.solve(Q0, p)
    terminal = solver.solve(Q0, p, x_terminal=TARGET)
    after = solver.solve(Q0, p)
    assert [plan.success for plan in (first, terminal, after)] == [False] * 3
    assert max(plan.iterations for plan in (first, terminal, after)) <= 4  # fatrop counts iterations 0..max_iter


def test_a_reused_solver_plans_as_a_fresh_one(problem: Problem):
    """A solver reused run after run, free and terminal windows in turn (as a cached Planner is), plans exactly as a
    fresh one: each pattern of fixed bounds keeps its own bound call, so no fatrop memory switches patterns (when
    solvers shared one nlpsol, a later free window with max_iter 3 ran to convergence)."""
    p = window_parameters(problem)
    options = SolverOptions(backend="fatrop", tol=1e-8, max_iter=3)
    solver = WindowSolver(problem, options)
    runs = [[solver.solve(Q0, p), solver.solve(Q0, p, x_terminal=TARGET)] for _ in range(3)]
    fresh = WindowSolver(problem, options)
    first = [fresh.solve(Q0, p), fresh.solve(Q0, p, x_terminal=TARGET)]
    for run in runs:
        assert [plan.iterations for plan in run] == [plan.iterations for plan in first]
        assert max(plan.iterations for plan in run) <= 4 and not run[0].success
        for plan, reference in zip(run, first, strict=True):
            np.testing.assert_array_equal(plan.X, reference.X)


@pytest.mark.parametrize(
    ("entry", "value", "message"),
    [
        ("weights", 1e308, "parameter 'weights' is NaN or outside [0, 1e+06]"),
        ("weights", np.nan, "parameter 'weights' is NaN"),
        ("legible_goal", 1e6, "parameter 'legible_goal' is NaN or outside [-10, 10]"),
        ("head_sigma", 0.0, "parameter 'head_sigma'"),
    ],
)
def test_inputs_out_of_range_are_not_solved(problem: Problem, entry: str, value: float, message: str):
    """A NaN or an out-of-range parameter never reaches the solver: the result says why and is not a success."""
    p = window_parameters(problem)
    p[problem.layout.slice(entry).start] = value
    solver = WindowSolver(problem, SolverOptions(backend="fatrop"))
    plan = solver.solve(Q0, p)
    assert plan.status.startswith("invalid_input") and message in plan.status
    assert not plan.success and plan.iterations == 0 and solver.stats == {}
    assert np.all(np.isfinite(plan.X)) and np.all(np.isfinite(plan.U))
    bad_state = solver.solve(np.full_like(Q0, np.nan), window_parameters(problem))
    assert bad_state.status == "invalid_input: non-finite state or initial guess"


def test_compiled_functions_stay_finite_on_overflowing_parameters(problem: Problem):
    """Every cost, gradient and Hessian value the solver sees is finite, even where the cost overflows (weight 1e308)
    or its derivatives are NaN (a legibility goal 1e6 m away)."""
    functions = nlp_functions.solver_functions(problem, "fatrop")
    nlp, layout = problem.nlp, problem.layout
    plain_gradient = ca.Function("plain", [nlp["x"], nlp["p"]], [ca.gradient(nlp["f"], nlp["x"])])
    X = np.linspace(Q0, TARGET, SPEC.knots)  # the EE leaves the legibility start: the exponentials overflow
    w = problem.decision.join(X, np.diff(X, axis=0) / SPEC.dt)
    for entry, value in (("weights", 1e308), ("legible_goal", 1e6)):
        p = window_parameters(problem)
        p[layout.slice(entry)] = value
        assert not np.all(np.isfinite(plain_gradient(w, p).full()))  # without the bounds: Inf or NaN
        hess = [np.asarray(v.full()) for v in functions["nlp_hess_l"](w, p, 1.0, np.ones(len(problem.lbg)))]
        f = float(functions["nlp_f"](w, p))
        assert np.isfinite(f) and all(np.all(np.isfinite(v)) for v in hess)
        assert np.max(np.abs(np.concatenate([v.ravel() for v in hess]))) <= solver.OUTPUT_BOUND


HANG_BOUND = 240.0  # [s] wall-clock bound of the hang tests: a run that does not end fails instead of hanging


def test_fatrop_cli_run_with_an_overflowing_weight_is_refused():
    """``run --solver fatrop --no-codegen --weights goal=1e308`` (it spun for ever, then fell back on every window)
    is refused at load: one line, exit 2."""
    command = [sys.executable, "-m", "casadi_hri.cli", "run", "--solver", "fatrop", "--no-codegen"]
    out = subprocess.run(
        [*command, "--weights", "goal=1e308"], capture_output=True, text=True, timeout=HANG_BOUND, check=False
    )
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "weight 'goal' = 1e+308 is beyond the limit MAX_WEIGHT" in out.stderr


HANG_SCRIPT = """
import sys
import numpy as np
from pathlib import Path
from casadi_hri.core import codegen, solver
sys.path.insert(0, sys.argv[2])
from test_codegen import FAST_FLAGS, Q0, SPEC, TARGET, window_parameters
from casadi_hri.core.problem import ParameterLayout, Problem
from casadi_hri.core.robot import load_robot

problem = Problem(load_robot("ur5"), SPEC)
# No ranges: let the overflowing parameters through, to the compiled functions' bounds.
problem.layout = ParameterLayout(problem.layout.entries, dict.fromkeys(problem.layout.names, (-np.inf, np.inf)))
options = solver.SolverOptions(backend="fatrop", max_iter=50)
nlpsol = codegen.compiled_nlpsol(problem, options, flags=FAST_FLAGS, cache_dir=Path(sys.argv[1]))
window = solver.WindowSolver(problem, options, nlpsol)
for entry, value in (("weights", 1e308), ("legible_goal", 1e6)):
    p = window_parameters(problem)
    p[problem.layout.slice(entry)] = value
    for terminal in (None, TARGET):
        plan = window.solve(Q0, p, x_terminal=terminal)
        print(entry, plan.success, plan.iterations, flush=True)
"""


def test_compiled_fatrop_ends_on_overflowing_parameters(fatrop_cache: Path):
    """The compiled fatrop solver, given parameters that overflow its cost (weight 1e308) or make its derivatives NaN
    (a legibility goal 1e6 m away), ends within max_iter; the overflow is never a success."""
    out = subprocess.run(
        [sys.executable, "-c", HANG_SCRIPT, str(fatrop_cache), str(Path(__file__).parent)],
        capture_output=True,
        text=True,
        timeout=HANG_BOUND,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    lines = [line.split() for line in out.stdout.splitlines()]
    assert [line[0] for line in lines] == ["weights", "weights", "legible_goal", "legible_goal"]
    assert all(int(line[2]) <= 51 for line in lines)
    assert [line[1] for line in lines[:2]] == ["False", "False"]


def test_a_first_compile_reports_its_progress_to_the_log_and_the_callback(tmp_path, caplog, monkeypatch) -> None:
    """Planner() is not silent while it compiles: each line goes to the logger and to ``progress``."""
    import logging

    from casadi_hri import ARM4, Planner, ProblemSpec, Task, load_robot

    robot = load_robot("ur5")
    start, target = np.array([0.6, -1.2, 1.5, -1.8, -1.6, -1.0]), np.array([-1.0, -1.2, 1.5, -1.8, -1.6, -2.5])
    spec = ProblemSpec(horizon=2, human_joints=ARM4.points, head=None, n_goals=1, terms=("smoothness", "goal"))
    lines: list[str] = []
    monkeypatch.setenv("CASADI_HRI_CACHE", str(tmp_path))  # a first compile
    with caplog.at_level(logging.INFO, logger="casadi_hri.core.codegen"):
        Planner(
            robot,
            ARM4,
            spec,
            Task.between(robot, start, target),
            {"smoothness": 0.1, "goal": 5.0},
            progress=lines.append,
        )
    assert any(line.startswith("building compiled solver") for line in lines), lines
    assert any("compiled in" in line for line in lines), lines
    logged = [r.getMessage() for r in caplog.records if r.name == "casadi_hri.core.codegen"]
    assert logged == [line.strip() for line in lines]
