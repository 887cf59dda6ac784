"""The clairvoyant oracle, the scene classes, the re-timing of a slowed terminal plan and the tables under the
monitor (casadi_hri.studies.oracle, sim.loop, studies.monitored_table)."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from casadi_hri.exceptions import ConfigError
from casadi_hri.human.prediction.base import COVARIANCE_FLOOR
from casadi_hri.metrics.run import acceleration_violations
from casadi_hri.sim.scenario import load_scenario, run_scenario
from casadi_hri.sim.settings import SimSettings
from casadi_hri.studies import monitored_table, oracle
from casadi_hri.studies.monitored import ANTICIPATORY, COLUMNS, NMPC_FREE, NOMINAL_MONITOR, ORACLE, ROWS, until_goal


def test_the_truth_predictor_replays_the_ground_truth_with_the_floor_covariance() -> None:
    truth = load_scenario("default").human.truth
    times = truth.times[[0, 3, 7]] + 0.01
    means, covs = oracle.TruthPredictor(truth).predict(truth.times[:1], truth.joints[:1], times)
    for k, t in enumerate(times):
        i = int(np.searchsorted(truth.times, t)) - 1
        w = (t - truth.times[i]) / (truth.times[i + 1] - truth.times[i])
        np.testing.assert_allclose(means[k], (1 - w) * truth.joints[i] + w * truth.joints[i + 1], atol=1e-12)
    np.testing.assert_array_equal(covs[1, 4], COVARIANCE_FLOOR * np.eye(3))


def _twenty_knots():
    """The default scene with the paper's task length (20 knots) and time limit (15 s)."""
    scenario = load_scenario("default")
    return replace(scenario, task=replace(scenario.task, task_knots=20), sim=replace(scenario.sim, time_limit=15.0))


def test_the_oracle_plans_with_the_rule_on_the_true_future() -> None:
    scenario = _twenty_knots()
    run = oracle.oracle_scenario(scenario, 24)
    assert (
        run.spec.ssm
        and run.spec.acceleration_limits
        and run.spec.horizon == 23
        and run.sim.windows == 1
        and run.sim.target_in_last_window
    )
    assert run.task.task_knots == scenario.task.task_knots  # the nominal path keeps the task's own timing
    assert isinstance(run.human.predictor, oracle.TruthPredictor) and not run.planning.monitor
    assert oracle.lengths(scenario) == [*range(20, 61, 4), 61]  # 15 s at 0.25 s: 61 knots


@pytest.mark.parametrize(
    ("finishing", "tried", "chosen"),
    [
        (20, [20], 20),  # the task's own length finishes: one solve
        (99, [20, 61], 61),  # nothing finishes: infeasible after two
        (33, [20, 61, 40, 28, 32, 36], 36),  # bisection on the 4-knot grid: the shortest that finishes
        (61, [20, 61, 40, 52, 56, 60], 61),
    ],
)
def test_the_oracle_finds_the_shortest_plan_that_finishes(monkeypatch, finishing, tried, chosen) -> None:
    scenario = _twenty_knots()

    def fake_run(run, planner):  # a plan whose only content is its length
        return SimpleNamespace(replans=[SimpleNamespace(plan_q=np.zeros((run.spec.horizon + 1, 1)))])

    def execute(_, plan):
        done = len(plan) >= finishing
        return {"success": done, "contact_frames": 0, "task_time": 0.25 * len(plan) if done else None}

    monkeypatch.setattr(oracle, "run_scenario", fake_run)
    result = oracle.oracle(scenario, execute, planners=lambda run: None)
    assert result["tried"] == tried and result["knots"] == chosen
    assert result["success"] == (finishing <= 61)


def test_a_plan_with_contact_does_not_finish(monkeypatch) -> None:
    monkeypatch.setattr(
        oracle, "run_scenario", lambda run, p: SimpleNamespace(replans=[SimpleNamespace(plan_q=np.zeros((2, 1)))])
    )
    result = oracle.oracle(_twenty_knots(), lambda s, plan: {"success": True, "contact_frames": 3}, lambda run: None)
    assert result["tried"] == [20, 61]


