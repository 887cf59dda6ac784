"""The multiple-shooting NLP of one planning window.

Over 400 lines because the spec, the parameter and decision layouts and the stage functions built from them are
one contract (DESIGN.md, "parameter layout") that the solvers, the generated code and the planner all read.

State x[k] are joint positions [rad], controls u[k] joint velocities [rad/s], x[k+1] = x[k] + dt u[k], k = 0..N-1.
The decision vector is ordered by stage, x0, u0, x1, u1, ..., xN (the order structure-exploiting solvers need).

Everything that changes between windows or scenarios (weights, goal pose, goal set, object, nominal EE path, human
means and precisions, head sigma, legibility start) is a *parameter*, described by a named
:class:`ParameterLayout`. One :class:`Problem` therefore serves every scenario with the same :class:`ProblemSpec` and
robot, and it is built once: the per-stage cost and constraints are one ``casadi.Function`` mapped over the horizon,
so that generated C code does not grow with N.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casadi_hri.core.costs import (
    TERM_NAMES,
    distance_cost,
    goal_cost,
    legibility_cost,
    nominal_cost,
    smoothness_cost,
    visibility_cost,
)
from casadi_hri.core.kinematics import forward_kinematics
from casadi_hri.core.plan_filter import plan_filter_function
from casadi_hri.core.robot import Robot
from casadi_hri.core.separation import SEPARATION_VERSION, SLACK_UNIT, screen_values, separation_constraints
from casadi_hri.exceptions import ConfigError, ParameterError
from casadi_hri.human.model import UOLA_SKELETON
from casadi_hri.limits import check_at_least, check_at_most

HEAD_JOINT = "head"
# The parameter entries that change from window to window, computed from the raw window data by
# :attr:`Problem.window_function` (with the separation, also ``human_covs``).
WINDOW_ENTRIES = ("start_ee", "nominal_ee", "human_means", "human_precisions", "head_sigma")


@dataclass(frozen=True)
class ProblemSpec:
    """The structure of the NLP: everything that changes the generated code.

    Attributes:
        horizon: number of intervals N of the window (N+1 knots).
        dt: knot spacing [s].
        human_joints: names of the predicted human points, in parameter order (a subset of the human model's).
        head: the human point the visibility term uses as the head (among ``human_joints``), or None.
        n_goals: size of the legibility goal set (the true goal included).
        terms: the cost terms present (a subset of ``TERM_NAMES``); weights are still parameters.
        z_floor: lower bound [m] on the z of every distance point at knots 1..N, or None for no Cartesian bound.
        distance_eps: regulariser of the distance term [-].
        goal_delta: pseudo-Huber width of the goal term [m].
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

    def __post_init__(self) -> None:
        for name in ("terms", "human_joints"):
            values = getattr(self, name)
            if len(set(values)) != len(values):
                raise ConfigError(f"{name} has duplicates: {list(values)}")
        if not isinstance(self.horizon, int) or isinstance(self.horizon, bool) or self.horizon < 1:
            raise ConfigError(f"horizon must be an integer >= 1, got {self.horizon!r}")
        check_at_most(self.horizon, "MAX_HORIZON", "horizon")
        if not (isinstance(self.dt, int | float) and math.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"dt must be a positive number of seconds, got {self.dt!r}")
        check_at_least(self.dt, "MIN_DT", "dt [s]")
        check_at_most(self.dt, "MAX_DT", "dt [s]")
        spheres = self.separation_spheres
        if not isinstance(spheres, int) or isinstance(spheres, bool) or spheres < 1:
            raise ConfigError(f"separation_spheres must be an integer >= 1, got {spheres!r}")
        if not isinstance(self.n_goals, int) or self.n_goals < 1:
            raise ConfigError(f"n_goals must be an integer >= 1, got {self.n_goals!r}")
        check_at_most(self.n_goals, "MAX_GOALS", "n_goals (the goal set: the true goal and task.other_goals)")
        unknown = [t for t in self.terms if t not in TERM_NAMES]
        if unknown:
            raise ConfigError(f"unknown cost term(s) {unknown}; allowed: {list(TERM_NAMES)}")
        object.__setattr__(self, "human_joints", tuple(self.human_joints))
        object.__setattr__(self, "terms", tuple(self.terms))
        if not self.human_joints or not all(isinstance(j, str) and j for j in self.human_joints):
            raise ConfigError(f"human_joints must be a non-empty list of point names, got {list(self.human_joints)}")
        if "visibility" in self.terms and (self.head is None or self.head not in self.human_joints):
            raise ConfigError(
                f"the visibility term needs its head point ({self.head!r}) among human_joints "
                f"{list(self.human_joints)}; name the head or drop 'visibility' from terms"
            )
        if self.z_floor is not None and not math.isfinite(self.z_floor):
            raise ConfigError(f"z_floor must be finite or None, got {self.z_floor!r}")
        # 0 and 0.0 must give the same structure key (it hashes repr(spec)).
        object.__setattr__(self, "dt", float(self.dt))
        if self.z_floor is not None:
            object.__setattr__(self, "z_floor", float(self.z_floor))

    @property
    def knots(self) -> int:
        """Number of knots N+1."""
        return self.horizon + 1

    def weights_vector(self, weights: Mapping[str, float]) -> np.ndarray:
        """Weights by name -> the packed vector in ``terms`` order; unknown names are rejected, missing ones are 0."""
        unknown = [name for name in weights if name not in self.terms]
        if unknown:
            raise ConfigError(f"unknown weight name(s) {unknown}; allowed: {list(self.terms)}")
        values = np.array([float(weights.get(name, 0.0)) for name in self.terms])
        if not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ConfigError(f"weights must be finite and >= 0, got {dict(weights)}")
        return values


@dataclass(frozen=True)
class ParameterLayout:
    """Named slices of the flat NLP parameter vector.

    Each entry has a NumPy shape; values are flattened in C order. ``pack`` checks shapes and finiteness, ``unpack``
    returns the named arrays. Never index the vector by stride: use the names.
    """

    entries: tuple[tuple[str, tuple[int, ...]], ...]
    slices: Mapping[str, slice] = field(init=False, repr=False)
    size: int = field(init=False)

    def __post_init__(self) -> None:
        slices, total = {}, 0
        for name, shape in self.entries:
            size = int(np.prod(shape, dtype=int))
            slices[name] = slice(total, total + size)
            total += size
        object.__setattr__(self, "slices", slices)
        object.__setattr__(self, "size", total)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.entries)

    def shape(self, name: str) -> tuple[int, ...]:
        """The NumPy shape of entry ``name``."""
        return dict(self.entries)[self._known(name)]

    def slice(self, name: str) -> slice:
        """The slice of entry ``name`` in the flat vector."""
        return self.slices[self._known(name)]

    def _known(self, name: str) -> str:
        if name not in self.slices:
            raise ParameterError(f"unknown parameter {name!r}; known: {list(self.names)}")
        return name

    def pack(self, **values: np.ndarray) -> np.ndarray:
        """Flatten named values into the parameter vector, checking names, shapes and finiteness."""
        if values.keys() != self.slices.keys():
            unknown = [n for n in values if n not in self.slices]
            if unknown:
                raise ParameterError(f"unknown parameter(s) {unknown}; known: {list(self.names)}")
            raise ParameterError(f"missing parameter(s) {[n for n in self.names if n not in values]}")
        p = np.empty(self.size)
        for name, shape in self.entries:
            value = np.asarray(values[name], dtype=float)
            if value.shape != shape:
                raise ParameterError(f"parameter {name!r} has shape {value.shape}, expected {shape}")
            p[self.slices[name]] = value.ravel()
        if not np.all(np.isfinite(p)):
            bad = [name for name in self.names if not np.all(np.isfinite(p[self.slices[name]]))]
            raise ParameterError(f"parameter {bad[0]!r} contains NaN or Inf")
        return p

    def unpack(self, p: np.ndarray) -> dict[str, np.ndarray]:
        """The named arrays of a flat parameter vector."""
        p = np.asarray(p, dtype=float).ravel()
        if p.size != self.size:
            raise ParameterError(f"parameter vector has {p.size} entries, expected {self.size}")
        return {name: p[self.slice(name)].reshape(shape) for name, shape in self.entries}

    def symbolic(self, p: ca.MX, name: str, rows: int) -> ca.MX:
        """Entry ``name`` of the symbolic vector ``p`` as a (rows, -1) matrix whose columns follow the C order.

        For an entry of NumPy shape (K, ...) with prod(...) == rows, column k is entry [k] flattened.
        """
        s = self.slice(name)
        return ca.reshape(p[s.start : s.stop], rows, (s.stop - s.start) // rows)


@dataclass(frozen=True)
class DecisionLayout:
    """Stage-wise layout of the decision vector: x0, u0, s0, x1, u1, s1, ..., x_{N-1}, u_{N-1}, s_{N-1}, xN.

    s_k are the ``n_slack`` slack variables of stage k (none without the separation constraints): the separation
    violation at knot k+1 they cover is ``SLACK_UNIT * s_k`` [m] (:mod:`casadi_hri.core.separation`).
    """

    nq: int
    horizon: int
    n_slack: int = 0

    @property
    def stage_size(self) -> int:
        return 2 * self.nq + self.n_slack

    @property
    def size(self) -> int:
        return self.horizon * self.stage_size + self.nq

    def join(self, X: np.ndarray, U: np.ndarray, S: np.ndarray | None = None) -> np.ndarray:
        """Decision vector from states X (N+1, nq), controls U (N, nq) and slacks S (N, n_slack) (default 0)."""
        S = np.zeros((self.horizon, self.n_slack)) if S is None else S
        stages = np.hstack([X[: self.horizon], U, S])
        return np.concatenate([stages.ravel(), X[self.horizon]])

    def _stages(self, w: np.ndarray) -> np.ndarray:
        w = np.asarray(w, dtype=float).ravel()
        return w[: self.horizon * self.stage_size].reshape(self.horizon, self.stage_size)

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States X (N+1, nq) and controls U (N, nq) of a decision vector."""
        stages = self._stages(w)
        X = np.vstack([stages[:, : self.nq], np.asarray(w, dtype=float).ravel()[self.horizon * self.stage_size :]])
        return X, stages[:, self.nq : 2 * self.nq].copy()

    def slacks(self, w: np.ndarray) -> np.ndarray:
        """The slacks (N, n_slack) of a decision vector."""
        return self._stages(w)[:, 2 * self.nq :].copy()


class Problem:
    """The symbolic NLP of one window for a robot and a :class:`ProblemSpec`; built once, solved many times.

    Attributes:
        robot: the robot.
        spec: the structure.
        layout: the named parameter layout.
        decision: the decision-vector layout.
        nlp: dict with ``x``, ``p``, ``f``, ``g`` (MX) for ``casadi.nlpsol``.
        breakdown: Function ``(w, p) -> terms`` giving the weighted cost of each term in ``spec.terms`` [-].
        fk: the robot's symbolic forward kinematics.
        stage: the per-knot SX Function ``(x, u, s, p_knot, p_global) -> (terms, path, separation, penalty)`` mapped
            over the horizon (``separation`` of stage k is the chance constraint of knot k+1 at x + dt u, with stage
            k's slack; ``p_knot`` of stage k carries the human of knot k+1 for it).
        n_path: number of path constraints per knot (the z of each distance point, or 0).
        n_sep: number of separation constraints per stage (0 without ``spec.separation``).
    """

    def __init__(self, robot: Robot, spec: ProblemSpec) -> None:
        self.robot = robot
        self.spec = spec
        self.fk = forward_kinematics(robot)
        self.n_points = len(robot.point_frames)
        self.n_spheres = min(spec.separation_spheres, len(spec.human_joints))  # per knot in the separation row
        self.layout = self._parameter_layout()
        self.n_slack = 1 if spec.separation else 0
        self.decision = DecisionLayout(robot.nq, spec.horizon, self.n_slack)
        self._build()

    def _parameter_layout(self) -> ParameterLayout:
        s = self.spec
        J = len(s.human_joints)
        return ParameterLayout(
            (
                ("weights", (len(s.terms),)),
                ("goal_pos", (3,)),
                ("goal_rot", (3, 3)),
                ("legible_goal", (3,)),
                ("other_goals", (s.n_goals - 1, 3)),
                ("object", (3,)),
                ("start_ee", (3,)),
                ("nominal_ee", (s.knots, 3)),
                ("human_means", (s.knots, J, 3)),
                ("human_precisions", (s.knots, J, 3, 3)),
                ("head_sigma", (s.knots,)),
            )
            + (
                (
                    ("human_covs", (s.knots, J, 3, 3)),
                    ("human_radii", (J,)),
                    ("separation", (3,)),
                    ("separation_spheres", (s.knots, self.n_spheres, 4)),
                )
                if s.separation
                else ()
            )
        )

    def _stage_function(self) -> ca.Function:
        """Per-knot Function (x, u, s, p_knot, p_global) -> (weighted terms, path, separation, slack penalty)."""
        s, nq, J = self.spec, self.robot.nq, len(self.spec.human_joints)
        x, u, slack = ca.SX.sym("x", nq), ca.SX.sym("u", nq), ca.SX.sym("s", self.n_slack)
        nominal, means = ca.SX.sym("nominal_ee", 3), ca.SX.sym("human_means", 3, J)
        precisions, head_sigma = ca.SX.sym("human_precisions", 9, J), ca.SX.sym("head_sigma")
        weights = ca.SX.sym("weights", len(s.terms))
        goal_pos, goal_rot = ca.SX.sym("goal_pos", 3), ca.SX.sym("goal_rot", 3, 3)
        legible_goal, other_goals = ca.SX.sym("legible_goal", 3), ca.SX.sym("other_goals", 3, s.n_goals - 1)
        obj, start_ee = ca.SX.sym("object", 3), ca.SX.sym("start_ee", 3)

        points, ee_pos, ee_rot = self.fk(x)
        values = {
            "distance": lambda: distance_cost(self.n_points, J, s.distance_eps)(points, means, precisions),
            "visibility": lambda: visibility_cost()(ee_pos, means[:, s.human_joints.index(s.head)], obj, head_sigma),
            "legibility": lambda: legibility_cost(s.n_goals)(ee_pos, start_ee, legible_goal, other_goals),
            "nominal": lambda: nominal_cost()(ee_pos, nominal),
            "smoothness": lambda: smoothness_cost(nq)(u),
            "goal": lambda: goal_cost(s.goal_delta)(ee_pos, ee_rot, goal_pos, goal_rot),
        }
        terms = ca.vertcat(*[weights[i] * values[name]() for i, name in enumerate(s.terms)])
        path = points[2, :].T if s.z_floor is not None else ca.SX(0, 1)
        p_knot = ca.vertcat(nominal, ca.vec(means), ca.vec(precisions), head_sigma)
        p_global = ca.vertcat(weights, goal_pos, ca.vec(goal_rot), legible_goal, ca.vec(other_goals), obj, start_ee)
        separation, penalty = ca.SX(0, 1), ca.SX(0)
        if s.separation:  # knot k+1's screened spheres and its robot at x + dt u
            spheres, params = ca.SX.sym("next_spheres", 4 * self.n_spheres), ca.SX.sym("separation", 3)
            row = self.separation_row(x + s.dt * u, spheres)
            separation, penalty = row + SLACK_UNIT * slack, SLACK_UNIT * params[2] * ca.sum1(slack)
            p_knot = ca.vertcat(p_knot, spheres)
            p_global = ca.vertcat(p_global, params)
        return ca.Function(
            "stage",
            [x, u, slack, p_knot, p_global],
            [terms, path, separation, penalty],
            ["x", "u", "s", "p_knot", "p_global"],
            ["terms", "path", "separation", "penalty"],
        )

    @cached_property
    def separation_row(self) -> ca.Function:
        """SX Function ``(q, spheres) -> h``: the separation value of one knot at joint positions q [rad], without the
        slack (:func:`separation_constraints`; ``spheres``: the knot's screened [mean, R] (4 K,) [m])."""
        q, spheres = ca.SX.sym("q", self.robot.nq), ca.SX.sym("spheres", 4 * self.n_spheres)
        points, lengths = self.fk(q)[0], self._axis_lengths()
        h = separation_constraints(points, lengths, ca.reshape(spheres, 4, self.n_spheres))
        return ca.Function("separation_row", [q, spheres], [h], ["q", "spheres"], ["h"])

    def separation_inputs(self, p_knot: ca.SX, p_global: ca.SX) -> tuple[ca.SX]:
        """The ``spheres`` argument of :attr:`separation_row` within a stage's ``p_knot`` (it ends it)."""
        return (p_knot[-4 * self.n_spheres :],)

    @cached_property
    def screen_function(self) -> ca.Function:
        """Function ``(w, p) -> (margins, spheres)`` for screening, at knots 1..N of the decision vector w (knot k+1
        through x_k + dt u_k, as the rows): ``margins`` (N, J) of every predicted sphere (min over the capsules of
        h_ij [m]) and ``spheres`` (N, J, 4) its [mean, R] [m], in C order (:func:`screen_values`). Compiled into the
        solver's library (:mod:`casadi_hri.core.codegen`)."""
        s, nq, L = self.spec, self.robot.nq, self.layout
        J = len(s.human_joints)
        q, means, covs = ca.SX.sym("q", nq), ca.SX.sym("means", 3, J), ca.SX.sym("covs", 9, J)
        radii, params = ca.SX.sym("human_radii", J), ca.SX.sym("separation", 3)
        margins, spheres = screen_values(
            self.fk(q)[0], self.robot.body_radius, self._axis_lengths(), means, covs, radii, params
        )
        knot = ca.Function("screen_knot", [q, means, covs, radii, params], [margins, ca.vec(spheres)])
        w, p = ca.MX.sym("w", self.decision.size), ca.MX.sym("p", L.size)
        X, U_ext = self.stage_inputs(w, p)[:2]
        means_all = ca.reshape(L.symbolic(p, "human_means", 3 * J), 3, J * s.knots)
        margins_all, spheres_all = knot.map(s.horizon, "serial")(
            X[:, :-1] + s.dt * U_ext[:, :-1],
            means_all[:, J:],
            ca.reshape(L.symbolic(p, "human_covs", 9 * J)[:, 1:], 9, J * s.horizon),
            L.symbolic(p, "human_radii", J),
            L.symbolic(p, "separation", 3),
        )
        return ca.Function("separation_screen", [w, p], [margins_all, spheres_all], ["w", "p"], ["margins", "spheres"])

    def _axis_lengths(self) -> list[float]:
        """Lengths [m] of the capsule axes between consecutive distance points (rigid: taken at the mid-range q)."""
        r = self.robot
        q = np.where(np.isfinite(r.lower) & np.isfinite(r.upper), 0.5 * (r.lower + r.upper), 0.0)
        points = np.asarray(self.fk(q)[0])
        return [float(v) for v in np.linalg.norm(np.diff(points, axis=1), axis=0)]

    @property
    def window_entries(self) -> tuple[str, ...]:
        """The names of the parameter entries that :attr:`window_function` computes."""
        return WINDOW_ENTRIES + (("human_covs",) if self.spec.separation else ())

    @cached_property
    def window_function(self) -> ca.Function:
        """Function ``(q, nominal, means, covs) -> (start_ee, nominal_ee, human_means, human_precisions,
        head_sigma[, human_covs], pd, nonfinite)``: the per-window parameters from the raw window data.

        Inputs, flattened in C order: the window's start q (nq,) [rad], its nominal joint path (N+1, nq) [rad], the
        forecast at the knots of the spec's points (N+1, J, 3) [m] and their covariances (N+1, J, 3, 3) [m^2].
        Outputs: the :attr:`window_entries` in C order (the EE of q and of the nominal knots, the means, the
        symmetrised inverse covariances, the head's sigma sqrt(trace/3) [m] or 1 without a head among the points,
        and the covariances themselves for the separation), and ``pd``, the smallest leading minor of the
        covariances' symmetric parts (> 0: all positive definite, Sylvester's criterion; meaningful when
        ``nonfinite``, the number of NaN or Inf entries of the means and covariances, is 0). Compiled into the solver's
        library (:mod:`casadi_hri.core.codegen`), so that packing a window costs one C call.
        """
        s, nq, K = self.spec, self.robot.nq, self.spec.knots
        J = len(s.human_joints)
        # One knot's EE and one covariance's precision and minors as SX Functions mapped over the window, so that
        # the generated code stays small (it runs between solver calls, with cold caches).
        x = ca.SX.sym("q", nq)
        ee = ca.Function("window_ee", [x], [self.fk(x)[1]]).map(K + 1, "serial")
        cov = ca.SX.sym("cov", 9)
        a, b, c, d, e, f, g, h, i = (cov[n] for n in range(9))  # row-major C = [[a, b, c], [d, e, f], [g, h, i]]
        cof = [e * i - f * h, c * h - b * i, b * f - c * e, f * g - d * i, a * i - c * g, c * d - a * f]
        cof += [d * h - e * g, b * g - a * h, a * e - b * d]
        det = a * cof[0] + b * cof[3] + c * cof[6]
        inverse = [v / det for v in cof]  # row-major
        precision = [0.5 * (inverse[3 * r + col] + inverse[3 * col + r]) for r in range(3) for col in range(3)]
        bs, cs, es = 0.5 * (b + d), 0.5 * (c + g), 0.5 * (f + h)  # the symmetric part's off-diagonals
        minors = [a, a * e - bs * bs, a * (e * i - es * es) - bs * (bs * i - es * cs) + cs * (bs * es - e * cs)]
        inverse_fn = ca.Function("window_precision", [cov], [ca.vertcat(*precision), ca.vertcat(*minors)])

        q, nominal = ca.MX.sym("q", nq), ca.MX.sym("nominal", nq, K)
        means, covs = ca.MX.sym("means", 3 * J * K), ca.MX.sym("covs", 9 * J * K)
        ees = ee(ca.horzcat(q, nominal))
        precisions, all_minors = inverse_fn.map(J * K, "serial")(ca.reshape(covs, 9, J * K))
        if s.head is not None and s.head in s.human_joints:
            head = s.human_joints.index(s.head)
            diagonal = [9 * (k * J + head) + 4 * n for k in range(K) for n in range(3)]
            head_sigma = ca.sqrt(ca.sum1(ca.reshape(covs[diagonal], 3, K)).T / 3.0)
        else:
            head_sigma = ca.MX.ones(K)
        outputs = [ees[:, 0], ca.vec(ees[:, 1:]), means, ca.vec(precisions), head_sigma]
        names = list(WINDOW_ENTRIES)
        if s.separation:
            outputs.append(covs)
            names.append("human_covs")
        data = ca.vertcat(means, covs)
        nonfinite = data.numel() - ca.sum1(ca.fabs(data) < ca.inf)  # |NaN| < inf is false, as |Inf| < inf
        return ca.Function(
            "window_parameters",
            [q, nominal, means, covs],
            [ca.densify(v) for v in (*outputs, ca.mmin(all_minors), nonfinite)],
            ["q", "nominal", "means", "covs"],
            [*names, "pd", "nonfinite"],
        )

    @cached_property
    def filter_function(self) -> ca.Function:
        """The limit and table rules of the safety filter for this robot and spec (:mod:`.plan_filter`)."""
        s = self.spec
        return plan_filter_function(self.fk, self.robot.nq, s.horizon, s.dt, s.z_floor)

    def stage_inputs(self, w: ca.MX, p: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX, ca.MX, ca.MX]:
        """The arguments of ``stage.map(knots)`` for decision vector w and parameters p (symbolic).

        Returns:
            X (nq, N+1), U (nq, N+1) with a zero control at knot N, S (n_slack, N+1) with zero slacks at knot N,
            p_knot (., N+1), p_global (., N+1).
        """
        s, nq, L = self.spec, self.robot.nq, self.layout
        J, size = len(s.human_joints), self.decision.stage_size
        stages = ca.reshape(w[: s.horizon * size], size, s.horizon)
        X = ca.horzcat(stages[:nq, :], w[s.horizon * size :])
        U, S = stages[nq : 2 * nq, :], stages[2 * nq :, :]
        goal_rot = L.symbolic(p, "goal_rot", 3).T  # C order -> row-major 3x3
        p_global = ca.vertcat(
            L.symbolic(p, "weights", len(s.terms)),
            L.symbolic(p, "goal_pos", 3),
            ca.vec(goal_rot),
            L.symbolic(p, "legible_goal", 3),
            ca.vec(L.symbolic(p, "other_goals", 3)),
            L.symbolic(p, "object", 3),
            L.symbolic(p, "start_ee", 3),
        )
        means = L.symbolic(p, "human_means", 3 * J)
        p_knots = ca.vertcat(
            L.symbolic(p, "nominal_ee", 3),
            means,
            L.symbolic(p, "human_precisions", 9 * J),
            L.symbolic(p, "head_sigma", 1),
        )
        if s.separation:  # stage k's separation row is knot k+1's (knot N's entries repeat: its row is dropped)
            spheres = L.symbolic(p, "separation_spheres", 4 * self.n_spheres)
            p_knots = ca.vertcat(p_knots, ca.horzcat(spheres[:, 1:], spheres[:, -1:]))
            p_global = ca.vertcat(p_global, L.symbolic(p, "separation", 3))
        # Knot N has no control: its smoothness term sees u = 0.
        U_ext, S_ext = ca.horzcat(U, ca.MX.zeros(nq, 1)), ca.horzcat(S, ca.MX.zeros(self.n_slack, 1))
        return X, U_ext, S_ext, p_knots, ca.repmat(p_global, 1, s.knots)

    def _build(self) -> None:
        s, nq = self.spec, self.robot.nq
        w = ca.MX.sym("w", self.decision.size)
        p = ca.MX.sym("p", self.layout.size)
        X, U_ext, S_ext, p_knots, p_global = self.stage_inputs(w, p)
        U = U_ext[:, : s.horizon]
        self.stage = self._stage_function()
        terms, path, separation, penalty = self.stage.map(s.knots, "serial")(X, U_ext, S_ext, p_knots, p_global)
        term_totals = ca.sum2(terms)
        dynamics = X[:, 1:] - X[:, :-1] - s.dt * U
        # Constraints in stage order: for k = 0..N-1 the dynamics gap of stage k, the path bounds of knot k+1, then
        # the separation constraint of stage k (knot k+1's, through x_k + dt u_k; stage N's is not a constraint).
        g = ca.vec(ca.vertcat(dynamics, path[:, 1:], separation[:, : s.horizon]))
        self.n_path, self.n_sep = path.shape[0], separation.shape[0]
        self.nlp = {"x": w, "p": p, "f": ca.sum1(term_totals) + ca.sum2(penalty), "g": g}
        self.breakdown = ca.Function("breakdown", [w, p], [term_totals], ["w", "p"], ["terms"])
        floor = np.full(self.n_path, s.z_floor or 0.0)
        self.lbg = np.tile(np.concatenate([np.zeros(nq), floor, np.zeros(self.n_sep)]), s.horizon)
        self.ubg = np.tile(np.concatenate([np.zeros(nq), np.full(self.n_path + self.n_sep, np.inf)]), s.horizon)

    def constraint_order(self, backend: str) -> np.ndarray:
        """Indices of ``nlp["g"]`` in the order a backend needs (``g_backend = g[order]``).

        Ipopt takes the problem's order. fatrop needs ``[gap0, con0, gap1, con1, ...]`` where con_k only involves
        stage k: the gap of stage k, then the path bounds of knot k (knot 0 has none) and the separation
        constraint of stage k (knot k+1's), and knot N's path bounds last.
        """
        nq, N, n_path = self.robot.nq, self.spec.horizon, self.n_path
        width = nq + n_path + self.n_sep
        rows = np.arange(N * width).reshape(N, width)  # row k: gap k, path of knot k+1, separation of stage k
        if backend == "ipopt":
            return rows.ravel()
        if backend != "fatrop":
            raise ConfigError(f"unknown solver {backend!r}; allowed: ['ipopt', 'fatrop']")
        order = [rows[0, :nq], rows[0, nq + n_path :]]
        for k in range(1, N):
            order += [rows[k, :nq], rows[k - 1, nq : nq + n_path], rows[k, nq + n_path :]]
        order.append(rows[N - 1, nq : nq + n_path])
        return np.concatenate(order)

    def solver_nlp(self, backend: str) -> dict:
        """The NLP dict with the constraints in the backend's order (see :meth:`constraint_order`)."""
        return {**self.nlp, "g": self.nlp["g"][self.constraint_order(backend).tolist()]}

    def bounds(self, x0: np.ndarray, x_terminal: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Decision bounds: x0 fixed, position limits on x1..xN (xN fixed to ``x_terminal`` if given), velocity limits
        on u."""
        nq = self.robot.nq
        lower, upper = self._bounds_template[0].copy(), self._bounds_template[1].copy()
        lower[:nq] = upper[:nq] = x0  # x0 leads the stage-wise vector ...
        if x_terminal is not None:
            lower[-nq:] = upper[-nq:] = x_terminal  # ... and xN closes it
        return lower, upper

    @cached_property
    def _bounds_template(self) -> tuple[np.ndarray, np.ndarray]:
        r, N = self.robot, self.spec.horizon
        vel = np.tile(r.velocity_limit, (N, 1))
        lower, upper = np.tile(r.lower, (N + 1, 1)), np.tile(r.upper, (N + 1, 1))
        slack = np.zeros((N, self.n_slack))
        return self.decision.join(lower, -vel, slack), self.decision.join(upper, vel, slack + np.inf)

    def structure_key(self, extra: str = "") -> str:
        """SHA-256 of everything that shapes the generated code (robot, frames, spec, CasADi version, ``extra``, and
        with the separation constraints their formulation's version)."""
        h = hashlib.sha256()
        if self.spec.separation:  # a problem without them keeps its key (and its cached library)
            h.update(f"separation {SEPARATION_VERSION} spheres {self.n_spheres}".encode())
        h.update(self.robot.structure_bytes)
        h.update(repr((self.robot.ee_frame, self.robot.point_frames, self.robot.joint_names)).encode())
        h.update(repr(self.spec).encode())
        h.update(ca.__version__.encode())
        h.update(extra.encode())
        return h.hexdigest()
