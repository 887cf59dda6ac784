"""Tests of the cost terms against independent NumPy references, finite differences and hand checks: the six
factories, and every registered term (the six and the test-only seventh, :mod:`posture_term`) at a knot."""

import math

import casadi as ca
import numpy as np
import pytest
from posture_term import POSTURE
from scipy.spatial.transform import Rotation

from casadi_hri.core.costs import (
    TERM_NAMES,
    TERMS,
    CostTerm,
    Knot,
    distance_cost,
    goal_cost,
    legibility_cost,
    nominal_cost,
    orientation_error,
    register_term,
    smoothness_cost,
    visibility_cost,
)
from casadi_hri.core.costs.term import term_function
from casadi_hri.core.layout import Parameter
from casadi_hri.core.spec import ProblemSpec
from casadi_hri.core.window import WINDOW_PARAMETERS
from casadi_hri.exceptions import ConfigError, ParameterError

SEEDS = range(5)
FD_STEP = 1e-6
FD_RTOL = 1e-5
FD_ATOL = 1e-7
N_POINTS = 4
N_HUMAN = 3
N_GOALS = 3
NQ = 7
SIGMA_HUMAN = 0.1  # typical predicted standard deviation [m]
DELTA = 0.05  # pseudo-Huber radius [m]


# ----------------------------------------------------------------------------------------------------
# Helpers


def _cost(function: ca.Function, inputs: dict[str, np.ndarray]) -> float:
    """Evaluate a cost Function on named inputs and return the scalar."""
    return float(function(**inputs)["cost"])


def _flatten(function: ca.Function, inputs: dict[str, np.ndarray]) -> np.ndarray:
    """Stack the inputs in casadi's veccat order (input order, column-major within each input)."""
    parts = [np.asarray(inputs[function.name_in(i)], dtype=float) for i in range(function.n_in())]
    return np.concatenate([part.reshape(-1, order="F") for part in parts])


def _unflatten(function: ca.Function, flat: np.ndarray) -> dict[str, np.ndarray]:
    """Inverse of :func:`_flatten`."""
    inputs = {}
    offset = 0
    for i in range(function.n_in()):
        shape = function.size_in(i)
        size = shape[0] * shape[1]
        inputs[function.name_in(i)] = flat[offset : offset + size].reshape(shape, order="F")
        offset += size
    return inputs


def _derivatives(function: ca.Function) -> ca.Function:
    """Return a Function flat -> (cost, gradient, Hessian) over all inputs of ``function`` stacked."""
    symbols = [ca.SX.sym(function.name_in(i), function.sparsity_in(i)) for i in range(function.n_in())]
    flat = ca.veccat(*symbols)
    cost = function(*symbols)
    gradient = ca.gradient(cost, flat)
    hessian = ca.hessian(cost, flat)[0]
    return ca.Function("derivatives", [flat], [cost, gradient, hessian])


def _check_gradient(function: ca.Function, inputs: dict[str, np.ndarray]) -> None:
    """Compare the casadi gradient with central finite differences of the casadi value."""
    flat = _flatten(function, inputs)
    _, gradient, _ = _derivatives(function)(flat)
    finite_diff = np.zeros_like(flat)
    for i in range(flat.size):
        step = np.zeros_like(flat)
        step[i] = FD_STEP
        plus = _cost(function, _unflatten(function, flat + step))
        minus = _cost(function, _unflatten(function, flat - step))
        finite_diff[i] = (plus - minus) / (2.0 * FD_STEP)
    np.testing.assert_allclose(np.asarray(gradient).ravel(), finite_diff, rtol=FD_RTOL, atol=FD_ATOL)


def _check_finite(function: ca.Function, inputs: dict[str, np.ndarray]) -> float:
    """Check that value, gradient and Hessian are finite at ``inputs``; return the value."""
    cost, gradient, hessian = _derivatives(function)(_flatten(function, inputs))
    for name, value in (("cost", cost), ("gradient", gradient), ("Hessian", hessian)):
        assert np.all(np.isfinite(np.asarray(value))), f"{function.name()}: non-finite {name} at {inputs}"
    return float(cost)


