"""Several people in the cell (issue 27): the spec and the masked problem, the planner's person slots and their
checks, the monitor's metrics per person, the two- and three-person scenes, and a property test of the safety
invariant with people entering and leaving."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from casadi_hri import ARM4, UOLA_SKELETON, ConfigError, Forecast, Planner, ProblemSpec, Task, load_robot
from casadi_hri.core.kinematics import positions
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import SolverOptions, WindowSolver
from casadi_hri.human.cell import WALK_X, opposite_side, passer_by
from casadi_hri.human.motion import HumanMotion
from casadi_hri.metrics.safety import monitor_metrics
from casadi_hri.planner.people import PARKED, people_spec
from casadi_hri.planner.task import PlannerSettings
from casadi_hri.safety.limits import invariant_violations
from casadi_hri.safety.monitor import MonitorSettings
from casadi_hri.safety.tick import Monitor
from casadi_hri.studies.evaluation import uola_pairs

START = np.array([0.3412, 0.3242, 0.4986, -1.7535, -0.1711, 2.0346, 1.6803])
TARGET = np.array([-0.3414, 0.3241, -0.4985, -1.7535, 0.1711, 2.0346, -0.1094])
ARM = np.array([[0.25, 1.0, 0.5], [0.3, 0.8, 0.35], [0.4, 0.6, 0.25], [0.45, 0.5, 0.22]])  # shoulder .. palm [m]
WEIGHTS = {"distance": 1.5, "nominal": 20.0, "smoothness": 0.1, "goal": 5.0}
ONE = ProblemSpec(human_joints=ARM4.points, head=None, n_goals=1, terms=tuple(WEIGHTS), separation=True)
TWO = people_spec(ONE, (ARM4, ARM4))


@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


def _forecast(t: float, points: np.ndarray = ARM, person: str = "", human=None) -> Forecast:
    knots = ONE.knots
    times = t + ONE.dt * np.arange(knots)
    covs = np.tile(0.01 * np.eye(3), (knots, len(points), 1, 1))
    return Forecast(times, np.repeat(points[None], knots, 0), covs, person=person, human=human)


def _planner(robot, spec, human, **kw) -> Planner:
    return Planner(robot, human, spec, Task.between(robot, START, TARGET), WEIGHTS, codegen=False, **kw)


def test_one_person_through_the_two_person_path_plans_the_same_to_1e9(robot):
    one, two = _planner(robot, ONE, ARM4), _planner(robot, TWO, (ARM4, ARM4))
    q1 = q2 = START.copy()
    for k in range(5):
        t = 0.5 * k
        s1, s2 = one.step(q1, t, _forecast(t)), two.step(q2, t, [_forecast(t, person="A"), None])
        assert s1.success and s2.success and s1.iterations == s2.iterations
        assert np.abs(s1.X - s2.X).max() <= 1e-9
        assert s2.others == ()
        q1, q2 = s1.X[2], s2.X[2]
    # One Forecast (not a list) is the designated person: the others absent.
    assert np.abs(two.step(q2, 2.5, _forecast(2.5)).X - one.step(q1, 2.5, _forecast(2.5)).X).max() <= 1e-9


def test_a_second_person_moves_the_plan_and_is_reported(robot):
    two = _planner(robot, TWO, (ARM4, ARM4))
    alone = two.step(START, 0.0, [_forecast(0.0, person="A"), None]).X
    two.reset()
    near = ARM + np.array([0.05, -0.5, 0.0])  # B's arm near the arm's path
    step = two.step(START, 0.0, [_forecast(0.0, person="A"), _forecast(0.0, near, person="B")])
    assert step.success and np.abs(step.X - alone).max() > 1e-3
    (other,) = step.others
    assert other.person == "B" and other.human == ARM4 and np.allclose(other.means[0], near)
    layout = two.problem.layout
    assert two._p[layout.slice("people_present")].tolist() == [1.0, 1.0]


def test_people_of_different_models_in_one_cell(robot):
    spec = people_spec(ONE, (ARM4, UOLA_SKELETON))
    assert spec.people == (4, 11) and spec.human_joints[4:] == UOLA_SKELETON.points
    planner = _planner(robot, spec, (ARM4, UOLA_SKELETON))
    skeleton = np.vstack([ARM + [0.0, -1.5, 0.0]] * 3)[:11]
    step = planner.step(START, 0.0, [_forecast(0.0, person="tracker"), _forecast(0.0, skeleton, "skeleton")])
    assert step.success and step.others[0].human == UOLA_SKELETON


def test_structural_mistakes_are_config_errors(robot):
    two = _planner(robot, TWO, (ARM4, ARM4))
    with pytest.raises(ConfigError, match="3 people's forecasts .* built for 2"):
        two.step(START, 0.0, [_forecast(0.0)] * 3)
    with pytest.raises(ConfigError, match="human model 'uola11' but the planner declared 'arm4'"):
        skeleton = np.zeros((11, 3)) + [0.0, 2.0, 1.0]
        two.step(START, 0.0, [_forecast(0.0), _forecast(0.0, skeleton, "B", UOLA_SKELETON)])
    with pytest.raises(ConfigError, match="share an id"):
        two.step(START, 0.0, [_forecast(0.0, person="A"), _forecast(0.0, person="A")])
    with pytest.raises(ConfigError, match="a sequence of them"):
        two.step(START, 0.0, {"A": _forecast(0.0)})
    with pytest.raises(ConfigError, match="1 human models were given but .* built for 2 people"):
        _planner(robot, TWO, ARM4)
    with pytest.raises(ConfigError, match="2 human models were given but .* built for 1 people"):
        _planner(robot, ONE, (ARM4, ARM4))
    with pytest.raises(ConfigError, match="has 4 points per row but its human model 'uola11' has 11"):
        _forecast(0.0, human=UOLA_SKELETON)
    with pytest.raises(ConfigError, match="person = 3"):
        Forecast(np.arange(2.0), np.zeros((2, 4, 3)), np.tile(np.eye(3), (2, 4, 1, 1)), person=3)


@pytest.mark.parametrize(
    ("people", "match"),
    [
        ((4, 3), "summing to the 8 human_joints"),
        ((8, 0), "integers >= 1"),
        ("44", "expected the number of points"),
        ((1,) * 9, "MAX_PEOPLE"),
    ],
)
def test_bad_people_are_refused(people, match):
    joints = ARM4.points * 2 if people != (1,) * 9 else ARM4.points * 2 + ("x",)
    with pytest.raises(ConfigError, match=match):
        replace(TWO, people=people, human_joints=joints)


def test_a_person_has_distinct_points_and_the_head_is_the_first_persons():
    with pytest.raises(ConfigError, match="person 1 have duplicates"):
        ProblemSpec(human_joints=("a", "b", "a", "a"), people=(2, 2), head=None, terms=("goal",))
    with pytest.raises(ConfigError, match="among the first person's human_joints"):
        ProblemSpec(human_joints=("a", "b", "head", "c"), people=(2, 2), head="head")
    assert ProblemSpec(human_joints=("a", "b"), people=(2,), head=None, terms=("goal",)).people == ()  # default key


def test_one_person_problems_keep_their_structure_key(robot):
    """The default spec's key is what it was before several people (no recompilation of any cached solver)."""
    assert Problem(robot, ONE).structure_key() != Problem(robot, TWO).structure_key()
    assert "people_present" not in Problem(robot, ONE).layout.names


