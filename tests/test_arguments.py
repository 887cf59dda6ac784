"""The public constructors' argument checks (issue 28, item 3): HumanModel, Forecast and Task raise ConfigError naming
the argument, its value and what is expected."""

import math
import warnings

import numpy as np
import pytest

from casadi_hri.arguments import integer, numbers, real, show
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import UOLA_SKELETON, HumanModel
from casadi_hri.limits import MAX_HUMAN_POINTS
from casadi_hri.planner.forecast import Forecast, positive_definite
from casadi_hri.planner.task import Task


def test_numbers_names_the_argument_value_and_expectation():
    np.testing.assert_array_equal(numbers([1, 2.5], "x", (2,)), [1.0, 2.5])
    assert numbers(np.zeros((4, 3)), "x", ("K", 3)).shape == (4, 3)
    cases = [
        ("ab", "x = 'ab' holds string values; expected finite numbers of shape \\(2,\\)"),
        ([True, False], "holds boolean values"),
        ([1j, 2], "holds complex values"),
        (None, "x = None holds non-numeric values"),
        ([[1, 2], [3]], r"x = \[\[1, 2\], \[3\]\]; expected"),
        ([1, 2, 3], r"has shape \(3,\); expected finite numbers of shape \(2,\)"),
        ([1, math.nan], r"x = \[1, nan\] is not finite"),
    ]
    for value, match in cases:
        with pytest.raises(ConfigError, match=match):
            numbers(value, "x", (2,))
    assert np.isnan(numbers([1, math.nan], "x", (2,), finite=False)[1])


def test_integer_and_real():
    assert integer(np.int64(3), "n", 1) == 3 and real(np.float32(0.5), "r") == 0.5
    for value, match in [(True, "n = True is a bool"), (2.0, "is a float"), (0, "n = 0; expected an integer >= 1")]:
        with pytest.raises(ConfigError, match=match):
            integer(value, "n", 1, 5)
    with pytest.raises(ConfigError, match=r"n = 6; expected an integer >= 1 and <= 5"):
        integer(6, "n", 1, 5)
    for value, match in [("1", "r = '1' is a str"), (math.inf, "r = inf; expected a finite number >= 0")]:
        with pytest.raises(ConfigError, match=match):
            real(value, "r", minimum=0.0)
    assert show("x" * 500).endswith("...") and len(show("x" * 500)) == 203


def _human(**changes):
    arguments = {"name": "h", "points": ("a", "b"), "radii": (0.1, 0.2), "segments": (("a", "b", 2, 0.1),)}
    return HumanModel(**{**arguments, **changes})


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"name": 3}, "human model name = 3; expected a string"),
        ({"points": "ab"}, "points = 'ab'; expected a sequence of point names"),
        ({"points": ()}, r"points = \(\); expected at least one point"),
        ({"points": ("a", 2)}, "each a non-empty string"),
        ({"points": ("a", "a")}, "duplicate points"),
        ({"points": tuple(f"p{i}" for i in range(3000)), "radii": (0.1,) * 3000}, "MAX_HUMAN_POINTS = 100"),
        ({"radii": (0.1,)}, "has 2 points but 1 radii"),
        ({"radii": ("a", "b")}, "radii \\[m\\] = \\('a', 'b'\\) holds string values"),
        ({"radii": (0.1, math.nan)}, "is not finite"),
        ({"radii": (0.1, -0.1)}, "expected radii >= 0 m"),
        ({"radii": 0.1}, r"has shape \(\)"),
        ({"segments": "ab"}, "segments = 'ab'; expected a sequence"),
        ({"segments": (("a", "b", 2),)}, "expected \\(from, to, n, radius\\)"),
        ({"segments": (("a", "hand", 2, 0.1),)}, "has no point 'hand'"),
        ({"segments": (("a", 7, 2, 0.1),)}, "has no point 7"),
        ({"segments": (("a", "b", 0, 0.1),)}, ": n = 0; expected an integer >= 1"),
        ({"segments": (("a", "b", 2.0, 0.1),)}, ": n = 2.0 is a float"),
        ({"segments": (("a", "b", 2, -1.0),)}, "radius \\[m\\] = -1.0; expected a finite number >= 0"),
        ({"segments": (("a", "b", 10**6, 0.1),)}, "MAX_HUMAN_SPHERES = 2000"),
        ({"head": "c"}, "has no point 'c'"),
    ],
)
def test_human_model_arguments(changes, match):
    with pytest.raises(ConfigError, match=match):
        _human(**changes)


