"""The human body model as data: named tracked points with sphere radii, plus the segments of a sphere body model.

The planner needs to know which points a forecast holds (their names and order) and how big the person is around
them; nothing in the core assumes a particular skeleton. Two presets:

- :data:`UOLA_SKELETON`: the 11-joint skeleton of the UOLA recordings and the paper (``../shared/data/README.md``),
  with the sphere body model of ``../shared/PROTOCOL.md`` (170 spheres on 10 segments).
- :data:`ARM4`: the right arm only (shoulder, elbow, wrist, palm), as an arm tracker delivers it; no head.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from casadi_hri.arguments import integer, numbers, real, show
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.regions import BODY_REGIONS, DEFAULT_REGION
from casadi_hri.limits import check_at_most


@dataclass(frozen=True)
class HumanModel:
    """Named points of a person, in forecast order, and their sphere body model.

    Attributes:
        name: a label for messages and results.
        points: the tracked point names, in the order of a forecast's second axis (J points).
        radii: sphere radius around each point [m], (J,).
        segments: the sphere body model, ``(from, to, n_spheres, radius [m])`` per segment; the centres sit at
            ``from + i (to - from) / n`` for ``i = 0..n-1``. Empty: one sphere per point, with ``radii``.
        head: the point the visibility term and the gaze metrics use as the head, or None.
        regions: the ISO/TS 15066 Annex A body region (a key of :data:`~casadi_hri.human.regions.BODY_REGIONS`) of
            each segment, or of each point for a model without segments; it sets the part's permitted contact
            speed in the monitor. Empty: every part counts as :data:`~casadi_hri.human.regions.DEFAULT_REGION`
            (the face: no contact permitted).
    """

    name: str
    points: tuple[str, ...]
    radii: tuple[float, ...]
    segments: tuple[tuple[str, str, int, float], ...] = ()
    head: str | None = None
    regions: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ConfigError(f"human model name = {show(self.name)}; expected a string")
        what = f"human model {self.name!r}"
        points = _names(self.points, f"{what}: points")
        check_at_most(len(points), "MAX_HUMAN_POINTS", f"the points of {what}")
        object.__setattr__(self, "points", points)
        if len(set(self.points)) != len(self.points):
            raise ConfigError(f"{what} has duplicate points: {list(self.points)}; expected unique names")
        radii = numbers(self.radii, f"{what}: radii [m]", (None,))
        if radii.size != len(self.points):
            raise ConfigError(f"{what} has {len(self.points)} points but {radii.size} radii")
        if np.any(radii < 0):
            raise ConfigError(f"{what}: radii = {radii.tolist()}; expected radii >= 0 m")
        object.__setattr__(self, "radii", tuple(radii.tolist()))
        if isinstance(self.segments, str) or not isinstance(self.segments, Sequence):
            raise ConfigError(f"{what}: segments = {show(self.segments)}; expected a sequence of (from, to, n, radius)")
        segments = tuple(self._segment(segment) for segment in self.segments)
        check_at_most(sum(n for _, _, n, _ in segments), "MAX_HUMAN_SPHERES", f"the spheres of {what}'s segments")
        object.__setattr__(self, "segments", segments)
        if self.head is not None:
            self.index(self.head)
        self._check_regions()

    def _check_regions(self) -> None:
        object.__setattr__(self, "regions", tuple(self.regions))
        parts = len(self.segments) or len(self.points)
        if self.regions and len(self.regions) != parts:
            what = "segments" if self.segments else "points"
            raise ConfigError(
                f"human model {self.name!r} has {parts} {what} but {len(self.regions)} regions; expected one per "
                f"{what[:-1]} (or none)"
            )
        unknown = [r for r in self.regions if r not in BODY_REGIONS]
        if unknown:
            raise ConfigError(
                f"human model {self.name!r}: unknown body region(s) {unknown}; expected one of {sorted(BODY_REGIONS)}"
            )

    def _segment(self, segment: object) -> tuple[str, str, int, float]:
        """One segment checked: (from, to) points of the model, n >= 1 spheres, a radius >= 0 [m]."""
        what = f"human model {self.name!r}: segment {show(segment)}"
        if isinstance(segment, str) or not isinstance(segment, Sequence) or len(segment) != 4:
            raise ConfigError(f"{what}; expected (from, to, n, radius)")
        start, end, n, radius = segment
        self.index(start)
        self.index(end)
        return start, end, integer(n, f"{what}: n", 1), real(radius, f"{what}: radius [m]", minimum=0.0)

    @property
    def size(self) -> int:
        """Number of tracked points J."""
        return len(self.points)

    def index(self, name: str) -> int:
        """Position of point ``name`` in a forecast; ConfigError lists the model's points otherwise."""
        if not isinstance(name, str) or name not in self.points:
            raise ConfigError(f"human model {self.name!r} has no point {name!r}; its points: {list(self.points)}")
        return self.points.index(name)

    def rows(self, names: Sequence[str]) -> list[int]:
        """Positions of several points in a forecast."""
        return [self.index(name) for name in names]

    def sphere_radii(self) -> np.ndarray:
        """Radii of the body-model spheres [m], (S,) (a new array)."""
        return self._sphere_layout[3].copy()

    @cached_property
    def _sphere_layout(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per sphere (S,): the start and end point rows of its segment, its fraction i / n along it and its radius
        (made once: :meth:`spheres` runs at the control rate)."""
        if not self.segments:
            rows = np.arange(self.size)
            return rows, rows, np.zeros(self.size), np.asarray(self.radii, dtype=float)
        starts = np.concatenate([np.full(n, self.index(a)) for a, _, n, _ in self.segments])
        ends = np.concatenate([np.full(n, self.index(b)) for _, b, n, _ in self.segments])
        fractions = np.concatenate([np.arange(n) / n for _, _, n, _ in self.segments])
        radii = np.concatenate([np.full(n, radius) for _, _, n, radius in self.segments])
        return starts, ends, fractions, radii

    def body_spheres(self, joints: Sequence[str]) -> tuple[tuple[int, int, float, float], ...]:
        """The sphere body model as ``ProblemSpec.body_spheres`` rows on the predicted points ``joints`` (names):
        (start, end, fraction, radius [m]) per sphere; ConfigError if a segment's point is not among them."""
        starts, ends, fractions, radii = self._sphere_layout
        index = {name: i for i, name in enumerate(joints)}
        missing = sorted({self.points[k] for k in (*starts, *ends)} - set(index))
        if missing:
            raise ConfigError(f"human model {self.name!r}: the body spheres need the point(s) {missing} predicted")
        rows = zip(starts, ends, fractions, radii, strict=True)
        return tuple((index[self.points[a]], index[self.points[b]], float(f), float(r)) for a, b, f, r in rows)

    def parts(self) -> tuple[str, ...]:
        """The body part of each sphere, (S,): ``"from-to"`` of its segment, or its point's name."""
        if not self.segments:
            return self.points
        return tuple(f"{a}-{b}" for a, b, n, _ in self.segments for _ in range(n))

    def sphere_regions(self) -> tuple[str, ...]:
        """The Annex A body region of each sphere, (S,) (see ``regions``)."""
        regions = self.regions or (DEFAULT_REGION,) * (len(self.segments) or len(self.points))
        if not self.segments:
            return regions
        return tuple(region for (_, _, n, _), region in zip(self.segments, regions, strict=True) for _ in range(n))

    def spheres(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sphere body model of poses ``points`` (..., J, 3) [m]: centres (..., S, 3) [m] and radii (S,) [m]."""
        points = np.asarray(points, dtype=float)
        if points.ndim < 2 or points.shape[-2:] != (self.size, 3):
            raise ConfigError(
                f"human model {self.name!r} expects points of shape (..., {self.size}, 3), got {points.shape}"
            )
        if not self.segments:
            return points, self.sphere_radii()
        starts, ends, fractions, radii = self._sphere_layout
        start, end = points[..., starts, :], points[..., ends, :]
        return start + fractions[:, None] * (end - start), radii.copy()


def _names(value: object, what: str) -> tuple[str, ...]:
    """``value`` as a tuple of non-empty strings (a string itself is no sequence of names here), or ConfigError."""
    if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray):
        raise ConfigError(f"{what} = {show(value)}; expected a sequence of point names")
    names = tuple(value)
    if not names or not all(isinstance(name, str) and name for name in names):
        raise ConfigError(f"{what} = {show(value)}; expected at least one point, each a non-empty string")
    return names


_LIMB_RADIUS = 0.10  # [m] PROTOCOL.md: every human sphere ...
_TORSO_RADIUS = 0.20  # [m] ... except on neck-torso

UOLA_SKELETON = HumanModel(
    name="uola11",
    points=(
        "right_shoulder",
        "right_elbow",
        "right_wrist",
        "right_palm",
        "neck",
        "head",
        "torso",
        "left_shoulder",
        "left_elbow",
        "left_wrist",
        "left_palm",
    ),
    radii=(0.10, 0.10, 0.10, 0.10, 0.10, 0.10, 0.20, 0.10, 0.10, 0.10, 0.10),
    segments=(
        ("right_shoulder", "right_elbow", 20, _LIMB_RADIUS),
        ("right_elbow", "right_wrist", 20, _LIMB_RADIUS),
        ("right_wrist", "right_palm", 10, _LIMB_RADIUS),
        ("right_shoulder", "neck", 20, _LIMB_RADIUS),
        ("neck", "head", 10, _LIMB_RADIUS),
        ("neck", "torso", 20, _TORSO_RADIUS),
        ("neck", "left_shoulder", 20, _LIMB_RADIUS),
        ("left_shoulder", "left_elbow", 20, _LIMB_RADIUS),
        ("left_elbow", "left_wrist", 20, _LIMB_RADIUS),
        ("left_wrist", "left_palm", 10, _LIMB_RADIUS),
    ),
    head="head",
    # Annex A regions of the segments; neck-head counts as the head, shoulder-neck as the back and shoulders.
    regions=(
        "upper_arm_elbow",
        "lower_arm_wrist",
        "hand_finger",
        "back_shoulders",
        "skull_forehead",
        "chest",
        "back_shoulders",
        "upper_arm_elbow",
        "lower_arm_wrist",
        "hand_finger",
    ),
)

ARM4 = HumanModel(
    name="arm4",
    points=("right_shoulder", "right_elbow", "right_wrist", "right_palm"),
    radii=(0.10, 0.10, 0.10, 0.10),
    segments=(
        ("right_shoulder", "right_elbow", 20, _LIMB_RADIUS),
        ("right_elbow", "right_wrist", 20, _LIMB_RADIUS),
        ("right_wrist", "right_palm", 10, _LIMB_RADIUS),
    ),
    regions=("upper_arm_elbow", "lower_arm_wrist", "hand_finger"),
)

PRESETS: dict[str, HumanModel] = {m.name: m for m in (UOLA_SKELETON, ARM4)}