@pytest.mark.parametrize(
    ("nominal", "oracle_run", "expected"),
    [
        ({"stop_time": 0.0, "slow_time": 0.0}, {}, oracle.FREE),
        ({"stop_time": 0.0, "slow_time": 0.1}, {"success": True, "contact_frames": 0, "violations": 0}, "feasible"),
        ({"stop_time": 2.0, "slow_time": 0.0}, {"success": True, "contact_frames": 1, "violations": 0}, "infeasible"),
        ({"stop_time": 2.0, "slow_time": 0.0}, {"success": False, "contact_frames": 0, "violations": 0}, "infeasible"),
    ],
)
def test_scene_classes(nominal, oracle_run, expected) -> None:
    assert oracle.scene_class(nominal, oracle_run) == expected


def test_the_oracle_finishes_the_default_scene_without_contact() -> None:
    from casadi_hri.studies.monitored import execute_plan

    result = oracle.oracle(load_scenario("default"), execute_plan)
    assert result["success"] and result["contact_frames"] == 0 and result["violations"] == 0
    assert result["acceleration_violations"] == 0 and result["tried"][0] == load_scenario("default").task.task_knots


def test_a_slowed_terminal_plan_is_re_timed_not_replanned(data_dir) -> None:
    scenario = until_goal(load_scenario("uola-4002", data_dir))
    result = run_scenario(scenario)
    last = result.replans[-1]
    N = scenario.spec.horizon
    assert np.allclose(last.plan_q[-1], scenario.task.target)  # the terminal plan
    assert len(result.q) - 1 - last.knot > N  # followed on past its N knots' time, without another window
    assert result.metrics["success"] and result.metrics["slow_time"] > 0
    assert result.metrics["acceleration_violations"] == 0


