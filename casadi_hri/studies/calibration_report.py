"""The calibration's outputs: the markdown page (the per-term scales and the two formulas side by side), the JSON
beside it and the weight set ``calibrated`` (:mod:`casadi_hri.studies.calibration` measures them)."""

from __future__ import annotations

import json
from pathlib import Path

from casadi_hri.core.costs import TERM_NAMES
from casadi_hri.provenance import command_line, machine_description, provenance, version
from casadi_hri.storage import atomic_write, make_folder
from casadi_hri.studies.calibration import Calibration
from casadi_hri.studies.weight_sets import CALIBRATED, WEIGHTS_DIR, WeightSet, write_weight_set
from casadi_hri.tables import pipe_table

SCHEMA = "casadi_hri.calibration/1"
HEADER = (
    "term",
    "authors' code",
    "ours",
    "mean abs(c_paper)",
    "mean abs(c_ours)",
    "s_t",
    "paper weight",
    "calibrated weight",
)
FORMULAS: dict[str, tuple[str, str]] = {  # term -> (the authors' code, ours); no "|" (markdown cells)
    "distance": ("Σ_h Σ_r 1/(abs(d)ᵀ Σ_h⁻¹ abs(d))", "Σ_h Σ_r 1/(dᵀ Σ_h⁻¹ d + ε), ε = 0.01"),
    "visibility": ("θ = acos(a·b / (‖a‖‖b‖ + 0.001)) [rad]", "(1 − cos θ)/σ_head [1/m]"),
    "legibility": (
        "1 − e_R/(Σ_G e_G + 1e-4), e_G = exp(‖G−S‖²/(dt(T−1))² − ‖G−x‖²/(dt(T−k))²)",
        "1 − e_R/Σ_G e_G, e_G = exp(‖G−S‖² − ‖G−x‖²)",
    ),
    "nominal": ("‖p_ee − p*_ee‖² [m²]", "the same"),
    "smoothness": ("‖u‖² [rad²/s²]", "the same"),
    "goal": ("‖p_goal − p_ee‖ + 1 − ⟨q_goal, q_ee⟩²", "ρ_δ(‖p_goal − p_ee‖) + 1 − ⟨q_goal, q_ee⟩², δ = 5 cm"),
}


def markdown(calibration: Calibration, command: str | None = None) -> str:
    """The calibration as a markdown page whose header names the command that made it."""
    lines = [
        f"<!-- Made by: {command or command_line()} (scripts/calibrate_weights.py runs the same); casadi_hri "
        f"{version()}; {machine_description()}. -->",
        "# Calibrated weights: a per-term unit conversion to the authors' cost terms",
        "",
        "s_t = mean abs(c_paper,t) / mean abs(c_ours,t) over the same knot samples; "
        "calibrated weight = paper weight × s_t.",
        "",
        *pipe_table(
            HEADER,
            (
                [
                    term,
                    *FORMULAS[term],
                    f"{calibration.paper_means[term]:.4g}",
                    f"{calibration.ours_means[term]:.4g}",
                    f"{calibration.scales[term]:.4g}",
                    f"{calibration.paper_weights[term]:g}",
                    f"{calibration.weights[term]:.4g}",
                ]
                for term in TERM_NAMES
            ),
        ),
    ]
    samples = ", ".join(f"{term} {count}" for term, count in calibration.samples.items())
    lines += [
        "",
        "## How",
        "",
        f"- Scenes: {len(calibration.scenes)} uola/train recordings placed at the paper's station (uola-train-N), "
        "those with at least one knot of ground truth after the observation and no motion-capture jump; no uola/dev "
        "recording and no paper scene is used. Used: " + ", ".join(str(n) for n in calibration.scenes) + ".",
        "- Robot: the task's straight joint line (start clamped as in the evaluation) cut into the NMPC's windows "
        "(6 knots, every 2 knots, 8 windows); legibility start = the window's first EE position, the authors' "
        "legibility with the window length T = 6.",
        f"- Human: ground-truth joint positions at the knot times; covariances of the {calibration.predictor!r} "
        "predictor made at each window's start (σ_head = sqrt(tr Σ_head / 3), as the planner packs it).",
        f"- Knot samples per term: {samples} (legibility and smoothness: knots 0..N−1 of each window, as in the "
        "authors' code).",
        "- A term that vanishes under both formulas (nominal, along the nominal path) gets s = 1; nominal and "
        "smoothness are the same formula in both codes.",
        "- Source of the authors' formulas: sscheele/comoto.jl, src/costs.jl (RSS_paper code); distance uses "
        "abs.(d) as that code does.",
        "",
    ]
    return "\n".join(lines)


def write_calibration(
    calibration: Calibration,
    path: Path,
    command: str | None = None,
    data_dir: Path | None = None,
    weights_dir: Path = WEIGHTS_DIR,
) -> Path:
    """Write the markdown page to ``path``, the same numbers as JSON beside it (``.json``), and the calibrated
    weights as the weight set ``calibrated`` in ``weights_dir``; ``command`` defaults to this process's command line.

    Returns:
        The weight set's path.
    """
    path = Path(path)
    atomic_write(make_folder(path.parent) / path.name, markdown(calibration, command))
    command = command or command_line()
    payload = {
        "schema": SCHEMA,
        "command": command,
        "provenance": provenance(data_dir),
        "data_dir": None if data_dir is None else str(data_dir),
        **calibration.to_dict(),
    }
    atomic_write(path.with_suffix(".json"), json.dumps(payload, indent=1) + "\n")
    weight_set = WeightSet(
        name=CALIBRATED,
        weights=calibration.weights,
        command=command,
        data_dir=str(data_dir),
        description=(
            f"paper weight x s_t, the per-term unit conversion to the authors' cost terms measured on "
            f"{len(calibration.scenes)} uola/train recordings ({path.name})"
        ),
        extra={"scales": calibration.scales},
    )
    return write_weight_set(weight_set, weights_dir)
