"""The result of a planning run, and its JSON file format (schema versioned, plain floats).

Inside, the trajectories are read-only float arrays; :meth:`RunResult.to_dict` and :func:`load_result` convert them
at the JSON boundary (lists of plain floats, non-finite numbers as null).

A result may hold several people (issue 27): the designated one in ``human_truth`` and the replans' ``human_means``,
every other one in ``RunResult.others`` and ``ReplanRecord.others``, their ids in ``RunResult.people``. Results
written before them load with empty lists. Over 400 lines because the dataclasses and the load-time checks of every
field are one file format and change together.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from functools import cache
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from casadi_hri.exceptions import DataFileError
from casadi_hri.human.motion import N_JOINTS
from casadi_hri.limits import (
    MAX_DT,
    MAX_HORIZON,
    MAX_JSON_INT_DIGITS,
    MAX_RESULT_TIME,
    MAX_RUN_TIME,
    check_at_least,
    check_at_most,
)
from casadi_hri.storage import atomic_write, read_limited

SCHEMA = "casadi_hri.result/1"


def _frozen(value: Any, empty_shape: tuple[int, ...] = (0,)) -> np.ndarray:
    """A read-only float copy of ``value`` (nested sequences or an array; JSON null becomes NaN); an empty value gets
    ``empty_shape``."""
    array = np.array(value, dtype=float)
    if array.size == 0:
        array = array.reshape(empty_shape)
    array.flags.writeable = False
    return array


def _frozen_entries(entries: list[dict], arrays: tuple[str, ...]) -> list[dict]:
    """Copies of the person entries ``entries`` whose fields named in ``arrays`` are read-only float arrays."""
    return [{**e, **{k: _frozen(v) for k, v in e.items() if k in arrays}} for e in entries]


@dataclass(frozen=True, eq=False)
class ReplanRecord:
    """One replan of the receding-horizon loop.

    Attributes:
        time: window start time [s].
        knot: index of the window's first knot in the executed trajectory.
        latency: wall time from prediction available to plan returned [s].
        solver_time: wall time inside the solver call [s] (0 when no solve ran).
        predict_time: wall time of the predictor call [s].
        iterations: solver iterations (-1 when no solve ran).
        status: solver status, or why no solve ran (e.g. "prediction_failed: ...").
        fallback: "none", "shifted_plan" or "decelerate".
        predictor: name of the predictor that made this window's human input.
        cost: weighted cost of each term [-] (empty when no solve ran).
        human_means: predicted means used, (N+1, J, 3) [m] (size 0 when the prediction failed).
        plan_q: the window's emitted plan, (N+1, nq) [rad].
        human_covs: predicted covariances used, (N+1, J, 3, 3) [m^2] (size 0 when none).
        others: the forecasts used of the other people (not the designated one), each ``{"id": str, "means":
            (N+1, J, 3) [m], "covs": (N+1, J, 3, 3) [m^2] (size 0 when none)}``; empty for one person.

    The arrays (those of ``others`` too) are stored as read-only float arrays, whatever sequence is passed; two
    records are equal when their JSON is.
    """

    time: float
    knot: int
    latency: float
    solver_time: float
    predict_time: float
    iterations: int
    status: str
    fallback: str
    predictor: str
    cost: dict[str, float]
    human_means: np.ndarray
    plan_q: np.ndarray
    human_covs: np.ndarray = field(default_factory=lambda: _frozen([]))
    others: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        for name in ("human_means", "plan_q", "human_covs"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        object.__setattr__(self, "others", _frozen_entries(self.others, ("means", "covs")))

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and _plain(asdict(self)) == _plain(asdict(other))

    __hash__ = None  # type: ignore[assignment]  # mutable dicts inside (cost)


@dataclass(frozen=True, eq=False)
class RunResult:
    """A whole run: the executed knots, the replans and the settings.

    Attributes:
        scenario: scenario name.
        robot: robot name.
        joint_names: planned joints.
        human_joints: names of the human joints in ``human_means``/``human_truth``.
        times: executed knot times (K,) [s].
        q: executed joint positions (K, nq) [rad].
        u: executed joint velocities (K-1, nq) [rad/s].
        ee: EE positions at the knots (K, 3) [m].
        points: distance-point positions at the knots (K, m, 3) [m].
        replans: the replans, in order.
        settings: the settings used (plain JSON values).
        task: start, target, goal set, object (plain JSON values).
        human_truth: ground-truth human motion {"times": (T,), "joints": (T, 11, 3)} when known.
        metrics: the run's metrics (plain JSON values), complete when the result is made.
        robot_config: how to load the robot again: a known robot name or the absolute path of its TOML file.
        data_dir: the data folder the robot's URDF was read from (absolute), or None.
        monitor: the control-rate trace of the safety filter, one entry per instant: times [s], q [rad], sdot,
            state ("normal"/"slowed"/"stopped"), separation and protective_distance (S, S_p of the binding pair)
            [m]; the last instant repeats the last step's values; None for results that predate it.
        others: the ground truth of every person besides the designated one (``human_truth``), each ``{"id": str,
            "joints": (T, 11, 3) [m]}`` at the times ``human_truth["times"]``; empty for one person.
        people: the ids of every person, the designated one first, then those of ``others`` in order; empty for a
            result of one unnamed person.

    ``times``, ``q``, ``u``, ``ee``, ``points`` and the arrays of ``human_truth`` and ``others`` are stored as
    read-only float arrays (``u`` of a one-knot run has shape (0, nq)); ``settings``, ``task``, ``metrics`` and
    ``monitor`` hold plain JSON values. Two results are equal when their JSON is.
    """

    scenario: str
    robot: str
    joint_names: list[str]
    human_joints: list[str]
    times: np.ndarray
    q: np.ndarray
    u: np.ndarray
    ee: np.ndarray
    points: np.ndarray
    replans: list[ReplanRecord]
    settings: dict[str, Any]
    task: dict[str, Any]
    human_truth: dict[str, Any] | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    robot_config: str | None = None
    data_dir: str | None = None
    monitor: dict[str, Any] | None = None
    others: list[dict[str, Any]] = field(default_factory=list)
    people: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        for name in ("times", "q", "ee", "points"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        object.__setattr__(self, "u", _frozen(self.u, (0, len(self.joint_names))))
        if self.human_truth is not None:
            arrays = {k: _frozen(v) for k, v in self.human_truth.items() if k in ("times", "joints")}
            object.__setattr__(self, "human_truth", {**self.human_truth, **arrays})
        object.__setattr__(self, "others", _frozen_entries(self.others, ("joints",)))

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]  # mutable dicts inside (settings, task, metrics)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with the schema version; a cost term that is not finite (an overflow) is left out."""
        data = _plain(asdict(self))
        for record in data["replans"]:
            record["cost"] = {term: value for term, value in record["cost"].items() if value is not None}
        return {"schema": SCHEMA, **data}

    def save(self, path: Path) -> None:
        """Write the JSON atomically (temporary file, then rename); non-finite numbers are written as null.

        Raises:
            DataFileError: the file cannot be written (see :func:`casadi_hri.storage.atomic_write`).
        """
        atomic_write(Path(path), json.dumps(self.to_dict(), allow_nan=False))

    @property
    def latencies(self) -> np.ndarray:
        """Per-replan latencies [s]."""
        return np.array([r.latency for r in self.replans])


