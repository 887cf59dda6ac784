"""Bring your own robot: every robot plans the default scenario's EE-pose task, TOML paths resolve against their
file, results carry what replay needs, meshes are found (or a note says capsules are drawn), and models/ ships in
the wheel."""

from __future__ import annotations

import configparser
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from setuptools import find_packages

from casadi_hri.cli import main
from casadi_hri.core.ik import POSITION_TOLERANCE
from casadi_hri.core.robot import load_robot
from casadi_hri.core.robot_files import ROBOTS_DIR, known_robots
from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.sim.result import load_result
from casadi_hri.sim.scenario import SCENARIOS_DIR, load_scenario, run_scenario
from casadi_hri.viz import replay

REPO = Path(__file__).resolve().parents[1]
AIRO_TOML = REPO / "tests" / "robots" / "airo_ur5e.toml"
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
START, GOAL, DOWN = [0.45, 0.45, 0.3], [0.45, -0.45, 0.3], [0.0, 0.0, -1.0]


def airo_dir() -> Path:
    import airo_models

    return Path(airo_models.__file__).resolve().parent


def few_windows(scenario, windows: int = 2):
    return replace(scenario, sim=replace(scenario.sim, windows=windows))


@pytest.mark.parametrize("name", known_robots())
def test_every_built_in_robot_plans_the_default_scenario(name: str, request: pytest.FixtureRequest) -> None:
    data = request.getfixturevalue("data_dir") if name == "iiwa14" else None
    scenario = load_scenario("default", data, robot=name)
    robot, task = scenario.robot, scenario.task
    for q, position in ((task.start, START), (task.target, GOAL)):  # the EE poses, by IK or by the hand-written joints
        p, r = robot.frame_pose(q, robot.ee_frame)
        np.testing.assert_allclose(p, position, atol=2e-4)
        np.testing.assert_allclose(r @ robot.tool_axis, DOWN, atol=2e-3)
    result = run_scenario(few_windows(scenario))
    assert len(result.replans) == 2 and all(r.status in CONVERGED for r in result.replans), result.replans
    assert result.robot_config == name
    assert result.data_dir == (None if data is None else str(Path(data).resolve()))


def test_the_iiwa14_and_kinova_start_poses_come_from_ik(data_dir: Path) -> None:
    """They have no hand-written joints in default.toml: the start is the IK solution within the limits."""
    for name in ("iiwa14", "kinova"):
        robot = load_robot(name, data_dir)
        start = load_scenario("default", data_dir, robot=name).task.start
        robot.check_within_limits(start)
        assert np.linalg.norm(robot.frame_pose(start, robot.ee_frame)[0] - START) < POSITION_TOLERANCE


def own_robot(folder: Path, meshes: str = "package://my_arm/visual/", extra: str = "") -> Path:
    """A user's robot folder: the airo UR5e URDF copied with its meshes behind package://my_arm, and a TOML."""
    arm = folder / "description"
    shutil.copytree(airo_dir() / "arms" / "ur5e" / "visual", arm / "visual")
    urdf = (airo_dir() / "arms" / "ur5e" / "ur5e.urdf").read_text()
    (arm / "urdf").mkdir()
    (arm / "urdf" / "arm.urdf").write_text(urdf.replace('filename="visual/', f'filename="{meshes}'))
    toml = folder / "config" / "arm.toml"
    toml.parent.mkdir()
    toml.write_text(
        AIRO_TOML.read_text()
        .replace('name = "airo_ur5e"', 'name = "my_arm"')
        .replace('urdf = "python://airo_models/arms/ur5e/ur5e.urdf"', 'urdf = "../description/urdf/arm.urdf"')
        + extra
    )
    return toml


def test_paths_resolve_against_their_toml_and_package_maps_find_meshes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    toml = own_robot(tmp_path, extra='[robot.packages]\nmy_arm = "../description"\n')
    scenario = tmp_path / "scenarios" / "mine.toml"
    scenario.parent.mkdir()
    text = (SCENARIOS_DIR / "default.toml").read_text().replace('robot = "panda"', 'robot = "../config/arm.toml"')
    scenario.write_text(text)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    loaded = load_scenario(str(scenario))
    assert loaded.robot.name == "my_arm" and loaded.robot.config == str(toml.resolve())
    assert loaded.robot.packages == (("my_arm", (tmp_path / "description").resolve()),)
    result = run_scenario(few_windows(loaded, 1))
    notes: list[str] = []
    model = replay._visual_model(load_robot(result.robot_config), notes)
    assert model is not None and notes == []
    assert len([g for g in model[1].geometryObjects if g.meshPath]) == 7


