"""The ISO/TS 15066 speed-and-separation rule inside the NLP (``ProblemSpec.ssm``): the plan keeps, at every knot,
the protective separation distance of the monitor (:mod:`casadi_hri.safety.monitor`) from every screened predicted
human sphere, for the speed at which the robot approaches it.

For capsule i (axis a -> b, link origins moving at a_dot, b_dot = J(q) u) and predicted sphere j (mean mu_j moving
at mu_dot_j, chance radius R_j = r_R + r_j + d_min + kappa sigma_j of :mod:`casadi_hri.core.separation`), with p the
closest axis point (parameter t) and n = (mu_j - p) / sqrt(|mu_j - p|^2 + eps^2)::

    v_r = max(n . (a_dot + t (b_dot - a_dot)), 0)        the robot's approach speed (as the monitor: t held)
    v_h = v_const + measured max(-n . mu_dot_j, 0)        the person's (the settings' constant, or the forecast's)
    T_s = max(v_r / a, T_joint),  T_joint = max_k |u_k| / a_k   the stop (the monitor's model with stop_time)
    S_p = v_h (T_r + T_s) + v_r T_r + v_r T_s / 2 + C + Z_d + Z_r
    R_ssm = R_j - d_min + S_p(v_r, v_h) g(v_r; v_perm_j),   h = (d^2 - R_ssm^2) / (2 R_ssm) >= 0

With T_joint = 0 this is the monitor's S_p = v_h (T_r + v_r/a) + v_r T_r + v_r^2/(2a) + C + Z_d + Z_r. Every max is
a smooth upper bound (:func:`smooth_max`; the joints' max a log-sum-exp), so that S_p never falls below the
monitor's: h >= 0 implies d - r_R - r_j - kappa sigma_j >= S_p of the monitor for that motion.

The Annex A allowance. The monitor flags a pair only when S < S_p *and* v_r > v_perm (the permitted transient-contact
speed of the sphere's body region): below v_perm it lets the robot approach at any separation. The rule follows it
with a continuous, conservative relaxation, g(v) = smoothstep((v - v_perm + delta) / delta) (:func:`allowance`,
delta = :data:`PERMITTED_RAMP`): g = 1 (the full S_p) from v_perm on, 0 below v_perm - delta, C1 between. So h >= 0
implies no monitor violation (v_r > v_perm needs the full S_p), while a slow approach or a wait near a person needs
no more room than the monitor's own rule; the contact-free floor d_min stays, from the chance row of the same knot
(``ProblemSpec.ssm`` implies ``separation``). The conservative rule (S >= S_p always) is the same rows with every
v_perm = 0 (the ``human_permitted`` parameter), e.g. for the head, where Annex A permits no contact. The plain
conservative rule was not chosen: it makes a robot at rest flee a person walking up (S_p(0) = v_h T_r + C + ...),
which the monitor never asks for; tests/test_ssm.py checks that h >= 0 means no violation on random motions.

Each stage k holds the values at both ends of its segment, both through stage k's variables only (as fatrop needs):
knot k at x_k moving at u_k against knot k's spheres (k = 0: the measured state, the command about to be sent) and
knot k+1 at x_k + dt u_k moving at u_k against knot k+1's; with the chance values of knot k+1 they form one soft
minimum with the stage's slack (:func:`casadi_hri.core.separation.soft_min`). Screening covers knots 0..N
(:func:`ssm_screen_function`). The sphere velocity mu_dot is the forecast means' finite difference (central inside,
one-sided at the ends), computed with the screening, where the screened spheres get it as parameters with v_perm.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from casadi_hri.core.layout import Parameter
from casadi_hri.core.separation import SOFT_MIN_BETA, candidate_spheres, required_distances, soft_min

# Bump when the formulation changes: it enters the compiled solver's cache key (Problem.structure_key).
SSM_VERSION = 1
SPHERE_ROWS = 8  # a screened sphere of the SSM rows: [mean (3) [m], R [m], velocity (3) [m/s], v_perm [m/s]]
SPEED_EPS = 0.01  # [m/s] smooth max(v, 0) = (v + sqrt(v^2 + eps^2)) / 2: at most eps / 2 above max(v, 0)
TIME_EPS = 1e-3  # [s] the same for max(v_r / a, T_joint)
DIRECTION_EPS = 1e-4  # [m] regularises |mu - p| in n (n shorter by < 1e-6 beyond d = 0.1 m)
STOP_BETA = 50.0  # [1/s] the joints' stop time soft max: at most ln(2 nq) / beta (50 ms, nq = 6) above the max; the
# fewest iterations on the test window of tests/test_ssm.py (beta 200: 83 fatrop iterations, 100: 42, 50: 20, 25: 20)
PERMITTED_RAMP = 0.1  # [m/s] delta of the Annex A allowance: the full S_p from v_perm on, none below v_perm - delta
SSM_VALUES = ("reaction_time", "inverse_deceleration", "human_speed", "measured_speed", "margin")
"""The ``ssm`` parameter, in order: T_r [s], 1/a [s^2/m], v_h when constant (else 0) [m/s], 1 when v_h is the
forecast's (else 0) [-], C + Z_d + Z_r [m] (:func:`casadi_hri.planner.ssm.ssm_vector` fills it from MonitorSettings)."""
MAX_SSM_VALUE = 1e6
SSM_PARAMETERS = (
    Parameter("human_permitted", ("human",), valid=(0.0, MAX_SSM_VALUE)),  # Annex A v_perm of each point [m/s]
    Parameter("ssm", (len(SSM_VALUES),), valid=(0.0, MAX_SSM_VALUE)),  # SSM_VALUES
    Parameter("ssm_stop", ("nq",), valid=(0.0, MAX_SSM_VALUE)),  # 1 / the joints' acceleration limits [s^2/rad]
)
"""The SSM rows' parameters (with ``ProblemSpec.ssm``), after the separation's."""
SSM_SPHERES = Parameter("separation_spheres", ("spheres", SPHERE_ROWS), per_knot=True)
"""The screened spheres with the SSM rows (instead of the separation's [mean, R]), written by the solver."""


