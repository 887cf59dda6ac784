"""Evaluation: the table writer on fake numbers, the quoted paper columns, the paper limits, one scene end to end."""

import json
from dataclasses import replace

import numpy as np
import pytest

from casadi_hri import provenance
from casadi_hri.cli import main
from casadi_hri.core.solver import SolverOptions
from casadi_hri.exceptions import ConfigError
from casadi_hri.metrics.continuous import ContinuousMetrics
from casadi_hri.metrics.paper import PAPER_CLAMP_LIMIT, PAPER_CLAMPED_JOINTS, Metrics
from casadi_hri.metrics.paper_files import read_paper_metrics
from casadi_hri.sim.scenario import load_scenario
from casadi_hri.studies.baselines import nominal
from casadi_hri.studies.diagnostics import diagnose, diagnostic_notes
from casadi_hri.studies.evaluation import (
    PlannerCache,
    evaluate_scene,
    paper_table,
    uola_dev,
    uola_dev_selection,
    with_paper_limits,
)
from casadi_hri.studies.report import comparison_notes, format_cell, markdown_table, per_scene_note, truncated_note
from casadi_hri.studies.scoring import (
    LAT_MEAN,
    LAT_MEDIAN,
    PAPER_COLUMNS,
    PAPER_COMOTO,
    PAPER_NMPC,
    MethodEvaluation,
    SceneEvaluation,
    discriminating_rows,
    evaluate_result,
    missing_notes,
    paper_columns,
    summary_table,
)
from casadi_hri.studies.variants import (
    CALIBRATED_NOMINAL,
    DEFAULT_WEIGHT_SETS,
    FULL_HORIZON,
    METHODS,
    NMPC,
    NOMINAL,
    PAPER_METHODS,
    PAPER_WEIGHTS,
    Variant,
    check_variants,
    load_weight_sets,
    paper_variants,
    variant_columns,
    weighted,
)
from casadi_hri.studies.weight_sets import CALIBRATED

_CONTINUOUS = ContinuousMetrics(0.1, 0.2, 0.15, 0.01, 0.3, 0.5, 0.8, 1.0, 4.0)


def _fake_method(method: str, value: float, latencies: tuple[float, ...]) -> MethodEvaluation:
    metrics = Metrics(dst=value, vis=value, leg=value, leg_goal=value, nom=10 * value)
    empty = np.zeros(0)
    return MethodEvaluation(
        method, metrics, _CONTINUOUS, latencies, ("Solve_Succeeded",) * len(latencies), 0, *[empty] * 8, (), ()
    )


def _drift_method(drift: float, window_smoothness: tuple[float, ...]) -> MethodEvaluation:
    """A hand-made 6-knot trajectory (dt 1 s): EE 0.1 m off the nominal at every knot, joint offset ``drift`` [rad],
    3/4 of it in the null space; separation 0.3 m (safe) before t = 3 s and 0.1 m after; windows at knots 0, 2, 3."""
    metrics = Metrics(dst=0.5, vis=1.0, leg=0.3, leg_goal=0.5, nom=0.6)
    frame_times = np.linspace(0.0, 5.0, 11)
    return MethodEvaluation(
        method="fake",
        metrics=metrics,
        continuous=_CONTINUOUS,
        latencies=(0.01,) * len(window_smoothness),
        statuses=("Solve_Succeeded",) * len(window_smoothness),
        fallbacks=0,
        frame_times=frame_times,
        separation=np.where(frame_times < 3.0, 0.3, 0.1),
        ee_knots=np.zeros((6, 3)),
        knot_times=np.arange(6.0),
        joint_drift=np.full(6, drift),
        null_drift=np.full(6, 0.75 * drift),
        ee_drift=np.full(6, 0.1),
        smoothness=np.array([1.0, 1.0, 1.0, 4.0, 6.0]),
        window_knots=(0, 2, 3)[-len(window_smoothness) :],
        window_smoothness=window_smoothness,
    )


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
    assert lines[7] == "| Sep min [m] ↑ | 0.100 (0.000) | 0.100 (0.000) | 0.100 (0.000) |"
    assert lines[10] == "| Intrusion [m·s] ↓ | 0.0100 (0.0000) | 0.0100 (0.0000) | 0.0100 (0.0000) |"
    assert lines[16] == "| Lat median [ms] ↓ | 20.00 (0.00) | 100.00 (0.00) | – |"