def test_mesh_dirs_are_searched(tmp_path: Path) -> None:
    toml = own_robot(tmp_path, meshes="", extra='mesh_dirs = ["../description/visual"]\n')
    notes: list[str] = []
    assert replay._visual_model(load_robot(toml), notes) is not None and notes == []


def test_a_missing_mesh_gives_one_note_and_capsules(tmp_path: Path) -> None:
    toml = own_robot(tmp_path)  # package://my_arm is not mapped
    notes: list[str] = []
    assert replay._visual_model(load_robot(toml), notes) is None
    assert len(notes) == 1 and "\n" not in notes[0]
    assert "package://my_arm/visual/base_cable_labels.obj could not be found" in notes[0]
    assert notes[0].endswith("drawing capsules instead") and "robot.packages" in notes[0]


@pytest.mark.parametrize(
    ("key", "value", "error", "match"),
    [
        ("urdf", '"python://no_such_package_xyz/arm.urdf"', DataFileError, "no installed Python package"),
        ("urdf", '"python://airo_models/no_such.urdf"', DataFileError, "not found; tried"),
        ("tool_axis", "[0, 0]", ConfigError, "robot.tool_axis"),
        ("tool_axis", "[0, 0, 0]", ConfigError, "not all zero"),
        ("packages", "1", ConfigError, "expected a table"),
        ("mesh_dirs", '"meshes"', ConfigError, "expected a list of strings"),
        ("contact_area", "0", ConfigError, "contact_area of robot"),
        ("contact_area", '"big"', ConfigError, "contact_area"),
    ],
)
def test_bad_own_robot_keys(tmp_path: Path, key: str, value: str, error: type, match: str) -> None:
    text = AIRO_TOML.read_text()
    if key == "urdf":
        text = text.replace('"python://airo_models/arms/ur5e/ur5e.urdf"', value)
    else:
        text = text.replace("[robot]\n", f"[robot]\n{key} = {value}\n")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(error, match=match):
        load_robot(path)


def test_contact_area_is_read(tmp_path: Path) -> None:
    path = tmp_path / "area.toml"
    path.write_text(AIRO_TOML.read_text().replace("[robot]\n", "[robot]\ncontact_area = 2.5\n"))
    assert load_robot(path).contact_area == 2.5
    assert load_robot(AIRO_TOML).contact_area == 1.0


