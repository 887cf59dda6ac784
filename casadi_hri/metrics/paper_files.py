"""Readers of the paper's stored outputs in data/comoto-paper: joint trajectories, Table I metrics, latencies."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from casadi_hri.exceptions import DataFileError

# paper-metrics.txt: section headers and metric labels -> our names.
PAPER_METHODS: dict[str, str] = {"Comoto Metrics": "CoMOTO", "Julia Metrics": "Julia NMPC"}
PAPER_METRICS: dict[str, str] = {
    "Distance Metric": "Dst",
    "Visibility Metric": "Vis",
    "Legibility Metric": "Leg",
    "Nominal Trajectory Metric": "Nom",
}
# The file ends with a line of four "Execution times" that states neither the method nor the unit; skipped.
_EXECUTION_TIMES_PREFIX = "('Execution times: '"
_METRIC_LINE = re.compile(r"^(?P<label>[^:]+):\s*(?P<mean>\S+)\s*\+/-\s*(?P<std>\S+)$")
_LATENCY_LINE = re.compile(r"^(?P<scenario>\d+)\s*:\s*(?P<value>\S+)$")


def _parse_float(text: str) -> float:
    """``float(text)``, or NaN when ``text`` is not a number."""
    try:
        return float(text)
    except ValueError:
        return math.nan


def _read_lines(path: Path | str) -> list[str]:
    path = Path(path)
    try:
        return path.read_text().splitlines()
    except OSError as error:
        raise DataFileError(f"cannot read {path}: {error}") from error


def read_paper_joint_trajs(path: Path | str) -> dict[int, np.ndarray]:
    """Read ``paper-nmpc-joint-trajs.txt``: a scenario number line, then a list of joint vectors.

    Args:
        path: The file.

    Returns:
        ``{scenario: q}`` with q [rad] of shape (K, n).

    Raises:
        DataFileError: If the file is missing or malformed; the message names the file and line.
    """
    lines = [(number, line.strip()) for number, line in enumerate(_read_lines(path), start=1) if line.strip()]
    if not lines or len(lines) % 2:
        raise DataFileError(f"{path}: expected pairs of lines (scenario number, joint list); got {len(lines)} lines")
    trajs: dict[int, np.ndarray] = {}
    for (head_number, head), (body_number, body) in zip(lines[::2], lines[1::2], strict=True):
        if not head.isdigit():
            raise DataFileError(f"{path}, line {head_number}: expected a scenario number, got {head[:40]!r}")
        try:
            q = np.asarray(json.loads(body), dtype=float)
        except (json.JSONDecodeError, TypeError, ValueError) as error:
            raise DataFileError(f"{path}, line {body_number}: expected a list of joint vectors ({error})") from error
        if q.ndim != 2 or len(q) == 0 or not np.all(np.isfinite(q)):
            raise DataFileError(f"{path}, line {body_number}: expected a (K, n) list of finite numbers; got {q.shape}")
        if int(head) in trajs:
            raise DataFileError(f"{path}, line {head_number}: scenario {head} appears twice")
        trajs[int(head)] = q
    return trajs


def read_paper_metrics(path: Path | str) -> dict[str, dict[str, tuple[float, float]]]:
    """Read ``paper-metrics.txt``: the paper's Table I means ± population std.

    The file's last line, four "Execution times" with neither method nor unit stated, is skipped.

    Args:
        path: The file.

    Returns:
        ``{"CoMOTO": {"Dst": (mean, std), "Vis": ..., "Leg": ..., "Nom": ...}, "Julia NMPC": {...}}``.

    Raises:
        DataFileError: If the file is missing or malformed (unknown section or metric, a metric outside a
            section, a missing or repeated metric); the message names the file and line.
    """
    table: dict[str, dict[str, tuple[float, float]]] = {}
    method = None
    for number, raw in enumerate(_read_lines(path), start=1):
        line = raw.strip()
        if not line or line.startswith(_EXECUTION_TIMES_PREFIX):
            continue
        if line in PAPER_METHODS:
            method = PAPER_METHODS[line]
            table[method] = {}
            continue
        match = _METRIC_LINE.match(line)
        label = match["label"].strip() if match else None
        if method is None or label not in PAPER_METRICS:
            raise DataFileError(
                f"{path}, line {number}: unexpected {line[:60]!r}; expected a section "
                f"({list(PAPER_METHODS)}) followed by lines '<metric>: <mean> +/- <std>' with metric in "
                f"{list(PAPER_METRICS)}"
            )
        name = PAPER_METRICS[label]
        if name in table[method]:
            raise DataFileError(f"{path}, line {number}: {label!r} repeated in section {method!r}")
        try:
            table[method][name] = (float(match["mean"]), float(match["std"]))
        except ValueError as error:
            raise DataFileError(f"{path}, line {number}: expected numbers in {line!r}") from error
    for method in PAPER_METHODS.values():
        missing = [name for name in PAPER_METRICS.values() if name not in table.get(method, {})]
        if missing:
            raise DataFileError(f"{path}: section {method!r} lacks metrics {missing}")
    return table


def read_paper_latencies(path: Path | str) -> dict[int, float]:
    """Read ``paper-latencies-ms.txt``: one ``<scenario>: <latency>`` line per scenario.

    Args:
        path: The file.

    Returns:
        ``{scenario: latency}`` [ms].

    Raises:
        DataFileError: If the file is missing, empty or malformed; the message names the file and line.
    """
    latencies: dict[int, float] = {}
    for number, raw in enumerate(_read_lines(path), start=1):
        line = raw.strip()
        if not line:
            continue
        match = _LATENCY_LINE.match(line)
        value = _parse_float(match["value"]) if match else math.nan
        if not (math.isfinite(value) and value >= 0.0) or int(match["scenario"]) in latencies:
            raise DataFileError(
                f"{path}, line {number}: unexpected {line[:60]!r}; expected '<scenario>: <latency [ms]>' "
                "with a non-negative latency, once per scenario"
            )
        latencies[int(match["scenario"])] = value
    if not latencies:
        raise DataFileError(f"{path}: no latencies found; expected '<scenario>: <latency [ms]>' lines")
    return latencies
