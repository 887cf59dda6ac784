"""Fuzz of the loaders of user files (issue 15, must show): the result JSON, the scenario TOML, the robot TOML and
the URDF it names (issue 28: checked before pinocchio sees it, which crashes on some).

Each example starts from a valid document and applies a few mutations: a value replaced by another of any JSON/TOML
type (nested lists and tables, huge and non-finite numbers, strings, booleans), a key deleted, a value wrapped in a
list or a table, or a value replaced by an array nested thousands of levels deep. A loader may accept the document
or raise a CasadiHriError (one line in the CLI); any other exception fails the test. No loader compiles anything.
"""

from __future__ import annotations

import copy
import json
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from casadi_hri.core.robot import load_robot
from casadi_hri.core.robot_files import ROBOTS_DIR
from casadi_hri.exceptions import CasadiHriError
from casadi_hri.sim.result import load_result
from casadi_hri.sim.scenario import SCENARIOS_DIR, load_scenario
from tests.test_properties import _small_result

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

EXAMPLES = 500
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
DEEP = "__DEEP__"  # a value replaced, in the text, by an array nested DEPTH levels deep

SCALARS = (
    st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from([0, -1, 1e308, -1e308, 1e-320, 10**19])
    | st.text(max_size=6)
)


def values(with_null: bool) -> st.SearchStrategy:
    leaves = SCALARS | st.none() if with_null else SCALARS
    return st.recursive(
        leaves,
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
        max_leaves=10,
    )


def mutations(with_null: bool) -> st.SearchStrategy:
    kinds = st.sampled_from(["replace", "replace", "delete", "wrap_list", "wrap_table", "deep"])
    return st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), kinds, values(with_null)), min_size=1, max_size=4)


def _slots(node: Any, path: tuple = ()) -> list[tuple]:
    """Every (container path, key) in a document, depth first."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else []
    slots = []
    for key, child in items:
        slots.append((path, key))
        slots.extend(_slots(child, (*path, key)))
    return slots


def _mutate(document: Any, changes: list) -> Any:
    document = json.loads(json.dumps(document))  # a deep copy
    for where, kind, value in changes:
        slots = _slots(document)
        if not slots:
            return document
        path, key = slots[int(where * len(slots))]
        parent = document
        for step in path:
            parent = parent[step]
        if kind == "delete":
            del parent[key]
        elif kind == "replace":
            parent[key] = value
        elif kind == "wrap_list":
            parent[key] = [parent[key]]
        elif kind == "wrap_table":
            parent[key] = {"x": parent[key]}
        else:
            parent[key] = DEEP
    return document


def _deep(text: str, quoted: str, depth: int = 5000) -> str:
    return text.replace(quoted, "[" * depth + "]" * depth)


def _must_load_or_refuse(load) -> Any:
    try:
        loaded = load()
    except CasadiHriError as error:
        event(f"refused: {type(error).__name__}")
        return None
    event("loaded")
    return loaded


# --- the result JSON -------------------------------------------------------------------------------------------
@FUZZ
@given(changes=mutations(with_null=True))
def test_result_loader(tmp_path, changes):
    text = json.dumps(_mutate(_small_result().to_dict(), changes))  # NaN and Infinity: what Python's json reads
    path = tmp_path / "result.json"
    path.write_text(_deep(text, json.dumps(DEEP)))
    result = _must_load_or_refuse(lambda: load_result(path))
    if result is not None:
        assert np.all(np.isfinite(result.q))
        assert np.all(np.diff(result.times) > 0)


# --- TOML ------------------------------------------------------------------------------------------------------
def _toml_key(key: Any) -> str:
    return json.dumps(str(key))


def _toml_value(value: Any) -> str:
    """``value`` as TOML (None has no TOML form: it becomes an empty table)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    return "{}"


def _toml(document: Any) -> str:
    """A TOML text of a document: top-level non-tables first, then one [table] per table."""
    if not isinstance(document, dict):
        return f"x = {_toml_value(document)}\n"
    plain = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in document.items() if not isinstance(v, dict)]
    tables = [
        f"[{_toml_key(k)}]\n" + "".join(f"{_toml_key(key)} = {_toml_value(v)}\n" for key, v in table.items())
        for k, table in document.items()
        if isinstance(table, dict)
    ]
    return "\n".join(plain) + "\n" + "\n".join(tables)


def test_toml_writer_round_trips():
    """The fuzz writes what it means to: the valid documents read back unchanged."""
    for document in (_scenario_document(), _robot_document()):
        assert tomllib.loads(_toml(document)) == document


def _scenario_document() -> dict:
    return tomllib.loads((SCENARIOS_DIR / "default.toml").read_text())


