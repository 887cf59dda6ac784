"""Property-based tests (hypothesis) with explicit, small example counts for the CI budget.

- Every reader, given random or mutated files, returns valid data or raises a CasadiHriError, nothing else.
- ``enforce_limits`` turns any controls (NaN, Inf, huge) into a plan within the position and velocity limits.
- For random starts, targets, weights (0 and 1e4 included) and random human forecasts, every knot that the
  receding-horizon loop emits on a small problem (Panda, N = 3, 2 windows, interpreted) is within the limits and
  finite.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.exceptions import CasadiHriError
from casadi_hri.human.model import UOLA_SKELETON
from casadi_hri.human.motion import (
    ARM_JOINT_NAMES,
    JOINT_NAMES,
    HumanMotion,
    StoredPrediction,
    read_fmt_prediction,
    read_uola_prediction,
    read_uola_recording,
    write_fmt_prediction,
    write_uola_prediction,
    write_uola_recording,
)
from casadi_hri.planner.planner import Planner
from casadi_hri.planner.task import PlannerSettings, Task
from casadi_hri.safety.limits import enforce_limits, invariant_violations
from casadi_hri.sim.loop import HumanSource, RecedingHorizon
from casadi_hri.sim.result import ReplanRecord, RunResult, load_result
from casadi_hri.sim.settings import SimSettings

READER_EXAMPLES = 60
LOOP_EXAMPLES = 20
ROWS = 3  # rows of the small valid files that the mutations start from
# No example database: the tests write nothing into the work tree.
COMMON = {"deadline": None, "database": None, "suppress_health_check": [HealthCheck.function_scoped_fixture]}


# --- readers --------------------------------------------------------------------------------------------------
def _valid_prediction(rows: int = ROWS) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    means = rng.uniform(-1.0, 2.0, (rows, len(JOINT_NAMES), 3))
    a = rng.normal(0.0, 0.05, (rows, len(JOINT_NAMES), 3, 3))
    return means, a @ np.swapaxes(a, -1, -2) + 1e-3 * np.eye(3)


def _arm(array: np.ndarray) -> np.ndarray:
    return array[:, : len(ARM_JOINT_NAMES)]


def _write_valid(kind: str, folder: Path) -> tuple[Path, ...]:
    """Small valid files of a reader, written by the matching writer."""
    means, covs = _valid_prediction()
    if kind == "fmt":
        paths = (folder / "m.csv", folder / "v.csv")
        write_fmt_prediction(StoredPrediction(np.arange(ROWS) * 0.25, means, covs), *paths)
    elif kind == "uola_recording":
        paths = (folder / "traj.csv",)
        write_uola_recording(paths[0], _arm(means))
    else:
        paths = (folder / "pred.csv", folder / "predvar.csv")
        write_uola_prediction(*paths, _arm(means), _arm(covs))
    return paths


def _read(kind: str, paths: tuple[Path, ...]) -> None:
    """Read with the reader of ``kind`` and check that what comes back is valid."""
    if kind == "fmt":
        prediction = read_fmt_prediction(*paths)
        means, covs = prediction.means, prediction.covs
    elif kind == "uola_recording":
        means, covs = read_uola_recording(paths[0]), np.eye(3)[None, None]
    else:
        means, covs = read_uola_prediction(*paths)
    assert np.all(np.isfinite(means)) and np.all(np.isfinite(covs))
    assert means.ndim == 3 and means.shape[2] == 3
    assert np.all(np.linalg.eigvalsh(0.5 * (covs + np.swapaxes(covs, -1, -2))) > 0)


# A mutation: (position as a fraction of the file, action, text): delete, insert or replace a character, truncate.
MUTATION = st.tuples(
    st.floats(0.0, 1.0),
    st.sampled_from(["delete", "insert", "replace", "truncate"]),
    st.sampled_from(list("0123456789.,-+eE\n ") + ["nan", "inf", ",,", "1e999", "\t", "é", "\x00"]),
)


def _mutate(text: str, mutations: list[tuple[float, str, str]]) -> str:
    for fraction, action, piece in mutations:
        i = int(fraction * len(text))
        if action == "delete":
            text = text[:i] + text[i + 1 :]
        elif action == "insert":
            text = text[:i] + piece + text[i:]
        elif action == "replace":
            text = text[:i] + piece + text[i + 1 :]
        else:
            text = text[:i]
    return text


READERS = ["fmt", "uola_recording", "uola_prediction"]


@pytest.mark.parametrize("kind", READERS)
@settings(max_examples=READER_EXAMPLES, **COMMON)
@given(which=st.integers(0, 1), mutations=st.lists(MUTATION, min_size=1, max_size=6))
def test_reader_mutated_file(kind, which, mutations):
    with tempfile.TemporaryDirectory() as folder:
        paths = _write_valid(kind, Path(folder))
        target = paths[which % len(paths)]
        target.write_text(_mutate(target.read_text(), mutations))
        try:
            _read(kind, paths)
        except CasadiHriError:
            pass


@pytest.mark.parametrize("kind", READERS)
@settings(max_examples=READER_EXAMPLES, **COMMON)
@given(which=st.integers(0, 1), text=st.text(alphabet=st.sampled_from(list("0123456789.,-e\n")), max_size=400))
def test_reader_random_file(kind, which, text):
    with tempfile.TemporaryDirectory() as folder:
        paths = _write_valid(kind, Path(folder))
        paths[which % len(paths)].write_text(text)
        try:
            _read(kind, paths)
        except CasadiHriError:
            pass


@pytest.mark.parametrize("kind", READERS)
def test_reader_binary_file(kind, tmp_path):
    paths = _write_valid(kind, tmp_path)
    paths[0].write_bytes(b"\xff\xfe\x001,2,3\n")
    with pytest.raises(CasadiHriError):
        _read(kind, paths)


def test_reader_missing_file(tmp_path):
    for kind in READERS:
        paths = _write_valid(kind, tmp_path)
        paths[-1].unlink()
        with pytest.raises(CasadiHriError, match="file not found"):
            _read(kind, paths)


def _small_result() -> RunResult:
    record = ReplanRecord(
        time=0.0,
        knot=0,
        latency=0.01,
        solver_time=0.01,
        predict_time=0.0,
        iterations=3,
        status="Solve_Succeeded",
        fallback="none",
        predictor="cv",
        cost={"goal": 1.0},
        human_means=[],
        plan_q=[[0.0]],
    )
    return RunResult(
        scenario="s",
        robot="r",
        joint_names=["j"],
        human_joints=["head"],
        times=[0.0, 0.25],
        q=[[0.0], [0.1]],
        u=[[0.4]],
        ee=[[0.0, 0.0, 0.0]] * 2,
        points=[[[0.0, 0.0, 0.0]]] * 2,
        replans=[record],
        settings={},
        task={
            "start": [0.0],
            "target": [0.1],
            "legible_goal": [0.5, 0.0, 0.2],
            "other_goals": [],
            "object": [0.5, 0.0, 0.2],
            "task_knots": 20,
            "goal_pos": [0.5, 0.0, 0.2],
            "goal_rot": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        },
    )


JSON_VALUE = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=8,
)


FUZZED_FIELDS = sorted(_small_result().to_dict())


@settings(max_examples=READER_EXAMPLES, **COMMON)
@given(key=st.sampled_from(FUZZED_FIELDS), value=JSON_VALUE, drop=st.booleans())
def test_load_result_mutated_field(tmp_path, key, value, drop):
    data = _small_result().to_dict()
    if drop:
        del data[key]
    else:
        data[key] = value
    path = tmp_path / "result.json"
    path.write_text(json.dumps(data))
    try:
        result = load_result(path)
    except CasadiHriError:
        return
    assert np.all(np.isfinite(result.q))


@settings(max_examples=READER_EXAMPLES, **COMMON)
@given(mutations=st.lists(MUTATION, min_size=1, max_size=6))
def test_load_result_mutated_text(tmp_path, mutations):
    path = tmp_path / "result.json"
    path.write_text(_mutate(json.dumps(_small_result().to_dict()), mutations))
    try:
        load_result(path)
    except CasadiHriError:
        pass


@pytest.mark.parametrize("value", [5, None])
def test_load_result_joint_names_not_a_list(tmp_path, value):
    path = tmp_path / "result.json"
    path.write_text(json.dumps({**_small_result().to_dict(), "joint_names": value}))
    with pytest.raises(CasadiHriError):
        load_result(path)


def test_load_result_roundtrip(tmp_path):
    _small_result().save(tmp_path / "result.json")
    assert load_result(tmp_path / "result.json") == _small_result()


# --- the safety filter ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


CONTROL = st.one_of(
    st.floats(-1e3, 1e3), st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0]), st.floats(-3.0, 3.0)
)


@settings(max_examples=200, **COMMON)
@given(
    fractions=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7),
    controls=st.lists(CONTROL, min_size=21, max_size=21),
)
def test_enforce_limits_any_controls(robot, fractions, controls):
    x0 = np.clip(robot.lower + np.asarray(fractions) * (robot.upper - robot.lower), robot.lower, robot.upper)
    U = np.resize(np.asarray(controls), (3, robot.nq))
    dt = 0.25
    X, U_safe = enforce_limits(x0, U, robot.lower, robot.upper, robot.velocity_limit, dt)
    assert invariant_violations(X, U_safe, robot.lower, robot.upper, robot.velocity_limit, dt) == []
    np.testing.assert_array_equal(X[0], x0)


# --- the loop -------------------------------------------------------------------------------------------------
HORIZON = 3
WINDOWS = 2
N_GOALS = 2


@pytest.fixture(scope="module")
def window_solver(robot) -> WindowSolver:
    problem = Problem(robot, ProblemSpec(horizon=HORIZON, n_goals=N_GOALS, z_floor=None))
    return WindowSolver(problem, SolverOptions(max_iter=100))


class RandomForecast:
    """A fixed random forecast: means in a box in front of the robot, random SPD covariances."""

    name = "random"

    def __init__(self, seed: int, sigma: float) -> None:
        rng = np.random.default_rng(seed)
        self.means = rng.uniform((-1.0, -1.0, -0.2), (1.0, 1.0, 1.5), (len(JOINT_NAMES), 3))
        a = rng.normal(0.0, sigma, (len(JOINT_NAMES), 3, 3))
        self.covs = a @ np.swapaxes(a, -1, -2) + 1e-6 * np.eye(3)

    def predict(self, history_times, history_joints, query_times):
        k = len(query_times)
        return np.broadcast_to(self.means, (k, *self.means.shape)), np.broadcast_to(self.covs, (k, *self.covs.shape))


WEIGHT = st.one_of(st.sampled_from([0.0, 1e-3, 1.0, 1e4]), st.floats(0.0, 1e4))
TERMS = ("distance", "visibility", "legibility", "nominal", "smoothness", "goal")


@settings(max_examples=LOOP_EXAMPLES, **COMMON)
@given(
    start=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7),
    target=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7),
    weights=st.tuples(*[WEIGHT] * len(TERMS)),
    seed=st.integers(0, 2**16),
    sigma=st.sampled_from([1e-3, 0.05, 0.3]),
    task_knots=st.integers(2, 20),
)
def test_loop_stays_within_limits(window_solver, start, target, weights, seed, sigma, task_knots):
    problem = window_solver.problem
    robot = problem.robot

    def within(fractions: list[float]) -> np.ndarray:
        return np.clip(robot.lower + np.asarray(fractions) * (robot.upper - robot.lower), robot.lower, robot.upper)

    rng = np.random.default_rng(seed)
    task = Task(
        start=within(start),
        target=within(target),
        legible_goal=rng.uniform(-0.8, 0.8, 3),
        other_goals=rng.uniform(-0.8, 0.8, (N_GOALS - 1, 3)),
        object=rng.uniform(-0.8, 0.8, 3),
        task_knots=task_knots,
    )
    still = HumanMotion(times=np.array([0.0]), joints=np.zeros((1, len(JOINT_NAMES), 3)))
    human = HumanSource(truth=still, predictor=RandomForecast(seed, sigma))
    weighted = dict(zip(TERMS, weights, strict=True))
    settings = PlannerSettings(replan_every=2, terminal_phase=False)
    planner = Planner(robot, UOLA_SKELETON, problem.spec, task, weighted, settings, window_solver)
    result = RecedingHorizon(planner, human, SimSettings(windows=WINDOWS)).run()
    dt = problem.spec.dt
    limits = (robot.lower, robot.upper, robot.velocity_limit, dt)
    assert invariant_violations(result.q, result.u, *limits) == []
    for record in result.replans:
        plan = record.plan_q
        assert invariant_violations(plan, np.diff(plan, axis=0) / dt, *limits) == []
    assert len(result.replans) == WINDOWS
    assert np.all(np.isfinite(result.ee)) and np.all(np.isfinite(result.points))


def test_run_result_holds_read_only_arrays_and_writes_plain_json():
    truth = {"times": [0.0, 0.25], "joints": [[[0.0] * 3] * 11] * 2}
    result = replace(_small_result(), human_truth=truth)
    for name in ("times", "q", "u", "ee", "points"):
        array = getattr(result, name)
        assert isinstance(array, np.ndarray) and array.dtype == float and not array.flags.writeable, name
    assert isinstance(result.human_truth["joints"], np.ndarray) and not result.replans[0].plan_q.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        result.q[0, 0] = 1.0
    data = result.to_dict()
    assert type(data["q"]) is list and type(data["q"][0][0]) is float and data["replans"][0]["human_means"] == []
    assert json.loads(json.dumps(data)) == data
