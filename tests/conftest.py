"""Shared pytest fixtures."""

import os
from pathlib import Path

import pytest

DEFAULT_DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The reference data folder (../shared/data, or $CASADI_HRI_DATA); skips the test when it is missing."""
    path = Path(os.environ.get("CASADI_HRI_DATA", DEFAULT_DATA_DIR))
    if not path.is_dir():
        pytest.skip(f"../shared/data not found: {path} (set CASADI_HRI_DATA to the data folder)")
    return path
