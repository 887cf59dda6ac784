"""The structure of the NLP (:class:`ProblemSpec`): everything that changes the generated code, validated."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from casadi_hri.arguments import show
from casadi_hri.core.costs import TERM_NAMES, TERMS
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import UOLA_SKELETON
from casadi_hri.limits import MAX_COORDINATE, check_at_least, check_at_most

HEAD_JOINT = "head"
DISTANCE_EPS_RANGE = (1e-6, 1e6)  # [-] below, the distance term's Hessian (~1/eps^3) overflows at a human mean
GOAL_DELTA_RANGE = (1e-4, MAX_COORDINATE)  # [m] below, the goal term's r^2/delta^2 overflows within the workspace


def _is_number(value: object) -> bool:
    """A real number (bool excluded) that is finite."""
    return (
        isinstance(value, int | float | np.integer | np.floating)
        and not isinstance(value, bool | np.bool_)
        and (math.isfinite(value))
    )


def _is_count(value: object) -> bool:
    """An integer >= 1 (bool excluded)."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool) and value >= 1


def _names(name: str, values: object, distinct: bool = True) -> tuple[str, ...]:
    """``values`` as a tuple of non-empty strings (``distinct``: without repeats), or ConfigError naming the argument
    ``name``."""
    if isinstance(values, str) or not isinstance(values, tuple | list):
        raise ConfigError(f"ProblemSpec.{name} must be a list of names, got {values!r}")
    if not values or not all(isinstance(v, str) and v for v in values):
        raise ConfigError(f"ProblemSpec.{name} must be a non-empty list of non-empty names, got {list(values)}")
    if distinct and len(set(values)) != len(values):
        raise ConfigError(f"{name} has duplicates: {list(values)}")
    return tuple(values)


