"""The Meshcat scene as data: the command recorder, the scene builder, the animation tracks and the geometry."""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.stats import chi2

from casadi_hri.core.robot import Robot
from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.human.motion import SEGMENTS
from casadi_hri.interpolation import straight_line

FRAME_RATE = 20.0  # [Hz] task-time sampling of the animation
ALERT_SEPARATION = 0.2  # [m] separation below which the closest robot segment turns red
CONFIDENCE = 0.95  # probability mass inside the drawn covariance ellipsoids
COVS_KEY = "human_covs"  # replan-record field: (N+1, J, 3, 3) [m^2]
ROOT = "/meshcat"
LINK_RADIUS = 0.04  # [m] capsule robot
ALERT_RADIUS = 0.06  # [m]
JOINT_RADIUS = 0.035  # [m] human skeleton spheres
BONE_RADIUS = 0.02  # [m]
GOAL_RADIUS = 0.03  # [m]
OBJECT_SIZE = 0.045  # [m] edge of the object cube (smaller than a goal sphere, which may sit inside it)
TRAIL_RADIUS = 0.008  # [m]
CAMERA_DIRECTION = (1.0, -1.2, 0.6)  # world frame: the camera sits on this side of the scene's centre, above it
CAMERA_MARGIN = 0.95  # [-] camera distance over the one that just fits the bounding sphere in the field of view
TABLE_MARGIN = 0.25  # [m] table beyond the scene's footprint
TABLE_THICKNESS = 0.02  # [m]
MAX_DURATION = 600.0  # [s] longest run the replay draws (FRAME_RATE frames a second)
MAX_KNOTS = 20_000  # most executed knots (one trail dot each), human-truth samples and nominal-path knots
MAX_RESULT_BYTES = 256 * 2**20  # [bytes] largest result file the replay reads
SEPARATION_DEFINITION = "separation: PROTOCOL sphere model, gap between robot and person spheres, < 0 = overlap"
CLEARANCE_DEFINITION = "clearance: robot distance points to person joints, centre to centre"  # short forms of the
# definitions in casadi_hri.metrics.paper, for the page
COLORS = {
    "robot": 0xE08A2E,
    "alert": 0xFF0000,
    "truth": 0xD9A066,
    "prediction": 0x3A7BD5,
    "ellipsoid": 0x7FB3FF,
    "true_goal": 0x22AA22,
    "other_goal": 0x999999,
    "object": 0xFFD700,
    "trail": 0x111111,
    "nominal": 0x00AAAA,
    "table": 0xC8A878,
}
# The other people of a result (issue 27), in the order of RunResult.others: the skeleton, forecast means and
# ellipsoids of each, one hue a person and none of COLORS above; MAX_PEOPLE - 1 of them.
PERSON_COLORS = (
    (0x8E44AD, 0xB07CC6, 0xD7BDE2),  # purple
    (0xC2185B, 0xE46A95, 0xF5B7CC),  # magenta
    (0x5D4037, 0x8D6E63, 0xBCAAA4),  # brown
    (0x558B2F, 0x8BC34A, 0xC5E1A5),  # olive
    (0x283593, 0x5C6BC0, 0x9FA8DA),  # indigo
    (0x37474F, 0x78909C, 0xB0BEC5),  # blue grey
    (0x00695C, 0x26A69A, 0x80CBC4),  # dark teal
)
PERSON_PARTS = ("truth", "prediction", "ellipsoid")  # the COLORS names of the designated person's parts
COLORS.update(
    {
        f"person{i}_{part}": color
        for i, row in enumerate(PERSON_COLORS)
        for part, color in zip(PERSON_PARTS, row, strict=True)
    }
)
HINT = "the Meshcat replay needs the 'meshcat' package; install it with: pip install meshcat"


def _meshcat() -> Any:
    """The meshcat module, imported lazily; ConfigError with a one-line hint when it is missing."""
    try:
        import meshcat
        import meshcat.geometry  # noqa: F401  (submodules used through the package)
    except ImportError:
        raise ConfigError(HINT) from None
    return meshcat