def test_every_missing_cell_is_explained_under_the_table():
    """Issue 24: each "–" of the summary table has a footnote: the Nominal's latency (no planning call), a task time
    some scene never reached (named), the paper's unreported rows; none when nothing is missing."""
    never = replace(_fake_scene("uola-3008", 0.4), methods=dict(_fake_scene("uola-3008", 0.4).methods))
    never.methods[FULL_HORIZON] = replace(
        never.methods[FULL_HORIZON], continuous=replace(_CONTINUOUS, task_time=float("inf"))
    )
    scenes = [_fake_scene("a", 0.2), never]
    table = summary_table(scenes)
    assert table["Task time [s]"][FULL_HORIZON] is None
    notes = missing_notes(table, METHODS, scenes)
    assert notes[0] == "" and notes[2] == ""  # paragraphs, not rows of the table above
    assert "– Lat median [ms], Lat mean [ms] in Nominal: no planning call (a fixed joint line: no latency)." in notes
    assert (
        "– Task time [s] in Full-horizon: the goal was not held within the tolerance on uola-3008; a mean over the "
        "scenes needs every scene." in notes
    )
    assert missing_notes(summary_table([_fake_scene("a", 0.2)]), [NMPC, FULL_HORIZON], scenes[:1]) == []


def test_missing_paper_cells_say_the_paper_does_not_report_them(data_dir):
    quoted = paper_columns(data_dir)
    text = "\n".join(missing_notes(quoted, list(PAPER_COLUMNS), []))
    assert "Leg-goal, Sep min [m]" in text
    assert f"Task time [s] in {PAPER_NMPC} and {PAPER_COMOTO}: not in the paper's Table I" in text
    assert f"Lat median [ms] in {PAPER_NMPC}: paper-latencies-ms.txt does not say" in text
    assert f"Lat median [ms], Lat mean [ms] in {PAPER_COMOTO}: the execution times" in text
    assert text.count("–") == 3  # one per reason: not quoted (both columns), mean or median, no unit


def test_the_count_of_plans_the_filter_cut_short():
    scene = _fake_scene("uola-3008", 0.2)
    status = "truncated: Solve_Succeeded; the safety filter held the plan at knot 12 of 19 (...)"
    scene.methods[FULL_HORIZON] = replace(scene.methods[FULL_HORIZON], statuses=(status,))
    assert scene.methods[FULL_HORIZON].truncated == 1 and scene.methods[NMPC].truncated == 0
    assert truncated_note([scene], METHODS) == "cut short by the safety filter: 1 (Full-horizon on uola-3008)"
    assert truncated_note([_fake_scene("a", 0.2)], METHODS) == "cut short by the safety filter: 0"


def test_discriminating_rows_leave_out_what_is_equal_everywhere():
    scenes = [_fake_scene("a", 0.2), _fake_scene("b", 0.4)]
    # the fake methods share the continuous metrics: only the paper rows differ between them
    assert discriminating_rows(scenes, METHODS) == ["Dst", "Vis", "Leg", "Leg-goal", "Nom"]
    assert discriminating_rows(scenes, [NMPC]) == []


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


def test_diagnose_splits_at_the_knot_by_hand():
    diagnostic = diagnose(_drift_method(2.0, (1.0, 3.0, 20.0)), knot=3)
    assert diagnostic.knot == 3
    assert (diagnostic.joint_drift, diagnostic.null_drift, diagnostic.ee_drift) == (2.0, 1.5, 0.1)
    assert diagnostic.nom_before == pytest.approx(0.3) and diagnostic.nom_last == pytest.approx(0.3)
    assert (diagnostic.dst_before, diagnostic.dst_last) == (1.0, 0.0)  # frames t < 3 s are safe, t >= 3 s not
    assert (diagnostic.smoothness_before, diagnostic.smoothness_last) == (1.0, 5.0)
    assert (diagnostic.window_last, diagnostic.window_others) == (20.0, 2.0)