def test_the_monitor_metrics_per_person_and_for_the_nearest():
    """Two people: A far, B in contact at the second frame; the totals are the nearest's, ``people`` each one's."""
    robot = load_robot("panda")
    fk = Problem(robot, ONE).fk
    origins, _ = positions(fk, np.tile(START, (4, 1)))
    base = np.zeros((3, 11, 3)) + [3.0, 3.0, 1.0]  # far from the arm
    b = base.copy()
    b[1] = origins[1, -1]  # every point of B on the last link origin at frame 1
    human = np.stack([base, b], axis=1)
    monitor = Monitor(robot, UOLA_SKELETON, MonitorSettings(), fk)
    states = ["normal"] * 3
    m = monitor_metrics(origins, human, np.zeros_like(human), states, 0.01, monitor.rule, UOLA_SKELETON)
    a_only = monitor_metrics(origins, base, np.zeros_like(base), states, 0.01, monitor.rule, UOLA_SKELETON)
    assert m["people"][0]["contact_frames"] == 0 and m["people"][1]["contact_frames"] == 1
    assert m["contact_frames"] == 1 and m["min_separation_control"] == m["people"][1]["min_separation_control"]
    assert m["people"][0]["min_separation_control"] == a_only["min_separation_control"]
    assert m["people"][1]["intrusion"] > 0.0 == m["people"][0]["intrusion"]
    assert "people" not in a_only


