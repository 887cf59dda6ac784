"""The NLP: its layouts (assembled from the terms' declarations), its spec checks, its cost and constraints against a
direct evaluation, weights, and a test-only seventh term (:mod:`posture_term`) that plans."""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from posture_term import POSTURE, REST_RANGE

from casadi_hri.cli import main
from casadi_hri.core.costs import TERM_NAMES, TERMS, CostTerm
from casadi_hri.core.layout import Parameter
from casadi_hri.core.problem import DecisionLayout, ParameterLayout, Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.exceptions import ConfigError, ParameterError
from casadi_hri.human.model import UOLA_SKELETON
from casadi_hri.planner.forecast import Forecast
from casadi_hri.planner.planner import Planner
from casadi_hri.planner.task import Task

REPO = Path(__file__).resolve().parents[1]

PAPER_WEIGHTS = {"legibility": 2.0, "visibility": 1.5, "distance": 1.5, "nominal": 20.0, "smoothness": 0.1, "goal": 1.5}


# --- layouts ------------------------------------------------------------------------------------------------------
def test_parameter_layout_round_trip_and_errors():
    layout = ParameterLayout((("a", (2,)), ("b", (3, 2, 3))))
    a, b = np.arange(2.0), np.arange(18.0).reshape(3, 2, 3)
    p = layout.pack(a=a, b=b)
    assert p.shape == (20,)
    out = layout.unpack(p)
    np.testing.assert_array_equal(out["a"], a)
    np.testing.assert_array_equal(out["b"], b)
    with pytest.raises(ParameterError, match=r"'b' has shape \(3, 2\), expected \(3, 2, 3\)"):
        layout.pack(a=a, b=np.zeros((3, 2)))
    with pytest.raises(ParameterError, match="'a' contains NaN"):
        layout.pack(a=np.array([np.nan, 0.0]), b=b)
    with pytest.raises(ParameterError, match="missing parameter"):
        layout.pack(a=a)
    with pytest.raises(ParameterError, match="unknown parameter"):
        layout.pack(a=a, b=b, c=1.0)
    with pytest.raises(ParameterError, match="unknown parameter 'z'"):
        layout.slice("z")


def test_decision_layout_is_stage_ordered():
    d = DecisionLayout(nq=2, horizon=3)
    X = np.arange(8.0).reshape(4, 2)
    U = 100 + np.arange(6.0).reshape(3, 2)
    w = d.join(X, U)
    np.testing.assert_array_equal(w, [0, 1, 100, 101, 2, 3, 102, 103, 4, 5, 104, 105, 6, 7])
    X2, U2 = d.split(w)
    np.testing.assert_array_equal(X2, X)
    np.testing.assert_array_equal(U2, U)


def test_parameter_layout_checks_its_entries_and_ranges():
    layout = ParameterLayout((("a", (2,)), ("b", (1,))), {"a": (-1.0, 1.0)})
    assert layout.range("a") == (-1.0, 1.0) and layout.range("b") == (-1e12, 1e12)  # DEFAULT_RANGE
    lower, upper = layout.bounds()
    np.testing.assert_array_equal(lower, [-1.0, -1.0, -1e12])
    np.testing.assert_array_equal(upper, [1.0, 1.0, 1e12])
    with pytest.raises(ParameterError, match="unknown parameter 'c'"):
        layout.range("c")
    with pytest.raises(ConfigError, match="parameter 'a' is declared twice"):
        ParameterLayout((("a", (2,)), ("a", (1,))))
    with pytest.raises(ConfigError, match=r"ranges of unknown parameter\(s\) \['c'\]"):
        ParameterLayout((("a", (2,)),), {"c": (0.0, 1.0)})


