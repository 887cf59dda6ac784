"""The baselines of PROTOCOL.md: the full-horizon (CoMOTO-style) optimisation and the nominal joint-space line.

- **Full-horizon (CoMOTO-style)**: the same six terms and weights as the NMPC, optimised over the whole task
  (``task.task_knots`` knots, the paper's 20) in one NLP, with the whole prediction known at the start and the joint
  target as a terminal constraint. It is the receding-horizon loop run for exactly one window that spans the task
  (horizon ``task_knots - 1``, ``windows = 1``, ``target_in_last_window``), so it shares the NMPC's NLP code,
  parameter packing, safety filter and latency measurement. The nominal path that its nominal term tracks is then
  the full joint line from the start to the target. It stands in for CoMOTO; it is not CoMOTO.
- **Nominal**: the straight joint-space line from the start to the target over the task's knots, with no human
  awareness and no planning call (so no latency).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from casadi_hri.core.kinematics import forward_kinematics, positions
from casadi_hri.exceptions import ConfigError
from casadi_hri.interpolation import straight_line
from casadi_hri.planner.planner import Planner
from casadi_hri.sim.result import RunResult
from casadi_hri.sim.scenario import Scenario, run_scenario

FULL_HORIZON = "full_horizon"
NOMINAL = "nominal"
MIN_TASK_KNOTS = 2


def _task_knots(scenario: Scenario) -> int:
    knots = scenario.task.task_knots
    if not isinstance(knots, int) or knots < MIN_TASK_KNOTS:
        raise ConfigError(f"task_knots = {knots!r} in scenario {scenario.name!r}; expected an integer >= 2")
    return knots


def nominal_line(start: np.ndarray, target: np.ndarray, knots: int) -> np.ndarray:
    """The straight joint-space line from ``start`` to ``target``.

    Args:
        start: Start joint positions [rad], shape (nq,).
        target: Target joint positions [rad], shape (nq,).
        knots: Number of knots K >= 2 (the first is ``start``, the last ``target``).

    Returns:
        Joint positions [rad], shape (K, nq), evenly spaced.

    Raises:
        ConfigError: If the shapes differ, a value is not finite or ``knots`` < 2.
    """
    start, target = np.asarray(start, dtype=float), np.asarray(target, dtype=float)
    if start.ndim != 1 or start.shape != target.shape or not np.all(np.isfinite(np.concatenate([start, target]))):
        raise ConfigError(
            f"start {start.tolist()} and target {target.tolist()}; expected two finite vectors of the same length"
        )
    if not isinstance(knots, int) or knots < MIN_TASK_KNOTS:
        raise ConfigError(f"knots = {knots!r}; expected an integer >= 2")
    return straight_line(start, target, knots)


def full_horizon_scenario(scenario: Scenario, knots: int | None = None) -> Scenario:
    """The scenario turned into one window over the whole task, with the target as a terminal constraint.

    Args:
        scenario: A receding-horizon scenario (its task fixes the number of knots).
        knots: the window's knots; default the task's (``task_knots``). A longer window keeps the task's nominal
            path (it reaches the target at ``task_knots`` and holds there).

    Returns:
        A copy with horizon ``knots - 1``, one window that executes every knot, and the target fixed at the
        last knot.
    """
    intervals = (_task_knots(scenario) if knots is None else knots) - 1
    return replace(
        scenario,
        spec=replace(scenario.spec, horizon=intervals),
        planning=replace(scenario.planning, replan_every=intervals),
        sim=replace(scenario.sim, windows=1, target_in_last_window=True),
    )


def full_horizon(scenario: Scenario, planner: Planner | None = None) -> RunResult:
    """Solve the whole task in one NLP (the CoMOTO-style baseline).

    Args:
        scenario: The scenario (as for the NMPC).
        planner: A planner built for :func:`full_horizon_scenario` of the scenario (e.g. compiled); default:
            interpreted.

    Returns:
        The result: ``task_knots`` knots, one replan record (its latency is the planning call's).
    """
    result = run_scenario(full_horizon_scenario(scenario), planner)
    return replace(result, settings={**result.settings, "method": FULL_HORIZON})


def nominal(scenario: Scenario) -> RunResult:
    """The nominal joint-space line as a result (no replans, no latency).

    Args:
        scenario: The scenario; its task gives the start, target and number of knots, its spec the knot spacing.

    Returns:
        The result: ``task_knots`` knots from ``task.start`` to ``task.target``.
    """
    task, robot, spec = scenario.task, scenario.robot, scenario.spec
    q = nominal_line(task.start, task.target, _task_knots(scenario))
    points, ee = positions(forward_kinematics(robot), q)
    truth = scenario.human.truth
    return RunResult(
        scenario=scenario.name,
        robot=robot.name,
        joint_names=list(robot.joint_names),
        human_joints=list(spec.human_joints[spec.person_slices[0]]),
        times=scenario.human.start_time + spec.dt * np.arange(len(q)),
        q=q,
        u=np.diff(q, axis=0) / spec.dt,
        ee=ee,
        points=points,
        replans=[],
        settings={"method": NOMINAL, "dt": spec.dt},
        task=task.to_dict(),
        human_truth={"times": truth.times, "joints": truth.joints},
    )
