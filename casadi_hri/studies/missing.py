"""Why a cell of the eval tables is missing ("–"): the footnotes under ``paper_table.md`` and ``uola_dev.md``.

A cell of the summary table (:func:`~casadi_hri.studies.scoring.summary_table`) is missing when the method has no
value on some scene, or, for the paper's quoted columns, when the paper does not report it. :func:`missing_notes`
names every missing cell and why, from the scenes themselves.
"""

from __future__ import annotations

from collections.abc import Sequence

from casadi_hri.studies.scoring import (
    LAT_MEDIAN,
    LATENCY_ROWS,
    PAPER_COLUMNS,
    PAPER_NMPC,
    ROWS,
    TASK_TIME,
    SceneEvaluation,
    Table,
    scene_value,
)
from casadi_hri.tables import footnotes

NOT_QUOTED = "not in the paper's Table I (comoto-paper/paper-metrics.txt; quoted, never re-measured)"
NO_UNIT = "the execution times of paper-metrics.txt name neither method nor unit, so they are not quoted"
MEAN_OR_MEDIAN = "paper-latencies-ms.txt does not say whether its per-scenario values are means or medians"
NO_PLANNING = "no planning call (a fixed joint line: no latency)"


def _reason(row: str, column: str, scenes: Sequence[SceneEvaluation]) -> str:
    """Why ``table[row][column]`` is missing."""
    if column in PAPER_COLUMNS:
        if row in LATENCY_ROWS:
            return MEAN_OR_MEDIAN if (row, column) == (LAT_MEDIAN, PAPER_NMPC) else NO_UNIT
        return NOT_QUOTED
    if row in LATENCY_ROWS and all(not scene.methods[column].latencies for scene in scenes):
        return NO_PLANNING
    names = ", ".join(scene.scene for scene in scenes if scene_value(scene.methods[column], row) is None)
    if row == TASK_TIME:
        return f"the goal was not held within the tolerance on {names}; a mean over the scenes needs every scene"
    return f"no value on {names}; a mean over the scenes needs every scene"


def missing_notes(table: Table, columns: Sequence[str], scenes: Sequence[SceneEvaluation]) -> list[str]:
    """The footnote lines (:func:`casadi_hri.tables.footnotes`) of the missing cells of ``table`` in ``columns``:
    one line per reason, naming the cells ("Task time [s] in Full-horizon (calibrated)") and, for a method's own
    missing value, the scenes that lack it."""
    missing: dict[str, dict[str, list[str]]] = {}  # reason -> column -> rows
    for row in ROWS:
        for column in columns:
            if row in table and table[row].get(column) is None:
                missing.setdefault(_reason(row, column, scenes), {}).setdefault(column, []).append(row)
    cells: dict[str, list[str]] = {}
    for reason, by_column in missing.items():
        columns: dict[tuple[str, ...], list[str]] = {}  # the same rows missing in several columns: one group
        for column, rows in by_column.items():
            columns.setdefault(tuple(rows), []).append(column)
        cells[reason] = [f"{', '.join(rows)} in {' and '.join(names)}" for rows, names in columns.items()]
    return footnotes(cells)
