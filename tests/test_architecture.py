"""The package's layers: imports only point down, no cycles, and the core never imports a study."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "casadi_hri"

# Lower numbers are lower layers; a module may import its own layer or lower ones.
LAYERS = {
    "casadi_hri.exceptions": 0,
    "casadi_hri.storage": 0,
    "casadi_hri.limits": 0,
    "casadi_hri.arguments": 0,
    "casadi_hri.provenance": 0,
    "casadi_hri.version": 0,
    "casadi_hri.progress": 0,
    "casadi_hri.interpolation": 0,
    "casadi_hri.tables": 0,
    "casadi_hri.human": 1,
    "casadi_hri.core": 2,
    "casadi_hri.safety": 3,
    "casadi_hri.metrics": 3.5,
    "casadi_hri.planner": 4,
    "casadi_hri.sim": 5,
    "casadi_hri.studies": 6,
    "casadi_hri.viz": 7,
    "casadi_hri.export": 7,
    "casadi_hri.ros2": 7,  # the ROS 2 node (its rclpy glue imported only by commands.ros2) and the bag export
    "casadi_hri.commands": 7.5,  # the subcommands; cli parses and dispatches to them
    "casadi_hri.cli": 8,
    "casadi_hri": 9,  # the package's __init__: the public API
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> float:
    best = max((prefix for prefix in LAYERS if module == prefix or module.startswith(prefix + ".")), key=len)
    return LAYERS[best]


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("casadi_hri"):
            if node.module == "casadi_hri":
                found |= {f"casadi_hri.{alias.name}" for alias in node.names}
            else:
                found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names if alias.name.startswith("casadi_hri")}
    return found


def _graph() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p) for p in PACKAGE.rglob("*.py")}


def test_every_module_has_a_layer():
    unplaced = [m for m in _graph() if not any(m == p or m.startswith(p + ".") for p in LAYERS if p != "casadi_hri")]
    assert unplaced == ["casadi_hri"], unplaced


def test_no_import_points_upward():
    upward = [
        f"{module} -> {target}"
        for module, targets in _graph().items()
        for target in targets
        if _layer(target) > _layer(module)
    ]
    assert not upward, upward


def test_no_import_cycles():
    graph = _graph()
    state: dict[str, int] = {}

    def visit(module: str, path: list[str]) -> None:
        state[module] = 1
        for target in graph.get(module, ()):
            if target not in graph:
                continue
            assert state.get(target) != 1, " -> ".join([*path, module, target])
            if target not in state:
                visit(target, [*path, module])
        state[module] = 2

    for module in graph:
        if module not in state:
            visit(module, [])


MAX_LINES = 400  # the "about 400 lines"; a longer module says why in its docstring


def test_a_module_over_400_lines_says_why():
    """Every module longer than MAX_LINES states "Over 400 lines because ..." in its docstring."""
    unexplained = []
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text()
        lines = len(text.splitlines())
        if lines > MAX_LINES and "Over 400 lines because" not in (ast.get_docstring(ast.parse(text)) or ""):
            unexplained.append(f"{path.relative_to(PACKAGE)}: {lines} lines")
    assert not unexplained, unexplained


# What only the core may pass around: an nlpsol (a casadi solver Function) and a solver options dict (the plain
# ``casadi.nlpsol`` options that SolverOptions.nlpsol_options builds). Above the core a casadi Function is a helper
# (forward kinematics, a generated filter), passed under one of these names; SolverOptions, the validated description
# of which solver the factory builds, may reach the code that builds Planners, never code that receives one.
HELPER_FUNCTIONS = frozenset({"fk", "function", "plan_filter"})
CASADI_FUNCTION = re.compile(r"\bFunction\b")
RECEIVES_PLANNERS = re.compile(r"\b(Planner|PlannerCache)\b")


def _signature_problems(path: Path, root: Path = PACKAGE) -> list[str]:
    problems = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        where = f"{path.relative_to(root)}:{node.lineno} {node.name}"
        a = node.args
        arguments = [*a.posonlyargs, *a.args, *a.kwonlyargs, *(x for x in (a.vararg, a.kwarg) if x is not None)]
        annotations = {arg.arg: ast.unparse(arg.annotation) if arg.annotation is not None else "" for arg in arguments}
        returns = ast.unparse(node.returns) if node.returns is not None else ""
        for name, annotation in annotations.items():
            if "nlpsol" in name.lower() or (CASADI_FUNCTION.search(annotation) and name not in HELPER_FUNCTIONS):
                problems.append(f"{where}: parameter {name}: {annotation or '(unannotated)'}")
            options = "option" in name.lower() or "opts" in name.lower()
            if options and (not annotation or any(kind in annotation for kind in ("dict", "Mapping", "Any"))):
                problems.append(f"{where}: parameter {name}: {annotation or '(unannotated)'} (a solver options dict?)")
        if CASADI_FUNCTION.search(returns) or "nlpsol" in node.name.lower():
            problems.append(f"{where}: returns {returns or '(unannotated)'}")
        if "option" in node.name.lower() and ("dict" in returns or "Mapping" in returns):
            problems.append(f"{where}: returns {returns} (a solver options dict)")
        receives = any(RECEIVES_PLANNERS.search(annotation) for annotation in annotations.values())
        if receives and any("SolverOptions" in annotation for annotation in annotations.values()):
            problems.append(f"{where}: receives a Planner and SolverOptions (the planner holds its solver's)")
    return problems


def test_no_nlpsol_or_solver_options_dict_outside_the_core():
    """No signature outside casadi_hri/core/ takes or returns an nlpsol or a solver options dict: the floors above the
    core receive Planners (DESIGN.md), built by the one factory (casadi_hri.core.factory.make_solver)."""
    problems = [
        problem
        for path in sorted(PACKAGE.rglob("*.py"))
        if path.relative_to(PACKAGE).parts[0] != "core"
        for problem in _signature_problems(path)
    ]
    assert not problems, problems


# Where the floors above the core may still build a solver from its parts: timing those parts one by one (the
# benchmark's cold compile, cache load and set-up) and compiling one (``casadi-hri codegen``).
SOLVER_PARTS = frozenset({"compiled_nlpsol", "compiled_library", "load_nlpsol", "WindowSolver", "RTISolver"})
BUILDS_FROM_PARTS = {("studies/bench.py", "_prepare"), ("commands/run.py", "cmd_codegen")}


def _solver_builds(path: Path, root: Path = PACKAGE) -> list[tuple[str, str, int]]:
    """(module, function, line) of each call that builds a solver from its parts (:data:`SOLVER_PARTS`)."""
    found = []
    for function in ast.walk(ast.parse(path.read_text())):
        if not isinstance(function, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        for node in ast.walk(function):
            if isinstance(node, ast.Call):
                name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
                if name in SOLVER_PARTS:
                    found.append((str(path.relative_to(root)), function.name, node.lineno))
    return found


def test_solvers_above_the_core_come_from_the_one_factory():
    """Outside casadi_hri/core/ every solver comes from ``factory.make_solver`` (through a Planner), so every floor
    plans with what a user gets (compiled helpers included); only :data:`BUILDS_FROM_PARTS` assemble one."""
    builds = [
        build
        for path in sorted(PACKAGE.rglob("*.py"))
        if path.relative_to(PACKAGE).parts[0] != "core"
        for build in _solver_builds(path)
    ]
    assert {(module, function) for module, function, _ in builds} <= BUILDS_FROM_PARTS, builds
    assert {(module, function) for module, function, _ in builds} == BUILDS_FROM_PARTS  # the list is not stale


def test_the_solver_build_check_finds_what_it_forbids(tmp_path):
    """The check above names a solver built from an nlpsol, in a module written to break it."""
    module = tmp_path / "bad.py"
    module.write_text(
        "def bench(problem, options):\n"
        "    return WindowSolver(problem, options, codegen.compiled_nlpsol(problem, options))\n"
        "def fine(problem, options):\n"
        "    return factory.make_solver(problem, options)\n"
    )
    assert [(f, line) for _, f, line in _solver_builds(module, tmp_path)] == [("bench", 2), ("bench", 2)]


def test_the_signature_check_finds_what_it_forbids(tmp_path):
    """The check above is not vacuous: it names each forbidden form in a module written to break it."""
    module = tmp_path / "bad.py"
    module.write_text(
        "def run(scenario, nlpsol=None): ...\n"
        "def get(self) -> ca.Function: ...\n"
        "def build(solver: ca.Function, options: dict): ...\n"
        "def solver_options(backend) -> dict: ...\n"
        "def plan(planner: Planner, options: SolverOptions): ...\n"
        "def fine(fk: ca.Function, options: SolverOptions, s: PlannerSettings) -> BoundFunction: ...\n"
    )
    problems = _signature_problems(module, tmp_path)
    assert [problem.split(":")[1].split()[1] for problem in problems] == [
        "run",
        "get",
        "build",
        "build",
        "solver_options",
        "plan",
    ]
