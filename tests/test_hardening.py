"""Issue 15, findings 5-9: what a hostile or careless user broke, each reproduced and now refused in one line.

No test here compiles a solver except those of the cache (finding 8), which build the smallest structure once.
"""

from __future__ import annotations

import copy
import dataclasses
import fcntl
import io
import json
import logging
import math
import os
import re
import shutil
import stat
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from casadi_hri import limits, storage
from casadi_hri.cli import main
from casadi_hri.core import codegen
from casadi_hri.core.problem import Problem, ProblemSpec
from casadi_hri.core.robot import load_robot
from casadi_hri.core.solver import SolverOptions
from casadi_hri.exceptions import CasadiHriError, CodegenError, ConfigError, DataFileError, PredictorError
from casadi_hri.human.motion import read_uola_recording
from casadi_hri.human.prediction import cached_predictor, load_predictor, predictor_cache_path
from casadi_hri.human.prediction.base import TrainingSettings
from casadi_hri.sim import scenario as scenario_module
from casadi_hri.sim.result import RunResult, load_result
from casadi_hri.sim.scenario import load_scenario
from tests.test_cli_errors import PANDA_TOML, run_cli, scenario_toml
from tests.test_properties import _small_result as small_result


# --- finding 5: --out replaces special files, creates missing folders, writes 0600 --------------------------------
def _char_device(tmp_path: Path) -> Path:
    """A character device of our own (a twin of /dev/null), so that a regression cannot destroy a system device."""
    if os.geteuid() != 0:
        pytest.skip("mknod of a character device needs root")
    device = tmp_path / "null"
    os.mknod(device, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    return device


@pytest.mark.parametrize("kind", ["fifo", "device", "folder"])
def test_atomic_write_refuses_special_targets(tmp_path, kind):
    if kind == "fifo":
        target = tmp_path / "fifo"
        os.mkfifo(target)
        check = stat.S_ISFIFO
    elif kind == "device":
        target, check = _char_device(tmp_path), stat.S_ISCHR
    else:
        target, check = tmp_path / "folder", stat.S_ISDIR
        target.mkdir()
    with pytest.raises(DataFileError, match=f"cannot write {target}: it is a"):
        storage.atomic_write(target, "{}")
    assert check(os.stat(target).st_mode)  # still what it was
    assert [p.name for p in tmp_path.iterdir()] == [target.name]  # no temporary file left


def test_atomic_write_refuses_a_missing_folder(tmp_path):
    with pytest.raises(DataFileError, match="folder .*absent/dir does not exist"):
        storage.atomic_write(tmp_path / "absent" / "dir" / "x.json", "{}")
    assert not (tmp_path / "absent").exists()


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_write_mode_honours_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        storage.atomic_write(tmp_path / "x.json", "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "x.json").st_mode) == mode
    assert (tmp_path / "x.json").read_text() == "{}"


@pytest.mark.parametrize("kind", ["fifo", "missing folder", "long name"])
def test_run_out_refused_before_the_run(tmp_path, capsys, kind):
    if kind == "fifo":
        out = tmp_path / "fifo"
        os.mkfifo(out)
    elif kind == "missing folder":
        out = tmp_path / "absent" / "run.json"
    else:
        out = tmp_path / ("x" * 300 + ".json")
    assert "cannot write" in run_cli(["run", "--out", str(out)], capsys)


# --- finding 6: every user-controlled size has a stated limit ----------------------------------------------------
def _finishes(function, seconds: float = 10.0):
    """Run ``function`` in a thread; fail (instead of hanging) when it has not returned within ``seconds``."""
    outcome: list = []

    def target() -> None:
        try:
            outcome.append(("value", function()))
        except BaseException as error:  # handed to the test thread
            outcome.append(("error", error))

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert outcome, f"did not return within {seconds} s"
    kind, value = outcome[0]
    if kind == "error":
        raise value
    return value


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        ((r"^horizon = 5", "horizon = 5000"), "[planner] horizon = 5000 is beyond the limit MAX_HORIZON = 100"),
        ((r"^horizon = 5", "horizon = 99999999999999999"), "is beyond the limit MAX_HORIZON = 100"),
        ((r"^dt = 0.25", "dt = 1e-9"), "dt [s] = 1e-09 is below the limit MIN_DT = 0.001"),
        ((r"^dt = 0.25", "dt = 1e308"), "is beyond the limit MAX_DT = 1"),
        (
            (r"^time_limit = 10.0", "windows = 100000000"),
            "[planner] windows = 100000000 is beyond the limit MAX_WINDOWS",
        ),
        (
            (r"^time_limit = 10.0", "time_limit = 1e6"),
            "[planner] time_limit [s] = 1e+06 is beyond the limit MAX_RUN_TIME",
        ),
        (
            (r"^dt = 0.25\nreplan_every = 2", "dt = 0.001\nreplan_every = 1"),
            "the windows implied by time_limit 10 s at dt 0.001 s = 10000 is beyond the limit MAX_WINDOWS = 2000",
        ),
        (
            (r"^time_limit = 10.0", "windows = 1500"),
            "the task time of the windows [s] = 750.75 is beyond the limit MAX_RUN_TIME",
        ),
        (
            (r"^task_knots = 28", "task_knots = 10000000"),
            "task.task_knots = 10000000 is beyond the limit MAX_TASK_KNOTS",
        ),
        ((r"^duration = 12.0", "duration = 1e9"), "human.duration [s] = 1e+09 is beyond the limit MAX_RUN_TIME"),
    ],
)
def test_scenario_sizes_beyond_the_limits(tmp_path, capsys, edit, expected):
    path = scenario_toml(tmp_path, edit=edit)
    line = _finishes(lambda: run_cli(["run", "--scenario", str(path), "--no-codegen"], capsys))
    assert expected in line, line


