"""Named weight sets stored in ``models/weights/<name>.toml``: the paper's, the calibrated and the tuned weights.

A weight set is fitted by its own command (``casadi-hri calibrate``, ``casadi-hri tune``) on training data and
stored with the command that made it; ``casadi-hri eval`` only reads stored sets, so an evaluation never fits on
what it scores. File format::

    [weight_set]
    name = "tuned"
    command = "casadi-hri tune ..."
    data_dir = "/work/shared/data"
    description = "..."

    [weights]
    distance = 1.5
    ...
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from casadi_hri.core.costs import TERM_NAMES
from casadi_hri.core.robot_files import MODELS_DIR
from casadi_hri.exceptions import ConfigError
from casadi_hri.storage import atomic_write, read_toml

WEIGHTS_DIR = MODELS_DIR / "weights"
PAPER, CALIBRATED, TUNED = "paper", "calibrated", "tuned"
_META_KEYS = ("name", "command", "data_dir", "description")


@dataclass(frozen=True)
class WeightSet:
    """A named set of the six cost weights and where it comes from.

    Attributes:
        name: The set's name (the file stem).
        weights: Weight by term name, every term of :data:`casadi_hri.core.costs.TERM_NAMES`, finite and >= 0.
        command: The command that made it.
        data_dir: The data folder that command was given ("" when it read none).
        description: One line for people.
        extra: Other tables of the file (e.g. the tuning's objectives), as read.
    """

    name: str
    weights: dict[str, float]
    command: str
    data_dir: str = ""
    description: str = ""
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_weights(self.weights, f"weight set {self.name!r}")


def check_weights(weights: Mapping[str, float], where: str) -> None:
    """Check that ``weights`` names exactly the cost terms, each finite and >= 0.

    Raises:
        ConfigError: Otherwise, naming the bad entries.
    """
    missing, unknown = sorted(set(TERM_NAMES) - set(weights)), sorted(set(weights) - set(TERM_NAMES))
    if missing or unknown:
        raise ConfigError(f"{where}: missing terms {missing}, unknown terms {unknown}; expected {list(TERM_NAMES)}")
    bad = {
        k: v
        for k, v in weights.items()
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0
    }
    if bad:
        raise ConfigError(f"{where}: weights {bad}; expected finite numbers >= 0")


def known_weight_sets(folder: Path = WEIGHTS_DIR) -> tuple[str, ...]:
    """The names of the stored weight sets."""
    return tuple(sorted(p.stem for p in Path(folder).glob("*.toml")))


def load_weight_set(name: str, folder: Path = WEIGHTS_DIR) -> WeightSet:
    """Read the weight set ``<folder>/<name>.toml``.

    Raises:
        ConfigError: Unknown name (the message lists the stored ones and the command that makes the set),
            malformed TOML, or bad weights.
    """
    path = Path(folder) / f"{name}.toml"
    if not path.is_file():
        hint = {CALIBRATED: " (made by casadi-hri calibrate)", TUNED: " (made by casadi-hri tune)"}.get(name, "")
        raise ConfigError(f"unknown weight set {name!r}{hint}; stored in {folder}: {list(known_weight_sets(folder))}")
    data = read_toml(path, "weight set")
    meta, weights = data.get("weight_set", {}), data.get("weights")
    if not isinstance(meta, dict) or not isinstance(weights, dict) or "command" not in meta:
        raise ConfigError(f"{path}: expected a [weight_set] table with a command and a [weights] table")
    extra = {key: value for key, value in data.items() if key not in ("weight_set", "weights")}
    return WeightSet(
        name=name,
        weights={term: weights.get(term) for term in weights},
        command=str(meta["command"]),
        data_dir=str(meta.get("data_dir", "")),
        description=str(meta.get("description", "")),
        extra=extra,
    )


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(item) for item in value) + "]"
    raise ConfigError(f"cannot write {value!r} to TOML; expected a number, string, bool or list")


def write_weight_set(weight_set: WeightSet, folder: Path = WEIGHTS_DIR) -> Path:
    """Write the set to ``<folder>/<name>.toml`` atomically; ``extra`` tables of scalars and lists are written too.

    Returns:
        The path written.
    """
    lines = ["[weight_set]"]
    meta = {
        "name": weight_set.name,
        "command": weight_set.command,
        "data_dir": weight_set.data_dir,
        "description": weight_set.description,
    }
    lines += [f"{key} = {_toml_value(meta[key])}" for key in _META_KEYS]
    lines += ["", "[weights]", *[f"{term} = {_toml_value(float(weight_set.weights[term]))}" for term in TERM_NAMES]]
    for table, values in weight_set.extra.items():
        lines += ["", f"[{table}]", *[f"{key} = {_toml_value(value)}" for key, value in values.items()]]
    path = Path(folder) / f"{weight_set.name}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)  # the study's output folder
    atomic_write(path, "\n".join(lines) + "\n")
    return path