def test_the_cell_transforms():
    joints = np.random.default_rng(0).normal(size=(5, 11, 3))
    turned = opposite_side(HumanMotion(np.arange(5.0), joints)).joints
    # Rigid: every distance between points is kept; the heights too; the sides swap.
    d = np.linalg.norm(joints[:, :, None] - joints[:, None], axis=-1)
    assert np.allclose(np.linalg.norm(turned[:, :, None] - turned[:, None], axis=-1), d)
    assert np.allclose(turned[..., 2], joints[..., 2]) and np.allclose(turned[..., 1], -joints[..., 1])
    walk = passer_by(joints[0], 1.2, 1.0, 10.0)
    torso = walk.joints[:, UOLA_SKELETON.index("torso")]
    speeds = np.linalg.norm(np.diff(torso, axis=0), axis=1) / np.diff(walk.times)
    assert np.allclose(torso[:, 0], WALK_X) and np.isclose(speeds.max(), 1.2)
    assert np.isclose(np.interp(2.5, walk.times, torso[:, 1]), 0.0, atol=1e-9)  # crosses y = 0 1.5 s after t0
    with pytest.raises(ConfigError, match="passer-by speed 2.0"):
        passer_by(joints[0], 2.0, 0.0, 1.0)


def test_the_pair_scene_set_is_deterministic():
    names = uola_pairs([1, 2, 3, 4, 5, 6, 7, 8])
    assert len(names) == 16 and len(set(names)) == 16
    assert names[:9] == [f"uola-{a}+{a % 8 + 1}" for a in range(1, 9)] + ["uola-1+3"]
    assert names[12:] == ["uola-1+2+walk10", "uola-2+3+walk12", "uola-3+4+walk14", "uola-4+5+walk16"]


def test_pair_and_three_person_scenes_load(data_dir):
    from casadi_hri.sim.scenario import load_scenario

    pair = load_scenario("uola-120+303", data_dir)
    assert pair.name == "uola-120+303" and pair.spec.people == (11, 11)
    assert [p.person for p in pair.human.people] == ["uola-120", "uola-303"]
    assert pair.human.measure(pair.human.start_time).shape == (2, 11, 3)
    three = load_scenario("uola-120+303+walk14", data_dir)
    assert three.spec.people == (11, 11, 11) and three.human.people[2].person == "walker-1.4"
    with pytest.raises(ConfigError, match="online predictors, not 'recorded'"):
        load_scenario("uola-120+303", data_dir, predictor="recorded")
    with pytest.raises(ConfigError, match="unknown scenario"):
        load_scenario("uola-120+303+walk20", data_dir)


# --- the property: people entering and leaving keep the safety invariant ------------------------------------------
RATE, PERIOD = 100.0, 0.5  # [Hz] control, [s] replanning
THREE = ProblemSpec(horizon=3, n_goals=1, terms=("goal", "smoothness", "distance"), z_floor=0.0, head=None)
THREE = people_spec(THREE, (UOLA_SKELETON,) * 3)
OUTSIDE = np.array([4.0, 4.0, 1.0])  # [m] where a person who left the cell stands
START_DISTANCE = 2.5  # [m] from the first EE position, the least distance at which a person entering is first seen
ENTRY_MARGIN = 0.05  # [m] of S - S_p at least, where a person entering is first seen