def test_diagnose_of_a_single_window_has_no_other_windows():
    diagnostic = diagnose(_drift_method(0.5, (7.0,)), knot=3)
    assert diagnostic.window_last == 7.0 and np.isnan(diagnostic.window_others)


def test_diagnose_rejects_a_knot_outside_the_trajectory():
    with pytest.raises(ConfigError, match="diagnostic knot 5"):
        diagnose(_drift_method(1.0, (1.0, 2.0, 3.0)), knot=5)


def _drift_scene(nmpc_drift: float, full_drift: float) -> SceneEvaluation:
    methods = {NMPC: _drift_method(nmpc_drift, (1.0, 3.0, 20.0)), FULL_HORIZON: _drift_method(full_drift, (7.0,))}
    methods[FULL_HORIZON] = replace(methods[FULL_HORIZON], metrics=replace(methods[NMPC].metrics, nom=0.4))
    return SceneEvaluation("s", methods, np.zeros(0), np.zeros((0, 3)), np.zeros((1, 3)))


def test_diagnostic_notes_name_the_reconfiguration_when_the_numbers_show_it():
    notes = diagnostic_notes([_drift_scene(2.0, 0.5)], NMPC, FULL_HORIZON)
    assert "on the 1/1 scenes (s)" in notes[0] and "knot 3" in notes[0]
    assert "2.000 rad for NMPC vs 0.500 rad for Full-horizon (4.0x); 75% of NMPC's offset" in notes[1]
    assert "smoothness 20.00 vs a median 2.00 over its other windows (10.0x)" in notes[2]
    assert notes[3].startswith("Cause (from these numbers): NMPC reaches its last window 4.0x farther")
    assert "Nom worse by +0.000 / +0.000 before / in the last window" in notes[3]
    assert notes[4].startswith("Per scene, the same test finds the last-window reconfiguration on 1/1 of those scenes")
    assert "s (joint distance 2.000 vs 0.500 rad, last-window smoothness 20.00 vs median 2.00" in notes[4]


def test_diagnostic_notes_do_not_claim_the_cause_without_the_drift():
    notes = diagnostic_notes([_drift_scene(1.0, 1.0)], NMPC, FULL_HORIZON)
    assert notes[3].startswith("The last-window reconfiguration is not what these numbers show")
    assert "measured 1.0x, 10.0x, 75%" in notes[3]
    assert notes[4] == "Per scene, the same test finds the last-window reconfiguration on 0/1 of those scenes."


def test_diagnostic_notes_name_few_losing_scenes_or_the_rest():
    scenes = [_drift_scene(2.0, 0.5) for _ in range(7)]
    scenes = [replace(scene, scene=f"s{i}") for i, scene in enumerate(scenes)]
    assert "on the 7/7 scenes (all) where" in diagnostic_notes(scenes, NMPC, FULL_HORIZON)[0]
    scenes[0] = replace(scenes[0], methods={method: scenes[0].methods[NMPC] for method in (NMPC, FULL_HORIZON)})
    assert "on the 6/7 scenes (all but s0) where" in diagnostic_notes(scenes, NMPC, FULL_HORIZON)[0]


def test_diagnostic_notes_when_the_nmpc_never_loses():
    assert diagnostic_notes([_fake_scene("a", 0.0)], NMPC, FULL_HORIZON) == [
        "NMPC loses to Full-horizon (Nom worse or Dst lower) on no scene: nothing to diagnose."
    ]


def test_paper_variants_and_their_columns():
    variants = paper_variants({"paper": {}, "calibrated": {"visibility": 0.5}})
    assert [variant.baseline for variant in variants] == [
        weighted(FULL_HORIZON, PAPER_WEIGHTS),
        weighted(FULL_HORIZON, CALIBRATED),
        weighted(FULL_HORIZON, CALIBRATED),
    ]
    assert variants[2].loop == {"warm_start": "nominal"} and variants[2].weights == variants[1].weights
    assert (
        variant_columns(variants)
        == PAPER_METHODS
        == (
            "NMPC (paper)",
            "NMPC (calibrated)",
            "NMPC (calibrated, nominal warm start)",
            "Full-horizon (paper)",
            "Full-horizon (calibrated)",
            NOMINAL,
        )
    )


