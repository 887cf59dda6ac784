"""Tests of the Meshcat replay: geometry against references, error paths, and the HTML in a headless Chromium."""

from __future__ import annotations

import json
import re
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from matplotlib.image import imread
from scipy.stats import chi2

from casadi_hri.cli import main
from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.human.motion import JOINT_NAMES
from casadi_hri.metrics.paper import separation
from casadi_hri.sim.result import RunResult, load_result
from casadi_hri.sim.scenario import load_scenario, run_scenario
from casadi_hri.viz import builder, live, page, replay

EXPORT_LIMIT = 10.0  # [s] the bound on exporting the default run's replay
MIN_FOREGROUND = 0.01  # fraction of the screenshot's pixels that must differ from the background
COLOUR_TOLERANCE = 0.08  # [-] per channel, on a 0..1 scale
TREE_ID = "casadi-hri-tree"
# Installed first in <head>: records console errors and uncaught exceptions; the tail script writes them and the
# scene tree into the DOM, which `chromium --dump-dom` prints.
ERROR_HOOK = (
    "<script>window.__errors = []; const __err = console.error; console.error = (...a) => "
    "{ window.__errors.push(a.map(String).join(' ')); __err(...a); }; window.addEventListener('error', "
    "e => window.__errors.push(String(e.message)));</script>"
)
TREE_DUMP = f"""<script>
window.addEventListener("load", () => {{
  function walk(node, prefix, out) {{
    for (const [name, child] of Object.entries(node.children)) {{ out.push(prefix + "/" + name);
      walk(child, prefix + "/" + name, out); }}
    return out;
  }}
  const pre = document.createElement("pre");
  pre.id = "{TREE_ID}";
  pre.textContent = JSON.stringify({{tree: walk(viewer.scene_tree, "", []), errors: window.__errors,
    duration: viewer.animator.duration}});
  document.body.appendChild(pre);
}});
</script>"""


@pytest.fixture(scope="session")
def default_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default scenario's result JSON (made once per session, ~2 s)."""
    path = tmp_path_factory.mktemp("replay") / "default.json"
    run_scenario(load_scenario("default")).save(path)
    return path


@pytest.fixture(scope="session")
def default_result(default_run: Path) -> RunResult:
    return load_result(default_run)


def test_segment_pose_maps_the_cylinder_axis_onto_the_segment() -> None:
    a, b = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.4, -0.1])
    centre, quat, length = builder.segment_pose(a, b)
    rotation = pin.Quaternion(quat[3], *quat[:3]).toRotationMatrix()
    np.testing.assert_allclose(centre + rotation @ np.array([0.0, length / 2, 0.0]), b, atol=1e-12)
    np.testing.assert_allclose(centre - rotation @ np.array([0.0, length / 2, 0.0]), a, atol=1e-12)
    assert builder.segment_pose(a, a)[2] == 0.0


def test_ellipsoid_reproduces_the_covariance() -> None:
    rng = np.random.default_rng(0)
    rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    cov = rotation @ np.diag([0.01, 0.004, 0.0009]) @ rotation.T
    radii, quat = builder.ellipsoid_shape(cov)
    axes = pin.Quaternion(quat[3], *quat[:3]).toRotationMatrix()
    scale = chi2.ppf(0.95, df=3)
    np.testing.assert_allclose(axes @ np.diag(radii**2 / scale) @ axes.T, cov, atol=1e-14)
    np.testing.assert_allclose(np.sort(radii), np.sqrt(scale * np.array([0.0009, 0.004, 0.01])), rtol=1e-12)


def test_ellipsoid_rejects_a_covariance_that_is_not_positive_definite() -> None:
    with pytest.raises(DataFileError, match="not positive definite"):
        builder.ellipsoid_shape(np.diag([0.01, 0.0, 0.01]))