def _random_precisions(rng: np.random.Generator, n_human: int) -> np.ndarray:
    """Return (9 x n_human) row-major SPD precision matrices of covariances with sigma ~ SIGMA_HUMAN."""
    columns = []
    for _ in range(n_human):
        factor = rng.normal(scale=SIGMA_HUMAN, size=(3, 3))
        covariance = factor @ factor.T + (0.3 * SIGMA_HUMAN) ** 2 * np.eye(3)
        columns.append(np.linalg.inv(covariance).reshape(-1))
    return np.stack(columns, axis=1)


def _distance_inputs(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "points": rng.uniform(-1.0, 1.0, size=(3, N_POINTS)),
        "means": rng.uniform(-1.0, 1.0, size=(3, N_HUMAN)),
        "precisions": _random_precisions(rng, N_HUMAN),
    }


def _visibility_inputs(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "ee_pos": rng.uniform(-1.0, 1.0, size=3),
        "head": rng.uniform(-1.0, 1.0, size=3) + np.array([0.0, 0.0, 1.5]),
        "object": rng.uniform(-1.0, 1.0, size=3),
        "head_sigma": np.array(rng.uniform(0.05, 0.2)),
    }


def _legibility_inputs(rng: np.random.Generator, n_goals: int = N_GOALS) -> dict[str, np.ndarray]:
    return {
        "ee_pos": rng.uniform(-1.0, 1.0, size=3),
        "start": rng.uniform(-1.0, 1.0, size=3),
        "true_goal": rng.uniform(-1.0, 1.0, size=3),
        "other_goals": rng.uniform(-1.0, 1.0, size=(3, n_goals - 1)),
    }


def _goal_inputs(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "ee_pos": rng.uniform(-1.0, 1.0, size=3),
        "ee_rot": Rotation.random(random_state=rng).as_matrix(),
        "goal_pos": rng.uniform(-1.0, 1.0, size=3),
        "goal_rot": Rotation.random(random_state=rng).as_matrix(),
    }


# ----------------------------------------------------------------------------------------------------
# Independent NumPy references (the paper's formulas, written directly)


def _distance_reference(points: np.ndarray, means: np.ndarray, precisions: np.ndarray, eps: float) -> float:
    total = 0.0
    for joint in range(means.shape[1]):
        precision = precisions[:, joint].reshape(3, 3)  # row-major
        for point in points.T:
            offset = point - means[:, joint]
            total += 1.0 / (offset @ precision @ offset + eps)
    return total


def _visibility_reference(ee_pos, head, object, head_sigma) -> float:
    to_object, to_ee = object - head, ee_pos - head
    cos_theta = to_object @ to_ee / (np.linalg.norm(to_object) * np.linalg.norm(to_ee))
    return (1.0 - cos_theta) / float(head_sigma)


def _legibility_reference(ee_pos, start, true_goal, other_goals) -> float:
    goals = np.column_stack([true_goal, other_goals])
    scores = np.sum((goals - start[:, None]) ** 2, axis=0) - np.sum((goals - ee_pos[:, None]) ** 2, axis=0)
    weights = np.exp(scores)
    return 1.0 - weights[0] / weights.sum()


def _goal_reference(ee_pos, ee_rot, goal_pos, goal_rot, delta: float) -> float:
    distance = np.linalg.norm(goal_pos - ee_pos)
    huber = delta * (math.sqrt(1.0 + (distance / delta) ** 2) - 1.0)
    quaternion_dot = Rotation.from_matrix(goal_rot).as_quat() @ Rotation.from_matrix(ee_rot).as_quat()
    return huber + 1.0 - quaternion_dot**2


# ----------------------------------------------------------------------------------------------------
# Structure


def _all_terms() -> dict[str, ca.Function]:
    return {
        "distance": distance_cost(N_POINTS, N_HUMAN),
        "visibility": visibility_cost(),
        "legibility": legibility_cost(N_GOALS),
        "nominal": nominal_cost(),
        "smoothness": smoothness_cost(NQ),
        "goal": goal_cost(),
    }


