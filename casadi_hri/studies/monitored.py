"""Side by side under the speed-and-separation monitor: does a planner that foresees the person lose less time?

Columns: Oracle + monitor (:mod:`casadi_hri.studies.oracle`: the clairvoyant full horizon with the monitor's rule,
the upper bound), NMPC + SSM rule + monitor (the anticipatory planner: the monitor's rule on the forecast and the
acceleration limits in the NLP, ``ProblemSpec.ssm`` and ``acceleration_limits``, and no retreat window,
:data:`ANTICIPATORY_RETREAT`), the same with the retreat window (what it brings), NMPC + monitor (the NMPC without
the rule), Nominal + monitor (the industrial baseline: a fixed path with speed scaling), Full-horizon + monitor,
NMPC + chance constraints + monitor (``ProblemSpec.separation``: what the chance-constrained separation adds under
the same monitor) and NMPC without the monitor. Each scene has a class (:func:`~casadi_hri.studies.oracle.scene_class`:
free, feasible or infeasible). Every column runs until the goal is held or
the scenario's time limit, with no fixed window count: an arm that the monitor slows needs the time. The Nominal's
and the Full-horizon's plans (the joint line, the one whole-task NLP) are executed through the same safety filter at
the control rate, along their path, from the scene's start time.

Rows (:data:`ROWS`): success, success without contact (``clean_success``: no frame with separation < 0), task
time [s], stop time and slow-down time [s], protective stops and slow-downs, monitor violations (must be 0 in every
monitored column), frames in contact (PROTOCOL spheres overlapping), the minimum separation [m] and the control
instants beyond the acceleration limits. The tables are :mod:`casadi_hri.studies.monitored_table`'s.

Used by ``casadi-hri eval --paper`` / ``--scenes`` (a section of their pages and a ``monitored`` key of their JSON)
and by ``scripts/monitor_table.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from casadi_hri.core.costs import orientation_error
from casadi_hri.core.kinematics import forward_kinematics, positions
from casadi_hri.metrics.paper import separation
from casadi_hri.metrics.run import trace_metrics
from casadi_hri.planner.planner import Planner
from casadi_hri.safety.filter import SafetyFilter
from casadi_hri.sim.scenario import Scenario, run_scenario
from casadi_hri.studies.baselines import full_horizon, full_horizon_scenario, nominal_line
from casadi_hri.studies.oracle import oracle, scene_class

ORACLE, ANTICIPATORY, RETREATING, NMPC_MONITOR, NOMINAL_MONITOR, FULL_MONITOR, CHANCE_MONITOR, NMPC_FREE = (
    "Oracle + monitor",
    "NMPC + SSM rule + monitor",
    "NMPC + SSM rule + retreat + monitor",
    "NMPC + monitor",
    "Nominal + monitor",
    "Full-horizon + monitor",
    "NMPC + chance constraints + monitor",
    "NMPC, no monitor",
)
COLUMNS = (ORACLE, ANTICIPATORY, RETREATING, NMPC_MONITOR, NOMINAL_MONITOR, FULL_MONITOR, CHANCE_MONITOR, NMPC_FREE)
MONITORED = COLUMNS[:7]
ANTICIPATORY_RETREAT = False  # the anticipatory column replans toward the goal after a stop (no retreat window)
ROWS = (
    "success",
    "clean_success",
    "task_time",
    "stop_time",
    "slow_time",
    "stops",
    "slowdowns",
    "violations",
    "contact_frames",
    "min_separation_control",
    "acceleration_violations",
)


def until_goal(scenario: Scenario, monitor: bool = True) -> Scenario:
    """The scenario run until the goal is held or its time limit (no fixed window count), monitor on or off."""
    return replace(
        scenario,
        planning=replace(scenario.planning, monitor=monitor),
        sim=replace(scenario.sim, windows=None, target_in_last_window=False),
    )


def anticipatory(scenario: Scenario, retreat: bool = ANTICIPATORY_RETREAT) -> Scenario:
    """The scenario as the anticipatory column plans it: the monitor's rule and the acceleration limits in the NLP,
    a retreat window after a protective stop or not (the column with it measures what it brings)."""
    return replace(
        scenario,
        spec=replace(scenario.spec, ssm=True, acceleration_limits=True),
        sim=replace(scenario.sim, retreat=retreat),
    )


def execute_plan(scenario: Scenario, X: np.ndarray) -> dict:
    """Execute plan knots X (K, nq) (spaced by the scenario's dt) through the monitored safety filter until the time
    limit; the metrics of :func:`casadi_hri.metrics.run.trace_metrics`."""
    robot, spec, sim = scenario.robot, scenario.spec, scenario.sim
    fk = forward_kinematics(robot)
    safety = SafetyFilter(robot, fk, spec.dt, spec.z_floor, scenario.planning.safety, True)
    t0 = scenario.human.start_time
    run = safety.execute(np.asarray(X, dtype=float), t0, round(sim.time_limit * safety.rate), scenario.human.measure)
    trace = {
        "times": np.append(run.times, run.times[-1] + 1.0 / safety.rate),
        "q": np.vstack([run.q, run.q_end[None, :]]),
        "state": run.states,
    }
    _, goal_pos, goal_rot = (np.asarray(v) for v in fk(scenario.task.target))

    def goal_errors(q: np.ndarray) -> tuple[float, float]:
        _, ee, rot = fk(q)
        return float(np.linalg.norm(np.asarray(ee).ravel() - goal_pos.ravel())), orientation_error(
            np.asarray(rot), goal_rot
        )

    tolerances = (sim.goal_tolerance, sim.rot_tolerance)
    people = [person.person for person in scenario.human.people]
    return trace_metrics(trace, scenario.human.measure, safety, goal_errors, tolerances, sim.time_limit, people)


def monitored_scene(
    scenario: Scenario,
    planners: Callable[[Scenario], Planner] | None = None,
    oracle_planners: Callable[[Scenario], Planner] | None = None,
) -> dict:
    """The :data:`COLUMNS` on one scenario: {column: metrics (:data:`ROWS`)}, the scene's ``class``,
    ``oracle_knots`` (the length of the oracle's plan) and ``start_separation`` (:func:`start_separation`).

    Args:
        scenario: the scenario (its own weights and predictor).
        planners: the planner of a scenario (e.g. ``PlannerCache.get``: compiled, kept between runs), the window
            problems' and the full-horizon's; None: an interpreted one for each run.
        oracle_planners: the same for the oracle's plans (one structure per plan length: interpreted ones, e.g.
            ``PlannerCache(ORACLE_OPTIONS, compiled=False).get``, save compiling each); None: an interpreted one
            with :data:`~casadi_hri.studies.oracle.ORACLE_OPTIONS` for each.
    """

    def planner(run: Scenario) -> Planner | None:
        return planners(run) if planners is not None else None

    out = {}
    chance = replace(scenario, spec=replace(scenario.spec, separation=True))
    for column, monitor, base in (
        (ANTICIPATORY, True, anticipatory(scenario)),
        (RETREATING, True, anticipatory(scenario, retreat=True)),
        (NMPC_MONITOR, True, scenario),
        (CHANCE_MONITOR, True, chance),
        (NMPC_FREE, False, scenario),
    ):
        run = until_goal(base, monitor)
        out[column] = run_scenario(run, planner(run)).metrics
    task = scenario.task
    out[NOMINAL_MONITOR] = execute_plan(scenario, nominal_line(task.start, task.target, task.task_knots))
    free = replace(scenario, planning=replace(scenario.planning, monitor=False))
    full = full_horizon(free, planner(full_horizon_scenario(free)))
    out[FULL_MONITOR] = execute_plan(scenario, full.replans[0].plan_q)
    out[ORACLE] = oracle(scenario, execute_plan, oracle_planners)
    scene = {column: {k: out[column].get(k) for k in ROWS} for column in COLUMNS}
    if scenario.human.others:  # several people: each one's metrics too
        for column in COLUMNS:
            scene[column]["people"] = out[column].get("people")
    return {
        **scene,
        "class": scene_class(out[NOMINAL_MONITOR], out[ORACLE]),
        "oracle_knots": out[ORACLE]["knots"],
        "start_separation": start_separation(scenario),
    }


def start_separation(scenario: Scenario) -> float:
    """The separation [m] (PROTOCOL spheres) of the start pose from the nearest person at the start time: negative,
    every plan is in contact at its first frame (a scene no plan can finish without contact)."""
    points, _ = positions(forward_kinematics(scenario.robot), np.asarray(scenario.task.start, dtype=float)[None])
    measured = scenario.human.measure(scenario.human.start_time)
    people = measured.reshape(-1, 1, *measured.shape[-2:])  # (P, 1, J, 3): each person at the start
    return float(min(separation(points, person)[0] for person in people))
