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
from casadi_hri.export import FILES
from casadi_hri.sim.result import RunResult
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
