"""The ROS 2 node's parameters (``--ros-args -p name:=value``), with the CLI's defaults, and the controller they build.

The scenario gives the robot, the task, the weights, the problem structure and the loop and monitor settings, as in
``casadi-hri run``; the node plans until the goal (no fixed window count), always with the monitor on, against the
person it receives (the scenario's own person is not used). The monitor's Z_d grows by 1.6 m/s x ``max_age``: the
person it measures over the network is up to that old. ``predictor = "cv"`` is the constant-velocity filter with
the noise fitted on uola/train (built in, as the default scenario's); ``"zero"`` and ``"gmr"`` are trained on
``<data_dir>/uola/train`` on first use and cached (minutes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

from casadi_hri.core.solver import SolverOptions
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.prediction import ConstantVelocityPredictor, make_predictor
from casadi_hri.ros2 import topics
from casadi_hri.ros2.control import Controller, InputSettings
from casadi_hri.safety.monitor import ISO_13855_SPEED
from casadi_hri.sim.planners import make_planner
from casadi_hri.sim.scenario import BUILTIN_CV, Scenario, load_scenario

PREDICTORS = ("cv", "zero", "gmr")
SOLVERS = ("fatrop", "ipopt")


@dataclass(frozen=True)
class NodeParameters:
    """The node's ROS parameters; an empty string or 0 means the scenario's value.

    Attributes:
        scenario: scenario name or TOML path (as ``casadi-hri run --scenario``).
        robot: another robot than the scenario's (as ``--robot``).
        data_dir: the shared data folder (uola-N scenarios, the iiwa14, learned predictors).
        predictor: "cv", "zero" or "gmr".
        weights: weights overriding the scenario's, ``name=value,...``.
        solver: "fatrop" or "ipopt".
        codegen: compile the solver (cached) rather than interpret it.
        control_rate: ticks per second [Hz] (0: the scenario's monitor rate).
        replan_period: time between planner steps [s] (0: replan_every knots of dt).
        max_age, max_lead, history: see :class:`~.control.InputSettings` [s].
        frame: the frame_id of the points and of the published plans.
        joint_states_topic, points_topic, trajectory_topic, command_topic, monitor_topic: the topic names.
        duration: stop after this long [s] (0: until Ctrl-C).
        summary: a JSON file written at the end: message counts, statuses and the message-to-command latency.
    """

    scenario: str = "default"
    robot: str = ""
    data_dir: str = ""
    predictor: str = "cv"
    weights: str = ""
    solver: str = "fatrop"
    codegen: bool = True
    control_rate: float = 0.0
    replan_period: float = 0.0
    max_age: float = InputSettings.max_age
    max_lead: float = InputSettings.max_lead
    history: float = InputSettings.history
    frame: str = topics.BASE_FRAME
    joint_states_topic: str = topics.JOINT_STATES
    points_topic: str = topics.HUMAN_POINTS
    trajectory_topic: str = topics.TRAJECTORY
    command_topic: str = topics.COMMAND
    monitor_topic: str = topics.MONITOR
    duration: float = 0.0
    summary: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            value, default = getattr(self, f.name), f.default
            if type(value) is not type(default) and not (isinstance(default, float) and type(value) is int):
                raise ConfigError(f"parameter {f.name} = {value!r}; expected a {type(default).__name__}")
        if self.predictor not in PREDICTORS:
            raise ConfigError(f"parameter predictor = {self.predictor!r}; expected one of {list(PREDICTORS)}")
        if self.solver not in SOLVERS:
            raise ConfigError(f"parameter solver = {self.solver!r}; expected one of {list(SOLVERS)}")
        for name in ("control_rate", "replan_period", "duration"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"parameter {name} = {value!r}; expected a finite number >= 0 (0: the default)")

    def weight_values(self) -> dict[str, float]:
        """``weights`` as a mapping (names are checked against the terms by the scenario)."""
        weights = {}
        for item in filter(None, (part.strip() for part in self.weights.split(","))):
            name, sep, text = item.partition("=")
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not sep or not math.isfinite(value) or value < 0:
                raise ConfigError(f"parameter weights: {item!r}; expected name=value with a value >= 0")
            weights[name.strip()] = value
        return weights

    def input_settings(self) -> InputSettings:
        names = [f.name for f in fields(InputSettings)]
        return InputSettings(**{name: getattr(self, name) for name in names})


def node_scenario(params: NodeParameters) -> Scenario:
    """The scenario of the parameters, run until the goal with the monitor on at the control rate."""
    data_dir = Path(params.data_dir) if params.data_dir else None
    scenario = load_scenario(
        params.scenario,
        data_dir,
        robot=params.robot or None,
        predictor="recorded",  # its own person is not used: never train a predictor for it
        weights=params.weight_values(),
        clamp_start=True,
    )
    planning = scenario.planning
    safety = replace(planning.safety, rate=params.control_rate) if params.control_rate else planning.safety
    # The person measured over a network is up to max_age old when a command is made: Z_d grows by the distance a
    # person walks in that time (ISO 13855's 1.6 m/s).
    safety = replace(safety, human_uncertainty=safety.human_uncertainty + ISO_13855_SPEED * params.max_age)
    sim = replace(scenario.sim, windows=None, target_in_last_window=False)
    return replace(scenario, planning=replace(planning, monitor=True, safety=safety), sim=sim)


def build_controller(params: NodeParameters) -> tuple[Controller, Scenario, float]:
    """The controller of the parameters (compiles the solver on first use), its scenario and the replan period [s].

    Raises:
        ConfigError: a bad parameter (and the errors of ``load_scenario`` and of the predictor's training).
    """
    scenario = node_scenario(params)
    spec, planning = scenario.spec, scenario.planning
    replan_period = params.replan_period or planning.replan_every * spec.dt
    if replan_period > spec.horizon * spec.dt:
        raise ConfigError(f"parameter replan_period = {replan_period} s; the plan covers {spec.horizon * spec.dt} s")
    planner = make_planner(scenario, options=SolverOptions(backend=params.solver), codegen=params.codegen)
    if params.predictor == "cv":
        predictor = ConstantVelocityPredictor(**BUILTIN_CV)
    else:
        predictor = make_predictor(params.predictor, Path(params.data_dir) if params.data_dir else None)
    return Controller(planner, planner.filter.monitor, predictor, params.input_settings()), scenario, replan_period