def test_retreat_is_a_setting(tmp_path) -> None:
    with pytest.raises(ConfigError, match="retreat must be true or false"):
        SimSettings(retreat="no")
    from casadi_hri.sim.scenario import SCENARIOS_DIR

    text = (SCENARIOS_DIR / "default.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(text.replace("[planner]\n", "[planner]\nretreat = false\n"))
    assert load_scenario(str(path)).sim.retreat is False and load_scenario("default").sim.retreat is True


def test_acceleration_violations_count_the_instants_beyond_the_limit() -> None:
    period, limit = 0.01, np.array([1.0, 2.0])
    t = period * np.arange(6)[:, None]
    q = np.hstack([0.5 * 0.9 * t**2, 0.5 * 2.1 * t**2])  # joint 1 at 0.9 rad/s^2, joint 2 at 2.1 > 2
    assert acceleration_violations(q, period, limit) == 4
    assert acceleration_violations(q, period, np.array([1.0, 2.2])) == 0
    assert acceleration_violations(q[:2], period, limit) == 0


def _row(success: bool, time: float | None = None, contact: int = 0, **more) -> dict:
    row = dict.fromkeys(ROWS, 0.0)
    row.update(success=success, task_time=time if success else None, contact_frames=contact, **more)
    row["clean_success"] = success and contact == 0
    return row


def _scenes() -> dict[str, dict]:
    free = {c: _row(True, 4.74) for c in COLUMNS}
    feasible = {c: _row(False, contact=100, stop_time=5.0) for c in COLUMNS}
    feasible.update({ORACLE: _row(True, 6.0), ANTICIPATORY: _row(True, 7.0)})
    infeasible = {c: _row(False, contact=60) for c in COLUMNS}
    return {
        "a": {**free, "class": "free"},
        "b": {**feasible, "class": "feasible"},
        "c": {
            **infeasible,
            NOMINAL_MONITOR: _row(False, contact=900),
            "class": "infeasible",
            "start_separation": -0.05,
        },
    }


def test_the_tables_judge_the_claim_by_class() -> None:
    scenes = _scenes()
    table, by_class = monitored_table.summary(list(scenes.values())), monitored_table.classes(scenes)
    assert by_class["scenes"] == {"free": ["a"], "feasible": ["b"], "infeasible": ["c"]}
    assert by_class["start_in_contact"] == 1
    assert by_class["feasible_share"] == 1.0 and by_class["feasible_time"] / by_class["feasible_oracle_time"] == 7 / 6
    assert by_class["free_time"] == by_class["free_unmonitored_time"] == pytest.approx(4.74)
    checks = monitored_table.checks(table, by_class)
    assert checks == {
        "feasible_share": True,
        "feasible_time": True,
        "free_time": True,
        "violations": True,
        "contact": False,  # 60 frames against the Nominal + monitor's 900 + 100: above 5 %
        "acceleration": True,
    }
    sentence = monitored_table.claim(table, by_class)
    assert sentence.startswith("Claim:") and "support it in part (not met: contact)." in sentence
    scenes["c"][ANTICIPATORY] = _row(False)
    assert monitored_table.claim(monitored_table.summary(list(scenes.values())), by_class).endswith("support it.")
    scenes["a"][ANTICIPATORY] = _row(True, 5.0)  # 5.5 % slower than without the monitor on the free scene
    by_class = monitored_table.classes(scenes)
    assert monitored_table.checks(monitored_table.summary(list(scenes.values())), by_class)["free_time"] is False


def test_no_feasible_scene_is_not_judged() -> None:
    scenes = {k: v for k, v in _scenes().items() if k != "b"}
    by_class = monitored_table.classes(scenes)
    checks = monitored_table.checks(monitored_table.summary(list(scenes.values())), by_class)
    assert checks["feasible_share"] is None and checks["feasible_time"] is None
    sentence = monitored_table.claim(monitored_table.summary(list(scenes.values())), by_class)
    assert (
        "these numbers cannot settle it (" in sentence
        and "no scene to judge feasible_share, feasible_time on" in sentence
    )
    assert "–" in monitored_table.notes(monitored_table.summary(list(scenes.values())), 2, by_class)[1]


def test_every_dash_is_explained_and_scenes_show_their_class() -> None:
    scenes = _scenes()
    table = monitored_table.summary(list(scenes.values()))
    text = monitored_table.markdown(table, 3)
    assert "| successes without contact (of 3) | 2 | 2 | 1 | 1 |" in text
    assert "| mean task time of the successes [s] | 5.37 | 5.87 | 4.74 | 4.74 |" in text
    scenes["a"][NMPC_FREE] = _row(False)
    text = monitored_table.markdown(monitored_table.summary(list(scenes.values())), 3)
    assert "| – |" in text
    assert text.endswith(f"– mean task time of the successes [s] in {NMPC_FREE}: no successful run to average over.")
    per_scene = monitored_table.scene_markdown(scenes)
    assert "| b | feasible | – | 6.00 | 7.00 | fail | fail |" in per_scene and "Class: free" in per_scene
    assert "| c | infeasible | -0.050 | fail |" in per_scene
    scenes["a"][ORACLE] = _row(True, 4.0, contact=2)
    assert "| a | free | – | 4.00 (contact) |" in monitored_table.scene_markdown(scenes)


def test_a_run_scenario_result_reports_the_monitored_rows() -> None:
    result = run_scenario(until_goal(load_scenario("default")))
    assert {"success", "contact_frames", "acceleration_violations", "slow_time"} <= set(result.metrics)


def test_the_start_separation_says_when_every_plan_starts_in_contact(data_dir) -> None:
    from casadi_hri.studies.monitored import start_separation

    assert start_separation(load_scenario("default")) > 0.1
    assert start_separation(load_scenario("paper-524", data_dir)) < 0  # the person overlaps the arm at the start