def test_variant_rejects_an_unknown_loop_setting():
    with pytest.raises(ConfigError, match=r"unknown loop settings \['warmstart'\]; expected names in .*'warm_start'"):
        Variant("typo", {}, {"warmstart": "nominal"})


def test_check_variants_rejects_duplicate_labels_and_a_missing_full_horizon():
    with pytest.raises(ConfigError, match="expected unique labels"):
        check_variants([Variant("a", {}), Variant("a", {})])
    with pytest.raises(ConfigError, match=r"full-horizon of 'b'; expected one of the variants that run it: \['a'\]"):
        check_variants([Variant("a", {}), Variant(CALIBRATED_NOMINAL, {}, {"warm_start": "nominal"}, "b")])
    check_variants(paper_variants({"paper": {}, "calibrated": {}}))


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


def test_uola_selection_skips_scenes_without_recorded_future_motion(data_dir):
    usable, skipped = uola_dev_selection(data_dir, "gmr")
    assert {3000, 3001, 1, 101, 524, 669, 999} <= set(skipped)
    assert "the recorded motion stops 0.00 s after the observation" in skipped[3000]
    assert skipped[669] == "frozen recording (one repeated row)"
    assert "motion-capture jump" in skipped[999]
    assert {120, 303} <= set(usable)


def test_uola_dev_rejects_bad_jobs_and_unusable_scenes(data_dir, tmp_path):
    with pytest.raises(ConfigError, match="jobs"):
        uola_dev(data_dir, tmp_path, jobs=0)
    with pytest.raises(ConfigError, match="not usable"):
        uola_dev(data_dir, tmp_path, predictor="recorded", scenes=[3000])


@pytest.fixture(scope="module")
def weight_sets():
    return load_weight_sets(DEFAULT_WEIGHT_SETS)


def test_load_weight_sets_rejects_repeats_and_unknown_names():
    with pytest.raises(ConfigError, match="distinct names"):
        load_weight_sets(["paper", "paper"])
    with pytest.raises(ConfigError, match=r"unknown weight set 'nope'; stored in .*'paper'"):
        load_weight_sets(["nope"])