def _in_range(name: str, value: object, bounds: tuple[float, float], unit: str) -> float:
    """``value`` as a float when it is a finite number within ``bounds``, or ConfigError naming ``name``."""
    if not (_is_number(value) and bounds[0] <= value <= bounds[1]):
        expected = f"a number in [{bounds[0]:g}, {bounds[1]:g}] {unit}".rstrip()
        raise ConfigError(f"ProblemSpec.{name} must be {expected}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ProblemSpec:
    """The structure of the NLP: everything that changes the generated code.

    Attributes:
        horizon: number of intervals N of the window (N+1 knots).
        dt: knot spacing [s].
        human_joints: names of the predicted human points, in parameter order (a subset of the human model's); with
            several ``people``, each person's points one after the other.
        head: the human point the visibility term uses as the head (among ``human_joints``, of the first person),
            or None.
        n_goals: size of the legibility goal set (the true goal included).
        terms: the cost terms present, registered names (:data:`casadi_hri.core.costs.TERMS`; by default the
            built-in ``TERM_NAMES``); weights are still parameters.
        z_floor: lower bound [m] on the z of every distance point at knots 1..N, or None for no Cartesian bound.
        distance_eps: regulariser of the distance term [-], in :data:`DISTANCE_EPS_RANGE`.
        goal_delta: pseudo-Huber width of the goal term [m], in :data:`GOAL_DELTA_RANGE`.
        separation: add the chance-constrained separation (:mod:`casadi_hri.core.separation`) of every body capsule
            from every predicted human point at knots 1..N, soft with one L1-penalised slack per stage: stage k holds
            the row of knot k+1, written through x_k + dt u_k (the dynamics are linear), so that each row involves
            one stage's variables only, as fatrop's stage structure needs, and knot N is covered although its stage
            has no slack. Knot 0 is the measured state, which no decision changes. Its numbers (d_min, kappa,
            penalty) are the ``separation`` parameter, the covariances ``human_covs``, the human model's point radii
            ``human_radii``; the window solver writes the screened spheres, ``separation_spheres``.
        separation_spheres: K, the predicted spheres per knot in the separation row: the nearest to the initial
            guess, every plan checked against all of them (screening, :mod:`casadi_hri.core.separation`); K >= the
            number of human points keeps them all. Default 5 of 11.
        ssm: add the ISO/TS 15066 speed-and-separation rule of the monitor (:mod:`casadi_hri.core.ssm`) to the
            separation rows: at knots k and k+1 of every stage, the approach speed toward each screened sphere keeps
            the predicted separation at least the protective separation distance; implies ``separation`` (its slack,
            floor and screening, which then covers knots 0..N too). Its numbers are the ``ssm``, ``ssm_stop`` and
            ``human_permitted`` parameters (the planner fills them from its MonitorSettings).
        body_spheres: the candidate spheres the separation rows are screened from, as ``(start, end, fraction,
            radius [m])`` on the segment between ``human_joints[start]`` and ``human_joints[end]`` (the mean,
            covariance and velocity interpolated at ``fraction``, the permitted speed the lower of the two points'),
            e.g. :meth:`~casadi_hri.human.model.HumanModel.body_spheres` (PROTOCOL.md's 170 spheres of the UOLA
            skeleton: the body contact is scored on). Empty (default): the predicted points, with ``human_radii``.
            The rows keep ``separation_spheres`` per knot either way.
        acceleration_limits: add the acceleration rows |u_k - u_{k-1}| <= a_max dt (k = 1..N-1) and
            |u_0 - v_0| <= a_max dt against the measured joint velocity v_0, a_max the robot's
            ``acceleration_limit`` (row bounds, not code: one compiled solver serves any limits). The state is then
            x_k = [q_k; v_k] with v_{k+1} = u_k (:class:`~casadi_hri.core.layout.DecisionLayout`), so that every
            row is stage-local for fatrop. The rows bound the mean acceleration over each knot interval; the
            executor ramps each knot's velocity change at the control rate (:mod:`casadi_hri.safety.governor`).
            Default off: without it, the problem and its structure key are unchanged.
        people: the number of points of each person the problem is built for, in ``human_joints`` order (their
            sum is its length; each person's names distinct); empty (default): one person, all of ``human_joints``.
            The first person is the designated one: the one the task is for, whose head the visibility term
            watches. The distance term sums over every present person (a person's points weighed by the
            ``people_present`` parameter, 1 or 0: an absent person is masked, with no recompilation); the
            separation rows screen the K nearest spheres across everyone, so that their count does not grow with
            the number of people (``body_spheres`` index the whole list). Legibility involves no person.
            Without several, the problem and its structure key are unchanged.

    Raises:
        ConfigError: an argument of the wrong type or out of its range (the message names it, its value and what is
            expected).
    """

    horizon: int = 5
    dt: float = 0.25
    human_joints: tuple[str, ...] = UOLA_SKELETON.points
    n_goals: int = 3
    terms: tuple[str, ...] = TERM_NAMES
    z_floor: float | None = 0.0
    distance_eps: float = 1e-2
    goal_delta: float = 0.05
    head: str | None = HEAD_JOINT
    separation: bool = False
    separation_spheres: int = field(default=5, repr=False)  # out of repr(spec): in the key with the separation only
    ssm: bool = field(default=False, repr=False)  # out of repr(spec): in the key when on only (Problem.structure_key)
    acceleration_limits: bool = field(default=False, repr=False)  # out of repr(spec): in the key when on only
    body_spheres: tuple[tuple[int, int, float, float], ...] = field(default=(), repr=False)  # in the key if separation
    people: tuple[int, ...] = field(default=(), repr=False)  # out of repr(spec): in the key when several only

    def __post_init__(self) -> None:
        object.__setattr__(self, "terms", _names("terms", self.terms))
        object.__setattr__(self, "human_joints", _names("human_joints", self.human_joints, distinct=False))
        object.__setattr__(self, "people", _people(self.people, self.human_joints))
        if not _is_count(self.horizon):
            raise ConfigError(f"horizon must be an integer >= 1, got {self.horizon!r}")
        check_at_most(self.horizon, "MAX_HORIZON", "horizon")
        if not (_is_number(self.dt) and self.dt > 0):
            raise ConfigError(f"dt must be a positive number of seconds, got {self.dt!r}")
        check_at_least(self.dt, "MIN_DT", "dt [s]")
        check_at_most(self.dt, "MAX_DT", "dt [s]")
        if not _is_count(self.separation_spheres):
            raise ConfigError(f"separation_spheres must be an integer >= 1, got {self.separation_spheres!r}")
        if not _is_count(self.n_goals):
            raise ConfigError(f"n_goals must be an integer >= 1, got {self.n_goals!r}")
        check_at_most(self.n_goals, "MAX_GOALS", "n_goals (the goal set: the true goal and task.other_goals)")
        unknown = [t for t in self.terms if t not in TERMS]
        if unknown:
            raise ConfigError(f"unknown cost term(s) {unknown}; allowed: {list(TERMS)}")
        if not isinstance(self.separation, bool):
            raise ConfigError(f"ProblemSpec.separation must be True or False, got {self.separation!r}")
        if not isinstance(self.ssm, bool):
            raise ConfigError(f"ProblemSpec.ssm must be True or False, got {self.ssm!r}")
        if self.ssm:  # the rule's rows are the separation rows, with their slack and screening
            object.__setattr__(self, "separation", True)
        if not isinstance(self.acceleration_limits, bool):
            raise ConfigError(
                f"ProblemSpec.acceleration_limits must be True or False, got {self.acceleration_limits!r}"
            )
        object.__setattr__(self, "body_spheres", _body_spheres(self.body_spheres, len(self.human_joints)))
        if self.head is not None and not isinstance(self.head, str):
            raise ConfigError(f"ProblemSpec.head must be a point name or None, got {self.head!r}")
        designated = self.human_joints[: self.person_slices[0].stop]
        if "visibility" in self.terms and (self.head is None or self.head not in designated):
            raise ConfigError(
                f"the visibility term needs its head point ({self.head!r}) among the first person's human_joints "
                f"{list(designated)}; name the head or drop 'visibility' from terms"
            )
        if self.z_floor is not None:  # 0 and 0.0 must give the same structure key (it hashes repr(spec))
            object.__setattr__(
                self, "z_floor", _in_range("z_floor", self.z_floor, (-MAX_COORDINATE, MAX_COORDINATE), "[m] or None")
            )
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "distance_eps", _in_range("distance_eps", self.distance_eps, DISTANCE_EPS_RANGE, ""))
        object.__setattr__(self, "goal_delta", _in_range("goal_delta", self.goal_delta, GOAL_DELTA_RANGE, "[m]"))

    @property
    def knots(self) -> int:
        """Number of knots N+1."""
        return self.horizon + 1

    @property
    def n_people(self) -> int:
        """The number of people the problem is built for."""
        return max(len(self.people), 1)

    @property
    def person_slices(self) -> tuple[slice, ...]:
        """Each person's points within ``human_joints``."""
        counts = self.people or (len(self.human_joints),)
        starts = np.cumsum((0, *counts[:-1])).tolist()
        return tuple(slice(start, start + n) for start, n in zip(starts, counts, strict=True))

    def weights_vector(self, weights: Mapping[str, float]) -> np.ndarray:
        """Weights by name -> the packed vector in ``terms`` order; missing names are 0.

        Raises:
            ConfigError: ``weights`` is not a mapping, names a term not in ``terms``, or holds a value that is not a
                number in [0, MAX_WEIGHT] (casadi_hri/limits.py).
        """
        if not isinstance(weights, Mapping):
            raise ConfigError(f"weights must be a mapping of term name to number, got {weights!r}")
        unknown = [name for name in weights if name not in self.terms]
        if unknown:
            raise ConfigError(f"unknown weight name(s) {unknown}; allowed: {list(self.terms)}")
        bad = {name: value for name, value in weights.items() if not (_is_number(value) and value >= 0)}
        if bad:
            raise ConfigError(f"weights must be finite and >= 0, got {bad}")
        for name, value in weights.items():
            check_at_most(value, "MAX_WEIGHT", f"weight {name!r}")
        return np.array([float(weights.get(name, 0.0)) for name in self.terms])


