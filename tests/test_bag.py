"""``casadi-hri export r.json --bag DIR``: a ROS 2 bag that rosbags reads back with every topic, the right message
counts and the run's numbers; its error paths."""

from __future__ import annotations

import builtins
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from casadi_hri.cli import main
from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.ros2 import bag
from casadi_hri.ros2.topics import COMMAND, HUMAN_POINTS, JOINT_STATES, MONITOR, MONITOR_KEYS, TRAJECTORY, TYPES
from casadi_hri.sim.result import RunResult
from casadi_hri.sim.scenario import load_scenario, run_scenario

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

WINDOWS = 3


@pytest.fixture(scope="module")
def result_file(tmp_path_factory) -> tuple[RunResult, Path]:
    scenario = load_scenario("default")
    short = replace(scenario, sim=replace(scenario.sim, windows=WINDOWS))
    result = run_scenario(short)
    path = tmp_path_factory.mktemp("bag") / "r.json"
    result.save(path)
    return result, path


def _read(folder: Path) -> tuple[dict[str, int], dict[str, str], dict[str, list]]:
    store = get_typestore(Stores.ROS2_JAZZY)
    messages: dict[str, list] = {}
    with Reader(folder) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, stamp, raw in reader.messages():
            messages.setdefault(connection.topic, []).append((stamp, store.deserialize_cdr(raw, connection.msgtype)))
    return counts, types, messages


def test_the_bag_holds_every_topic_with_the_right_counts_and_values(result_file, tmp_path, capsys) -> None:
    result, path = result_file
    folder = tmp_path / "run_bag"
    assert main(["export", str(path), "--bag", str(folder)]) == 0
    assert "wrote the bag" in capsys.readouterr().out
    counts, types, messages = _read(folder)
    trace = result.monitor
    steps = len(trace["times"]) - 1
    assert len(result.replans) == WINDOWS
    assert counts == {
        JOINT_STATES: steps + 1,
        COMMAND: steps,
        MONITOR: steps,
        TRAJECTORY: WINDOWS,
        HUMAN_POINTS: len(result.human_truth["times"]),
    }
    assert types == TYPES
    # The numbers: the command of step i reaches the trace's q[i + 1] at the step's velocity.
    q, times = np.asarray(trace["q"]), np.asarray(trace["times"])
    stamp, command = messages[COMMAND][7]
    assert stamp == round(times[7] * 1e9)
    assert list(command.name) == list(result.joint_names)
    np.testing.assert_allclose(command.position, q[8])
    np.testing.assert_allclose(command.velocity, (q[8] - q[7]) / (times[8] - times[7]))
    _, monitor = messages[MONITOR][7]
    values = {kv.key: kv.value for kv in monitor.status[0].values}
    assert tuple(values) == MONITOR_KEYS and values["state"] == trace["state"][7]
    margin = trace["separation"][7] - trace["protective_distance"][7]
    assert float(values["margin"]) == pytest.approx(margin, rel=1e-5, abs=1e-9)
    _, plan = messages[TRAJECTORY][1]
    np.testing.assert_allclose([p.positions for p in plan.points], result.replans[1].plan_q)
    dt = result.settings["problem"]["dt"]
    assert [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in plan.points][-1] == pytest.approx(
        dt * (len(plan.points) - 1)
    )
    _, person = messages[HUMAN_POINTS][3]
    positions = [[p.position.x, p.position.y, p.position.z] for p in person.poses]
    np.testing.assert_allclose(positions, result.human_truth["joints"][3])


def test_export_needs_an_output_and_never_writes_over_a_folder(result_file, tmp_path, capsys) -> None:
    _, path = result_file
    assert main(["export", str(path)]) == 2
    assert "give --csv DIR, --bag DIR or both" in capsys.readouterr().err
    (tmp_path / "taken").mkdir()
    assert main(["export", str(path), "--bag", str(tmp_path / "taken")]) == 2
    assert "exists; expected a new folder" in capsys.readouterr().err
    assert main(["export", str(path), "--bag", str(tmp_path / "missing" / "bag")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]  # no staging folder left behind


def test_a_result_without_a_monitor_trace_is_refused(result_file, tmp_path) -> None:
    result, _ = result_file
    with pytest.raises(DataFileError, match="no control-rate monitor trace"):
        bag.export_bag(replace(result, monitor=None), tmp_path / "bag")
    assert not (tmp_path / "bag").exists()
    assert list(tmp_path.iterdir()) == []


def test_without_rosbags_the_export_says_which_extra(result_file, tmp_path, monkeypatch) -> None:
    result, _ = result_file
    real_import = builtins.__import__

    def no_rosbags(name, *args, **kwargs):
        if name.startswith("rosbags"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rosbags)
    with pytest.raises(ConfigError, match=r"casadi_hri\[bag\]"):
        bag.export_bag(result, tmp_path / "bag")
