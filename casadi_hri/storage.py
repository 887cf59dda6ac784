"""Files casadi_hri writes: the cache folder (compiled solvers, fitted predictors) and atomic writes."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_dir() -> Path:
    """The cache folder: ``$CASADI_HRI_CACHE``, else ``~/.cache/casadi_hri``."""
    env = os.environ.get("CASADI_HRI_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "casadi_hri"


def atomic_write(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, flushed to disk, then renamed.

    Readers see the old file or the new one, never a partial one; on failure the temporary file is removed.

    Raises:
        OSError: the folder cannot be created or written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