def test_human_model_keeps_its_presets_and_a_limit_sized_model():
    assert _human().segments == (("a", "b", 2, 0.1),) and _human(points=["a", "b"]).points == ("a", "b")
    assert UOLA_SKELETON.size == 11
    names = tuple(f"p{i}" for i in range(MAX_HUMAN_POINTS))
    assert HumanModel("big", names, np.full(MAX_HUMAN_POINTS, 0.1)).size == MAX_HUMAN_POINTS


def _forecast(**changes):
    arguments = {"times": [0.0, 0.25, 0.5], "means": np.zeros((3, 2, 3)), "covs": np.tile(np.eye(3), (3, 2, 1, 1))}
    return Forecast(**{**arguments, **changes})


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"times": [0.0]}, r"forecast times = \[0.0\] hold 1 rows; expected K >= 2 rows"),
        ({"times": []}, "hold 0 rows"),
        ({"times": 0.0}, r"forecast times = 0.0 has shape \(\)"),
        ({"times": ["a", "b", "c"]}, "holds string values"),
        ({"times": [0.0, math.nan, 1.0]}, "forecast times = \\[0.0, nan, 1.0\\] is not finite"),
        ({"times": [0.0, 0.5, 0.5]}, "expected times \\[s\\] that increase"),
        ({"times": [0.0, 1.0, 0.5]}, "that increase"),
        ({"times": [-1e308, 0.0, 1e308]}, r"\|forecast time\| \[s\] = 1e\+308 is beyond the limit MAX_ABS_TIME"),
        ({"means": np.zeros((2, 2, 3))}, r"forecast means = .* has shape \(2, 2, 3\); .*\(3, J, 3\)"),
        ({"means": np.zeros((3, 0, 3)), "covs": np.zeros((3, 0, 3, 3))}, "J >= 1 points"),
        ({"means": "x"}, "forecast means = 'x' holds string values"),
        ({"covs": np.zeros((3, 2, 3))}, r"forecast covs = .* has shape \(3, 2, 3\); .*\(3, 2, 3, 3\)"),
        ({"covs": [[None]]}, "forecast covs = \\[\\[None\\]\\] holds non-numeric values"),
    ],
)
def test_forecast_arguments(changes, match):
    with pytest.raises(ConfigError, match=match):
        _forecast(**changes)


def test_positive_definite_is_quiet_on_huge_entries():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert positive_definite(np.tile(1e200 * np.eye(3), (2, 1, 1)))
        assert not positive_definite(np.full((2, 3, 3), 1e200))
        assert not positive_definite(np.full((3, 3), math.nan))


def test_a_forecast_with_nan_data_is_built_and_left_to_the_step_status():
    means = np.zeros((3, 2, 3))
    means[1, 0, 0] = math.nan
    assert np.isnan(_forecast(means=means).means).any()
    means, covs = _forecast().at(np.array([-1.0, 0.1, 9.0]))
    assert means.shape == (3, 2, 3) and covs.shape == (3, 2, 3, 3)


