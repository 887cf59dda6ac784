"""The people of a replay (issue 27): the designated person and the others, each with their skeleton, forecast and
ellipsoids in their own colour.

The designated person (``human_truth``, the replans' ``human_means``) is drawn under ``human/truth``,
``human/prediction`` and ``human/ellipsoids``; each other person (``RunResult.others``, the replans' ``others``)
under ``human/<key>/truth``, ``/prediction`` and ``/ellipsoids``, ``<key>`` their id made safe by
:func:`casadi_hri.sim.person_keys.person_keys`, in the colours of :data:`casadi_hri.viz.builder.PERSON_COLORS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from casadi_hri.exceptions import DataFileError
from casadi_hri.human.motion import JOINT_NAMES
from casadi_hri.interpolation import interp_rows
from casadi_hri.limits import check_at_most
from casadi_hri.sim.person_keys import person_keys
from casadi_hri.sim.result import RunResult
from casadi_hri.viz.builder import (
    COVS_KEY,
    PERSON_PARTS,
    _array,
    _check_times,
    _SceneBuilder,
    ellipsoid_shape,
    node_name,
)

DESIGNATED_LABEL = "person"  # the designated person's label when the result names no one

# A forecast window: its start [s], means (n, J, 3) [m] and covariances (n, J, 3, 3) [m^2] or None.
Window = tuple[float, np.ndarray, np.ndarray | None]


@dataclass(frozen=True)
class Person:
    """One person of the replay.

    Attributes:
        label: their id for the page's texts (plain text; the page shows it through ``textContent``).
        path: their node under the scene root: ``human`` (the designated person) or ``human/<key>``.
        colors: the COLORS names of their skeleton, forecast means and ellipsoids.
        truth: their ground-truth joints at the animation frames (F, 11, 3) [m], or None when the result has none.
        windows: their forecast of each replan that has one, in order.
    """

    label: str
    path: str
    colors: tuple[str, str, str]
    truth: np.ndarray | None
    windows: list[Window]

    @property
    def designated(self) -> bool:
        return self.path == "human"


def people(result: RunResult, frame_times: np.ndarray) -> list[Person]:
    """The designated person first, then the others in the order of ``result.others``.

    Args:
        result: the run.
        frame_times: the animation's frame times (F,) [s].

    Raises:
        DataFileError: more than MAX_PEOPLE people, others without a ground-truth time line, a forecast of someone
            who is not among the others, or a field of the wrong shape (named, e.g. ``others[1].joints``).
    """
    check_at_most(
        len(result.others) + 1, "MAX_PEOPLE", "the people of the result (the designated one included)", DataFileError
    )
    joints = len(result.human_joints)
    truth_t = None
    if result.human_truth:
        truth_t = _array(result.human_truth.get("times"), (None,), "human_truth.times")
        _check_times(truth_t, "human_truth.times")
    elif result.others:
        raise DataFileError("result field 'others' needs 'human_truth': their joints are at its times")

    def truth(joints_value: object, what: str) -> np.ndarray | None:
        if truth_t is None:
            return None
        return interp_rows(frame_times, truth_t, _array(joints_value, (len(truth_t), len(JOINT_NAMES), 3), what))

    windows: list[list[Window]] = [[] for _ in range(len(result.others) + 1)]
    index = {str(other.get("id")): i + 1 for i, other in enumerate(result.others)}
    for r, rec in enumerate(result.replans):
        if np.size(rec.human_means):
            means = _array(rec.human_means, (None, joints, 3), f"replans[{r}].human_means")
            covs = getattr(rec, COVS_KEY, None)
            windows[0].append((float(rec.time), means, _covs(covs, means, f"replans[{r}].{COVS_KEY}")))
        for j, forecast in enumerate(rec.others):
            where = f"replans[{r}].others[{j}]"
            if str(forecast.get("id")) not in index:
                raise DataFileError(f"result field '{where}.id' {str(forecast.get('id'))[:64]!r} is not in 'others'")
            means = _array(forecast.get("means"), (None, joints, 3), f"{where}.means")
            covs = _covs(forecast.get("covs"), means, f"{where}.covs")
            windows[index[str(forecast["id"])]].append((float(rec.time), means, covs))

    label = str(result.people[0]) if result.people else DESIGNATED_LABEL
    truth_j = result.human_truth.get("joints") if result.human_truth else None
    out = [Person(label, "human", PERSON_PARTS, truth(truth_j, "human_truth.joints"), windows[0])]
    keys = person_keys([str(other.get("id")) for other in result.others])
    for i, (key, other) in enumerate(zip(keys, result.others, strict=True)):
        colors = (f"person{i}_truth", f"person{i}_prediction", f"person{i}_ellipsoid")
        joints_i = truth(other.get("joints"), f"others[{i}].joints")
        out.append(Person(str(other.get("id")), f"human/{key}", colors, joints_i, windows[i + 1]))
    return out


def _covs(value: object, means: np.ndarray, what: str) -> np.ndarray | None:
    """Covariances (n, J, 3, 3) [m^2] matching ``means`` (n, J, 3), or None when the record stores none (empty)."""
    if value is None or not np.size(value):
        return None
    return _array(value, (*means.shape, 3), what)


def draw(b: _SceneBuilder, person: Person, names: list[str], frame_times: np.ndarray, dt: float) -> tuple[bool, bool]:
    """A person's ground-truth skeleton, their current forecast's means at the animation time (translucent) and,
    when every window stores covariances, their 95 % ellipsoids.

    Args:
        b: the scene.
        person: the person.
        names: the forecast's joint names (``result.human_joints``).
        frame_times: the animation's frame times (F,) [s].
        dt: the forecast's knot spacing [s] (0 when unknown: no forecast drawn).

    Returns:
        Whether the means and the ellipsoids were drawn.
    """
    truth_color, means_color, ellipsoid_color = person.colors
    if person.truth is not None:
        b.skeleton(f"{person.path}/truth", list(JOINT_NAMES), person.truth, truth_color)
    if not person.windows or dt <= 0:
        return False, False
    starts = np.array([w[0] for w in person.windows])
    current = np.clip(np.searchsorted(starts, frame_times + 1e-9, side="right") - 1, 0, len(person.windows) - 1)
    means = np.zeros((len(frame_times), len(names), 3))
    covs = np.zeros((len(frame_times), len(names), 3, 3))
    have_covs = all(w[2] is not None for w in person.windows)
    for f, (t, w) in enumerate(zip(frame_times, current, strict=True)):
        start, m, c = person.windows[w]
        knot_times = start + dt * np.arange(len(m))
        means[f] = interp_rows(np.array([t]), knot_times, m)[0]
        if have_covs:
            covs[f] = interp_rows(np.array([t]), knot_times, c)[0]
    b.skeleton(f"{person.path}/prediction", names, means, means_color, 0.6)
    if not have_covs:
        return True, False
    for j, name in enumerate(names):
        node = b.put(f"{person.path}/ellipsoids/{node_name(name)}", b.mg.Sphere(1.0), ellipsoid_color, 0.2)
        shapes = [ellipsoid_shape(c) for c in covs[:, j]]
        b.animation.pose(node, means[:, j], np.array([s[1] for s in shapes]))
        b.animation.add(node, "scale", "vector3", [[float(r) for r in s[0]] for s in shapes])
    return True, True
