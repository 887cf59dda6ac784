"""Tests of casadi_hri.metrics: hand-computable cases and the paper's own numbers (PROTOCOL.md)."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.human.motion import N_JOINTS, joint_index
from casadi_hri.metrics import continuous, paper, paper_files
from casadi_hri.safety.geometry import robot_spheres

PAPER_SCENARIOS = (120, 303, 524, 669)
PAPER_JOINT_START = np.array([-0.72404, -0.34790, 2.83039, -2.54033, 1.33296, 2.75962, 0.85058])
PAPER_JOINT_TARGET = np.array([-0.39022, 1.75010, 0.84033, -0.22925, 2.85069, -1.41703, -0.35669])
PAPER_GOALS = np.array([[0.752, -0.19, 0.089], [0.752, 0.09, -0.089]])
PAPER_TRUE_GOAL = 0
PAPER_DT = 0.25  # [s]
PAPER_LEG = (0.2571164259746831, 0.005980660753268971)  # paper-metrics.txt, "Julia Metrics"
PAPER_NOM = (5.794378189265663, 0.6670710327010289)
SIX_DIGITS = 1e-6
EE_FRAME = "iiwa_link_ee"
IIWA_JOINTS = tuple(f"iiwa_joint_{i}" for i in range(1, 8))


@pytest.fixture(scope="module")
def iiwa(data_dir: Path):
    """Pinocchio model and data of the paper's iiwa14, and a function mapping q (K, 7) to EE positions."""
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromUrdf(str(data_dir / "comoto-paper" / "iiwa14.urdf"))
    data = model.createData()
    frame = model.getFrameId(EE_FRAME)

    def ee_positions(q: np.ndarray) -> np.ndarray:
        positions = []
        for q_k in np.atleast_2d(q):
            pin.framesForwardKinematics(model, data, q_k)
            positions.append(data.oMf[frame].translation.copy())
        return np.array(positions)

    def origins(q: np.ndarray) -> np.ndarray:
        """Joint origins 1..7 plus the EE, shape (F, 8, 3)."""
        frames = []
        for q_k in q:
            pin.framesForwardKinematics(model, data, q_k)
            points = [data.oMi[j].translation.copy() for j in range(1, model.njoints)]
            frames.append(points + [data.oMf[frame].translation.copy()])
        return np.array(frames)

    return model, ee_positions, origins


def _paper_metrics(data_dir: Path, iiwa, clamp_columns: list[int]) -> tuple[list[float], list[float]]:
    model, ee_positions, _ = iiwa
    trajs = paper_files.read_paper_joint_trajs(data_dir / "comoto-paper" / "paper-nmpc-joint-trajs.txt")
    legs, noms = [], []
    for scenario in PAPER_SCENARIOS:
        q = trajs[scenario].copy()
        q[:, clamp_columns] = np.clip(q[:, clamp_columns], -paper.PAPER_CLAMP_LIMIT, paper.PAPER_CLAMP_LIMIT)
        start = paper.clamp_paper_joints(PAPER_JOINT_START, IIWA_JOINTS)
        nominal = np.linspace(start, PAPER_JOINT_TARGET, len(q))
        ee = ee_positions(q)
        legs.append(paper.leg(ee))
        noms.append(paper.nom(ee, ee_positions(nominal)))
    return legs, noms


# ---------------------------------------------------------------- the acceptance test


def test_paper_leg_and_nom_reproduced(data_dir: Path, iiwa) -> None:
    model, _, _ = iiwa
    columns = [model.names.tolist().index(name) - 1 for name in paper.PAPER_CLAMPED_JOINTS]
    assert columns == [1, 3, 5]  # 1-based joints 2, 4, 6
    legs, noms = _paper_metrics(data_dir, iiwa, columns)
    assert continuous.summarize(legs) == pytest.approx(PAPER_LEG, rel=SIX_DIGITS)
    assert continuous.summarize(noms) == pytest.approx(PAPER_NOM, rel=SIX_DIGITS)
    stored = paper_files.read_paper_metrics(data_dir / "comoto-paper" / "paper-metrics.txt")["Julia NMPC"]
    assert continuous.summarize(legs) == pytest.approx(stored["Leg"], rel=SIX_DIGITS)
    assert continuous.summarize(noms) == pytest.approx(stored["Nom"], rel=SIX_DIGITS)