def _task(**changes):
    arguments = {
        "start": np.zeros(2),
        "target": np.ones(2),
        "legible_goal": [0.5, 0.0, 0.3],
        "other_goals": [],
        "object": [0.5, 0.0, 0.3],
        "task_knots": 20,
    }
    return Task(**{**arguments, **changes})


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"start": "ab"}, r"task.start \[rad\] = 'ab' holds string values; expected finite numbers of shape \(nq,\)"),
        ({"start": np.zeros((2, 1))}, r"task.start \[rad\] = .* has shape \(2, 1\)"),
        ({"target": [0.0, math.nan]}, r"task.target \[rad\] = \[0.0, nan\] is not finite"),
        ({"target": [1e160, 0.0]}, r"\|task.target\| \[rad\] = 1e\+160 is beyond the limit MAX_JOINT_COORDINATE"),
        ({"target": np.ones(3)}, r"task.start has shape \(2,\) and task.target \(3,\); expected the same shape"),
        ({"start": [], "target": []}, "nq >= 1"),
        ({"legible_goal": [0.0, 0.0]}, r"task.legible_goal \[m\] = \[0.0, 0.0\] has shape \(2,\); .*\(3,\)"),
        ({"object": [0, 0, math.inf]}, "task.object .* is not finite"),
        ({"object": [1e160, 0, 0]}, r"largest coordinate of task.object \[m\] = 1e\+160 is beyond"),
        ({"other_goals": [[1, 2]]}, r"task.other_goals \[m\] = \[\[1, 2\]\] has shape \(1, 2\); .*\(G-1, 3\)"),
        ({"other_goals": [[1, 2, 3], [4]]}, r"task.other_goals \[m\] = \[\[1, 2, 3\], \[4\]\]; expected"),
        ({"other_goals": "abc"}, "holds string values"),
        ({"other_goals": np.zeros((30, 3))}, r"n_goals \(the goal set: .* = 31 is beyond the limit MAX_GOALS = 20"),
        ({"other_goals": [[0, 0, 11]]}, r"largest coordinate of task.other_goals \[m\] = 11 is beyond"),
        ({"task_knots": 20.0}, "task.task_knots = 20.0 is a float; expected an integer >= 2"),
        ({"task_knots": True}, "task.task_knots = True is a bool"),
        ({"task_knots": 1}, "task.task_knots = 1; expected an integer >= 2 and <= 10000"),
        ({"task_knots": 10**7}, "task.task_knots = 10000000; expected an integer >= 2 and <= 10000"),
    ],
)
def test_task_arguments(changes, match):
    with pytest.raises(ConfigError, match=match):
        _task(**changes)


def test_task_goal_forms():
    assert _task().other_goals.shape == (0, 3) and _task(other_goals=np.zeros((0, 3))).n_goals == 1
    assert _task(other_goals=[0.1, 0.2, 0.3]).other_goals.shape == (1, 3)
    assert _task(other_goals=[[0.1, 0.2, 0.3], [0.0, 0.0, 0.5]]).n_goals == 3
    assert isinstance(_task(task_knots=np.int32(5)).task_knots, int)


def test_planner_parts_of_another_type_are_named():
    from casadi_hri import ARM4, Planner, ProblemSpec, load_robot

    spec = ProblemSpec(human_joints=ARM4.points, head=None, n_goals=1, terms=("goal", "smoothness"))
    robot = load_robot("panda")
    parts = {"robot": robot, "human": ARM4, "spec": spec, "task": None, "weights": {"goal": 1.0}}
    cases = [
        ("robot", "panda", "Planner robot = 'panda' is a str; expected a Robot"),
        ("human", ("a",), "Planner human = \\('a',\\) is a tuple; expected a HumanModel or a sequence of them"),
        ("spec", {}, "Planner spec = {} is a dict; expected a ProblemSpec"),
        ("weights", [1.0], "Planner weights = \\[1.0\\] is a list; expected a mapping"),
        ("settings", 3, "Planner settings = 3 is a int; expected a PlannerSettings or None"),
        ("options", "fatrop", "Planner options = 'fatrop' is a str; expected a SolverOptions or None"),
        ("task", np.zeros(7), "Planner task = array.* is a ndarray; expected a Task"),
    ]
    for name, value, match in cases:
        with pytest.raises(ConfigError, match=match):
            Planner(**{**parts, "task": np.zeros(7), name: value})
    start = np.array([0.3412, 0.3242, 0.4986, -1.7535, -0.1711, 2.0346, 1.6803])
    planner = Planner(**{**parts, "task": Task.between(robot, start, start)}, codegen=False)
    with pytest.raises(ConfigError, match="Planner weights = b'' is a bytes; expected a mapping"):
        planner.set_weights(b"")
