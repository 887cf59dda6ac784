"""The newcomer's first hour: progress on long steps (and quiet otherwise), one-line warnings, --version, --flags as
the README writes it, files that say what made them, output folders created when missing."""

from __future__ import annotations

import json
import re
import time
import warnings
from pathlib import Path

import pytest

from casadi_hri import __version__, progress, provenance
from casadi_hri.cli import build_parser, join_option_values, main
from casadi_hri.human.prediction import cached_predictor
from casadi_hri.human.prediction.base import TrainingSettings

TINY = TrainingSettings(max_files=20, max_samples=800, n_components=3)


@pytest.fixture
def terminal(monkeypatch: pytest.MonkeyPatch):
    """stderr pretends to be a terminal and progress appears after 0.05 s."""
    monkeypatch.setattr(progress, "enabled", lambda: not progress._QUIET)
    monkeypatch.setattr(progress, "DELAY", 0.05)
    monkeypatch.setattr(progress, "REFRESH", 0.02)
    yield
    progress.set_quiet(False)


def test_activity_shows_elapsed_time_on_a_terminal(terminal, capsys) -> None:
    with progress.activity("compiling the solver"):
        time.sleep(0.3)
    assert "compiling the solver: 00:00" in capsys.readouterr().err


def test_bar_counts_the_steps_on_a_terminal(terminal, capsys) -> None:
    for _ in progress.bar(range(3), "eval --paper", unit="scene"):
        time.sleep(0.05)
    err = capsys.readouterr().err
    assert "eval --paper" in err and "/3 [" in err and "scene/s" in err


def test_progress_is_quiet_with_quiet_and_off_a_terminal(terminal, capsys, monkeypatch) -> None:
    progress.set_quiet(True)
    with progress.activity("compiling"):
        time.sleep(0.2)
    list(progress.bar(range(3), "steps"))
    assert capsys.readouterr().err == ""
    monkeypatch.undo()  # the real test: pytest's stderr is not a terminal
    progress.set_quiet(False)
    assert not progress.enabled()
    with progress.activity("compiling"):
        time.sleep(0.1)
    assert capsys.readouterr().err == ""


def test_gmr_training_shows_progress_and_summarises_sklearn_warnings(
    terminal, data_dir: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    from casadi_hri.human.prediction import gmr

    original = gmr.GaussianMixture

    def capped(**kwargs):  # one EM iteration: sklearn warns that EM did not converge
        return original(max_iter=1, **kwargs)

    monkeypatch.setattr(gmr, "GaussianMixture", capped)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a raw warning would fail the test
        cached_predictor("gmr", data_dir, 0, TINY, tmp_path)
    err = capsys.readouterr().err
    assert "training the gmr predictor on uola/train" in err
    assert err.count("note: the GMR mixture's EM stopped at its 1-iteration cap") == 1
    assert "ConvergenceWarning" not in err


def test_version(capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"casadi-hri {__version__}"


def test_flags_value_starting_with_a_dash_works_as_the_readme_writes_it() -> None:
    assert join_option_values(["run", "--flags", "-O2"]) == ["run", "--flags=-O2"]
    assert join_option_values(["codegen", "--flags", "-O2 -g", "--force"]) == ["codegen", "--flags=-O2 -g", "--force"]
    assert join_option_values(["run", "--flags", "--solver", "x"]) == ["run", "--flags", "--solver", "x"]
    args = build_parser().parse_args(join_option_values(["run", "--flags", "-O2 -march=native"]))
    assert args.flags == ("-O2", "-march=native")
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert '--flags "-O2"' in readme  # the form this test makes work


def test_readme_lists_every_command_and_has_a_first_hour() -> None:
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    commands = build_parser()._subparsers._group_actions[0].choices
    for name in commands:
        assert f"`casadi-hri {name}" in readme, name
    assert "## First hour" in readme


def test_provenance_names_the_command_data_folder_machine_and_version(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(provenance, "_COMMAND", ["casadi-hri", "bench", "predict", "--data-dir", "my data"])
    record = provenance.provenance(tmp_path)
    assert record["command"] == "casadi-hri bench predict --data-dir 'my data'"
    assert record["data_dir"] == str(tmp_path.resolve())
    assert record["casadi_hri"].startswith(__version__)
    assert "logical cores" in record["machine"]
    header = provenance.markdown_header(tmp_path)
    assert header.startswith("<!--") and "command: casadi-hri bench predict" in header
    json.dumps(record)


def test_ci_runs_the_readme_test_command() -> None:
    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    command = re.search(r"&& (python -m pytest [^#\n]*?)\s*(#|$)", readme, re.M).group(1)
    ci_lines = [line.strip() for line in (root / ".ci" / "run").read_text().splitlines()]
    assert command in ci_lines, command


def test_readme_layout_names_every_module() -> None:
    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    layout = readme[readme.index("## Layout") : readme.index("## Results")]
    files = (root / "casadi_hri").rglob("*.py")
    modules = {p.name for p in files if p.name != "__init__.py" and p.parent.name != "costs"}  # costs/: one a term
    missing = sorted(name for name in modules if f"`{name}`" not in layout)
    assert not missing, missing
    packages = {p.parent.name for p in (root / "casadi_hri").rglob("__init__.py")} - {"casadi_hri", "costs"}
    assert all(f"`{name}/`" in layout for name in packages), packages