@pytest.mark.parametrize("clamp_columns", [[], [2, 4, 6]], ids=["unclamped", "0-based"])
def test_other_clamp_conventions_miss_the_paper(data_dir: Path, iiwa, clamp_columns: list[int]) -> None:
    legs, _ = _paper_metrics(data_dir, iiwa, clamp_columns)
    assert continuous.summarize(legs)[0] != pytest.approx(PAPER_LEG[0], rel=1e-2)


def test_cartesian_file_is_fk_of_the_stored_knots(data_dir: Path, iiwa) -> None:
    _, ee_positions, _ = iiwa
    text = (data_dir / "comoto-paper" / "paper-cartesian-trajs.txt").read_text()
    julia = text[text.index("Julia 120:") + len("Julia 120:") : text.index("Comoto 120:")]
    points = np.array(ast.literal_eval(julia.strip()))
    q = paper_files.read_paper_joint_trajs(data_dir / "comoto-paper" / "paper-nmpc-joint-trajs.txt")[120]
    np.testing.assert_allclose(ee_positions(q), points[1:], atol=1e-12)
    start = paper.clamp_paper_joints(PAPER_JOINT_START, IIWA_JOINTS)
    np.testing.assert_allclose(ee_positions(start)[0], points[0], atol=1e-5)  # 5-digit joint_start


def test_evaluate_paper_scene(data_dir: Path, iiwa) -> None:
    """Dst and Vis under our paper scene (PROTOCOL.md): human means at k dt, frames at 100 Hz."""
    _, ee_positions, origins = iiwa
    q = paper_files.read_paper_joint_trajs(data_dir / "comoto-paper" / "paper-nmpc-joint-trajs.txt")[120]
    q = paper.clamp_paper_joints(q, IIWA_JOINTS)
    means = np.loadtxt(data_dir / "comoto-paper" / "120-means-fmt.csv", delimiter=",", skiprows=1)
    human = means.reshape(len(means), N_JOINTS, 3)
    knot_times = PAPER_DT * np.arange(len(q))
    times, q_frames, human_frames = paper.evaluation_frames(knot_times, q, PAPER_DT * np.arange(len(human)), human)
    assert len(times) == 1 + round((len(q) - 1) * PAPER_DT * paper.EVALUATION_RATE_HZ)
    nominal = np.linspace(paper.clamp_paper_joints(PAPER_JOINT_START, IIWA_JOINTS), PAPER_JOINT_TARGET, len(q))
    result = paper.evaluate(
        knot_times,
        q,
        ee_positions(q),
        ee_positions(nominal),
        origins(q_frames),
        ee_positions(q_frames),
        human_frames,
        PAPER_GOALS[PAPER_TRUE_GOAL],
        PAPER_GOALS,
        PAPER_TRUE_GOAL,
    )
    values = result.to_dict()
    assert set(values) == {"dst", "vis", "leg", "leg_goal", "nom"}
    assert 0.0 <= values["dst"] <= 1.0 and 0.0 <= values["vis"] <= 1.0 and 0.0 < values["leg_goal"] <= 1.0
    assert values["leg"] == pytest.approx(paper.leg(ee_positions(q)))


# ---------------------------------------------------------------- spheres and separation


def test_robot_spheres_layout() -> None:
    centres, radii = robot_spheres(np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 0.0, 1.0]]))
    assert centres.shape == (40, 3) and radii.shape == (40,)
    np.testing.assert_allclose(centres[:20, 0], np.arange(20) * 0.1)
    np.testing.assert_allclose(centres[20:, 2], np.arange(20) * 0.05)
    np.testing.assert_allclose(radii, 0.15)