@pytest.fixture(scope="module")
def three_solver(robot):
    return WindowSolver(Problem(robot, THREE), SolverOptions(max_iter=40))


def _cell_run(robot, solver, presence, speeds, heading, monitor: bool = True) -> tuple[np.ndarray, dict]:
    """Three people, each present or not per window (absent: masked in the forecast, standing outside the cell),
    the present ones walking toward the arm's first EE position along ``heading`` at ``speeds`` [m/s], with a
    forecast of their true future; the robot's own loop (Planner.step, then Planner.command at every tick). Returns
    the executed path at the ticks and the monitor metrics recomputed from the positions against everyone.

    A person entering is first seen at START_DISTANCE from that EE position or farther, where the monitor's
    S - S_p against the arm's motion then is at least ENTRY_MARGIN: a sensed field reaches beyond the protective
    distance (ISO 13855). Nothing can keep the rule against a person who appears inside it: at full speed (2.8 m/s
    at a point of the arm) and 1.6 m/s walking, S_p is about 4.7 m."""
    fk = solver.problem.fk
    _, ee = positions(fk, START[None])
    rest = np.zeros((11, 3))
    rest[:, 2] = np.linspace(1.5, 0.9, 11)
    entries: dict[int, tuple[float, float]] = {}  # person -> (the time they entered [s], their distance then [m])

    def person(i: int, t: float, window: int) -> np.ndarray:
        if not presence[window][i]:
            return OUTSIDE + rest + [i, 0.0, 0.0]
        entered, distance = entries[i]
        walked = speeds[i] * (t - entered) * heading[i]
        return ee[0] - distance * heading[i] + walked + rest - rest[5] + [0.0, 0.0, 0.3]

    settings_ = PlannerSettings(replan_every=2, terminal_phase=False, monitor=monitor)
    weights = {"goal": 5.0, "smoothness": 0.1, "distance": 0.1}
    planner = Planner(
        robot, (UOLA_SKELETON,) * 3, THREE, Task.between(robot, START, TARGET), weights, settings_, solver
    )

    def enter(i: int, window: int, q: np.ndarray) -> None:
        """Record in ``entries`` where person i, entering at this window, is first seen."""
        t = PERIOD * window
        v = planner.filter.governor.v if planner.filter.governor.active else np.zeros(robot.nq)
        walking = np.broadcast_to(speeds[i] * heading[i], rest.shape)
        distance = START_DISTANCE
        for _ in range(100):
            entries[i] = (t, distance)
            margin = planner.filter.monitor.check(q, v, person(i, t, window), walking).margin
            if margin >= ENTRY_MARGIN:
                return
            distance += ENTRY_MARGIN - margin + 0.01
        raise AssertionError(f"person {i} finds no entry outside S_p")

    q, ticks, measured, states = START.copy(), [START.copy()], [], []
    for window in range(len(presence)):
        t = PERIOD * window
        for i in range(3):
            if presence[window][i] and not (window > 0 and presence[window - 1][i]):
                enter(i, window, q)
        times = t + THREE.dt * np.arange(THREE.knots)
        covs = np.tile(0.01 * np.eye(3), (len(times), 11, 1, 1))
        forecasts = [
            Forecast(times, np.stack([person(i, s, window) for s in times]), covs, f"p{i}")
            if presence[window][i]
            else None
            for i in range(3)
        ]
        step = planner.step(q, t, forecasts)
        assert np.all(step.X >= robot.lower - 1e-9) and np.all(step.X <= robot.upper + 1e-9)
        for k in range(round(PERIOD * RATE)):
            now = t + k / RATE
            points = np.stack([person(i, now, window) for i in range(3)])
            velocities = (points - np.stack([person(i, now - 1 / RATE, window) for i in range(3)])) * RATE
            states.append(planner.command(points, velocities).state)
            measured.append((points, velocities))
            ticks.append(planner.filter.governor.q.copy())
        q = ticks[-1]
    path = np.array(ticks)
    rule = planner.filter.monitor
    stops = [rule.stop_time(qd) for qd in np.diff(path, axis=0) * RATE]
    human, velocity = (np.array([m[j] for m in measured]) for j in (0, 1))
    origins = positions(fk, path)[0]
    return path, monitor_metrics(origins, human, velocity, states, 1 / RATE, rule.rule, UOLA_SKELETON, stops)