@dataclass
class _Lowered:
    """A lowered Meshcat command, sendable through ``ViewerWindow.send``."""

    data: dict[str, Any]

    def lower(self) -> dict[str, Any]:
        return self.data


class _Recorder:
    """A stand-in for ``meshcat.visualizer.ViewerWindow`` that records the lowered commands."""

    def __init__(self) -> None:
        self.commands: list[dict[str, Any]] = []

    def send(self, command: Any) -> None:
        self.commands.append(command.lower())


@dataclass
class ReplayScene:
    """A replay, as Meshcat commands plus the page's overlay.

    Attributes:
        title: what is replayed (scenario, planner and robot), plain text.
        commands: lowered Meshcat commands, the animation last.
        duration: task time covered [s].
        frames: animation frames.
        notes: what could not be drawn, and why.
        page: the overlay of the HTML page (subtitle, legend, camera, per-frame clock texts), plain JSON values.
    """

    title: str
    commands: list[dict[str, Any]]
    duration: float
    frames: int
    notes: list[str] = field(default_factory=list)
    page: dict[str, Any] = field(default_factory=dict)


def node_name(text: str) -> str:
    """A Meshcat node name made from any text: only ``[A-Za-z0-9_.-]``, at most 64 characters.

    Node names reach the viewer's control panel as HTML, so a name from a result file is never used verbatim.
    """
    return re.sub(r"[^A-Za-z0-9_.-]", "_", str(text))[:64] or "_"


def json_for_html(value: Any) -> str:
    """JSON text safe inside an HTML ``<script>`` block: ``<``, ``>`` and ``&`` written as ``\\u`` escapes."""
    text = json.dumps(value, allow_nan=False, separators=(",", ":"))
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


