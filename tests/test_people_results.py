"""Issue 27: several people in one result file (RunResult.others, .people, ReplanRecord.others), their checks on
load, the replay of every person in their own colour with the nearest one named, and their CSV tables.

The two-person results are made from the default run: person B is the designated person's ground truth and
forecast moved by a rigid transform (a rotation about z and a shift), or a constructed case in which B is nearer.
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from casadi_hri.exceptions import DataFileError
from casadi_hri.export import FILES, export_csv
from casadi_hri.human.motion import JOINT_NAMES
from casadi_hri.limits import MAX_PEOPLE, MAX_PERSON_ID_CHARS
from casadi_hri.sim.person_keys import person_keys
from casadi_hri.sim.result import RunResult, load_result
from casadi_hri.sim.scenario import load_scenario, run_scenario
from casadi_hri.viz import builder, page, replay
from tests.test_cli_errors import run_cli
from tests.test_replay import ERROR_HOOK, TREE_DUMP, TREE_ID, _needs_chromium

ANGLE = np.radians(40.0)  # [rad] B's rotation about z, around the world origin
ROTATION = np.array([[np.cos(ANGLE), -np.sin(ANGLE), 0.0], [np.sin(ANGLE), np.cos(ANGLE), 0.0], [0.0, 0.0, 1.0]])
SHIFT = np.array([0.15, -0.25, 0.0])  # [m]
FAR = np.array([3.0, 0.0, 0.0])  # [m] a shift that puts a person well away from the robot
HOSTILE_ID = "<script>alert(1)</script>"
PURPLE = np.array([0x8E, 0x44, 0xAD]) / 255  # PERSON_COLORS[0][0], B's skeleton


def _moved(points: np.ndarray) -> np.ndarray:
    """Points (..., 3) [m] under B's rigid transform."""
    return np.asarray(points) @ ROTATION.T + SHIFT


def _with_b(result: RunResult, b_id: str = "B", joints: np.ndarray | None = None) -> RunResult:
    """``result`` with a second person ``b_id``: the truth moved rigidly (or ``joints``), and each replan's forecast
    of them (means moved, covariances rotated)."""
    truth = result.human_truth["joints"]
    records = [
        replace(
            r,
            others=[
                {"id": b_id, "means": _moved(r.human_means), "covs": ROTATION @ r.human_covs @ ROTATION.T},
            ],
        )
        for r in result.replans
    ]
    other = {"id": b_id, "joints": _moved(truth) if joints is None else joints}
    return replace(result, others=[other], people=["A", b_id], replans=records)


@pytest.fixture(scope="module")
def default_result() -> RunResult:
    return run_scenario(load_scenario("default"))


@pytest.fixture(scope="module")
def two(default_result: RunResult) -> RunResult:
    return _with_b(default_result)


@pytest.fixture(scope="module")
def saved_two(two: RunResult, tmp_path_factory: pytest.TempPathFactory) -> dict:
    path = tmp_path_factory.mktemp("people") / "two.json"
    two.save(path)
    return json.loads(path.read_text())


# --- the file format -------------------------------------------------------------------------------------------
def test_two_people_round_trip(two: RunResult, tmp_path: Path) -> None:
    two.save(tmp_path / "two.json")
    back = load_result(tmp_path / "two.json")
    assert back == two
    assert back.people == ["A", "B"] and [o["id"] for o in back.others] == ["B"]
    np.testing.assert_array_equal(back.others[0]["joints"], _moved(two.human_truth["joints"]))
    np.testing.assert_array_equal(back.replans[2].others[0]["covs"], two.replans[2].others[0]["covs"])
    for array in (back.others[0]["joints"], back.replans[0].others[0]["means"], back.replans[0].others[0]["covs"]):
        assert array.dtype == float and not array.flags.writeable
    assert back != replace(two, people=["A", "C"])


def test_one_person_writes_empty_lists_and_old_files_load(default_result: RunResult, tmp_path: Path) -> None:
    data = default_result.to_dict()
    assert data["others"] == [] and data["people"] == [] and all(r["others"] == [] for r in data["replans"])
    del data["others"], data["people"]
    for record in data["replans"]:
        del record["others"]
    (tmp_path / "old.json").write_text(json.dumps(data))
    old = load_result(tmp_path / "old.json")
    assert old.others == [] and old.people == [] and old.replans[0].others == []
    assert old == default_result


