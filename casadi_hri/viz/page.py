"""The replay as one self-contained HTML page, its checks, and headless Chromium screenshots of it."""

from __future__ import annotations

import base64
import html
import shutil
import stat
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.storage import atomic_write
from casadi_hri.viz.builder import (
    FRAME_RATE,
    MAX_RESULT_BYTES,
    ReplayScene,
    _meshcat,
    json_for_html,
)

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--no-first-run",
)
# The page: the Meshcat viewer, an overlay (title, clock, legend) and the data as JSON. Every text that comes from
# the result reaches the page through _json_for_html (inside a JSON script block) and the DOM's textContent.
_HTML = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; font: 14px/1.35 system-ui, sans-serif; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
.hri-box {{ position: fixed; background: rgba(255, 255, 255, 0.88); color: #111; padding: 8px 12px;
  border-radius: 6px; box-shadow: 0 1px 4px rgba(0, 0, 0, 0.25); pointer-events: none; }}
#hri-overlay {{ top: 10px; left: 10px; max-width: 46vw; }}
#hri-title {{ font-size: 17px; font-weight: 600; }}
#hri-clock {{ font: 600 18px monospace; margin-top: 4px; }}
#hri-defs {{ font-size: 12px; color: #333; margin-top: 4px; }}
#hri-status, #hri-distance, #hri-monitor {{ font: 13px monospace; }}
#hri-legend {{ bottom: 10px; right: 10px; font-size: 13px; }}
#hri-legend div {{ display: flex; align-items: center; gap: 7px; }}
#hri-legend span.sw {{ display: inline-block; width: 14px; height: 14px; border-radius: 7px; flex: none; }}
#hri-legend span.sw.line {{ height: 3px; border-radius: 0; }}
#hri-legend span.sw.box {{ border-radius: 2px; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="hri-overlay" class="hri-box"><div id="hri-title"></div><div id="hri-subtitle"></div>
<div id="hri-clock"></div><div id="hri-status"></div><div id="hri-distance"></div><div id="hri-monitor"></div>
<div id="hri-defs"></div></div>
<div id="hri-legend" class="hri-box"></div>
<script id="hri-data" type="application/json">{data}</script>
<script>
{viewer_js}
</script>
<script>
{page_js}
</script>
{extra}
</body>
</html>
"""
_PAGE_JS = r"""
const HRI = JSON.parse(document.getElementById("hri-data").textContent);
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
for (const text of HRI.commands) {
  const raw = atob(text);
  const bytes = new Uint8Array(raw.length);
  for (let i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
  viewer.handle_command_bytearray(bytes);
}
function hriText(id, text) { document.getElementById(id).textContent = text; }
hriText("hri-title", HRI.title);
hriText("hri-subtitle", HRI.subtitle);
hriText("hri-defs", HRI.definitions || "");
const legend = document.getElementById("hri-legend");
const hriMarks = [];  // per person index: the legend row's mark of the nearest person
for (const item of HRI.legend) {
  const row = document.createElement("div");
  const swatch = document.createElement("span");
  swatch.className = "sw " + item.shape;
  swatch.style.background = item.color;
  row.appendChild(swatch);
  row.appendChild(document.createTextNode(item.label));
  if (item.person !== undefined) {
    hriMarks[item.person] = document.createElement("b");
    row.appendChild(hriMarks[item.person]);
  }
  legend.appendChild(row);
}
const target = HRI.camera.target, eye = HRI.camera.position;  // z-up world -> the viewer's y-up frame
viewer.camera.position.set(eye[0], eye[2], -eye[1]);
viewer.controls.target.set(target[0], target[2], -target[1]);
viewer.controls.update();
viewer.set_dirty();
function hriFrame() {
  const f = HRI.frames, n = f.time.length;
  const action = viewer.animator.actions[0];
  const clip = action ? action.time : 0;
  const i = Math.max(0, Math.min(n - 1, Math.round(clip * HRI.fps)));
  const t = f.time[i];
  hriText("hri-clock", "t = " + t.toFixed(2) + " s of " + f.time[n - 1].toFixed(2) + " s");
  hriText("hri-status", f.status[i]);
  hriText("hri-distance", f.distance[i]);
  hriText("hri-monitor", f.monitor ? f.monitor[i] : "");
  hriMarks.forEach((mark, p) => { mark.textContent = f.nearest && f.nearest[i] === p ? " \u2190 nearest" : ""; });
  requestAnimationFrame(hriFrame);
}
hriFrame();
"""


def _viewer_js() -> str:
    meshcat = _meshcat()
    path = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    if not path.is_file():
        raise ConfigError(f"the Meshcat viewer script {path} is missing; reinstall meshcat")
    return path.read_text()


def scene_html(scene: ReplayScene, extra: str = "") -> str:
    """One self-contained HTML page (viewer script, scene and overlay inlined; opens offline).

    Text from the result reaches the page only as escaped JSON (:func:`json_for_html`) and through ``textContent``;
    the title is HTML-escaped.

    Args:
        scene: the scene.
        extra: trusted HTML appended after the scene script (e.g. :func:`seek_script`); never text from a result.
    """
    import umsgpack

    encoded = [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in scene.commands]
    page = {"title": scene.title, "subtitle": "", "legend": [], "fps": FRAME_RATE, **scene.page}
    page.setdefault("camera", {"position": [2.0, -2.0, 1.5], "target": [0.0, 0.0, 0.3]})
    page.setdefault("frames", {"time": [0.0], "status": [""], "distance": [""]})
    data = json_for_html({**page, "commands": encoded})
    title = html.escape(f"casadi_hri replay: {scene.title}")
    return _HTML.format(title=title, data=data, viewer_js=_viewer_js(), page_js=_PAGE_JS, extra=extra)


def check_output_file(path: Path, what: str = "--html") -> Path:
    """An output path that is a new or a regular file, or DataFileError in one line."""
    path = Path(path)
    if path.is_dir():
        raise DataFileError(f"{what} {path} is a folder; expected a file name such as {path / 'replay.html'}")
    if path.exists() and not path.is_file():
        raise DataFileError(f"{what} {path} is not a regular file; refusing to replace it")
    return path


def check_result_file(path: Path, limit: int = MAX_RESULT_BYTES) -> Path:
    """A result path that is a regular file of at most ``limit`` bytes, or DataFileError in one line.

    Checked before reading, so that a FIFO, a device (/dev/zero) or a folder never blocks or fills memory.
    """
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise DataFileError(f"{path}: result file not found") from None
    except OSError as e:
        raise DataFileError(f"{path}: cannot read the result file ({e.strerror})") from None
    if stat.S_ISDIR(info.st_mode):
        raise DataFileError(f"{path} is a folder; expected a result JSON file (casadi-hri run --out FILE.json)")
    if not stat.S_ISREG(info.st_mode):
        raise DataFileError(f"{path} is not a regular file (a FIFO, socket or device); expected a result JSON file")
    if info.st_size > limit:
        raise DataFileError(f"{path} has {info.st_size} bytes; the replay reads at most {limit} (MAX_RESULT_BYTES)")
    return path


def write_html(scene: ReplayScene, path: Path, extra: str = "") -> int:
    """Write :func:`scene_html` to path atomically; returns its size [bytes].

    Raises:
        DataFileError: the path is a folder or not a regular file, or cannot be written.
    """
    path = check_output_file(path)
    data = scene_html(scene, extra).encode()
    try:
        atomic_write(path, data)
    except OSError as e:
        raise DataFileError(f"cannot write {path}: {e.strerror or e}") from None
    return len(data)


def find_chromium() -> str | None:
    """Path of a Chromium executable, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def chromium(args: Sequence[str], timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Run headless Chromium with the test flags and a fresh profile.

    Raises:
        ConfigError: no Chromium is installed.
    """
    exe = find_chromium()
    if exe is None:
        raise ConfigError("no Chromium found (looked for chromium, chromium-browser, google-chrome); install it")
    with tempfile.TemporaryDirectory(prefix="casadi_hri_chromium_") as profile:
        command = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args]
        return subprocess.run(command, capture_output=True, text=True, timeout=timeout, check=False)


def seek_script(time_s: float) -> str:
    """An ``extra`` for :func:`scene_html` that pauses the animation at a clip time [s] (task time since the start
    divided by the speed) once the page has loaded."""
    return (
        "<script>window.addEventListener('load', () => { viewer.animator.pause(); "
        f"viewer.animator.seek({float(time_s)!r}); }});</script>"
    )


def screenshot(
    html: Path, png: Path, size: tuple[int, int] = (1280, 800), budget_ms: int = 3000, dump_dom: bool = False
) -> str:
    """Screenshot an HTML page with headless Chromium.

    Args:
        html: the page.
        png: where to write the PNG.
        size: window size [px].
        budget_ms: virtual time given to the page before the screenshot [ms].
        dump_dom: also print the page's DOM at the end of the budget (one Chromium start for both).

    Returns:
        The DOM (empty unless ``dump_dom``).

    Raises:
        ConfigError: no Chromium, or it wrote no screenshot.
    """
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    run = chromium(
        [
            f"--screenshot={png.resolve()}",
            f"--window-size={size[0]},{size[1]}",
            f"--virtual-time-budget={budget_ms}",
            *(["--dump-dom"] if dump_dom else []),
            Path(html).resolve().as_uri(),
        ]
    )
    if not png.is_file():
        raise ConfigError(f"Chromium wrote no screenshot {png} (exit {run.returncode}): {run.stderr[-500:]}")
    return run.stdout if dump_dom else ""