def _people(value: object, joints: tuple[str, ...]) -> tuple[int, ...]:
    """``ProblemSpec.people`` checked: counts >= 1 summing to the human_joints, each person's names distinct; one
    person is stored as () (the default's structure key)."""
    counts = tuple(value) if isinstance(value, tuple | list) else None
    if counts is None or not all(_is_count(n) for n in counts) or (counts and sum(counts) != len(joints)):
        raise ConfigError(
            f"ProblemSpec.people = {show(value)}; expected the number of points of each person (integers >= 1) "
            f"summing to the {len(joints)} human_joints, or () for one person"
        )
    check_at_most(len(counts), "MAX_PEOPLE", "ProblemSpec.people (the people the problem is built for)")
    start = 0
    for person, n in enumerate(counts or (len(joints),)):
        names = joints[start : start + n]
        if len(set(names)) != n:
            raise ConfigError(f"human_joints of person {person} have duplicates: {list(names)}")
        start += n
    return tuple(int(n) for n in counts) if len(counts) > 1 else ()


def _body_spheres(value: object, n_points: int) -> tuple[tuple[int, int, float, float], ...]:
    """``ProblemSpec.body_spheres`` checked: (start, end, fraction, radius) rows on the predicted points."""
    try:
        spheres = tuple((a, b, float(f), float(r)) for a, b, f, r in value)
    except (TypeError, ValueError):
        spheres = None
    if spheres is not None:
        check_at_most(len(spheres), "MAX_BODY_SPHERES", "body_spheres")

    def fits(a: object, b: object, f: float, r: float) -> bool:
        indices = all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n_points for i in (a, b))
        return indices and 0.0 <= f <= 1.0 and math.isfinite(r) and r >= 0.0

    if spheres is None or not all(fits(*row) for row in spheres):
        raise ConfigError(
            f"ProblemSpec.body_spheres = {show(value)}; expected (start, end, fraction, radius [m]) rows: start and "
            f"end integer indices among the {n_points} human_joints, 0 <= fraction <= 1, radius >= 0"
        )
    return spheres