def _robot_document() -> dict:
    document = tomllib.loads((ROBOTS_DIR / "panda.toml").read_text())
    document["robot"]["base_pose"] = {"xyz": [0.1, -0.2, 0.75], "rpy": [0.0, 0.1, 1.5]}
    return document


@pytest.fixture(scope="module")
def scenario_document() -> dict:
    return _scenario_document()


@pytest.fixture(scope="module")
def robot_document() -> dict:
    return _robot_document()


@FUZZ
@given(changes=mutations(with_null=False))
def test_scenario_loader(tmp_path, scenario_document, changes):
    path = tmp_path / "scenario.toml"
    path.write_text(_deep(_toml(_mutate(scenario_document, changes)), json.dumps(DEEP)))
    _must_load_or_refuse(lambda: load_scenario(str(path)))


@FUZZ
@given(changes=mutations(with_null=False))
def test_robot_loader(tmp_path, robot_document, changes):
    path = tmp_path / "robot.toml"
    path.write_text(_deep(_toml(_mutate(robot_document, changes)), json.dumps(DEEP)))
    robot = _must_load_or_refuse(lambda: load_robot(Path(path)))
    if robot is not None:
        assert robot.nq >= 1 and np.all(robot.velocity_limit > 0)


# --- the URDF --------------------------------------------------------------------------------------------------
URDF = """<robot name="fuzz">
  <link name="base"/><link name="upper"/><link name="tool"/><link name="finger"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/><origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="10" velocity="1.5"/>
  </joint>
  <joint name="tool" type="fixed"><parent link="upper"/><child link="tool"/><origin xyz="0.4 0 0"/></joint>
  <joint name="slide" type="prismatic">
    <parent link="tool"/><child link="finger"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="5" velocity="0.2"/>
  </joint>
</robot>
"""
URDF_TOML = '[robot]\nname = "fuzz"\nsource = "urdf"\nurdf = "fuzz.urdf"\nee_frame = "tool"\npoint_frames = ["tool"]\n'
TOKENS = st.sampled_from(
    [
        "0.5",
        "1 0 0",
        "0 0.1 0",
        "nan",
        "inf",
        "-inf",
        "1e308 1e308 1e308",
        "1e-320",
        "",
        "0 0",
        "0 0 0",
        "0 0 0 0",
        "a b c",
        "-1e400",
        "2",
        "-2",
    ]
)
URDF_VALUES = TOKENS | st.text(max_size=6) | st.floats(allow_nan=True, allow_infinity=True).map(repr)
URDF_CHANGES = st.lists(
    st.tuples(
        st.floats(0.0, 1.0, exclude_max=True),
        st.sampled_from(["attribute", "attribute", "delete", "duplicate", "type", "rename"]),
        URDF_VALUES,
    ),
    max_size=4,
)
JOINT_TYPES = ["revolute", "continuous", "prismatic", "fixed", "floating", "planar", "spherical", ""]


def _mutate_urdf(changes: list) -> str:
    """URDF with each change applied: an attribute set, an element deleted or duplicated, a joint's type changed or
    a link renamed to another link's name."""
    root = ET.fromstring(URDF)
    for where, kind, value in changes:
        parents = [(parent, child) for parent in root.iter() for child in parent]
        parent, element = parents[int(where * len(parents))]
        if kind == "attribute" and element.attrib:
            names = sorted(element.attrib)
            element.set(names[int(where * 997) % len(names)], value)
        elif kind == "delete":
            parent.remove(element)
        elif kind == "duplicate":
            parent.append(copy.deepcopy(element))
        elif kind == "type":
            joints = root.findall("joint") or [root]
            joints[int(where * 991) % len(joints)].set("type", JOINT_TYPES[int(where * 983) % len(JOINT_TYPES)])
        elif kind == "rename":
            links = root.findall("link")
            if len(links) > 1:
                links[0].set("name", links[int(where * 977) % (len(links) - 1) + 1].get("name", ""))
    return ET.tostring(root, encoding="unicode")


@FUZZ
@given(changes=URDF_CHANGES)
def test_urdf_loader(tmp_path, changes):
    (tmp_path / "fuzz.urdf").write_text(_mutate_urdf(changes))
    (tmp_path / "fuzz.toml").write_text(URDF_TOML)
    robot = _must_load_or_refuse(lambda: load_robot(tmp_path / "fuzz.toml"))
    if robot is not None:
        assert robot.nq >= 1 and np.all(robot.velocity_limit > 0) and not np.isnan([robot.lower, robot.upper]).any()
        points = robot.frame_pose(np.clip(np.zeros(robot.nq), robot.lower, robot.upper), "tool")[0]
        assert np.isfinite(points).all()
