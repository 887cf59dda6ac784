"""Evaluation: the table writer on fake numbers, the quoted paper columns, the paper limits, one scene end to end."""

import json

import numpy as np
import pytest

from casadi_hri.baselines import nominal
from casadi_hri.cli import main
from casadi_hri.evaluation import (
    CALIBRATED,
    FULL_HORIZON,
    LAT_MEAN,
    LAT_MEDIAN,
    METHODS,
    NMPC,
    NOMINAL,
    PAPER_COLUMNS,
    PAPER_COMOTO,
    PAPER_NMPC,
    PAPER_WEIGHTS,
    MethodEvaluation,
    SceneEvaluation,
    comparison_notes,
    evaluate_result,
    format_cell,
    markdown_table,
    paper_columns,
    paper_table,
    per_scene_note,
    summary_table,
    uola_dev,
    uola_dev_selection,
    weighted,
    with_paper_limits,
)
from casadi_hri.exceptions import ConfigError
from casadi_hri.metrics import PAPER_CLAMP_LIMIT, PAPER_CLAMPED_JOINTS, Metrics, read_paper_metrics
from casadi_hri.scenario import load_scenario


def _fake_method(method: str, value: float, latencies: tuple[float, ...]) -> MethodEvaluation:
    metrics = Metrics(dst=value, vis=value, leg=value, leg_goal=value, nom=10 * value)
    empty = np.zeros(0)
    return MethodEvaluation(method, metrics, latencies, ("Solve_Succeeded",) * len(latencies), 0, empty, empty, empty)


def _fake_scene(name: str, value: float) -> SceneEvaluation:
    methods = {
        NMPC: _fake_method(NMPC, value, (0.010, 0.030, 0.020)),
        FULL_HORIZON: _fake_method(FULL_HORIZON, 2 * value, (0.100,)),
        NOMINAL: _fake_method(NOMINAL, 0.0, ()),
    }
    return SceneEvaluation(name, methods, np.zeros(0), np.zeros((0, 3)), np.zeros((1, 3)))


def test_format_cell_is_mean_and_std_with_the_row_precision():
    assert format_cell("Dst", (0.5, 0.25)) == "0.500 (0.250)"
    assert format_cell("Leg", (0.25711642, 0.0059807)) == "0.2571 (0.0060)"
    assert format_cell(LAT_MEDIAN, None) == "–"


def test_summary_table_is_mean_and_population_std_over_scenes():
    table = summary_table([_fake_scene("a", 0.2), _fake_scene("b", 0.4)])
    assert table["Dst"][NMPC] == pytest.approx((0.3, 0.1))
    assert table["Nom"][FULL_HORIZON] == pytest.approx((6.0, 2.0))
    assert table[LAT_MEDIAN][NMPC] == pytest.approx((20.0, 0.0))  # [ms]
    assert table[LAT_MEAN][FULL_HORIZON] == pytest.approx((100.0, 0.0))
    assert table[LAT_MEDIAN][NOMINAL] is None


def test_summary_table_rejects_no_scenes():
    with pytest.raises(ConfigError, match="no scenes"):
        summary_table([])


def test_markdown_table_on_fake_numbers():
    table = summary_table([_fake_scene("a", 0.2), _fake_scene("b", 0.4)])
    lines = markdown_table(table, METHODS).splitlines()
    assert lines[0] == "| metric | NMPC | Full-horizon | Nominal |"
    assert lines[2] == "| Dst ↑ | 0.300 (0.100) | 0.600 (0.200) | 0.000 (0.000) |"
    assert lines[6] == "| Nom ↓ | 3.000 (1.000) | 6.000 (2.000) | 0.000 (0.000) |"
    assert lines[7] == "| Lat median [ms] ↓ | 20.00 (0.00) | 100.00 (0.00) | – |"


def test_comparison_notes_state_the_numbers():
    table = summary_table([_fake_scene("a", 0.2)])
    nom_note, dst_note = comparison_notes(table)
    assert nom_note == "NMPC Nom 2.000 vs Full-horizon 4.000: no worse."
    assert dst_note == "NMPC Dst 0.200 vs Full-horizon 0.400: lower by 0.200."


def test_per_scene_note_counts_and_names_the_largest_dst_gap():
    note = per_scene_note([_fake_scene("a", 0.2), _fake_scene("b", 0.4)], NMPC, FULL_HORIZON)
    assert note == (
        "Per scene, NMPC vs Full-horizon: Nom no worse in 2/2, Dst no lower in 0/2; largest Dst gap on b: "
        "Dst 0.400 vs 0.800, Nom 4.000 vs 8.000."
    )


