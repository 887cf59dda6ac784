"""A robot's files: the ``models`` folder, the ``[robot]`` table of a robot TOML (keys and types checked), and
the URDF and mesh paths it names (``python://``, absolute, data-folder- or TOML-relative); see
:mod:`casadi_hri.core.robot` for the file format and the loading."""

from __future__ import annotations

import importlib.util
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from casadi_hri.exceptions import ConfigError, DataFileError, RobotNotFound
from casadi_hri.storage import read_toml


def _models_dir() -> Path:
    """The ``models`` folder: inside the package when installed from a wheel, else at the top of the source tree."""
    package = Path(__file__).resolve().parents[1]
    installed = package / "models"
    return installed if installed.is_dir() else package.parent / "models"


MODELS_DIR = _models_dir()
ROBOTS_DIR = MODELS_DIR / "robots"
PYTHON_SCHEME = "python://"
SOURCE_ERD = "example-robot-data"
SOURCE_URDF = "urdf"
# Key -> expected type (as a name for messages); "position_limits" is a table with "lower" and "upper".
_ROBOT_KEYS = {
    "name": "string",
    "source": "string",
    "example_robot_data": "string",
    "urdf": "string",
    "ee_frame": "string",
    "point_frames": "list of strings",
    "locked_joints": "list of strings",
    "velocity_limit": "list of numbers",
    "acceleration_limit": "list of numbers",
    "body_radius": "number",
    "contact_area": "number",
    "position_limits": "table",
    "tool_axis": "list of numbers",
    "mesh_dirs": "list of strings",
    "packages": "table",
}
_REQUIRED_KEYS = ("name", "source", "ee_frame", "point_frames")
_LIMIT_KEYS = ("lower", "upper")


def known_robots() -> tuple[str, ...]:
    """Names of the robot configurations in ``models/robots/*.toml``."""
    return tuple(sorted(path.stem for path in ROBOTS_DIR.glob("*.toml")))


def config_path(name_or_config: str | Path) -> Path:
    known = known_robots()
    if isinstance(name_or_config, str) and name_or_config in known:
        return ROBOTS_DIR / f"{name_or_config}.toml"
    path = Path(name_or_config)
    if path.suffix == ".toml":
        if os.path.isfile(path):  # False, not an error, for a name too long for the file system
            return path
        shipped = MODELS_DIR / Path(*path.parts[1:]) if path.parts[:1] == ("models",) else None
        if shipped is not None and os.path.isfile(shipped):  # "models/robots/ur5.toml" from any folder
            return shipped
        raise RobotNotFound(f"robot config file {path} not found; known robots: {', '.join(known)}")
    raise RobotNotFound(
        f"unknown robot {str(name_or_config)!r}; expected one of {', '.join(known)} or a path to a .toml file"
    )


def read_config(path: Path) -> dict[str, Any]:
    """Read and validate the ``[robot]`` table of a robot TOML file."""
    document = read_toml(path, "robot config file")
    if set(document) != {"robot"}:
        raise ConfigError(f"{path} has top-level keys {sorted(document)}; expected exactly one table [robot]")
    config = document["robot"]
    if not isinstance(config, dict):
        raise ConfigError(f"'robot' in {path} is a {type(config).__name__}; expected a table [robot]")
    for key, value in config.items():
        if key not in _ROBOT_KEYS:
            raise ConfigError(f"unknown key 'robot.{key}' in {path}; valid keys: {', '.join(_ROBOT_KEYS)}")
        _check_type(f"robot.{key}", value, _ROBOT_KEYS[key], path)
    for key in _REQUIRED_KEYS:
        if key not in config:
            raise ConfigError(f"missing key 'robot.{key}' in {path}")
    source_keys = {SOURCE_ERD: "example_robot_data", SOURCE_URDF: "urdf"}
    if config["source"] not in source_keys:
        raise ConfigError(f"robot.source = {config['source']!r} in {path}; expected one of {', '.join(source_keys)}")
    wanted = source_keys[config["source"]]
    for source, key in source_keys.items():
        if (key in config) != (key == wanted):
            raise ConfigError(
                f"robot.source = {config['source']!r} in {path} needs the key 'robot.{wanted}' "
                f"and not 'robot.{key}' (that one goes with source {source!r})"
            )
    limits = config.get("position_limits", {})
    for key, value in limits.items():
        if key not in _LIMIT_KEYS:
            raise ConfigError(
                f"unknown key 'robot.position_limits.{key}' in {path}; valid keys: {', '.join(_LIMIT_KEYS)}"
            )
        _check_type(f"robot.position_limits.{key}", value, "list of numbers", path)
    for key, value in config.get("packages", {}).items():
        _check_type(f"robot.packages.{key}", value, "string", path)
    return config