def test_closest_segments_agree_with_the_metric(default_result: RunResult) -> None:
    points = default_result.points[:5]
    human = default_result.human_truth["joints"][:5]
    sep, segment = replay.closest_segments(points, human)
    np.testing.assert_allclose(sep, separation(points, human), atol=1e-12)
    assert np.all((segment >= 0) & (segment < points.shape[1] - 1))


def test_default_replay_exports_fast_with_every_part(default_result: RunResult, tmp_path: Path) -> None:
    start = time.perf_counter()
    scene = replay.build_scene(default_result, speed=2.0)
    size = page.write_html(scene, tmp_path / "default.html")
    elapsed = time.perf_counter() - start
    print(f"default replay export: {elapsed:.2f} s, {size / 1e6:.1f} MB, {scene.frames} frames")
    assert elapsed <= EXPORT_LIMIT
    paths = {c["path"] for c in scene.commands if c["type"] == "set_object"}
    for part in (
        "robot/visuals/",
        "robot/alert/",
        "human/truth/joints/",
        "human/prediction/",
        "task/goals/true",
        "task/object",
        "paths/ee_trail/",
        "paths/nominal",
        "human/ellipsoids/",
    ):
        assert any(part in p for p in paths), part
    animation = scene.commands[-1]
    assert animation["type"] == "set_animation"
    assert {a["clip"]["fps"] for a in animation["animations"]} == {2.0 * builder.FRAME_RATE}
    assert not any("human_covs" in note for note in scene.notes)
    html = (tmp_path / "default.html").read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html), "the page must not load remote assets"


def test_ellipsoids_are_drawn_from_stored_covariances(default_result: RunResult) -> None:
    cov = np.diag([0.01, 0.02, 0.03])
    records = [
        replace(r, human_covs=np.broadcast_to(cov, (*r.human_means.shape[:2], 3, 3)))
        for r in default_result.replans[:3]
    ]
    scene = replay.build_scene(replace(default_result, replans=records))
    ellipsoids = [c for c in scene.commands if c["type"] == "set_object" and "human/ellipsoids/" in c["path"]]
    assert len(ellipsoids) == len(default_result.human_joints)
    assert not any("human_covs" in note for note in scene.notes)


def test_bad_speed_and_bad_shapes_are_rejected(default_result: RunResult) -> None:
    with pytest.raises(ConfigError, match="speed"):
        replay.build_scene(default_result, speed=0.0)
    bad = replace(default_result, ee=np.zeros((3, 2)))
    with pytest.raises(DataFileError, match="'ee' has shape"):
        replay.build_scene(bad)


