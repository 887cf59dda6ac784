"""Why the NMPC loses: each trajectory split at the NMPC's last window, measured, and the cause stated."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from casadi_hri.exceptions import ConfigError
from casadi_hri.metrics.paper import SEPARATION_THRESHOLD
from casadi_hri.sim.result import finite_or_none
from casadi_hri.studies.scoring import (
    MethodEvaluation,
    SceneEvaluation,
)
from casadi_hri.studies.variants import (
    NMPC,
    Variant,
    weighted,
)

CAUSE_RATIO = 2.0  # [-] NMPC/full-horizon joint drift and last/other-window smoothness above which they name the cause
NULL_SHARE = 0.5  # [-] share of the joint drift in the EE position Jacobian's null space that makes it null-space drift
MAX_LISTED = 5  # scenes named in a diagnostic note before it only counts them
VANISHING_DRIFT = 1e-9  # guards the diagnostic's ratios against a zero denominator


@dataclass(frozen=True)
class Diagnostic:
    """A planner's trajectory on one scene, split at the first knot of the NMPC's last window (the window that
    fixes the joint target as a terminal constraint).

    Attributes:
        knot: First knot of the NMPC's last window.
        joint_drift: ‖q − q_nom‖ at that knot [rad] (q_nom: the task's nominal joint line).
        null_drift: Its part in the null space of the EE position Jacobian [rad].
        ee_drift: ‖EE(q) − EE(q_nom)‖ at that knot [m].
        nom_before: Nom over the knots before it [m].
        nom_last: Nom over the knots from it on [m].
        dst_before: Dst over the frames before its time [-].
        dst_last: Dst over the frames from its time on [-].
        smoothness_before: Mean weighted smoothness cost per executed control before it [-].
        smoothness_last: The same from it on [-].
        window_last: Smoothness cost of the last planning call's plan [-].
        window_others: Median smoothness cost of the other planning calls' plans [-] (NaN with one call).
    """

    knot: int
    joint_drift: float
    null_drift: float
    ee_drift: float
    nom_before: float
    nom_last: float
    dst_before: float
    dst_last: float
    smoothness_before: float
    smoothness_last: float
    window_last: float
    window_others: float


def diagnose(evaluation: MethodEvaluation, knot: int) -> Diagnostic:
    """Split a method's trajectory at ``knot`` (the first knot of the NMPC's last window) and measure each side.

    Raises:
        ConfigError: If ``knot`` is not an inner knot of the trajectory.
    """
    knots = len(evaluation.knot_times)
    if not 0 < knot < knots - 1:
        raise ConfigError(f"diagnostic knot {knot!r}; expected an inner knot in 1..{knots - 2}")
    split_time = evaluation.knot_times[knot]
    before = evaluation.frame_times < split_time
    safe = evaluation.separation > SEPARATION_THRESHOLD
    others = evaluation.window_smoothness[:-1]
    return Diagnostic(
        knot=knot,
        joint_drift=float(evaluation.joint_drift[knot]),
        null_drift=float(evaluation.null_drift[knot]),
        ee_drift=float(evaluation.ee_drift[knot]),
        nom_before=float(np.sum(evaluation.ee_drift[:knot])),
        nom_last=float(np.sum(evaluation.ee_drift[knot:])),
        dst_before=float(np.mean(safe[before])),
        dst_last=float(np.mean(safe[~before])),
        smoothness_before=float(np.mean(evaluation.smoothness[:knot])),
        smoothness_last=float(np.mean(evaluation.smoothness[knot:])),
        window_last=float(evaluation.window_smoothness[-1]) if evaluation.window_smoothness else np.nan,
        window_others=float(np.median(others)) if others else np.nan,
    )


def scene_diagnostics(scene: SceneEvaluation, nmpc: str, full: str) -> dict[str, Diagnostic]:
    """:func:`diagnose` of the NMPC and the full-horizon on one scene, both split at the NMPC's last window."""
    knot = scene.methods[nmpc].window_knots[-1]
    return {method: diagnose(scene.methods[method], knot) for method in (nmpc, full)}