# --- geometry helpers ---------------------------------------------------------------------------------------------
def segment_pose(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Pose of a unit-height Meshcat cylinder (axis y) stretched from a to b.

    Args:
        a, b: segment end points (3,) [m].

    Returns:
        Position (3,) [m], quaternion (x, y, z, w), and length [m].
    """
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    length = float(np.linalg.norm(d))
    centre = 0.5 * (np.asarray(a, dtype=float) + np.asarray(b, dtype=float))
    if length < 1e-9:
        return centre, np.array([0.0, 0.0, 0.0, 1.0]), 0.0
    quat = pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]), d / length)
    return centre, np.asarray(quat.coeffs()), length


def ellipsoid_shape(cov: np.ndarray, confidence: float = CONFIDENCE) -> tuple[np.ndarray, np.ndarray]:
    """Semi-axes and orientation of the confidence ellipsoid of a 3-D Gaussian.

    Args:
        cov: covariance (3, 3) [m^2], symmetric positive definite.
        confidence: probability mass inside the ellipsoid.

    Returns:
        Semi-axis lengths (3,) [m] (sqrt of chi2 quantile times the eigenvalues) and the quaternion (x, y, z, w)
        of the rotation whose columns are the eigenvectors.

    Raises:
        DataFileError: the covariance is not finite, symmetric positive definite.
    """
    cov = np.asarray(cov, dtype=float)
    if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
        raise DataFileError(f"covariance {cov.tolist()} has shape {cov.shape}; expected a finite (3, 3) matrix")
    eigvals, eigvecs = np.linalg.eigh(0.5 * (cov + cov.T))
    if eigvals[0] <= 0:
        raise DataFileError(f"covariance {cov.tolist()} is not positive definite (eigenvalues {eigvals.tolist()})")
    if np.linalg.det(eigvecs) < 0:
        eigvecs[:, 0] = -eigvecs[:, 0]
    radii = np.sqrt(chi2.ppf(confidence, df=3) * eigvals)
    return radii, np.asarray(pin.Quaternion(eigvecs).coeffs())


# --- the scene ----------------------------------------------------------------------------------------------------
class _Animation:
    """Keyframe tracks by node path and property, one value per frame (booleans keep only their changes)."""

    def __init__(self, frames: int) -> None:
        self.frames = frames
        self.tracks: dict[str, dict[str, tuple[str, list]]] = {}

    def add(self, path: str, prop: str, jstype: str, values: Sequence) -> None:
        if len(values) != self.frames:
            raise ValueError(f"track {path}.{prop} has {len(values)} values; expected {self.frames}")
        self.tracks.setdefault(path, {})[prop] = (jstype, list(values))

    def pose(self, path: str, positions: np.ndarray, quaternions: np.ndarray | None = None) -> None:
        self.add(path, "position", "vector3", [[float(v) for v in p] for p in positions])
        if quaternions is not None:
            self.add(path, "quaternion", "quaternion", [[float(v) for v in q] for q in quaternions])

    def lower(self, fps: float) -> dict[str, Any]:
        animations = []
        for path, props in self.tracks.items():
            tracks = []
            for prop, (jstype, values) in props.items():
                frames = range(self.frames)
                if jstype == "boolean":
                    frames = [i for i in frames if i == 0 or values[i] != values[i - 1]]
                keys = [{"time": i, "value": values[i]} for i in frames]
                tracks.append({"name": f".{prop}", "type": jstype, "keys": keys})
            animations.append({"path": path, "clip": {"fps": fps, "name": "default", "tracks": tracks}})
        return {"type": "set_animation", "path": "", "animations": animations, "options": {"play": True}}


class _SceneBuilder:
    """Adds objects to a recording Meshcat visualizer and their tracks to an animation."""

    def __init__(self, frames: int) -> None:
        meshcat = _meshcat()
        self.mg = meshcat.geometry
        self.recorder = _Recorder()
        self.vis = meshcat.Visualizer(window=self.recorder)
        self.animation = _Animation(frames)

    def material(self, color: str, opacity: float = 1.0) -> Any:
        return self.mg.MeshLambertMaterial(color=COLORS[color], opacity=opacity, transparent=opacity < 1.0)

    def put(self, path: str, geometry: Any, color: str, opacity: float = 1.0, position: Sequence | None = None) -> str:
        """Set an object at ``path`` (relative to the root); returns its absolute path."""
        self.vis[path].set_object(geometry, self.material(color, opacity))
        if position is not None:
            self.vis[path].set_transform(pin.SE3(np.eye(3), np.asarray(position, dtype=float)).homogeneous)
        return f"{ROOT}/{path}"

    def spheres(self, path: str, names: Sequence[str], positions: np.ndarray, radius: float, color: str, opacity=1.0):
        """Animated spheres; positions (F, len(names), 3) [m]."""
        for j, name in enumerate(names):
            node = self.put(f"{path}/{node_name(name)}", self.mg.Sphere(radius), color, opacity)
            self.animation.pose(node, positions[:, j])

    def cylinders(
        self,
        path: str,
        ends: Sequence[tuple[np.ndarray, np.ndarray]],
        names: Sequence[str],
        radius: float,
        color: str,
        opacity: float = 1.0,
    ) -> list[str]:
        """Animated cylinders stretched between end points (F, 3) each; returns their paths."""
        nodes = []
        for name, (a, b) in zip(names, ends, strict=True):
            node = self.put(f"{path}/{node_name(name)}", self.mg.Cylinder(1.0, radius), color, opacity)
            poses = [segment_pose(pa, pb) for pa, pb in zip(a, b, strict=True)]
            self.animation.pose(node, np.array([p[0] for p in poses]), np.array([p[1] for p in poses]))
            self.animation.add(node, "scale", "vector3", [[1.0, max(p[2], 1e-6), 1.0] for p in poses])
            nodes.append(node)
        return nodes

    def skeleton(self, path: str, names: Sequence[str], joints: np.ndarray, color: str, opacity: float = 1.0):
        """Spheres at the joints and cylinders along the SEGMENTS whose both ends are among ``names``."""
        self.spheres(f"{path}/joints", names, joints, JOINT_RADIUS, color, opacity)
        bones = [(a, b) for a, b in SEGMENTS if a in names and b in names]
        ends = [(joints[:, names.index(a)], joints[:, names.index(b)]) for a, b in bones]
        self.cylinders(f"{path}/bones", ends, [f"{a}-{b}" for a, b in bones], BONE_RADIUS, color, opacity)


def _frame_poses(robot: Robot, q: np.ndarray, frames: Sequence[str]) -> np.ndarray:
    """Origins (F, len(frames), 3) [m] of frames at configurations q (F, nq)."""
    data = robot.model.createData()
    ids = [robot.model.getFrameId(f) for f in frames]
    out = np.zeros((len(q), len(frames), 3))
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(robot.model, data, robot.to_pinocchio(qi))
        out[i] = [data.oMf[f].translation for f in ids]
    return out


def _static_task(b: _SceneBuilder, task: dict[str, Any], nominal_ee: np.ndarray) -> None:
    """Goal markers, the object and the nominal EE path."""
    b.put("task/goals/true", b.mg.Sphere(GOAL_RADIUS), "true_goal", position=task["legible_goal"])
    for i, goal in enumerate(np.asarray(task["other_goals"], dtype=float).reshape(-1, 3)):
        b.put(f"task/goals/other_{i}", b.mg.Sphere(GOAL_RADIUS), "other_goal", position=goal)
    b.put("task/object", b.mg.Box([OBJECT_SIZE] * 3), "object", 0.7, position=task["object"])
    line = b.mg.Line(b.mg.PointsGeometry(nominal_ee.T), b.mg.LineBasicMaterial(color=COLORS["nominal"]))
    b.vis["paths/nominal"].set_object(line)


def _nominal_ee(robot: Robot, task: dict[str, Any]) -> np.ndarray:
    """EE positions (task_knots, 3) [m] of the nominal joint-space line from start to target."""
    start = _array(task["start"], (robot.nq,), "task.start")
    target = _array(task["target"], (robot.nq,), "task.target")
    knots = task.get("task_knots")
    if not isinstance(knots, int) or isinstance(knots, bool) or not 2 <= knots <= MAX_KNOTS:
        raise DataFileError(f"result field 'task.task_knots' is {knots!r}; expected an integer in 2..{MAX_KNOTS}")
    return _frame_poses(robot, straight_line(start, target, knots), [robot.ee_frame])[:, 0]


def _check_times(times: np.ndarray, what: str = "times") -> None:
    """Times must be non-decreasing, start somewhere sane and span at most :data:`MAX_DURATION` [s]."""
    if len(times) == 0:
        raise DataFileError(f"result field {what!r} is empty")
    if len(times) > MAX_KNOTS:
        raise DataFileError(f"result field {what!r} has {len(times)} entries; the replay draws at most {MAX_KNOTS}")
    if np.any(np.diff(times) < 0):
        raise DataFileError(f"result field {what!r} is not non-decreasing")
    span = float(times[-1] - times[0])
    if abs(times[0]) > MAX_DURATION or span > MAX_DURATION:
        raise DataFileError(
            f"result field {what!r} spans {span:.3g} s from {times[0]:.3g} s; the replay draws at most "
            f"{MAX_DURATION:g} s (limit MAX_DURATION)"
        )


def _array(value: Any, shape: tuple[int | None, ...], what: str) -> np.ndarray:
    """A finite float array of the given shape (None: any size), or DataFileError naming the field."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise DataFileError(f"result field {what!r} is not a numeric array") from None
    ok = array.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, array.shape, strict=False))
    if not ok:
        expected = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise DataFileError(f"result field {what!r} has shape {array.shape}; expected {expected}")
    if not np.all(np.isfinite(array)):
        raise DataFileError(f"result field {what!r} contains a non-finite number")
    return array