def _plain(value: Any) -> Any:
    """Convert NumPy arrays and scalars into plain lists and floats; a non-finite float becomes None (JSON null)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating | float):
        return finite_or_none(value)
    return value


_OPTIONAL = ("human_truth", "metrics", "robot_config", "data_dir", "monitor", "others", "people")
_REQUIRED = {f for f in RunResult.__dataclass_fields__ if f not in _OPTIONAL}
_RECORD_FIELDS = {name: f.type for name, f in ReplanRecord.__dataclass_fields__.items()}
_RECORD_REQUIRED = set(_RECORD_FIELDS) - {"human_covs", "others"}
# Kinds of the record fields.
_RECORD_KINDS = {"float": (int, float), "int": (int,), "str": (str,), "dict[str, float]": (dict,)}
_PERSON_FIELDS = {"others": ("id", "joints"), "forecast": ("id", "means", "covs")}  # the keys of a person entry
_SETTINGS_NUMBERS = {"dt": ("MIN_DT", "MAX_DT"), "horizon": ("MIN_HORIZON", "MAX_HORIZON")}


class _Malformed(DataFileError):
    """A field of a result file that is not what the schema says (load_result adds the file name)."""


def _numbers(value: Any, what: str, shape: tuple[int | None, ...], *, finite: bool = True) -> np.ndarray:
    """``value`` (nested lists of numbers) as a float array of ``shape`` (None: any size), or _Malformed."""
    if not isinstance(value, list):
        raise _Malformed(f"{what!r} must be a list of numbers, got {type(value).__name__}")
    try:
        array = np.asarray(value)
    except (ValueError, TypeError, RecursionError):
        raise _Malformed(f"{what!r} is not a rectangular array of numbers") from None
    if array.size and array.dtype.kind not in "iuf":
        raise _Malformed(f"{what!r} must hold only numbers, got {array.dtype.kind!r} values")
    array = array.astype(float)
    if array.ndim != len(shape) or any(n is not None and n != m for n, m in zip(shape, array.shape, strict=False)):
        expected = "(" + ", ".join("*" if n is None else str(n) for n in shape) + ")"
        raise _Malformed(f"{what!r} has shape {array.shape}; expected {expected}")
    if finite and not np.all(np.isfinite(array)):
        raise _Malformed(f"{what!r} contains a non-finite number")
    return array


def _times(value: Any, what: str, limit: str, max_span: float = math.inf) -> np.ndarray:
    """Strictly increasing finite times [s] within +-MAX_RESULT_TIME, at most ``limit`` of them, spanning at most
    ``max_span`` [s]."""
    times = _numbers(value, what, (None,))
    check_at_most(len(times), limit, f"the length of {what!r}", _Malformed)
    if len(times) and (np.any(np.diff(times) <= 0) or np.max(np.abs(times)) > MAX_RESULT_TIME):
        raise _Malformed(f"{what!r} must increase strictly and stay within +-{MAX_RESULT_TIME:g} s")
    if len(times) and times[-1] - times[0] > max_span:
        raise _Malformed(f"{what!r} spans {times[-1] - times[0]:g} s, beyond the {max_span:g} s a run can last")
    return times


def _kind(value: Any, kinds: tuple[type, ...], what: str) -> None:
    if not isinstance(value, kinds) or isinstance(value, bool):
        names = " or ".join("null" if k is type(None) else k.__name__ for k in kinds)
        raise _Malformed(f"{what!r} must be {names}, got {type(value).__name__}")


def _person_id(value: Any, what: str) -> str:
    """A person's id: a non-empty string of at most MAX_PERSON_ID_CHARS printable characters, or _Malformed."""
    _kind(value, (str,), what)
    if not value or not value.isprintable():
        raise _Malformed(f"{what!r} must be a non-empty id of printable characters")
    check_at_most(len(value), "MAX_PERSON_ID_CHARS", f"the length of {what!r}", _Malformed)
    return value


