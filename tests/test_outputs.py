"""Issue 28, item 4: every file a command writes goes through one writer (casadi_hri.storage.atomic_write).

An output folder whose file names are symbolic links (to a file outside it) or FIFOs: every command that writes
refuses in one line with exit 2, before its work, and nothing outside the folder changes (the link's target keeps its
bytes, the FIFO stays a FIFO, no temporary file is left). A command never replaces one of its own inputs. The
writer's own checks (at write time, whatever the command checked before) are tested on the writer.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from casadi_hri import storage
from casadi_hri.cli import main
from casadi_hri.exceptions import DataFileError
from casadi_hri.studies import plots
from casadi_hri.studies.bench_report import BENCH_FILES
from casadi_hri.studies.report import UOLA_FILES, paper_files
from casadi_hri.studies.tuning import STUDY_FILE
from tests.test_cli_errors import run_cli, scenario_toml
from tests.test_properties import _small_result as small_result

VICTIM = b"precious bytes outside the output folder\n"


def _hostile(folder: Path, name: str, kind: str, victim: Path) -> Path:
    """Make ``folder/name`` a symbolic link to ``victim`` or a FIFO; return it."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    if kind == "symlink":
        path.symlink_to(victim)
    else:
        os.mkfifo(path)
    return path


@pytest.fixture
def victim(tmp_path) -> Path:
    path = tmp_path / "outside" / "victim.txt"
    path.parent.mkdir()
    path.write_bytes(VICTIM)
    return path


def _unchanged(path: Path, kind: str, victim: Path) -> None:
    assert victim.read_bytes() == VICTIM
    assert stat.S_ISLNK(os.lstat(path).st_mode) if kind == "symlink" else stat.S_ISFIFO(os.lstat(path).st_mode)
    assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]


KINDS = ("symlink", "fifo")


def _refused(argv: list[str], capsys, path: Path, kind: str, victim: Path) -> None:
    line = run_cli(argv, capsys)
    assert "cannot write" in line and path.name in line, line
    _unchanged(path, kind, victim)


@pytest.mark.parametrize("kind", KINDS)
def test_run_out(tmp_path, capsys, victim, kind):
    out = _hostile(tmp_path / "out", "run.json", kind, victim)
    _refused(["run", "--out", str(out)], capsys, out, kind, victim)


@pytest.mark.parametrize("kind", KINDS)
def test_replay_html(tmp_path, capsys, victim, kind):
    small_result().save(tmp_path / "r.json")
    out = _hostile(tmp_path / "out", "r.html", kind, victim)
    _refused(["replay", str(tmp_path / "r.json"), "--html", str(out)], capsys, out, kind, victim)


@pytest.mark.parametrize("name", ["q.csv", "replans.csv"])
@pytest.mark.parametrize("kind", KINDS)
def test_export_csv(tmp_path, capsys, victim, kind, name):
    small_result().save(tmp_path / "r.json")
    out = _hostile(tmp_path / "csv", name, kind, victim)
    _refused(["export", str(tmp_path / "r.json"), "--csv", str(out.parent)], capsys, out, kind, victim)
    assert sorted(p.name for p in out.parent.iterdir()) == [name]  # nothing written before the refusal


@pytest.mark.parametrize("name", UOLA_FILES)
@pytest.mark.parametrize("kind", KINDS)
def test_eval_scenes(tmp_path, capsys, victim, data_dir, kind, name):
    out = _hostile(tmp_path / "results", name, kind, victim)
    argv = ["eval", "--scenes", "uola-dev", "--data-dir", str(data_dir), "--out-dir", str(out.parent)]
    _refused(argv, capsys, out, kind, victim)


@pytest.mark.parametrize("name", ["paper_table.md", "paper_spider.png", "paper_669.png"])
@pytest.mark.parametrize("kind", KINDS)
def test_eval_paper(tmp_path, capsys, victim, data_dir, kind, name):
    out = _hostile(tmp_path / "results", name, kind, victim)
    argv = ["eval", "--paper", "--data-dir", str(data_dir), "--out-dir", str(out.parent)]
    _refused(argv, capsys, out, kind, victim)


def test_eval_names_are_the_files_written():
    assert set(paper_files([120])) >= {"paper_table.json", "paper_table_diagnostics.md", "paper_120.png"}
    assert "uola_dev.png" in UOLA_FILES


@pytest.mark.parametrize("name", BENCH_FILES)
@pytest.mark.parametrize("kind", KINDS)
def test_bench(tmp_path, capsys, victim, kind, name):
    out = _hostile(tmp_path / "results", name, kind, victim)
    _refused(["bench", "--out-dir", str(out.parent)], capsys, out, kind, victim)


@pytest.mark.parametrize("kind", KINDS)
def test_bench_predict(tmp_path, capsys, victim, data_dir, kind):
    out = _hostile(tmp_path / "results", "prediction.md", kind, victim)
    _refused(["bench", "predict", "--data-dir", str(data_dir), "--out", str(out)], capsys, out, kind, victim)


