"""The weight sweep: the pick rule by hand, the engine's failure handling, and a 4-trial sweep on local Ray."""

from __future__ import annotations

import json
import math
import sys

import pytest

from casadi_hri.exceptions import ConfigError
from casadi_hri.studies.engine import Engine
from casadi_hri.studies.tuning import STUDY_FILE, SweepSettings, tune, tuning_scenes
from casadi_hri.studies.tuning_objectives import (
    OBJECTIVES,
    WEIGHT_RANGES,
    beats,
    choose,
    qualifies,
    relative_change,
    run_trial,
)
from casadi_hri.studies.weight_sets import load_weight_set

FAILING_GOAL = 123.0  # a goal weight inside its range that the flaky trial below refuses


def flaky_trial(weights, *args):
    """:func:`run_trial`, made to fail for one weight set (the test enqueues it)."""
    if weights["goal"] == FAILING_GOAL:
        raise RuntimeError("made to fail")
    return run_trial(weights, *args)


def _point(intrusion, gaze, leg_goal, nom, task_time):
    return dict(zip(OBJECTIVES, (intrusion, gaze, leg_goal, nom, task_time), strict=True))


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
    settings = SweepSettings(
        trials=4, scenes=scenes, workers=2, engine="ray", population=2, extra_trials=({**paper, "goal": FAILING_GOAL},)
    )
    result = tune(settings, data_dir, tmp_path, "test sweep", weights_dir=tmp_path / "weights", trial_fn=flaky_trial)
    records = {record["number"]: record for record in result.records}
    assert len(records) == 4 and result.trials_run == 4
    assert [records[n]["reference"] for n in (0, 1)] == ["paper", "calibrated"]
    assert records[2]["state"] == "FAIL" and records[2]["error"] == "RuntimeError: made to fail"
    assert records[3]["state"] == "COMPLETE" and set(records[3]["values"]) == set(OBJECTIVES)
    payload = json.loads((tmp_path / "tune_front.json").read_text())
    assert payload["front"] and payload["chosen"] in payload["front"] and 2 not in payload["front"]
    tuned = load_weight_set("tuned", tmp_path / "weights")
    assert tuned.command == "test sweep" and tuned.weights == records[payload["chosen"]]["weights"]
    assert (tmp_path / "tune_pareto.png").is_file() and "1 failed" in (tmp_path / "tune.md").read_text()
    # resumed (same study, from its journal), on the processes engine: only the 5th trial runs
    again = tune(
        SweepSettings(trials=5, scenes=scenes, workers=1, engine="processes", population=2),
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


def test_eval_rejects_an_unknown_weight_set(data_dir, capsys):
    from casadi_hri.cli import main

    assert main(["eval", "--paper", "--data-dir", str(data_dir), "--weights-set", "paper,nope"]) == 2
    assert "unknown weight set 'nope'" in capsys.readouterr().err