def _entries(value: Any, where: str, kind: str) -> list[str]:
    """The ids of the person entries at ``where`` (a list of mappings with exactly the keys _PERSON_FIELDS[kind],
    distinct ids, at most MAX_PEOPLE - 1 of them: the designated person is not among them), or _Malformed."""
    if not isinstance(value, list):
        raise _Malformed(f"{where!r} must be a list of people, got {type(value).__name__}")
    check_at_most(len(value) + 1, "MAX_PEOPLE", f"the people of {where!r} with the designated one", _Malformed)
    for i, entry in enumerate(value):
        _kind(entry, (dict,), f"{where}[{i}]")
        keys = _PERSON_FIELDS[kind]
        if set(entry) != set(keys):
            raise _Malformed(f"{where}[{i}] has the fields {sorted(map(str, entry))[:8]}; expected {list(keys)}")
        _person_id(entry["id"], f"{where}[{i}].id")
    ids = [e["id"] for e in value]
    if len(set(ids)) != len(ids):
        raise _Malformed(f"{where!r} names a person twice: {ids}")
    return ids


def _check_people(data: dict, truth_times: np.ndarray | None) -> list[str]:
    """``people`` and ``others`` (both optional, default empty): returns the ids of the other people."""
    people = data.get("people", [])
    if not isinstance(people, list):
        raise _Malformed(f"'people' must be a list of ids, got {type(people).__name__}")
    check_at_most(len(people), "MAX_PEOPLE", "the number of 'people'", _Malformed)
    for i, person in enumerate(people):
        _person_id(person, f"people[{i}]")
    ids = _entries(data.get("others", []), "others", "others")
    if (people or ids) and people[1:] != ids:
        raise _Malformed(f"'people' is {people}; expected the designated person's id, then the ids of 'others' {ids}")
    if len(set(people)) != len(people):
        raise _Malformed(f"'people' names a person twice: {people}")
    if ids and truth_times is None:
        raise _Malformed("'others' needs 'human_truth': their joints are at its times")
    for i, entry in enumerate(data.get("others", [])):
        _numbers(entry["joints"], f"others[{i}].joints", (len(truth_times), N_JOINTS, 3))
    return ids