def test_spec_validation():
    with pytest.raises(ConfigError, match="horizon"):
        ProblemSpec(horizon=0)
    with pytest.raises(ConfigError, match="dt"):
        ProblemSpec(dt=-1.0)
    with pytest.raises(ConfigError, match=r"unknown cost term\(s\) \['speed'\]"):
        ProblemSpec(terms=("speed",))
    with pytest.raises(ConfigError, match="head"):
        ProblemSpec(human_joints=("right_palm",))


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"dt": True}, "dt must be a positive number of seconds, got True"),
        ({"dt": "0.25"}, "dt must be a positive number of seconds, got '0.25'"),
        ({"horizon": True}, "horizon must be an integer >= 1, got True"),
        ({"horizon": 5.0}, "horizon must be an integer >= 1, got 5.0"),
        ({"n_goals": True}, "n_goals must be an integer >= 1, got True"),
        ({"separation_spheres": 0}, "separation_spheres must be an integer >= 1, got 0"),
        ({"distance_eps": math.nan}, r"ProblemSpec.distance_eps must be a number in \[1e-06, 1e\+06\], got nan"),
        ({"distance_eps": 0.0}, "ProblemSpec.distance_eps must be a number in .*, got 0.0"),
        ({"distance_eps": "1e-2"}, "ProblemSpec.distance_eps must be a number in .*, got '1e-2'"),
        ({"goal_delta": 0.0}, r"ProblemSpec.goal_delta must be a number in \[0.0001, 10\] \[m\], got 0.0"),
        ({"goal_delta": -0.05}, r"ProblemSpec.goal_delta must be a number .*, got -0.05"),
        ({"goal_delta": math.inf}, r"ProblemSpec.goal_delta must be a number .*, got inf"),
        ({"z_floor": 1e6}, r"ProblemSpec.z_floor must be a number in \[-10, 10\] \[m\] or None, got 1000000.0"),
        ({"z_floor": math.nan}, "ProblemSpec.z_floor must be a number .*, got nan"),
        ({"z_floor": False}, "ProblemSpec.z_floor must be a number .*, got False"),
        ({"terms": ()}, r"ProblemSpec.terms must be a non-empty list of non-empty names, got \[\]"),
        ({"terms": "goal"}, "ProblemSpec.terms must be a list of names, got 'goal'"),
        ({"terms": ("goal", 3)}, r"ProblemSpec.terms must be a non-empty list of non-empty names, got \['goal', 3\]"),
        ({"terms": ("goal", "goal")}, r"terms has duplicates: \['goal', 'goal'\]"),
        ({"human_joints": "head"}, "ProblemSpec.human_joints must be a list of names, got 'head'"),
        ({"human_joints": ()}, "ProblemSpec.human_joints must be a non-empty list"),
        ({"separation": "yes"}, "ProblemSpec.separation must be True or False, got 'yes'"),
        ({"head": 3}, "ProblemSpec.head must be a point name or None, got 3"),
    ],
)
def test_spec_refuses_each_bad_argument_naming_it(arguments, message):
    with pytest.raises(ConfigError, match=message):
        ProblemSpec(**arguments)


def test_spec_normalises_numbers_for_its_key():
    """Integers and floats of the same value give the same spec (its repr is in the structure key)."""
    assert ProblemSpec(dt=1, z_floor=0, distance_eps=1, goal_delta=1) == ProblemSpec(
        dt=1.0, z_floor=0.0, distance_eps=1.0, goal_delta=1.0
    )
    assert repr(ProblemSpec(terms=list(TERM_NAMES))) == repr(ProblemSpec())


