"""The scenario TOML format: the allowed tables and keys with their kinds, the file reader that checks them, and
the helpers that turn its values into the planner's settings (see :mod:`casadi_hri.sim.scenario`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from casadi_hri.core.costs import TERM_NAMES
from casadi_hri.exceptions import ConfigError
from casadi_hri.safety.monitor import MonitorSettings
from casadi_hri.storage import read_toml

# Allowed keys of each table -> expected kind ("number", "int", "bool", "string", "vector", "vectors", "table").
SCHEMA: dict[str, dict[str, str]] = {
    "scenario": {"description": "string", "robot": "string", "clamp_start": "bool"},
    "task": {
        "start": "vector",
        "target": "vector",
        "legible_goal": "vector",
        "other_goals": "vectors",
        "object": "vector",
        "task_knots": "int",
        "start_position": "vector",
        "start_rpy": "vector",
        "goal_position": "vector",
        "goal_rpy": "vector",
        "tool_direction": "vector",
    },
    "human": {
        "source": "string",
        "predictor": "string",
        "shoulder": "vector",
        "rest_palm": "vector",
        "reach_palm": "vector",
        "reach_start": "number",
        "reach_duration": "number",
        "hold": "number",
        "duration": "number",
        "station": "vector",
        "observed_rows": "int",
    },
    "planner": {
        "horizon": "int",
        "dt": "number",
        "replan_every": "int",
        "windows": "int",
        "time_limit": "number",
        "z_floor": "number",
        "separation": "bool",
        "separation_spheres": "int",
        "ssm": "bool",
        "acceleration_limits": "bool",
        "body_spheres": "bool",
        "monitor": "bool",
        "goal_tolerance": "number",
        "target_in_last_window": "bool",
        "retreat": "bool",
        "nominal": "string",
        "warm_start": "string",
    },
    "weights": dict.fromkeys(TERM_NAMES, "number"),
    "monitor": dict.fromkeys((f.name for f in fields(MonitorSettings)), "number"),
}
TASK_TABLES = "task"  # [task] may also hold one sub-table per robot name
# Which [planner] keys set which dataclass's field; an absent key takes that dataclass's default.
SPEC_KEYS = ("horizon", "dt", "separation", "separation_spheres", "ssm", "acceleration_limits")
PLANNER_KEYS = ("replan_every", "nominal", "warm_start", "monitor")  # PlannerSettings
SIM_KEYS = ("windows", "time_limit", "goal_tolerance", "target_in_last_window", "retreat")  # SimSettings


def _check_kind(value: Any, kind: str, where: str) -> None:
    def number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    ok = {
        "number": number(value),
        "int": isinstance(value, int) and not isinstance(value, bool),
        "bool": isinstance(value, bool),
        "string": isinstance(value, str),
        "vector": isinstance(value, list) and all(number(v) for v in value),
        "vectors": isinstance(value, list)
        and all(isinstance(v, list) and len(v) == 3 and all(number(x) for x in v) for v in value),
    }[kind]
    if not ok:
        raise ConfigError(f"{where} must be a {kind} (finite values), got {value!r}")


def read_scenario_file(path: Path) -> dict[str, dict[str, Any]]:
    """Parse and validate a scenario TOML: known tables and keys, value kinds."""
    data = read_toml(path, "scenario file")
    for table, values in data.items():
        if table not in SCHEMA and table != "scenes":
            raise ConfigError(f"{path}: unknown table [{table}]; allowed: {sorted(SCHEMA)}")
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: [{table}] must be a table")
        for key, value in values.items():
            if table == TASK_TABLES and isinstance(value, dict):  # a per-robot task table
                for sub, v in value.items():
                    if sub not in SCHEMA["task"]:
                        raise ConfigError(
                            f"{path}: unknown key {sub!r} in [task.{key}]; allowed: {sorted(SCHEMA['task'])}"
                        )
                    _check_kind(v, SCHEMA["task"][sub], f"{path}: task.{key}.{sub}")
                continue
            if key not in SCHEMA[table]:
                raise ConfigError(f"{path}: unknown key {key!r} in [{table}]; allowed: {sorted(SCHEMA[table])}")
            _check_kind(value, SCHEMA[table][key], f"{path}: {table}.{key}")
    for required in ("scenario", "task", "human", "planner"):
        if required not in data:
            raise ConfigError(f"{path}: missing table [{required}]")
    return data


def planner_values(planner: Mapping[str, Any], keys: tuple[str, ...]) -> dict[str, Any]:
    """The given ``[planner]`` values of ``keys`` (numbers as floats), as keyword arguments."""
    kinds = SCHEMA["planner"]
    return {k: float(planner[k]) if kinds[k] == "number" else planner[k] for k in keys if k in planner}


def require(table: Mapping[str, Any], keys: tuple[str, ...], where: str) -> None:
    missing = [k for k in keys if k not in table]
    if missing:
        raise ConfigError(f"{where} is missing key(s) {missing}")


def vector(values: Any, size: int, where: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape != (size,):
        raise ConfigError(f"{where} must have {size} values, got {len(values)}")
    return array