def _check_forecasts(others: Any, where: str, joints: int, people: list[str]) -> None:
    """A replan's forecasts of the other people: each of a person of ``people``, means (n, joints, 3), covs
    (n, joints, 3, 3) or empty."""
    _entries(others, where, "forecast")
    for i, entry in enumerate(others):
        if entry["id"] not in people:
            raise _Malformed(f"{where}[{i}].id {entry['id']!r} is not a person of 'others' {people}")
        means = _numbers(entry["means"], f"{where}[{i}].means", (None, joints, 3))
        if entry["covs"] != []:
            _numbers(entry["covs"], f"{where}[{i}].covs", (len(means), joints, 3, 3))


def _check_record(record: Any, index: int, knots: int, nq: int, joints: int, people: list[str]) -> ReplanRecord:
    """A replan record of a run of ``knots`` knots, ``nq`` joints, ``joints`` human joints and the other people
    ``people``."""
    where = f"replans[{index}]"
    _kind(record, (dict,), where)
    missing, unknown = sorted(_RECORD_REQUIRED - set(record)), sorted(set(record) - set(_RECORD_FIELDS))
    if missing or unknown:
        raise _Malformed(f"{where} has missing field(s) {missing} and unknown field(s) {unknown}")
    for name, kind in _RECORD_FIELDS.items():
        if kind in _RECORD_KINDS and name in record:
            _kind(record[name], _RECORD_KINDS[kind], f"{where}.{name}")
    if not 0 <= record["knot"] < knots:
        raise _Malformed(f"{where}.knot = {record['knot']} is not a knot of the run (0..{knots - 1})")
    if not all(isinstance(k, str) and isinstance(v, int | float) for k, v in record["cost"].items()):
        raise _Malformed(f"{where}.cost must map term names to numbers")
    _numbers(record["plan_q"], f"{where}.plan_q", (None, nq))
    for name, dims in (("human_means", 3), ("human_covs", 4)):
        if record.get(name, []) != []:  # empty when the prediction failed
            _numbers(record[name], f"{where}.{name}", (None,) * dims)
    _check_forecasts(record.get("others", []), f"{where}.others", joints, people)
    return ReplanRecord(**record)


def _check_mapping(value: Any, what: str) -> dict:
    _kind(value, (dict,), what)
    return value


def _check_monitor(monitor: dict, nq: int) -> None:
    """The monitor trace: strictly increasing times and, per instant, q (nq,) and the other fields (one entry)."""
    times = _times(monitor["times"], "monitor.times", "MAX_MONITOR_INSTANTS")
    _numbers(monitor["q"], "monitor.q", (len(times), nq))
    for name in ("sdot", "state", "separation", "protective_distance"):
        if name in monitor and len(monitor[name]) != len(times):
            raise _Malformed(f"'monitor.{name}' has {len(monitor[name])} entries; expected one per time ({len(times)})")


def _check(data: dict) -> RunResult:
    """The RunResult of a parsed result file whose every field has the schema's type and a size within the limits."""
    for name in ("scenario", "robot"):
        _kind(data[name], (str,), name)
    for name in ("robot_config", "data_dir"):  # replay reloads the robot from them
        _kind(data.get(name), (str, type(None)), name)
    for name in ("joint_names", "human_joints"):
        if not isinstance(data[name], list) or not all(isinstance(n, str) for n in data[name]):
            raise _Malformed(f"{name!r} must be a list of strings")
    nq = len(data["joint_names"])
    times = _times(data["times"], "times", "MAX_RUN_KNOTS", MAX_RUN_TIME + MAX_HORIZON * MAX_DT)  # + the last window
    knots = len(times)
    if knots == 0 or nq == 0:
        raise _Malformed("'times' and 'joint_names' must not be empty")
    arrays = {
        "times": times,
        "q": _numbers(data["q"], "q", (knots, nq)),
        "u": _numbers(data["u"], "u", (knots - 1, nq)) if knots > 1 or data["u"] else data["u"],
        "ee": _numbers(data["ee"], "ee", (knots, 3)),
        "points": _numbers(data["points"], "points", (knots, None, 3)),
    }
    truth, truth_times = data.get("human_truth"), None
    if truth is not None:
        _check_mapping(truth, "human_truth")
        truth_times = _times(truth.get("times"), "human_truth.times", "MAX_RECORDING_ROWS")
        _numbers(truth.get("joints"), "human_truth.joints", (len(truth_times), N_JOINTS, 3))
    others = _check_people(data, truth_times)
    if not isinstance(data["replans"], list):
        raise _Malformed("'replans' must be a list of records")
    check_at_most(len(data["replans"]), "MAX_WINDOWS", "the number of replans", _Malformed)
    joints = len(data["human_joints"])
    replans = [_check_record(r, i, knots, nq, joints, others) for i, r in enumerate(data["replans"])]
    settings, task = _check_mapping(data["settings"], "settings"), _check_mapping(data["task"], "task")
    problem = _check_mapping(settings.get("problem", {}), "settings.problem")
    for name, (low, high) in _SETTINGS_NUMBERS.items():
        if name in problem:
            _kind(problem[name], (int, float) if name == "dt" else (int,), f"settings.problem.{name}")
            check_at_least(problem[name], low, f"settings.problem.{name}", _Malformed)
            check_at_most(problem[name], high, f"settings.problem.{name}", _Malformed)
    for name, shape in (("start", (nq,)), ("target", (nq,)), ("goal_pos", (3,)), ("goal_rot", (3, 3))):
        _numbers(task.get(name), f"task.{name}", shape)
    for name in ("legible_goal", "object"):
        _numbers(task.get(name), f"task.{name}", (3,))
    if task.get("other_goals"):
        _numbers(task["other_goals"], "task.other_goals", (None, 3))
    _kind(task.get("task_knots"), (int,), "task.task_knots")
    check_at_least(task["task_knots"], "MIN_TASK_KNOTS", "task.task_knots", _Malformed)
    check_at_most(task["task_knots"], "MAX_TASK_KNOTS", "task.task_knots", _Malformed)
    _check_mapping(data.get("metrics", {}), "metrics")
    if data.get("monitor") is not None:
        _check_monitor(data["monitor"], nq)
    fields = {k: data[k] for k in RunResult.__dataclass_fields__ if k in data}
    return RunResult(**{**fields, **arrays, "replans": replans})