@pytest.mark.parametrize("suffix", [".md", ".json"])
@pytest.mark.parametrize("kind", KINDS)
def test_calibrate(tmp_path, capsys, victim, data_dir, kind, suffix):
    out = _hostile(tmp_path / "results", f"calibrated_weights{suffix}", kind, victim)
    argv = ["calibrate", "--data-dir", str(data_dir), "--out", str(out.with_suffix(".md"))]
    _refused(argv, capsys, out, kind, victim)


@pytest.mark.parametrize("name", ["tune_front.json", "tune_pareto.png", "tune.md", STUDY_FILE])
@pytest.mark.parametrize("kind", KINDS)
def test_tune(tmp_path, capsys, victim, data_dir, kind, name):
    out = _hostile(tmp_path / "results", name, kind, victim)
    argv = ["tune", "--data-dir", str(data_dir), "--engine", "processes", "--out-dir", str(out.parent)]
    _refused(argv, capsys, out, kind, victim)


@pytest.mark.parametrize("kind", KINDS)
def test_train_predictor_cache(tmp_path, capsys, victim, data_dir, monkeypatch, kind):
    from casadi_hri.human.prediction import predictor_cache_path

    monkeypatch.setenv("CASADI_HRI_CACHE", str(tmp_path / "cache"))
    path = predictor_cache_path("cv", data_dir)
    _hostile(path.parent, path.name, kind, victim)
    try:
        status = main(["train-predictor", "--data-dir", str(data_dir), "--kind", "cv"])
    except SystemExit as exit_:
        status = exit_.code
    err = capsys.readouterr().err  # the cache's own warning (not a model: retraining it), then the refusal
    assert status == 2 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith(f"casadi-hri: error: cannot write {path}")
    _unchanged(path, kind, victim)


# --- never one of the command's own inputs -------------------------------------------------------------------------
def test_replay_html_over_its_result(tmp_path, capsys):
    result = tmp_path / "r.json"
    small_result().save(result)
    before = result.read_bytes()
    line = run_cli(["replay", str(result), "--html", str(result)], capsys)
    assert "an input of this command" in line
    assert result.read_bytes() == before


@pytest.mark.parametrize("how", ["same name", "hard link", "inside the data folder"])
def test_run_out_over_its_scenario(tmp_path, capsys, data_dir, how):
    scenario = scenario_toml(tmp_path)
    before = scenario.read_bytes()
    argv = ["run", "--scenario", str(scenario), "--out", str(scenario)]
    if how == "hard link":
        os.link(scenario, tmp_path / "link.toml")
        argv[-1] = str(tmp_path / "link.toml")
    elif how == "inside the data folder":
        argv = ["run", "--scenario", str(scenario), "--data-dir", str(data_dir), "--out", str(data_dir / "r.json")]
    line = run_cli(argv, capsys)
    assert "an input of this command" in line
    assert scenario.read_bytes() == before
    assert not (data_dir / "r.json").exists()


# --- the writer itself, at write time ------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_atomic_write_never_follows_a_link(tmp_path, victim, kind):
    path = _hostile(tmp_path / "out", "x.json", kind, victim)
    with pytest.raises(DataFileError, match="cannot write .*x.json: it is a"):
        storage.atomic_write(path, "{}")
    _unchanged(path, kind, victim)


def test_dangling_link_is_not_written_through(tmp_path):
    path = tmp_path / "x.json"
    path.symlink_to(tmp_path / "absent.json")
    with pytest.raises(DataFileError, match="symbolic link"):
        storage.atomic_write(path, "{}")
    assert not (tmp_path / "absent.json").exists()


@pytest.mark.parametrize("kind", KINDS)
def test_plots_go_through_the_writer(tmp_path, victim, kind):
    path = _hostile(tmp_path / "out", "uola_dev.png", kind, victim)
    plt = plots._pyplot()
    with pytest.raises(DataFileError, match="cannot write"):
        plots._save(plt.figure(), path, "test")
    _unchanged(path, kind, victim)
    plots._save(plt.figure(), tmp_path / "new" / "a.png", "test")  # a new folder is created
    assert (tmp_path / "new" / "a.png").read_bytes()[:4] == b"\x89PNG"
    assert stat.S_IMODE(os.stat(tmp_path / "new" / "a.png").st_mode) == 0o666 & ~_umask()


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_command_inputs_protect_files_and_folders(tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "in.json").write_text("x")
    with storage.command_inputs([tmp_path / "in.json", tmp_path / "data", tmp_path / "absent"]):
        for path in (tmp_path / "in.json", tmp_path / "data" / "new.csv"):
            with pytest.raises(DataFileError, match="an input of this command"):
                storage.atomic_write(path, "y")
        storage.atomic_write(tmp_path / "absent", "z")  # not an input: it did not exist
    storage.atomic_write(tmp_path / "in.json", "y")  # outside the block: no protection
    assert (tmp_path / "in.json").read_text() == "y" and not (tmp_path / "data" / "new.csv").exists()


def test_check_outputs_of_a_folder_that_is_a_file(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(DataFileError, match="it is not a folder"):
        storage.check_outputs(tmp_path / "file", ["a.md"])
    with pytest.raises(DataFileError, match="it is not a folder"):
        storage.make_folder(tmp_path / "file" / "sub")