def _entry(data: dict, case: str) -> None:
    """Make ``data`` (a saved two-person result) malformed as in ``case``."""
    b, forecast = data["others"][0], data["replans"][0]["others"][0]
    changes = {
        "joints of another length": lambda: b.update(joints=b["joints"][:-1]),
        "second person's joints": lambda: (
            data["others"].append({"id": "C", "joints": [row[:5] for row in b["joints"]]}),
            data["people"].append("C"),
        ),
        "a person twice": lambda: (data["others"].append(dict(b)), data["people"].append("B")),
        "people not matching others": lambda: data.update(people=["A", "C"]),
        "others without people": lambda: data.update(people=[]),
        "others without a truth": lambda: data.update(human_truth=None),
        "an unknown field": lambda: b.update(colour="red"),
        "an empty id": lambda: b.update(id=""),
        "an id with a newline": lambda: (b.update(id="B\nC"), data.update(people=["A", "B\nC"])),
        "an id too long": lambda: (b.update(id="B" * 65), data.update(people=["A", "B" * 65])),
        "too many people": lambda: (
            data["others"].extend({**b, "id": f"P{i}"} for i in range(MAX_PEOPLE)),
            data["people"].extend(f"P{i}" for i in range(MAX_PEOPLE)),
        ),
        "a forecast of no one": lambda: forecast.update(id="Z"),
        "forecast means of other joints": lambda: forecast.update(means=[row[:4] for row in forecast["means"]]),
        "forecast covs of another length": lambda: forecast.update(covs=forecast["covs"][:2]),
        "a forecast without covs": lambda: forecast.pop("covs"),
    }
    changes[case]()


MALFORMED = {
    "joints of another length": "'others[0].joints' has shape (1200, 11, 3); expected (1201, 11, 3)",
    "second person's joints": "'others[1].joints' has shape (1201, 5, 3); expected (1201, 11, 3)",
    "a person twice": "'others' names a person twice",
    "people not matching others": "'people' is ['A', 'C']; expected the designated person's id, then",
    "others without people": "'people' is []",
    "others without a truth": "'others' needs 'human_truth'",
    "an unknown field": "result.schema.json at others[0]",
    "an empty id": "result.schema.json at others[0].id",
    "an id with a newline": "'people[1]' must be a non-empty id of printable characters",
    "an id too long": f"MAX_PERSON_ID_CHARS = {MAX_PERSON_ID_CHARS}",
    "too many people": f"the number of 'people' = {MAX_PEOPLE + 2} is beyond the limit MAX_PEOPLE = {MAX_PEOPLE}",
    "a forecast of no one": "replans[0].others[0].id 'Z' is not a person of 'others' ['B']",
    "forecast means of other joints": "'replans[0].others[0].means' has shape (6, 4, 3); expected (*, 11, 3)",
    "forecast covs of another length": "'replans[0].others[0].covs' has shape (2, 11, 3, 3); expected (6, 11, 3, 3)",
    "a forecast without covs": "result.schema.json at replans[0].others[0]",
}


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_people_are_refused_in_one_line(saved_two: dict, tmp_path: Path, case: str) -> None:
    data = json.loads(json.dumps(saved_two))
    _entry(data, case)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(DataFileError) as error:
        load_result(path)
    message = str(error.value)
    assert MALFORMED[case] in message and "\n" not in message, message


def test_malformed_people_are_one_line_in_the_cli(saved_two: dict, tmp_path: Path, capsys) -> None:
    data = json.loads(json.dumps(saved_two))
    _entry(data, "second person's joints")
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    for argv in (["replay", str(path), "--html", str(tmp_path / "r.html")], ["export", str(path), "--csv", "csv"]):
        assert "others[1].joints" in run_cli(argv, capsys)
    assert not (tmp_path / "r.html").exists()


def test_person_keys_are_safe_and_distinct() -> None:
    ids = ["B", "b", "truth", HOSTILE_ID, "../x y", "", "Ü" * 80, "b-1"]
    keys = person_keys(ids)
    assert keys[:6] == ["B", "b-1", "truth-2", "_script_alert_1___script_", "___x_y", "_"]
    assert all(re.fullmatch(r"[A-Za-z0-9_-]{1,70}", k) for k in keys)
    assert len({k.lower() for k in keys}) == len(keys)  # b-1 (from "b") and "b-1" itself do not collide