def _median(values: Sequence[float]) -> float:
    return float(np.median(values))


def diagnostic_notes(scenes: Sequence[SceneEvaluation], nmpc: str, full: str) -> list[str]:
    """Why the NMPC loses to the full-horizon where it does (Nom worse or Dst lower), from the measured
    :class:`Diagnostic` of both on those scenes (medians over them), and the cause that the numbers support."""
    losing = [
        s
        for s in scenes
        if s.methods[nmpc].metrics.nom > s.methods[full].metrics.nom
        or s.methods[nmpc].metrics.dst < s.methods[full].metrics.dst
    ]
    if not losing:
        return [f"{nmpc} loses to {full} (Nom worse or Dst lower) on no scene: nothing to diagnose."]
    diagnostics = [scene_diagnostics(s, nmpc, full) for s in losing]

    def med(method: str, field: str) -> float:
        return _median([getattr(d[method], field) for d in diagnostics])

    knots = sorted({d[nmpc].knot for d in diagnostics})
    where = f"{len(losing)}/{len(scenes)} scenes ({_scene_list(losing, scenes)})"
    split = f"knot {knots[0]}" if len(knots) == 1 else f"knots {knots}"
    n, f = nmpc, full
    drift_ratio, null_share, burst = _reconfiguration(
        med(n, "joint_drift"),
        med(f, "joint_drift"),
        med(n, "null_drift"),
        med(n, "window_last"),
        med(n, "window_others"),
    )
    per_scene = {
        s.scene: d
        for s, d in zip(losing, diagnostics, strict=True)
        if _reconfigures(
            *_reconfiguration(d[n].joint_drift, d[f].joint_drift, d[n].null_drift, d[n].window_last, d[n].window_others)
        )
    }
    nom_gap_last = med(n, "nom_last") - med(f, "nom_last")
    nom_gap_before = med(n, "nom_before") - med(f, "nom_before")
    dst_gaps = f"{med(f, 'dst_before') - med(n, 'dst_before'):+.3f} / {med(f, 'dst_last') - med(n, 'dst_last'):+.3f}"
    notes = [
        f"Diagnostic, {n} vs {f}, on the {where} where {n} has a worse Nom or a lower Dst; each trajectory split at "
        f"the first knot of {n}'s last window ({split}: the window with the joint target as a terminal constraint); "
        "medians over those scenes. "
        f"Nom before / in the last window: {med(n, 'nom_before'):.3f} / {med(n, 'nom_last'):.3f} vs "
        f"{med(f, 'nom_before'):.3f} / {med(f, 'nom_last'):.3f}. "
        f"Dst before / in the last window: {med(n, 'dst_before'):.3f} / {med(n, 'dst_last'):.3f} vs "
        f"{med(f, 'dst_before'):.3f} / {med(f, 'dst_last'):.3f}.",
        f"At that knot the joint-space distance to the task's nominal joint line is {med(n, 'joint_drift'):.3f} rad "
        f"for {n} vs {med(f, 'joint_drift'):.3f} rad for {f} ({drift_ratio:.1f}x); "
        f"{100 * null_share:.0f}% of {n}'s offset lies in the null space of the EE position Jacobian "
        f"({med(n, 'null_drift'):.3f} rad), and its EE is {med(n, 'ee_drift'):.3f} m from the nominal EE "
        f"({f}: {med(f, 'ee_drift'):.3f} m).",
        f"{n}'s last window costs smoothness {med(n, 'window_last'):.2f} vs a median {med(n, 'window_others'):.2f} "
        f"over its other windows ({burst:.1f}x); per executed control, smoothness {med(n, 'smoothness_before'):.3f} "
        f"before vs {med(n, 'smoothness_last'):.3f} in the last window ({f}: {med(f, 'smoothness_before'):.3f} vs "
        f"{med(f, 'smoothness_last'):.3f}).",
    ]
    nom_where = f"Nom worse by {nom_gap_before:+.3f} / {nom_gap_last:+.3f} before / in the last window"
    if _reconfigures(drift_ratio, null_share, burst):
        notes.append(
            f"Cause (from these numbers): {n} reaches its last window {drift_ratio:.1f}x farther from the nominal "
            f"joint line than {f}, {100 * null_share:.0f}% of it in the arm's null space, which the nominal term (EE "
            "positions only) does not penalise; the terminal joint target then forces a reconfiguration in the last "
            f"window ({burst:.1f}x the smoothness of the other windows); {nom_where}; Dst lower by {dst_gaps} "
            f"before / in the last window. {f} has the terminal target in its one NLP from knot 0 and spreads the "
            "reconfiguration over the task. What would fix it (not run "
            "here): keep every window near the joint line in the null space, e.g. a joint-space nominal term "
            "w·‖q − q_nom‖², or a terminal cost toward the joint target in every window."
        )
    else:
        notes.append(
            f"The last-window reconfiguration is not what these numbers show as the cause (it needs joint drift "
            f"and last-window smoothness both > {CAUSE_RATIO}x and a null-space share > {100 * NULL_SHARE:.0f}%; "
            f"measured {drift_ratio:.1f}x, {burst:.1f}x, {100 * null_share:.0f}%); {nom_where}; Dst lower by "
            f"{dst_gaps} before / in the last window."
        )
    largest = sorted(per_scene, key=lambda scene: per_scene[scene][n].window_last, reverse=True)[:MAX_LISTED]
    shown = "; ".join(
        f"{scene} (joint distance {d[n].joint_drift:.3f} vs {d[f].joint_drift:.3f} rad, last-window smoothness "
        f"{d[n].window_last:.2f} vs median {d[n].window_others:.2f}, Nom in the last window {d[n].nom_last:.3f} vs "
        f"{d[f].nom_last:.3f})"
        for scene, d in ((scene, per_scene[scene]) for scene in largest)
    )
    notes.append(
        f"Per scene, the same test finds the last-window reconfiguration on {len(per_scene)}/{len(losing)} of those "
        "scenes" + (f"; the largest last-window smoothness: {shown}." if per_scene else ".")
    )
    return notes