def load_result(path: Path) -> RunResult:
    """Read a result JSON, checking the schema version, every field's type and shape, and the size limits.

    Raises:
        DataFileError: missing or special file, too large, invalid or too deeply nested JSON, another schema
            version, a missing field, a field of the wrong type or shape, non-finite numbers in the trajectories,
            times that do not increase, sizes beyond the limits of :mod:`casadi_hri.limits`.
    """
    path = Path(path)
    text = read_limited(path, "MAX_RESULT_BYTES", "result file")
    try:
        data = json.loads(text, parse_int=_json_int, parse_float=_json_float, parse_constant=_json_constant)
    except (ValueError, UnicodeDecodeError) as e:  # JSONDecodeError, or a number refused above
        raise DataFileError(f"{path}: not a valid JSON result file ({str(e)[:200]})") from None
    except RecursionError:
        raise DataFileError(f"{path}: not a valid JSON result file (nested too deeply)") from None
    if not isinstance(data, dict) or "schema" not in data:
        raise DataFileError(f"{path}: no 'schema' field; expected a casadi_hri result of schema {SCHEMA!r}")
    if data["schema"] != SCHEMA:
        raise DataFileError(f"{path}: result schema {str(data['schema'])[:80]!r} is not supported; expected {SCHEMA!r}")
    missing = sorted(_REQUIRED - set(data))
    if missing:
        raise DataFileError(f"{path}: result is missing field(s) {missing}")
    error = next(iter(_schema_validator().iter_errors(data)), None)
    if error is not None:
        where = "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in error.instance_path).lstrip(".")
        raise DataFileError(
            f"{path}: does not match result.schema.json at {where or 'the top level'}: {error.message[:200]}"
        )
    try:
        return _check(data)
    except _Malformed as e:
        raise DataFileError(f"{path}: malformed result: {e}") from None


def _json_int(text: str) -> int:
    """An integer of a result file: at most MAX_JSON_INT_DIGITS digits (Python refuses 4,300 with a ValueError)."""
    digits = len(text.lstrip("-"))
    if digits > MAX_JSON_INT_DIGITS:
        raise ValueError(f"an integer of {digits} digits; the limit is MAX_JSON_INT_DIGITS = {MAX_JSON_INT_DIGITS}")
    return int(text)


def _json_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):  # 1e999: the writer never makes one (non-finite numbers are written as null)
        raise ValueError(f"number {text[:40]} is beyond the range of a float")
    return value


def _json_constant(text: str) -> float:
    raise ValueError(f"{text} is not JSON (the writer writes a non-finite number as null)")


@cache
def _schema_validator() -> Any:
    """The validator of casadi_hri/result.schema.json (draft 2020-12; jsonschema-rs: milliseconds per result)."""
    import jsonschema_rs

    schema = json.loads(files("casadi_hri").joinpath("result.schema.json").read_text())
    return jsonschema_rs.validator_for(schema)


def finite_or_none(x: float) -> float | None:
    """A float for JSON, or None when it is not finite."""
    return float(x) if math.isfinite(x) else None
