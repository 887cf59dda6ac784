"""The multiple-shooting NLP of one planning window.

State x[k] are joint positions [rad], controls u[k] joint velocities [rad/s], x[k+1] = x[k] + dt u[k], k = 0..N-1.
The decision vector is ordered by stage, x0, u0, x1, u1, ..., xN (the order structure-exploiting solvers need).
With ``ProblemSpec.acceleration_limits`` the state also carries the previous control v[k] (v[0] the measured joint
velocity, v[k+1] = u[k]) and each stage has the rows -a_max dt <= u[k] - v[k] <= a_max dt (:meth:`Problem.linear_rows`).

Everything that changes between windows or scenarios (weights, goal pose, goal set, object, nominal EE path, human
means and precisions, head sigma, legibility start) is a *parameter*, described by a named
:class:`ParameterLayout`. The layout is assembled from declarations (:class:`~casadi_hri.core.layout.Parameter`):
the weights, then the parameters of the spec's cost terms (:mod:`casadi_hri.core.costs`, in registration order),
the per-window ones (:data:`~casadi_hri.core.window.WINDOW_PARAMETERS`) and, with the separation, its own. One
:class:`Problem` therefore serves every scenario with the same :class:`ProblemSpec` and robot, and it is built once:
the per-stage cost and constraints are one ``casadi.Function`` mapped over the horizon, so that generated C code does
not grow with N. Over 400 lines because the layout, the stage, the rows, the screening and the bounds are one NLP.
"""

from __future__ import annotations

import hashlib
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from casadi_hri.core.costs import TERMS, Knot
from casadi_hri.core.kinematics import forward_kinematics
from casadi_hri.core.layout import DecisionLayout, Parameter, ParameterLayout
from casadi_hri.core.plan_filter import plan_filter_function
from casadi_hri.core.robot import Robot
from casadi_hri.core.separation import (
    SEPARATION_VERSION,
    SLACK_UNIT,
    candidate_spheres,
    screen_values,
    separation_constraints,
)
from casadi_hri.core.spec import HEAD_JOINT, ProblemSpec
from casadi_hri.core.ssm import SSM_PARAMETERS, SSM_SPHERES, SSM_VERSION, ssm_row_function, ssm_screen_function
from casadi_hri.core.window import WINDOW_PARAMETERS, window_function
from casadi_hri.exceptions import ConfigError
from casadi_hri.limits import MAX_WEIGHT

__all__ = ["HEAD_JOINT", "DecisionLayout", "ParameterLayout", "Problem", "ProblemSpec"]

WEIGHTS = Parameter("weights", ("terms",), valid=(0.0, MAX_WEIGHT))
"""The weight of each of the spec's terms, in ``terms`` order [-]."""
PEOPLE_PRESENT = Parameter("people_present", ("people",), valid=(0.0, 1.0))
"""With several ``ProblemSpec.people``: 1 for each person present, 0 for one masked (their points parked far away)."""
SEPARATION_PARAMETERS = (
    Parameter("human_covs", ("human", 3, 3), per_knot=True),  # the forecast's covariances [m^2]
    Parameter("human_radii", ("human",)),  # the human model's point radii [m]
    Parameter("separation", (3,)),  # d_min [m], kappa [-], penalty [-] (SeparationSettings.vector)
    Parameter("separation_spheres", ("spheres", 4), per_knot=True),  # the screened [mean, R] [m], by the solver
)
"""The separation constraint's parameters (with ``ProblemSpec.separation``), after every other."""
SSM_SEPARATION_PARAMETERS = (*SEPARATION_PARAMETERS[:-1], SSM_SPHERES, *SSM_PARAMETERS)
"""With ``ProblemSpec.ssm``: the separation's, its spheres wider (:mod:`casadi_hri.core.ssm`), then the rule's."""