def test_paper_table_end_to_end_on_one_scene(data_dir, tmp_path, weight_sets):
    previous = provenance.set_command(["casadi-hri", "eval", "--paper", "--data-dir", str(data_dir)])
    try:
        table = paper_table(
            data_dir, tmp_path, compiled=False, scenes=(120,), log=lambda _: None, weight_sets=weight_sets
        )
    finally:
        provenance.set_command(previous)
    text = (tmp_path / "paper_table.md").read_text()
    assert text.startswith(f"<!-- Made by: casadi-hri eval --paper --data-dir {data_dir}; data folder ")
    assert f"data folder {data_dir.resolve()}; casadi_hri" in text.splitlines()[0]
    assert "| Intrusion [m·s] ↓ |" in text and "| Gaze mean [rad] ↓ |" in text
    payload = json.loads((tmp_path / "paper_table.json").read_text())
    assert payload["provenance"]["data_dir"] == str(data_dir.resolve())
    assert "| metric | " + " | ".join(PAPER_METHODS) + " | Paper NMPC (quoted) | Paper CoMOTO (quoted) |" in text
    nominal_start = weighted(NMPC, CALIBRATED_NOMINAL)
    lines = text.splitlines()
    table_at = lines.index(next(line for line in lines if line.startswith("| metric |")))
    headlines = [line for line in lines[:table_at] if line.startswith("**")]
    assert len(headlines) == 3 and headlines[1].startswith("**NMPC (calibrated) vs Full-horizon (calibrated)**: Nom ↓ ")
    assert sum(line.startswith("- ") for line in lines) <= 8
    assert "paper_table_diagnostics.md" in text and "Per scene" not in text
    diagnostics = (tmp_path / "paper_table_diagnostics.md").read_text()
    assert diagnostics.startswith("<!-- Made by: casadi-hri eval --paper")
    assert "318 ms" in diagnostics and "Machine: " in diagnostics
    assert f"data folder {data_dir.resolve()}; casadi_hri" in diagnostics
    assert f"our {nominal_start} median" in diagnostics
    assert f"- {nominal_start} Nom " in diagnostics and " vs Full-horizon (calibrated) " in diagnostics
    assert f"Per scene, {nominal_start} vs Full-horizon (calibrated): Nom no worse in" in diagnostics
    assert f"{nominal_start}: the NMPC with loop settings warm_start = 'nominal'" in diagnostics
    payload = json.loads((tmp_path / "paper_table.json").read_text())
    assert payload["schema"] == "casadi_hri.eval/1"
    assert payload["table"]["Nom"][NOMINAL]["mean"] == pytest.approx(0.0, abs=1e-12)
    assert (
        table["Dst"][weighted(NMPC, CALIBRATED)] is not None and table["Dst"][weighted(NMPC, PAPER_WEIGHTS)] is not None
    )
    stored = payload["weight_sets"]
    assert stored[CALIBRATED]["weights"]["visibility"] < stored[PAPER_WEIGHTS]["weights"]["visibility"]
    assert stored[CALIBRATED]["command"].startswith("casadi-hri calibrate")
    assert payload["variants"][CALIBRATED_NOMINAL]["loop"] == {"warm_start": "nominal"}
    assert set(payload["diagnostics"]["paper-120"][CALIBRATED_NOMINAL]) == {nominal_start, "Full-horizon (calibrated)"}
    assert table["Nom"][nominal_start] != table["Nom"][weighted(NMPC, CALIBRATED)]  # the warm start was applied
    assert (tmp_path / "paper_spider.png").is_file() and (tmp_path / "paper_120.png").is_file()
    # the columns under the monitor: a section of the page and a key of the JSON, 0 violations where monitored
    assert "## Under the speed-and-separation monitor, run until the goal" in text
    header = "| | Oracle + monitor | NMPC + SSM rule + monitor | NMPC + SSM rule + retreat + monitor | NMPC + monitor |"
    assert header + " Nominal + monitor | Full-horizon + monitor |" in text
    assert "| monitor violations (total; 0 where monitored) | 0 | 0 | 0 | 0 | 0 | 0 | 0 |" in text
    assert "Claim: foreseeing the person" in text and "| paper-120 | free | +0.136 |" in text
    monitored = payload["monitored"]
    scene = set(monitored["scenes"]["paper-120"])
    assert scene == set(monitored["columns"]) | {"class", "oracle_knots", "start_separation"}
    assert monitored["classes"]["scenes"]["free"] == ["paper-120"]
    for column in monitored["columns"][:7]:
        assert monitored["summary"][column]["violations"] == 0
        row = monitored["scenes"]["paper-120"][column]
        assert {"success", "task_time", "stops", "stop_time", "slowdowns", "slow_time", "contact_frames"} <= set(row)