def _scene_list(subset: Sequence[SceneEvaluation], scenes: Sequence[SceneEvaluation]) -> str:
    """The names of a subset of the scenes, or of the rest ("all but ...") when that is shorter, or nothing when both
    exceed :data:`MAX_LISTED`."""
    names = [s.scene for s in subset]
    rest = [s.scene for s in scenes if s.scene not in names]
    if len(names) <= MAX_LISTED:
        return ", ".join(names)
    if not rest:
        return "all"
    if len(rest) <= MAX_LISTED:
        return "all but " + ", ".join(rest)
    return "per scene in the JSON"


def _reconfiguration(
    drift: float, full_drift: float, null_drift: float, window_last: float, window_others: float
) -> tuple[float, float, float]:
    """(NMPC/full-horizon joint drift, null-space share of the NMPC's drift, last/other-window smoothness) [-]."""
    return (
        drift / max(full_drift, VANISHING_DRIFT),
        null_drift / max(drift, VANISHING_DRIFT),
        window_last / max(window_others, VANISHING_DRIFT),
    )


def _reconfigures(drift_ratio: float, null_share: float, burst: float) -> bool:
    """Whether the ratios of :func:`_reconfiguration` show the last-window reconfiguration (thresholds
    :data:`CAUSE_RATIO`, :data:`NULL_SHARE`)."""
    return drift_ratio > CAUSE_RATIO and burst > CAUSE_RATIO and null_share > NULL_SHARE


def _plain_number(value: float) -> float | int | None:
    return value if isinstance(value, int) else finite_or_none(value)


def diagnostics_json(scenes: Sequence[SceneEvaluation], variants: Sequence[Variant]) -> dict:
    """Per scene and variant, the :class:`Diagnostic` of the NMPC and the full-horizon it is compared with (plain
    floats)."""
    return {
        scene.scene: {
            variant.label: {
                method: {name: _plain_number(value) for name, value in asdict(diagnostic).items()}
                for method, diagnostic in scene_diagnostics(
                    scene, weighted(NMPC, variant.label), variant.baseline
                ).items()
            }
            for variant in variants
        }
        for scene in scenes
    }