def _headings(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    headings = [rng.normal(size=3) * [1, 1, 0] for _ in range(3)]
    return [h / max(np.linalg.norm(h), 1e-9) for h in headings]


@settings(max_examples=6, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    presence=st.lists(st.lists(st.booleans(), min_size=3, max_size=3), min_size=4, max_size=4),
    speeds=st.lists(st.floats(0.0, 1.6), min_size=3, max_size=3),
    seed=st.integers(0, 2**16),
)
def test_people_entering_and_leaving_keep_the_safety_invariant(robot, three_solver, presence, speeds, seed):
    """People entering and leaving (masked) between windows: at every control tick the executed motion keeps the
    position, velocity and acceleration limits, and the monitor's rule holds against everyone."""
    path, metrics = _cell_run(robot, three_solver, presence, speeds, _headings(seed))
    v = np.diff(path, axis=0) * RATE
    assert invariant_violations(path, v, robot.lower, robot.upper, robot.velocity_limit, 1 / RATE, tol=1e-7) == []
    accelerations = np.abs(np.diff(np.vstack([np.zeros((1, robot.nq)), v]), axis=0)) * RATE
    assert np.all(accelerations <= robot.acceleration_limit * (1 + 1e-9))
    assert metrics["violations"] == 0


def test_the_property_is_not_vacuous(robot, three_solver):
    """Three people walking at the arm at 1.6 m/s: without the monitor the executed motion violates the rule, with it
    the arm slows or stops and none does."""
    presence, speeds, headings = [[True, True, True]] * 4, [1.6] * 3, _headings(0)
    free = _cell_run(robot, three_solver, presence, speeds, headings, monitor=False)[1]
    kept = _cell_run(robot, three_solver, presence, speeds, headings)[1]
    assert free["violations"] > 0
    assert kept["violations"] == 0 and kept["stops"] + kept["slowdowns"] > 0
    assert PARKED[2] < -8.0  # an absent person's points are parked far below the arm, never screened


# --- the scene set, the bench, a short run ------------------------------------------------------------------------
def test_eval_uola_pairs_dispatch_and_misuse(monkeypatch, capsys, data_dir, tmp_path):
    from casadi_hri.cli import main
    from casadi_hri.studies import evaluation
    from casadi_hri.studies.report import uola_files

    calls = {}
    monkeypatch.setattr(evaluation, "uola_dev", lambda *args, **kwargs: calls.update(kwargs))
    argv = ["eval", "--scenes", "uola-pairs", "--data-dir", str(data_dir), "--out-dir", str(tmp_path)]
    assert main(argv) == 0 and calls["scene_set"] == "uola-pairs"
    assert main([*argv, "--only", "120"]) == 2
    assert "--only selects UOLA dev scenes" in capsys.readouterr().err
    assert uola_files("uola-pairs") == (
        "uola_pairs.md",
        "uola_pairs_diagnostics.md",
        "uola_pairs.json",
        "uola_pairs.png",
    )
    monkeypatch.undo()
    with pytest.raises(ConfigError, match="unknown scene set"):
        evaluation.uola_dev(data_dir, tmp_path, scene_set="uola-crowd")


def test_bench_people_dispatch(monkeypatch, tmp_path):
    from casadi_hri.cli import main
    from casadi_hri.studies import bench_report

    calls = []
    monkeypatch.setattr(bench_report, "people_bench", lambda *args: calls.append(args) or 0)
    assert main(["bench", "--people", "--repeats", "2", "--out-dir", str(tmp_path)]) == 0
    assert calls[0][1:4] == (tmp_path, 2, None)


def test_the_bench_cell(data_dir):
    from casadi_hri.sim.scenario import load_scenario
    from casadi_hri.studies.people_bench import with_people

    scene = load_scenario("paper-120", data_dir)
    one, three = with_people(scene, 1), with_people(scene, 3)
    assert one.spec.separation and one.spec.people == () and one.human.others == ()
    assert three.spec.people == (11, 11, 11) and [p.person for p in three.human.others] == ["across", "walker"]
    assert three.spec.separation_spheres == one.spec.separation_spheres  # the same screening K


def test_a_pair_run_carries_every_person(data_dir):
    """Two windows of uola-120+303, interpreted: the result names both people, carries B's truth and forecasts, and
    its metrics hold each one's separation under their id; the file round-trips."""
    from casadi_hri.sim.scenario import load_scenario, run_scenario

    scene = load_scenario("uola-120+303", data_dir, predictor="cv")
    scene = replace(scene, sim=replace(scene.sim, windows=2, target_in_last_window=False))
    scene = replace(scene, planning=replace(scene.planning, terminal_phase=False, monitor=True))
    result = run_scenario(scene)
    assert result.people == ["uola-120", "uola-303"] and [o["id"] for o in result.others] == ["uola-303"]
    assert result.others[0]["joints"].shape == result.human_truth["joints"].shape
    assert all(r.others[0]["id"] == "uola-303" for r in result.replans if r.others)
    people = result.metrics["people"]
    assert set(people) == {"uola-120", "uola-303"}
    nearest = min(p["min_separation_control"] for p in people.values())
    assert result.metrics["min_separation_control"] == nearest and result.metrics["violations"] == 0
    assert result.human_joints == list(UOLA_SKELETON.points)  # the designated person's points
    from casadi_hri.metrics.run import knot_metrics, truth_at_knots

    truth_t = result.human_truth["times"]
    each = [
        truth_at_knots(result.times, truth_t, j) for j in (result.human_truth["joints"], result.others[0]["joints"])
    ]
    seps = [knot_metrics(result.points, h, result.q[-1], lambda q: (0.0, 0.0))["min_separation"] for h in each]
    assert result.metrics["min_separation"] == min(seps)  # the knots' separation is the nearest person's


def test_the_per_person_table():
    """The monitored section's table per person: totals of contact frames and violations, the least separation and
    the summed intrusion, by role; nothing for scenes of one person."""
    from casadi_hri.studies.monitored import COLUMNS
    from casadi_hri.studies.monitored_table import people_markdown

    def person(contact: int, separation: float) -> dict:
        return {"contact_frames": contact, "violations": 0, "min_separation_control": separation, "intrusion": 0.5}

    two = {c: {"people": {"uola-1": person(3, -0.1), "uola-2": person(1, 0.2)}} for c in COLUMNS}
    three = {
        c: {"people": {"uola-2": person(2, 0.3), "uola-3": person(0, 0.4), "walker-1.2": person(5, -0.2)}}
        for c in COLUMNS
    }
    text = people_markdown({"uola-1+2": two, "uola-2+3+walk12": three})
    lines = text.splitlines()
    contact = next(line for line in lines if line.startswith("| designated (2 scenes): frames in contact"))
    assert contact.count("| 5 ") == len(COLUMNS)
    passer = next(line for line in lines if line.startswith("| passer-by (1 scenes): least separation"))
    assert passer.count("-0.200") == len(COLUMNS)
    across = next(line for line in lines if line.startswith("| across the table (2 scenes): intrusion"))
    assert across.count("1.000") == len(COLUMNS)
    assert people_markdown({"uola-1": {c: {} for c in COLUMNS}}) == ""