def test_codegen_horizon_beyond_the_limit(capsys):
    line = run_cli(["codegen", "--robot", "ur5", "--horizon", "5000"], capsys)
    assert "horizon = 5000 is beyond the limit MAX_HORIZON = 100" in line


def test_recording_rows_beyond_the_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(limits, "MAX_RECORDING_ROWS", 10)
    path = tmp_path / "traj_1.csv"
    path.write_text("\n".join([",".join(["0.1"] * 12)] * 11) + "\n")
    with pytest.raises(DataFileError, match="rows = 11 is beyond the limit MAX_RECORDING_ROWS = 10"):
        read_uola_recording(path)
    path.write_text("\n".join([",".join(["0.1"] * 12)] * 10) + "\n")
    assert read_uola_recording(path).shape == (10, 4, 3)


def test_file_sizes_beyond_the_limits(tmp_path, monkeypatch):
    path = tmp_path / "result.json"
    path.write_text(" " * 101)
    monkeypatch.setattr(limits, "MAX_RESULT_BYTES", 100)
    with pytest.raises(DataFileError, match=r"size of the result file \[bytes\] = 101 is beyond the limit MAX_RES"):
        load_result(path)
    monkeypatch.setattr(limits, "MAX_CONFIG_BYTES", 100)
    with pytest.raises(ConfigError, match="beyond the limit MAX_CONFIG_BYTES = 100"):
        load_scenario(str(scenario_toml(tmp_path)))


@pytest.mark.parametrize("special", ["/dev/zero", "fifo", "folder"])
def test_result_from_a_special_file_is_refused_at_once(tmp_path, special):
    if special == "fifo":
        path = tmp_path / "fifo"
        os.mkfifo(path)  # no writer: a plain open() would block for ever
    elif special == "folder":
        path = tmp_path
    else:
        path = Path(special)
    with pytest.raises(DataFileError, match="expected a regular file"):
        _finishes(lambda: load_result(path), seconds=5.0)


def test_replay_of_dev_zero_is_one_line(capsys):
    assert "/dev/zero is not a regular file" in _finishes(lambda: run_cli(["replay", "/dev/zero"], capsys))