def test_term_names_match_function_names():
    terms = _all_terms()
    assert TERM_NAMES == tuple(terms)
    for name, function in terms.items():
        assert function.name() == name
        assert function.n_out() == 1
        assert function.name_out() == ["cost"]
        assert function.size_out(0) == (1, 1)


def test_input_names_and_shapes():
    shapes = {
        name: {function.name_in(i): function.size_in(i) for i in range(function.n_in())}
        for name, function in _all_terms().items()
    }
    assert shapes == {
        "distance": {"points": (3, N_POINTS), "means": (3, N_HUMAN), "precisions": (9, N_HUMAN)},
        "visibility": {"ee_pos": (3, 1), "head": (3, 1), "object": (3, 1), "head_sigma": (1, 1)},
        "legibility": {
            "ee_pos": (3, 1),
            "start": (3, 1),
            "true_goal": (3, 1),
            "other_goals": (3, N_GOALS - 1),
        },
        "nominal": {"ee_pos": (3, 1), "ee_nominal": (3, 1)},
        "smoothness": {"u": (NQ, 1)},
        "goal": {"ee_pos": (3, 1), "ee_rot": (3, 3), "goal_pos": (3, 1), "goal_rot": (3, 3)},
    }


# ----------------------------------------------------------------------------------------------------
# Values against the references, gradients against finite differences


@pytest.mark.parametrize("seed", SEEDS)
def test_distance_matches_reference(seed):
    rng = np.random.default_rng(seed)
    inputs = _distance_inputs(rng)
    eps = 1e-2
    function = distance_cost(N_POINTS, N_HUMAN, eps=eps)
    assert _cost(function, inputs) == pytest.approx(_distance_reference(**inputs, eps=eps), rel=1e-12)
    _check_gradient(function, inputs)


def test_distance_pairs_precision_column_j_with_joint_j():
    # d^T P d = d^T P^T d, so only the column order (joint j <-> column j) is observable.
    precision = np.diag([1.0, 4.0, 9.0])
    precisions = np.column_stack([precision.reshape(-1), (2.0 * precision).reshape(-1)])
    means = np.array([[0.0, 10.0], [0.0, 10.0], [0.0, 10.0]])
    points = np.array([[0.0], [0.0], [1.0]])
    function = distance_cost(1, 2, eps=1.0)
    far = means[:, 1] - points[:, 0]
    expected = 1.0 / (9.0 + 1.0) + 1.0 / (far @ (2.0 * precision) @ far + 1.0)
    got = _cost(function, {"points": points, "means": means, "precisions": precisions})
    assert got == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_visibility_matches_reference(seed):
    rng = np.random.default_rng(seed)
    inputs = _visibility_inputs(rng)
    function = visibility_cost()
    assert _cost(function, inputs) == pytest.approx(_visibility_reference(**inputs), rel=1e-8)
    _check_gradient(function, inputs)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("n_goals", [1, 2, N_GOALS, 5])
def test_legibility_matches_reference(seed, n_goals):
    rng = np.random.default_rng(seed)
    inputs = _legibility_inputs(rng, n_goals)
    function = legibility_cost(n_goals)
    assert _cost(function, inputs) == pytest.approx(_legibility_reference(**inputs), rel=1e-10, abs=1e-14)
    _check_gradient(function, inputs)


@pytest.mark.parametrize("seed", SEEDS)
def test_nominal_matches_reference(seed):
    rng = np.random.default_rng(seed)
    inputs = {"ee_pos": rng.normal(size=3), "ee_nominal": rng.normal(size=3)}
    function = nominal_cost()
    expected = np.linalg.norm(inputs["ee_pos"] - inputs["ee_nominal"]) ** 2
    assert _cost(function, inputs) == pytest.approx(expected, rel=1e-12)
    _check_gradient(function, inputs)


@pytest.mark.parametrize("seed", SEEDS)
def test_smoothness_matches_reference(seed):
    rng = np.random.default_rng(seed)
    inputs = {"u": rng.normal(size=NQ)}
    function = smoothness_cost(NQ)
    assert _cost(function, inputs) == pytest.approx(float(inputs["u"] @ inputs["u"]), rel=1e-12)
    _check_gradient(function, inputs)


