"""The first Ctrl-C stops a run: exit 130, one line, and no partial --out file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_sigint_stops_a_run_and_writes_no_partial_result(tmp_path):
    out = tmp_path / "run.json"
    # From the third replan on, each one waits 60 s first, so that the signal lands in the middle of the run however
    # late this process reads the "1" line on a loaded machine (the test never waits for those 60 s). A test run
    # started in the background (nohup, `&` in a script) passes SIGINT on as ignored, and Python then installs no
    # handler: the child takes Python's own, as a terminal's casadi-hri has.
    slowed = (
        "import signal, sys, time\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "from casadi_hri.planner import planner\n"
        "step = planner.Planner.step\n"
        "calls = []\n"
        "def slow(self, *args, **kwargs):\n"
        "    calls.append(1)\n"
        "    time.sleep(60.0 if len(calls) > 2 else 0.0)\n"
        "    return step(self, *args, **kwargs)\n"
        "planner.Planner.step = slow\n"
        "from casadi_hri.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    command = [sys.executable, "-c", slowed, "run", "--no-codegen", "--out", str(out)]
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stdout:  # wait until the loop runs: two windows reported
            if line.split()[:1] == ["1"]:
                break
        time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, (stdout, stderr)
    assert stderr.strip().splitlines()[-1] == "casadi-hri: interrupted"
    assert "Traceback" not in stderr
    assert not out.exists()


# --- issue 28, item 1: Ctrl-C ends a command with a process pool within 2 s --------------------------------------
INTERRUPT_BUDGET = 2.0  # [s] from SIGINT to the process group to the command's exit, its workers ended too
MAIN = (
    "import signal, sys\n"
    "signal.signal(signal.SIGINT, signal.default_int_handler)\n"  # as a terminal's casadi-hri has (see above)
    "from casadi_hri.cli import console\n"
    "console()\n"  # the casadi-hri executable
)


def _workers(proc: subprocess.Popen) -> list:
    import psutil

    try:
        children = psutil.Process(proc.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    return [c for c in children if "spawn_main" in " ".join(_cmdline(c))]


def _cmdline(process) -> list[str]:
    import psutil

    try:
        return process.cmdline()
    except psutil.Error:
        return []


def _gone(process) -> bool:
    import psutil

    try:
        return process.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def _start(argv: list[str]) -> subprocess.Popen:
    """casadi-hri with argv in its own process group, as a terminal gives a command."""
    return subprocess.Popen(
        [sys.executable, "-c", MAIN, *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _interrupt(proc: subprocess.Popen, running, settle: float) -> tuple[str, str, float]:
    """Once ``running(proc)`` (within 240 s) and ``settle`` s more, SIGINT to its group: (stdout, stderr, seconds
    from the signal to its exit)."""
    deadline = time.monotonic() + 240.0
    while not running(proc) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert running(proc), proc.communicate(timeout=30)
    time.sleep(settle)
    start = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    return stdout, stderr, time.monotonic() - start


def _assert_interrupted(proc: subprocess.Popen, stdout: str, stderr: str, elapsed: float) -> None:
    """Exit 130 within the budget, with one line and no traceback."""
    assert proc.returncode == 130, (stdout, stderr)
    assert stderr.strip().splitlines()[-1] == "casadi-hri: interrupted"
    assert "Traceback" not in stderr
    assert elapsed < INTERRUPT_BUDGET, f"{elapsed:.2f} s"


def test_sigint_ends_eval_with_two_jobs_and_its_workers(tmp_path, data_dir):
    argv = ["eval", "--scenes", "uola-dev", "--only", "120,303", "--jobs", "2", "--predictor", "cv"]
    argv += ["--data-dir", str(data_dir), "--out-dir", str(tmp_path / "results"), "--no-monitored"]
    proc, workers = _start(argv), []

    def two_workers(p: subprocess.Popen) -> bool:
        workers[:] = _workers(p)
        return len(workers) == 2

    try:
        stdout, stderr, elapsed = _interrupt(proc, two_workers, 3.0)  # inside their scenes
        start = time.monotonic()
        while not all(_gone(w) for w in workers) and time.monotonic() - start < 10.0:
            time.sleep(0.05)
        workers_gone = elapsed + time.monotonic() - start
    finally:
        proc.kill()
    _assert_interrupted(proc, stdout, stderr, elapsed)
    assert workers_gone < INTERRUPT_BUDGET, f"workers ended {workers_gone:.2f} s after SIGINT"
    assert not (tmp_path / "results" / "uola_dev.md").exists()


RAY_SERVICES = ("ray::IDLE", "ray::DashboardAgent", "ray::RuntimeEnvAgent")


def _ray_tasks(proc: subprocess.Popen) -> list:
    """The Ray workers under proc running a task (their process title is ray::<the task's function>)."""
    import psutil

    try:
        children = psutil.Process(proc.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    titles = ((c, " ".join(_cmdline(c))) for c in children)
    return [c for c, title in titles if title.startswith("ray::") and not title.startswith(RAY_SERVICES)]


def test_sigint_ends_tune_on_ray_with_its_trials_running(tmp_path, data_dir):
    """Ray's own shutdown waits for each process it started (1.4 s): an interrupted sweep kills them instead."""
    pytest.importorskip("ray")
    argv = ["--quiet", "tune", "--data-dir", str(data_dir), "--trials", "40", "--scenes", "1", "--workers", "2"]
    argv += ["--engine", "ray", "--out-dir", str(tmp_path / "results")]
    tuned = ROOT / "models" / "weights" / "tuned.toml"
    before = tuned.read_bytes()
    proc = _start(argv)
    try:
        stdout, stderr, elapsed = _interrupt(proc, lambda p: bool(_ray_tasks(p)), 2.0)  # inside their trials
    finally:
        proc.kill()
    _assert_interrupted(proc, stdout, stderr, elapsed)
    assert tuned.read_bytes() == before  # an interrupted sweep picks no weights


def test_leaving_the_process_engine_on_an_exception_ends_running_tasks():
    from casadi_hri.studies.engine import Engine

    class Stop(Exception):
        pass

    start = None
    try:
        with Engine("processes", 1) as engine:
            engine.submit("warm", time.sleep, 0.0)
            assert engine.next_done().key == "warm"  # the worker runs
            engine.submit("sleeper", time.sleep, 60.0)  # a task that would hold close() for a minute
            time.sleep(0.5)
            start = time.monotonic()
            raise Stop
    except Stop:
        pass
    assert time.monotonic() - start < INTERRUPT_BUDGET
