"""Weight calibration: the authors' formulas by hand, our terms against the NLP, the procedure and its errors."""

import json
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from casadi_hri.cli import main
from casadi_hri.core.costs import TERM_NAMES
from casadi_hri.core.problem import Problem
from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.human.motion import JOINT_NAMES, joint_index
from casadi_hri.planner.planner import Planner
from casadi_hri.sim.scenario import load_scenario
from casadi_hri.studies.calibration import (
    LEGIBILITY_EPS,
    VISIBILITY_EPS,
    Samples,
    _geometry,
    calibrate,
    calibration_scenes,
    our_terms,
    paper_terms,
    scenario_samples,
    term_scale,
)
from casadi_hri.studies.calibration_report import markdown, write_calibration
from casadi_hri.studies.evaluation import with_paper_limits
from casadi_hri.studies.weight_sets import load_weight_set

FEW_SCENES = (101, 102)  # uola/train recordings


@pytest.fixture(scope="module")
def scenario(data_dir):
    return with_paper_limits(load_scenario(f"uola-train-{FEW_SCENES[0]}", data_dir, predictor="cv"))


@pytest.fixture(scope="module")
def few(data_dir):
    return calibrate(data_dir, scenes=FEW_SCENES)


def _one_sample(ee, start_ee, head, covs, step=0, window_knots=6, dt=0.25) -> tuple[Samples, SimpleNamespace]:
    """One hand-made sample; the geometry has a single robot point at the EE and the EE at the goal pose."""
    means = np.zeros((1, len(JOINT_NAMES), 3))
    means[0, joint_index("head")] = head
    samples = Samples(
        q=np.zeros((1, 1)),
        u=np.array([[3.0]]),
        step=np.array([step]),
        window_knots=window_knots,
        dt=dt,
        start_ee=np.array([start_ee], dtype=float),
        nominal_ee=np.array([ee], dtype=float),
        means=means,
        covs=np.broadcast_to(covs, (1, len(JOINT_NAMES), 3, 3)).copy(),
    )
    geometry = SimpleNamespace(
        points=np.array([[ee]], dtype=float),
        ee=np.array([ee], dtype=float),
        rot=np.eye(3)[None],
        goal_pos=np.array([1.0, 0.0, 0.0]),
        goal_rot=np.eye(3),
        goals=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
        object=np.array([1.0, 0.0, 0.0]),
        head=np.array([head], dtype=float),
    )
    return samples, geometry


def test_paper_terms_by_hand():
    ee, head = [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]
    samples, geometry = _one_sample(ee, start_ee=[0.0, 0.0, 0.0], head=head, covs=np.eye(3) * 0.25)
    terms = paper_terms(samples, geometry)
    # distance: all 11 joints at the origin, 1 m from the one robot point, Mahalanobis² 1 / 0.25 = 4 each
    assert terms["distance"][0] == pytest.approx(len(JOINT_NAMES) / 4.0)
    # visibility: EE straight above the head, object along x: 90° (cosine 0 whatever the epsilon)
    assert terms["visibility"][0] == pytest.approx(np.pi / 2)
    # legibility at knot 0 of a 6-knot window: start = origin, x = (0, 0, 1); both goals at the same distances
    window, remaining = 0.25 * 5, 0.25 * 6
    weight = np.exp(1.0 / window**2 - 2.0 / remaining**2)
    assert terms["legibility"][0] == pytest.approx(1.0 - weight / (2 * weight + LEGIBILITY_EPS))
    assert terms["nominal"][0] == 0.0
    assert terms["smoothness"][0] == pytest.approx(9.0)
    # goal: sqrt(2) m away at the goal orientation
    assert terms["goal"][0] == pytest.approx(np.sqrt(2.0))


def test_paper_visibility_on_the_axis_is_the_epsilon_angle():
    samples, geometry = _one_sample([2.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], np.eye(3))
    cosine = 2.0 / (2.0 + VISIBILITY_EPS)  # |a||b| = 1 * 2
    assert paper_terms(samples, geometry)["visibility"][0] == pytest.approx(np.arccos(cosine))


