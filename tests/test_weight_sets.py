"""Named weight sets: the stored ones, a write/read round trip, and every error path."""

from __future__ import annotations

import pytest

from casadi_hri.core.costs import TERM_NAMES
from casadi_hri.exceptions import ConfigError
from casadi_hri.sim.scenario import SCENARIOS_DIR
from casadi_hri.sim.scenario_file import read_scenario_file
from casadi_hri.studies.weight_sets import WeightSet, known_weight_sets, load_weight_set, write_weight_set


def test_the_stored_sets_name_their_commands():
    assert {"paper", "calibrated", "tuned"} <= set(known_weight_sets())
    paper_scenario = read_scenario_file(SCENARIOS_DIR / "paper.toml")
    assert load_weight_set("paper").weights == paper_scenario["weights"]
    assert load_weight_set("calibrated").command.startswith("casadi-hri calibrate --data-dir ")
    assert load_weight_set("tuned").command.startswith("casadi-hri tune --data-dir ")


def test_round_trip_with_extra_tables(tmp_path):
    weights = dict.fromkeys(TERM_NAMES, 0.5)
    stored = WeightSet("mine", weights, "casadi-hri tune --x", "DATA", 'a "quoted" line', {"more": {"a": [1.0, 2.0]}})
    path = write_weight_set(stored, tmp_path)
    assert path == tmp_path / "mine.toml"
    assert load_weight_set("mine", tmp_path) == stored


@pytest.mark.parametrize(
    ("weights", "message"),
    [
        ({"distance": 1.0}, "missing terms"),
        ({**dict.fromkeys(TERM_NAMES, 1.0), "speed": 1.0}, r"unknown terms \['speed'\]"),
        ({**dict.fromkeys(TERM_NAMES, 1.0), "goal": -1.0}, "expected finite numbers >= 0"),
        ({**dict.fromkeys(TERM_NAMES, 1.0), "goal": float("nan")}, "expected finite numbers >= 0"),
        ({**dict.fromkeys(TERM_NAMES, 1.0), "goal": True}, "expected finite numbers >= 0"),
    ],
)
def test_bad_weights_are_refused(weights, message):
    with pytest.raises(ConfigError, match=message):
        WeightSet("bad", weights, "cmd")


def test_load_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown weight set 'tuned' \(made by casadi-hri tune\)"):
        load_weight_set("tuned", tmp_path)
    (tmp_path / "broken.toml").write_text("[weights\n")
    with pytest.raises(ConfigError, match="malformed TOML"):
        load_weight_set("broken", tmp_path)
    (tmp_path / "nocommand.toml").write_text("[weight_set]\nname = 'x'\n[weights]\ngoal = 1.0\n")
    with pytest.raises(ConfigError, match="with a command and a"):
        load_weight_set("nocommand", tmp_path)
