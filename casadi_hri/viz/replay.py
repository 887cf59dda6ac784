"""Browser replay of a run in Meshcat: the robot, the human, the forecast, the task markers, animated.

The scene is built once as a list of Meshcat commands (plain dicts, as ``meshcat.commands`` lowers them). The same
list is either embedded in one self-contained HTML file (:func:`casadi_hri.viz.page.scene_html`, the Meshcat viewer's
JavaScript inlined, no network access) or sent to a Meshcat server on 127.0.0.1 (:func:`casadi_hri.viz.live.serve`).
This module builds the scene of a result (:func:`build_scene`); :mod:`casadi_hri.viz.builder` holds the command
recorder and the geometry, :mod:`casadi_hri.viz.people` the people. Over 400 lines because the scene's parts
(robot, people, alert, task, overlay) share one builder and one frame clock.

Scene tree (under ``/meshcat``):

- ``robot/visuals/<geometry>``: the robot's meshes (Pinocchio's MeshcatVisualizer) when its URDF has them, else
  ``robot/links/<i>`` and ``robot/joints/<i>``, capsules between the base and the link origins (distance points).
- ``robot/alert/<i>``: a red capsule over distance segment i, shown while that segment is the closest to the nearest
  person and the separation (``metrics`` sphere model) is below :data:`ALERT_SEPARATION`.
- ``human/truth``: the ground-truth skeleton (spheres and cylinders), when the result has it.
- ``human/prediction``: the means that the current replan used, translucent, at the animation time.
- ``human/ellipsoids``: their 95 % covariance ellipsoids, when the replan records carry ``human_covs``
  ((N+1, J, 3, 3) [m^2]); records without them are drawn without ellipsoids, with a note.
- ``human/<key>/truth``, ``/prediction``, ``/ellipsoids``: the same for each other person of ``result.others``, in
  their own colour (:mod:`casadi_hri.viz.people`). The nearest person of a frame is the one of the smallest
  separation; the overlay names them, the legend marks them, and the red link and the distances are theirs.
- ``task/goals``, ``task/object``, ``paths/ee_trail`` (one dot per executed knot, shown once passed) and
  ``paths/nominal`` (the nominal EE path, a thin line).

The animation samples the run at :data:`FRAME_RATE` [Hz] of task time; its clip rate is ``FRAME_RATE * speed`` so
that it plays in real time at speed 1. The browser's Animations panel has play, pause and a time scrubber.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.spatial.distance import cdist

from casadi_hri.core.robot import Robot, load_robot
from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.human.motion import human_spheres
from casadi_hri.interpolation import interp_rows
from casadi_hri.limits import check_at_least, check_at_most
from casadi_hri.safety.geometry import ROBOT_SPHERES_PER_SEGMENT, robot_spheres
from casadi_hri.sim.result import RunResult
from casadi_hri.viz.builder import (
    ALERT_RADIUS,
    ALERT_SEPARATION,
    CAMERA_DIRECTION,
    CAMERA_MARGIN,
    CLEARANCE_DEFINITION,
    COLORS,
    CONFIDENCE,
    COVS_KEY,
    FRAME_RATE,
    LINK_RADIUS,
    ROOT,
    SEPARATION_DEFINITION,
    TABLE_MARGIN,
    TABLE_THICKNESS,
    TRAIL_RADIUS,
    ReplayScene,
    _array,
    _check_times,
    _frame_poses,
    _nominal_ee,
    _SceneBuilder,
    _static_task,
    node_name,
)
from casadi_hri.viz.people import Person, draw, people


def _visual_model(robot: Robot, notes: list[str]) -> tuple[pin.Model, pin.GeometryModel] | None:
    """The robot's reduced model and visual meshes, or None when its URDF has none or one cannot be found (then a
    note says so). Meshes are looked up through ``robot.packages`` (``package://`` names), ``robot.package_dirs``
    and the URDF's folder."""
    full = pin.buildModelFromUrdf(str(robot.urdf_path))
    urdf = robot.urdf_path.read_text()
    for name, folder in robot.packages:
        urdf = urdf.replace(f"package://{name}/", f"{folder.as_posix()}/")
    search = [str(p) for p in (*robot.package_dirs, robot.urdf_path.parent)]
    try:
        visual = pin.buildGeomFromUrdfString(full, urdf, pin.GeometryType.VISUAL, package_dirs=search)
    except (ValueError, RuntimeError) as error:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        notes.append(
            f"robot {robot.name!r}: {first} (searched {', '.join(search)}; name mesh folders with robot.mesh_dirs "
            f"or robot.packages in {robot.config or 'its TOML'}): drawing capsules instead"
        )
        return None
    meshes = [g for g in visual.geometryObjects if g.meshPath and Path(g.meshPath).is_file()]
    if not meshes:
        return None
    for g in visual.geometryObjects:
        g.name = node_name(g.name)
    locked = [full.getJointId(n) for n in full.names[1:] if n not in robot.joint_names]
    model, visual = pin.buildReducedModel(full, visual, locked, pin.neutral(full))
    return model, visual


def closest_segments(origins: np.ndarray, human: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the separation and the robot segment closest to the human (the metrics sphere model).

    Args:
        origins: robot distance points (F, m, 3) [m].
        human: 11-joint skeletons (F, 11, 3) [m].

    Returns:
        Separation (F,) [m] (equals ``metrics.separation``) and the closest segment index (F,), in 0..m-2.
    """
    robot_c, robot_r = robot_spheres(origins)
    human_c, human_r = human_spheres(human)
    sep, segment = np.zeros(len(origins)), np.zeros(len(origins), dtype=int)
    for i, (rc, hc) in enumerate(zip(robot_c, human_c, strict=True)):
        gaps = (cdist(rc, hc) - robot_r[:, None] - human_r[None, :]).min(axis=1)
        sep[i] = gaps.min()
        segment[i] = int(np.argmin(gaps)) // ROBOT_SPHERES_PER_SEGMENT
    return sep, segment


def nearest_person(
    origins: np.ndarray, humans: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per frame, over several people: the separation to the nearest person (the one of the smallest separation),
    the robot segment closest to them, the clearance to anyone and the nearest person's index.

    Args:
        origins: robot distance points (F, m, 3) [m].
        humans: the people's 11-joint skeletons, each (F, 11, 3) [m] (at least one).

    Returns:
        Separation (F,) [m], segment (F,) in 0..m-2, clearance (F,) [m] (robot points to anyone's joints, centre to
        centre) and the nearest person's index in ``humans`` (F,).
    """
    closest = [closest_segments(origins, human) for human in humans]
    seps, segments = np.array([c[0] for c in closest]), np.array([c[1] for c in closest])
    nearest, frames = np.argmin(seps, axis=0), np.arange(len(origins))
    gaps = [np.linalg.norm(origins[:, :, None] - human[:, None], axis=-1).min(axis=(1, 2)) for human in humans]
    return seps[nearest, frames], segments[nearest, frames], np.min(gaps, axis=0), nearest


def build_scene(result: RunResult, data_dir: Path | None = None, speed: float = 1.0) -> ReplayScene:
    """The replay scene of a run.

    Args:
        result: the run (``result.load_result``).
        data_dir: data folder for robots read from it (e.g. iiwa14); default: the one stored in the result.
        speed: playback speed [-] (1: real time).

    Returns:
        The scene, as Meshcat commands with the animation last, and the page's overlay.

    Raises:
        ConfigError: meshcat is missing, or speed is not a number within MIN_REPLAY_SPEED..MAX_REPLAY_SPEED.
        DataFileError: a field of the result has the wrong shape or size, or it has more than MAX_PEOPLE people.
        RobotNotFound: the result's robot is unknown.
    """
    if not (isinstance(speed, int | float) and np.isfinite(speed) and speed > 0):
        raise ConfigError(f"speed must be a positive number, got {speed!r}")
    check_at_least(speed, "MIN_REPLAY_SPEED", "the replay speed (--speed)")
    check_at_most(speed, "MAX_REPLAY_SPEED", "the replay speed (--speed)")
    robot = load_robot(result.robot_config or result.robot, data_dir or result.data_dir)
    notes: list[str] = []
    times = _array(result.times, (None,), "times")
    _check_times(times)
    q_knots = _array(result.q, (len(times), robot.nq), "q")
    ee_knots = _array(result.ee, (len(times), 3), "ee")
    for key in ("legible_goal", "object"):
        _array(result.task.get(key), (3,), f"task.{key}")
    frame_times = np.arange(times[0], times[-1] + 1e-9, 1.0 / FRAME_RATE)
    q = interp_rows(frame_times, times, q_knots)
    b = _SceneBuilder(len(frame_times))

    # The robot: meshes when it has them, else capsules between the base and the distance points.
    points = _frame_poses(robot, q, robot.point_frames)
    visual = _visual_model(robot, notes)
    if visual is not None:
        _robot_meshes(b, robot, visual, q)
    else:
        base = np.zeros((len(q), 1, 3))
        chain = np.concatenate([base, points], axis=1)
        ends = [(chain[:, i], chain[:, i + 1]) for i in range(chain.shape[1] - 1)]
        b.cylinders("robot/links", ends, [str(i) for i in range(len(ends))], LINK_RADIUS, "robot")
        b.spheres("robot/joints", [str(i) for i in range(chain.shape[1])], chain, LINK_RADIUS, "robot")

    # The people: each one's ground truth, then the current replan's means and ellipsoids of them.
    crowd = people(result, frame_times)
    drawn = [draw(b, person, list(result.human_joints), frame_times, _dt(result)) for person in crowd]
    _people_notes(crowd, drawn, notes)
    truths = [person.truth for person in crowd if person.truth is not None]

    # The separation alert: the segment closest to the nearest person turns red below ALERT_SEPARATION.
    sep = clearance = nearest = None
    if truths and len(robot.point_frames) >= 2:
        sep, segment, clearance, nearest = nearest_person(points, truths)
        ends = [(points[:, i], points[:, i + 1]) for i in range(points.shape[1] - 1)]
        nodes = b.cylinders("robot/alert", ends, [str(i) for i in range(len(ends))], ALERT_RADIUS, "alert", 0.8)
        for i, node in enumerate(nodes):
            b.animation.add(
                node,
                "visible",
                "boolean",
                [bool(s < ALERT_SEPARATION and g == i) for s, g in zip(sep, segment, strict=True)],
            )
        notes.append(
            f"over the {len(sep)} frames at {FRAME_RATE:g} Hz (between the knots too; run reports the knots only): "
            f"min separation {sep.min():+.3f} m ({SEPARATION_DEFINITION}), min clearance {clearance.min():.3f} m "
            f"({CLEARANCE_DEFINITION}); red link in {int(np.sum(sep < ALERT_SEPARATION))} frames"
            + (f"; to the nearest of {len(truths)} people in each frame" if len(truths) > 1 else "")
        )

    # Task markers, the nominal EE path and the EE trail (one dot per knot, shown once passed).
    nominal = _nominal_ee(robot, result.task)
    _static_task(b, result.task, nominal)
    for k, (t, p) in enumerate(zip(times, ee_knots, strict=True)):
        node = b.put(f"paths/ee_trail/{k}", b.mg.Sphere(TRAIL_RADIUS), "trail", position=p)
        b.animation.add(node, "visible", "boolean", [bool(ft >= t - 1e-9) for ft in frame_times])

    # The table, the framing and the background.
    human_points = np.concatenate([t.reshape(-1, 3) for t in truths]) if truths else np.zeros((0, 3))
    goals = np.vstack([result.task["legible_goal"], np.asarray(result.task["other_goals"], dtype=float).reshape(-1, 3)])
    extent = np.vstack([np.zeros((1, 3)), points.reshape(-1, 3), human_points, goals, ee_knots, nominal])
    _table(b, extent)
    camera = fit_camera(extent)
    eye = camera["position"]
    b.vis["/Cameras/default/rotated/<object>"].set_property("position", [eye[0], eye[2], -eye[1]])
    b.vis["/Grid"].set_property("visible", False)
    b.vis["/Axes"].set_property("visible", False)
    b.vis["/Background"].set_property("top_color", [0.95, 0.96, 0.98])
    b.vis["/Background"].set_property("bottom_color", [0.78, 0.80, 0.84])
    commands = [*b.recorder.commands, b.animation.lower(FRAME_RATE * speed)]

    title = f"{result.scenario or 'run'}: {_planner(result)}"
    several = len(truths) > 1 and nearest is not None
    frames = _frame_texts(result, frame_times, sep, clearance, [crowd[i].label for i in nearest] if several else None)
    if several:
        frames["nearest"] = [int(i) for i in nearest]
    page = {
        "title": title,
        "subtitle": f"robot {result.robot}, {len(times)} knots, {len(result.replans)} replans, playback x{speed:g}",
        "legend": _legend(_horizon_s(result), visual is not None, crowd, drawn, goals, frames),
        "definitions": f"{SEPARATION_DEFINITION}. {CLEARANCE_DEFINITION}.",
        "camera": camera,
        "fps": FRAME_RATE * speed,
        "frames": frames,
    }
    return ReplayScene(title, commands, float(frame_times[-1] - frame_times[0]), len(frame_times), notes, page)


def _dt(result: RunResult) -> float:
    """The forecast's knot spacing dt [s] from the result's settings (0 when unknown)."""
    return float(result.settings.get("problem", {}).get("dt", 0.0)) if isinstance(result.settings, dict) else 0.0


def _people_notes(crowd: list[Person], drawn: list[tuple[bool, bool]], notes: list[str]) -> None:
    """Notes on what could not be drawn of each person (the designated one's as before several people)."""
    if crowd[0].truth is None:
        notes.append("no ground-truth human in the result: skeleton, distances and the red link not drawn")
    for person, (forecast, ellipsoids) in zip(crowd, drawn, strict=True):
        if person.designated and not forecast:
            notes.append("no predicted means in the result (or no settings.problem.dt): forecast not drawn")
        elif person.designated and not ellipsoids:
            notes.append(f"the replan records carry no '{COVS_KEY}': covariance ellipsoids not drawn")
        elif not forecast:
            notes.append(f"no forecast of person {person.label!r} in the replans: not drawn")
        elif not ellipsoids:
            notes.append(f"the forecasts of person {person.label!r} carry no covariances: ellipsoids not drawn")


def _horizon_s(result: RunResult) -> float:
    """The forecast's horizon N dt [s] from the result's settings (0 when unknown)."""
    problem = result.settings.get("problem", {}) if isinstance(result.settings, dict) else {}
    try:
        return float(problem.get("horizon", 0)) * float(problem.get("dt", 0.0))
    except (TypeError, ValueError, AttributeError):
        return 0.0


def _planner(result: RunResult) -> str:
    """The planner in words, from the result's settings and replans (plain text)."""
    settings = result.settings if isinstance(result.settings, dict) else {}
    solver = settings.get("solver", {}) if isinstance(settings.get("solver"), dict) else {}
    problem = settings.get("problem", {}) if isinstance(settings.get("problem"), dict) else {}
    predictors = sorted({str(r.predictor) for r in result.replans})
    parts = [f"NMPC, {solver.get('backend', 'unknown solver')}"]
    if "horizon" in problem and "dt" in problem:
        parts.append(f"N={problem['horizon']}, dt={problem['dt']} s")
    if predictors:
        parts.append(f"{'/'.join(predictors)} forecast")
    return ", ".join(str(p) for p in parts)


def fit_camera(points: np.ndarray, fov_deg: float = 75.0) -> dict[str, list[float]]:
    """An oblique camera that frames points (n, 3) [m]: looks at their bounding-box centre from the side (+x, -y,
    above), far enough that the bounding sphere fits in the vertical field of view ``fov_deg`` [deg].

    Returns:
        ``{"position": [x, y, z], "target": [x, y, z]}`` [m], world frame (z up).
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.3)
    direction = np.array(CAMERA_DIRECTION) / np.linalg.norm(CAMERA_DIRECTION)
    distance = radius / np.sin(np.radians(fov_deg) / 2) * CAMERA_MARGIN
    return {"position": (centre + distance * direction).tolist(), "target": centre.tolist()}


def _table(b: _SceneBuilder, extent: np.ndarray) -> None:
    """A translucent table slab whose top is the plane z = 0, under the scene's footprint plus a margin."""
    lo, hi = extent[:, :2].min(axis=0) - TABLE_MARGIN, extent[:, :2].max(axis=0) + TABLE_MARGIN
    size = [float(hi[0] - lo[0]), float(hi[1] - lo[1]), TABLE_THICKNESS]
    centre = [float(0.5 * (lo[0] + hi[0])), float(0.5 * (lo[1] + hi[1])), -TABLE_THICKNESS / 2]
    b.put("table", b.mg.Box(size), "table", 0.45, position=centre)


def _monitor(result: RunResult) -> dict[str, Any] | None:
    """The speed-and-separation monitor's per-knot record, when the result has one.

    Looked up as a ``monitor`` attribute of the result or ``metrics["monitor"]``: a mapping with ``state`` (per knot:
    "normal", "slowed" or "stopped") and/or ``protective_distance`` [m] (per knot), and optionally its own ``times``
    [s] (default: ``result.times``).
    """
    monitor = getattr(result, "monitor", None) or (result.metrics or {}).get("monitor")
    return monitor if isinstance(monitor, dict) and ("state" in monitor or "protective_distance" in monitor) else None


def _frame_texts(
    result: RunResult,
    frame_times: np.ndarray,
    sep: np.ndarray | None,
    clearance: np.ndarray | None,
    nearest: list[str] | None = None,
) -> dict[str, Any]:
    """Per-frame texts of the overlay: task time, the current window's status, the distances (to the nearest person
    of each frame, named when ``nearest`` gives their labels), the monitor."""
    starts = np.array([float(r.time) for r in result.replans]) if result.replans else np.zeros(0)
    window = np.searchsorted(starts, frame_times + 1e-9, side="right") - 1
    status = []
    for w in window:
        if w < 0:
            status.append("before the first replan")
            continue
        r = result.replans[w]
        fallback = "" if r.fallback == "none" else f" -> {r.fallback}"
        status.append(f"window {w}: {str(r.status)[:60]}{fallback}, {1e3 * float(r.latency):.1f} ms")
    if sep is None or clearance is None:
        distance = ["no ground-truth person: distances unknown"] * len(frame_times)
    else:
        names = [f"nearest: {who}, " for who in nearest] if nearest is not None else [""] * len(sep)
        distance = [
            f"{who}separation {s:+.3f} m{' (< 0.2 m)' if s < ALERT_SEPARATION else ''}, clearance {c:.3f} m"
            for who, s, c in zip(names, sep, clearance, strict=True)
        ]
    frames: dict[str, Any] = {"time": [round(float(t), 4) for t in frame_times], "status": status, "distance": distance}
    monitor = _monitor(result)
    if monitor is not None:
        times = _array(monitor.get("times", result.times), (None,), "monitor.times")
        at = np.clip(np.searchsorted(times, frame_times + 1e-9, side="right") - 1, 0, len(times) - 1)
        state = monitor.get("state")
        protective = monitor.get("protective_distance")
        if state is not None and len(state) != len(times):
            raise DataFileError(f"result field 'monitor.state' has {len(state)} entries; expected {len(times)}")
        if protective is not None:
            protective = _array(protective, (len(times),), "monitor.protective_distance")
        frames["monitor"] = [
            "monitor: "
            + ", ".join(
                ([str(state[i])[:20]] if state is not None else [])
                + ([f"protective distance {protective[i]:.3f} m"] if protective is not None else [])
            )
            for i in at
        ]
    return frames


def _css(color: str) -> str:
    return f"#{COLORS[color]:06x}"


def _legend(
    horizon_s: float,
    meshes: bool,
    crowd: list[Person],
    drawn: list[tuple[bool, bool]],
    goals: np.ndarray,
    frames: dict[str, Any],
) -> list[dict[str, Any]]:
    """The legend's rows: label, CSS colour and swatch shape (dot, line or box); only what is drawn. With several
    people, each one's ground-truth row has ``person`` (their index), where the page marks the nearest one."""
    robot = ("robot (its meshes)", "#b0b0b0") if meshes else ("robot (links as capsules)", _css("robot"))
    rows: list[dict[str, Any]] = [{"label": robot[0], "color": robot[1]}]
    several = len(crowd) > 1
    for i, (person, (forecast, ellipsoids)) in enumerate(zip(crowd, drawn, strict=True)):
        truth_color, means_color, ellipsoid_color = (_css(c) for c in person.colors)
        who = f"person {person.label}{' (designated)' if person.designated else ''}" if several else "person"
        if person.truth is not None:
            rows.append({"label": f"{who}, ground truth", "color": truth_color, **({"person": i} if several else {})})
        if forecast and person.designated:
            what = f"forecast means at t, from the current replan ({horizon_s:g} s horizon)"
            rows.append({"label": f"{who}: {what}" if several else what, "color": means_color})
        elif forecast:
            both = f" and {100 * CONFIDENCE:.0f} % ellipsoids" if ellipsoids else ""
            rows.append({"label": f"{who}: forecast means{both}", "color": means_color})
        if ellipsoids and person.designated:
            what = f"{100 * CONFIDENCE:.0f} % ellipsoids of the forecast"
            rows.append({"label": f"{who}: {what}" if several else what, "color": ellipsoid_color})
    rows += [
        {"label": "true goal (the task's goal)", "color": _css("true_goal")},
        {"label": "other goals (legibility distractors)", "color": _css("other_goal")},
    ]
    out = [{**row, "shape": "dot"} for row in rows]
    out.append({"label": "object the person looks at (visibility)", "color": _css("object"), "shape": "box"})
    out.append({"label": "end-effector trail (executed knots)", "color": _css("trail"), "shape": "dot"})
    out.append({"label": "nominal end-effector path", "color": _css("nominal"), "shape": "line"})
    if crowd[0].truth is not None:
        nearest = " to the nearest person (marked above, named in the overlay)" if several else ""
        out.append(
            {
                "label": f"red link: separation{nearest} below {ALERT_SEPARATION} m",
                "color": _css("alert"),
                "shape": "line",
            }
        )
    below = int(np.sum(goals[:, 2] < 0))
    table = "table top, z = 0" + (f" ({below} goal(s) below it, seen through it)" if below else "")
    out.append({"label": table, "color": _css("table"), "shape": "box"})
    if "monitor" in frames:
        out.append(
            {
                "label": "speed-and-separation monitor: state, protective distance (text above)",
                "color": "#444",
                "shape": "box",
            }
        )
    return out


def _robot_meshes(b: _SceneBuilder, robot: Robot, visual: tuple[pin.Model, pin.GeometryModel], q: np.ndarray):
    """The robot's meshes through Pinocchio's MeshcatVisualizer, with one pose track per mesh."""
    from pinocchio.visualize import MeshcatVisualizer

    model, geom = visual
    viz = MeshcatVisualizer(model, None, geom)
    viz.initViewer(viewer=b.vis)
    viz.loadViewerModel(rootNodeName="robot")
    viz.display(robot.to_pinocchio(q[0]))
    data, gdata = model.createData(), geom.createData()
    poses: dict[str, list[pin.SE3]] = {g.name: [] for g in geom.geometryObjects}
    base = pin.SE3(robot.base_pose)
    for qi in q:
        pin.forwardKinematics(model, data, robot.to_pinocchio(qi))
        pin.updateGeometryPlacements(model, data, geom, gdata)
        for g_id, g in enumerate(geom.geometryObjects):
            poses[g.name].append(base * gdata.oMg[g_id])  # the URDF's model is in the base frame
    for name, placements in poses.items():
        node = f"{ROOT}/robot/visuals/{name}"
        b.animation.pose(
            node,
            np.array([m.translation for m in placements]),
            np.array([pin.Quaternion(m.rotation).coeffs() for m in placements]),
        )
