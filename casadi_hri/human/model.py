"""The human body model as data: named tracked points with sphere radii, plus the segments of a sphere body model.

The planner needs to know which points a forecast holds (their names and order) and how big the person is around
them; nothing in the core assumes a particular skeleton. Two presets:

- :data:`UOLA_SKELETON`: the 11-joint skeleton of the UOLA recordings and the paper (``../shared/data/README.md``),
  with the sphere body model of ``../shared/PROTOCOL.md`` (170 spheres on 10 segments).
- :data:`ARM4`: the right arm only (shoulder, elbow, wrist, palm), as an arm tracker delivers it; no head.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from casadi_hri.exceptions import ConfigError
from casadi_hri.human.regions import BODY_REGIONS, DEFAULT_REGION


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
        object.__setattr__(self, "points", tuple(self.points))
        object.__setattr__(self, "radii", tuple(float(r) for r in self.radii))
        object.__setattr__(self, "segments", tuple(tuple(s) for s in self.segments))
        if not self.points:
            raise ConfigError(f"human model {self.name!r} has no points")
        if len(set(self.points)) != len(self.points):
            raise ConfigError(f"human model {self.name!r} has duplicate points: {list(self.points)}")
        if len(self.radii) != len(self.points):
            raise ConfigError(f"human model {self.name!r} has {len(self.points)} points but {len(self.radii)} radii")
        if not all(math.isfinite(r) and r >= 0 for r in self.radii):
            raise ConfigError(f"human model {self.name!r}: radii must be finite and >= 0 m, got {list(self.radii)}")
        for segment in self.segments:
            if len(segment) != 4:
                raise ConfigError(f"human model {self.name!r}: a segment is (from, to, n, radius), got {segment!r}")
            start, end, n, radius = segment
            self.index(start)
            self.index(end)
            if not isinstance(n, int) or n < 1 or not (math.isfinite(radius) and radius >= 0):
                raise ConfigError(f"human model {self.name!r}: segment {segment!r} needs n >= 1 and a radius >= 0")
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

    @property
    def size(self) -> int:
        """Number of tracked points J."""
        return len(self.points)

    def index(self, name: str) -> int:
        """Position of point ``name`` in a forecast; ConfigError lists the model's points otherwise."""
        if name not in self.points:
            raise ConfigError(f"human model {self.name!r} has no point {name!r}; its points: {list(self.points)}")
        return self.points.index(name)

    def rows(self, names: Sequence[str]) -> list[int]:
        """Positions of several points in a forecast."""
        return [self.index(name) for name in names]

    def sphere_radii(self) -> np.ndarray:
        """Radii of the body-model spheres [m], (S,)."""
        if not self.segments:
            return np.asarray(self.radii)
        return np.concatenate([np.full(n, radius) for _, _, n, radius in self.segments])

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
        centres = []
        for start_name, end_name, n, _ in self.segments:
            start, end = points[..., self.index(start_name), :], points[..., self.index(end_name), :]
            fractions = (np.arange(n) / n)[:, None]
            centres.append(start[..., None, :] + fractions * (end - start)[..., None, :])
        return np.concatenate(centres, axis=-2), self.sphere_radii()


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
