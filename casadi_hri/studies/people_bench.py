"""The compiled latency with one, two and three people in the cell at the same screening K, side by side: the bench
scenarios with the chance-constrained separation on, and with a second person across the table and a passer-by
added (:mod:`casadi_hri.human.cell`); printed by ``casadi-hri bench`` (issue 27)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from casadi_hri.core.factory import make_solver
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import SolverOptions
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

CELLS = ((1, "in the cell"), (2, "in the cell"), (3, "in the cell"), (2, "far"), (3, "far"))
"""The compared cells: the number of people and where the added ones are: in the cell (across the table, walking
behind the robot) or the same motions moved :data:`FAR` away, where they never bind (the formulation's own cost)."""
PEOPLE = tuple(sorted({count for count, _ in CELLS}))
"""The compared numbers of people (one solver each)."""
WALK_SPEED = 1.3  # [m/s] the bench's passer-by
FAR = (-3.0, 0.0, 0.0)  # [m] the added people's offset in the "far" cells: 3 m behind the robot


def with_people(scenario: Scenario, count: int, far: bool = False) -> Scenario:
    """The scenario with the separation rows on and ``count`` people: the designated one, then the same motion
    across the table, then a passer-by at :data:`WALK_SPEED` (``far``: both moved by :data:`FAR`); the added people
    predicted by the built-in constant-velocity filter."""
    human = scenario.human
    makers = (
        lambda: opposite_side(human.truth),
        lambda: passer_by(human.truth.joints[0], WALK_SPEED, human.start_time, human.start_time + MAX_RUN_TIME),
    )
    motions = [make() for make in makers[: count - 1]]  # only the people this cell has
    if far:
        motions = [replace(m, joints=m.joints + np.asarray(FAR)) for m in motions]
    others = [
        HumanSource(motion, ConstantVelocityPredictor(**BUILTIN_CV), person=name)
        for motion, name in zip(motions, ("across", "walker"), strict=False)
    ]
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
    """Compiled fatrop latency in the :data:`CELLS` (:func:`with_people`), side by side: every repeat plans each
    scenario once in every cell, in a rotating order; the first (cold) window of each run is left out.

    Returns:
        ``rows``: per cell (``people``, ``where``) the latency median, p95 and max [ms], the ratio of the median to
        one person's, the median iterations and the median solver time per iteration [ms], the windows and the
        fallbacks;
        ``screened_spheres``: K; ``load_average``: the 1-minute load average before and after each repeat.
    """
    log = progress or (lambda _message: None)
    options, solvers = SolverOptions(), {}
    for count in PEOPLE:
        problem = Problem(scenarios[0].robot, with_people(scenarios[0], count).spec)
        solvers[count] = make_solver(problem, options, flags=flags, progress=log)
    times, loads = {cell: WindowTimes() for cell in CELLS}, []
    for _, scenario, (count, where) in interleaved(CELLS, scenarios, repeats, loads, log):
        run = with_people(scenario, count, far=where == "far")
        result = RecedingHorizon(make_planner(run, solvers[count]), run.human, run.sim).run(run.name)
        times[count, where].add(result)
    rows = [{"people": n, "where": where, **times[n, where].row(times[CELLS[0]])} for n, where in CELLS]
    return {"rows": rows, "screened_spheres": solvers[1].problem.n_spheres, "load_average": loads}