def smooth_max(a: ca.SX, b: ca.SX | float, eps: float) -> ca.SX:
    """(a + b + sqrt((a - b)^2 + eps^2)) / 2: smooth, >= max(a, b), at most eps / 2 above it."""
    return 0.5 * (a + b + ca.sqrt((a - b) ** 2 + eps**2))


def stop_time(u: ca.SX, inverse_acceleration: ca.SX) -> ca.SX:
    """T_joint [s], a smooth upper bound of max_k |u_k| / a_k (log-sum-exp over +-u_k / a_k; at most ln(2 nq) /
    :data:`STOP_BETA` above): the stop that keeps the path, as the monitor's ``stop_time``."""
    scaled = u * inverse_acceleration
    return -soft_min(ca.vertcat(-scaled, scaled), STOP_BETA)


def protective_distance(v_r: ca.SX, v_h: ca.SX, t_joint: ca.SX, params: ca.SX) -> ca.SX:
    """S_p [m] of the monitor for approach speeds v_r, v_h >= 0 [m/s] and the joints' stop time [s] (``params``: the
    ``ssm`` parameter, :data:`SSM_VALUES`)."""
    t_r, inverse_a, margin = params[0], params[1], params[4]
    t_s = smooth_max(v_r * inverse_a, t_joint, TIME_EPS)
    return v_h * (t_r + t_s) + v_r * t_r + 0.5 * v_r * t_s + margin


def allowance(v: ca.SX, permitted: ca.SX) -> ca.SX:
    """g(v) in [0, 1]: the share of S_p required at approach speed v [m/s] for a permitted speed v_perm (C1,
    1 from v_perm on, 0 below v_perm - :data:`PERMITTED_RAMP`)."""
    s = ca.fmin(ca.fmax((v - permitted + PERMITTED_RAMP) / PERMITTED_RAMP, 0), 1)
    return s * s * (3 - 2 * s)