# --- the replay --------------------------------------------------------------------------------------------------
def _objects(scene: builder.ReplayScene) -> dict[str, dict]:
    return {c["path"]: c["object"] for c in scene.commands if c["type"] == "set_object"}


def _color(obj: dict) -> int:
    return obj["materials"][0]["color"]


def test_replay_draws_the_second_person_in_their_own_colour(two: RunResult) -> None:
    scene = replay.build_scene(two)
    objects = _objects(scene)
    root = builder.ROOT
    for part in ("truth/joints/head", "truth/bones/", "prediction/joints/head", "ellipsoids/head"):
        assert any(p.startswith(f"{root}/human/B/{part}") for p in objects), part
    truth_b, truth_a = objects[f"{root}/human/B/truth/joints/head"], objects[f"{root}/human/truth/joints/head"]
    assert _color(truth_b) == builder.PERSON_COLORS[0][0] != _color(truth_a) == builder.COLORS["truth"]
    assert _color(objects[f"{root}/human/B/prediction/joints/head"]) == builder.PERSON_COLORS[0][1]
    assert _color(objects[f"{root}/human/B/ellipsoids/head"]) == builder.PERSON_COLORS[0][2]
    labels = [row["label"] for row in scene.page["legend"]]
    assert "person A (designated), ground truth" in labels and "person B, ground truth" in labels
    assert "person B: forecast means and 95 % ellipsoids" in labels
    assert [row.get("person") for row in scene.page["legend"] if "ground truth" in row["label"]] == [0, 1]


def test_person_palette_is_distinct_and_covers_max_people() -> None:
    assert len(builder.PERSON_COLORS) >= MAX_PEOPLE - 1
    colours = [c for row in builder.PERSON_COLORS for c in row]
    base = {v for k, v in builder.COLORS.items() if not k.startswith("person")}
    assert len(set(colours)) == len(colours) and not set(colours) & base


def test_replay_escapes_the_ids(default_result: RunResult, tmp_path: Path) -> None:
    hostile = _with_b(default_result, HOSTILE_ID)
    hostile.save(tmp_path / "hostile.json")
    scene = replay.build_scene(load_result(tmp_path / "hostile.json"))
    assert any("/human/_script_alert_1___script_/truth/" in p for p in _objects(scene))
    html = page.scene_html(scene)
    assert "<script>alert(1)" not in html
    assert "person \\u003cscript\\u003ealert(1)\\u003c/script\\u003e, ground truth" in html