class Problem:
    """The symbolic NLP of one window for a robot and a :class:`ProblemSpec`; built once, solved many times.

    Attributes:
        robot: the robot.
        spec: the structure.
        terms: the spec's cost terms (:class:`~casadi_hri.core.costs.CostTerm`), in ``spec.terms`` order.
        sizes: the sizes a parameter's shape may name (:data:`~casadi_hri.core.layout.SIZES`).
        parameters: the declarations of the layout's entries, in layout order.
        layout: the named parameter layout, with each entry's valid range.
        decision: the decision-vector layout.
        nlp: dict with ``x``, ``p``, ``f``, ``g`` (MX) for ``casadi.nlpsol``.
        breakdown: Function ``(w, p) -> terms`` giving the weighted cost of each term in ``spec.terms`` [-].
        fk: the robot's symbolic forward kinematics.
        stage: the per-knot SX Function ``(x, u, s, p_knot, p_global) -> (terms, path, separation, penalty)`` mapped
            over the horizon (``separation`` of stage k is the chance constraint of knot k+1 at x + dt u, with stage
            k's slack; ``p_knot`` of stage k carries the human of knot k+1 for it; with ``spec.ssm`` the row is the
            rule's, :attr:`ssm_row`, of knots k and k+1, and ``p_knot`` carries knot k's spheres too).
        n_path: number of path constraints per knot (the z of each distance point, or 0).
        n_sep: number of separation constraints per stage (0 without ``spec.separation``).
        n_acc: number of acceleration rows per stage (nq with ``spec.acceleration_limits``, else 0).
    """

    def __init__(self, robot: Robot, spec: ProblemSpec) -> None:
        self.robot = robot
        self.spec = spec
        self.fk = forward_kinematics(robot)
        self.n_points = len(robot.point_frames)
        self.n_candidates = len(spec.body_spheres) or len(spec.human_joints)  # the spheres screened per knot
        self.n_spheres = min(spec.separation_spheres, self.n_candidates)  # per knot in the separation row
        self.terms = tuple(TERMS[name] for name in spec.terms)
        self.sizes = {
            "nq": robot.nq,
            "points": self.n_points,
            "human": len(spec.human_joints),
            "other_goals": spec.n_goals - 1,
            "spheres": self.n_spheres,
            "terms": len(spec.terms),
            "people": spec.n_people,
        }
        # The stage reads every parameter but the separation's (which it wires itself); the layout holds them all.
        people = (PEOPLE_PRESENT,) if spec.people else ()
        self._stage_parameters = self._declared((WEIGHTS, *self._term_parameters(), *WINDOW_PARAMETERS, *people))
        separation = SSM_SEPARATION_PARAMETERS if spec.ssm else SEPARATION_PARAMETERS if spec.separation else ()
        self.parameters = self._declared(self._stage_parameters + separation)
        self.layout = ParameterLayout.of(self.parameters, self.sizes, spec.knots)
        self.sphere_rows = self.layout.shape("separation_spheres")[-1] if spec.separation else 0  # of one sphere
        self.n_slack = 1 if spec.separation else 0
        self.decision = DecisionLayout(robot.nq, spec.horizon, self.n_slack, spec.acceleration_limits)
        self.n_acc = robot.nq if spec.acceleration_limits else 0  # acceleration rows per stage
        self._build()

    def _term_parameters(self) -> tuple[Parameter, ...]:
        """The parameters that the spec's terms declare, in the terms' registration order."""
        return tuple(p for term in TERMS.values() if term.name in self.spec.terms for p in term.parameters)

    @staticmethod
    def _declared(parameters: tuple[Parameter, ...]) -> tuple[Parameter, ...]:
        """The declarations without repeats: two terms may declare one parameter alike, never differently."""
        unique: dict[str, Parameter] = {}
        for p in parameters:
            if unique.setdefault(p.name, p) != p:
                raise ConfigError(f"parameter {p.name!r} is declared twice, differently: {unique[p.name]} and {p}")
        return tuple(unique.values())

    def task_parameters(self, task: Any) -> dict[str, np.ndarray]:
        """The entries that the planner fills from its task (``Parameter.from_task``), in their layout shapes.

        Args:
            task: the planner's :class:`~casadi_hri.planner.task.Task`.

        Raises:
            ConfigError: a value does not have its entry's size.
        """
        values = {}
        for p in self.parameters:
            if p.from_task is not None:
                shape, value = self.layout.shape(p.name), np.asarray(p.from_task(task, self.fk), dtype=float)
                if value.size != int(np.prod(shape, dtype=int)):
                    raise ConfigError(f"parameter {p.name!r} from the task has shape {value.shape}, expected {shape}")
                values[p.name] = value.reshape(shape)
        return values

    def _stage_function(self) -> ca.Function:
        """Per-knot Function (x, u, s, p_knot, p_global) -> (weighted terms, path, separation, slack penalty)."""
        s, nq = self.spec, self.robot.nq
        x, u, slack = ca.SX.sym("x", nq), ca.SX.sym("u", nq), ca.SX.sym("s", self.n_slack)
        symbols = {p.name: p.stage_symbol(self.sizes) for p in self._stage_parameters}
        points, ee_pos, ee_rot = self.fk(x)
        knot = Knot(s, x, u, points, ee_pos, ee_rot, symbols)
        weights = symbols[WEIGHTS.name]
        terms = ca.vertcat(*[weights[i] * term.at(knot) for i, term in enumerate(self.terms)])
        path = points[2, :].T if s.z_floor is not None else ca.SX(0, 1)
        p_knot = ca.vertcat(*[ca.vec(symbols[p.name]) for p in self._stage_parameters if p.per_knot])
        p_global = ca.vertcat(*[ca.vec(symbols[p.name]) for p in self._stage_parameters if not p.per_knot])
        separation, penalty = ca.SX(0, 1), ca.SX(0)
        if s.separation:  # knot k+1's screened spheres and its robot at x + dt u
            spheres, params = ca.SX.sym("next_spheres", self.sphere_rows * self.n_spheres), ca.SX.sym("separation", 3)
            if s.ssm:  # and knot k's spheres, the rule's numbers (core/ssm.py)
                here, ssm = ca.SX.sym("spheres", spheres.numel()), ca.SX.sym("ssm", self.layout.shape("ssm")[0])
                stop = ca.SX.sym("ssm_stop", nq)
                row = self.ssm_row(x, u, here, spheres, params, ssm, stop)
                p_knot, params = ca.vertcat(p_knot, here), ca.vertcat(params, ssm, stop)
            else:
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

    @cached_property
    def ssm_row(self) -> ca.Function:
        """SX Function ``(x, u, here, next, separation, ssm, stop) -> h``: a stage's row with ``spec.ssm``, without the
        slack (:func:`~casadi_hri.core.ssm.ssm_row_function`)."""
        s = self.spec
        return ssm_row_function(self.fk, self.robot.nq, self._axis_lengths(), self.n_spheres, s.dt)

    def separation_inputs(self, p_knot: ca.SX, p_global: ca.SX) -> tuple[ca.SX]:
        """The ``spheres`` argument of :attr:`separation_row` within a stage's ``p_knot`` (it ends it)."""
        return (p_knot[-4 * self.n_spheres :],)

    @cached_property
    def screen_function(self) -> ca.Function:
        """Function ``(w, p) -> (margins, spheres)`` for screening, at knots 1..N of the decision vector w (knot k+1
        through x_k + dt u_k, as the rows): ``margins`` (N, C) of every candidate sphere (C: the J predicted points, or
        ``spec.body_spheres``; min over the capsules of h_ij [m]) and ``spheres`` (N, C, 4) its [mean, R] [m], in C
        order (:func:`screen_values`). Compiled into the solver's library (:mod:`casadi_hri.core.codegen`). With
        ``spec.ssm``: knots 0..N, the rule's values too (:func:`~casadi_hri.core.ssm.ssm_screen_function`)."""
        if self.spec.ssm:
            return ssm_screen_function(self, self._axis_lengths())
        s, nq, L = self.spec, self.robot.nq, self.layout
        J = len(s.human_joints)
        q, means, covs = ca.SX.sym("q", nq), ca.SX.sym("means", 3, J), ca.SX.sym("covs", 9, J)
        radii, params = ca.SX.sym("human_radii", J), ca.SX.sym("separation", 3)
        body = candidate_spheres(s.body_spheres, means, covs, radii)[:3]
        margins, spheres = screen_values(self.fk(q)[0], self.robot.body_radius, self._axis_lengths(), *body, params)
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
        return tuple(p.name for p in WINDOW_PARAMETERS) + (("human_covs",) if self.spec.separation else ())

    @cached_property
    def window_function(self) -> ca.Function:
        """Function ``(q, nominal, means, covs) -> (*window_entries, pd, nonfinite)``: the per-window parameters
        (:func:`~casadi_hri.core.window.window_function`). Compiled into the solver's library
        (:mod:`casadi_hri.core.codegen`), so that packing a window costs one C call."""
        s = self.spec
        return window_function(self.fk, self.robot.nq, s.knots, s.human_joints, s.head, self.window_entries)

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
        size, nx = self.decision.stage_size, self.decision.n_state
        stages = ca.reshape(w[: s.horizon * size], size, s.horizon)
        X = ca.horzcat(stages[:nq, :], w[s.horizon * size : s.horizon * size + nq])
        U, S = stages[nx : nx + nq, :], stages[nx + nq :, :]
        p_global = ca.vertcat(
            *[self._stage_column(p, parameter) for parameter in self._stage_parameters if not parameter.per_knot]
        )
        p_knots = ca.vertcat(
            *[self._stage_column(p, parameter) for parameter in self._stage_parameters if parameter.per_knot]
        )
        if s.separation:  # stage k's separation row is knot k+1's (knot N's entries repeat: its row is dropped)
            spheres = L.symbolic(p, "separation_spheres", self.sphere_rows * self.n_spheres)
            if s.ssm:  # and knot k's spheres
                p_knots = ca.vertcat(p_knots, spheres)
            p_knots = ca.vertcat(p_knots, ca.horzcat(spheres[:, 1:], spheres[:, -1:]))
            p_global = ca.vertcat(p_global, L.symbolic(p, "separation", 3))
            if s.ssm:
                p_global = ca.vertcat(p_global, L.symbolic(p, "ssm", L.shape("ssm")[0]), L.symbolic(p, "ssm_stop", nq))
        # Knot N has no control: its smoothness term sees u = 0.
        U_ext, S_ext = ca.horzcat(U, ca.MX.zeros(nq, 1)), ca.horzcat(S, ca.MX.zeros(self.n_slack, 1))
        return X, U_ext, S_ext, p_knots, ca.repmat(p_global, 1, s.knots)

    def linear_rows(self, w: ca.MX) -> tuple[ca.MX, ca.MX]:
        """The linear rows of decision vector w, per stage k = 0..N-1 (columns): the dynamics gaps (n_state, N),
        q_{k+1} - q_k - dt u_k (and v_{k+1} - u_k), and the acceleration rows (n_acc, N), u_k - v_k (v_0 the
        measured velocity, fixed by the bounds), within +-a_max dt (:attr:`lbg`, :attr:`ubg`)."""
        s, nq, N = self.spec, self.robot.nq, self.spec.horizon
        size, nx = self.decision.stage_size, self.decision.n_state
        stages = ca.reshape(w[: N * size], size, N)
        states = ca.horzcat(stages[:nx, :], w[N * size :])
        X, U = states[:nq, :], stages[nx : nx + nq, :]
        gaps = X[:, 1:] - X[:, :-1] - s.dt * U
        if not self.n_acc:
            return gaps, ca.MX(0, N)
        V = states[nq:, :]
        return ca.vertcat(gaps, V[:, 1:] - U), U - V[:, :-1]

    def _stage_column(self, p: ca.MX, parameter: Parameter) -> ca.MX:
        """A parameter's rows of the stage input (per knot: one column per knot), the ``ca.vec`` of its
        :meth:`~casadi_hri.core.layout.Parameter.stage_symbol`."""
        shape = parameter.knot_shape(self.sizes)
        if parameter.per_knot:
            return self.layout.symbolic(p, parameter.name, int(np.prod(shape, dtype=int)))
        if parameter.matrix:  # C order -> the matrix itself
            return ca.vec(self.layout.symbolic(p, parameter.name, shape[1]).T)
        return ca.vec(self.layout.symbolic(p, parameter.name, parameter.stage_rows(self.sizes)))

    def _build(self) -> None:
        s = self.spec
        w = ca.MX.sym("w", self.decision.size)
        p = ca.MX.sym("p", self.layout.size)
        X, U_ext, S_ext, p_knots, p_global = self.stage_inputs(w, p)
        self.stage = self._stage_function()
        terms, path, separation, penalty = self.stage.map(s.knots, "serial")(X, U_ext, S_ext, p_knots, p_global)
        term_totals = ca.sum2(terms)
        gaps, accel = self.linear_rows(w)
        # Constraints in stage order: for k = 0..N-1 the dynamics gaps of stage k, the path bounds of knot k+1, the
        # separation constraint of stage k (knot k+1's, through x_k + dt u_k; stage N's is not a constraint), then
        # its acceleration rows.
        g = ca.vec(ca.vertcat(gaps, path[:, 1:], separation[:, : s.horizon], accel))
        self.n_path, self.n_sep = path.shape[0], separation.shape[0]
        self.nlp = {"x": w, "p": p, "f": ca.sum1(term_totals) + ca.sum2(penalty), "g": g}
        self.breakdown = ca.Function("breakdown", [w, p], [term_totals], ["w", "p"], ["terms"])
        floor, gap = np.full(self.n_path, s.z_floor or 0.0), np.zeros(self.decision.n_state)
        step = self.robot.acceleration_limit * s.dt if self.n_acc else np.zeros(0)  # [rad/s] per knot interval
        self.lbg = np.tile(np.concatenate([gap, floor, np.zeros(self.n_sep), -step]), s.horizon)
        self.ubg = np.tile(np.concatenate([gap, np.full(self.n_path + self.n_sep, np.inf), step]), s.horizon)

    def constraint_order(self, backend: str) -> np.ndarray:
        """Indices of ``nlp["g"]`` in the order a backend needs (``g_backend = g[order]``).

        Ipopt takes the problem's order. fatrop needs ``[gap0, con0, gap1, con1, ...]`` where con_k only involves
        stage k: the gap of stage k, then the path bounds of knot k (knot 0 has none), the separation
        constraint of stage k (knot k+1's) and its acceleration rows, and knot N's path bounds last.
        """
        nx, N, n_path = self.decision.n_state, self.spec.horizon, self.n_path
        width = nx + n_path + self.n_sep + self.n_acc
        rows = np.arange(N * width).reshape(N, width)  # row k: gap k, path of knot k+1, separation and accel. of k
        if backend == "ipopt":
            return rows.ravel()
        if backend != "fatrop":
            raise ConfigError(f"unknown solver {backend!r}; allowed: ['ipopt', 'fatrop']")
        order = [rows[0, :nx], rows[0, nx + n_path :]]
        for k in range(1, N):
            order += [rows[k, :nx], rows[k - 1, nx : nx + n_path], rows[k, nx + n_path :]]
        order.append(rows[N - 1, nx : nx + n_path])
        return np.concatenate(order)

    def solver_nlp(self, backend: str) -> dict:
        """The NLP dict with the constraints in the backend's order (see :meth:`constraint_order`)."""
        return {**self.nlp, "g": self.nlp["g"][self.constraint_order(backend).tolist()]}

    def bounds(
        self, x0: np.ndarray, x_terminal: np.ndarray | None = None, v0: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Decision bounds: x0 fixed, position limits on x1..xN (xN fixed to ``x_terminal`` if given), velocity limits
        on u; with the acceleration limits, v_0 fixed to the measured velocity ``v0`` [rad/s] (default 0)."""
        nq, terminal = self.robot.nq, self.terminal_slice
        lower, upper = self._bounds_template[0].copy(), self._bounds_template[1].copy()
        lower[:nq] = upper[:nq] = x0  # x0 leads the stage-wise vector ...
        if self.n_acc:
            lower[nq : 2 * nq] = upper[nq : 2 * nq] = 0.0 if v0 is None else v0
        if x_terminal is not None:
            lower[terminal] = upper[terminal] = x_terminal  # ... and xN closes it
        return lower, upper

    @property
    def terminal_slice(self) -> slice:
        """The positions of knot N in the decision vector."""
        start = self.decision.size - self.decision.n_state
        return slice(start, start + self.robot.nq)

    @cached_property
    def _bounds_template(self) -> tuple[np.ndarray, np.ndarray]:
        r, N = self.robot, self.spec.horizon
        vel = np.tile(r.velocity_limit, (N, 1))
        lower, upper = np.tile(r.lower, (N + 1, 1)), np.tile(r.upper, (N + 1, 1))
        slack = np.zeros((N, self.n_slack))
        lower, upper = self.decision.join(lower, -vel, slack), self.decision.join(upper, vel, slack + np.inf)
        if self.n_acc:  # v_k = u_{k-1} is bounded through u (v_0 is fixed by bounds())
            velocities = self.decision.velocities_of(np.arange(self.decision.size)).astype(int)
            lower[velocities], upper[velocities] = -np.inf, np.inf
        return lower, upper

    def structure_key(self, extra: str = "") -> str:
        """SHA-256 of everything that shapes the generated code (robot, frames, spec, CasADi version, ``extra``, and
        with the separation constraints their formulation's version), and of the parameter layout and the stage
        function itself: a registered cost term that changes its parameters or its formula changes the key."""
        h = hashlib.sha256()
        if self.spec.separation:  # a problem without them keeps its key (and its cached library)
            h.update(f"separation {SEPARATION_VERSION} spheres {self.n_spheres}".encode())
            if self.spec.body_spheres:
                h.update(f"body {self.spec.body_spheres!r}".encode())
        if self.spec.ssm:
            h.update(f"ssm {SSM_VERSION}".encode())
        if self.spec.acceleration_limits:  # likewise
            h.update(b"acceleration_limits 1")
        if self.spec.people:  # likewise
            h.update(f"people {self.spec.people!r}".encode())
        h.update(self.robot.structure_bytes)
        h.update(repr((self.robot.ee_frame, self.robot.point_frames, self.robot.joint_names)).encode())
        h.update(repr(self.spec).encode())
        h.update(repr(self.layout.entries).encode())
        h.update(self.stage.serialize().encode())
        h.update(ca.__version__.encode())
        h.update(extra.encode())
        return h.hexdigest()
