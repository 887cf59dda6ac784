"""The methods and variants of an evaluation: column names, named weight sets and loop overrides."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields

from casadi_hri.exceptions import ConfigError
from casadi_hri.planner.task import PlannerSettings
from casadi_hri.studies.weight_sets import CALIBRATED, PAPER, WeightSet, load_weight_set

NMPC, FULL_HORIZON, NOMINAL = "NMPC", "Full-horizon", "Nominal"
METHODS: tuple[str, ...] = (NMPC, FULL_HORIZON, NOMINAL)
PAPER_WEIGHTS = PAPER  # the label of the paper's weight set
DEFAULT_WEIGHT_SETS: tuple[str, ...] = (PAPER, CALIBRATED)
CALIBRATED_NOMINAL = "calibrated, nominal warm start"  # the calibrated weights, each window warm-started nominally
PLANNERS: tuple[str, ...] = (NMPC, FULL_HORIZON)
LOOP_FIELDS: tuple[str, ...] = tuple(item.name for item in fields(PlannerSettings))


def weighted(method: str, label: str) -> str:
    """The column name of a planner run in a named variant, e.g. "NMPC (calibrated)"."""
    return f"{method} ({label})"


@dataclass(frozen=True)
class Variant:
    """A named way to run the planners on a scene: weight overrides and loop-setting overrides.

    Attributes:
        label: Name in the columns, e.g. "calibrated" gives "NMPC (calibrated)".
        weights: Weight overrides by term name ({}: the scenario's weights).
        loop: Overrides of :class:`~casadi_hri.planner.task.PlannerSettings` fields for the NMPC, e.g.
            {"warm_start": "nominal"}.
        full_horizon: Label of the variant whose Full-horizon the NMPC is compared with; None: this variant runs
            its own Full-horizon. A variant that only changes the loop names another one: the Full-horizon is one
            NLP, which the loop settings do not change.

    Raises:
        ConfigError: If ``loop`` names a field that :class:`~casadi_hri.planner.task.PlannerSettings` does not have.
    """

    label: str
    weights: Mapping[str, float]
    loop: Mapping[str, object] = field(default_factory=dict)
    full_horizon: str | None = None

    def __post_init__(self) -> None:
        unknown = sorted(set(self.loop) - set(LOOP_FIELDS))
        if unknown:
            raise ConfigError(
                f"variant {self.label!r}: unknown loop settings {unknown}; expected names in {LOOP_FIELDS}"
            )

    @property
    def baseline(self) -> str:
        """The Full-horizon column this variant's NMPC is compared with."""
        return weighted(FULL_HORIZON, self.full_horizon or self.label)


def paper_variants(weight_sets: Mapping[str, Mapping[str, float]]) -> tuple[Variant, ...]:
    """The variants of the paper and UOLA dev tables: one per weight set, in order, and after the calibrated set the
    calibrated weights with the nominal warm start (compared with the calibrated Full-horizon).

    Args:
        weight_sets: Weights by set name (e.g. ``{"paper": ..., "calibrated": ...}``).
    """
    variants = []
    for name, weights in weight_sets.items():
        variants.append(Variant(name, dict(weights)))
        if name == CALIBRATED:
            variants.append(Variant(CALIBRATED_NOMINAL, dict(weights), {"warm_start": "nominal"}, full_horizon=name))
    return tuple(variants)


def load_weight_sets(names: Sequence[str]) -> tuple[WeightSet, ...]:
    """The stored weight sets of these names (:func:`casadi_hri.studies.weight_sets.load_weight_set`).

    Raises:
        ConfigError: If a name repeats or a set is not stored.
    """
    if len(set(names)) < len(names) or not names:
        raise ConfigError(f"weight sets {list(names)}; expected one or more distinct names")
    return tuple(load_weight_set(name) for name in names)


def variant_columns(variants: Sequence[Variant]) -> tuple[str, ...]:
    """The columns of the variants: every NMPC, then every Full-horizon that runs, then the Nominal."""
    nmpc = [weighted(NMPC, variant.label) for variant in variants]
    full = [weighted(FULL_HORIZON, variant.label) for variant in variants if variant.full_horizon is None]
    return (*nmpc, *full, NOMINAL)


PAPER_METHODS: tuple[str, ...] = variant_columns(paper_variants(dict.fromkeys(DEFAULT_WEIGHT_SETS, {})))


def check_variants(variants: Sequence[Variant]) -> None:
    """Check that the labels are unique and that every compared full-horizon is run by a variant.

    Raises:
        ConfigError: If not.
    """
    labels = [variant.label for variant in variants]
    if len(set(labels)) < len(labels):
        raise ConfigError(f"variant labels {labels}; expected unique labels")
    running = [variant.label for variant in variants if variant.full_horizon is None]
    for variant in variants:
        if variant.full_horizon is not None and variant.full_horizon not in running:
            raise ConfigError(
                f"variant {variant.label!r} is compared with the full-horizon of {variant.full_horizon!r}; expected "
                f"one of the variants that run it: {running}"
            )