# --- the NLP against a direct NumPy evaluation ----------------------------------------------------------------------
def test_nlp_cost_and_constraints_match_a_direct_evaluation():
    """The mapped stage-wise NLP equals the sum of the terms evaluated knot by knot, and g holds the dynamics."""
    import casadi as ca

    from casadi_hri.core import costs

    robot = load_robot("ur5")
    spec = ProblemSpec(horizon=3, dt=0.2, n_goals=2)
    pb = Problem(robot, spec)
    rng = np.random.default_rng(0)
    K, J = spec.knots, len(spec.human_joints)
    A = rng.normal(size=(K, J, 3, 3))
    covs = A @ np.swapaxes(A, -1, -2) * 0.01 + 0.01 * np.eye(3)
    values = dict(
        weights=rng.uniform(0.5, 2.0, len(spec.terms)),
        goal_pos=rng.normal(size=3),
        goal_rot=np.linalg.qr(rng.normal(size=(3, 3)))[0],
        legible_goal=rng.normal(size=3),
        other_goals=rng.normal(size=(1, 3)),
        object=rng.normal(size=3),
        start_ee=rng.normal(size=3),
        nominal_ee=rng.normal(size=(K, 3)),
        human_means=rng.normal(size=(K, J, 3)),
        human_precisions=np.linalg.inv(covs),
        head_sigma=rng.uniform(0.05, 0.1, K),
    )
    p = pb.layout.pack(**values)
    X, U = rng.normal(size=(K, robot.nq)), rng.normal(size=(spec.horizon, robot.nq))
    w = pb.decision.join(X, U)
    f = ca.Function("f", [pb.nlp["x"], pb.nlp["p"]], [pb.nlp["f"], pb.nlp["g"]])
    cost, g = (np.asarray(v).ravel() for v in f(w, p))

    head = spec.human_joints.index("head")
    expected = 0.0
    weights = dict(zip(spec.terms, values["weights"], strict=True))
    for k in range(K):
        points, ee, rot = (np.asarray(v) for v in pb.fk(X[k]))
        u = U[k] if k < spec.horizon else np.zeros(robot.nq)
        prec = values["human_precisions"][k].reshape(J, 9).T
        expected += weights["distance"] * float(
            costs.distance_cost(points.shape[1], J)(points, values["human_means"][k].T, prec)
        )
        expected += weights["visibility"] * float(
            costs.visibility_cost()(ee, values["human_means"][k, head], values["object"], values["head_sigma"][k])
        )
        expected += weights["legibility"] * float(
            costs.legibility_cost(2)(ee, values["start_ee"], values["legible_goal"], values["other_goals"].T)
        )
        expected += weights["nominal"] * float(np.sum((ee.ravel() - values["nominal_ee"][k]) ** 2))
        expected += weights["smoothness"] * float(u @ u)
        expected += weights["goal"] * float(costs.goal_cost()(ee, rot, values["goal_pos"], values["goal_rot"]))
    assert cost[0] == pytest.approx(expected, rel=1e-10)
    n_path = len(robot.point_frames)
    g = g.reshape(spec.horizon, robot.nq + n_path)
    np.testing.assert_allclose(g[:, : robot.nq], X[1:] - X[:-1] - spec.dt * U, atol=1e-12)
    z = np.array([np.asarray(pb.fk(X[k + 1])[0])[2] for k in range(spec.horizon)])
    np.testing.assert_allclose(g[:, robot.nq :], z, atol=1e-12)
    breakdown = np.asarray(pb.breakdown(w, p)).ravel()
    assert breakdown.sum() == pytest.approx(expected, rel=1e-10)


def test_weights_by_name():
    pb = Problem(load_robot("ur5"), ProblemSpec(horizon=2, n_goals=1))
    v = pb.spec.weights_vector({"goal": 2.0})
    assert v[pb.spec.terms.index("goal")] == 2.0 and v.sum() == 2.0
    with pytest.raises(ConfigError, match=r"unknown weight name\(s\) \['speed'\]"):
        pb.spec.weights_vector({"speed": 1.0})
    with pytest.raises(ConfigError, match=">= 0"):
        pb.spec.weights_vector({"goal": -1.0})


@pytest.mark.parametrize(
    ("weights", "message"),
    [
        ({"goal": "2"}, r"weights must be finite and >= 0, got \{'goal': '2'\}"),
        ({"goal": True}, r"weights must be finite and >= 0, got \{'goal': True\}"),
        ({"goal": None}, r"weights must be finite and >= 0, got \{'goal': None\}"),
        ({"goal": math.nan}, r"weights must be finite and >= 0, got \{'goal': nan\}"),
        ({"goal": 1e7}, r"weight 'goal' = 1e\+07 is beyond the limit MAX_WEIGHT = 1e\+06 \(casadi_hri/limits.py\)"),
        ([("goal", 1.0)], r"weights must be a mapping of term name to number, got \[\('goal', 1.0\)\]"),
    ],
)
def test_weights_must_be_numbers_up_to_max_weight(weights, message):
    with pytest.raises(ConfigError, match=message):
        ProblemSpec().weights_vector(weights)
    assert ProblemSpec().weights_vector({"goal": np.float32(1e6)})[-1] == 1e6


def _run_refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``casadi-hri argv``; check exit status 2 and one error line; return it."""
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err and len(err.strip().splitlines()) == 1, err
    return err.strip()


def test_cli_refuses_a_weight_above_max_weight_at_load(tmp_path: Path, capsys):
    """--weights and a scenario's [weights] beyond MAX_WEIGHT: one line, exit 2, before any solver is built."""
    line = _run_refused(["run", "--weights", "goal=1e308"], capsys)
    assert line == (
        "casadi-hri: error: weight 'goal' = 1e+308 is beyond the limit MAX_WEIGHT = 1e+06 (casadi_hri/limits.py)"
    )
    scenario = tmp_path / "heavy.toml"
    text = (REPO / "models" / "scenarios" / "default.toml").read_text()
    scenario.write_text(text.replace("\ngoal = 5.0\n", "\ngoal = 2e6\n", 1))
    line = _run_refused(["run", "--scenario", str(scenario)], capsys)
    assert "weight 'goal' = 2e+06 is beyond the limit MAX_WEIGHT = 1e+06" in line