def test_separation_of_two_spheres_at_known_distance() -> None:
    human = np.zeros((1, N_JOINTS, 3))  # every human sphere at the origin; the largest has r = 0.20 m
    robot = np.array([[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]])  # nearest robot sphere centred at 1 m
    np.testing.assert_allclose(paper.separation(robot, human), [1.0 - 0.20 - 0.15])


def _naive_separation(robot: np.ndarray, human: np.ndarray) -> float:
    """PROTOCOL.md written out literally: segments by index pair, n and radius per segment."""
    segments = [(0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (4, 6), (4, 7), (7, 8), (8, 9), (9, 10)]
    counts = [20, 20, 10, 20, 10, 20, 20, 20, 20, 10]
    best = math.inf
    for (a, b), n in zip(segments, counts, strict=True):
        radius = 0.20 if (a, b) == (4, 6) else 0.10
        for i in range(n):
            h = human[a] + i * (human[b] - human[a]) / n
            for r_start, r_end in zip(robot[:-1], robot[1:], strict=True):
                for j in range(20):
                    r = r_start + j * (r_end - r_start) / 20
                    best = min(best, float(np.linalg.norm(h - r)) - radius - 0.15)
    return best


def test_separation_matches_naive_loops() -> None:
    rng = np.random.default_rng(0)
    robot = rng.uniform(-1.0, 1.0, (2, 4, 3))
    human = rng.uniform(-1.0, 1.0, (2, N_JOINTS, 3)) + np.array([0.0, 1.0, 0.0])
    expected = [_naive_separation(r, h) for r, h in zip(robot, human, strict=True)]
    np.testing.assert_allclose(paper.separation(robot, human), expected, rtol=1e-12)


def test_separation_rejects_bad_shapes() -> None:
    with pytest.raises(ConfigError, match="expected"):
        paper.separation(np.zeros((2, 3, 3)), np.zeros((3, N_JOINTS, 3)))
    with pytest.raises(ConfigError, match="m >= 2"):
        robot_spheres(np.zeros((1, 3)))
    with pytest.raises(ConfigError, match="expected"):
        paper.separation(np.zeros((2, 3, 2)), np.zeros((2, N_JOINTS, 3)))


# ---------------------------------------------------------------- visibility


def test_visibility_angle_known_values() -> None:
    head = np.zeros((4, 3))
    obj = np.array([1.0, 0.0, 0.0])
    ee = np.array([[2.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 3.0], [-1.0, 0.0, 0.0]])
    np.testing.assert_allclose(paper.visibility_angle(ee, head, obj), [0.0, math.pi / 4, math.pi / 2, math.pi])


def test_visibility_angle_on_the_axis_is_exactly_zero() -> None:
    head = np.array([[0.3, 0.7, 1.6]])
    obj = np.array([0.752, -0.19, 0.089])
    ee = head + 0.5 * (obj - head)
    assert paper.visibility_angle(ee, head, obj)[0] == pytest.approx(0.0, abs=1e-12)


def test_visibility_angle_rejects_degenerate_geometry() -> None:
    with pytest.raises(ConfigError, match="coincides with the head"):
        paper.visibility_angle(np.zeros((1, 3)), np.zeros((1, 3)), np.ones(3))


# ---------------------------------------------------------------- fractions


def test_dst_and_vis_fractions_are_strict() -> None:
    assert paper.dst(np.array([0.1, 0.2, 0.25, 0.5])) == 0.5
    assert paper.vis(np.array([0.0, 1.4, 1.5, 1.0])) == 0.5
    with pytest.raises(ConfigError, match="non-empty"):
        paper.dst(np.array([]))


# ---------------------------------------------------------------- legibility and nominal


def test_leg_straight_path() -> None:
    n_knots, length = 5, 2.0
    path = np.linspace([0.0, 0.0, 0.0], [length, 0.0, 0.0], n_knots)
    assert paper.leg(path) == pytest.approx(1.0 - math.exp(length / (n_knots - 1)))


def test_leg_bent_path() -> None:
    path = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 4.0, 0.0]])  # |g - s| = 5
    # i = 0: exp(5 - 0 - 4), weight 3; i = 1: exp(5 - 3 - 0), weight 2.
    assert paper.leg(path) == pytest.approx(1.0 - (3 * math.e + 2 * math.e**2) / 5)


