"""The first Ctrl-C stops a run: exit 130, one line, and no partial --out file."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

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
