"""The evaluation's plots: spider, per-scene separation and EE paths, box plots over the scenes."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from casadi_hri.metrics.paper import SEPARATION_THRESHOLD
from casadi_hri.provenance import machine_description, version
from casadi_hri.storage import save_figure
from casadi_hri.studies.scoring import (
    LAT_MEDIAN,
    LOWER_IS_BETTER,
    METRIC_ROWS,
    SceneEvaluation,
    Table,
    discriminating_rows,
    scene_value,
)
from casadi_hri.studies.variants import (
    CALIBRATED_NOMINAL,
    FULL_HORIZON,
    METHODS,
    NMPC,
    NOMINAL,
    PAPER_WEIGHTS,
    weighted,
)
from casadi_hri.studies.weight_sets import CALIBRATED

METHOD_COLORS: dict[str, str] = {
    NMPC: "tab:blue",
    FULL_HORIZON: "tab:orange",
    NOMINAL: "tab:gray",
    weighted(NMPC, PAPER_WEIGHTS): "tab:purple",
    weighted(NMPC, CALIBRATED): "tab:blue",
    weighted(FULL_HORIZON, PAPER_WEIGHTS): "tab:red",
    weighted(FULL_HORIZON, CALIBRATED): "tab:orange",
    weighted(NMPC, CALIBRATED_NOMINAL): "tab:cyan",
    weighted(NMPC, "tuned"): "tab:green",
    weighted(FULL_HORIZON, "tuned"): "tab:olive",
}


def method_color(method: str) -> str:
    """The plot color of a column (:data:`METHOD_COLORS`, else a fixed color of the name)."""
    spare = ("tab:brown", "tab:pink", "black", "gold", "navy")
    return METHOD_COLORS.get(method, spare[sum(map(ord, method)) % len(spare)])


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, command: str) -> None:
    description = f"Made by: {command}; casadi_hri {version()}; {machine_description()}"
    try:
        save_figure(fig, path, dpi=110, metadata={"Description": description, "Software": "casadi_hri"})
    finally:
        _pyplot().close(fig)


def plot_spider(
    table: Table, path: Path, command: str, methods: Sequence[str] = METHODS, rows: Sequence[str] | None = None
) -> None:
    """A spider plot of our methods, each axis min-max normalised over them so that outward is better.

    The axes are ``rows`` (default: the paper's metrics) and the median latency; the Nominal makes no planning
    call and counts as 0 ms on the latency axis.
    """
    plt = _pyplot()
    axes_rows = [*(METRIC_ROWS if rows is None else rows), LAT_MEDIAN]
    values = np.array([[(table[row][m] or (0.0, 0.0))[0] for row in axes_rows] for m in methods])
    low, high = values.min(axis=0), values.max(axis=0)
    span = np.where(high > low, high - low, 1.0)
    score = (values - low) / span
    flip = np.array([row in LOWER_IS_BETTER for row in axes_rows])
    score[:, flip] = 1.0 - score[:, flip]
    score = np.where(high > low, score, 1.0)
    angles = np.linspace(0.0, 2.0 * np.pi, len(axes_rows), endpoint=False)
    fig = plt.figure(figsize=(6.5, 7.5))
    ax = fig.add_subplot(projection="polar")
    for method, row in zip(methods, score, strict=True):
        radius = 0.1 + 0.9 * row
        ax.plot(np.append(angles, angles[0]), np.append(radius, radius[0]), color=method_color(method), label=method)
        ax.fill(angles, radius, color=method_color(method), alpha=0.1)
    ax.set_xticks(angles, [row.replace(" [ms]", "") for row in axes_rows], fontsize=7)
    ax.set_yticks([0.1, 0.55, 1.0], ["worst", "", "best"])
    ax.set_ylim(0.0, 1.05)
    ax.set_title("Paper scenes: outward is better (min-max over our methods;\nNominal latency = 0 ms)", fontsize=9)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2, fontsize=8)
    fig.tight_layout()
    _save(fig, path, command)


def plot_scene(scene: SceneEvaluation, path: Path, command: str) -> None:
    """Separation over time (lines at 0 and 0.2 m) and the EE paths from above and from the side (with the table
    plane z = 0), with the palm and the goal set; legends sit below the axes, off the curves."""
    plt = _pyplot()
    fig, (sep_ax, top_ax, side_ax) = plt.subplots(1, 3, figsize=(15, 6.2))
    for method, evaluation in scene.methods.items():
        color = method_color(method)
        sep_ax.plot(evaluation.frame_times, evaluation.separation, color=color, label=method)
        for ax, (first, second) in ((top_ax, (0, 1)), (side_ax, (0, 2))):
            path_xy = evaluation.ee_knots[:, [first, second]]
            ax.plot(*path_xy.T, "o-", color=color, markersize=3, label=f"{method} EE")
    sep_ax.axhline(SEPARATION_THRESHOLD, color="red", linestyle="--", label=f"{SEPARATION_THRESHOLD} m (Dst threshold)")
    sep_ax.axhline(0.0, color="black", linewidth=0.8, label="0 m: spheres touch; below: they overlap")
    sep_ax.set(
        xlabel="time [s]",
        ylabel="separation [m] (PROTOCOL sphere model)",
        title=f"{scene.scene}: robot-human separation\n(gap between robot and person spheres; < 0 = overlap)",
    )
    side_ax.axhline(0.0, color="saddlebrown", linewidth=2, label="table top (z = 0)")
    below = int(np.sum(scene.goals[:, 2] < 0))
    for ax, (first, second), view in ((top_ax, (0, 1), "from above"), (side_ax, (0, 2), "from the side")):
        ax.plot(*scene.palm_path[:, [first, second]].T, color="tab:green", label="human right palm")
        ax.scatter(*scene.goals[:1, [first, second]].T, marker="*", s=160, color="k", label="true goal")
        ax.scatter(
            *scene.goals[1:, [first, second]].T, marker="*", s=120, color="0.6", label="other goals (legibility)"
        )
        ax.set(xlabel="xyz"[first] + " [m]", ylabel="xyz"[second] + " [m]", title=f"EE paths {view}")
        ax.set_aspect("equal", adjustable="datalim")
    if below:
        side_ax.set_title(f"EE paths from the side\n({below} goal(s) of the task's goal set lie below the table plane)")
    for ax in (sep_ax, top_ax, side_ax):
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    fig.tight_layout()
    _save(fig, path, command)


def plot_boxes(
    scenes: Sequence[SceneEvaluation], path: Path, command: str, title: str, methods: Sequence[str] = METHODS
) -> None:
    """Box plots of the distribution over the scenes of each metric that tells the methods apart
    (:func:`discriminating_rows`) and of the median latency, one box per method (colored as in the other plots)."""
    plt = _pyplot()
    rows = [*discriminating_rows(scenes, methods), LAT_MEDIAN]
    columns = min(len(rows), 6)
    grid = -(-len(rows) // columns)
    fig, axes = plt.subplots(grid, columns, figsize=(3.4 * columns, 4.8 * grid), squeeze=False)
    for ax in axes.ravel()[len(rows) :]:
        ax.set_visible(False)
    for ax, row in zip(axes.ravel(), rows, strict=False):
        shown = [m for m in methods if all(scene_value(s.methods[m], row) is not None for s in scenes)]
        data = [[scene_value(s.methods[m], row) for s in scenes] for m in shown]
        boxes = ax.boxplot(
            data, tick_labels=[m.replace(" (", "\n(").replace(", ", ",\n") for m in shown], patch_artist=True
        )
        for box, method in zip(boxes["boxes"], shown, strict=True):
            box.set(facecolor=method_color(method), alpha=0.5)
        ax.set_title(row + (" ↓" if row in LOWER_IS_BETTER else " ↑"))
        ax.tick_params(axis="x", labelrotation=60, labelsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path, command)
