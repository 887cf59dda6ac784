"""Issue 28, item 6 (commands), and issue 25's CLI frictions: unbounded work is refused in one line (exit 2, before
the work), ``eval --only`` runs a subset, the run header names the robot used, and text echoed from a file has its
control characters escaped. No test here solves a window."""

from __future__ import annotations

import time

import pytest

from casadi_hri import limits
from casadi_hri.cli import main
from casadi_hri.commands import printable
from casadi_hri.commands import run as run_command
from casadi_hri.exceptions import ConfigError
from tests.test_cli_errors import run_cli, scenario_toml
from tests.test_properties import _small_result as small_result


def _quick(argv: list[str], capsys, seconds: float = 30.0) -> str:
    start = time.perf_counter()
    line = run_cli(argv, capsys)
    assert time.perf_counter() - start < seconds
    return line


# --- bounded work ----------------------------------------------------------------------------------------------
def test_bench_windows_beyond_the_limit(capsys):
    line = _quick(["bench", "--quick", "--windows", "100000"], capsys)
    assert f"beyond the limit MAX_BENCH_WINDOWS = {limits.MAX_BENCH_WINDOWS}" in line


@pytest.mark.parametrize(("speed", "limit"), [("1e308", "MAX_REPLAY_SPEED"), ("1e-300", "MIN_REPLAY_SPEED")])
def test_replay_speed_beyond_the_limits(tmp_path, capsys, speed, limit):
    small_result().save(tmp_path / "r.json")
    argv = ["replay", str(tmp_path / "r.json"), "--speed", speed, "--html", str(tmp_path / "r.html")]
    assert f"the limit {limit}" in _quick(argv, capsys)
    assert not (tmp_path / "r.html").exists()


@pytest.mark.parametrize("command", [["tune"], ["train-predictor"], ["bench", "predict"]])
def test_seed_of_2_to_the_40(capsys, data_dir, command):
    line = _quick([*command, "--data-dir", str(data_dir), "--seed", str(2**40)], capsys)
    assert "beyond the limit MAX_SEED = 4294967295" in line


# --- eval --only -------------------------------------------------------------------------------------------------
def test_eval_only_runs_the_subset(monkeypatch, data_dir, tmp_path):
    from casadi_hri.studies import evaluation

    calls = {}
    monkeypatch.setattr(evaluation, "uola_dev", lambda *args, **kwargs: calls.update(kwargs))
    argv = ["eval", "--scenes", "uola-dev", "--only", "120, 303,120", "--data-dir", str(data_dir)]
    assert main([*argv, "--out-dir", str(tmp_path)]) == 0
    assert calls["scenes"] == (120, 303)


@pytest.mark.parametrize(
    ("only", "expected"),
    [
        ("999", "UOLA dev scenes [999] are not usable"),
        ("120,x", "expected comma-separated scene numbers"),
        (",", "expected comma-separated scene numbers"),
        ("-1", "expected comma-separated scene numbers"),
    ],
)
def test_eval_only_unknown_scene(capsys, data_dir, tmp_path, only, expected):
    argv = ["eval", "--scenes", "uola-dev", "--only", only, "--data-dir", str(data_dir), "--out-dir", str(tmp_path)]
    assert expected in _quick(argv, capsys)


def test_eval_only_is_for_scenes(capsys, data_dir, tmp_path):
    argv = ["eval", "--paper", "--only", "120", "--data-dir", str(data_dir), "--out-dir", str(tmp_path)]
    assert "--only selects UOLA dev scenes" in run_cli(argv, capsys)


# --- the run header; text from files ---------------------------------------------------------------------------
def _header(monkeypatch, capsys, argv: list[str]) -> str:
    """The lines ``run`` prints before it builds its solver (stopped there)."""

    def stop(*_):
        raise ConfigError("stopped before the solver")

    monkeypatch.setattr(run_command, "_planner", stop)
    assert main(["run", *argv]) == 2
    return capsys.readouterr().out


@pytest.mark.parametrize("robot", [None, "ur5"])
def test_run_header_names_the_robot_used(monkeypatch, capsys, robot):
    out = _header(monkeypatch, capsys, [] if robot is None else ["--robot", robot])
    first = out.splitlines()[0]
    if robot is None:
        assert first.startswith("scenario default, robot panda: ")
    else:
        assert first.startswith("scenario default, robot ur5 (--robot): ")
    assert "Panda" not in out


def test_scenario_description_with_terminal_escapes_is_escaped(monkeypatch, capsys, tmp_path):
    hostile = "\\u001b]0;pwned\\u0007\\u001b[2Jclear\\r\\nnext"  # TOML escapes: OSC title, clear screen, CR LF
    replacement = f'description = "{hostile}"'.replace("\\", "\\\\")  # re.subn reads backslashes
    path = scenario_toml(tmp_path, edit=(r'^description = ".*"$', replacement))
    out = _header(monkeypatch, capsys, ["--scenario", str(path)])
    assert "\x1b" not in out and "\x07" not in out and "\r" not in out
    assert "\\x1b]0;pwned\\x07\\x1b[2Jclear\\r\\nnext" in out.splitlines()[0]


def test_error_lines_escape_control_characters(monkeypatch, capsys):
    def fail(*_):
        raise ConfigError("bad\x1b[31m\nsecond line")

    monkeypatch.setattr(run_command, "_planner", fail)
    line = run_cli(["run"], capsys)
    assert line.endswith("bad\\x1b[31m\\nsecond line")


@pytest.mark.parametrize(("text", "shown"), [("é ✓ tab\there", "é ✓ tab\\there"), ("\x9b\x7f", "\\x9b\\x7f")])
def test_printable(text, shown):
    assert printable(text) == shown