def test_leg_goal_hand_computed() -> None:
    path = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [1.0, 0.0, 0.0]])
    goals = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    # k = 1: scores (0, -1); k = 2: scores (0, -2).
    expected = 0.5 * (1 / (1 + math.exp(-1)) + 1 / (1 + math.exp(-2)))
    assert paper.leg_goal(path, goals, 0) == pytest.approx(expected)
    assert paper.leg_goal(path, goals[:1], 0) == pytest.approx(1.0)


@pytest.mark.parametrize("true_goal", [2, -1, 0.0, True])
def test_leg_goal_rejects_bad_goal_index(true_goal) -> None:
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    with pytest.raises(ConfigError, match="true_goal"):
        paper.leg_goal(path, np.zeros((2, 3)), true_goal)


def test_leg_needs_two_knots() -> None:
    with pytest.raises(ConfigError, match="at least 2"):
        paper.leg(np.zeros((1, 3)))


def test_nom() -> None:
    path = np.linspace([0.0, 0.0, 0.0], [1.0, 1.0, 0.0], 5)
    assert paper.nom(path, path) == 0.0
    assert paper.nom(path, path + np.array([0.0, 0.0, 0.1])) == pytest.approx(0.5)
    with pytest.raises(ConfigError, match="inconsistent lengths"):
        paper.nom(path, path[:4])


# ---------------------------------------------------------------- latency and summaries


def test_latency_stats() -> None:
    stats = paper.latency_stats([0.001, 0.002, 0.003, 0.004, 0.010])
    assert stats == pytest.approx({"median": 3.0, "p95": 8.8, "max": 10.0, "mean": 4.0})


@pytest.mark.parametrize("latencies", [[], [0.1, -0.1], [math.nan]])
def test_latency_stats_rejects_bad_input(latencies: list[float]) -> None:
    with pytest.raises(ConfigError, match="latenc"):
        paper.latency_stats(latencies)


def test_summarize_uses_population_std() -> None:
    assert continuous.summarize([1.0, 2.0, 3.0, 4.0]) == pytest.approx((2.5, math.sqrt(1.25)))


# ---------------------------------------------------------------- evaluation frames


def test_evaluation_frames_interpolate_linearly() -> None:
    knot_times = np.array([0.0, 0.25, 0.5])
    q_knots = np.array([[0.0], [1.0], [3.0]])
    human = np.zeros((2, N_JOINTS, 3))
    human[1] += 1.0
    times, q, human_frames = paper.evaluation_frames(knot_times, q_knots, np.array([0.0, 0.5]), human)
    assert len(times) == 51 and times[-1] == pytest.approx(0.5)
    np.testing.assert_allclose(q[[0, 10, 25, 30, 50], 0], [0.0, 0.4, 1.0, 1.4, 3.0])
    np.testing.assert_allclose(human_frames[25], np.full((N_JOINTS, 3), 0.5))


def test_evaluation_frames_hold_the_human_outside_its_samples() -> None:
    human = np.zeros((2, N_JOINTS, 3))
    human[1, joint_index("head")] = [0.0, 0.0, 1.0]
    _, _, human_frames = paper.evaluation_frames(np.array([0.0, 0.5]), np.zeros((2, 7)), np.array([0.0, 0.2]), human)
    np.testing.assert_allclose(human_frames[-1], human[1])