@pytest.mark.parametrize("seed", SEEDS)
def test_goal_matches_quaternion_reference(seed):
    rng = np.random.default_rng(seed)
    inputs = _goal_inputs(rng)
    function = goal_cost(delta=DELTA)
    assert _cost(function, inputs) == pytest.approx(_goal_reference(**inputs, delta=DELTA), rel=1e-10)
    _check_gradient(function, inputs)


# ----------------------------------------------------------------------------------------------------
# Degenerate points: no NaN or Inf in value, gradient or Hessian


def test_distance_finite_with_point_on_human_mean():
    rng = np.random.default_rng(0)
    inputs = _distance_inputs(rng)
    inputs["points"][:, 0] = inputs["means"][:, 0]
    eps = 1e-2
    function = distance_cost(N_POINTS, N_HUMAN, eps=eps)
    value = _check_finite(function, inputs)
    assert value == pytest.approx(_distance_reference(**inputs, eps=eps), rel=1e-12)
    assert value > 1.0 / eps


def test_distance_single_point_on_single_mean_is_one_over_eps():
    eps = 0.5
    point = np.array([[0.3], [0.2], [1.0]])
    inputs = {"points": point, "means": point.copy(), "precisions": np.eye(3).reshape(9, 1)}
    assert _check_finite(distance_cost(1, 1, eps=eps), inputs) == pytest.approx(1.0 / eps)


def test_visibility_finite_with_ee_at_head():
    inputs = _visibility_inputs(np.random.default_rng(1))
    inputs["ee_pos"] = inputs["head"].copy()
    sigma = float(inputs["head_sigma"])
    assert _check_finite(visibility_cost(), inputs) == pytest.approx(1.0 / sigma)


def test_visibility_finite_with_object_at_head():
    inputs = _visibility_inputs(np.random.default_rng(2))
    inputs["object"] = inputs["head"].copy()
    _check_finite(visibility_cost(), inputs)


@pytest.mark.parametrize("along", [0.3, 1.0, 2.5])
def test_visibility_zero_on_axis(along):
    inputs = _visibility_inputs(np.random.default_rng(3))
    to_object = inputs["object"] - inputs["head"]
    inputs["ee_pos"] = inputs["head"] + along * to_object
    tiny = 1e-10
    # The regularised cosine is 1 - tiny / (2 |a|^2 |b|^2) + O(tiny^2) on the axis.
    bias = tiny / (2.0 * along**2 * float(to_object @ to_object) ** 2 * float(inputs["head_sigma"]))
    assert _check_finite(visibility_cost(tiny=tiny), inputs) == pytest.approx(bias, rel=1e-6)


def test_visibility_two_over_sigma_opposite():
    inputs = _visibility_inputs(np.random.default_rng(4))
    inputs["ee_pos"] = inputs["head"] - 0.7 * (inputs["object"] - inputs["head"])
    sigma = float(inputs["head_sigma"])
    assert _check_finite(visibility_cost(), inputs) == pytest.approx(2.0 / sigma, rel=1e-9)


def test_visibility_grows_with_angle():
    head, target = np.zeros(3), np.array([1.0, 0.0, 0.0])
    function = visibility_cost()
    angles = np.linspace(0.0, np.pi, 7)
    values = [
        _cost(
            function,
            {
                "ee_pos": np.array([np.cos(a), np.sin(a), 0.0]),
                "head": head,
                "object": target,
                "head_sigma": 0.1,
            },
        )
        for a in angles
    ]
    assert np.all(np.diff(values) > 0.0)


def test_legibility_single_goal_is_identically_zero():
    function = legibility_cost(1)
    for seed in SEEDS:
        inputs = _legibility_inputs(np.random.default_rng(seed), n_goals=1)
        assert _check_finite(function, inputs) == 0.0


