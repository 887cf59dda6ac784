"""The result file's JSON Schema (casadi_hri/result.schema.json) validates the results that the code produces, and
rejects malformed ones; the CSV export writes every table with its header."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest

from casadi_hri.cli import main
from casadi_hri.exceptions import DataFileError
from casadi_hri.export import FILES, export_csv
from casadi_hri.sim.result import RunResult, load_result
from casadi_hri.sim.scenario import load_scenario, run_scenario
from casadi_hri.studies.baselines import full_horizon, nominal

jsonschema = pytest.importorskip("jsonschema")


@pytest.fixture(scope="module")
def validator():
    schema = json.loads(files("casadi_hri").joinpath("result.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.fixture(scope="module")
def default_result() -> RunResult:
    return run_scenario(load_scenario("default"))


def _saved(result: RunResult, path: Path) -> dict:
    result.save(path)
    return json.loads(path.read_text())


def test_schema_validates_the_default_run_and_the_baselines(validator, default_result, tmp_path) -> None:
    scenario = load_scenario("default")
    for name, result in (("nmpc", default_result), ("nominal", nominal(scenario))):
        validator.validate(_saved(result, tmp_path / f"{name}.json"))
    assert default_result.metrics["min_separation"] < default_result.metrics["min_point_distance"]
    assert set(default_result.metrics["distance_definitions"]) == {"min_point_distance", "min_separation"}


def test_schema_validates_a_paper_run_and_the_full_horizon(validator, data_dir: Path, tmp_path) -> None:
    scenario = load_scenario("paper-120", data_dir)
    validator.validate(_saved(run_scenario(scenario), tmp_path / "paper.json"))
    validator.validate(_saved(full_horizon(scenario), tmp_path / "full.json"))


def test_schema_validates_fallbacks_and_open_fields(validator, default_result, tmp_path) -> None:
    records = [replace(r, status="solve_failed: test", fallback="decelerate", cost={}) for r in default_result.replans]
    metrics = {**default_result.metrics, "monitor": {"state": ["normal"]}, "new_metric": 1.0}
    result = replace(default_result, replans=records, metrics=metrics, settings={**default_result.settings, "x": 1})
    validator.validate(_saved(result, tmp_path / "fallback.json"))


@pytest.mark.parametrize(
    ("field", "value"),
    [("robot", 3), ("times", "0,1"), ("task", {"task_knots": "28"}), ("replans", [{"time": 0.0}]), ("q", [[None]])],
)
def test_schema_rejects_malformed_results(validator, default_result, tmp_path, field, value) -> None:
    data = _saved(default_result, tmp_path / "r.json")
    data[field] = value
    with pytest.raises(jsonschema.ValidationError):
        validator.validate(data)


def test_export_writes_csv_tables_with_headers(default_result, tmp_path, capsys) -> None:
    result = replace(default_result, replans=[replace(default_result.replans[0], status="=cmd|x")])
    result.save(tmp_path / "r.json")
    out = tmp_path / "new" / "csv"  # created when missing
    assert main(["export", str(tmp_path / "r.json"), "--csv", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)
    q = list(csv.reader((out / "q.csv").open()))
    assert q[0] == ["t [s]", *(f"{j} [rad]" for j in result.joint_names)]
    np.testing.assert_allclose(np.array(q[1:], dtype=float)[:, 1:], result.q, rtol=0, atol=0)
    u = list(csv.reader((out / "u.csv").open()))
    assert len(u) - 1 == len(result.u) and u[0][1].endswith("[rad/s]")
    human = list(csv.reader((out / "human.csv").open()))
    assert human[0][1:4] == ["right_shoulder_x [m]", "right_shoulder_y [m]", "right_shoulder_z [m]"]
    replans = list(csv.DictReader((out / "replans.csv").open()))
    assert replans[0]["status"] == "'=cmd|x"  # no spreadsheet formula
    assert float(replans[0]["latency [ms]"]) == pytest.approx(1e3 * result.replans[0].latency)
    assert main(["export", str(tmp_path / "r.json"), "--csv", str(out / "q.csv")]) == 2
    assert "is a file" in capsys.readouterr().err


# --- issue 28, item 5: hostile result files are refused on load in one line --------------------------------------
def _hostile(data: dict, case: str) -> str:
    """The text of a result file ``data`` changed as in ``case``."""
    data = json.loads(json.dumps(data))
    record, monitor = data["replans"][0], data["monitor"]
    changes = {
        "null latency": lambda: record.update(latency=None),
        "null time": lambda: record.update(time=None),
        "null cost": lambda: record["cost"].update(goal=None),
        "null knot time": lambda: data["times"].__setitem__(1, None),
        "state of the wrong type": lambda: monitor.update(state=[1] * len(monitor["state"])),
        "state not a list": lambda: monitor.update(state="normal"),
        "unknown state": lambda: monitor.update(state=["moving"] * len(monitor["state"])),
        "empty monitor": lambda: data.update(monitor={}),
        "monitor of empty lists": lambda: data.update(monitor={key: [] for key in monitor}),
        "monitor fields of other lengths": lambda: monitor.update(sdot=monitor["sdot"][:2]),
        "monitor q of another width": lambda: monitor.update(q=[row[:1] for row in monitor["q"]]),
        "monitor not a mapping": lambda: data.update(monitor=[1]),
        "null monitor sdot": lambda: monitor["sdot"].__setitem__(0, None),
        "metric a string": lambda: data["metrics"].update(min_separation="far"),
    }
    if case in changes:
        changes[case]()
        return json.dumps(data)
    text = json.dumps(data)
    if case == "integer of 100,000 digits":
        return text.replace('"knot": 0', '"knot": ' + "1" * 100_000, 1)
    if case == "NaN":
        return text.replace('"latency": ', '"latency": NaN, "_": ', 1)
    assert case == "1e999"
    return text.replace('"latency": ', '"latency": 1e999, "_": ', 1)


HOSTILE = [
    "null latency",
    "null time",
    "null cost",
    "null knot time",
    "state of the wrong type",
    "state not a list",
    "unknown state",
    "empty monitor",
    "monitor of empty lists",
    "monitor fields of other lengths",
    "monitor q of another width",
    "monitor not a mapping",
    "null monitor sdot",
    "metric a string",
    "integer of 100,000 digits",
    "NaN",
    "1e999",
]
SCHEMA_CHECKS_LENGTHS = ("monitor fields of other lengths", "monitor q of another width")  # load_result checks them


@pytest.fixture(scope="module")
def saved_default(default_result, tmp_path_factory) -> dict:
    path = tmp_path_factory.mktemp("saved") / "r.json"
    default_result.save(path)
    data = json.loads(path.read_text())
    assert data["monitor"] and data["replans"][0]["cost"]
    return data


@pytest.mark.parametrize("case", HOSTILE)
def test_hostile_result_is_one_line_in_replay_and_export(saved_default, validator, tmp_path, capsys, case):
    from tests.test_cli_errors import run_cli

    text = _hostile(saved_default, case)
    path = tmp_path / "r.json"
    path.write_text(text)
    if case not in (*SCHEMA_CHECKS_LENGTHS, "integer of 100,000 digits", "NaN", "1e999"):
        with pytest.raises(jsonschema.ValidationError):
            validator.validate(json.loads(text))  # the schema itself rejects it
    for argv in (["replay", str(path), "--html", str(tmp_path / "r.html")], ["export", str(path), "--csv", "csv"]):
        assert f"{path}: " in run_cli(argv, capsys)
    assert not (tmp_path / "r.html").exists()


def test_load_result_validates_against_the_schema(saved_default, tmp_path):
    """A field the old hand-written checks did not look at (a metric's type) is refused through the schema."""
    data = {**saved_default, "metrics": {**saved_default["metrics"], "success": "yes"}}
    (tmp_path / "r.json").write_text(json.dumps(data))
    with pytest.raises(DataFileError, match=r"does not match result.schema.json at metrics.success"):
        load_result(tmp_path / "r.json")


@pytest.mark.parametrize("text", ["=1+1", "+1", "-cmd", "@SUM(A1)", "\t=1", "\r=1", '=HYPERLINK("http://x","y")'])
def test_csv_text_cells_that_look_like_formulas_are_text(default_result, tmp_path, text):
    record = replace(default_result.replans[0], status=text, predictor=text)
    result = replace(default_result, replans=[record], joint_names=[text, *default_result.joint_names[1:]])
    out = tmp_path / "csv"
    export_csv(result, out)
    replans = list(csv.DictReader((out / "replans.csv").open(newline="")))
    assert replans[0]["status"] == "'" + text and replans[0]["predictor"] == "'" + text
    assert list(csv.reader((out / "q.csv").open(newline="")))[0][1] == f"'{text} [rad]"


def test_csv_negative_numbers_stay_numbers(default_result, tmp_path):
    out = tmp_path / "csv"
    export_csv(default_result, out)
    rows = list(csv.reader((out / "u.csv").open(newline="")))[1:]
    cells = [cell for row in rows for cell in row[1:]]
    negative = [cell for cell in cells if cell.startswith("-")]
    assert negative and all(float(cell) < 0 for cell in negative)  # no apostrophe: a number, not text


def test_non_finite_cost_term_is_left_out_and_the_file_reloads(default_result, tmp_path):
    record = replace(default_result.replans[0], cost={**default_result.replans[0].cost, "distance": np.inf})
    replace(default_result, replans=[record, *default_result.replans[1:]]).save(tmp_path / "r.json")
    loaded = load_result(tmp_path / "r.json")
    assert "distance" not in loaded.replans[0].cost and "goal" in loaded.replans[0].cost
