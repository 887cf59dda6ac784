"""CSV export of a result file: the trajectories and the replans, one table a file, with headers and units.

``casadi-hri export r.json --csv DIR`` writes:

- ``q.csv``: ``t [s]`` and one column per joint [rad], at the executed knots;
- ``u.csv``: ``t [s]`` (the interval's start) and one column per joint [rad/s];
- ``ee.csv``: ``t [s]``, ``x``, ``y``, ``z`` [m] of the end effector at the knots;
- ``human.csv``: ``t [s]`` and ``<joint>_x``, ``_y``, ``_z`` [m] of the ground-truth person (when the result has it);
  with several people, this is the designated one;
- ``human_<key>.csv``: the same columns for each other person (``RunResult.others``), ``<key>`` their id made safe
  for a file name (:func:`casadi_hri.sim.person_keys.person_keys`: ``[A-Za-z0-9_-]`` only, distinct);
- ``replans.csv``: per replan its time, knot, latency, solver and predictor time [ms], iterations, status,
  fallback, predictor and the weighted cost of each term.

Numbers are written as numbers (the shortest float that reads back exactly, so ``-0.25`` stays a negative number);
text cells (headers, status, fallback, predictor) are quoted, and one that a spreadsheet would read as a formula gets
a leading apostrophe (:func:`_text_cell`).
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from casadi_hri.exceptions import DataFileError
from casadi_hri.limits import check_at_most
from casadi_hri.sim.person_keys import person_keys
from casadi_hri.sim.result import RunResult
from casadi_hri.storage import atomic_write, check_outputs, make_folder

FILES = ("q.csv", "u.csv", "ee.csv", "human.csv", "replans.csv")  # of a run of one person; tables() names them all


FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")  # a spreadsheet reads a text cell that starts so as a formula


def _text_cell(value: object) -> str:
    """A text cell (a name, a status) that a spreadsheet reads as text: one that starts with a character of
    :data:`FORMULA_STARTS` gets a leading apostrophe (``=1+1`` -> ``'=1+1``). Number cells are never text cells:
    they are written as numbers (``-0.25`` stays a number)."""
    text = str(value)
    return "'" + text if text.startswith(FORMULA_STARTS) else text


def _csv(header: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n", quoting=csv.QUOTE_NONNUMERIC)  # text quoted, numbers bare
    writer.writerow([_text_cell(h) for h in header])
    for row in rows:
        writer.writerow([float(v) if isinstance(v, float | np.floating) else v for v in row])
    return out.getvalue()


def tables(result: RunResult) -> dict[str, str]:
    """The CSV texts by file name (``human.csv`` only when the result has a ground-truth person, one
    ``human_<key>.csv`` per other person).

    Raises:
        DataFileError: the result has more than MAX_PEOPLE people.
    """
    times, q, u, ee = result.times, result.q, result.u, result.ee
    joints = list(result.joint_names)
    out = {
        "q.csv": _csv(["t [s]", *(f"{j} [rad]" for j in joints)], ([t, *row] for t, row in zip(times, q, strict=True))),
        "u.csv": _csv(
            ["t [s]", *(f"{j} [rad/s]" for j in joints)], ([t, *row] for t, row in zip(times[: len(u)], u, strict=True))
        ),
        "ee.csv": _csv(["t [s]", "x [m]", "y [m]", "z [m]"], ([t, *row] for t, row in zip(times, ee, strict=True))),
    }
    if result.human_truth:
        human_t, human = result.human_truth["times"], result.human_truth["joints"]
        names = _truth_names(result, human.shape[1])
        header = ["t [s]", *(f"{n}_{axis} [m]" for n in names for axis in "xyz")]
        out["human.csv"] = _csv(header, ([t, *row.ravel()] for t, row in zip(human_t, human, strict=True)))
        check_at_most(len(result.others) + 1, "MAX_PEOPLE", "the people of the result", DataFileError)
        keys = person_keys([other["id"] for other in result.others])
        for key, other in zip(keys, result.others, strict=True):
            rows = zip(human_t, np.asarray(other["joints"]), strict=True)
            out[f"human_{key}.csv"] = _csv(header, ([t, *row.ravel()] for t, row in rows))
    terms = sorted({term for r in result.replans for term in r.cost})
    header = [
        "t [s]",
        "knot",
        "latency [ms]",
        "solver time [ms]",
        "predict time [ms]",
        "iterations",
        "status",
        "fallback",
        "predictor",
        *(f"cost {term}" for term in terms),
    ]
    rows = (
        [
            float(r.time),
            int(r.knot),
            1e3 * float(r.latency),
            1e3 * float(r.solver_time),
            1e3 * float(r.predict_time),
            int(r.iterations),
            _text_cell(r.status),
            _text_cell(r.fallback),
            _text_cell(r.predictor),
            *(float(r.cost[term]) if term in r.cost else "" for term in terms),
        ]
        for r in result.replans
    )
    out["replans.csv"] = _csv(header, rows)
    return out


def _truth_names(result: RunResult, count: int) -> list[str]:
    from casadi_hri.human.motion import JOINT_NAMES

    return list(JOINT_NAMES) if len(JOINT_NAMES) == count else [f"joint{i}" for i in range(count)]


def export_csv(result: RunResult, folder: Path) -> list[Path]:
    """Write :func:`tables` into ``folder`` (created when missing); returns the files written.

    Raises:
        DataFileError: the folder is a file, or a file cannot be written.
    """
    folder = Path(folder)
    if os.path.lexists(folder) and not folder.is_dir():
        raise DataFileError(f"--csv {folder} is a file; expected a folder (created when missing)")
    texts = tables(result)
    check_outputs(folder, texts)  # every file before the first is written
    make_folder(folder)
    for name, text in texts.items():
        atomic_write(folder / name, text)
    return [folder / name for name in texts]
