"""The stated limits of every size a user controls, in one place (README "Limits").

A value beyond its limit raises an error whose message names the limit (``MAX_HORIZON = 100``), so that nothing a user
writes in a scenario, on the command line or in a file can make casadi_hri allocate or compute without bound.
"""

from __future__ import annotations

import math

from casadi_hri.exceptions import CasadiHriError, ConfigError

# The NLP and the run
MIN_HORIZON = 1
MAX_HORIZON = 100  # intervals N of a window (the generated C does not grow with N, the interpreted SX does)
MAX_BODY_SPHERES = 1000  # candidate spheres of the separation rows' screening (PROTOCOL's body model: 170)
MIN_DT = 1e-3  # [s] knot spacing
MAX_GOALS = 20  # the legibility goal set (the true goal and task.other_goals); the NLP grows with it
MAX_WEIGHT = 1e6  # [-] a cost weight: the weighted cost stays far below the solver's output bound (OUTPUT_BOUND)
MAX_COORDINATE = 10.0  # [m] |coordinate| of a goal, object, EE or human position and of the table plane: beyond, the
# legibility exponentials overflow (and no arm reaches)
MAX_DT = 1.0  # [s]
MAX_WINDOWS = 2000  # windows of a run, given (planner.windows) or implied (time_limit / (replan_every dt))
MAX_RUN_TIME = 600.0  # [s] task time of a run: planner.time_limit, or the knots that the windows execute
MIN_TASK_KNOTS = 1
MAX_TASK_KNOTS = 10_000  # task.task_knots, the knot at which the nominal path reaches the target
MAX_RUN_KNOTS = MAX_WINDOWS * MAX_HORIZON + 1  # executed knots of a result
MAX_RESULT_TIME = 1e6  # [s] |time| in a result (a run starts after the observed history)
MAX_ABS_TIME = 1e10  # [s] |an absolute time| given to the API (forecast times): a Unix clock reads 1.8e9 s
MAX_JOINT_POSITION = 1e3  # [rad] or [m] |q| of a measured or terminal state (160 turns; the solver's numbers overflow
# near 1e154, where fatrop then never returns)
MAX_MONITOR_INSTANTS = 1_000_000  # instants of a result's monitor trace (MAX_RUN_TIME of control steps at 1 kHz)
MAX_JSON_INT_DIGITS = 20  # digits of an integer in a result file (2**64 has 20; Python's int() refuses 4,300)
MAX_SEED = 2**32 - 1  # training and sampler seeds (what NumPy's legacy and scikit-learn's random states accept)

# The speed-and-separation monitor (scenario [monitor], MonitorSettings) and the loop (PlannerSettings, SimSettings)
MAX_REACTION_TIME = 10.0  # [s] T_r: a monitor that reacts later protects no one (S_h = v_h (T_r + T_s) grows with it)
MIN_DECELERATION = 0.01  # [m/s^2] a: the stop takes v / a (1 cm/s^2: a 1 m/s stop would take 100 s)
MAX_DECELERATION = 1000.0  # [m/s^2] ~100 g, beyond any arm's brakes
MAX_HUMAN_SPEED = 10.0  # [m/s] v_h: above a sprint (ISO 13855 uses 1.6 and 2.0 m/s)
MAX_MONITOR_DISTANCE = 10.0  # [m] C, Z_d, Z_r: beyond the size of a robot cell
MAX_ROBOT_MASS = 10_000.0  # [kg] m_R of Annex A, beyond any collaborative arm
MIN_CONTROL_RATE = 1.0  # [Hz] the monitor's rate (one tick per control period)
MAX_CONTROL_RATE = 1000.0  # [Hz] what robot drivers run (e.g. 1 kHz); the ticks of a run grow with it
MAX_GOAL_TOLERANCE = 1.0  # [m] goal_tolerance
MAX_ROT_TOLERANCE = math.pi  # [rad] rot_tolerance (any orientation is within pi)
MAX_REST_TOLERANCE = 10.0  # [rad/s] rest_tolerance, above every joint's velocity limit
MAX_STOP_KNOTS = 100  # stop_knots of the decelerate fallback (as MAX_HORIZON)

# Commands
MAX_BENCH_WINDOWS = 100  # bench --windows: windows per scenario; 100 give stable medians, more only lengthen the run
MIN_REPLAY_SPEED = 0.01  # replay --speed: the clip plays at FRAME_RATE x speed frames/s; slower is a still picture
MAX_REPLAY_SPEED = 100.0  # faster skips most frames (the longest run, MAX_RUN_TIME, plays in 6 s); 1e308 overflows

