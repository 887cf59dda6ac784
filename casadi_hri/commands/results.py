"""``casadi-hri replay`` and ``casadi-hri export``: a result JSON in the browser or as CSV files."""

from __future__ import annotations

import argparse

from casadi_hri.commands import printable


def cmd_replay(args: argparse.Namespace) -> int:
    from casadi_hri.sim.result import load_result
    from casadi_hri.storage import check_target
    from casadi_hri.viz.live import serve
    from casadi_hri.viz.page import check_result_file, write_html
    from casadi_hri.viz.replay import build_scene

    if args.html is not None:
        check_target(args.html)  # before the scene is built
    scene = build_scene(load_result(check_result_file(args.result)), args.data_dir, args.speed)
    for note in scene.notes:
        print(printable(f"note: {note}"))
    if args.html:
        size = write_html(scene, args.html)
        print(f"wrote {args.html} ({size / 1e6:.1f} MB, {scene.frames} frames, {scene.duration:.2f} s)")
    if args.serve or not args.html:
        try:
            serve(scene, host=args.host)
        except KeyboardInterrupt:
            print("stopped")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """Write a result's trajectories and replans as CSV files with headers, or as a ROS 2 bag."""
    from casadi_hri.exceptions import ConfigError
    from casadi_hri.export import export_csv
    from casadi_hri.sim.result import load_result
    from casadi_hri.viz.page import check_result_file

    if args.csv is None and args.bag is None:
        raise ConfigError("export: give --csv DIR, --bag DIR or both")
    result = load_result(check_result_file(args.result))
    if args.csv is not None:
        for path in export_csv(result, args.csv):
            print(f"wrote {path}")
    if args.bag is not None:
        from casadi_hri.ros2.bag import export_bag

        counts = export_bag(result, args.bag)
        print(f"wrote the bag {args.bag}: " + ", ".join(f"{topic} {n}" for topic, n in counts.items()))
    return 0
