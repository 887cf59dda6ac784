"""The replay sent to a Meshcat server on the loopback address, and the live viewer of a running loop."""

from __future__ import annotations

import atexit
import ipaddress
import logging
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from casadi_hri.core.robot import Robot
from casadi_hri.exceptions import ConfigError
from casadi_hri.viz.builder import (
    JOINT_RADIUS,
    LINK_RADIUS,
    ReplayScene,
    _frame_poses,
    _Lowered,
    _meshcat,
    _nominal_ee,
    _SceneBuilder,
    _static_task,
    node_name,
)
from casadi_hri.viz.server import LOOPBACK

log = logging.getLogger("casadi_hri")


def open_viewer(host: str = LOOPBACK, timeout: float = 30.0) -> Any:
    """Start a Meshcat server (a subprocess, :mod:`casadi_hri.viz.server`) and return its Visualizer.

    Args:
        host: address the web server listens on (default 127.0.0.1; the ZeroMQ port is always on 127.0.0.1).
        timeout: how long to wait for the server to start [s].

    Raises:
        ConfigError: meshcat is missing, or the server did not start (e.g. the address is not local).
    """
    meshcat = _meshcat()
    if not is_loopback(host):
        log.warning(
            f"--host {host!r} is not a loopback address: the viewer listens on "
            f"{'every interface' if host in ('', '0.0.0.0', '::') else host}, where anyone who reaches this machine "
            "can open it (default: 127.0.0.1, this machine only)"
        )
    command = [sys.executable, "-u", "-m", "casadi_hri.viz.server", "--host", host, "--end-with-stdin"]
    # Its own session (a Ctrl-C in the terminal does not reach it; _stop ends it), and a pipe on its stdin that it
    # watches: when this process ends, however it ends (SIGTERM, SIGKILL), the pipe closes and the server exits.
    proc = subprocess.Popen(
        command,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    while len(urls) < 2 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        key, sep, value = line.strip().partition("=")
        if sep and key in ("zmq_url", "web_url"):
            urls[key] = value
    if len(urls) < 2:
        proc.kill()
        _, err = proc.communicate()
        last = (err.strip().splitlines() or ["no output"])[-1]
        raise ConfigError(f"the Meshcat server on {host!r} did not start: {last}")
    atexit.register(_stop, proc)
    vis = meshcat.Visualizer(zmq_url=urls["zmq_url"])
    vis.window.server_proc = proc
    return vis


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only: 127.0.0.0/8, ::1 or localhost (not "" or 0.0.0.0: every interface)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _stop(proc: subprocess.Popen) -> None:
    """Stop a viewer server process (idempotent)."""
    if proc.poll() is None:
        proc.kill()
    proc.wait()


def send(vis: Any, commands: Sequence[dict[str, Any]]) -> None:
    """Send lowered commands to a live Meshcat visualizer."""
    for command in commands:
        vis.window.send(_Lowered(command))


def serve(scene: ReplayScene, sleep: Callable[[float], None] = time.sleep, host: str = LOOPBACK) -> None:
    """Serve the scene from a Meshcat server until Ctrl-C (KeyboardInterrupt), then stop the server.

    Args:
        scene: the scene.
        sleep: how to wait [s] (a test passes one that raises KeyboardInterrupt).
        host: address the web server listens on (default 127.0.0.1).
    """
    vis = open_viewer(host)
    send(vis, scene.commands)
    keep_serving(vis, sleep)


def keep_serving(vis: Any, sleep: Callable[[float], None] = time.sleep) -> None:
    """Print the URL of a live visualizer and wait until Ctrl-C, then stop its server.

    Raises:
        KeyboardInterrupt: on Ctrl-C, after the server has stopped.
    """
    try:
        print(f"serving the replay at {vis.url()} (Ctrl-C to stop)", flush=True)
        while True:
            sleep(3600.0)
    finally:
        server = getattr(vis.window, "server_proc", None)
        if server is not None:
            _stop(server)


class LiveViewer:
    """Shows a receding-horizon run live: the executed robot pose and the latest forecast.

    Args:
        robot: the robot.
        task: the task as ``RunResult.task`` stores it (start, target, task_knots, goals, object).
        human_joints: the names of the predicted joints.
        vis: a Meshcat visualizer (default: a new server on ``host``).
        host: address of a new server's web port (default 127.0.0.1).
    """

    def __init__(
        self, robot: Robot, task: dict[str, Any], human_joints: Sequence[str], vis: Any = None, host: str = LOOPBACK
    ) -> None:
        self.robot = robot
        self.names = list(human_joints)
        b = _SceneBuilder(1)
        chain_len = len(robot.point_frames) + 1
        for i in range(chain_len):
            b.put(f"robot/joints/{i}", b.mg.Sphere(LINK_RADIUS), "robot")
        for name in self.names:
            b.put(f"human/prediction/joints/{node_name(name)}", b.mg.Sphere(JOINT_RADIUS), "prediction", 0.5)
        _static_task(b, task, _nominal_ee(robot, task))
        self.vis = vis if vis is not None else open_viewer(host)
        send(self.vis, b.recorder.commands)

    def update(self, record: Any, executed_q: np.ndarray) -> None:
        """``RecedingHorizon`` callback: move the robot to the last executed knot, show the window's forecast."""
        origins = _frame_poses(self.robot, np.asarray(executed_q)[-1:], self.robot.point_frames)[0]
        for i, p in enumerate(np.vstack([np.zeros(3), origins])):
            self.vis[f"robot/joints/{i}"].set_transform(pin.SE3(np.eye(3), p).homogeneous)
        if np.size(record.human_means):
            for name, p in zip(self.names, record.human_means[0], strict=True):
                self.vis[f"human/prediction/joints/{node_name(name)}"].set_transform(pin.SE3(np.eye(3), p).homogeneous)