def _npz_member(name: str, header_shape: tuple[int, ...], payload: bytes) -> tuple[str, bytes]:
    """A .npy member whose header declares ``header_shape`` float64 but which holds ``payload``."""
    buffer = io.BytesIO()
    header = {"descr": "<f8", "fortran_order": False, "shape": header_shape}
    np.lib.format.write_array_header_1_0(buffer, header)
    return name, buffer.getvalue() + payload


def _zip(path: Path, members: list[tuple[str, bytes]]) -> Path:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, data in members:
            archive.writestr(name, data)
    return path


def test_npz_that_expands_beyond_the_limit(tmp_path):
    """8 MB on disk-like compression ratios: zeros deflate ~1000:1, so the limit is on the expanded size."""
    payload = bytes(limits.MAX_MODEL_BYTES + 8)
    path = _zip(tmp_path / "bomb.npz", [_npz_member("covs.npy", (len(payload) // 8,), payload)])
    assert path.stat().st_size < 1_000_000
    with pytest.raises(PredictorError, match="expanded model .* is beyond the limit MAX_MODEL_BYTES"):
        load_predictor(path)


def test_npz_whose_header_declares_more_than_it_holds(tmp_path):
    """A header asking for 80 GB with 8 bytes of data: refused before NumPy allocates it."""
    path = _zip(tmp_path / "liar.npz", [_npz_member("covs.npy", (10**10,), bytes(8))])
    with pytest.raises(PredictorError, match=r"declares \(10000000000,\)"):
        _finishes(lambda: load_predictor(path))


# --- finding 7: tracebacks where one line is promised -----------------------------------------------------------
def test_seed_beyond_the_limit(data_dir, capsys):
    argv = ["train-predictor", "--data-dir", str(data_dir), "--seed", "99999999999999999999999"]
    assert "99999999999999999999999 is beyond the limit MAX_SEED" in run_cli(argv, capsys)


@pytest.mark.parametrize(("value", "expected"), [("-1", "human.duration = -1.0; expected > 0"), ("0", "= 0.0;")])
def test_non_positive_duration_fails_before_the_run(tmp_path, capsys, value, expected):
    path = scenario_toml(tmp_path, edit=(r"^duration = 12.0", f"duration = {value}"))
    assert expected in run_cli(["run", "--scenario", str(path), "--no-codegen"], capsys)


@pytest.mark.parametrize("name", ["x" * 300, "x" * 300 + ".toml", "/tmp/" + "y" * 300 + "/s.toml"])
def test_scenario_name_too_long(capsys, name):
    line = run_cli(["run", "--scenario", name], capsys)
    assert "unknown scenario" in line or "File name too long" in line


# The smallest compiled structure (as tests/test_codegen.py): a ur5, N = 2, two human joints, -O0.
SMALL_SPEC = ProblemSpec(horizon=2, human_joints=("right_wrist", "head"), n_goals=2, z_floor=-1.0)
SMALL_FLAGS = ("-O0",)


@pytest.fixture(scope="module")
def small_problem() -> Problem:
    return Problem(load_robot("ur5"), SMALL_SPEC)


def _key(problem: Problem, flags: tuple[str, ...] = SMALL_FLAGS) -> str:
    version = codegen._compiler_version("gcc")
    return codegen.cache_key(problem, "ipopt", "gcc", version, flags, codegen.native_target("gcc", flags))


@pytest.mark.parametrize(("compiler", "flags"), [("true", "-O0"), ("gcc", "-fsyntax-only")])
def test_compiler_that_makes_no_library(tmp_path, monkeypatch, capsys, compiler, flags):
    monkeypatch.setenv("CASADI_HRI_CACHE", str(tmp_path))
    argv = ["codegen", "--robot", "ur5", "--horizon", "2", "--human-joints", "2", "--compiler", compiler]
    line = run_cli([*argv, f"--flags={flags}"], capsys)
    assert "exited 0 but made no loadable shared object" in line
    assert not list(tmp_path.glob("*.so")) and not list(tmp_path.glob(".build-*"))


def test_unwritable_solver_cache(small_problem, capsys, monkeypatch):
    monkeypatch.setenv("CASADI_HRI_CACHE", "/proc/self")
    line = run_cli(["codegen", "--robot", "ur5", "--horizon", "2", "--human-joints", "2", "--flags=-O0"], capsys)
    assert "cannot use the cache folder /proc/self" in line and "CASADI_HRI_CACHE" in line


def test_unwritable_predictor_cache(data_dir):
    with pytest.raises(PredictorError, match="cannot create the predictor cache /proc/self/predictors"):
        cached_predictor("zero", data_dir, cache_dir=Path("/proc/self"))


def test_lock_path_that_is_a_folder(small_problem, tmp_path):
    (tmp_path / f"{_key(small_problem)}.lock").mkdir()
    with pytest.raises(CodegenError, match=r"cannot use the cache folder .*Is a directory .*\.lock"):
        codegen.build_artifact(small_problem, SolverOptions(), flags=SMALL_FLAGS, cache_dir=tmp_path)


@pytest.mark.parametrize("suffix", [".so", ".json"])
def test_library_or_metadata_path_that_is_a_folder(small_problem, tmp_path, suffix):
    """After one compile (the folder is found when the result is moved into place)."""
    (tmp_path / f"{_key(small_problem)}{suffix}").mkdir()
    with pytest.raises(CasadiHriError, match=r"(Is a directory|it is a folder)"):
        codegen.build_artifact(small_problem, SolverOptions(backend="ipopt"), flags=SMALL_FLAGS, cache_dir=tmp_path)
    assert not list(tmp_path.glob(".build-*"))


DEEP = 100_000


def test_deeply_nested_files(tmp_path, small_problem):
    deep_json, deep_toml = "[" * DEEP + "]" * DEEP, "a = " + "[" * DEEP + "]" * DEEP + "\n"
    (tmp_path / "r.json").write_text(deep_json)
    with pytest.raises(DataFileError, match="nested too deeply"):
        load_result(tmp_path / "r.json")
    (tmp_path / "s.toml").write_text(deep_toml)
    with pytest.raises(ConfigError, match="nested too deeply"):
        load_scenario(str(tmp_path / "s.toml"))
    (tmp_path / "robot.toml").write_text(deep_toml)
    with pytest.raises(ConfigError, match="nested too deeply"):
        load_robot(tmp_path / "robot.toml")
    key = _key(small_problem)
    (tmp_path / f"{key}.json").write_text(deep_json)
    assert codegen.read_artifact(tmp_path, key) is None  # metadata that does not parse: rebuilt


def _tamper(data: dict, change: str) -> dict:
    data = copy.deepcopy(data)
    if change == "deep":
        data["metrics"] = "DEEP"  # replaced in the text: json.dumps itself cannot nest that deep
    elif change == "robot":
        data["robot"] = 7
    elif change == "dt":
        data["settings"] = {"problem": {"dt": "0.25"}}
    elif change == "task_knots":
        data["task"]["task_knots"] = "20"
    elif change == "huge task_knots":
        data["task"]["task_knots"] = 10**12
    elif change == "truth":
        data["human_truth"] = "x"
    elif change == "truth joints":
        data["human_truth"] = {"times": [0.0, 1.0], "joints": [[[0.0] * 3] * 11]}
    elif change == "decreasing":
        data["times"] = [0.25, 0.0]
    elif change == "1e308":
        data["times"] = [0.0, 1e308]
    elif change == "long span":
        data["times"] = [0.0, 5000.0]  # replay would make 5000 s of frames
    elif change == "means not a list":
        data["replans"][0]["human_means"] = 0
    elif change == "robot_config":
        data["robot_config"] = 7
    elif change == "data_dir":
        data["data_dir"] = ["/"]
    elif change == "replans":
        data["replans"] = {"0": data["replans"][0]}
    elif change == "record time":
        data["replans"][0]["time"] = "0"
    elif change == "q string":
        data["q"] = [["0.0"], [0.1]]
    return data


TAMPERS = ["deep", "robot", "dt", "task_knots", "huge task_knots", "truth", "truth joints", "decreasing", "1e308"]
TAMPERS += ["long span", "means not a list", "robot_config", "data_dir", "replans", "record time", "q string"]


@pytest.mark.parametrize("change", TAMPERS)
def test_tampered_result(tmp_path, change):
    data = _tamper(small_result().to_dict(), change)
    (tmp_path / "r.json").write_text(json.dumps(data).replace('"DEEP"', "[" * DEEP + "]" * DEEP))
    with pytest.raises(DataFileError, match="r.json: "):
        load_result(tmp_path / "r.json")


def test_non_finite_metric_is_saved_as_null(tmp_path):
    """human means of 1e300 make the clearance metric inf: the result is still written (null), not lost; a cost term
    that is not finite is left out (the schema's costs are numbers)."""
    result = small_result()
    record = dataclasses.replace(result.replans[0], cost={"distance": math.inf, "goal": 1.0})
    result = dataclasses.replace(result, replans=[record], metrics={"min_point_distance": math.inf, "x": 1.0})
    result.save(tmp_path / "r.json")
    loaded = load_result(tmp_path / "r.json")
    assert loaded.metrics == {"min_point_distance": None, "x": 1.0}
    assert loaded.replans[0].cost == {"goal": 1.0}


# --- finding 8: cache integrity ---------------------------------------------------------------------------------
def test_forged_metadata_pointing_at_another_structure_is_rebuilt(small_problem, tmp_path):
    """Two structures of the same shape (dt 0.25 and 0.2): metadata forged to give A the library of B is refused."""
    other = Problem(small_problem.robot, dataclasses.replace(SMALL_SPEC, dt=0.2))
    a, _ = codegen.build_artifact(small_problem, SolverOptions(), flags=SMALL_FLAGS, cache_dir=tmp_path)
    b, _ = codegen.build_artifact(other, SolverOptions(), flags=SMALL_FLAGS, cache_dir=tmp_path)
    assert a.key != b.key and codegen.read_artifact(tmp_path, a.key) == a
    shutil.copyfile(b.path, a.path)
    forged = {**dataclasses.asdict(a), "sha256": b.sha256, "size": b.size}
    (tmp_path / f"{a.key}.json").write_text(json.dumps(forged))
    assert codegen.read_artifact(tmp_path, a.key) is None
    rebuilt, built = codegen.build_artifact(small_problem, SolverOptions(), flags=SMALL_FLAGS, cache_dir=tmp_path)
    assert built and codegen.read_artifact(tmp_path, a.key) == rebuilt
    assert not list(tmp_path.glob("*.lock"))  # released locks are removed


def test_orphans_of_killed_builds_are_removed(tmp_path):
    """What a killed build leaves (its .build-<key>-* folder and lock file) is removed; a running build's is not."""
    key, dead, running = "a" * 64, "b" * 64, "c" * 64
    for name in (f".build-{key}-1", f".build-{dead}-2", f".build-{running}-3", ".build-legacy", ".build-recent"):
        (tmp_path / name).mkdir()
    old = time.time() - 2 * codegen.STALE_BUILD_AGE
    os.utime(tmp_path / ".build-legacy", (old, old))
    (tmp_path / f"{dead}.lock").touch()
    with open(tmp_path / f"{running}.lock", "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # another open file: conflicts like another process would
        codegen._remove_orphans(tmp_path, key)
        remaining = sorted(p.name for p in tmp_path.iterdir())
    assert remaining == [f".build-{running}-3", ".build-recent", f"{running}.lock"]


# --- finding 9: honest degradation ------------------------------------------------------------------------------
def _degraded(fallbacks: list[str], position_error: float) -> RunResult:
    base = small_result()
    records = [dataclasses.replace(base.replans[0], fallback=f) for f in fallbacks]
    metrics = {
        "final_position_error": position_error,
        "final_orientation_error": 0.0,
        "min_point_distance": 1.0,
        "min_separation": 0.5,
    }
    return dataclasses.replace(base, replans=records, metrics=metrics)


@pytest.mark.parametrize(
    ("fallbacks", "error", "status", "warning"),
    [
        (["none"] * 4, 0.001, 0, None),
        (["none"] * 4, 0.5, 0, "the goal was not reached: EE 500.0 mm from the goal"),
        (["none", "none", "decelerate", "shifted_plan"], 0.001, 0, None),
        (["none", "decelerate", "decelerate", "decelerate"], 0.001, 1, "3 of 4 windows (75%) fell back"),
        (["decelerate"] * 4, 0.5, 1, "4 of 4 windows (100%) fell back"),
    ],
)
def test_degraded_run_is_reported(monkeypatch, capsys, fallbacks, error, status, warning):
    monkeypatch.setattr(scenario_module, "run_scenario", lambda *args, **kw: _degraded(fallbacks, error))
    assert main(["run", "--no-codegen"]) == status
    err = capsys.readouterr().err
    if warning is None:
        assert err == ""
    else:
        assert warning in err and all(line.startswith("casadi-hri: warning: ") for line in err.splitlines())


def test_corrupt_predictor_model_is_retrained_with_a_warning(data_dir, tmp_path, caplog):
    settings = TrainingSettings(max_files=4)
    first = cached_predictor("zero", data_dir, settings=settings, cache_dir=tmp_path)
    path = predictor_cache_path("zero", data_dir, settings=settings, cache_dir=tmp_path)
    path.write_bytes(b"not a model")
    with caplog.at_level(logging.WARNING, logger="casadi_hri"):
        again = cached_predictor("zero", data_dir, settings=settings, cache_dir=tmp_path)
    [record] = caplog.records
    assert "cannot read the predictor model" in record.getMessage() and "retraining it" in record.getMessage()
    assert np.array_equal(again.covs, first.covs) and load_predictor(path).covs.shape == first.covs.shape


@pytest.mark.parametrize("value", ["0", "-3"])
def test_non_positive_task_knots(tmp_path, capsys, value):
    path = scenario_toml(tmp_path, edit=(r"^task_knots = 28", f"task_knots = {value}"))
    assert f"task.task_knots = {value} is below the limit MIN_TASK_KNOTS = 1" in run_cli(
        ["run", "--scenario", str(path)], capsys
    )


def test_malformed_urdf_prints_only_our_line(tmp_path, capfd):
    (tmp_path / "bad.urdf").write_text('<robot name="x"><link name="a"></robot')
    text = PANDA_TOML.read_text().replace('source = "example-robot-data"', 'source = "urdf"')
    text = re.sub(r'example_robot_data = ".*"', 'urdf = "bad.urdf"', text)
    (tmp_path / "robot.toml").write_text(text)
    with pytest.raises(DataFileError, match="cannot parse URDF .*bad.urdf"):
        load_robot(tmp_path / "robot.toml")
    out, err = capfd.readouterr()
    assert out == "" and err == ""


@pytest.mark.parametrize(
    "name", ["../../x", "../scenarios/default", "models/scenarios/default", "uola-١٢٠", "paper-١٢٠"]
)
def test_scenario_names_are_names_or_toml_paths(capsys, name):
    assert "unknown scenario" in run_cli(["run", "--scenario", name, "--data-dir", "/work/shared/data"], capsys)


@pytest.mark.parametrize("cell", ["1_000", "١٢٠", "0.1_5"])
def test_csv_numbers_are_ascii(tmp_path, cell):
    path = tmp_path / "traj_1.csv"
    path.write_text(",".join([cell] + ["0.1"] * 11) + "\n")
    with pytest.raises(DataFileError, match=f"row 1: could not convert string to float: '{cell}'"):
        read_uola_recording(path)


def test_goal_set_beyond_the_limit(tmp_path, capsys):
    goals = ", ".join(["[0.7, -0.2, 0.3]"] * 30)
    path = scenario_toml(tmp_path, edit=(r"^other_goals = .*$", f"other_goals = [{goals}]"))
    line = run_cli(["run", "--scenario", str(path)], capsys)
    assert "n_goals (the goal set" in line and "= 31 is beyond the limit MAX_GOALS = 20" in line