def test_legibility_one_minus_one_over_g_when_goals_symmetric():
    # Goals on a circle about the start-EE axis, all at the same height: every score a_G is equal.
    start, ee_pos = np.zeros(3), np.array([0.0, 0.0, 1.0])
    angles = np.linspace(0.0, 2.0 * np.pi, N_GOALS, endpoint=False)
    goals = np.stack([0.5 * np.cos(angles), 0.5 * np.sin(angles), np.full(N_GOALS, 0.4)])
    inputs = {"ee_pos": ee_pos, "start": start, "true_goal": goals[:, 0], "other_goals": goals[:, 1:]}
    assert _check_finite(legibility_cost(N_GOALS), inputs) == pytest.approx(1.0 - 1.0 / N_GOALS, rel=1e-12)


def test_legibility_finite_at_start_and_at_goal():
    inputs = _legibility_inputs(np.random.default_rng(5))
    function = legibility_cost(N_GOALS)
    _check_finite(function, {**inputs, "ee_pos": inputs["start"].copy()})
    at_goal = _check_finite(function, {**inputs, "ee_pos": inputs["true_goal"].copy()})
    assert at_goal == pytest.approx(_legibility_reference(**{**inputs, "ee_pos": inputs["true_goal"]}))


def test_nominal_finite_on_nominal_point():
    point = np.array([0.4, -0.1, 0.6])
    assert _check_finite(nominal_cost(), {"ee_pos": point, "ee_nominal": point.copy()}) == 0.0


def test_smoothness_finite_at_zero_velocity():
    assert _check_finite(smoothness_cost(NQ), {"u": np.zeros(NQ)}) == 0.0


def test_goal_zero_and_finite_at_goal_pose():
    rng = np.random.default_rng(6)
    rotation = Rotation.random(random_state=rng).as_matrix()
    position = rng.uniform(-1.0, 1.0, size=3)
    inputs = {
        "ee_pos": position,
        "ee_rot": rotation,
        "goal_pos": position.copy(),
        "goal_rot": rotation.copy(),
    }
    assert _check_finite(goal_cost(delta=DELTA), inputs) == pytest.approx(0.0, abs=1e-14)


def test_goal_orientation_half_turn_costs_one():
    half_turn = Rotation.from_rotvec([0.0, 0.0, np.pi]).as_matrix()
    inputs = {"ee_pos": np.zeros(3), "ee_rot": half_turn, "goal_pos": np.zeros(3), "goal_rot": np.eye(3)}
    assert _check_finite(goal_cost(), inputs) == pytest.approx(1.0)


@pytest.mark.parametrize("distance", [2.0, 10.0])
def test_goal_linear_far_away(distance):
    inputs = {
        "ee_pos": np.zeros(3),
        "ee_rot": np.eye(3),
        "goal_pos": np.array([0.0, distance, 0.0]),
        "goal_rot": np.eye(3),
    }
    # delta (sqrt(1 + r^2/delta^2) - 1) = r - delta + O(delta^2 / r)
    assert abs(_cost(goal_cost(delta=DELTA), inputs) - (distance - DELTA)) < DELTA**2 / distance


def test_goal_quadratic_near_goal():
    offset = 1e-3  # [m], much smaller than delta
    inputs = {"ee_pos": np.zeros(3), "ee_rot": np.eye(3), "goal_pos": np.array([offset, 0.0, 0.0])}
    inputs["goal_rot"] = np.eye(3)
    assert _cost(goal_cost(delta=DELTA), inputs) == pytest.approx(offset**2 / (2.0 * DELTA), rel=1e-3)


# ----------------------------------------------------------------------------------------------------
# orientation_error


@pytest.mark.parametrize("angle", [0.0, 0.3, 1.5, np.pi])
def test_orientation_error_recovers_angle(angle):
    rng = np.random.default_rng(7)
    base = Rotation.random(random_state=rng)
    axis = rng.normal(size=3)
    turned = base * Rotation.from_rotvec(angle * axis / np.linalg.norm(axis))
    assert orientation_error(base.as_matrix(), turned.as_matrix()) == pytest.approx(angle, abs=1e-7)


def test_orientation_error_clips_rounding():
    slightly_big = np.eye(3) * (1.0 + 1e-12)
    assert orientation_error(slightly_big, np.eye(3)) == 0.0


def test_orientation_error_rejects_bad_matrices():
    with pytest.raises(ParameterError, match="R_a must be 3x3"):
        orientation_error(np.eye(4), np.eye(3))
    with pytest.raises(ParameterError, match="R_b must be finite"):
        orientation_error(np.eye(3), np.full((3, 3), np.nan))