def test_missing_meshcat_gives_a_one_line_hint(default_result: RunResult, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(__import__("sys").modules, "meshcat", None)
    with pytest.raises(ConfigError, match="pip install meshcat"):
        replay.build_scene(default_result)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ('{"schema": "casadi_hri.result/0", "q": []}', "schema 'casadi_hri.result/0' is not supported"),
        ('{"schema": "casadi_hri.result/1", "q": [', "not a valid JSON"),
        ("[1, 2]", "no 'schema' field"),
    ],
)
def test_cli_rejects_old_or_malformed_results(
    content: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    path = tmp_path / "bad.json"
    path.write_text(content)
    assert main(["replay", str(path), "--html", str(tmp_path / "out.html")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_cli_rejects_a_result_with_malformed_predictions(default_run: Path, tmp_path: Path, capsys) -> None:
    data = json.loads(default_run.read_text())
    data["replans"][1]["human_means"] = [[1.0, 2.0]]
    path = tmp_path / "bad_means.json"
    path.write_text(json.dumps(data))
    assert main(["replay", str(path), "--html", str(tmp_path / "out.html")]) == 2
    assert "replans[1].human_means" in capsys.readouterr().err


def test_serve_prints_a_local_url_and_stops_on_ctrl_c(default_result: RunResult, capsys) -> None:
    scene = builder.ReplayScene("t", replay.build_scene(default_result).commands[-1:], 0.0, 1)

    def interrupt(_seconds: float) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        live.serve(scene, sleep=interrupt)
    assert re.search(r"http://127\.0\.0\.1:\d+/static/", capsys.readouterr().out)


# --- the exported page in a real headless Chromium -------------------------------------------------------------
@pytest.fixture(scope="module")
def default_page(default_result: RunResult, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    """The default run's page, paused at 2 s with the error hook, the scene-tree dump and the projection, opened
    once in headless Chromium (~7 s a start, the page is ~17 MB): its DOM and an 800x600 screenshot."""
    _needs_chromium()
    folder = tmp_path_factory.mktemp("chromium")
    extra = page.seek_script(2.0) + TREE_DUMP + PROJECTION
    html = page.scene_html(replay.build_scene(default_result), extra).replace("<head>", "<head>" + ERROR_HOOK, 1)
    (folder / "default.html").write_text(html)
    png = folder / "shot.png"
    dom = page.screenshot(folder / "default.html", png, size=(800, 600), budget_ms=1000, dump_dom=True)
    return dom, png


def test_browser_shows_robot_and_human_without_errors(default_page: tuple[str, Path]) -> None:
    dom = default_page[0]
    match = re.search(rf'<pre id="{TREE_ID}">(.*?)</pre>', dom, re.S)
    assert match, f"no scene tree in the page: {dom[-500:]}"
    report = json.loads(match.group(1).replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&"))
    assert report["errors"] == []
    tree = set(report["tree"])
    assert any(p.startswith("/meshcat/robot/visuals/panda_link") for p in tree)
    assert {f"/meshcat/human/truth/joints/{name}" for name in JOINT_NAMES} <= tree
    assert report["duration"] > 0


def test_browser_screenshot_is_not_blank(default_page: tuple[str, Path]) -> None:
    image = imread(default_page[1])[..., :3]
    # The background is a vertical gradient: a pixel is foreground when it differs from its row's median colour.
    background = np.median(image, axis=1, keepdims=True)
    foreground = np.any(np.abs(image - background) > COLOUR_TOLERANCE, axis=-1)
    assert foreground.mean() > MIN_FOREGROUND, f"only {foreground.mean():.4f} of the pixels are foreground"


def test_records_without_covariances_are_drawn_without_ellipsoids(default_result: RunResult) -> None:
    records = [replace(r, human_covs=[]) for r in default_result.replans]
    scene = replay.build_scene(replace(default_result, replans=records))
    assert not any("human/ellipsoids/" in c["path"] for c in scene.commands if c["type"] == "set_object")
    assert any("human_covs" in note for note in scene.notes)


# --- hostile and careless inputs ---------------------------------------------------------------------------------
# Each payload would set data-owned="yes" on <html> if it ran; the attribute name is split so that the payload's
# text itself (shown escaped on the page) never contains it.
OWN = "document.documentElement.dataset['ow'+'ned']='y'+'es'"
HOSTILE = f'x</title><script>{OWN}</script><img src=x onerror="{OWN}">'
PROJECT_ID = "casadi-hri-projection"
# Projects the centres of the robot's and the person's meshes into normalized device coordinates (-1..1).
PROJECTION = f"""<script>
window.addEventListener("load", () => {{
  function centre(path) {{
    const object = viewer.scene_tree.find(path).object, sum = [0, 0, 0];
    let n = 0;
    object.traverse(o => {{ if (o.isMesh) {{ const v = viewer.camera.position.clone(); o.getWorldPosition(v);
      v.project(viewer.camera); sum[0] += v.x; sum[1] += v.y; n += 1; }} }});
    return [sum[0] / n, sum[1] / n, n];
  }}
  const pre = document.createElement("pre");
  pre.id = "{PROJECT_ID}";
  pre.textContent = JSON.stringify({{robot: centre(["meshcat", "robot"]), human: centre(["meshcat", "human"])}});
  document.body.appendChild(pre);
}});
</script>"""


def _dump_dom(html: str, folder: Path, budget_ms: int = 500) -> str:
    html_file = folder / "page.html"
    html_file.write_text(html)
    run = page.chromium(["--dump-dom", f"--virtual-time-budget={budget_ms}", html_file.as_uri()])
    assert "</html>" in run.stdout, f"Chromium printed no DOM (exit {run.returncode}): {run.stderr[-500:]}"
    return run.stdout


def _needs_chromium() -> None:
    if page.find_chromium() is None:
        pytest.skip("no chromium installed (.ci/run installs Debian's chromium)")


def test_json_for_html_escapes_markup() -> None:
    text = builder.json_for_html({"a": "</script><b>&"})
    assert "<" not in text and ">" not in text and "&" not in text
    assert json.loads(text) == {"a": "</script><b>&"}
    assert builder.node_name("<img src=x onerror=alert(1)>") == "_img_src_x_onerror_alert_1__"


def test_hostile_result_runs_no_script_in_chromium(default_result: RunResult, tmp_path: Path) -> None:
    _needs_chromium()
    records = [replace(r, status=HOSTILE, predictor=HOSTILE) for r in default_result.replans]
    names = [HOSTILE if n == "head" else n for n in default_result.human_joints]
    hostile = replace(default_result, scenario=HOSTILE, human_joints=names, replans=records)
    hostile.save(tmp_path / "hostile.json")
    scene = replay.build_scene(load_result(tmp_path / "hostile.json"))
    dom = _dump_dom(page.scene_html(scene, page.seek_script(0.0)), tmp_path)
    assert 'data-owned="yes"' not in dom, "a script from the result ran"
    assert "<img" not in dom
    assert "<title>casadi_hri replay: x&lt;/title&gt;&lt;script&gt;" in dom  # shown as text
    assert "window 0: x&lt;/title&gt;" in dom  # the status line, as text
    assert "robot (its meshes)" in dom  # the page still works


def test_page_has_title_clock_legend_and_frames_the_scene(default_page: tuple[str, Path]) -> None:
    dom = default_page[0]
    for text in (
        "default: NMPC, fatrop, N=5, dt=0.25 s, cv forecast",
        "t = 2.00 s of 10.00 s",
        "window 4: Solve_Succeeded",
        "person, ground truth",
        "95 % ellipsoids of the forecast",
        "true goal",
        "other goals",
        "end-effector trail",
        "nominal end-effector path",
        "red link: separation below 0.2 m",
        "table top, z = 0",
        "separation: PROTOCOL sphere model",
    ):
        assert text in dom, text
    match = re.search(rf'<pre id="{PROJECT_ID}">(.*?)</pre>', dom, re.S)
    assert match, "no projection in the page"
    centres = json.loads(match.group(1))
    for part in ("robot", "human"):
        x, y, meshes = centres[part]
        assert meshes > 0
        assert abs(x) < 0.6 and abs(y) < 0.6, f"the {part} is at ({x:.2f}, {y:.2f}), outside the central part"


def test_monitor_hook_is_drawn_when_the_result_has_it(default_result: RunResult) -> None:
    n = len(default_result.times)
    monitor = {"state": ["normal"] * (n - 3) + ["slowed", "stopped", "stopped"], "protective_distance": [0.5] * n}
    hooked = replace(default_result, monitor=None, metrics={**default_result.metrics, "monitor": monitor})
    scene = replay.build_scene(hooked)
    assert scene.page["frames"]["monitor"][0] == "monitor: normal, protective distance 0.500 m"
    assert scene.page["frames"]["monitor"][-1].startswith("monitor: stopped")
    assert any("monitor" in row["label"] for row in scene.page["legend"])
    assert "monitor" not in replay.build_scene(replace(default_result, monitor=None)).page["frames"]
    # A run's own trace (RunResult.monitor, the safety filter at 100 Hz) is drawn: state and S_p over time.
    assert replay.build_scene(default_result).page["frames"]["monitor"][0].startswith("monitor: ")


def test_serve_listens_on_loopback_only(default_result: RunResult) -> None:
    psutil = pytest.importorskip("psutil")
    scene = builder.ReplayScene("t", replay.build_scene(default_result).commands[-1:], 0.0, 1)
    listening: list = []

    def inspect(_seconds: float) -> None:
        for child in psutil.Process().children(recursive=True):
            listening.extend(c.laddr for c in child.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        live.serve(scene, sleep=inspect)
    assert len(listening) >= 2, listening  # the web port and the ZeroMQ port
    assert {a.ip for a in listening} <= {"127.0.0.1", "::1"}, listening


def _cli_error(args: list[str], capsys: pytest.CaptureFixture) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


def test_replay_refuses_special_files_folders_and_huge_files(default_run: Path, tmp_path: Path, capsys) -> None:
    fifo = tmp_path / "fifo.json"
    __import__("os").mkfifo(fifo)
    assert "not a regular file" in _cli_error(["replay", str(fifo), "--html", str(tmp_path / "o.html")], capsys)
    assert "not a regular file" in _cli_error(["replay", "/dev/zero", "--html", str(tmp_path / "o.html")], capsys)
    assert "is a folder" in _cli_error(["replay", str(tmp_path), "--html", str(tmp_path / "o.html")], capsys)
    huge = tmp_path / "huge.json"
    with huge.open("wb") as f:
        f.truncate(builder.MAX_RESULT_BYTES + 1)  # sparse: no disk used
    assert "MAX_RESULT_BYTES" in _cli_error(["replay", str(huge), "--html", str(tmp_path / "o.html")], capsys)
    assert "is a folder" in _cli_error(["replay", str(default_run), "--html", str(tmp_path)], capsys)
    assert not (tmp_path / "o.html").exists()


def test_replay_bounds_times_and_task_knots(default_result: RunResult) -> None:
    nq = len(default_result.joint_names)
    long = builder.MAX_KNOTS + 1
    many = replace(default_result, times=np.linspace(0, 1, long), q=np.zeros((long, nq)))
    with pytest.raises(DataFileError, match="at most 20000"):
        replay.build_scene(many)
    far = replace(default_result, times=[0.0, 1e9], q=np.zeros((2, nq)), ee=np.zeros((2, 3)))
    with pytest.raises(DataFileError, match="MAX_DURATION"):
        replay.build_scene(far)
    backwards = replace(default_result, times=default_result.times[::-1])
    with pytest.raises(DataFileError, match="non-decreasing"):
        replay.build_scene(backwards)
    for knots in (10**12, 0, "28", 2.5):
        with pytest.raises(DataFileError, match="task_knots"):
            replay.build_scene(replace(default_result, task={**default_result.task, "task_knots": knots}))


def test_live_viewer_of_run_viz_listens_on_loopback_only() -> None:
    psutil = pytest.importorskip("psutil")
    scenario = load_scenario("default")
    viewer = live.LiveViewer(scenario.robot, scenario.task.to_dict(), scenario.spec.human_joints)
    server = viewer.vis.window.server_proc
    try:
        listening = [c.laddr for c in psutil.Process(server.pid).net_connections("inet") if c.status == "LISTEN"]
    finally:
        live._stop(server)
    assert len(listening) >= 2 and {a.ip for a in listening} <= {"127.0.0.1", "::1"}, listening


def test_cli_host_option_reaches_the_server(monkeypatch: pytest.MonkeyPatch, default_run: Path) -> None:
    hosts = []
    monkeypatch.setattr(live, "serve", lambda scene, host: hosts.append(host))
    assert main(["replay", str(default_run), "--serve"]) == 0
    assert main(["replay", str(default_run), "--serve", "--host", "0.0.0.0"]) == 0
    assert hosts == ["127.0.0.1", "0.0.0.0"]
