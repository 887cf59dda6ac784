"""Files casadi_hri reads and writes: the cache folder, bounded reads of regular files, and the one writer.

Every file a command writes goes through :func:`atomic_write`: it never follows a symbolic link nor writes into a
FIFO or device, never replaces one of the running command's inputs (:func:`command_inputs`), and replaces the file
atomically (a temporary file in the same folder, then a rename), with mode 0666 minus the umask (0644 usually).
"""

from __future__ import annotations

import io
import os
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Any

from casadi_hri import limits
from casadi_hri.exceptions import CasadiHriError, ConfigError, DataFileError
from casadi_hri.limits import check_at_most

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def cache_dir() -> Path:
    """The cache folder: ``$CASADI_HRI_CACHE``, else ``~/.cache/casadi_hri``."""
    env = os.environ.get("CASADI_HRI_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "casadi_hri"


def _kind(mode: int) -> str:
    kinds = {stat.S_ISDIR: "a folder", stat.S_ISFIFO: "a FIFO", stat.S_ISCHR: "a device", stat.S_ISBLK: "a device"}
    return next((name for test, name in kinds.items() if test(mode)), "not a regular file")


def read_limited(path: Path, limit: str, what: str, error: type[CasadiHriError] = DataFileError) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (a name of :mod:`casadi_hri.limits`).

    FIFOs, devices and folders are refused without blocking on them (the file is opened non-blocking).

    Args:
        path: the file.
        limit: e.g. "MAX_RESULT_BYTES".
        what: what the file is, for messages (e.g. "result file").
        error: the error class raised.

    Raises:
        error: missing, unreadable, not a regular file, or larger than the limit.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise error(f"{path}: file not found") from None
    except OSError as e:
        raise error(f"{str(path)[:200]}: cannot read the {what} ({e.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise error(f"{path}: the {what} is {_kind(info.st_mode)}; expected a regular file")
        check_at_most(info.st_size, limit, f"{path}: the size of the {what} [bytes]", error)
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(getattr(limits, limit) + 1)  # the file may have grown since fstat
        check_at_most(len(data), limit, f"{path}: the size of the {what} [bytes]", error)
        return data
    except OSError as e:
        raise error(f"{path}: cannot read the {what} ({e.strerror})") from None
    finally:
        os.close(fd)


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Parse a TOML configuration file of at most MAX_CONFIG_BYTES; every failure is one ConfigError naming it."""
    text = read_limited(path, "MAX_CONFIG_BYTES", what, ConfigError)
    try:
        return tomllib.loads(text.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path}: malformed TOML ({error})") from None
    except RecursionError:
        raise ConfigError(f"{path}: malformed TOML (nested too deeply)") from None


# The running command's inputs: no write may replace one of these files or land inside one of these folders.
_INPUTS: ContextVar[tuple[tuple[str, bool], ...]] = ContextVar("casadi_hri_inputs", default=())


@contextmanager
def command_inputs(paths: Iterable[Path | str]) -> Iterator[None]:
    """Within the block, :func:`atomic_write` refuses to replace one of ``paths`` (an existing file: by its real path
    or a hard link to it) or to write inside one (an existing folder, e.g. the data folder). Paths that do not exist
    are ignored."""
    entries = tuple((os.path.realpath(p), os.path.isdir(p)) for p in map(str, paths) if os.path.exists(p))
    token = _INPUTS.set(_INPUTS.get() + entries)
    try:
        yield
    finally:
        _INPUTS.reset(token)


def _input_of(path: Path, info: os.stat_result | None) -> str | None:
    """The input of the running command that writing ``path`` would replace or write into, or None."""
    real = os.path.realpath(path)
    for entry, folder in _INPUTS.get():
        if real == entry or (folder and real.startswith(entry.rstrip(os.sep) + os.sep)):
            return entry
        if info is not None and not folder:
            try:
                if os.path.samestat(info, os.stat(entry)):  # a hard link to the input
                    return entry
            except OSError:
                continue
    return None


def _check_entry(path: Path) -> None:
    """Raise DataFileError unless ``path`` is absent or a regular file (never a symbolic link, FIFO, device or
    folder) that is not an input of the running command (:func:`command_inputs`)."""
    try:
        info: os.stat_result | None = os.lstat(path)
    except FileNotFoundError:
        info = None
    except OSError as e:
        raise DataFileError(f"cannot write {str(path)[:200]}: {e.strerror}") from None
    if info is not None and stat.S_ISLNK(info.st_mode):
        raise DataFileError(
            f"cannot write {path}: it is a symbolic link (to {os.readlink(path)[:200]}); remove it or choose another "
            "name (a link is never written through)"
        )
    if info is not None and not stat.S_ISREG(info.st_mode):
        raise DataFileError(f"cannot write {path}: it is {_kind(info.st_mode)}; expected a regular file or a new name")
    source = _input_of(path, info)
    if source is not None:
        raise DataFileError(f"cannot write {path}: it would replace or write into {source}, an input of this command")


def check_target(path: Path) -> None:
    """Raise DataFileError unless ``path`` can be written: its folder exists and takes a new file, and the path is
    absent or a regular file (never a symbolic link, FIFO, device or folder) that is not one of the command's inputs.
    Creates and removes one empty temporary file."""
    path = Path(path)
    _check_entry(path)
    parent = path.parent
    if not os.path.isdir(parent):
        raise DataFileError(f"cannot write {path}: folder {parent} does not exist (create it first)")
    try:
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{path.name[:50]}.", suffix=".tmp")
    except OSError as e:
        raise DataFileError(f"cannot write {path}: folder {parent}: {e.strerror}") from None
    os.close(fd)
    os.unlink(tmp)


def check_outputs(folder: Path, names: Iterable[str]) -> None:
    """Before a long study: raise DataFileError unless ``folder`` (created later when missing) is or can become a
    folder and each of its files ``names`` can be written (see :func:`check_target`)."""
    folder = Path(folder)
    if os.path.lexists(folder) and not os.path.isdir(folder):
        raise DataFileError(f"cannot write into {folder}: it is not a folder")
    for name in names:
        if os.path.isdir(folder):
            check_target(folder / name)
        else:
            _check_entry(folder / name)


def make_folder(folder: Path) -> Path:
    """Create ``folder`` and its parents when missing (an output folder of a study); DataFileError in one line."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise DataFileError(f"cannot write into {folder}: it is not a folder") from None
    except OSError as e:
        raise DataFileError(f"cannot create the folder {str(folder)[:200]}: {e.strerror}") from None
    return folder


def save_figure(fig: Any, path: Path, **savefig: Any) -> None:
    """Render a Matplotlib figure into memory, then :func:`atomic_write` it to ``path`` (its format from the suffix).

    Args:
        fig: the figure.
        path: the image file; its folder is created when missing.
        savefig: passed to ``fig.savefig`` (dpi, metadata...).
    """
    path = Path(path)
    buffer = io.BytesIO()
    fig.savefig(buffer, format=path.suffix.lstrip(".") or "png", **savefig)
    atomic_write(make_folder(path.parent) / path.name, buffer.getvalue())


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, flushed to disk, then renamed.

    Readers see the old file or the new one, never a partial one; on failure the temporary file is removed. The file
    gets mode 0666 minus the umask (0644 with the usual umask 022), like a file that ``open`` creates.

    Raises:
        DataFileError: the folder is missing or not writable, ``path`` is not a regular file (a symbolic link, a
            FIFO, a device, a folder), it is one of the running command's inputs (:func:`command_inputs`), or the
            write fails (e.g. the disk is full).
    """
    path = Path(path)
    check_target(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name[:50]}.", suffix=".tmp")
    except OSError as e:
        raise DataFileError(f"cannot write {path}: {e.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~_umask())
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise DataFileError(f"cannot write {path}: {e.strerror or e}") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
