"""The people a planner plans around: one slot per person its problem is built for (``ProblemSpec.people``), the
designated person (the one the task is for) first, and how their forecasts become the window's human inputs.

A step is given one :class:`~casadi_hri.planner.forecast.Forecast` (the designated person; the other slots empty)
or a sequence of them, one per slot in slot order, None for a slot whose person is absent. An absent person is
masked: their points are parked at :data:`PARKED` (far from any robot, so that no screening picks their spheres and
no separation row binds) and their ``people_present`` entry is 0 (the distance term weighs them 0). Nothing is
recompiled when people come and go. A forecast that is present but unusable (stale, NaN, not positive definite)
fails the whole step: a person the sensor lost is not a person who left.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from casadi_hri.core.spec import ProblemSpec
from casadi_hri.exceptions import ConfigError
from casadi_hri.human.model import HumanModel
from casadi_hri.limits import MAX_COORDINATE
from casadi_hri.planner.forecast import Forecast
from casadi_hri.planner.inputs import forecast_argument, forecast_window
from casadi_hri.planner.outcome import Outcome

PARKED = np.array([0.0, 0.0, 1.0 - MAX_COORDINATE])  # [m] an absent person's points: 9 m below the robot's base
PARKED_VARIANCE = 1e-4  # [m^2] their covariance's diagonal (1 cm standard deviation)

Window = tuple[np.ndarray, np.ndarray]  # a person's means (K, J, 3) [m] and covariances (K, J, 3, 3) at the knots


class People:
    """The person slots of a planner.

    Args:
        models: the body model of each slot, the designated person's first (one HumanModel: one person).
        spec: the problem's structure; its ``people`` (or, for one person, its ``human_joints``) fit the models.

    Attributes:
        models: the body model of each slot.
        rows: each slot's spec points as rows of its model's points.
        slices: each slot's points within ``spec.human_joints``.
        whole: whether each slot's spec points are all of its model's points, in order.

    Raises:
        ConfigError: another number of models than the spec's people, or a slot's points that its model lacks.
    """

    def __init__(self, models: HumanModel | Sequence[HumanModel], spec: ProblemSpec) -> None:
        given = models
        models = (
            (models,) if isinstance(models, HumanModel) else tuple(models) if isinstance(models, list | tuple) else ()
        )
        if not models or not all(isinstance(m, HumanModel) for m in models):
            raise ConfigError(
                f"Planner human = {given!r:.200} is a {type(given).__name__}; expected a HumanModel or a sequence of "
                "them (one per person)"
            )
        if len(models) != spec.n_people:
            raise ConfigError(
                f"{len(models)} human models were given but the problem spec was built for {spec.n_people} "
                f"people (ProblemSpec.people = {list(spec.people)})"
            )
        self.models, self.slices = models, spec.person_slices
        self.rows = []
        for slot, (model, rows) in enumerate(zip(models, self.slices, strict=True)):
            names = spec.human_joints[rows]
            missing = [name for name in names if name not in model.points]
            if missing:
                whose = "" if len(models) == 1 else f" of person {slot}"
                raise ConfigError(
                    f"spec.human_joints{whose} {missing} are not points of the human model {model.name!r} "
                    f"(its points: {list(model.points)})"
                )
            self.rows.append(model.rows(names))
        self.whole = [rows == list(range(model.size)) for model, rows in zip(models, self.rows, strict=True)]
        self.single = len(models) == 1

    def arguments(self, forecast: object) -> tuple[Forecast | None, ...]:
        """The forecast of each slot (None: absent) from a step's ``forecast`` argument.

        Raises:
            ConfigError: not a Forecast, None or a sequence of them; more forecasts than slots; a forecast of
                another model than its slot's, or of another number of points; two people with one id.
        """
        if forecast is None or isinstance(forecast, Forecast):
            given: tuple = (forecast,)
        elif isinstance(forecast, list | tuple):
            given = tuple(forecast)
        else:
            raise ConfigError(
                f"forecast must be a casadi_hri.Forecast, None or a sequence of them (one per person), got "
                f"{type(forecast).__name__}"
            )
        if len(given) > len(self.models):
            raise ConfigError(
                f"{len(given)} people's forecasts were given but the problem was built for {len(self.models)} "
                "(ProblemSpec.people)"
            )
        slots = []
        for slot, (f, model) in enumerate(zip(given, self.models, strict=False)):
            if isinstance(f, Forecast) and f.human is not None and f.human != model:
                raise ConfigError(
                    f"the forecast of person {slot} ({f.person!r}) is of the human model {f.human.name!r} but the "
                    f"planner declared {model.name!r} for that person"
                )
            slots.append(forecast_argument(f, model.size, model.name))
        ids = [f.person for f in slots if f is not None and f.person]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"two people share an id: {ids}")
        return (*slots, *(None,) * (len(self.models) - len(slots)))

    def windows(
        self, forecasts: tuple[Forecast | None, ...], times: np.ndarray, max_age: float, missing_reason: str
    ) -> tuple[list[Window | None] | None, tuple[Outcome, str] | None]:
        """Each slot's forecast at the knot ``times`` [s] (None: absent), or why there are none (see
        :func:`~casadi_hri.planner.inputs.forecast_window`): no person at all, or one whose forecast is unusable.

        With one slot, its window is returned at the knot times as it is when it is already there (the window's
        parameter function checks its values)."""
        if all(f is None for f in forecasts):
            window, failure = forecast_window(None, times, max_age, True, missing_reason)
            return None, failure
        windows = []
        for slot, f in enumerate(forecasts):
            if f is None:
                windows.append(None)
                continue
            window, failure = forecast_window(f, times, max_age, self.single and self.whole[0], missing_reason)
            if failure is not None:
                who = "" if self.single else f"person {slot} ({f.person!r}): "
                return None, (failure[0], who + failure[1])
            windows.append(window)
        return windows, None

    def write(self, means: np.ndarray, covs: np.ndarray, windows: list[Window | None]) -> np.ndarray:
        """Write the slots' spec points into the window function's inputs ``means`` (K, sum J, 3) and ``covs``
        (K, sum J, 3, 3), the absent ones parked; return ``people_present`` (slots,), 1 or 0."""
        present = np.zeros(len(self.models))
        slots = zip(windows, self.rows, self.whole, self.slices, strict=True)
        for slot, (window, rows, whole, where) in enumerate(slots):
            if window is None:
                means[:, where], covs[:, where] = PARKED, PARKED_VARIANCE * np.eye(3)
                continue
            present[slot] = 1.0
            if whole:
                means[:, where], covs[:, where] = window
            else:
                means[:, where], covs[:, where] = window[0][:, rows], window[1][:, rows]
        return present

    def others(
        self, forecasts: tuple[Forecast | None, ...], windows: list[Window | None] | None, times: np.ndarray
    ) -> tuple[Forecast, ...]:
        """The forecasts that a step used of the people present besides the designated one, at the knot ``times``
        [s] (all of each model's points; none when the step used none)."""
        if self.single or windows is None:
            return ()
        used = zip(forecasts[1:], windows[1:], self.models[1:], strict=True)
        return tuple(Forecast(times, *w, person=f.person, human=m) for f, w, m in used if w is not None)


def people_spec(spec: ProblemSpec, models: Sequence[HumanModel]) -> ProblemSpec:
    """``spec`` (of one person, the designated, ``models[0]``) for several people: every other model's points
    appended and, when ``spec.body_spheres`` is given, each other model's sphere body model on its own points.

    Raises:
        ConfigError: no models, or a spec of several people already.
    """
    if not models or spec.people:
        raise ConfigError(f"people_spec needs a one-person spec and at least one human model, got {len(models)}")
    joints = [spec.human_joints, *(model.points for model in models[1:])]
    counts = [len(j) for j in joints]
    body, start = spec.body_spheres, len(spec.human_joints)
    if spec.body_spheres:
        for model in models[1:]:
            body += tuple((a + start, b + start, f, r) for a, b, f, r in model.body_spheres(model.points))
            start += model.size
    flat = tuple(name for names in joints for name in names)
    return replace(spec, human_joints=flat, people=tuple(counts) if len(counts) > 1 else (), body_spheres=body)
