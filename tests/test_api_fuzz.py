"""A property test over the public API (issue 28, item 7): HumanModel, Forecast, Task, ProblemSpec, a Planner built
from its parts, Planner.step, set_weights and set_task, given random types, shapes and values, raise only casadi_hri's
own errors (CasadiHriError subclasses), warn nothing, and return within a stated bound (:data:`BOUND_S`).

Each example starts from valid arguments and replaces a few of them with values of any type, shape or magnitude, so
that both the checks and the code behind them are reached. One interpreted window solver (Panda, N = 2, the four-point
arm model) is built for the module and every Planner shares it. The examples add up to 2,900 (:data:`EXAMPLES`);
hypothesis runs derandomized, so CI sees the same ones each time.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from casadi_hri import (
    ARM4,
    UOLA_SKELETON,
    Forecast,
    HumanModel,
    Planner,
    PlannerSettings,
    ProblemSpec,
    Task,
    load_robot,
)
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import WindowSolver
from casadi_hri.exceptions import CasadiHriError

# [s] per call. On an idle machine a constructor takes < 1 ms, a Planner on a built solver ~10 ms and a step ~20 ms;
# the bounds leave room for a loaded CI runner, and a step's bound is the solver's wall-clock budget with margin.
BOUND_S = {"constructor": 1.0, "planner": 3.0, "step": 5.0}
EXAMPLES = {
    "human_model": 500,
    "forecast": 500,
    "task": 500,
    "planner": 200,
    "set_task": 300,
    "problem_spec": 300,
    "step": 300,
    "set_weights": 300,
}
START = np.array([0.3412, 0.3242, 0.4986, -1.7535, -0.1711, 2.0346, 1.6803])
TARGET = np.array([-0.3414, 0.3241, -0.4985, -1.7535, 0.1711, 2.0346, -0.1094])
ARM = np.array([[0.25, 1.0, 0.5], [0.3, 0.8, 0.35], [0.4, 0.6, 0.25], [0.45, 0.5, 0.22]])  # shoulder .. palm [m]
WEIGHTS = {"distance": 1.5, "nominal": 20.0, "smoothness": 0.1, "goal": 5.0}
SPEC = ProblemSpec(horizon=2, human_joints=ARM4.points, head=None, n_goals=1, terms=tuple(WEIGHTS), z_floor=None)


def fuzz(examples: int) -> Any:
    """Hypothesis settings: ``examples`` derandomized examples, no deadline (:func:`call` times each call itself)."""
    return settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


def call(kind: str, function: Any, *args: Any, **kwargs: Any) -> Any:
    """``function(*args, **kwargs)`` with warnings as errors: its result, or None after a CasadiHriError. Any other
    exception fails the example, and so does a call longer than ``BOUND_S[kind]``."""
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            result = function(*args, **kwargs)
        except CasadiHriError:
            result = None
    elapsed = time.perf_counter() - start
    assert elapsed <= BOUND_S[kind], f"{getattr(function, '__name__', function)} took {elapsed:.2f} s"
    return result


# --- values of any type, shape and magnitude ------------------------------------------------------------------------

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
HUGE = st.sampled_from([1e160, -1e160, 1e308, -1e308, 5e-324, 1e16])
JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    ANY_FLOAT,
    HUGE,
    st.text(max_size=4),
    st.binary(max_size=4),
    st.complex_numbers(max_magnitude=1e3),
    st.builds(object),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    st.lists(st.one_of(st.none(), st.text(max_size=2), ANY_FLOAT), max_size=3),
)
ANY_SHAPE = hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=3)


def arrays(shape: tuple[int, ...], sane: st.SearchStrategy[float]) -> st.SearchStrategy[Any]:
    """Arrays of ``shape`` with ``sane`` entries, any doubles or a huge one, arrays of another shape, lists, junk."""
    with_huge = hnp.arrays(np.float64, shape, elements=sane).flatmap(
        lambda a: st.tuples(st.just(a), st.integers(0, max(a.size - 1, 0)), HUGE).map(_put)
    )
    return st.one_of(
        hnp.arrays(np.float64, shape, elements=sane),
        hnp.arrays(np.float64, shape, elements=ANY_FLOAT),
        with_huge,
        hnp.arrays(np.float64, ANY_SHAPE, elements=ANY_FLOAT),
        hnp.arrays(st.sampled_from([np.int64, np.bool_, np.complex128, np.float32]), shape),
        st.lists(JUNK, max_size=4),
        JUNK,
    )


def _put(drawn: tuple[np.ndarray, int, float]) -> np.ndarray:
    array, index, value = drawn
    if array.size:
        array.flat[index] = value
    return array


class Arguments(dict):
    """Keyword arguments drawn for a constructor (a dict of junk is not one)."""


@st.composite
def mutated(draw: st.DrawFn, valid: dict[str, Any], others: dict[str, st.SearchStrategy[Any]]) -> Arguments:
    """``valid`` with up to three of its entries replaced by draws from ``others``."""
    names = draw(st.lists(st.sampled_from(sorted(others)), max_size=3, unique=True))
    return Arguments({**valid, **{name: draw(others[name]) for name in names}})


# --- the module's robot and solver -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


@pytest.fixture(scope="module")
def solver(robot):
    return WindowSolver(Problem(robot, SPEC))


@pytest.fixture(scope="module")
def planner(robot, solver):
    return Planner(robot, ARM4, SPEC, Task.between(robot, START, TARGET), WEIGHTS, solver=solver)


# --- HumanModel ------------------------------------------------------------------------------------------------------

POINT_NAMES = st.lists(st.text(max_size=3), max_size=6).map(tuple)
MANY_POINTS = st.integers(0, 3000).map(lambda n: tuple(f"p{i}" for i in range(n)))
SEGMENT = st.tuples(
    st.one_of(st.sampled_from(["a", "b", "c"]), JUNK),
    st.one_of(st.sampled_from(["a", "b", "c"]), JUNK),
    st.one_of(st.integers(-2, 3000), JUNK),
    st.one_of(st.floats(0.0, 0.5), JUNK),
)
HUMAN = mutated(
    {"name": "h", "points": ("a", "b", "c"), "radii": (0.1, 0.1, 0.2), "segments": (("a", "b", 3, 0.1),), "head": "c"},
    {
        "name": st.one_of(st.text(max_size=4), JUNK),
        "points": st.one_of(POINT_NAMES, MANY_POINTS, st.lists(JUNK, max_size=3), JUNK),
        "radii": arrays((3,), st.floats(0.0, 0.5)),
        "segments": st.one_of(st.lists(st.one_of(SEGMENT, JUNK), max_size=3), JUNK),
        "head": st.one_of(st.none(), st.sampled_from(["a", "b", "c", "d"]), JUNK),
    },
)


@fuzz(EXAMPLES["human_model"])
@given(arguments=HUMAN)
def test_human_model(arguments):
    model = call("constructor", HumanModel, **arguments)
    if model is not None:
        centres, radii = call("constructor", model.spheres, np.zeros((2, model.size, 3)))
        assert centres.shape[-2] == radii.size


# --- Forecast --------------------------------------------------------------------------------------------------------


@st.composite
def forecasts(draw: st.DrawFn, points: int | None = None) -> Arguments:
    """Forecast arguments: K rows of J points (J = ``points`` if given), a few of them replaced."""
    K, J = draw(st.integers(0, 4)), points if points is not None else draw(st.integers(0, 3))
    t0 = draw(st.one_of(st.floats(-10.0, 10.0), st.sampled_from([1.7e9, 1e11])))
    times = t0 + 0.25 * np.arange(K)
    means = np.tile(ARM[:1] if J else np.zeros((0, 3)), (K, J if J else 1, 1))[:, :J]
    covs = np.tile(0.01 * np.eye(3), (K, J, 1, 1))
    others = {
        "times": arrays((K,), st.floats(-10.0, 10.0)),
        "means": arrays((K, J, 3), st.floats(-2.0, 2.0)),
        "covs": arrays((K, J, 3, 3), st.floats(-0.1, 0.1)),
    }
    return draw(mutated({"times": times, "means": means, "covs": covs}, others))


@fuzz(EXAMPLES["forecast"])
@given(arguments=forecasts(), at=arrays((3,), st.floats(-20.0, 20.0)))
def test_forecast(arguments, at):
    forecast = call("constructor", Forecast, **arguments)
    if forecast is not None and isinstance(at, np.ndarray) and at.ndim == 1 and np.isfinite(at).all():
        means, covs = call("constructor", forecast.at, at)  # the planner passes finite knot times
        assert means.shape == (at.size, *forecast.means.shape[1:]) and covs.shape[0] == at.size


# --- Task ------------------------------------------------------------------------------------------------------------

TASK = mutated(
    {
        "start": START,
        "target": TARGET,
        "legible_goal": np.array([0.5, 0.0, 0.3]),
        "other_goals": np.zeros((0, 3)),
        "object": np.array([0.5, 0.0, 0.3]),
        "task_knots": 20,
    },
    {
        "start": arrays((7,), st.floats(-3.0, 3.0)),
        "target": arrays((7,), st.floats(-3.0, 3.0)),
        "legible_goal": arrays((3,), st.floats(-2.0, 2.0)),
        "other_goals": st.one_of(arrays((2, 3), st.floats(-2.0, 2.0)), arrays((3,), st.floats(-2.0, 2.0))),
        "object": arrays((3,), st.floats(-2.0, 2.0)),
        "task_knots": st.one_of(st.integers(-5, 10**6), JUNK),
    },
)


@fuzz(EXAMPLES["task"])
@given(arguments=TASK, knots=st.lists(st.integers(0, 50), max_size=4))
def test_task(arguments, knots):
    task = call("constructor", Task, **arguments)
    if task is not None:
        assert call("constructor", task.nominal_at, np.array(knots, dtype=int)).shape == (len(knots), task.start.size)


# --- Planner: its parts, set_task ------------------------------------------------------------------------------------


def _maybe(build: Any, arguments: dict[str, Any], fallback: Any) -> Any:
    """``build(**arguments)``, or ``fallback`` when that raises a CasadiHriError (other errors fail the example)."""
    built = call("constructor", build, **arguments)
    return fallback if built is None else built


PARTS = st.fixed_dictionaries(
    {
        "robot": st.one_of(st.none(), st.just("robot"), JUNK),
        "human": st.one_of(st.sampled_from([ARM4, UOLA_SKELETON]), HUMAN, JUNK),
        "spec": st.one_of(
            st.sampled_from([SPEC, ProblemSpec(horizon=3, human_joints=ARM4.points, head=None, terms=("goal",))]), JUNK
        ),
        "task": st.one_of(TASK, JUNK),
        "weights": st.one_of(
            st.dictionaries(st.sampled_from([*WEIGHTS, "legibility", "speed"]), st.floats(0.0, 100.0), max_size=5),
            JUNK,
        ),
        "settings": st.one_of(st.none(), st.just(PlannerSettings()), JUNK),
    }
)


@fuzz(EXAMPLES["planner"])
@given(parts=PARTS, keep=st.sets(st.sampled_from(["robot", "human", "spec", "task", "weights", "settings"])))
def test_planner_from_its_parts(robot, solver, parts, keep):
    valid = {
        "robot": robot,
        "human": ARM4,
        "spec": SPEC,
        "task": Task.between(robot, START, TARGET),
        "weights": WEIGHTS,
        "settings": None,
    }
    drawn = dict(parts)
    if isinstance(drawn["human"], Arguments):
        drawn["human"] = _maybe(HumanModel, drawn["human"], ARM4)
    if isinstance(drawn["task"], Arguments):
        drawn["task"] = _maybe(Task, drawn["task"], valid["task"])
    arguments = {name: valid[name] if name in keep else drawn[name] for name in valid}
    built = call("planner", Planner, **arguments, solver=solver)
    assert built is None or built.task is arguments["task"]


@fuzz(EXAMPLES["set_task"])
@given(task=st.one_of(TASK, TASK, JUNK))
def test_set_task(planner, task):
    if isinstance(task, Arguments):
        task = _maybe(Task, task, None)
    before = planner.task
    call("constructor", planner.set_task, task)
    assert planner.task is task or planner.task is before  # a refused task leaves the planner as it was


# --- what waits on the other helpers' work ---------------------------------------------------------------------------

SPEC_FIELDS = {
    "horizon": st.one_of(st.integers(-5, 200), JUNK),
    "dt": st.one_of(st.floats(-1.0, 2.0), JUNK),
    "human_joints": st.one_of(st.lists(st.sampled_from([*ARM4.points, "head", ""]), max_size=5).map(tuple), JUNK),
    "n_goals": st.one_of(st.integers(-2, 30), JUNK),
    "terms": st.one_of(st.lists(st.sampled_from([*WEIGHTS, "visibility", "legibility", "x"]), max_size=5), JUNK),
    "z_floor": st.one_of(st.none(), st.floats(-2.0, 1e7), JUNK),
    "distance_eps": st.one_of(st.floats(-1.0, 1.0), JUNK),
    "goal_delta": st.one_of(st.floats(-1.0, 1.0), JUNK),
    "head": st.one_of(st.none(), st.sampled_from([*ARM4.points, "head"]), JUNK),
    "separation": st.one_of(st.booleans(), JUNK),
    "separation_spheres": st.one_of(st.integers(-2, 20), JUNK),
    "ssm": st.one_of(st.booleans(), JUNK),
}
VALID_SPEC = {
    "horizon": 2,
    "dt": 0.25,
    "human_joints": ARM4.points,
    "n_goals": 1,
    "terms": tuple(WEIGHTS),
    "z_floor": None,
    "distance_eps": 1e-2,
    "goal_delta": 0.05,
    "head": None,
    "separation": False,
    "separation_spheres": 5,
    "ssm": False,
}


@fuzz(EXAMPLES["problem_spec"])
@given(arguments=mutated(VALID_SPEC, SPEC_FIELDS))
def test_problem_spec(arguments):
    spec = call("constructor", ProblemSpec, **arguments)
    if spec is not None:
        call("constructor", spec.weights_vector, {term: 1.0 for term in spec.terms})


@fuzz(EXAMPLES["set_weights"])
@given(
    weights=st.one_of(
        st.dictionaries(st.sampled_from([*WEIGHTS, "legibility", "x"]), st.one_of(ANY_FLOAT, HUGE, JUNK), max_size=5),
        JUNK,
    )
)
def test_set_weights(planner, weights):
    call("constructor", planner.set_weights, weights)


@st.composite
def step_arguments(draw: st.DrawFn) -> dict[str, Any]:
    t = draw(st.floats(0.0, 100.0))
    forecast_arguments = draw(forecasts(points=4))
    valid = {"q_measured": START, "t": t, "forecast": None, "executed": None, "x_terminal": None, "retreat": False}
    others = {
        "q_measured": arrays((7,), st.floats(-3.0, 3.0)),
        "t": st.one_of(st.floats(-1.0, 1e3), ANY_FLOAT, HUGE, JUNK),
        "forecast": st.one_of(st.none(), st.just(forecast_arguments), JUNK),
        "executed": st.one_of(st.none(), st.integers(-3, 10), ANY_FLOAT, JUNK),
        "x_terminal": st.one_of(st.none(), arrays((7,), st.floats(-3.0, 3.0))),
        "retreat": st.one_of(st.booleans(), JUNK),
    }
    valid["forecast"] = forecast_arguments
    return draw(mutated(valid, others))


@fuzz(EXAMPLES["step"])
@given(arguments=step_arguments())
def test_step(planner, arguments):
    if isinstance(arguments["forecast"], Arguments):
        arguments["forecast"] = _maybe(Forecast, arguments["forecast"], None)
    planner.reset()
    first = call("step", planner.step, **arguments)
    if first is not None:
        assert np.isfinite(first.command).all()
