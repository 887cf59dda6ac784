"""Side by side under the speed-and-separation monitor: does a planner that foresees the person lose less time?

Columns (issue 14): NMPC + monitor, Nominal + monitor (the industrial baseline: a fixed path with speed scaling),
Full-horizon + monitor, NMPC + chance constraints + monitor (``ProblemSpec.separation``: what the chance-constrained
separation adds under the same monitor) and NMPC without the monitor. Every column runs until the goal is held or
the scenario's time limit, with no fixed window count: an arm that the monitor slows needs the time. The Nominal's
and the Full-horizon's plans (the joint line, the one whole-task NLP) are executed through the same safety filter at
the control rate, along their path, from the scene's start time.

Rows: successes, successes without contact (clean successes: no frame with separation < 0), mean task time over
the successful runs [s], stop time and slow-down time [s], protective stops and
slow-downs, monitor violations (must be 0 in every monitored column), frames in contact (PROTOCOL spheres
overlapping) and the minimum separation [m].

Used by ``casadi-hri eval --paper`` / ``--scenes`` (a section of their pages and a ``monitored`` key of their JSON)
and by ``scripts/monitor_table.py``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from casadi_hri.core.costs import orientation_error
from casadi_hri.core.kinematics import forward_kinematics
from casadi_hri.metrics.run import trace_metrics
from casadi_hri.planner.planner import Planner
from casadi_hri.safety.filter import SafetyFilter
from casadi_hri.sim.scenario import Scenario, run_scenario
from casadi_hri.studies.baselines import full_horizon, full_horizon_scenario, nominal_line
from casadi_hri.tables import MISSING, footnotes, pipe_table

NMPC_MONITOR, NOMINAL_MONITOR, FULL_MONITOR, CHANCE_MONITOR, NMPC_FREE = (
    "NMPC + monitor",
    "Nominal + monitor",
    "Full-horizon + monitor",
    "NMPC + chance constraints + monitor",
    "NMPC, no monitor",
)
COLUMNS = (NMPC_MONITOR, NOMINAL_MONITOR, FULL_MONITOR, CHANCE_MONITOR, NMPC_FREE)
MONITORED = COLUMNS[:4]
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
)


def until_goal(scenario: Scenario, monitor: bool = True) -> Scenario:
    """The scenario run until the goal is held or its time limit (no fixed window count), monitor on or off."""
    return replace(
        scenario,
        planning=replace(scenario.planning, monitor=monitor),
        sim=replace(scenario.sim, windows=None, target_in_last_window=False),
    )


def execute_plan(scenario: Scenario, X: np.ndarray) -> dict:
    """Execute plan knots X (K, nq) (spaced by the scenario's dt) through the monitored safety filter until the time
    limit; the metrics of :func:`casadi_hri.metrics.run.trace_metrics`."""
    robot, spec, sim = scenario.robot, scenario.spec, scenario.sim
    fk = forward_kinematics(robot)
    safety = SafetyFilter(robot, fk, spec.dt, spec.z_floor, scenario.planning.safety, True, human=scenario.human_model)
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
    return trace_metrics(trace, scenario.human.measure, safety, goal_errors, tolerances, sim.time_limit)


def monitored_scene(scenario: Scenario, planners: Callable[[Scenario], Planner] | None = None) -> dict:
    """The :data:`COLUMNS` on one scenario: {column: metrics}.

    Args:
        scenario: the scenario (its own weights and predictor).
        planners: the planner of a scenario (e.g. ``PlannerCache.get``: compiled, kept between runs), the window
            problems' and the full-horizon's; None: an interpreted one for each run.
    """

    def planner(run: Scenario) -> Planner | None:
        return planners(run) if planners is not None else None

    out = {}
    chance = replace(scenario, spec=replace(scenario.spec, separation=True))
    for column, monitor, base in (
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
    return {column: {k: out[column].get(k) for k in ROWS} for column in COLUMNS}


def summary(scenes: Sequence[dict]) -> dict[str, dict[str, float]]:
    """Per column: success and clean-success counts, mean task time of the successes, mean stop and slow time,
    totals of the counts, and the minimum separation over the scenes."""
    table = {}
    for column in COLUMNS:
        rows = [scene[column] for scene in scenes]
        times = [r["task_time"] for r in rows if r["success"]]
        table[column] = {
            "success": float(sum(bool(r["success"]) for r in rows)),
            "clean_success": float(sum(bool(r["clean_success"]) for r in rows)),
            "task_time": float(np.mean(times)) if times else float("nan"),
            "stop_time": float(np.mean([r["stop_time"] for r in rows])),
            "slow_time": float(np.mean([r["slow_time"] for r in rows])),
            "stops": float(sum(r["stops"] for r in rows)),
            "slowdowns": float(sum(r["slowdowns"] for r in rows)),
            "violations": float(sum(r["violations"] for r in rows)),
            "contact_frames": float(sum(r["contact_frames"] for r in rows)),
            "min_separation_control": float(min(r["min_separation_control"] for r in rows)),
        }
    return table


def markdown(table: dict[str, dict[str, float]], n_scenes: int) -> str:
    """The summary as a markdown table (columns as in :data:`COLUMNS`)."""
    labels = {
        "success": f"successes (of {n_scenes})",
        "clean_success": f"successes without contact (of {n_scenes})",
        "task_time": "mean task time of the successes [s]",
        "stop_time": "mean protective-stop time [s]",
        "slow_time": "mean slowed time [s]",
        "stops": "protective stops (total)",
        "slowdowns": "slow-downs (total)",
        "violations": "monitor violations (total; 0 where monitored)",
        "contact_frames": "frames in contact (total; separation < 0)",
        "min_separation_control": "minimum separation [m] (negative: overlap)",
    }
    rows = [[labels[row], *(_cell(row, table[c][row]) for c in COLUMNS)] for row in ROWS]
    missing: dict[str, list[str]] = {}  # reason -> the cells it covers
    for row in ROWS:
        columns = [c for c in COLUMNS if table[c][row] != table[c][row]]  # NaN
        if columns:
            where = f"{labels[row]} in {', '.join(columns)}"
            missing.setdefault(MISSING_REASONS.get(row, "no value in any scene"), []).append(where)
    return "\n".join([*pipe_table(["", *COLUMNS], rows), *footnotes(missing)])


COUNT_ROWS = ("success", "clean_success", "stops", "slowdowns", "violations", "contact_frames")
MISSING_REASONS = {"task_time": "no successful run to average over"}  # why a row's cell is NaN


def _cell(row: str, value: float) -> str:
    """A count as an integer, a time to 0.01 s, a separation to 1 mm; :data:`~casadi_hri.tables.MISSING` for NaN
    (no successful run)."""
    if value != value:
        return MISSING
    if row in COUNT_ROWS:
        return f"{value:.0f}"
    return f"{value:.3f}" if row == "min_separation_control" else f"{value:.2f}"


def notes(table: dict[str, dict[str, float]], n_scenes: int) -> list[str]:
    """What the table shows, from its numbers: the anticipatory claim (NMPC + monitor against Nominal + monitor:
    time lost to stops and slow-downs, successes, task time), how the NMPC's failures end, and the must-shows
    (violations, contact above the permitted speed)."""
    nmpc, nominal, chance = table[NMPC_MONITOR], table[NOMINAL_MONITOR], table[CHANCE_MONITOR]
    lost_nmpc = nmpc["stop_time"] + nmpc["slow_time"]
    lost_nominal = nominal["stop_time"] + nominal["slow_time"]
    lost_chance = chance["stop_time"] + chance["slow_time"]
    checks = (
        lost_nmpc < lost_nominal,
        nmpc["success"] >= nominal["success"],
        nmpc["task_time"] == nmpc["task_time"] and not nmpc["task_time"] > nominal["task_time"],  # NaN: no success
    )
    verdict = "supported" if all(checks) else "partly supported" if any(checks) else "not supported"
    violations = sum(table[c]["violations"] for c in MONITORED)
    failures = n_scenes - nmpc["success"]
    lines = [
        f"Anticipatory claim (under the same monitor the NMPC loses less time than the fixed path): {verdict}. "
        f"Stopped + slowed per scene: NMPC + monitor {lost_nmpc:.2f} s, Nominal + monitor {lost_nominal:.2f} s; "
        f"successes {nmpc['success']:.0f} vs {nominal['success']:.0f} of {n_scenes}; mean task time of the "
        f"successes {_cell('task_time', nmpc['task_time'])} vs {_cell('task_time', nominal['task_time'])} s; frames "
        f"in contact {nmpc['contact_frames']:.0f} vs {nominal['contact_frames']:.0f} (the fixed path passes through "
        "the person at up to the Annex A speed, which the monitor permits).",
        f"Monitor violations in the monitored columns: {violations:.0f} (a contact frame above the permitted "
        "Annex A speed counts as one, so contact above the permitted speed is included); "
        f"without the monitor the NMPC has {table[NMPC_FREE]['violations']:.0f}.",
        f"With the chance constraints under the same monitor the NMPC is stopped or slowed {lost_chance:.2f} s per "
        f"scene ({lost_nmpc:.2f} s without them), stops {chance['stops']:.0f} times ({nmpc['stops']:.0f}), is in "
        f"contact on {chance['contact_frames']:.0f} frames ({nmpc['contact_frames']:.0f}) and finishes "
        f"{chance['success']:.0f} of {n_scenes} tasks ({nmpc['success']:.0f}); mean task time of the successes "
        f"{_cell('task_time', chance['task_time'])} s ({_cell('task_time', nmpc['task_time'])} s).",
    ]
    if failures > 0:
        lines.append(
            f"The NMPC + monitor's {failures:.0f} failures: {nmpc['stops'] / failures:.1f} protective stops per failed "
            "run on average, each followed by a retreat window and a new approach toward the target that again reaches "
            "the person's inner protective distance (S_p of the stopped robot, a few cm) faster than the Annex A "
            "speed; there the monitor stops rather than slows the path (its rule inside S_p(0))."
        )
    lines.append(
        "Every column runs until the goal pose is held within the tolerances (1 cm, 0.05 rad) or the time limit; "
        "the NMPC's terminal phase fixes the last knot to the joint target once the goal is within one window, "
        "and after a protective stop it plans one retreat window (distance and smoothness terms only)."
    )
    return lines