def test_paper_columns_are_quoted_from_the_files(data_dir):
    table = paper_columns(data_dir)
    quoted = read_paper_metrics(data_dir / "comoto-paper" / "paper-metrics.txt")
    for column, source in PAPER_COLUMNS.items():
        assert table["Nom"][column] == quoted[source]["Nom"]
    assert table[LAT_MEAN][PAPER_NMPC][0] == pytest.approx(318.25)
    assert table[LAT_MEAN][PAPER_COMOTO] is None
    assert table["Leg-goal"][PAPER_NMPC] is None


def test_with_paper_limits_tightens_joints_2_4_6_and_clamps_the_start(data_dir):
    scenario = with_paper_limits(load_scenario("paper-120", data_dir))
    robot = scenario.robot
    for name in PAPER_CLAMPED_JOINTS:
        index = robot.joint_names.index(name)
        assert robot.lower[index] == -PAPER_CLAMP_LIMIT and robot.upper[index] == PAPER_CLAMP_LIMIT
        assert abs(scenario.task.start[index]) <= PAPER_CLAMP_LIMIT
    assert scenario.task.start[robot.joint_names.index("iiwa_joint_4")] == -PAPER_CLAMP_LIMIT


def test_with_paper_limits_leaves_other_robots_alone():
    scenario = load_scenario("default")
    assert with_paper_limits(scenario) is scenario


def test_the_nominal_scores_nom_zero(data_dir):
    scenario = with_paper_limits(load_scenario("paper-303", data_dir))
    evaluation = evaluate_result(NOMINAL, nominal(scenario), scenario)
    assert evaluation.metrics.nom == pytest.approx(0.0, abs=1e-12)
    assert evaluation.latencies == ()
    assert len(evaluation.separation) == len(evaluation.frame_times) == 476  # 4.75 s at 100 Hz


def test_uola_selection_skips_short_recordings_with_a_reason(data_dir):
    usable, skipped = uola_dev_selection(data_dir, "gmr")
    assert {3000, 3001, 1} <= set(skipped)
    assert "61 rows" in skipped[3000]
    assert {120, 303, 524, 669} <= set(usable)


def test_uola_dev_rejects_bad_jobs_and_unusable_scenes(data_dir, tmp_path):
    with pytest.raises(ConfigError, match="jobs"):
        uola_dev(data_dir, tmp_path, jobs=0)
    with pytest.raises(ConfigError, match="not usable"):
        uola_dev(data_dir, tmp_path, predictor="recorded", scenes=[3000])


def test_paper_table_end_to_end_on_one_scene(data_dir, tmp_path):
    table = paper_table(data_dir, tmp_path, compiled=False, scenes=(120,), log=lambda _: None)
    text = (tmp_path / "paper_table.md").read_text()
    assert text.startswith("<!-- Made by: casadi-hri eval --paper")
    assert (
        "| NMPC (paper weights) | NMPC (calibrated) | Full-horizon (paper weights) | Full-horizon (calibrated) |"
        in text
    )
    assert "| Nominal | Paper NMPC (quoted) | Paper CoMOTO (quoted) |" in text
    assert "318 ms" in text and "Machine:" in text
    payload = json.loads((tmp_path / "paper_table.json").read_text())
    assert payload["schema"] == "casadi_hri.eval/1"
    assert payload["table"]["Nom"][NOMINAL]["mean"] == pytest.approx(0.0, abs=1e-12)
    assert (
        table["Dst"][weighted(NMPC, CALIBRATED)] is not None and table["Dst"][weighted(NMPC, PAPER_WEIGHTS)] is not None
    )
    assert payload["weights"][CALIBRATED]["visibility"] < payload["weights"][PAPER_WEIGHTS]["visibility"]
    assert (tmp_path / "paper_spider.png").is_file() and (tmp_path / "paper_120.png").is_file()


def test_uola_dev_end_to_end_on_one_scene(data_dir, tmp_path):
    table = uola_dev(data_dir, tmp_path, predictor="recorded", compiled=False, scenes=[120], log=lambda _: None)
    text = (tmp_path / "uola_dev.md").read_text()
    assert "uola-3000: 61 rows" in text
    assert table["Nom"][NOMINAL][0] == pytest.approx(0.0, abs=1e-12)
    assert (tmp_path / "uola_dev.png").is_file()


def test_cli_eval_needs_a_data_folder(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["eval", "--paper", "--data-dir", "/nonexistent/data"])
    assert exit_info.value.code == 2
    assert "does not exist" in capsys.readouterr().err