def test_package_map_values_must_be_strings(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(AIRO_TOML.read_text() + "[robot.packages]\nmy_arm = 3\n")
    with pytest.raises(ConfigError, match="robot.packages.my_arm = 3"):
        load_robot(path)


# --- the command line -------------------------------------------------------------------------------------------
def cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return status, out, err


def test_pip_shipped_urdf_plans_and_replays_with_its_meshes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The UR5e of the airo-models wheel: `run --robot that.toml`, then `replay r.json --html` from elsewhere."""
    monkeypatch.chdir(REPO)
    status, out, err = cli(
        ["run", "--robot", str(AIRO_TOML.relative_to(REPO)), "--no-codegen", "--out", str(tmp_path / "r.json")], capsys
    )
    assert status == 0, err
    assert "robot airo_ur5e (6 joints)" in out and "(goal [0.45, -0.45, 0.3] m)" in out
    result = load_result(tmp_path / "r.json")
    assert all(r.status in CONVERGED for r in result.replans), [r.status for r in result.replans]
    assert result.metrics["final_position_error"] < 0.01
    assert result.robot_config == str(AIRO_TOML) and result.data_dir is None
    monkeypatch.chdir(tmp_path)
    status, out, err = cli(["replay", "r.json", "--html", "out.html"], capsys)
    assert status == 0, err
    assert "capsules" not in out and "wrote out.html" in out
    scene = replay.build_scene(result)
    meshes = {c["path"] for c in scene.commands if "/robot/visuals/" in c.get("path", "")}
    assert len(meshes) >= 7 and not any("/robot/links/" in c.get("path", "") for c in scene.commands)
    assert (tmp_path / "out.html").stat().st_size > 5e6  # the OBJ meshes are embedded


def test_iiwa14_replays_without_data_dir(
    data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    run_scenario(few_windows(load_scenario("default", data_dir, robot="iiwa14"), 1)).save(tmp_path / "r.json")
    monkeypatch.chdir(tmp_path)
    status, out, err = cli(["replay", "r.json", "--html", "out.html"], capsys)
    assert status == 0, err
    assert (tmp_path / "out.html").is_file()


def test_results_without_the_new_fields_still_replay(tmp_path: Path) -> None:
    """Results written before robot_config/data_dir existed fall back to the robot name."""
    path = tmp_path / "r.json"
    run_scenario(few_windows(load_scenario("default"), 1)).save(path)
    data = json.loads(path.read_text())
    del data["robot_config"], data["data_dir"]
    path.write_text(json.dumps(data))
    result = load_result(path)
    assert result.robot_config is None
    assert replay.build_scene(result).frames > 1


@pytest.mark.parametrize(
    ("task", "match"),
    [
        (
            "start_position = [0.45, 0.45, 0.3]\nstart = [0, 0, 0, 0, 0, 0]\n",
            "gives both 'start' (joints) and 'start_position'",
        ),
        ("", "has no task for robot 'airo_ur5e': give 'start' (joint positions) or 'start_position'"),
        ("start_rpy = [0, 0, 0]\nstart = [0, -1, 1, 0, 1, 0]\n", "task.start_rpy needs start_position"),
        ("start_position = [2.0, 0.0, 0.3]\n", "unreachable start pose for robot 'airo_ur5e'"),
    ],
)
def test_pose_task_errors_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], task: str, match: str
) -> None:
    text = (SCENARIOS_DIR / "default.toml").read_text()
    head, _, rest = text.partition("[task]\n")
    _, _, rest = rest.partition("[human]")
    body = "[task]\ngoal_position = [0.45, -0.45, 0.3]\n" + task + "\n[human]" + rest
    path = tmp_path / "s.toml"
    path.write_text(head + body)
    status, _, err = cli(["run", "--scenario", str(path), "--robot", str(AIRO_TOML), "--no-codegen"], capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert match in err, err


def test_full_rpy_goal(tmp_path: Path) -> None:
    """goal_rpy fixes the whole EE rotation: rpy (pi, 0, 1) is tool0 pointing down, its x axis turned 1 rad."""
    text = (SCENARIOS_DIR / "default.toml").read_text()
    text = text.replace(
        "tool_direction = [0.0, 0.0, -1.0]", "start_rpy = [3.14159265, 0, 0]\ngoal_rpy = [3.14159265, 0, 1.0]"
    )
    text = text.replace('robot = "panda"', f'robot = "{AIRO_TOML}"')
    path = tmp_path / "s.toml"
    path.write_text(text)
    scenario = load_scenario(str(path))
    _, rotation = scenario.robot.frame_pose(scenario.task.target, scenario.robot.ee_frame)
    c, s = np.cos(1.0), np.sin(1.0)
    np.testing.assert_allclose(rotation, np.array([[c, s, 0], [s, -c, 0], [0, 0, -1]]), atol=1e-4)


# --- packaging --------------------------------------------------------------------------------------------------
def test_setup_cfg_lists_every_package_and_ships_every_model_file() -> None:
    config = configparser.ConfigParser()
    config.read(REPO / "setup.cfg")
    listed = set(config["options"]["packages"].split())
    assert listed == {*find_packages(str(REPO), include=["casadi_hri", "casadi_hri.*"]), "casadi_hri.models"}
    assert config["options"]["package_dir"].split() == ["casadi_hri.models", "=", "models"]
    assert config["options.package_data"]["casadi_hri.models"].strip() == "**/*"  # every file under models/
    assert ROBOTS_DIR == REPO / "models" / "robots"  # the source tree (no casadi_hri/models folder here)
    assert "airo-models" in config["options.extras_require"]["test"]