@pytest.mark.parametrize(
    ("knot_times", "rate_hz", "match"),
    [(np.array([0.0, 0.0]), 100.0, "strictly increasing"), (np.array([0.0, 1.0]), 0.0, "rate_hz")],
)
def test_evaluation_frames_reject_bad_input(knot_times: np.ndarray, rate_hz: float, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        paper.evaluation_frames(knot_times, np.zeros((2, 7)), np.array([0.0, 1.0]), np.zeros((2, N_JOINTS, 3)), rate_hz)


def test_evaluate_rejects_misaligned_knots() -> None:
    knots = np.zeros((3, 3))
    frames = np.zeros((4, 3))
    with pytest.raises(ConfigError, match="inconsistent lengths"):
        paper.evaluate(
            np.arange(3.0),
            np.zeros((2, 7)),
            knots,
            knots,
            np.zeros((4, 2, 3)),
            frames,
            np.zeros((4, N_JOINTS, 3)),
            np.ones(3),
            np.ones((1, 3)),
            0,
        )


def test_clamp_paper_joints() -> None:
    q = paper.clamp_paper_joints(np.full((2, 7), 3.0), IIWA_JOINTS)
    np.testing.assert_allclose(q[0], [3.0, 2.0594885, 3.0, 2.0594885, 3.0, 2.0594885, 3.0])
    with pytest.raises(ConfigError, match="iiwa_joint_4"):
        paper.clamp_paper_joints(np.zeros(3), ("iiwa_joint_1", "iiwa_joint_2", "iiwa_joint_3"))


# ---------------------------------------------------------------- readers


def test_read_paper_files(data_dir: Path) -> None:
    folder = data_dir / "comoto-paper"
    trajs = paper_files.read_paper_joint_trajs(folder / "paper-nmpc-joint-trajs.txt")
    assert sorted(trajs) == list(PAPER_SCENARIOS)
    assert all(q.shape == (20, 7) for q in trajs.values())
    table = paper_files.read_paper_metrics(folder / "paper-metrics.txt")
    assert table["Julia NMPC"]["Leg"] == (0.2571164259746831, 0.005980660753268971)
    assert table["CoMOTO"]["Dst"] == (0.526, 0.4737532981415538)
    assert set(table["CoMOTO"]) == {"Dst", "Vis", "Leg", "Nom"}
    latencies = paper_files.read_paper_latencies(folder / "paper-latencies-ms.txt")
    assert latencies == {120: 352.0, 303: 329.0, 524: 292.0, 669: 300.0}
    assert np.mean(list(latencies.values())) == pytest.approx(318.25)


METRICS_OK = "Comoto Metrics\n{body}\nJulia Metrics\n{body}\n".format(
    body="\n".join(f"{label}: 1.0 +/- 0.5" for label in paper_files.PAPER_METRICS)
)


@pytest.mark.parametrize(
    ("reader", "text", "match"),
    [
        (paper_files.read_paper_joint_trajs, "120\n", "pairs of lines"),
        (paper_files.read_paper_joint_trajs, "abc\n[[1.0, 2.0]]\n", "scenario number"),
        (paper_files.read_paper_joint_trajs, "120\n[[1.0, 2.0], [3.0]]\n", "line 2"),
        (paper_files.read_paper_joint_trajs, "120\n[[1.0, 2.0]\n", "line 2"),
        (paper_files.read_paper_joint_trajs, "120\n[[1.0]]\n120\n[[1.0]]\n", "twice"),
        (paper_files.read_paper_metrics, "Distance Metric: 1 +/- 2\n", "line 1"),
        (paper_files.read_paper_metrics, "Comoto Metrics\nSpeed Metric: 1 +/- 2\n", "line 2"),
        (paper_files.read_paper_metrics, "Comoto Metrics\nDistance Metric: x +/- 2\n", "numbers"),
        (paper_files.read_paper_metrics, METRICS_OK.replace("Julia Metrics", ""), "repeated"),
        (paper_files.read_paper_metrics, METRICS_OK.split("Julia")[0], "Julia NMPC"),
        (paper_files.read_paper_latencies, "120: 352\n303 329\n", "line 2"),
        (paper_files.read_paper_latencies, "120: -1\n", "line 1"),
        (paper_files.read_paper_latencies, "120: 1\n120: 2\n", "once per scenario"),
        (paper_files.read_paper_latencies, "\n", "no latencies"),
    ],
)
def test_readers_reject_malformed_files(tmp_path: Path, reader, text: str, match: str) -> None:
    path = tmp_path / "file.txt"
    path.write_text(text)
    with pytest.raises(DataFileError, match=match):
        reader(path)


def test_readers_accept_a_well_formed_metrics_file(tmp_path: Path) -> None:
    path = tmp_path / "metrics.txt"
    path.write_text(METRICS_OK)
    assert paper_files.read_paper_metrics(path)["Julia NMPC"]["Nom"] == (1.0, 0.5)


@pytest.mark.parametrize(
    "reader", [paper_files.read_paper_joint_trajs, paper_files.read_paper_metrics, paper_files.read_paper_latencies]
)
def test_readers_report_missing_files(tmp_path: Path, reader) -> None:
    with pytest.raises(DataFileError, match="cannot read"):
        reader(tmp_path / "missing.txt")


# --- the continuous metrics (hand-computable cases) -----------------------------------------------------------
def test_separation_stats_by_hand():
    stats = continuous.separation_stats(np.array([0.3, -0.1, 0.5, 0.1, 0.2]))
    assert stats["min"] == pytest.approx(-0.1)
    assert stats["mean"] == pytest.approx(0.2)
    # sorted -0.1, 0.1, 0.2, 0.3, 0.5: the 5th percentile is 0.2 of the way from -0.1 to 0.1
    assert stats["p5"] == pytest.approx(-0.1 + 0.2 * 0.2)


def test_intrusion_by_hand():
    times = np.linspace(0.0, 1.0, 11)
    assert continuous.intrusion(times, np.full(11, 0.1)) == pytest.approx(0.1)  # 0.1 m for 1 s
    assert continuous.intrusion(times, np.full(11, 0.25)) == 0.0  # never below 0.2 m
    # depth 0.2 - d falls linearly from 0.2 m to 0 over 1 s: a triangle of area 0.1 m·s
    assert continuous.intrusion(times, np.linspace(0.0, 0.2, 11)) == pytest.approx(0.1)
    # only the first 0.5 s below 0.2 m by 0.1 m (frames 0..5 at 0.1 m, then 0.3 m): trapezoids 5 x 0.01 + 0.005
    sep = np.where(times <= 0.5 + 1e-12, 0.1, 0.3)
    assert continuous.intrusion(times, sep) == pytest.approx(0.055)
    assert continuous.intrusion(times, np.full(11, 0.1), threshold=0.3) == pytest.approx(0.2)


def test_gaze_stats_by_hand():
    angles = np.radians([0.0, 10.0, 30.0, 45.0, 90.0])
    stats = continuous.gaze_stats(angles)
    assert stats["mean"] == pytest.approx(np.radians(35.0))
    # sorted, p90 is 0.6 of the way from 45 to 90 degrees
    assert stats["p90"] == pytest.approx(np.radians(45.0 + 0.6 * 45.0))
    assert stats["within_30"] == pytest.approx(3 / 5)  # 30 degrees itself counts as within
    assert stats["within_60"] == pytest.approx(4 / 5)


def test_gaze_stats_of_visibility_angles():
    head = np.zeros((2, 3))
    ee = np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    angles = paper.visibility_angle(ee, head, np.array([2.0, 0.0, 0.0]))  # 0 and 45 degrees
    assert continuous.gaze_stats(angles)["within_30"] == pytest.approx(0.5)


def test_task_time_by_hand():
    times = np.linspace(0.0, 1.0, 11) + 2.0  # frames start at 2 s: the task time counts from there
    goal = np.zeros(3)
    x = np.array([0.5, 0.4, 0.3, 0.2, 0.1, 0.005, 0.02, 0.005, 0.0, 0.0, 0.0])  # leaves once, back at frame 7
    ee = np.column_stack([x, np.zeros(11), np.zeros(11)])
    assert continuous.settle_time(times, ee, goal, 0.01) == pytest.approx(0.7)
    assert continuous.settle_time(times, ee, goal, 0.03) == pytest.approx(0.5)
    assert continuous.settle_time(times, ee, goal, 1.0) == 0.0
    ee_away = ee.copy()
    ee_away[-1, 0] = 0.5
    assert continuous.settle_time(times, ee_away, goal, 0.01) == math.inf


@pytest.mark.parametrize("tolerance", [0.0, -0.1, math.nan])
def test_task_time_rejects_bad_tolerance(tolerance):
    with pytest.raises(ConfigError, match="tolerance"):
        continuous.settle_time(np.array([0.0, 1.0]), np.zeros((2, 3)), np.zeros(3), tolerance)


def test_continuous_metrics_errors():
    with pytest.raises(ConfigError, match="inconsistent lengths"):
        continuous.intrusion(np.array([0.0, 1.0]), np.zeros(3))
    with pytest.raises(ConfigError, match="strictly increasing"):
        continuous.intrusion(np.array([0.0, 0.0]), np.zeros(2))
    with pytest.raises(ConfigError, match="non-empty"):
        continuous.separation_stats(np.array([]))
    with pytest.raises(ConfigError, match="finite"):
        continuous.gaze_stats(np.array([0.1, math.nan]))


def test_continuous_metrics_bundle():
    times = np.linspace(0.0, 1.0, 11)
    ee = np.zeros((11, 3))
    result = continuous.continuous_metrics(times, np.full(11, 0.1), np.full(11, 0.5), ee, np.zeros(3), 0.01)
    assert result.intrusion == pytest.approx(0.1)
    assert result.sep_min == result.sep_mean == result.sep_p5 == pytest.approx(0.1)
    assert result.gaze_mean == pytest.approx(0.5)
    assert result.gaze_within_30 == 1.0 and result.task_time == 0.0
    far = continuous.continuous_metrics(times, np.full(11, 0.1), np.full(11, 0.5), ee + 1.0, np.zeros(3), 0.01)
    assert far.to_dict()["task_time"] is None


def test_clean_success_is_a_success_without_a_frame_in_contact() -> None:
    """Issue 24: a trace that holds the goal succeeds; it succeeds cleanly only if no control frame has the PROTOCOL
    spheres overlapping (separation < 0): a person standing on the arm for 3 frames takes the clean success away."""
    from casadi_hri import load_robot
    from casadi_hri.core.kinematics import forward_kinematics
    from casadi_hri.metrics.run import trace_metrics
    from casadi_hri.safety.filter import SafetyFilter
    from casadi_hri.safety.monitor import MonitorSettings

    robot = load_robot("panda")
    safety = SafetyFilter(robot, forward_kinematics(robot), 0.25, None, MonitorSettings())
    q = np.array([0.0, 0.3, 0.0, -1.8, 0.0, 2.0, 0.8])
    tip = safety.origins(q)[-1]
    times = 0.01 * np.arange(11)
    trace = {"times": times, "q": np.tile(q, (11, 1)), "state": ["normal"] * 11}
    at_goal = lambda q: (0.0, 0.0)  # noqa: E731  (the arm holds the goal pose throughout)

    def person(contact_until: float):
        return lambda t: np.tile(tip if t < contact_until - 1e-9 else tip + [5.0, 0.0, 0.0], (11, 1))

    far = trace_metrics(trace, person(-1.0), safety, at_goal, (0.01, 0.05), 15.0)
    assert far["success"] and far["clean_success"] and far["contact_frames"] == 0
    touched = trace_metrics(trace, person(0.03), safety, at_goal, (0.01, 0.05), 15.0)
    assert touched["success"] and not touched["clean_success"] and touched["contact_frames"] == 3
    late = trace_metrics(trace, person(-1.0), safety, at_goal, (0.01, 0.05), 0.0 - 1e-3)
    assert not late["success"] and not late["clean_success"]