def test_nearest_person_is_named_and_drives_the_alert(default_result: RunResult) -> None:
    """B is the designated truth itself and A is moved 3 m away, for the first half of the run; then the other way
    round. The overlay names B, then A, and the red link is that of the person near the robot."""
    times, truth = default_result.human_truth["times"], default_result.human_truth["joints"]
    half = times[len(times) // 2]
    first = (times < half)[:, None, None]
    a_joints, b_joints = np.where(first, truth + FAR, truth), np.where(first, truth, truth + FAR)
    crossed = _with_b(replace(default_result, human_truth={"times": times, "joints": a_joints}), joints=b_joints)
    frames = replay.build_scene(crossed).page["frames"]
    t = np.array(frames["time"])
    early, late = np.flatnonzero(t < half - 0.1), np.flatnonzero(t > half + 0.1)
    assert {frames["nearest"][i] for i in early} == {1} and {frames["nearest"][i] for i in late} == {0}
    assert all(frames["distance"][i].startswith("nearest: B, separation ") for i in early)
    assert all(frames["distance"][i].startswith("nearest: A, separation ") for i in late)
    # Against one person who is always near: the same separations and the same red link, frame by frame.
    near = replay.build_scene(default_result)
    scene = replay.build_scene(crossed)
    switch = np.abs(t - half) < 0.1  # where a frame may fall between the two truth samples of the switch
    for i in np.flatnonzero(~switch):
        assert scene.page["frames"]["distance"][i].split(", ", 1)[1] == near.page["frames"]["distance"][i]
    tracks = {a["path"]: a["clip"]["tracks"] for a in scene.commands[-1]["animations"] if "/robot/alert/" in a["path"]}
    near_tracks = {a["path"]: a["clip"]["tracks"] for a in near.commands[-1]["animations"] if "/alert/" in a["path"]}
    assert tracks == near_tracks
    assert "nearest of 2 people" in " ".join(scene.notes)


def test_nearest_person_picks_the_smallest_separation(default_result: RunResult) -> None:
    points, truth = default_result.points[:4], default_result.human_truth["joints"][:4]
    sep, segment, clearance, nearest = replay.nearest_person(points, [truth + FAR, truth, truth + 2 * FAR])
    np.testing.assert_array_equal(nearest, 1)
    np.testing.assert_allclose(sep, replay.closest_segments(points, truth)[0], atol=0)
    np.testing.assert_allclose(clearance, np.linalg.norm(points[:, :, None] - truth[:, None], axis=-1).min((1, 2)))


def test_replay_refuses_more_than_max_people(two: RunResult) -> None:
    crowd = [{**two.others[0], "id": f"P{i}"} for i in range(MAX_PEOPLE)]
    with pytest.raises(DataFileError, match=f"is beyond the limit MAX_PEOPLE = {MAX_PEOPLE}"):
        replay.build_scene(replace(two, others=crowd, people=["A", *(o["id"] for o in crowd)], replans=[]))


# --- the CSV export ----------------------------------------------------------------------------------------------
def test_export_writes_a_table_per_other_person(two: RunResult, tmp_path: Path) -> None:
    written = export_csv(two, tmp_path / "csv")
    assert sorted(p.name for p in written) == sorted([*FILES, "human_B.csv"])
    header, *rows = list(csv.reader((tmp_path / "csv" / "human_B.csv").open(newline="")))
    assert header == next(csv.reader((tmp_path / "csv" / "human.csv").open(newline="")))
    assert header[1:4] == [f"{JOINT_NAMES[0]}_{axis} [m]" for axis in "xyz"]
    table = np.array(rows, dtype=float)
    np.testing.assert_array_equal(table[:, 0], two.human_truth["times"])
    np.testing.assert_array_equal(table[:, 1:].reshape(-1, len(JOINT_NAMES), 3), two.others[0]["joints"])


def test_export_file_names_are_safe(two: RunResult, tmp_path: Path) -> None:
    others = [{**two.others[0], "id": name} for name in ("../x y", "B", "b")]
    result = replace(two, others=others, people=["A", "../x y", "B", "b"], replans=[])
    names = {p.name for p in export_csv(result, tmp_path / "csv")}
    assert {"human____x_y.csv", "human_B.csv", "human_b-2.csv"} <= names
    assert sorted(p.name for p in (tmp_path / "csv").iterdir()) == sorted(names)  # nothing outside the folder


# --- the page in a headless Chromium -----------------------------------------------------------------------------
def test_browser_shows_both_people_and_names_the_nearest(two: RunResult, tmp_path: Path) -> None:
    _needs_chromium()
    extra = page.seek_script(2.0) + TREE_DUMP
    html = page.scene_html(replay.build_scene(two), extra).replace("<head>", "<head>" + ERROR_HOOK, 1)
    (tmp_path / "two.html").write_text(html)
    png = tmp_path / "two.png"
    dom = page.screenshot(tmp_path / "two.html", png, size=(800, 600), budget_ms=1000, dump_dom=True)
    match = re.search(rf'<pre id="{TREE_ID}">(.*?)</pre>', dom, re.S)
    assert match, f"no scene tree in the page: {dom[-500:]}"
    report = json.loads(match.group(1).replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&"))
    assert report["errors"] == []
    assert {f"/meshcat/human/B/truth/joints/{name}" for name in JOINT_NAMES} <= set(report["tree"])
    assert re.search(r"nearest: [AB], separation", dom)
    assert "\u2190 nearest" in dom  # the legend marks the nearest person
    image = imread(png)[..., :3]
    purple = np.all(np.abs(image - PURPLE) < 0.25, axis=-1) & (image[..., 2] > image[..., 1] + 0.15)
    assert purple.mean() > 1e-4, f"B's skeleton is not on the screenshot ({purple.mean():.5f} of the pixels)"
