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


# The files that take longest (a local Ray sweep, end-to-end evaluations, Chromium), scheduled first: with
# `-n 2 --dist loadfile` (and the scope reordering by test count switched off in setup.cfg) a long file started last
# would leave the other worker idle at the end.
LONG_FILES = ("test_tuning.py", "test_evaluation.py", "test_replay.py")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FILES)))  # stable: in-file order is kept