# ----------------------------------------------------------------------------------------------------
# Error paths of the factories


@pytest.mark.parametrize(
    ("factory", "kwargs", "message"),
    [
        (distance_cost, {"n_points": 0, "n_human": 1}, "n_points must be a positive integer, got 0"),
        (distance_cost, {"n_points": 1, "n_human": 2.5}, "n_human must be a positive integer, got 2.5"),
        (distance_cost, {"n_points": True, "n_human": 1}, "n_points must be a positive integer, got True"),
        (
            distance_cost,
            {"n_points": 1, "n_human": 1, "eps": 0.0},
            "eps must be a finite number > 0, got 0.0",
        ),
        (distance_cost, {"n_points": 1, "n_human": 1, "eps": math.nan}, "eps must be a finite number > 0"),
        (visibility_cost, {"tiny": -1.0}, "tiny must be a finite number > 0, got -1.0"),
        (legibility_cost, {"n_goals": 0}, "n_goals must be a positive integer, got 0"),
        (smoothness_cost, {"nq": -3}, "nq must be a positive integer, got -3"),
        (goal_cost, {"delta": math.inf}, "delta must be a finite number > 0"),
        (goal_cost, {"delta": -0.05}, "delta must be a finite number > 0"),
    ],
)
def test_factories_reject_bad_arguments(factory, kwargs, message):
    with pytest.raises(ConfigError, match=message):
        factory(**kwargs)


# ----------------------------------------------------------------------------------------------------
# Registered terms at a knot (CostTerm): the six and the test-only seventh, "posture"

KNOT_SPEC = ProblemSpec(human_joints=("right_wrist", "head", "left_wrist"), n_goals=N_GOALS)
KNOT_SIZES = {"nq": NQ, "points": N_POINTS, "human": N_HUMAN, "other_goals": N_GOALS - 1, "spheres": 1, "terms": 7}


def _knot_function(term: CostTerm) -> ca.Function:
    """The term at one knot as a Function of the knot's symbols, the per-window parameters and its own (their stage
    views: :meth:`Parameter.stage_symbol`)."""
    x, u = ca.SX.sym("x", NQ), ca.SX.sym("u", NQ)
    points, ee_pos, ee_rot = ca.SX.sym("points", 3, N_POINTS), ca.SX.sym("ee_pos", 3), ca.SX.sym("ee_rot", 3, 3)
    parameters = {p.name: p.stage_symbol(KNOT_SIZES) for p in WINDOW_PARAMETERS + term.parameters}
    cost = term.at(Knot(KNOT_SPEC, x, u, points, ee_pos, ee_rot, parameters))
    return term_function(term.name, cost, x=x, u=u, points=points, ee_pos=ee_pos, ee_rot=ee_rot, **parameters)


def _knot_inputs(rng: np.random.Generator) -> dict[str, np.ndarray]:
    inputs = {
        "x": rng.normal(size=NQ),
        "u": rng.normal(size=NQ),
        "points": rng.normal(size=(3, N_POINTS)),
        "ee_pos": rng.normal(size=3),
        "ee_rot": Rotation.random(random_state=rng).as_matrix(),
        "start_ee": rng.normal(size=3),
        "nominal_ee": rng.normal(size=3),
        "human_means": rng.normal(size=(3, N_HUMAN)),
        "human_precisions": _random_precisions(rng, N_HUMAN),
        "head_sigma": rng.uniform(0.05, 0.2),
        "goal_pos": rng.normal(size=3),
        "goal_rot": Rotation.random(random_state=rng).as_matrix(),
        "legible_goal": rng.normal(size=3),
        "other_goals": rng.normal(size=(3, N_GOALS - 1)),
        "object": rng.normal(size=3),
        "rest_posture": rng.normal(size=NQ),
    }
    return inputs


