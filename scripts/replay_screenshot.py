"""Screenshot of a scenario's replay at the moment of closest approach: results/replay_<scenario>.png.

Usage (headless; needs Debian's chromium):
    python scripts/replay_screenshot.py --data-dir ../shared/data [--scenario paper-120] [--out OUT.png]
    python scripts/replay_screenshot.py --scenario default      # -> results/replay_default.png
    python scripts/replay_screenshot.py --scenario uola-120+303  # two people -> results/replay_uola_120+303.png
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
from matplotlib.image import imread, imsave

from casadi_hri.interpolation import interp_rows
from casadi_hri.sim.scenario import load_scenario, run_scenario
from casadi_hri.viz import page, replay

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=ROOT.parent / "shared" / "data")
    parser.add_argument("--scenario", default="paper-120")
    parser.add_argument("--out", type=Path, help="default: results/replay_<scenario>.png")
    args = parser.parse_args()
    args.out = args.out or ROOT / "results" / f"replay_{args.scenario.replace('-', '_')}.png"
    command = "python scripts/replay_screenshot.py " + " ".join(sys.argv[1:])

    result = run_scenario(load_scenario(args.scenario, args.data_dir if args.scenario != "default" else None))
    scene = replay.build_scene(result, args.data_dir)
    times = result.times
    points = result.points
    truth_t = result.human_truth["times"]
    people = [result.human_truth["joints"], *(other["joints"] for other in result.others)]  # nearest of everyone
    sep = np.min([replay.closest_segments(points, interp_rows(times, truth_t, j))[0] for j in people], axis=0)
    closest = int(np.argmin(sep))
    with tempfile.TemporaryDirectory() as folder:
        html = Path(folder) / "replay.html"
        page.write_html(scene, html, page.seek_script(times[closest] - times[0]))
        page.screenshot(html, args.out, size=(1280, 800))
    image = imread(args.out)
    description = (
        f"casadi_hri replay of {args.scenario} at t = {times[closest]:.2f} s (closest approach to anyone, separation "
        f"{sep[closest]:.3f} m); made by: {command}"
    )
    imsave(args.out, image, metadata={"Description": description, "Software": "casadi_hri"})
    print(f"wrote {args.out}: {description}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
