"""A scenario's planner: its settings, the one way to build it, the key that says when two scenarios can share one
(the evaluation and the tuning keep planners and reuse them run after run), and the check that a kept one fits."""

from __future__ import annotations

import hashlib
from dataclasses import fields, replace

import numpy as np

from casadi_hri.core.factory import make_solver
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import Robot
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import HumanModel
from casadi_hri.planner.planner import Planner
from casadi_hri.planner.task import PlannerSettings
from casadi_hri.sim.definition import Scenario


def planner_settings(scenario: Scenario) -> PlannerSettings:
    """The settings of the scenario's planner: its ``planning``, without the terminal phase in a run of a fixed
    window count (which has its own last window)."""
    if scenario.sim.windows is None:
        return scenario.planning
    return replace(scenario.planning, terminal_phase=False)


def make_planner(
    scenario: Scenario,
    solver: WindowSolver | None = None,
    *,
    options: SolverOptions | None = None,
    codegen: bool = True,
    **kw,
) -> Planner:
    """The planner of a scenario: its robot, human model, spec, task, weights and :func:`planner_settings`.

    Args:
        scenario: the scenario.
        solver: a window solver built for ``Problem(scenario.robot, scenario.spec)``; default: one from
            :func:`casadi_hri.core.factory.make_solver` with ``options``, ``codegen`` and ``kw`` (flags, compiler,
            progress...).
    """
    if solver is None:
        solver = make_solver(Problem(scenario.robot, scenario.spec), options, codegen=codegen, **kw)
    s = scenario
    people = (s.human_model,) * s.spec.n_people if s.spec.people else s.human_model  # several: one model each
    return Planner(s.robot, people, s.spec, s.task, s.weights, planner_settings(s), solver)


def planner_key(scenario: Scenario) -> str:
    """What a planner of the scenario is built for, as one string: scenarios of one key plan with one
    :class:`Planner` (given their own task and weights). The robot (URDF and base pose, frames, limits, body and
    tool), the human model, the spec and the :func:`planner_settings`."""
    return _key(scenario.robot, scenario.human_model, scenario.spec, planner_settings(scenario))


_ROBOT_KEYS = (
    "name",
    "ee_frame",
    "point_frames",
    "joint_names",
    "lower",
    "upper",
    "velocity_limit",
    "acceleration_limit",
    "continuous",
    "tool_axis",
    "body_radius",
    "contact_area",
)


def _key(robot: Robot, human: HumanModel, spec: ProblemSpec, settings: PlannerSettings) -> str:
    def plain(value: object) -> object:
        return np.asarray(value).tolist() if isinstance(value, np.ndarray | tuple) else value

    parts = [f"{name}={plain(getattr(robot, name))!r}" for name in _ROBOT_KEYS]
    hidden = [f"{f.name}={getattr(spec, f.name)!r}" for f in fields(spec) if not f.repr]  # out of repr(spec)
    spec_part = " ".join([repr(spec), *hidden])
    return "\n".join(
        [*parts, hashlib.sha256(robot.structure_bytes).hexdigest(), repr(human), spec_part, repr(settings)]
    )


def check_fits(planner: Planner, scenario: Scenario) -> None:
    """Raise ConfigError unless ``planner`` was built for what the scenario plans with (:func:`planner_key`)."""
    if _key(planner.robot, planner.human, planner.spec, planner.settings) != planner_key(scenario):
        raise ConfigError(
            f"the planner was built for robot {planner.robot.name!r}, human model {planner.human.name!r}, "
            f"{planner.spec} and {planner.settings}; scenario {scenario.name!r} needs robot {scenario.robot.name!r}, "
            f"human model {scenario.human_model.name!r}, {scenario.spec} and {planner_settings(scenario)}"
        )
