"""Issue 28, item 4: a viewer server ends with the process that started it; a non-loopback --host warns.

The servers here are real processes on 127.0.0.1 only. The parent is a small script on the code path of
``replay --serve`` (open_viewer, then keep_serving) under the CLI's SIGTERM handler, as ``casadi-hri`` installs it.
"""

from __future__ import annotations

import logging
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlparse

import pytest

from casadi_hri.cli import main
from casadi_hri.viz import live
from tests.test_cli_errors import run_cli

ROOT = Path(__file__).resolve().parents[1]
PARENT = (
    "import signal, sys\n"
    "from casadi_hri import cli\n"
    "signal.signal(signal.SIGTERM, cli._terminated)\n"
    "from casadi_hri.viz.live import keep_serving, open_viewer\n"
    "vis = open_viewer()\n"
    "print('server', vis.window.server_proc.pid, flush=True)\n"
    "keep_serving(vis)\n"
)


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _alive(pid: int) -> bool:
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_viewer_server_ends_with_its_parent(sig):
    pytest.importorskip("meshcat")
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        lines = {}
        for line in parent.stdout:  # meshcat prints lines of its own too
            words = line.split()
            if words[:1] == ["server"]:
                lines["server"] = int(words[1])
            if words[:3] == ["serving", "the", "replay"]:  # "serving the replay at URL (Ctrl-C to stop)"
                lines["url"] = words[4]
                break
        server, port = lines["server"], urlparse(lines["url"]).port
        assert _listening(port) and _alive(server)
        parent.send_signal(sig)
        _, stderr = parent.communicate(timeout=30)
        deadline = time.monotonic() + 5.0
        while (_alive(server) or _listening(port)) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(server) and not _listening(port), "the viewer server outlived its parent"
    finally:
        parent.kill()
    if sig == signal.SIGTERM:
        assert parent.returncode == 128 + signal.SIGTERM
        assert stderr.strip().splitlines()[-1] == "casadi-hri: terminated" and "Traceback" not in stderr


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("127.0.0.2", True),
        ("::1", True),
        ("localhost", True),
        ("0.0.0.0", False),
        ("", False),
        ("::", False),
        ("192.168.1.10", False),
        ("example.org", False),
    ],
)
def test_is_loopback(host, loopback):
    assert live.is_loopback(host) is loopback


@pytest.mark.parametrize("host", ["0.0.0.0", ""])
def test_non_loopback_host_warns_before_the_server_starts(monkeypatch, caplog, host):
    pytest.importorskip("meshcat")

    def no_server(*args, **kwargs):
        raise RuntimeError("not started: this test binds nothing")

    monkeypatch.setattr(live.subprocess, "Popen", no_server)
    with caplog.at_level(logging.WARNING, logger="casadi_hri"), pytest.raises(RuntimeError, match="not started"):
        live.open_viewer(host)
    assert [r.getMessage() for r in caplog.records] == [
        f"--host {host!r} is not a loopback address: the viewer listens on every interface, where anyone who reaches "
        "this machine can open it (default: 127.0.0.1, this machine only)"
    ]


def test_loopback_host_does_not_warn(monkeypatch, caplog):
    pytest.importorskip("meshcat")
    monkeypatch.setattr(live.subprocess, "Popen", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("stop")))
    with caplog.at_level(logging.WARNING, logger="casadi_hri"), pytest.raises(RuntimeError):
        live.open_viewer("127.0.0.1")
    assert not caplog.records


@pytest.mark.parametrize("address", ["not an address", "", "host:99999", "10.0.0.5:6379x", "ray://"])
@pytest.mark.parametrize("command", ["tune", "eval"])
def test_bad_ray_address_is_one_line_before_ray_starts(capsys, data_dir, command, address):
    argv = [command, "--data-dir", str(data_dir), "--address", address]
    argv += ["--scenes", "uola-dev", "--engine", "ray"] if command == "eval" else []
    assert "is not a Ray cluster address" in run_cli(argv, capsys)


@pytest.mark.parametrize("address", ["auto", "local", "10.0.0.5:6379", "ray://head:10001", "[::1]:6379"])
def test_ray_addresses_accepted(address):
    from casadi_hri.studies.engine import check_address

    assert check_address(address) == address


def test_sigterm_handler_is_restored_after_main(capsys):
    before = signal.getsignal(signal.SIGTERM)
    assert main(["export", "absent.json", "--csv", "x"]) == 2
    assert signal.getsignal(signal.SIGTERM) is before
    capsys.readouterr()