def ssm_pairs(
    points: ca.SX, velocities: ca.SX, lengths: list[float], spheres: ca.SX, t_joint: ca.SX, d_min: ca.SX, params: ca.SX
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """The SSM pair values h_ij, capsule-major ((m - 1) K,) [m], each pair's S_p [m] and its chance value (the
    same shape; equal to :func:`casadi_hri.core.separation.pair_margins`, from the same geometry).

    Args:
        points: robot link origins (3, m) [m].
        velocities: their velocities (3, m) [m/s].
        lengths: the numeric axis lengths [m] (:func:`casadi_hri.core.separation.pair_margins`).
        spheres: (SPHERE_ROWS, K) columns [mean, R_j, velocity, v_perm] (R_j with d_min: the chance radius).
        t_joint: the joints' stop time [s] (:func:`stop_time`).
        d_min: the chance row's d_min [m] (taken off R_j: the SSM distance has the monitor's margins instead).
        params: the ``ssm`` parameter (:data:`SSM_VALUES`).
    """
    values, protective, chance = [], [], []
    v_const, measured = params[2], params[3]
    for i, length in enumerate(lengths):
        a, step = points[:, i], points[:, i + 1] - points[:, i]
        va, dv = velocities[:, i], velocities[:, i + 1] - velocities[:, i]
        for j in range(spheres.shape[1]):
            mean, radius, mean_dot, permitted = spheres[:3, j], spheres[3, j], spheres[4:7, j], spheres[7, j]
            t = ca.fmin(ca.fmax(ca.dot(mean - a, step) / length**2, 0), 1) if length > 0 else 0
            rel = mean - (a + t * step)
            dist2 = ca.sumsqr(rel)
            n = rel / ca.sqrt(dist2 + DIRECTION_EPS**2)
            v_r = smooth_max(ca.dot(va + t * dv, n), 0, SPEED_EPS)
            v_h = v_const + measured * smooth_max(-ca.dot(mean_dot, n), 0, SPEED_EPS)
            s_p = protective_distance(v_r, v_h, t_joint, params)
            required = radius - d_min + s_p * allowance(v_r, permitted)
            values.append((dist2 - required**2) / (2 * required))
            protective.append(s_p)
            chance.append((dist2 - radius**2) / (2 * radius))
    return ca.vertcat(*values), ca.vertcat(*protective), ca.vertcat(*chance)


def point_motion(fk: ca.Function, nq: int) -> ca.Function:
    """SX Function ``(q, u) -> (points (3, m), velocities (3, m))``: the link origins and J(q) u [m/s]."""
    q, u = ca.SX.sym("q", nq), ca.SX.sym("u", nq)
    points = fk(q)[0]
    velocities = ca.reshape(ca.jtimes(ca.vec(points), q, u), points.shape[0], points.shape[1])
    return ca.Function("point_motion", [q, u], [points, velocities], ["q", "u"], ["points", "velocities"])


def ssm_row_function(fk: ca.Function, nq: int, lengths: list[float], n_spheres: int, dt: float) -> ca.Function:
    """SX Function ``(x, u, here, next, separation, ssm, stop) -> h``: one stage's row without the slack, the soft
    minimum of the chance values of knot k+1 and the SSM values of knots k and k+1 (see the module).

    ``here``, ``next``: knots k's and k+1's screened spheres (SPHERE_ROWS K,); ``separation``: [d_min, kappa,
    penalty]; ``ssm``: :data:`SSM_VALUES`; ``stop``: 1 / the joints' acceleration limits (nq,) [s^2/rad].
    """
    x, u = ca.SX.sym("x", nq), ca.SX.sym("u", nq)
    here, ahead = (ca.SX.sym(name, SPHERE_ROWS * n_spheres) for name in ("here", "next"))
    separation, params, stop = ca.SX.sym("separation", 3), ca.SX.sym("ssm", len(SSM_VALUES)), ca.SX.sym("stop", nq)
    motion = point_motion(fk, nq)
    t_joint = stop_time(u, stop)
    values = []
    for q, spheres in ((x, here), (x + dt * u, ahead)):
        columns = ca.reshape(spheres, SPHERE_ROWS, n_spheres)
        points, velocities = motion(q, u)
        values.append(ssm_pairs(points, velocities, lengths, columns, t_joint, separation[0], params))
    h = soft_min(ca.vertcat(values[1][2], values[0][0], values[1][0]), SOFT_MIN_BETA)  # chance of k+1, SSM of k, k+1
    inputs = [x, u, here, ahead, separation, params, stop]
    return ca.Function("ssm_row", inputs, [h], ["x", "u", "here", "next", "separation", "ssm", "stop"], ["h"])


def mean_velocities(means: ca.MX, knots: int, dt: float) -> ca.MX:
    """The forecast means' velocities (3 J, knots) [m/s] from their columns (3 J, knots) [m]: central differences
    inside, one-sided at the first and last knot (NumPy's ``gradient``)."""
    if knots == 1:
        return ca.MX.zeros(means.shape)
    columns = [(means[:, 1] - means[:, 0]) / dt]
    columns += [(means[:, k + 1] - means[:, k - 1]) / (2 * dt) for k in range(1, knots - 1)]
    columns.append((means[:, -1] - means[:, -2]) / dt)
    return ca.horzcat(*columns)


def ssm_screen_function(problem: Any, lengths: list[float]) -> ca.Function:
    """Function ``(w, p) -> (margins, spheres)`` screening knots 0..N of the decision vector w for the SSM rows:
    ``margins`` (N+1, C), per knot and candidate sphere (C: the J predicted points, or ``spec.body_spheres``) the
    smallest value over the capsules of the rows that hold it (the chance value and the SSM value on arrival at
    x_{k-1} + dt u_{k-1}, the SSM value on departure at x_k with u_k), and ``spheres`` (N+1, C, SPHERE_ROWS) its
    [mean, R, velocity, v_perm], in C order.

    Args:
        problem: the :class:`~casadi_hri.core.problem.Problem` (which imports this module).
        lengths: its capsule axis lengths [m].
    """
    s, nq, L, robot = problem.spec, problem.robot.nq, problem.layout, problem.robot
    J, N = len(s.human_joints), s.horizon
    q, u = ca.SX.sym("q", nq), ca.SX.sym("u", nq)
    means, covs, velocities = ca.SX.sym("means", 3, J), ca.SX.sym("covs", 9, J), ca.SX.sym("velocities", 3, J)
    radii, permitted, separation = ca.SX.sym("radii", J), ca.SX.sym("permitted", J), ca.SX.sym("separation", 3)
    params, stop = ca.SX.sym("ssm", len(SSM_VALUES)), ca.SX.sym("stop", nq)
    C = problem.n_candidates
    c_means, c_covs, c_radii, c_velocities, c_permitted = candidate_spheres(
        s.body_spheres, means, covs, radii, velocities, permitted
    )
    spheres = ca.vertcat(c_means, required_distances(robot.body_radius, c_covs, c_radii, separation).T, c_velocities)
    spheres = ca.vertcat(spheres, c_permitted.T)
    points, point_velocities = point_motion(problem.fk, nq)(q, u)
    ssm, _, chance = ssm_pairs(points, point_velocities, lengths, spheres, stop_time(u, stop), separation[0], params)
    per_sphere = [ca.reshape(v, C, len(lengths)) for v in (ssm, chance)]
    depart, arrive = (ca.vertcat(*[ca.mmin(m[j, :]) for j in range(C)]) for m in per_sphere)
    arrive = ca.fmin(arrive, depart)
    inputs = [q, u, means, covs, velocities, radii, permitted, separation, params, stop]
    knot = ca.Function("ssm_screen_knot", inputs, [depart, arrive, ca.vec(spheres)])

    w, p = ca.MX.sym("w", problem.decision.size), ca.MX.sym("p", L.size)
    X, U_ext = problem.stage_inputs(w, p)[:2]
    means_all = L.symbolic(p, "human_means", 3 * J)
    velocities_all = mean_velocities(means_all, s.knots, s.dt)
    states = ca.horzcat(X[:, :N], X[:, :N] + s.dt * U_ext[:, :N])  # departures from knots 0..N-1, arrivals 1..N
    depart_all, arrive_all, spheres_all = knot.map(2 * N, "serial")(
        states,
        ca.horzcat(U_ext[:, :N], U_ext[:, :N]),
        ca.reshape(_pairs_of_knots(means_all, N), 3, 2 * N * J),
        ca.reshape(_pairs_of_knots(L.symbolic(p, "human_covs", 9 * J), N), 9, 2 * N * J),
        ca.reshape(_pairs_of_knots(velocities_all, N), 3, 2 * N * J),
        L.symbolic(p, "human_radii", J),
        L.symbolic(p, "human_permitted", J),
        L.symbolic(p, "separation", 3),
        L.symbolic(p, "ssm", len(SSM_VALUES)),
        L.symbolic(p, "ssm_stop", nq),
    )
    big = ca.MX(C, 1) + 1e30
    margins = ca.fmin(ca.horzcat(depart_all[:, :N], big), ca.horzcat(big, arrive_all[:, N:]))
    spheres_knots = ca.horzcat(spheres_all[:, :N], spheres_all[:, -1:])  # knots 0..N-1 from departures, N on arrival
    return ca.Function("separation_screen", [w, p], [margins, spheres_knots], ["w", "p"], ["margins", "spheres"])


def _pairs_of_knots(columns: ca.MX, N: int) -> ca.MX:
    """Per-knot columns (., N+1) as the departures' knots 0..N-1 followed by the arrivals' knots 1..N (., 2N)."""
    return ca.horzcat(columns[:, :N], columns[:, 1:])