# Files
MAX_CONFIG_BYTES = 1_000_000  # a scenario or robot TOML, a cache metadata JSON
MAX_URDF_BYTES = 20_000_000
MAX_CSV_BYTES = 100_000_000  # a recording or stored prediction
MAX_RECORDING_ROWS = 100_000  # rows of a recording or stored prediction (1000 s at 100 Hz)
MAX_RESULT_BYTES = 100_000_000  # a result JSON
MAX_MODEL_BYTES = 50_000_000  # a predictor model .npz, expanded (the sum of its arrays)


# Robots
# Joints of a URDF, fixed ones included: 4x the largest fixed-base robot of example-robot-data (tiago_dual, 129).
# Pinocchio's URDF parser takes time quadratic in a chain's length (1,000 joints 0.12 s, 3,000 joints 3.6 s) and
# crashes the process (a segmentation fault: its recursion overflows the stack) at 4,000.
MAX_URDF_JOINTS = 500
# Planned joints (movable, not locked): the NLP has 2 nq variables per knot and the symbolic FK grows with nq (100
# joints: 0.5 s to build); an arm plans 6-7, two arms and a torso about 20 (tiago_dual, 101 movable joints with its
# wheels, casters and fingers, must lock some).
MAX_PLANNED_JOINTS = 50
# [m] |a coordinate| of a position a task gives in the world frame (its goals and object): what the solver accepts
# (MAX_COORDINATE: the legibility term's exponentials overflow beyond), so a task beyond it fails at once.
MAX_WORKSPACE = MAX_COORDINATE
# [m] |a coordinate| of a robot's base in the world: its arm's reach around it stays within MAX_WORKSPACE.
MAX_BASE_OFFSET = 5.0
MAX_JOINT_COORDINATE = 100.0  # [rad]/[m] |a task's start or target joint|: 16 turns of a continuous joint

# People (issue 27)
MAX_PEOPLE = 8  # people in the cell: of a problem (each adds its points to the distance term) and of a result, the
# designated one included (the replay draws a skeleton, a forecast and its ellipsoids for each; the export a table)
MAX_PERSON_ID_CHARS = 64  # characters of a person's id (Meshcat node names and file names are made from it)

# Human models
# Points of a human model: a forecast's J. The window solver grows with the points the spec plans against: building
# the interpreted one (Panda, N = 5) took 1.4 s for 11 points and 22 s and 545 MB for 200 (load 16 on 2 cores); the
# UOLA skeleton has 11, body trackers deliver 17 (COCO) to 33 (MediaPipe Pose).
MAX_HUMAN_POINTS = 100
# Spheres of a human body model's segments: the separation grows with them (the UOLA model has 170).
MAX_HUMAN_SPHERES = 2000


def _show(value: float) -> str:
    """A number for a message: integers in full (up to 15 digits), others in %g."""
    return str(value) if isinstance(value, int) and abs(value) < 10**15 else f"{value:g}"


def check_at_most(value: float, limit: str, what: str, error: type[CasadiHriError] = ConfigError) -> None:
    """Raise ``error`` naming ``limit`` (a name of this module) when ``value`` exceeds it.

    Args:
        value: the size.
        limit: the limit's name, e.g. "MAX_HORIZON".
        what: what the value is, for the message (e.g. "planner.horizon").
        error: the error class.
    """
    bound = globals()[limit]
    if not value <= bound:
        raise error(f"{what} = {_show(value)} is beyond the limit {limit} = {_show(bound)} (casadi_hri/limits.py)")


def check_at_least(value: float, limit: str, what: str, error: type[CasadiHriError] = ConfigError) -> None:
    """Raise ``error`` naming ``limit`` when ``value`` is below it (see :func:`check_at_most`)."""
    bound = globals()[limit]
    if not value >= bound:
        raise error(f"{what} = {_show(value)} is below the limit {limit} = {_show(bound)} (casadi_hri/limits.py)")


def check_run_length(windows: int | None, time_limit: float, replan_every: int, horizon: int, dt: float) -> None:
    """Raise ConfigError unless a run's windows and task time are within MAX_WINDOWS and MAX_RUN_TIME.

    Args:
        windows: the windows of the run, or None to run until the goal or ``time_limit``.
        time_limit: the task time after which a run without ``windows`` stops [s].
        replan_every: knots executed per window.
        horizon: intervals N of a window (the last window of a ``windows`` run executes all of them).
        dt: knot spacing [s].
    """
    if windows is None:
        check_at_most(time_limit, "MAX_RUN_TIME", "time_limit [s]")
        implied = math.ceil(time_limit / (replan_every * dt) - 1e-9)
        check_at_most(implied, "MAX_WINDOWS", f"the windows implied by time_limit {time_limit:g} s at dt {dt:g} s")
        return
    check_at_most(windows, "MAX_WINDOWS", "windows")
    check_at_most(((windows - 1) * replan_every + horizon) * dt, "MAX_RUN_TIME", "the task time of the windows [s]")
