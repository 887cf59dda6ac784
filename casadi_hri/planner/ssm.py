"""The constant parameters of the NLP's separation rows, and of its speed-and-separation rule
(``ProblemSpec.ssm``, :mod:`casadi_hri.core.ssm`) from the monitor's own settings: one place that turns the
planner's settings, the robot and the human model into them."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from casadi_hri.core.problem import Problem
from casadi_hri.core.robot import Robot
from casadi_hri.core.ssm import SSM_VALUES
from casadi_hri.human.model import HumanModel
from casadi_hri.human.regions import DEFAULT_REGION
from casadi_hri.planner.people import People
from casadi_hri.planner.task import PlannerSettings
from casadi_hri.safety.monitor import MonitorSettings, permitted_speed


def ssm_vector(settings: MonitorSettings) -> np.ndarray:
    """The ``ssm`` parameter (:data:`~casadi_hri.core.ssm.SSM_VALUES`) of the monitor's settings: T_r [s], 1/a
    [s^2/m], v_h [m/s] when constant (else 0), 1 when v_h is the forecast's (``human_speed`` None), C + Z_d + Z_r
    [m]."""
    measured = settings.human_speed is None
    values = {
        "reaction_time": settings.reaction_time,
        "inverse_deceleration": 1.0 / settings.max_deceleration,
        "human_speed": 0.0 if measured else settings.human_speed,
        "measured_speed": float(measured),
        "margin": settings.margin,
    }
    return np.array([values[name] for name in SSM_VALUES])


def point_permitted_speeds(human: HumanModel, robot_mass: float, contact_area: float | None) -> np.ndarray:
    """The Annex A permitted contact speed of each point of the human model (J,) [m/s]: the lowest of the body
    regions of the segments that touch it (a point on none, or a model without regions: the face's, 0); for a model
    without segments, its points' own regions."""
    regions = human.regions or (DEFAULT_REGION,) * (len(human.segments) or human.size)
    if not human.segments:
        per_point: Sequence[tuple[str, ...]] = [(region,) for region in regions]
    else:
        per_point = [
            tuple(r for (a, b, _, _), r in zip(human.segments, regions, strict=True) if name in (a, b))
            or (DEFAULT_REGION,)
            for name in human.points
        ]
    return np.array([min(permitted_speed(r, robot_mass, contact_area) for r in point) for point in per_point])


def separation_values(
    problem: Problem, settings: PlannerSettings, robot: Robot, people: People
) -> dict[str, np.ndarray]:
    """The entries of the separation rows that stay fixed for a planner, by name (none without
    ``spec.separation``): the points' radii, the separation's numbers and, with ``spec.ssm``, the monitor's numbers
    (``settings.safety``), the joints' inverse acceleration limits (the monitor's stopping model) and the points'
    permitted speeds; the points of every person, one after the other.

    Args:
        problem: the planner's problem.
        settings: the planner's settings.
        robot: its robot (acceleration limits, Annex A contact area).
        people: its people (each one's human model and the rows of the spec's points in it).
    """
    spec, values, slots = problem.spec, {}, list(zip(people.models, people.rows, strict=True))
    if spec.separation:
        values["human_radii"] = np.concatenate([np.asarray(model.radii)[rows] for model, rows in slots])
        values["separation"] = np.asarray(settings.separation.vector())
    if spec.ssm:
        mass, area = settings.safety.robot_mass, robot.contact_area
        values["human_permitted"] = np.concatenate(
            [point_permitted_speeds(model, mass, area)[rows] for model, rows in slots]
        )
        values["ssm"] = ssm_vector(settings.safety)
        values["ssm_stop"] = 1.0 / np.asarray(robot.acceleration_limit, dtype=float)
    return values
