"""The clairvoyant oracle: the upper bound of what anticipation can achieve under the speed-and-separation monitor.

It is the full-horizon optimiser (:mod:`casadi_hri.studies.baselines`) given the person's *true* future (a forecast
that is the ground truth, with the covariance floor only) and the speed-and-separation rule of the monitor in the
NLP (``ProblemSpec.ssm``, soft with an exact penalty) and the acceleration limits
(``ProblemSpec.acceleration_limits``), run until the goal within the time limit. Each candidate is
one plan of a given length that ends at the joint target, executed through the monitor against the ground truth at
the control rate; it *finishes* when that execution reaches the goal without contact. The lengths tried
(:func:`lengths`): the task's own duration (``task.task_knots`` knots) first; when it does not finish, the longest
that fits in the time limit (the arm may wait or detour); when that finishes, a bisection on the grid of
:data:`EXTEND_KNOTS`-knot steps between them gives the shortest that finishes, the oracle's.

A scene's class (:func:`scene_class`) follows: *free* when the Nominal + monitor is never stopped or slowed,
*feasible* when the person does interfere and the oracle finishes with 0 violations and no contact, *infeasible*
otherwise (even the oracle cannot: e.g. the person holds the goal until the time limit).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from casadi_hri.core.solver import SolverOptions
from casadi_hri.human.motion import HumanMotion
from casadi_hri.human.prediction.base import _DIMENSIONS, COVARIANCE_FLOOR
from casadi_hri.interpolation import interp_rows
from casadi_hri.planner.planner import Planner
from casadi_hri.sim.planners import make_planner
from casadi_hri.sim.scenario import Scenario, run_scenario
from casadi_hri.studies.baselines import full_horizon_scenario

EXTEND_KNOTS = 4  # knots added to a plan that the monitor does not let finish (1 s at the paper's 0.25 s)
# The oracle is offline: Ipopt with room to converge. fatrop within 1000 iterations did not converge on the long
# windows with the rule (uola-281, 20 knots: Maximum_Iterations_Exceeded, then the decelerate fallback), Ipopt did
# (160 iterations, 41 s interpreted).
ORACLE_OPTIONS = SolverOptions(backend="ipopt", max_iter=1000, ssm_max_iter=1000, max_wall_time=600.0)
FREE, FEASIBLE, INFEASIBLE = "free", "feasible", "infeasible"
CLASSES = (FREE, FEASIBLE, INFEASIBLE)


class TruthPredictor:
    """The clairvoyant forecast: the ground truth at the query times, with the covariance floor only."""

    name = "truth"

    def __init__(self, truth: HumanMotion) -> None:
        """Args: truth: the person's recorded (true) motion."""
        self.truth = truth

    def predict(
        self, history_times: np.ndarray, history_joints: np.ndarray, query_times: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The true joints at ``query_times`` (K, J, 3) [m] and the floor covariances (K, J, 3, 3) [m^2]; the
        history is ignored."""
        means = interp_rows(np.asarray(query_times, dtype=float), self.truth.times, self.truth.joints)
        covs = np.broadcast_to(COVARIANCE_FLOOR * np.eye(_DIMENSIONS), (*means.shape[:2], 3, 3)).copy()
        return means, covs


def oracle_scenario(scenario: Scenario, knots: int) -> Scenario:
    """The scenario as the oracle plans it: one window of ``knots`` knots with the target fixed at its last
    (:func:`~casadi_hri.studies.baselines.full_horizon_scenario`: the task's nominal path, held at the target after
    ``task_knots``), the true future as the forecast, the speed-and-separation rule and the acceleration limits in
    the NLP, and the monitor off while planning (the caller executes the window through the monitor)."""
    human = replace(
        scenario.human,
        predictor=TruthPredictor(scenario.human.truth),
        others=tuple(replace(other, predictor=TruthPredictor(other.truth)) for other in scenario.human.others),
    )
    clairvoyant = replace(
        scenario,
        human=human,
        spec=replace(scenario.spec, ssm=True, acceleration_limits=True),
        planning=replace(scenario.planning, monitor=False),
    )
    return full_horizon_scenario(clairvoyant, knots)


def lengths(scenario: Scenario) -> list[int]:
    """The plan lengths [knots] the oracle may try: the task's own, then every :data:`EXTEND_KNOTS` more up to the
    knots that fit in the time limit (a fixed grid, so that compiled planners serve every scene)."""
    own = scenario.task.task_knots
    longest = max(own, int(math.floor(scenario.sim.time_limit / scenario.spec.dt + 1e-9)) + 1)
    return sorted({*range(own, longest, EXTEND_KNOTS), longest})


def oracle(
    scenario: Scenario,
    execute: Callable[[Scenario, np.ndarray], dict],
    planners: Callable[[Scenario], Planner] | None = None,
) -> dict:
    """The oracle's metrics on a scene (see the module docstring).

    Args:
        scenario: the scene as loaded.
        execute: runs plan knots through the monitor against the ground truth and scores them
            (:func:`casadi_hri.studies.monitored.execute_plan`).
        planners: the planner of a full-horizon scenario (e.g. ``PlannerCache(ORACLE_OPTIONS, compiled=False).get``);
            None: an interpreted one with :data:`ORACLE_OPTIONS` for each plan.

    Returns:
        The metrics of the chosen plan's monitored execution, with ``knots`` (the plan's length) and ``tried``
        (the plan lengths solved, in order).
    """
    tried: list[int] = []

    def attempt(knots: int) -> dict:
        run = oracle_scenario(scenario, knots)
        planner = planners(run) if planners is not None else make_planner(run, options=ORACLE_OPTIONS, codegen=False)
        plan = run_scenario(run, planner).replans[0].plan_q
        tried.append(knots)
        return {**execute(scenario, plan), "knots": knots}

    def finished(metrics: dict) -> bool:
        return bool(metrics["success"]) and metrics["contact_frames"] == 0

    grid = lengths(scenario)
    best = attempt(grid[0])
    if finished(best) or len(grid) == 1:
        return {**best, "tried": tried}
    last = attempt(grid[-1])
    if not finished(last):  # not even the longest plan finishes: the scene is infeasible
        return {**last, "tried": tried}
    best, low, high = last, 0, len(grid) - 1  # grid[low] fails, grid[high] finishes
    while high - low > 1:
        middle = (low + high) // 2
        candidate = attempt(grid[middle])
        if finished(candidate):
            best, high = candidate, middle
        else:
            low = middle
    return {**best, "tried": tried}


def scene_class(nominal_monitor: dict, oracle_metrics: dict) -> str:
    """The scene's class from the Nominal + monitor's and the oracle's metrics (see the module docstring)."""
    if nominal_monitor["stop_time"] == 0 and nominal_monitor["slow_time"] == 0:
        return FREE
    if oracle_metrics["success"] and oracle_metrics["contact_frames"] == 0 and oracle_metrics["violations"] == 0:
        return FEASIBLE
    return INFEASIBLE