def _knot_reference(name: str, v: dict[str, np.ndarray]) -> float:
    """The NumPy reference of a registered term on the knot inputs ``v``."""
    head = KNOT_SPEC.human_joints.index(KNOT_SPEC.head)
    return {
        "distance": lambda: _distance_reference(
            v["points"], v["human_means"], v["human_precisions"], KNOT_SPEC.distance_eps
        ),
        "visibility": lambda: _visibility_reference(
            v["ee_pos"], v["human_means"][:, head], v["object"], v["head_sigma"]
        ),
        "legibility": lambda: _legibility_reference(v["ee_pos"], v["start_ee"], v["legible_goal"], v["other_goals"]),
        "nominal": lambda: float(np.sum((v["ee_pos"] - v["nominal_ee"]) ** 2)),
        "smoothness": lambda: float(v["u"] @ v["u"]),
        "goal": lambda: _goal_reference(v["ee_pos"], v["ee_rot"], v["goal_pos"], v["goal_rot"], KNOT_SPEC.goal_delta),
        "posture": lambda: float(np.sum((v["x"] - v["rest_posture"]) ** 2)),
    }[name]()


def test_the_seventh_term_is_registered_beside_the_six():
    assert tuple(TERMS) == ("goal", "legibility", "visibility", "distance", "nominal", "smoothness", "posture")
    assert TERMS["posture"] is POSTURE and set(TERM_NAMES) == set(TERMS) - {"posture"}


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", [*TERM_NAMES, "posture"])
def test_registered_terms_match_reference_and_finite_differences(name, seed):
    """Each registered term reads the right parameters at a knot (its value is the NumPy reference's) and its
    gradient matches central finite differences (the derivative check)."""
    function = _knot_function(TERMS[name])
    inputs = {k: v for k, v in _knot_inputs(np.random.default_rng(seed)).items() if k in function.name_in()}
    assert _cost(function, inputs) == pytest.approx(_knot_reference(name, inputs), rel=1e-8)
    _check_gradient(function, inputs)
    _check_finite(function, inputs)


def test_register_term_rejects_a_second_term_of_a_name_and_a_non_term():
    with pytest.raises(ConfigError, match="a cost term named 'posture' is registered already"):
        register_term(CostTerm("posture", lambda knot: ca.SX(0)))
    with pytest.raises(ConfigError, match="register_term takes a CostTerm, got str"):
        register_term("posture")


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"name": "two words", "shape": (3,)}, "a parameter's name must be an identifier, got 'two words'"),
        ({"name": "p", "shape": (3, "joints")}, r"shape \(3, 'joints'\) must be a tuple of integers >= 0 or sizes"),
        ({"name": "p", "shape": (-1,)}, "must be a tuple of integers"),
        ({"name": "p", "shape": [3]}, "must be a tuple of integers"),
        ({"name": "p", "shape": (3,), "valid": (1.0, -1.0)}, r"valid range \(1.0, -1.0\) must have low <= high"),
        ({"name": "p", "shape": (3, 3), "matrix": True, "per_knot": True}, "a matrix entry is global and 2-D"),
        ({"name": "p", "shape": (3,), "matrix": True}, "a matrix entry is global and 2-D"),
    ],
)
def test_parameter_declarations_are_checked(arguments, message):
    with pytest.raises(ConfigError, match=message):
        Parameter(**arguments)


def test_cost_term_declarations_are_checked():
    with pytest.raises(ConfigError, match="a cost term's name must be an identifier, got ''"):
        CostTerm("", lambda knot: ca.SX(0))
    with pytest.raises(ConfigError, match="parameters must be Parameter declarations"):
        CostTerm("p", lambda knot: ca.SX(0), ("rest_posture",))


def test_a_term_must_return_one_sx_value_and_read_declared_parameters():
    vector = CostTerm("vector", lambda knot: knot.x)
    with pytest.raises(ConfigError, match=r"cost term 'vector' must return a 1x1 casadi.SX, got \(7, 1\)"):
        _knot_function(vector)
    with pytest.raises(ConfigError, match="cost term 'number' must return a 1x1 casadi.SX, got float"):
        _knot_function(CostTerm("number", lambda knot: 1.0))
    with pytest.raises(ConfigError, match=r"no parameter 'speed' at a knot; declared: \['start_ee'"):
        _knot_function(CostTerm("speed", lambda knot: knot["speed"]))
