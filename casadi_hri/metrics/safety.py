"""The speed-and-separation metrics of a control-rate trace (PROTOCOL.md, "Monitor")."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from casadi_hri.human.model import HumanModel
from casadi_hri.metrics.checks import as_points, same_length
from casadi_hri.metrics.paper import SEPARATION_THRESHOLD, separation
from casadi_hri.safety.monitor import SLOWED, STOPPED, SeparationRule


def _runs(flags: np.ndarray) -> int:
    """Number of maximal runs of True."""
    flags = np.asarray(flags, dtype=bool)
    return int(np.count_nonzero(flags[1:] & ~flags[:-1]) + (1 if flags.size and flags[0] else 0))


def monitor_metrics(
    origins: np.ndarray,
    human: np.ndarray,
    human_velocity: np.ndarray,
    states: Sequence[str],
    dt_control: float,
    monitor: SeparationRule,
    human_model: HumanModel,
    stop_times: np.ndarray | None = None,
) -> dict:
    """The speed-and-separation metrics of a control-rate trace (PROTOCOL.md, "Monitor").

    Step i runs from frame i to frame i + 1 with the robot's chord velocity ``(origins[i+1] - origins[i]) / dt``;
    the person is the measured one at frame i with its velocity. The violations are recomputed here from the
    positions (they do not trust the monitor's own decisions).

    Args:
        origins: Robot link origins at the n + 1 frames [m], shape (n + 1, m, 3).
        human: The measured points of ``human_model`` at the first n frames [m], shape (n, J, 3), or of several
            people (n, P, J, 3).
        human_velocity: Their velocities [m/s], the same shape.
        states: The monitor state of each step ("normal", "slowed", "stopped"), n entries.
        dt_control: Control period [s].
        monitor: The rule whose S_p and permitted speeds define a violation (``Monitor.rule``).
        human_model: The body model of ``human`` (its spheres; its regions are the rule's; ``Monitor.human``).
        stop_times: T_s of each step's stop at the joint acceleration limits [s] (``Monitor.stop_time``), shape
            (n,), or None for the rule's ``max_deceleration``.

    Returns:
        ``min_separation_control`` (PROTOCOL spheres, at the control frames) [m], ``contact_frames`` (separation
        < 0), ``violations`` (steps inside S_p faster than permitted), ``stops`` and ``stop_time`` [s],
        ``slowdowns`` and ``slow_time`` [s]; the separation and contacts are the nearest person's at each frame, a
        violation a step that violates the rule for anyone. With several people also ``people``: per person (in
        their order) ``min_separation_control``, ``contact_frames``, ``violations`` and ``intrusion``
        (∫ max(0, 0.20 m - separation) dt [m s] over the control frames).
    """
    several = np.ndim(human) == 4
    people = (human,) if not several else tuple(np.moveaxis(np.asarray(human, dtype=float), 1, 0))
    velocities = (human_velocity,) if not several else tuple(np.moveaxis(np.asarray(human_velocity), 1, 0))
    origins = as_points(origins, "origins", leading=2)
    n = len(states)
    frames = [
        _person_frames(origins, h, v, n, dt_control, monitor, human_model, stop_times)
        for h, v in zip(people, velocities, strict=True)
    ]
    sep = np.min([f[0] for f in frames], axis=0)
    violated = np.any([f[1] for f in frames], axis=0) if n else np.zeros(0, dtype=bool)
    state = np.asarray(states)
    metrics: dict = {
        "min_separation_control": float(np.min(sep)),
        "contact_frames": int(np.count_nonzero(sep[:n] < 0.0)),
        "violations": int(np.count_nonzero(violated)),
        "stops": _runs(state == STOPPED),
        "stop_time": float(np.count_nonzero(state == STOPPED) * dt_control),
        "slowdowns": _runs(state == SLOWED),
        "slow_time": float(np.count_nonzero(state == SLOWED) * dt_control),
    }
    if several:
        metrics["people"] = [
            {
                "min_separation_control": float(np.min(person_sep)),
                "contact_frames": int(np.count_nonzero(person_sep[:n] < 0.0)),
                "violations": int(np.count_nonzero(person_violated)),
                "intrusion": float(np.sum(np.maximum(0.0, SEPARATION_THRESHOLD - person_sep[:n])) * dt_control),
            }
            for person_sep, person_violated in frames
        ]
    return metrics


def _person_frames(
    origins: np.ndarray,
    human: np.ndarray,
    human_velocity: np.ndarray,
    n: int,
    dt_control: float,
    monitor: SeparationRule,
    human_model: HumanModel,
    stop_times: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """One person's separation at each frame (n,) [m] ([inf] without frames) and whether each step violates the
    rule against them (n,)."""
    human = as_points(human, "human", leading=2)
    human_velocity = as_points(human_velocity, "human_velocity", leading=2)
    same_length(human=human, human_velocity=human_velocity, steps=np.empty(n), frames=origins[:-1])
    centres, radii = human_model.spheres(human)
    centre_velocity, _ = human_model.spheres(human_velocity)
    violated = np.array(
        [
            monitor.assess(
                origins[i],
                (origins[i + 1] - origins[i]) / dt_control,
                centres[i],
                radii,
                centre_velocity[i],
                None if stop_times is None else float(stop_times[i]),
            ).violated
            for i in range(n)
        ],
        dtype=bool,
    )
    sep = separation(origins[:-1], human) if n else np.array([math.inf])
    return sep, violated
