"""Tests of casadi_hri.human.motion: skeleton, spheres, data readers and writers, synthetic reach."""

from pathlib import Path

import numpy as np
import pytest

from casadi_hri.exceptions import ConfigError, CovarianceError, DataFileError
from casadi_hri.human.model import UOLA_SKELETON
from casadi_hri.human.motion import (
    ARM_JOINT_NAMES,
    DEFAULT_STATION,
    JOINT_NAMES,
    SEGMENTS,
    HumanMotion,
    StoredPrediction,
    complete_covariances,
    complete_skeleton,
    human_spheres,
    joint_index,
    load_uola_scene,
    read_fmt_prediction,
    read_uola_prediction,
    read_uola_recording,
    uola_dev_scenes,
    uola_train_files,
    write_fmt_prediction,
    write_uola_prediction,
    write_uola_recording,
)
from casadi_hri.human.synthetic import minimum_jerk_reach

PAPER_SCENARIOS = (120, 303, 524, 669)
N_DEV_SCENES = 34


def _fmt_pair(data_dir: Path, scenario: int) -> tuple[Path, Path]:
    folder = data_dir / "comoto-paper"
    return folder / f"{scenario}-means-fmt.csv", folder / f"{scenario}-vars-fmt.csv"


def _random_spd(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    factor = rng.normal(size=(*shape, 3, 3)) * 0.05
    return factor @ np.swapaxes(factor, -1, -2) + 1e-4 * np.eye(3)


def test_joint_index_and_unknown_name():
    assert joint_index("right_palm") == 3
    assert [joint_index(name) for name in JOINT_NAMES] == list(range(11))
    with pytest.raises(ConfigError, match="unknown human joint 'nose'; expected one of right_shoulder"):
        joint_index("nose")


def test_complete_skeleton_offsets_from_readme():
    arm = np.random.default_rng(0).normal(size=(2, 4, 3))
    joints = complete_skeleton(arm)
    assert joints.shape == (2, 11, 3)
    np.testing.assert_array_equal(joints[:, :4], arm)
    shoulder = arm[:, 0]
    expected = {
        "neck": shoulder + [0.2, 0, 0],
        "head": shoulder + [0.2, 0, 0.15],
        "torso": shoulder + [0.2, 0, -0.6],
        "left_shoulder": shoulder + [0.4, 0, 0],
        "left_elbow": shoulder + [0.4, 0, -0.3],
        "left_wrist": shoulder + [0.4, 0, -0.6],
        "left_palm": shoulder + [0.4, 0, -0.7],
    }
    for name, position in expected.items():
        np.testing.assert_allclose(joints[:, joint_index(name)], position, atol=1e-12)
    with pytest.raises(ConfigError, match=r"arm joints has shape \(5, 3\); expected \(..., 4, 3\)"):
        complete_skeleton(np.zeros((5, 3)))


def test_complete_covariances_carry_the_shoulder():
    covs = _random_spd(np.random.default_rng(1), (3, 4))
    full = complete_covariances(covs)
    assert full.shape == (3, 11, 3, 3)
    for name in JOINT_NAMES[4:]:
        np.testing.assert_array_equal(full[:, joint_index(name)], covs[:, 0])


def test_sphere_model_counts_and_radii():
    joints = complete_skeleton(np.random.default_rng(2).normal(size=(5, 4, 3)))
    centres, radii = human_spheres(joints)
    # PROTOCOL.md: 20+20+10+20+10+20+20+20+20+10 = 170 spheres (the brief's "180" does not match these counts).
    assert centres.shape == (5, 170, 3) and radii.shape == (170,)
    torso = slice(80, 100)  # the sixth segment, neck-torso, after 20+20+10+20+10 spheres
    assert SEGMENTS[5] == ("neck", "torso")
    np.testing.assert_array_equal(radii[torso], 0.2)
    assert np.sum(radii == 0.1) == 150
    np.testing.assert_allclose(centres[:, 0], joints[:, joint_index("right_shoulder")])
    neck, torso_joint = joints[:, joint_index("neck")], joints[:, joint_index("torso")]
    np.testing.assert_allclose(centres[:, 81], neck + (torso_joint - neck) / 20)


def test_sphere_centres_are_the_segment_formula_exactly():
    """The gathered sphere model (made once per model) is start + (i / n) (end - start), segment by segment, to the
    bit, and its radii array is the caller's own."""
    joints = np.random.default_rng(3).normal(size=(4, 11, 3))
    expected = []
    for a, b, n, _ in UOLA_SKELETON.segments:
        start, end = joints[:, UOLA_SKELETON.index(a)], joints[:, UOLA_SKELETON.index(b)]
        expected.append(start[:, None, :] + (np.arange(n) / n)[:, None] * (end - start)[:, None, :])
    centres, radii = UOLA_SKELETON.spheres(joints)
    assert np.array_equal(centres, np.concatenate(expected, axis=1))
    radii[:] = -1.0
    assert np.all(UOLA_SKELETON.sphere_radii() > 0)


def test_fmt_files_load_and_are_rigid(data_dir):
    for scenario in PAPER_SCENARIOS:
        prediction = read_fmt_prediction(*_fmt_pair(data_dir, scenario))
        assert prediction.means.shape == (20, 11, 3) and prediction.covs.shape == (20, 11, 3, 3)
        np.testing.assert_allclose(prediction.times, 0.25 * np.arange(20))
        # The stored skeleton is the rigid completion of its arm (data/README.md).
        np.testing.assert_allclose(prediction.means, complete_skeleton(prediction.means[:, :4]), atol=1e-9)
        np.testing.assert_allclose(prediction.covs, complete_covariances(prediction.covs[:, :4]))


def test_all_dev_scenes_load(data_dir):
    scenes = uola_dev_scenes(data_dir)
    assert len(scenes) == N_DEV_SCENES and set(PAPER_SCENARIOS) <= set(scenes)
    for scene_id in scenes:
        scene = load_uola_scene(data_dir, scene_id)
        np.testing.assert_allclose(scene.motion.joints[0, 0], DEFAULT_STATION, atol=1e-12)
        assert np.all(np.isfinite(scene.motion.joints))
        assert (scene.prediction is None) == bool(scene.prediction_issue)
        if scene.prediction is not None:
            assert np.all(np.linalg.eigvalsh(scene.prediction.covs) > 0)
    paper = load_uola_scene(data_dir, 303)
    assert paper.observed_until == pytest.approx(0.99)
    np.testing.assert_allclose(paper.prediction.times[:2], [0.99, 1.09])
    # Row 0 of the stored prediction is the last observed frame (4-decimal rounding in the file).
    np.testing.assert_allclose(paper.prediction.means[0], paper.motion.joints[99], atol=2e-4)
    assert "predvar_101.csv: row 1, joint right_shoulder" in load_uola_scene(data_dir, 101).prediction_issue
    with pytest.raises(DataFileError, match="unknown UOLA dev scene 7; expected one of"):
        load_uola_scene(data_dir, 7)


def test_train_files_sampled_load(data_dir):
    files = uola_train_files(data_dir)
    assert len(files) == 380
    for path in files[::19]:
        arm = read_uola_recording(path)
        assert arm.ndim == 3 and arm.shape[1:] == (4, 3) and np.all(np.isfinite(arm))


def test_fmt_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    arm = rng.normal(size=(4, 4, 3))
    prediction = StoredPrediction(
        times=0.25 * np.arange(4), means=complete_skeleton(arm), covs=complete_covariances(_random_spd(rng, (4, 4)))
    )
    means_csv, vars_csv = tmp_path / "m.csv", tmp_path / "v.csv"
    write_fmt_prediction(prediction, means_csv, vars_csv)
    assert means_csv.read_text().startswith("right_shoulderx,right_shouldery")
    back = read_fmt_prediction(means_csv, vars_csv)
    np.testing.assert_array_equal(back.means, prediction.means)
    np.testing.assert_array_equal(back.covs, prediction.covs)
    np.testing.assert_array_equal(back.times, prediction.times)


def test_uola_round_trips(tmp_path):
    rng = np.random.default_rng(4)
    arm = rng.normal(size=(7, 4, 3))
    write_uola_recording(tmp_path / "traj.csv", arm)
    np.testing.assert_array_equal(read_uola_recording(tmp_path / "traj.csv"), arm)
    covs = _random_spd(rng, (5, 4))
    write_uola_prediction(tmp_path / "pred.csv", tmp_path / "predvar.csv", arm[:5], covs)
    means, back = read_uola_prediction(tmp_path / "pred.csv", tmp_path / "predvar.csv")
    np.testing.assert_array_equal(means, arm[:5])
    np.testing.assert_array_equal(back, covs)


def _copy_lines(source: Path, target: Path, edit) -> Path:
    lines = source.read_text().splitlines()
    target.write_text("\n".join(edit(lines)) + "\n")
    return target


def test_corrupted_recordings_fail_with_their_own_message(data_dir, tmp_path):
    source = data_dir / "uola" / "dev" / "traj_303.csv"

    def drop_column(lines):
        lines[2] = ",".join(lines[2].split(",")[:-1])
        return lines

    def nan_elbow(lines):
        fields = lines[4].split(",")
        fields[4] = "nan"
        lines[4] = ",".join(fields)
        return lines

    bad = _copy_lines(source, tmp_path / "columns.csv", drop_column)
    with pytest.raises(DataFileError, match=r"columns.csv: row 3 has 11 columns; expected 12"):
        read_uola_recording(bad)
    bad = _copy_lines(source, tmp_path / "nan.csv", nan_elbow)
    with pytest.raises(DataFileError, match=r"nan.csv: row 5, joint right_elbow: non-finite value 'nan'"):
        read_uola_recording(bad)
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(DataFileError, match=r"empty.csv: empty file; expected rows of 12 numbers"):
        read_uola_recording(tmp_path / "empty.csv")
    with pytest.raises(DataFileError, match=r"missing.csv: file not found"):
        read_uola_recording(tmp_path / "missing.csv")


def test_corrupted_covariances_fail_with_their_own_message(data_dir, tmp_path):
    means_csv, vars_csv = _fmt_pair(data_dir, 120)
    wrist = joint_index("right_wrist")

    def edit_wrist(values):
        def edit(lines):
            fields = lines[1].split(",")
            for offset, value in values.items():
                fields[9 * wrist + offset] = value
            lines[1] = ",".join(fields)
            return lines

        return edit

    asymmetric = _copy_lines(vars_csv, tmp_path / "asym.csv", edit_wrist({1: "0.5"}))
    with pytest.raises(CovarianceError, match=r"asym.csv: row 2, joint right_wrist: covariance not symmetric"):
        read_fmt_prediction(means_csv, asymmetric)
    negative = _copy_lines(vars_csv, tmp_path / "npd.csv", edit_wrist({0: "-1.0"}))
    with pytest.raises(CovarianceError, match=r"npd.csv: row 2, joint right_wrist: covariance not positive definite"):
        read_fmt_prediction(means_csv, negative)
    short = _copy_lines(vars_csv, tmp_path / "short.csv", lambda lines: lines[:-1])
    with pytest.raises(DataFileError, match=r"short.csv: 19 rows; expected 20"):
        read_fmt_prediction(means_csv, short)
    dev = data_dir / "uola" / "dev"
    with pytest.raises(CovarianceError, match=r"predvar_102.csv: row 1, joint right_shoulder: covariance not positive"):
        read_uola_prediction(dev / "pred_102.csv", dev / "predvar_102.csv")


def test_minimum_jerk_reach():
    times = np.linspace(0.0, 2.0, 201)
    start, end, shoulder = np.array([0.25, 0.45, 1.1]), np.array([0.45, 0.45, 1.2]), np.array([0.19, 0.72, 1.48])
    motion = minimum_jerk_reach(start, end, shoulder, t0=0.5, duration=1.0, times=times)
    assert isinstance(motion, HumanMotion) and motion.joints.shape == (201, 11, 3)
    palm, wrist = motion.joints[:, joint_index("right_palm")], motion.joints[:, joint_index("right_wrist")]
    elbow = motion.joints[:, joint_index("right_elbow")]
    np.testing.assert_allclose(palm[times <= 0.5], np.broadcast_to(start, palm[times <= 0.5].shape))
    np.testing.assert_allclose(palm[times >= 1.5], np.broadcast_to(end, palm[times >= 1.5].shape), atol=1e-12)
    np.testing.assert_allclose(palm[100], (start + end) / 2, atol=1e-12)  # min-jerk is symmetric in time
    np.testing.assert_allclose(np.linalg.norm(palm - wrist, axis=1), 0.1)
    np.testing.assert_allclose(np.linalg.norm(elbow - shoulder, axis=1), 0.3)
    np.testing.assert_allclose(np.linalg.norm(elbow - wrist, axis=1), 0.3)
    assert np.all(elbow[:, 2] < np.maximum(shoulder[2], wrist[:, 2]))
    assert len(ARM_JOINT_NAMES) == 4
    far = minimum_jerk_reach(start, np.array([1.2, 0.45, 1.2]), shoulder, 0.0, 1.0, times).joints[-1]
    np.testing.assert_allclose(np.linalg.norm(far[1] - far[0]), 0.3)  # out of reach: straight arm
    np.testing.assert_allclose(np.cross(far[1] - far[0], far[2] - far[0]), 0.0, atol=1e-12)
    with pytest.raises(ConfigError, match="reach duration 0.0; expected > 0"):
        minimum_jerk_reach(start, end, shoulder, 0.0, 0.0, times)
    with pytest.raises(ConfigError, match="equals end_palm"):
        minimum_jerk_reach(start, start, shoulder, 0.0, 1.0, times)


def test_recorded_rows_and_jumps():
    from casadi_hri.human.motion import jump_rows, recorded_rows

    arm = np.zeros((6, 4, 3))
    assert recorded_rows(arm) == 0  # frozen
    arm[1:, 0, 0] = 0.1
    arm[3:, 0, 0] = 0.9  # a 0.8 m jump at row 3, then padding
    assert recorded_rows(arm) == 4
    np.testing.assert_array_equal(jump_rows(arm), [3])


def test_a_covariance_whose_symmetric_part_is_not_positive_definite_is_refused():
    """Symmetric within the tolerance and positive definite by a Cholesky of its lower triangle alone, but its
    symmetric part (what the planner uses) has a negative eigenvalue: the case hypothesis found by mutating a file."""
    from casadi_hri.human.csv_tables import SYMMETRY_TOLERANCE, check_covariances

    delta = SYMMETRY_TOLERANCE / 4
    cov = np.diag([1.0, delta**2 / 2, 1.0])
    cov[0, 1] = 2 * delta  # upper triangle only: the lower triangle says diag(1, delta^2 / 2, 1)
    np.linalg.cholesky(cov)  # numpy reads the lower triangle: it passes
    assert np.linalg.eigvalsh(0.5 * (cov + cov.T))[0] < 0
    with pytest.raises(CovarianceError, match=r"v.csv: row 1, joint a: covariance not positive definite"):
        check_covariances(cov[None, None], Path("v.csv"), 1, ["a"])