def test_uola_dev_end_to_end_on_one_scene_with_both_weight_sets(data_dir, tmp_path, weight_sets):
    table = uola_dev(
        data_dir,
        tmp_path,
        predictor="recorded",
        compiled=False,
        scenes=[120],
        log=lambda _: None,
        weight_sets=weight_sets,
        monitored=False,
    )
    text = (tmp_path / "uola_dev.md").read_text()
    assert "Under the speed-and-separation monitor" not in text
    assert "uola-3000: the recorded motion stops" in text
    assert "| metric | " + " | ".join(PAPER_METHODS) + " |" in text
    assert sum(line.startswith("- ") and "uola-" not in line for line in text.splitlines()) <= 8
    diagnostics = (tmp_path / "uola_dev_diagnostics.md").read_text()
    assert "Per scene, NMPC (calibrated) vs Full-horizon (calibrated): Nom no worse in" in diagnostics
    assert "None of these 1 uola/dev scenes took part in any fit" in diagnostics
    assert table["Nom"][NOMINAL][0] == pytest.approx(0.0, abs=1e-12)
    assert table["Dst"][weighted(FULL_HORIZON, CALIBRATED)] is not None
    payload = json.loads((tmp_path / "uola_dev.json").read_text())
    diagnostic = payload["diagnostics"]["uola-120"][CALIBRATED][weighted(NMPC, CALIBRATED)]
    assert diagnostic["knot"] == 14 and diagnostic["joint_drift"] >= diagnostic["null_drift"] >= 0.0
    assert payload["diagnostics"]["uola-120"][CALIBRATED][weighted(FULL_HORIZON, CALIBRATED)]["window_others"] is None
    assert (tmp_path / "uola_dev.png").is_file() and payload["monitored"] is None


def test_evaluated_drifts_add_up_to_nom(data_dir):
    scenario = load_scenario("paper-303", data_dir)
    scene = evaluate_scene(scenario, PlannerCache(SolverOptions(), compiled=False))
    for evaluation in scene.methods.values():
        assert np.sum(evaluation.ee_drift) == pytest.approx(evaluation.metrics.nom, rel=1e-9, abs=1e-12)
        assert np.all(evaluation.null_drift <= evaluation.joint_drift + 1e-12)
    nmpc = scene.methods[NMPC]
    assert nmpc.window_knots == (0, 2, 4, 6, 8, 10, 12, 14)
    assert nmpc.window_smoothness[-1] == pytest.approx(np.sum(nmpc.smoothness[14:]), rel=1e-6)


def test_cli_eval_needs_a_data_folder(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["eval", "--paper", "--data-dir", "/nonexistent/data"])
    assert exit_info.value.code == 2
    assert "does not exist" in capsys.readouterr().err


def test_eval_on_another_data_folder_fits_nothing_and_names_it(data_dir, tmp_path, monkeypatch):
    """``eval --scenes uola-dev --data-dir OTHER``: OTHER holds one dev scene (links to the shared files, not
    copies) and no uola/train, so any fit (calibration, predictor training) would fail; the headers name OTHER."""
    other = tmp_path / "OTHER"
    (other / "uola" / "dev").mkdir(parents=True)
    (other / "comoto-paper").mkdir()
    (other / "comoto-paper" / "iiwa14.urdf").symlink_to(data_dir / "comoto-paper" / "iiwa14.urdf")
    for name in ("traj_120.csv", "pred_120.csv", "predvar_120.csv"):
        (other / "uola" / "dev" / name).symlink_to(data_dir / "uola" / "dev" / name)

    def no_fit(*_args, **_kwargs):
        raise AssertionError("eval fitted something")

    monkeypatch.setattr("casadi_hri.studies.calibration.calibrate", no_fit)
    monkeypatch.setattr("casadi_hri.human.prediction.cached_predictor", no_fit)
    out = tmp_path / "out"
    argv = ["eval", "--scenes", "uola-dev", "--data-dir", str(other), "--predictor", "recorded", "--interpreted"]
    argv.append("--no-monitored")  # the columns under the monitor are tested in the paper table's test
    assert main([*argv, "--out-dir", str(out)]) == 0
    text = (out / "uola_dev.md").read_text()
    command = " ".join(["casadi-hri", *argv, "--out-dir", str(out)])
    assert text.splitlines()[0].startswith(f"<!-- Made by: {command}; data folder ")
    assert f"data folder {other.resolve()}; casadi_hri" in text.splitlines()[0]
    assert "# UOLA dev scenes, online (recorded predictor): 1 scenes" in text
    payload = json.loads((out / "uola_dev.json").read_text())
    assert payload["data_dir"] == str(other) and list(payload["scenes"]) == ["uola-120"]
    assert "Sep p5 [m]" in payload["table"] and "Task time [s]" in payload["table"]
    assert payload["monitored"] is None and "Under the speed-and-separation monitor" not in text
