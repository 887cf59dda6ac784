"""The weight sweep: the pick rule by hand, the monitored objectives from a known trace, the planning options, the
engine's failure handling, and a 4-trial sweep on local Ray."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import UOLA_SKELETON
from casadi_hri.metrics.safety import monitor_metrics
from casadi_hri.safety.monitor import MonitorSettings, SeparationRule
from casadi_hri.sim.scenario import load_scenario
from casadi_hri.studies.engine import Engine
from casadi_hri.studies.tuning import STUDY_FILE, SweepSettings, tune, tuning_scenes
from casadi_hri.studies.tuning_objectives import (
    OBJECTIVES,
    WEIGHT_RANGES,
    beats,
    choose,
    comparison_markdown,
    monitored_values,
    parse_planning_option,
    qualifies,
    relative_change,
    replace_options,
    run_trial,
    summarize_sets,
    verdict,
    with_planning,
)
from casadi_hri.studies.weight_sets import load_weight_set

FAILING_GOAL = 123.0  # a goal weight inside its range that the flaky trial below refuses


def flaky_trial(weights, *args):
    """:func:`run_trial`, made to fail for one weight set (the test enqueues it)."""
    if weights["goal"] == FAILING_GOAL:
        raise RuntimeError("made to fail")
    return run_trial(weights, *args)


def _point(intrusion, gaze, leg_goal, nom, task_time, time_lost=0.0, contact_frames=0.0):
    values = (intrusion, gaze, leg_goal, nom, task_time, time_lost, contact_frames)
    return dict(zip(OBJECTIVES, values, strict=True))


def test_relative_change_by_hand():
    assert relative_change("nom", 0.9, 1.0) == pytest.approx(0.1)  # lower is better
    assert relative_change("leg_goal", 0.45, 0.5) == pytest.approx(-0.1)  # higher is better
    assert relative_change("intrusion", 0.0, 0.0) == 0.0
    assert relative_change("intrusion", 0.1, 0.0) == -math.inf


def test_beats_and_qualifies_by_hand():
    reference = _point(1.0, 1.0, 0.5, 1.0, 4.0)
    better3 = _point(0.5, 0.5, 0.6, 1.05, 4.0)  # 3 better, Nom 5 % worse, task time equal
    assert beats(better3, reference) == (3, pytest.approx(-0.05))
    assert qualifies(better3, {"paper": reference})
    assert not qualifies(_point(0.5, 0.5, 0.6, 1.2, 4.0), {"paper": reference})  # 20 % worse on Nom
    assert not qualifies(_point(0.5, 0.5, 0.5, 1.0, 4.0), {"paper": reference})  # only 2 better
    assert not qualifies(better3, {"paper": reference, "other": _point(0.1, 0.1, 0.9, 0.1, 1.0)})


def test_choose_prefers_a_qualifying_point_then_the_one_nearest_the_ideal():
    reference = _point(1.0, 1.0, 0.5, 1.0, 4.0)
    # normalised over the front (task time constant -> 0): point 0 is (0, 0, 0, 1, 0), distance 1, but 20 % worse
    # on Nom; points 1 and 2 qualify, at distances sqrt(1 + 1 + 0.5²) = 1.5 and sqrt(0.556² + 0.556² + 0.25²) = 0.83
    front = [_point(0.0, 0.0, 0.7, 1.2, 4.0), _point(0.9, 0.9, 0.55, 1.0, 4.0), _point(0.5, 0.5, 0.6, 1.05, 4.0)]
    index, rule = choose(front, {"paper": reference})
    assert index == 2 and rule.startswith("2 of 3 front points beat paper")
    # a reference that nothing beats: the front point nearest the ideal, point 0
    index, rule = choose(front, {"paper": _point(0.0, 0.0, 1.0, 0.0, 0.0)})
    assert index == 0 and rule.startswith("no front point beats paper")
    with pytest.raises(ConfigError, match="empty Pareto front"):
        choose([], {})


def test_choose_with_the_monitored_objectives():
    """time_lost and contact_frames are "minimize": they count towards the 3 better objectives, contact where the
    reference has none disqualifies (infinitely worse), and they take part in the distance to the ideal point."""
    assert OBJECTIVES["time_lost"] == OBJECTIVES["contact_frames"] == "minimize"
    assert relative_change("time_lost", 2.0, 4.0) == pytest.approx(0.5)
    assert relative_change("contact_frames", 3.0, 0.0) == -math.inf
    reference = _point(1.0, 1.0, 0.5, 1.0, 4.0, time_lost=4.0, contact_frames=0.0)
    # better on intrusion and the time lost, and no contact: 3 better (gaze 2 % better too), the others equal
    safe = _point(0.9, 0.98, 0.5, 1.0, 4.0, time_lost=2.0, contact_frames=0.0)
    assert beats(safe, reference) == (3, 0.0) and qualifies(safe, {"paper": reference})
    # better on 5 objectives but 10 frames in contact where the reference has none: never qualifies
    pushy = _point(0.5, 0.5, 0.6, 0.9, 3.9, time_lost=1.0, contact_frames=10.0)
    assert beats(pushy, reference) == (6, -math.inf) and not qualifies(pushy, {"paper": reference})
    index, rule = choose([pushy, safe], {"paper": reference})
    assert index == 1 and rule.startswith("1 of 2 front points beat paper")
    # none qualifies: nearest the ideal, where the monitored objectives decide (the others equal over the front)
    slow, stuck = _point(1.0, 1.0, 0.5, 1.0, 4.0, 5.0, 20.0), _point(1.0, 1.0, 0.5, 1.0, 4.0, 9.0, 0.0)
    balanced = _point(1.0, 1.0, 0.5, 1.0, 4.0, 6.0, 5.0)  # normalised (0.25, 0.25) against (0, 1) and (1, 0)
    assert choose([slow, stuck, balanced], {"paper": reference})[0] == 2


def test_comparison_report_shows_the_monitored_objectives():
    per_set = {
        "paper": {"a": _point(1.0, 1.0, 0.5, 1.0, 4.0, 4.0, 10.0), "b": _point(1.0, 1.0, 0.5, 1.0, 4.0, 2.0, 0.0)},
        "tuned": {"a": _point(0.5, 0.5, 0.6, 1.0, 4.0, 1.0, 2.0), "b": _point(0.5, 0.5, 0.6, 1.0, 4.0, 1.0, 0.0)},
    }
    summary = summarize_sets(per_set)
    assert summary["paper"]["time_lost"] == (3.0, 1.0) and summary["tuned"]["contact_frames"] == (1.0, 1.0)
    result = verdict(summary, "tuned", "paper")
    assert result["changes"]["time_lost"] == pytest.approx(2.0 / 3.0) and result["better"] == 5 and result["passes"]
    text = comparison_markdown("test", summary, {"paper": result})
    assert "| time_lost [s] ↓ | 3 (1) | 1 (0) | +66.7% |" in text
    assert "| contact_frames [frames] ↓ | 5 (5) | 1 (1) | +80.0% |" in text
    assert "better on 5 of 7 objectives" in text


def _bar(x: float) -> np.ndarray:
    return np.array([[x, 0.0, 0.0], [x, 0.0, 1.0]])


def test_monitored_objectives_from_a_known_trace():
    """A vertical bar (robot spheres 0.15 m) steps toward a still person at x = 1 m (torso spheres 0.20 m) at 10 ms
    steps: slowed 2 steps, stopped 3, then it moves into the person: the frames with x > 1 - 0.35 m are in contact."""
    rule = SeparationRule(MonitorSettings(), 0.15, UOLA_SKELETON.sphere_regions())
    xs = [0.0, 0.1, 0.2, 0.2, 0.2, 0.2, 0.5, 0.7, 0.8, 0.8]
    states = ["slowed", "slowed", "stopped", "stopped", "stopped", "normal", "normal", "normal", "normal"]
    human = np.tile(np.array([1.0, 0.0, 0.5]), (len(states), 11, 1))
    metrics = monitor_metrics(np.stack([_bar(x) for x in xs]), human, 0 * human, states, 0.01, rule, UOLA_SKELETON)
    values = monitored_values({**metrics, "task_time": None, "success": False}, time_limit=15.0)
    assert values["time_lost"] == pytest.approx(0.05)  # 3 stopped + 2 slowed steps of 10 ms
    assert values["contact_frames"] == 2.0  # the frames at x = 0.7 and 0.8 (the last frame starts no step)
    assert (values["stop_time"], values["slow_time"]) == (pytest.approx(0.03), pytest.approx(0.02))
    assert values["monitored_time"] == 15.0  # not reached: the time limit
    assert monitored_values({**metrics, "task_time": 4.2, "success": True}, 15.0)["monitored_time"] == 4.2


def test_planning_options_parse_and_reach_the_scene():
    assert parse_planning_option("separation=true") == ("separation", True)
    assert parse_planning_option(" time_limit = 10.0") == ("time_limit", 10.0)
    assert parse_planning_option('nominal="window"') == ("nominal", "window")
    for bad in ("separation", "=true", "separation=yes", "x=[1, 2]"):
        with pytest.raises(ConfigError, match="expected NAME=VALUE"):
            parse_planning_option(bad)
    scene = load_scenario("default")
    planned = with_planning(scene, (("separation", True), ("time_limit", 6), ("warm_start", "nominal")))
    assert planned.spec.separation and planned.sim.time_limit == 6.0 and planned.planning.warm_start == "nominal"
    assert with_planning(scene, ()).spec == scene.spec and not scene.spec.separation
    with pytest.raises(ConfigError, match="unknown planning option 'ssm_typo'; allowed: .*'separation'"):
        with_planning(scene, (("ssm_typo", True),))
    with pytest.raises(ConfigError, match="planning option separation = 1; expected a value like False"):
        with_planning(scene, (("separation", 1),))
    with pytest.raises(ConfigError, match="horizon must be an integer >= 1"):  # the dataclass checks the value
        replace_options((scene.spec,), (("horizon", 0),))


def test_sweep_settings_check_the_planning_options_and_name_the_study_by_them():
    plain = SweepSettings(trials=4, scenes=("uola-train-101",))
    planned = SweepSettings(trials=4, scenes=("uola-train-101",), planning=(("separation", True),))
    assert plain.study_name() != planned.study_name()
    with pytest.raises(ConfigError, match="unknown planning option 'nope'"):
        SweepSettings(trials=4, scenes=("uola-train-101",), planning=(("nope", True),))


def test_weight_ranges_span_two_decades_around_the_paper_weights():
    paper = load_weight_set("paper").weights
    assert WEIGHT_RANGES == {term: (w / 100, w * 100) for term, w in paper.items()}


def test_tuning_scenes_are_spread_over_usable_train_recordings(data_dir):
    scenes = tuning_scenes(data_dir, 3)
    assert scenes == ("uola-train-101", "uola-train-202", "uola-train-304")  # usable[0], [94], [188]
    with pytest.raises(ConfigError, match=r"expected an integer in 1..189"):
        tuning_scenes(data_dir, 190)


@pytest.mark.parametrize(
    ("changes", "message"),
    [({"trials": 0}, "trials = 0"), ({"scenes": ()}, "0 scenes"), ({"population": 1}, "population = 1")],
)
def test_sweep_settings_reject_bad_values(changes, message):
    with pytest.raises(ConfigError, match=message):
        SweepSettings(**{"trials": 4, "scenes": ("uola-train-101",), **changes})


def test_engine_rejects_bad_settings():
    with pytest.raises(ConfigError, match="engine 'spark'"):
        Engine("spark", 1)
    with pytest.raises(ConfigError, match="workers = 0"):
        Engine("processes", 0)
    with pytest.raises(ConfigError, match="needs the ray engine"):
        Engine("processes", 1, address="ray://host:10001")


def test_process_engine_records_a_failing_task_and_runs_the_others():
    with Engine("processes", 2) as engine:
        for key, value in enumerate((4.0, -1.0, 9.0)):
            engine.submit(key, math.sqrt, value)
        done = {outcome.key: outcome for outcome in (engine.next_done() for _ in range(3))}
        with pytest.raises(ConfigError, match="no pending task"):
            engine.next_done()
    assert done[0].value == 2.0 and done[2].value == 3.0 and done[0].error == ""
    assert done[1].value is None and done[1].error == "ValueError: math domain error"


def test_four_trial_sweep_on_local_ray_with_a_failing_trial_then_resumed(data_dir, tmp_path):
    ray = pytest.importorskip("ray")
    pytest.importorskip("optuna")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers need not import this test file
    scenes = tuning_scenes(data_dir, 2)
    paper = load_weight_set("paper").weights
    planning = (("time_limit", 5.0),)  # the monitored runs end by 5 s (a fast test; and the option reaches them)
    settings = SweepSettings(
        trials=4,
        scenes=scenes,
        workers=2,
        engine="ray",
        population=2,
        extra_trials=({**paper, "goal": FAILING_GOAL},),
        planning=planning,
    )
    result = tune(settings, data_dir, tmp_path, "test sweep", weights_dir=tmp_path / "weights", trial_fn=flaky_trial)
    records = {record["number"]: record for record in result.records}
    assert len(records) == 4 and result.trials_run == 4
    assert [records[n]["reference"] for n in (0, 1)] == ["paper", "calibrated"]
    assert records[2]["state"] == "FAIL" and records[2]["error"] == "RuntimeError: made to fail"
    assert records[3]["state"] == "COMPLETE" and set(records[3]["values"]) == set(OBJECTIVES)
    assert all(scene["monitored_time"] <= 5.0 for scene in records[3]["per_scene"].values())
    payload = json.loads((tmp_path / "tune_front.json").read_text())
    assert payload["planning"] == {"time_limit": 5.0}
    assert payload["front"] and payload["chosen"] in payload["front"] and 2 not in payload["front"]
    tuned = load_weight_set("tuned", tmp_path / "weights")
    assert tuned.command == "test sweep" and tuned.weights == records[payload["chosen"]]["weights"]
    assert tuned.extra["tuning"]["planning"] == ["time_limit=5.0"]
    report = (tmp_path / "tune.md").read_text()
    assert (tmp_path / "tune_pareto.png").is_file() and "1 failed" in report and "time_lost [s] ↓" in report
    # resumed (same study, from its journal), on the processes engine: only the 5th trial runs
    again = tune(
        SweepSettings(trials=5, scenes=scenes, workers=1, engine="processes", population=2, planning=planning),
        data_dir,
        tmp_path,
        "test sweep",
        weights_dir=tmp_path / "weights",
    )
    assert again.trials_run == 1 and len(again.records) == 5 and (tmp_path / STUDY_FILE).is_file()


def test_cli_tune_rejects_too_many_scenes_in_one_line(data_dir, capsys):
    from casadi_hri.cli import main

    assert main(["tune", "--data-dir", str(data_dir), "--scenes", "500", "--trials", "4"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "scenes = 500; expected an integer in 1..189" in err


@pytest.mark.parametrize(
    ("option", "message"),
    [
        ("separation", "planning option 'separation'; expected NAME=VALUE"),
        ("nope=true", "unknown planning option 'nope'"),
        ("separation=1", "planning option separation = 1; expected a value like False"),
    ],
)
def test_cli_tune_rejects_a_bad_planning_option_in_one_line(data_dir, capsys, tmp_path, option, message):
    from test_cli_errors import run_cli

    argv = ["tune", "--data-dir", str(data_dir), "--trials", "4", "--out-dir", str(tmp_path), "--planner", option]
    assert message in run_cli(argv, capsys)
    assert not list(tmp_path.iterdir())  # refused before any trial


def test_eval_rejects_an_unknown_weight_set(data_dir, capsys):
    from casadi_hri.cli import main

    assert main(["eval", "--paper", "--data-dir", str(data_dir), "--weights-set", "paper,nope"]) == 2
    assert "unknown weight set 'nope'" in capsys.readouterr().err