def _check_type(key: str, value: Any, expected: str, path: Path) -> None:
    def is_number(item: Any) -> bool:
        return isinstance(item, (int, float)) and not isinstance(item, bool)

    checks = {
        "string": lambda: isinstance(value, str),
        "table": lambda: isinstance(value, dict),
        "list of strings": lambda: isinstance(value, list) and all(isinstance(item, str) for item in value),
        "list of numbers": lambda: isinstance(value, list) and all(is_number(item) for item in value),
        "number": lambda: is_number(value),
    }
    if not checks[expected]():
        raise ConfigError(f"{key} = {value!r} in {path}; expected a {expected}")


def erd_urdf(erd_name: str, config_path: Path) -> tuple[Path, tuple[Path, ...]]:
    """URDF path and mesh package dirs of an example-robot-data robot, without loading its meshes."""
    from example_robot_data import getModelPath
    from example_robot_data.robots_loader import ROBOTS

    if erd_name not in ROBOTS:
        raise ConfigError(
            f"robot.example_robot_data = {erd_name!r} in {config_path}; expected one of {', '.join(sorted(ROBOTS))}"
        )
    loader = ROBOTS[erd_name]
    if not loader.urdf_filename or loader.free_flyer:
        raise ConfigError(f"robot.example_robot_data = {erd_name!r} in {config_path} is not a fixed-base URDF robot")
    subpath = Path(loader.path) / loader.urdf_subpath / loader.urdf_filename
    model_path = Path(getModelPath(str(subpath)))
    return (model_path / subpath).resolve(), (model_path.resolve().parent.parent,)


def _python_package_path(value: str, key: str, config_path: Path) -> Path:
    """``python://<package>/<path>`` -> that path inside the installed Python package (which is not imported)."""
    package, _, inner = value[len(PYTHON_SCHEME) :].partition("/")
    try:
        spec = importlib.util.find_spec(package) if package.isidentifier() else None
    except (ImportError, ValueError):
        spec = None
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    if not locations:
        raise DataFileError(
            f"{key} = {value!r} in {config_path}: no installed Python package {package!r} (pip install it)"
        )
    return Path(locations[0]).resolve() / inner


def toml_path(value: str, key: str, config_path: Path) -> Path:
    """A path named in a robot TOML: ``python://``, absolute, or relative to the TOML's folder."""
    if value.startswith(PYTHON_SCHEME):
        return _python_package_path(value, key, config_path)
    return (config_path.parent / Path(value).expanduser()).resolve()


def resolve_urdf(urdf: str, data_dir: Path | None, config_path: Path) -> tuple[Path, Path | None]:
    """Absolute URDF path (``python://``, absolute, else relative to data_dir, then to the TOML's folder) and the
    data folder it was found in (None when not found there)."""
    path = Path(urdf)
    candidates: list[tuple[Path, Path | None]] = []
    if not urdf.startswith(PYTHON_SCHEME) and not path.is_absolute() and data_dir is not None:
        candidates.append((Path(data_dir) / path, Path(data_dir).resolve()))
    candidates.append((toml_path(urdf, "robot.urdf", config_path), None))
    for candidate, folder in candidates:
        if os.path.isfile(candidate):
            return candidate.resolve(), folder
    relative = not urdf.startswith(PYTHON_SCHEME) and not path.is_absolute()
    hint = " (pass --data-dir, the folder that holds it)" if data_dir is None and relative else ""
    tried = ", ".join(str(candidate) for candidate, _ in candidates)
    raise DataFileError(f"URDF {urdf!r} of {config_path} not found; tried {tried}{hint}")


@contextmanager
def silenced_output() -> Iterator[None]:
    """Send the process's stdout and stderr (file descriptors 1 and 2) to /dev/null for the block.

    Pinocchio's URDF parser prints its XML errors there before raising; our one-line error names the file.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in (1, 2)]
    try:
        with open(os.devnull, "w") as null:
            for fd in (1, 2):
                os.dup2(null.fileno(), fd)
        yield
    finally:
        for fd, copy in zip((1, 2), saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
