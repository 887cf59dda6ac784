"""Where casadi_hri keeps what it builds on demand (compiled solvers, fitted predictors)."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """The cache folder: ``$CASADI_HRI_CACHE``, else ``~/.cache/casadi_hri``."""
    env = os.environ.get("CASADI_HRI_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "casadi_hri"