def test_our_terms_equal_the_nlp_terms_on_a_window(scenario):
    samples = scenario_samples(scenario)
    geometry = _geometry(scenario, samples)
    ours = our_terms(scenario, samples, geometry)
    problem = Problem(scenario.robot, scenario.spec)
    weights = dict.fromkeys(TERM_NAMES, 1)
    s = scenario
    planner = Planner(s.robot, s.human_model, s.spec, s.task, weights, s.planning, SimpleNamespace(problem=problem))
    knots = scenario.spec.knots
    window = slice(2 * knots, 3 * knots)  # the third window: it starts at knot 2 * replan_every
    start_knot = 2 * scenario.planning.replan_every
    q, u = samples.q[window], samples.u[window]
    p = planner.pack(q[0], start_knot, samples.means[window], samples.covs[window])
    w = problem.decision.join(q, u[:-1])
    nlp_terms = np.asarray(problem.breakdown(w, p)).ravel()
    for index, term in enumerate(problem.spec.terms):
        assert np.sum(ours[term][window]) == pytest.approx(nlp_terms[index], rel=1e-9, abs=1e-12), term


def test_samples_follow_the_nmpc_windows(scenario):
    samples = scenario_samples(scenario)
    knots, windows = scenario.spec.knots, scenario.sim.windows
    assert len(samples.q) == knots * windows
    np.testing.assert_allclose(samples.q[-1], scenario.task.target, atol=1e-12)  # the last window ends the task
    np.testing.assert_allclose(samples.u[knots - 1], 0.0)  # no control at a window's last knot
    second = samples.q[knots : 2 * knots]
    np.testing.assert_allclose(second[0], samples.q[scenario.planning.replan_every], atol=1e-12)
    assert np.all(np.linalg.eigvalsh(samples.covs) > 0)


def test_calibration_is_the_ratio_of_means_and_deterministic(data_dir, few):
    again = calibrate(data_dir, scenes=FEW_SCENES)
    assert again.scales == few.scales
    for term in TERM_NAMES:
        ratio = few.paper_means[term] / few.ours_means[term] if few.ours_means[term] > 0 else 1.0
        assert few.scales[term] == pytest.approx(ratio)
        assert few.weights[term] == pytest.approx(few.paper_weights[term] * few.scales[term])
    assert few.scales["nominal"] == 1.0 and few.scales["smoothness"] == pytest.approx(1.0, rel=1e-12)
    # σ_head ≈ a few cm: our (1 − cos θ)/σ is much larger than the angle, so the visibility weight shrinks
    assert 0.005 < few.scales["visibility"] < 0.1
    for term in ("distance", "legibility", "goal"):
        assert 0.8 < few.scales[term] < 1.25, term
    assert few.samples["legibility"] < few.samples["distance"]


def test_calibration_scenes_are_usable_train_recordings(data_dir):
    scenes = calibration_scenes(data_dir)
    assert len(scenes) == 189  # of 380: the others stop (padding) less than one knot after the observation
    assert {120, 124}.isdisjoint(scenes) and set(FEW_SCENES) <= set(scenes)


def test_calibrate_refuses_empty_and_unknown_scenes(data_dir):
    with pytest.raises(ConfigError, match="no scene"):
        calibrate(data_dir, scenes=[])
    with pytest.raises(DataFileError, match="unknown UOLA train scene 99999"):
        calibrate(data_dir, scenes=[99999])


def test_term_scale_rules():
    assert term_scale("goal", 3.0, 2.0) == 1.5
    assert term_scale("nominal", 0.0, 0.0) == 1.0
    with pytest.raises(ConfigError, match="'visibility'.*expected"):
        term_scale("visibility", 1.0, 0.0)


def test_scenario_samples_need_fixed_windows(scenario):
    with pytest.raises(ConfigError, match="windows = None"):
        scenario_samples(replace(scenario, sim=replace(scenario.sim, windows=None)))


def test_written_page_names_the_command(few, tmp_path, monkeypatch):
    path = tmp_path / "calibrated_weights.md"
    command = "casadi-hri calibrate --data-dir DATA"
    stored = write_calibration(few, path, command, Path("DATA"), weights_dir=tmp_path / "weights")
    text = path.read_text()
    assert text.startswith("<!-- Made by: casadi-hri calibrate --data-dir DATA (scripts/")
    weight_set = load_weight_set("calibrated", tmp_path / "weights")
    assert stored == tmp_path / "weights" / "calibrated.toml" and weight_set.command == command
    assert weight_set.weights == pytest.approx(few.weights) and weight_set.data_dir == "DATA"
    table_rows = [line for line in text.splitlines() if line.startswith("| ")]
    assert len(table_rows) == 1 + len(TERM_NAMES)
    assert all(line.count("|") == 9 for line in table_rows)  # no stray "|" inside a cell
    payload = json.loads(path.with_suffix(".json").read_text())
    assert payload["schema"] == "casadi_hri.calibration/1" and payload["weights"] == few.weights
    assert markdown(few, command) == text


def test_cli_calibrate_errors_on_a_missing_folder(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["calibrate", "--data-dir", "/nonexistent/data"])
    assert exit_info.value.code == 2
