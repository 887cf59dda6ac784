"""The separation rows screened from PROTOCOL's body spheres (``ProblemSpec.body_spheres``): the candidates cover the
body that contact is scored on, so a plan the rows clear is free of contact by PROTOCOL.md's separation."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.core.screening import SphereScreen
from casadi_hri.core.separation import candidate_spheres, screen_values
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import ARM4, UOLA_SKELETON
from casadi_hri.safety.geometry import sphere_separation

ROOT = Path(__file__).resolve().parents[1]
ROBOT = load_robot("panda")
BODY = UOLA_SKELETON.body_spheres(UOLA_SKELETON.points)
FK = Problem(ROBOT, ProblemSpec()).fk


def _margin_function(body: tuple) -> ca.Function:
    """(q, person (3, J)) -> every candidate's margin min_i h_ij [m], zero covariance and d_min = 0."""
    q, means = ca.SX.sym("q", ROBOT.nq), ca.SX.sym("means", 3, len(UOLA_SKELETON.points))
    points = FK(q)[0]
    lengths = Problem(ROBOT, ProblemSpec())._axis_lengths()
    covs, radii = ca.DM.zeros(9, means.shape[1]), ca.DM(UOLA_SKELETON.radii)
    candidates = candidate_spheres(body, means, covs, radii)[:3]
    margins, _ = screen_values(points, ROBOT.body_radius, lengths, *candidates, ca.DM([0.0, 1.645, 1000.0]))
    return ca.Function("margins", [q, means], [margins])


def _points(q: np.ndarray) -> np.ndarray:
    return np.asarray(FK(q)[0]).T


def test_the_body_spheres_are_protocols_spheres() -> None:
    centres, radii = UOLA_SKELETON.spheres(np.random.default_rng(0).normal(size=(11, 3)))
    assert len(BODY) == len(radii) == 170
    np.testing.assert_array_equal([r for *_, r in BODY], radii)


def test_rows_that_clear_every_body_sphere_mean_no_contact_by_protocol() -> None:
    """Capsules of radius 0.15 m contain PROTOCOL's 0.15 m robot spheres, and the candidates are its human spheres:
    a non-negative smallest margin implies a non-negative PROTOCOL separation (on 300 random poses, many in contact);
    the joint spheres alone miss contacts between the joints."""
    rng = np.random.default_rng(1)
    with_body, with_points = _margin_function(BODY), _margin_function(())
    base = np.array([[0.5, 0.0, 0.4]]) + 0.25 * rng.normal(size=(11, 3))
    missed_by_points = 0
    for _ in range(300):
        q = ROBOT.lower + (ROBOT.upper - ROBOT.lower) * rng.random(ROBOT.nq)
        person = base + 0.2 * rng.normal(size=(11, 3))
        centres, radii = UOLA_SKELETON.spheres(person)
        protocol = sphere_separation(_points(q), centres, radii)
        body = float(with_body(q, person.T).full().min())
        points = float(with_points(q, person.T).full().min())
        assert body < 0 or protocol >= -1e-12, (body, protocol)
        missed_by_points += points >= 0 > protocol
    assert missed_by_points > 0  # what the body spheres add


def test_the_screen_keeps_k_rows_of_170_candidates() -> None:
    spec = ProblemSpec(separation=True, body_spheres=BODY)
    problem = Problem(ROBOT, spec)
    assert (problem.n_candidates, problem.n_spheres) == (170, 5)
    screen = SphereScreen(problem, problem.screen_function)
    assert screen._J == 170
    assert problem.structure_key() != Problem(ROBOT, ProblemSpec(separation=True)).structure_key()
    assert (
        Problem(ROBOT, ProblemSpec(body_spheres=BODY)).structure_key() == Problem(ROBOT, ProblemSpec()).structure_key()
    )


@pytest.mark.parametrize(
    "body", [((0, 11, 0.5, 0.1),), ((0, 1, 1.5, 0.1),), ((0, 1, 0.5, -0.1),), ((True, 1, 0.5, 0.1),), 5, (("a",),)]
)
def test_bad_body_spheres_are_one_config_error(body) -> None:
    with pytest.raises(ConfigError, match="body_spheres"):
        ProblemSpec(body_spheres=body)


def test_a_model_whose_segments_are_not_predicted_says_which_points() -> None:
    with pytest.raises(ConfigError, match="need the point"):
        UOLA_SKELETON.body_spheres(ARM4.points)


def test_a_scenario_turns_them_on_from_its_planner_table(tmp_path) -> None:
    from casadi_hri.sim.scenario import load_scenario

    text = (ROOT / "models" / "scenarios" / "default.toml").read_text()
    path = tmp_path / "bodied.toml"
    path.write_text(text.replace("[planner]\n", "[planner]\nssm = true\nbody_spheres = true\n", 1))
    spec = load_scenario(str(path)).spec
    assert spec.ssm and spec.body_spheres == BODY
    assert load_scenario("default").spec.body_spheres == ()
    path.write_text(text.replace("[planner]\n", '[planner]\nbody_spheres = "yes"\n', 1))
    with pytest.raises(ConfigError, match="body_spheres"):
        load_scenario(str(path))
