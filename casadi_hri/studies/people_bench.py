"""The compiled latency with one, two and three people in the cell at the same screening K, side by side: the bench
scenarios with the chance-constrained separation on, and with a second person across the table and a passer-by
added (:mod:`casadi_hri.human.cell`); printed by ``casadi-hri bench`` (issue 27)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

from casadi_hri.core import codegen
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.human.cell import opposite_side, passer_by
from casadi_hri.human.model import UOLA_SKELETON
from casadi_hri.human.prediction import ConstantVelocityPredictor
from casadi_hri.limits import MAX_RUN_TIME
from casadi_hri.planner.people import people_spec
from casadi_hri.sim.loop import HumanSource, RecedingHorizon
from casadi_hri.sim.planners import make_planner
from casadi_hri.sim.scenario import BUILTIN_CV, Scenario
from casadi_hri.studies.bench import DEFAULT_REPEATS
from casadi_hri.studies.separation_bench import WindowTimes, interleaved

PEOPLE = (1, 2, 3)
"""The compared numbers of people."""
WALK_SPEED = 1.3  # [m/s] the bench's passer-by


def with_people(scenario: Scenario, count: int) -> Scenario:
    """The scenario with the separation rows on and ``count`` people: the designated one, then the same motion
    across the table, then a passer-by at :data:`WALK_SPEED`; the added people predicted by the built-in
    constant-velocity filter."""
    human = scenario.human
    others = [
        HumanSource(opposite_side(human.truth), ConstantVelocityPredictor(**BUILTIN_CV), person="across"),
        HumanSource(
            passer_by(human.truth.joints[0], WALK_SPEED, human.start_time, human.start_time + MAX_RUN_TIME),
            ConstantVelocityPredictor(**BUILTIN_CV),
            person="walker",
        ),
    ][: count - 1]
    spec = replace(scenario.spec, separation=True)
    if count > 1:
        spec = people_spec(spec, (UOLA_SKELETON,) * count)
    return replace(scenario, spec=spec, human=replace(human, others=tuple(others)))


def people_latency(
    scenarios: Sequence[Scenario],
    *,
    repeats: int = DEFAULT_REPEATS,
    flags: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Compiled fatrop latency with :data:`PEOPLE` people (:func:`with_people`), side by side: every repeat plans
    each scenario once with every count, in a rotating order; the first (cold) window of each run is left out.

    Returns:
        ``rows``: per count the latency median, p95 and max [ms], the ratio of the median to one person's, the
        median iterations and the median solver time per iteration [ms], the windows and the fallbacks;
        ``screened_spheres``: K; ``load_average``: the 1-minute load average before and after each repeat.
    """
    log = progress or (lambda _message: None)
    options, solvers = SolverOptions(), {}
    for count in PEOPLE:
        problem = Problem(scenarios[0].robot, with_people(scenarios[0], count).spec)
        solvers[count] = WindowSolver(
            problem, options, codegen.compiled_nlpsol(problem, options, flags=flags, progress=log)
        )
    times, loads = {count: WindowTimes() for count in PEOPLE}, []
    for _, scenario, count in interleaved(PEOPLE, scenarios, repeats, loads, log):
        run = with_people(scenario, count)
        times[count].add(RecedingHorizon(make_planner(run, solvers[count]), run.human, run.sim).run(run.name))
    rows = [{"people": count, **times[count].row(times[1])} for count in PEOPLE]
    return {"rows": rows, "screened_spheres": solvers[1].problem.n_spheres, "load_average": loads}
