"""The tables of the comparison under the monitor (:mod:`casadi_hri.studies.monitored`): the summary over the scenes,
the per-scene table with each scene's class, the must-shows of the anticipatory claim by class, and the notes.

The anticipatory claim is judged on the scene classes (:mod:`casadi_hri.studies.oracle`):

- feasible scenes: the anticipatory NMPC + monitor succeeds without contact in at least :data:`FEASIBLE_SHARE` of
  the scenes the oracle finishes, and its mean task time there (the scenes both finish) is at most
  :data:`ORACLE_RATIO` times the oracle's;
- free scenes: its mean task time is within :data:`FREE_TOLERANCE` of the NMPC without the monitor's;
- everywhere: 0 monitor violations, frames in contact at most :data:`CONTACT_SHARE` of the Nominal + monitor's,
  0 control instants beyond the acceleration limits.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from casadi_hri.sim.result import finite_or_none
from casadi_hri.studies.monitored import (
    ANTICIPATORY,
    CHANCE_MONITOR,
    COLUMNS,
    MONITORED,
    NMPC_FREE,
    NMPC_MONITOR,
    NOMINAL_MONITOR,
    ORACLE,
    RETREATING,
    ROWS,
)
from casadi_hri.studies.oracle import CLASSES, FEASIBLE, FREE, INFEASIBLE
from casadi_hri.tables import MISSING, footnotes, pipe_table

FEASIBLE_SHARE = 0.8  # [-] of the scenes the oracle finishes
ORACLE_RATIO = 1.25  # [-] mean task time over the oracle's
FREE_TOLERANCE = 0.02  # [-] relative to the NMPC without the monitor
CONTACT_SHARE = 0.05  # [-] of the Nominal + monitor's frames in contact
COUNT_ROWS = (
    "success",
    "clean_success",
    "stops",
    "slowdowns",
    "violations",
    "contact_frames",
    "acceleration_violations",
)
MISSING_REASONS = {"task_time": "no successful run to average over"}  # why a row's cell is NaN


def summary(scenes: Sequence[dict]) -> dict[str, dict[str, float]]:
    """Per column: success counts, mean task time of the successes, mean stop and slow time, totals of the counts,
    and the minimum separation over the scenes."""
    table = {}
    for column in COLUMNS:
        rows = [scene[column] for scene in scenes]
        times = [r["task_time"] for r in rows if r["success"]]
        table[column] = {
            "success": float(sum(bool(r["success"]) for r in rows)),
            "clean_success": float(sum(bool(r["clean_success"]) for r in rows)),
            "task_time": float(np.mean(times)) if times else float("nan"),
            "stop_time": float(np.mean([r["stop_time"] for r in rows])),
            "slow_time": float(np.mean([r["slow_time"] for r in rows])),
            **{k: float(sum(r[k] for r in rows)) for k in COUNT_ROWS[2:]},
            "min_separation_control": float(min(r["min_separation_control"] for r in rows)),
        }
    return table


def classes(scenes: dict[str, dict]) -> dict[str, dict]:
    """The must-shows by class: per class the scene names, and for the feasible and free scenes the numbers the
    claim is judged on (NaN where there is nothing to average)."""
    by_class = {c: [name for name, scene in scenes.items() if scene["class"] == c] for c in CLASSES}
    feasible = [scenes[n] for n in by_class[FEASIBLE] if scenes[n][ORACLE]["clean_success"]]
    both = [s for s in feasible if s[ANTICIPATORY]["clean_success"]]
    free = [scenes[n] for n in by_class[FREE]]
    free_both = [s for s in free if s[ANTICIPATORY]["success"] and s[NMPC_FREE]["success"]]

    def mean(rows: list[dict], column: str) -> float:
        return float(np.mean([r[column]["task_time"] for r in rows])) if rows else float("nan")

    return {
        "scenes": by_class,
        "feasible_finished_by_oracle": len(feasible),
        "feasible_clean_successes": len(both),
        "feasible_share": len(both) / len(feasible) if feasible else float("nan"),
        "feasible_time": mean(both, ANTICIPATORY),
        "feasible_oracle_time": mean(both, ORACLE),
        "free_successes": len(free_both),
        "start_in_contact": sum(scenes[n].get("start_separation", 0.0) < 0 for n in by_class[INFEASIBLE]),
        "free_time": mean(free_both, ANTICIPATORY),
        "free_unmonitored_time": mean(free_both, NMPC_FREE),
    }


def _ratio(value: float, reference: float) -> float:
    return value / reference if reference == reference and reference > 0 else float("nan")


def checks(table: dict[str, dict[str, float]], by_class: dict) -> dict[str, bool | None]:
    """Each must-show: True, False, or None when its scenes are absent (no feasible or no free scene)."""
    nominal_contact = table[NOMINAL_MONITOR]["contact_frames"]
    share, ratio = by_class["feasible_share"], _ratio(by_class["feasible_time"], by_class["feasible_oracle_time"])
    free = _ratio(by_class["free_time"], by_class["free_unmonitored_time"])
    return {
        "feasible_share": None if share != share else share >= FEASIBLE_SHARE,
        "feasible_time": None if ratio != ratio else ratio <= ORACLE_RATIO,
        "free_time": None if free != free else abs(free - 1.0) <= FREE_TOLERANCE,
        "violations": table[ANTICIPATORY]["violations"] == 0,
        "contact": table[ANTICIPATORY]["contact_frames"] <= CONTACT_SHARE * nominal_contact,
        "acceleration": table[ANTICIPATORY]["acceleration_violations"] == 0,
    }


def claim(table: dict[str, dict[str, float]], by_class: dict) -> str:
    """The one sentence of the anticipatory claim and whether the numbers support it."""
    results = checks(table, by_class)
    judged = [v for v in results.values() if v is not None]
    unjudged = [name for name, value in results.items() if value is None]
    failed = [name for name, value in results.items() if value is False]
    if unjudged:  # no feasible (or no free) scene: the claim is not tested there, whatever the rest shows
        verdict = "cannot settle it"
    else:
        verdict = "support it" if all(judged) else "support it in part" if any(judged) else "do not support it"
    reasons = [f"not met: {', '.join(failed)}"] if failed else []
    reasons += [f"no scene to judge {', '.join(unjudged)} on"] if unjudged else []
    return (
        "Claim: foreseeing the person, with the monitor's own rule in the plan, lets the robot finish its task under "
        "the speed-and-separation monitor without contact and nearly as fast as a clairvoyant oracle; these numbers "
        f"{verdict}" + (f" ({'; '.join(reasons)})." if reasons else ".")
    )


def _cell(row: str, value: float) -> str:
    """A count as an integer, a time to 0.01 s, a separation to 1 mm; :data:`~casadi_hri.tables.MISSING` for NaN."""
    if value != value:
        return MISSING
    if row in COUNT_ROWS:
        return f"{value:.0f}"
    return f"{value:.3f}" if row == "min_separation_control" else f"{value:.2f}"


LABELS = {
    "success": "successes (of {n})",
    "clean_success": "successes without contact (of {n})",
    "task_time": "mean task time of the successes [s]",
    "stop_time": "mean protective-stop time [s]",
    "slow_time": "mean slowed time [s]",
    "stops": "protective stops (total)",
    "slowdowns": "slow-downs (total)",
    "violations": "monitor violations (total; 0 where monitored)",
    "contact_frames": "frames in contact (total; separation < 0)",
    "min_separation_control": "minimum separation [m] (negative: overlap)",
    "acceleration_violations": "control instants beyond the acceleration limits (total)",
}


def markdown(table: dict[str, dict[str, float]], n_scenes: int) -> str:
    """The summary as a markdown table (columns as in :data:`COLUMNS`), with a footnote on every missing cell."""
    labels = {row: LABELS[row].format(n=n_scenes) for row in ROWS}
    rows = [[labels[row], *(_cell(row, table[c][row]) for c in COLUMNS)] for row in ROWS]
    missing: dict[str, list[str]] = {}  # reason -> the cells it covers
    for row in ROWS:
        columns = [c for c in COLUMNS if table[c][row] != table[c][row]]  # NaN
        if columns:
            where = f"{labels[row]} in {', '.join(columns)}"
            missing.setdefault(MISSING_REASONS.get(row, "no value in any scene"), []).append(where)
    return "\n".join([*pipe_table(["", *COLUMNS], rows), *footnotes(missing)])


def scene_markdown(scenes: dict[str, dict]) -> str:
    """Per scene: its class, and each column's task time ("contact" when it touched the person, "fail" when it did
    not finish within the time limit)."""

    def cell(row: dict) -> str:
        if not row["success"]:
            return "fail"
        return f"{row['task_time']:.2f}" + ("" if row["clean_success"] else " (contact)")

    def start(scene: dict) -> str:
        value = scene.get("start_separation")
        return MISSING if value is None else f"{value:+.3f}"

    rows = [[name, scene["class"], start(scene), *(cell(scene[c]) for c in COLUMNS)] for name, scene in scenes.items()]
    legend = (
        "\nTask time [s] per scene; fail: the goal not held within the time limit; (contact): succeeded, with frames "
        "in contact. Class: free (the Nominal + monitor is never stopped or slowed), feasible (the person interferes "
        "and the oracle finishes without contact), infeasible (not even the oracle does)."
    )
    legend += (
        " S at start: the separation of the start pose from the person at the start time [m] (PROTOCOL spheres; "
        "negative: every plan starts in contact)."
    )
    return "\n".join([*pipe_table(["scene", "class", "S at start [m]", *COLUMNS], rows), legend])


ROLES = ("designated", "across the table", "passer-by")  # the people of a cell scene, in order (sim/scenario.py)


def people_markdown(scenes: dict[str, dict]) -> str:
    """Per person, by their role in the scene (the designated person first): contact frames and monitor violations
    (totals over the scenes that have them), the least separation [m] and the intrusion [m s] (sum) per column; ""
    when no scene has several people."""
    several = [scene for scene in scenes.values() if scene[COLUMNS[0]].get("people")]
    if not several:
        return ""
    rows = []
    for role_index, role in enumerate(ROLES):

        def of(column: str, key: str, i: int = role_index) -> list[float]:
            values = [list(s[column]["people"].values()) for s in several if len(s[column]["people"]) > i]
            return [v[i][key] for v in values]

        count = len(of(COLUMNS[0], "contact_frames"))
        if not count:
            continue
        for key, label, total in (
            ("contact_frames", "frames in contact", sum),
            ("violations", "monitor violations", sum),
            ("min_separation_control", "least separation [m]", min),
            ("intrusion", "intrusion [m s]", sum),
        ):
            cells = [total(of(c, key)) for c in COLUMNS]
            shown = [f"{v:.0f}" if total is sum and key != "intrusion" else f"{v:.3f}" for v in cells]
            rows.append([f"{role} ({count} scenes): {label}", *shown])
    legend = (
        "\nPer person, by role: the designated person (the one the task is for, whose recording names the scene "
        "first), the person across the table, the passer-by. The columns' metrics above are the nearest person's "
        "at each frame (a frame in contact with anyone, a step that violates the rule for anyone)."
    )
    return "\n".join([*pipe_table(["", *COLUMNS], rows), legend])


def notes(table: dict[str, dict[str, float]], n_scenes: int, by_class: dict | None = None) -> list[str]:
    """What the tables show, from their numbers: the claim (with the classes), the must-shows, and the other
    columns against the anticipatory one."""
    lines = [claim(table, by_class)] if by_class is not None else []
    if by_class is not None:
        counts = ", ".join(f"{len(by_class['scenes'][c])} {c}" for c in CLASSES)
        counts += f" ({by_class['start_in_contact']} of the infeasible start in contact)"
        lines.append(
            f"Classes: {counts}. Feasible scenes the oracle finishes: {by_class['feasible_finished_by_oracle']}; "
            f"the anticipatory NMPC + monitor succeeds without contact in {by_class['feasible_clean_successes']} "
            f"(need >= {FEASIBLE_SHARE:.0%}); its mean task time there {_cell('task_time', by_class['feasible_time'])} "
            f"s against the oracle's {_cell('task_time', by_class['feasible_oracle_time'])} s (need <= "
            f"{ORACLE_RATIO}x). Free scenes: {_cell('task_time', by_class['free_time'])} s against "
            f"{_cell('task_time', by_class['free_unmonitored_time'])} s without the monitor (need within "
            f"{FREE_TOLERANCE:.0%}; over the {by_class['free_successes']} free scenes both finish)."
        )
    anticipatory, nominal, nmpc, chance = (
        table[c] for c in (ANTICIPATORY, NOMINAL_MONITOR, NMPC_MONITOR, CHANCE_MONITOR)
    )
    violations = sum(table[c]["violations"] for c in MONITORED)
    lines += [
        f"Monitor violations in the monitored columns: {violations:.0f} (a contact frame above the permitted Annex A "
        f"speed counts as one); without the monitor the NMPC has {table[NMPC_FREE]['violations']:.0f}. Frames in "
        f"contact: anticipatory {anticipatory['contact_frames']:.0f}, Nominal + monitor {nominal['contact_frames']:.0f}"
        f" (need <= {CONTACT_SHARE:.0%} of it), NMPC + monitor {nmpc['contact_frames']:.0f}, with the chance "
        f"constraints {chance['contact_frames']:.0f}.",
        f"The retreat window after a protective stop (the anticipatory planner with it): successes without contact "
        f"{table[RETREATING]['clean_success']:.0f} against {anticipatory['clean_success']:.0f} without it, mean task "
        f"time of the successes {_cell('task_time', table[RETREATING]['task_time'])} against "
        f"{_cell('task_time', anticipatory['task_time'])} s, protective stops {table[RETREATING]['stops']:.0f} against "
        f"{anticipatory['stops']:.0f}, frames in contact {table[RETREATING]['contact_frames']:.0f} against "
        f"{anticipatory['contact_frames']:.0f}.",
        f"Stopped + slowed per scene: anticipatory {anticipatory['stop_time'] + anticipatory['slow_time']:.2f} s, "
        f"NMPC + monitor {nmpc['stop_time'] + nmpc['slow_time']:.2f} s, Nominal + monitor "
        f"{nominal['stop_time'] + nominal['slow_time']:.2f} s; protective stops {anticipatory['stops']:.0f}, "
        f"{nmpc['stops']:.0f} and {nominal['stops']:.0f}.",
        "Every column runs until the goal pose is held within the tolerances (1 cm, 0.05 rad) or the time limit. The "
        "NMPC's terminal phase fixes the last knot to the joint target once the goal is within one window; a terminal "
        "plan the monitor slowed is re-timed (followed on) rather than replanned; after a protective stop the NMPC + "
        "monitor and the chance-constrained column plan one retreat window, the anticipatory column does not. The "
        "oracle and the Nominal / Full-horizon plans are executed through the same monitor at the control rate.",
    ]
    return lines


def section(runs: dict[str, dict]) -> tuple[list[str], dict]:
    """The eval pages' section and JSON payload of the monitored scenes ``runs`` ({scene: monitored_scene output}):
    the claim, the summary, the per-scene table and the notes; NaN (no successful run) is null in the JSON."""
    table, by_class = summary(list(runs.values())), classes(runs)
    lines_of_notes, per_person = notes(table, len(runs), by_class), people_markdown(runs)
    lines = [
        "## Under the speed-and-separation monitor, run until the goal",
        "",
        lines_of_notes[0],
        "",
        f"{len(runs)} scenes; the first variant's weights; every column runs until the goal pose is held or the time "
        "limit (no fixed window count). Times are means per scene, counts totals over the scenes.",
        "",
        markdown(table, len(runs)),
        "",
        scene_markdown(runs),
        "",
        *([per_person, ""] if per_person else []),
        *[line for note in lines_of_notes[1:] for line in (note, "")],
    ]

    def finite(value: object) -> object:
        return finite_or_none(value) if isinstance(value, float) else value

    def cells(columns: dict) -> dict:
        return {c: {k: finite(v) for k, v in row.items()} for c, row in columns.items()}

    payload = {
        "columns": list(COLUMNS),
        "summary": cells(table),
        "classes": {k: finite(v) for k, v in by_class.items()},
        "notes": lines_of_notes,
        "scenes": {  # the columns, then the scene's own entries (class, oracle_knots, start_separation)
            name: {**cells({c: run[c] for c in COLUMNS}), **{k: v for k, v in run.items() if k not in COLUMNS}}
            for name, run in runs.items()
        },
    }
    return lines, payload