# --- the layout from the terms' declarations ------------------------------------------------------------------------
LEGACY_LAYOUT = (  # the layout before the terms declared their parameters: compiled solvers depend on it
    ("weights", (6,), (0.0, 1e6)),
    ("goal_pos", (3,), (-10.0, 10.0)),
    ("goal_rot", (3, 3), (-1.0 - 1e-6, 1.0 + 1e-6)),
    ("legible_goal", (3,), (-10.0, 10.0)),
    ("other_goals", (2, 3), (-10.0, 10.0)),
    ("object", (3,), (-10.0, 10.0)),
    ("start_ee", (3,), (-10.0, 10.0)),
    ("nominal_ee", (6, 3), (-10.0, 10.0)),
    ("human_means", (6, 11, 3), (-10.0, 10.0)),
    ("human_precisions", (6, 11, 3, 3), (-1e12, 1e12)),
    ("head_sigma", (6,), (1e-6, 1e3)),
    ("human_covs", (6, 11, 3, 3), (-1e12, 1e12)),
    ("human_radii", (11,), (-1e12, 1e12)),
    ("separation", (3,), (-1e12, 1e12)),
    ("separation_spheres", (6, 5, 4), (-1e12, 1e12)),
)


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def test_the_assembled_layout_is_the_legacy_one(ur5):
    """The default spec's layout, assembled from the declarations, has the former order, shapes and ranges."""
    layout = Problem(ur5, ProblemSpec(separation=True)).layout
    assert [(name, shape, layout.range(name)) for name, shape in layout.entries] == list(LEGACY_LAYOUT)
    plain = Problem(ur5, ProblemSpec()).layout
    assert plain.entries == tuple((name, shape) for name, shape, _ in LEGACY_LAYOUT[:11])


def test_a_spec_holds_only_its_terms_parameters(ur5):
    pb = Problem(ur5, ProblemSpec(terms=("distance", "smoothness", "posture"), head=None))
    assert pb.layout.names == (
        "weights", "rest_posture", "start_ee", "nominal_ee", "human_means", "human_precisions", "head_sigma"
    )  # fmt: skip
    assert pb.layout.shape("rest_posture") == (ur5.nq,) and pb.layout.range("rest_posture") == REST_RANGE
    assert pb.parameters[1] is POSTURE.parameters[0]
    task = Task.between(ur5, np.zeros(ur5.nq), np.full(ur5.nq, 0.1))
    values = pb.task_parameters(task)
    assert list(values) == ["rest_posture"] and np.array_equal(values["rest_posture"], task.start)
    full = Problem(ur5, ProblemSpec(n_goals=1)).task_parameters(task)
    assert list(full) == ["goal_pos", "goal_rot", "legible_goal", "other_goals", "object"]
    _, goal_pos, goal_rot = pb.fk(task.target)
    np.testing.assert_array_equal(full["goal_pos"], np.asarray(goal_pos).ravel())
    np.testing.assert_array_equal(full["goal_rot"], np.asarray(goal_rot))
    assert full["other_goals"].shape == (0, 3)


