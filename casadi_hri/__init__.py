"""casadi_hri: fast anticipatory motion planning for close-proximity human-robot interaction.

The library's front door is :class:`Planner`: build it from a robot, a human body model, a problem spec, a task and
weights, then call ``planner.step(q_measured, t, forecast)`` from your control loop.

The names below load on first use (PEP 562), so that importing one submodule (the CLI's ``--help``, a Ray worker)
does not import CasADi and Pinocchio through the package.
"""

from importlib import import_module
from typing import Any

from casadi_hri.version import __version__

_EXPORTS = {
    "ARM4": "casadi_hri.human.model",
    "UOLA_SKELETON": "casadi_hri.human.model",
    "HumanModel": "casadi_hri.human.model",
    "CasadiHriError": "casadi_hri.exceptions",
    "ConfigError": "casadi_hri.exceptions",
    "Forecast": "casadi_hri.planner.forecast",
    "LoopSettings": "casadi_hri.planner.task",
    "Monitor": "casadi_hri.safety.tick",
    "MonitorSettings": "casadi_hri.safety.monitor",
    "Verdict": "casadi_hri.safety.tick",
    "Planner": "casadi_hri.planner.planner",
    "Step": "casadi_hri.planner.step",
    "Task": "casadi_hri.planner.task",
    "ProblemSpec": "casadi_hri.core.problem",
    "Robot": "casadi_hri.core.robot",
    "load_robot": "casadi_hri.core.robot",
    "SolverOptions": "casadi_hri.core.solver",
}

__all__ = [
    "ARM4",
    "CasadiHriError",
    "ConfigError",
    "Forecast",
    "HumanModel",
    "LoopSettings",
    "Monitor",
    "MonitorSettings",
    "Planner",
    "ProblemSpec",
    "Robot",
    "SolverOptions",
    "Step",
    "Task",
    "UOLA_SKELETON",
    "Verdict",
    "__version__",
    "load_robot",
]


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'casadi_hri' has no attribute {name!r}")
    return getattr(import_module(_EXPORTS[name]), name)


def __dir__() -> list[str]:
    return __all__
