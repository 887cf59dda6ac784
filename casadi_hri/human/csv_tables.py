"""The numeric CSV tables of the data files (../shared/data/README.md): read with a size limit and errors that
name the file, the 1-based line and the joint; covariance checks; written with full float precision."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from casadi_hri.exceptions import CovarianceError, DataFileError
from casadi_hri.limits import check_at_most
from casadi_hri.storage import read_limited

SYMMETRY_TOLERANCE = 1e-8  # relative
FLOAT_FORMAT = "%.17g"


def _joint_of_column(column: int, joint_names: Sequence[str], values_per_joint: int) -> str:
    return joint_names[column // values_per_joint]


def _number(text: str) -> float:
    """A CSV cell as a float: what ``float`` reads, but ASCII only and without ``_`` (``float`` takes "1_000" and
    Arabic-Indic digits)."""
    if not text.isascii() or "_" in text:
        raise ValueError(f"could not convert string to float: {text!r}")
    return float(text)


def read_table(
    path: Path, n_columns: int, joint_names: Sequence[str], values_per_joint: int, header: bool = False
) -> np.ndarray:
    """Read a comma-separated numeric table, checking the column count and finiteness of every row.

    Returns:
        Array of shape (rows, n_columns).

    Raises:
        DataFileError: Missing or empty file, wrong column count, unparsable or non-finite value; the message
            names the file, the 1-based line and the joint.
    """
    path = Path(path)
    try:
        lines = read_limited(path, "MAX_CSV_BYTES", "CSV file").decode().splitlines()
    except UnicodeDecodeError:
        raise DataFileError(f"{path}: not a text CSV file (bytes that are not UTF-8)") from None
    first = 1 if header else 0
    check_at_most(len(lines) - first, "MAX_RECORDING_ROWS", f"{path}: rows", DataFileError)
    rows = []
    for line_number, line in enumerate(lines[first:], start=first + 1):
        if not line.strip():
            continue
        fields = line.rstrip(",").split(",")
        if len(fields) != n_columns:
            raise DataFileError(f"{path}: row {line_number} has {len(fields)} columns; expected {n_columns}")
        try:
            values = np.array([_number(field) for field in fields])
        except ValueError as error:
            raise DataFileError(f"{path}: row {line_number}: {error}; expected numbers") from error
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            joint = _joint_of_column(int(bad[0]), joint_names, values_per_joint)
            raise DataFileError(
                f"{path}: row {line_number}, joint {joint}: non-finite value {fields[bad[0]].strip()!r} in "
                f"column {bad[0] + 1}; expected a finite number"
            )
        rows.append(values)
    if not rows:
        raise DataFileError(f"{path}: empty file; expected rows of {n_columns} numbers")
    return np.array(rows)


def check_covariances(covs: np.ndarray, path: Path, first_line: int, joint_names: Sequence[str]) -> None:
    """Check that covs (K, J, 3, 3) are symmetric (relative tolerance) and that their symmetric parts, which the
    planner uses, are positive definite (smallest eigenvalue > 0: a Cholesky of the lower triangle alone accepted
    near-singular matrices whose symmetric part is not)."""
    asymmetry = np.max(np.abs(covs - np.swapaxes(covs, -1, -2)), axis=(-2, -1))
    scale = np.maximum(np.max(np.abs(covs), axis=(-2, -1)), np.finfo(float).tiny)
    eigenvalues = np.linalg.eigvalsh(0.5 * (covs + np.swapaxes(covs, -1, -2)))
    bad = (asymmetry > SYMMETRY_TOLERANCE * scale) | ~(eigenvalues[..., 0] > 0)
    for row, joint in np.argwhere(bad):
        where = f"{path}: row {row + first_line}, joint {joint_names[joint]}: covariance"
        if asymmetry[row, joint] > SYMMETRY_TOLERANCE * scale[row, joint]:
            raise CovarianceError(
                f"{where} not symmetric (max |C - C^T| = {asymmetry[row, joint]:.3g}); expected symmetric to "
                f"{SYMMETRY_TOLERANCE:g} relative"
            )
        raise CovarianceError(f"{where} not positive definite (eigenvalues {eigenvalues[row, joint]}); expected SPD")


def write_table(path: Path, table: np.ndarray, header: str | None = None) -> None:
    np.savetxt(Path(path), table, delimiter=",", fmt=FLOAT_FORMAT, header=header or "", comments="")
