"""The :class:`Scenario`: everything one simulated run needs (loaded by :mod:`casadi_hri.sim.scenario`)."""

from __future__ import annotations

from dataclasses import dataclass

from casadi_hri.core.problem import ProblemSpec
from casadi_hri.core.robot import Robot
from casadi_hri.human.model import UOLA_SKELETON, HumanModel
from casadi_hri.planner.task import PlannerSettings, Task
from casadi_hri.sim.loop import HumanSource
from casadi_hri.sim.settings import SimSettings


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything one run needs.

    Attributes:
        name: the scenario name.
        description: one line for people.
        robot: the robot.
        task: the robot's task.
        human: the human source.
        spec: the NLP structure.
        planning: the planner's settings (:func:`planner_settings` adds the window-count rule).
        sim: the simulation's settings.
        weights: cost weights by term name.
        human_model: the body model of the human source and its forecasts.
    """

    name: str
    description: str
    robot: Robot
    task: Task
    human: HumanSource
    spec: ProblemSpec
    planning: PlannerSettings
    sim: SimSettings
    weights: dict[str, float]
    human_model: HumanModel = UOLA_SKELETON