def test_declarations_that_clash_are_refused(ur5, monkeypatch):
    """Two terms may declare one parameter alike (it appears once), never differently; a task value must fit."""
    twin = CostTerm("twin", lambda knot: ca.sumsqr(knot["rest_posture"]), POSTURE.parameters)
    monkeypatch.setitem(TERMS, "twin", twin)
    pb = Problem(ur5, ProblemSpec(terms=("posture", "twin"), head=None))
    assert pb.layout.names.count("rest_posture") == 1
    clash = CostTerm("clash", lambda knot: ca.SX(0), (Parameter("rest_posture", (3,)),))
    monkeypatch.setitem(TERMS, "clash", clash)
    with pytest.raises(ConfigError, match="parameter 'rest_posture' is declared twice, differently"):
        Problem(ur5, ProblemSpec(terms=("posture", "clash"), head=None))
    window = CostTerm("window", lambda knot: ca.SX(0), (Parameter("start_ee", (3,)),))
    monkeypatch.setitem(TERMS, "window", window)
    with pytest.raises(ConfigError, match="parameter 'start_ee' is declared twice, differently"):
        Problem(ur5, ProblemSpec(terms=("window",), head=None))
    short = Parameter("rest_posture", ("nq",), valid=REST_RANGE, from_task=lambda task, fk: task.start[:2])
    monkeypatch.setitem(TERMS, "posture", CostTerm("posture", POSTURE.cost, (short,)))
    pb = Problem(ur5, ProblemSpec(terms=("posture",), head=None))
    task = Task.between(ur5, np.zeros(ur5.nq), np.full(ur5.nq, 0.1))
    with pytest.raises(ConfigError, match=r"parameter 'rest_posture' from the task has shape \(2,\), expected \(6,\)"):
        pb.task_parameters(task)


def test_the_structure_key_sees_a_terms_formula_and_parameters(ur5, monkeypatch):
    spec = ProblemSpec(terms=("posture", "smoothness"), head=None)
    key = Problem(ur5, spec).structure_key()
    assert Problem(ur5, spec).structure_key() == key
    doubled = CostTerm("posture", lambda knot: 2.0 * POSTURE.cost(knot), POSTURE.parameters)
    monkeypatch.setitem(TERMS, "posture", doubled)
    assert Problem(ur5, spec).structure_key() != key


# --- the seventh term plans -------------------------------------------------------------------------------------
POSTURE_SPEC = ProblemSpec(terms=(*TERM_NAMES, "posture"))
START = np.array([0.3412, 0.3242, 0.4986, -1.7535, -0.1711, 2.0346, 1.6803])  # Panda [rad]
TARGET = np.array([-0.3414, 0.3241, -0.4985, -1.7535, 0.1711, 2.0346, -0.1094])


def _posture_step(robot, weight: float):
    """One window of a Panda task with the seventh term at ``weight`` (interpreted solver), and its planner."""
    task = Task.between(robot, START, TARGET, other_goals=np.array([[0.7, -0.2, 0.3], [0.5, 0.3, 0.3]]))
    weights = {**PAPER_WEIGHTS, "posture": weight}
    planner = Planner(robot, UOLA_SKELETON, POSTURE_SPEC, task, weights, codegen=False)
    K, J = POSTURE_SPEC.knots, len(POSTURE_SPEC.human_joints)
    means = np.tile(np.linspace([1.2, 0.5, 0.2], [1.2, 0.5, 1.7], J), (K, 1, 1))  # a person 1.2 m away [m]
    forecast = Forecast(POSTURE_SPEC.dt * np.arange(K), means, np.tile(0.01 * np.eye(3), (K, J, 1, 1)))
    return planner, forecast, planner.step(START, 0.0, forecast)


def test_a_seventh_term_plans_and_its_weight_acts():
    """A planner with the test-only "posture" term solves a window; its weight holds the arm nearer its start; its
    parameter is range-checked by the solver."""
    robot = load_robot("panda")
    planner, forecast, free = _posture_step(robot, 0.0)
    assert free.success and set(free.cost) == set(POSTURE_SPEC.terms) and free.cost["posture"] == 0.0
    _, _, held = _posture_step(robot, 50.0)
    assert held.success and held.cost["posture"] > 0.0
    moved = [float(np.linalg.norm(step.X[-1] - START)) for step in (free, held)]
    assert moved[1] < 0.5 * moved[0], moved
    p = planner.pack(START, 0, forecast.means, forecast.covs)
    p[planner.problem.layout.slice("rest_posture")] = 1e3
    plan = planner.solver.solve(START, p)
    assert not plan.success and plan.status == "invalid_input: parameter 'rest_posture' is NaN or outside [-100, 100]"
    with pytest.raises(ConfigError, match=r"weights must be finite and >= 0, got \{'posture': '2'\}"):
        planner.set_weights({**PAPER_WEIGHTS, "posture": "2"})
    with pytest.raises(ConfigError, match="weight 'posture' = 2e\\+06 is beyond the limit MAX_WEIGHT"):
        planner.set_weights({**PAPER_WEIGHTS, "posture": 2e6})
