"""The written outputs of an evaluation: markdown tables, notes and the JSON payloads.

Over 400 lines because the paper and the uola-dev pages share their tables, notes and JSON writers; each writer is a
short function.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from casadi_hri.core.solver import SolverOptions
from casadi_hri.metrics.paper import latency_stats
from casadi_hri.provenance import machine_description, provenance, version
from casadi_hri.storage import atomic_write, make_folder
from casadi_hri.studies import monitored_table
from casadi_hri.studies.diagnostics import (
    diagnostic_notes,
    diagnostics_json,
)
from casadi_hri.studies.scoring import (
    LOWER_IS_BETTER,
    PAPER_COLUMNS,
    ROW_FORMAT,
    ROWS,
    Cell,
    SceneEvaluation,
    Table,
    missing_notes,
    pooled_latency,
)
from casadi_hri.studies.variants import (
    FULL_HORIZON,
    NMPC,
    NOMINAL,
    PLANNERS,
    Variant,
    variant_columns,
    weighted,
)
from casadi_hri.studies.weight_sets import WeightSet
from casadi_hri.tables import MISSING, pipe_table

PAPER_LATENCY_MS = 318.25  # [ms] the mean of paper-latencies-ms.txt, the paper's "318 ms"
SCHEMA = "casadi_hri.eval/1"
UOLA_FILES = ("uola_dev.md", "uola_dev_diagnostics.md", "uola_dev.json", "uola_dev.png")  # eval --scenes uola-dev


def uola_files(scene_set: str) -> tuple[str, ...]:
    """The files ``eval --scenes <scene_set>`` writes (:data:`UOLA_FILES` for uola-dev)."""
    return tuple(name.replace("uola_dev", scene_set.replace("-", "_")) for name in UOLA_FILES)


def paper_files(scenes: Sequence[int]) -> tuple[str, ...]:
    """The files that ``eval --paper`` writes into its output folder, for the paper scene numbers ``scenes``."""
    pages = ("paper_table.md", "paper_table_diagnostics.md", "paper_table.json", "paper_spider.png")
    return (*pages, *(f"paper_{number}.png" for number in scenes))


def format_cell(row: str, cell: Cell) -> str:
    """``mean (std)`` with the row's precision, or :data:`MISSING`."""
    if cell is None:
        return MISSING
    spec = ROW_FORMAT[row]
    return f"{cell[0]:{spec}} ({cell[1]:{spec}})"


def markdown_table(table: Table, columns: Sequence[str]) -> str:
    """A markdown table with one row per :data:`ROWS` entry present in ``table`` and the given columns."""
    rows = [
        [f"{row} {'↓' if row in LOWER_IS_BETTER else '↑'}", *(format_cell(row, table[row].get(c)) for c in columns)]
        for row in ROWS
        if row in table
    ]
    return "\n".join(pipe_table(["metric", *columns], rows))


def comparison_notes(table: Table, nmpc: str = NMPC, full: str = FULL_HORIZON) -> list[str]:
    """The NMPC-versus-full-horizon check of the issue (Nom no worse, Dst no lower), stated with numbers.

    Args:
        table: The summary table.
        nmpc: The NMPC's column.
        full: The full-horizon's column.
    """
    nom_nmpc, nom_full = table["Nom"][nmpc][0], table["Nom"][full][0]
    dst_nmpc, dst_full = table["Dst"][nmpc][0], table["Dst"][full][0]
    nom_ok, dst_ok = nom_nmpc <= nom_full, dst_nmpc >= dst_full
    return [
        f"{nmpc} Nom {nom_nmpc:.3f} vs {full} {nom_full:.3f}: "
        + ("no worse." if nom_ok else f"worse by {nom_nmpc - nom_full:.3f}."),
        f"{nmpc} Dst {dst_nmpc:.3f} vs {full} {dst_full:.3f}: "
        + ("no lower." if dst_ok else f"lower by {dst_full - dst_nmpc:.3f}."),
    ]


def solver_notes(
    scenes: Sequence[SceneEvaluation], mode: str, options: SolverOptions, planners: Sequence[str] = PLANNERS
) -> list[str]:
    calls = [s for scene in scenes for method in planners for s in scene.methods[method].statuses]
    failed = [s for scene in scenes for method in planners for s in scene.methods[method].unconverged]
    fallbacks = sum(scene.methods[method].fallbacks for scene in scenes for method in planners)
    return [
        f"Solver: {options.backend} ({mode}), max_iter {options.max_iter} ({options.ssm_max_iter} with the SSM rule), "
        f"tol {options.tol:g}; one planning "
        "thread" + (" (Ipopt with MUMPS, serial)." if options.backend == "ipopt" else "."),
        f"Solver calls: {len(calls)}, not converged: {len(failed)} {sorted(set(failed))}; fallbacks: {fallbacks}; "
        f"{truncated_note(scenes, planners)}.",
    ]


def truncated_note(scenes: Sequence[SceneEvaluation], planners: Sequence[str]) -> str:
    """How many solved plans the safety filter cut short, and whose."""
    cut = [f"{m} on {scene.scene}" for scene in scenes for m in planners if scene.methods[m].truncated]
    total = sum(scene.methods[m].truncated for scene in scenes for m in planners)
    return f"cut short by the safety filter: {total}" + (f" ({', '.join(cut)})" if cut else "")


def choices_notes() -> list[str]:
    return [
        "Our choices (PROTOCOL.md): Dst and Vis at 100 Hz frames against the ground truth (paper scenes: the "
        "stored means, row k at k·0.25 s); joints 2, 4, 6 limited to ±2.0594885 rad (the original simulator's "
        "clamp) for every method, start clamped the same way, so the Nominal's Nom is 0; Lat = pack + warm "
        "start + solve, build excluded.",
        "Full-horizon is the CoMOTO-style stand-in (same six terms and weights, whole task in one NLP, whole "
        "prediction known, target as terminal constraint); it is not CoMOTO. Paper columns are quoted, never "
        "re-measured; Leg-goal is not in the paper.",
    ]


def json_table(table: Table) -> dict:
    return {
        row: {column: None if cell is None else {"mean": cell[0], "std": cell[1]} for column, cell in cells.items()}
        for row, cells in table.items()
    }


def scenes_json(scenes: Sequence[SceneEvaluation]) -> dict:
    return {
        scene.scene: {
            method: {
                **evaluation.metrics.to_dict(),
                **evaluation.continuous.to_dict(),
                "latency_ms": latency_stats(evaluation.latencies) if evaluation.latencies else None,
                "statuses": list(evaluation.statuses),
                "fallbacks": evaluation.fallbacks,
            }
            for method, evaluation in scene.methods.items()
        }
        for scene in scenes
    }


def per_scene_note(scenes: Sequence[SceneEvaluation], nmpc: str, full: str) -> str:
    """Per scene: how often the NMPC's Nom is no worse and its Dst no lower than the full-horizon's, and where the
    Dst gap is largest (with the numbers)."""
    nom_wins = sum(s.methods[nmpc].metrics.nom <= s.methods[full].metrics.nom for s in scenes)
    dst_wins = sum(s.methods[nmpc].metrics.dst >= s.methods[full].metrics.dst for s in scenes)
    worst = max(scenes, key=lambda s: s.methods[full].metrics.dst - s.methods[nmpc].metrics.dst)
    a, b = worst.methods[nmpc].metrics, worst.methods[full].metrics
    return (
        f"Per scene, {nmpc} vs {full}: Nom no worse in {nom_wins}/{len(scenes)}, Dst no lower in "
        f"{dst_wins}/{len(scenes)}; largest Dst gap on {worst.scene}: Dst {a.dst:.3f} vs {b.dst:.3f}, Nom {a.nom:.3f} "
        f"vs {b.nom:.3f}."
    )


def _weights_text(values: Mapping[str, float]) -> str:
    return "{" + ", ".join(f"{name} {value:.4g}" for name, value in values.items()) + "}"


def nmpc_columns(variants: Sequence[Variant]) -> list[str]:
    return [weighted(NMPC, variant.label) for variant in variants]


def planner_columns(variants: Sequence[Variant]) -> list[str]:
    return [column for column in variant_columns(variants) if column != NOMINAL]


def latency_note(scenes: Sequence[SceneEvaluation], column: str, lat: Mapping[str, float], mode: str) -> str:
    calls = sum(len(scene.methods[column].latencies) for scene in scenes)
    return (
        f"{column} latency over all {calls} replans [ms]: median {lat['median']:.2f}, p95 {lat['p95']:.2f}, "
        f"max {lat['max']:.2f}, mean {lat['mean']:.2f} ({mode})."
    )


def variant_notes(table: Table, scenes: Sequence[SceneEvaluation], variants: Sequence[Variant]) -> list[str]:
    """Per variant: what it changes in the loop (if anything), the NMPC-versus-full-horizon comparison, the per-scene
    counts and the diagnostic."""
    notes = []
    for variant in variants:
        nmpc, full = weighted(NMPC, variant.label), variant.baseline
        if variant.loop:
            overrides = ", ".join(f"{name} = {value!r}" for name, value in variant.loop.items())
            notes.append(
                f"{nmpc}: the NMPC with loop settings {overrides} (PlannerSettings), compared with "
                f"{full}"
                + ("" if variant.full_horizon is None else ", one NLP that the loop settings do not change")
                + "."
            )
        notes += [
            *comparison_notes(table, nmpc, full),
            per_scene_note(scenes, nmpc, full),
            *diagnostic_notes(scenes, nmpc, full),
        ]
    return notes


def weight_sets_note(weight_sets: Sequence[WeightSet]) -> str:
    described = "; ".join(f"{ws.name} {_weights_text(ws.weights)} (made by: {ws.command})" for ws in weight_sets)
    return (
        f"Weights: the stored sets of models/weights, read and not fitted here (the calibrated and tuned sets are "
        f"fitted on uola/train only): {described}."
    )


def weight_sets_json(weight_sets: Sequence[WeightSet]) -> dict:
    return {
        ws.name: {"weights": ws.weights, "command": ws.command, "data_dir": ws.data_dir, "description": ws.description}
        for ws in weight_sets
    }


def solver_json(mode: str, options: SolverOptions) -> dict:
    """The solver a page was made with: mode (compiled or interpreted), backend, iteration limits and tolerance."""
    keys = ("backend", "max_iter", "ssm_max_iter", "tol")
    return {"mode": mode, **{key: getattr(options, key) for key in keys}}


def variants_json(variants: Sequence[Variant]) -> dict:
    """Per variant: its weight overrides, loop overrides and the full-horizon column it is compared with."""
    return {
        variant.label: {"weights": dict(variant.weights), "loop": dict(variant.loop), "compared_with": variant.baseline}
        for variant in variants
    }


MAX_NOTES = 8  # short notes under a table; the long ones go to the *_diagnostics.md page


def headline(table: Table, variants: Sequence[Variant]) -> list[str]:
    """The comparison that matters, one line per variant: its NMPC against the full-horizon it is compared with."""
    lines = []
    for variant in variants:
        nmpc, full = weighted(NMPC, variant.label), variant.baseline
        nom, dst = table["Nom"], table["Dst"]
        lines.append(
            f"**{nmpc} vs {full}**: Nom ↓ {nom[nmpc][0]:.3f} vs {nom[full][0]:.3f}, "
            f"Dst ↑ {dst[nmpc][0]:.3f} vs {dst[full][0]:.3f}."
        )
    return lines


def short_notes(
    scenes: Sequence[SceneEvaluation],
    latencies: Mapping[str, Mapping[str, float]],
    mode: str,
    variants: Sequence[Variant],
    weight_sets: Sequence[WeightSet],
    diagnostics: str,
) -> list[str]:
    """At most :data:`MAX_NOTES` short notes under a table: latency, solver, weights, baselines, where the rest is."""
    planners = planner_columns(variants)
    calls = sum(len(scene.methods[m].statuses) for scene in scenes for m in planners)
    failed = sum(len(scene.methods[m].unconverged) for scene in scenes for m in planners)
    medians = ", ".join(f"{column} {lat['median']:.1f}" for column, lat in latencies.items())
    notes = [
        f"Latency, median per replan [ms] ({mode}): {medians}.",
        f"Solver calls: {calls}, not converged: {failed}, {truncated_note(scenes, planners)}.",
        "Weights: " + ", ".join(ws.name for ws in weight_sets) + " (stored sets; fitted on uola/train only).",
        "Full-horizon is a CoMOTO-style stand-in (whole task in one NLP), not CoMOTO.",
        f"Why the NMPC loses where it does, per-scene counts, latency detail and our choices: {diagnostics}.",
    ]
    return notes[:MAX_NOTES]


def monitored_section(scenes: Sequence[SceneEvaluation]) -> tuple[list[str], dict | None]:
    """The page section and the JSON payload of the columns under the monitor (``SceneEvaluation.monitored``;
    :func:`casadi_hri.studies.monitored_table.section`), or ([], None) when they were not run."""
    runs = {scene.scene: scene.monitored for scene in scenes if scene.monitored is not None}
    return monitored_table.section(runs) if runs else ([], None)


def diagnostics_page(command: str, data_dir: str, title: str, notes: Sequence[str]) -> str:
    """The ``*_diagnostics.md`` page: every long note of a table, one bullet each."""
    return "\n".join(
        [
            f"<!-- Made by: {command}; data folder: {data_dir} -->",
            f"# {title}: diagnostics",
            "",
            *[f"- {note}" for note in notes],
            "",
        ]
    )


@dataclass(frozen=True)
class UolaRun:
    """How a UOLA dev comparison was run, for its outputs.

    Attributes:
        predictor: Predictor kind.
        mode: Solver mode ("compiled", "interpreted" or both).
        options: Solver options.
        command: The command named in the files' headers.
        data_dir: The data folder it read (absolute).
        weight_sets: The stored weight sets run.
        variants: The variants run (:func:`paper_variants`).
        skipped: Skipped scene numbers and why.
        scene_set: "uola-dev" (one person) or "uola-pairs" (two and three people in one cell).
    """

    predictor: str
    mode: str
    options: SolverOptions
    command: str
    data_dir: str
    weight_sets: tuple[WeightSet, ...]
    variants: tuple[Variant, ...]
    skipped: Mapping[int, str]
    scene_set: str = "uola-dev"

    @property
    def stem(self) -> str:
        """The files' name without suffix: ``uola_dev`` or ``uola_pairs``."""
        return self.scene_set.replace("-", "_")

    @property
    def title(self) -> str:
        return "UOLA dev" if self.scene_set == "uola-dev" else "UOLA dev pairs (two and three people in one cell)"


def write_uola(scenes: Sequence[SceneEvaluation], table: Table, run: UolaRun, out_dir: Path) -> None:
    machine = machine_description()
    columns = variant_columns(run.variants)
    latencies = {column: pooled_latency(scenes, column) for column in nmpc_columns(run.variants)}
    notes = [
        f"Machine: {machine}; data folder {run.data_dir}; casadi_hri {version()}.",
        *solver_notes(scenes, run.mode, run.options, planner_columns(run.variants)),
        *[latency_note(scenes, column, lat, run.mode) for column, lat in latencies.items()],
        *variant_notes(table, scenes, run.variants),
        weight_sets_note(run.weight_sets) + f" None of these {len(scenes)} uola/dev scenes took part in any fit.",
        f"Online: predictor {run.predictor!r} for the NMPC at every replan; the Full-horizon gets one "
        f"{run.predictor!r} prediction of the whole task from the observation (the first 100 rows, 1 s). "
        "Evaluation against the recorded ground truth, held at its last frame after the recording ends.",
        *choices_notes(),
    ]
    skipped_lines = [f"- uola-{number}: {reason}" for number, reason in run.skipped.items()] or ["- none"]
    short = short_notes(scenes, latencies, run.mode, run.variants, run.weight_sets, f"{run.stem}_diagnostics.md")
    monitored_lines, monitored_payload = monitored_section(scenes)
    text = "\n".join(
        [
            f"<!-- Made by: {run.command}; data folder {run.data_dir}; "
            f"casadi_hri {version()}; {machine_description()} -->",
            f"# {run.title} scenes, online ({run.predictor} predictor): {len(scenes)} scenes",
            "",
            *headline(table, run.variants),
            "",
            "Cells: mean (population std) over the scenes. ↑ higher is better, ↓ lower is better.",
            "",
            markdown_table(table, columns),
            *missing_notes(table, columns, scenes),
            "",
            *[f"- {note}" for note in short],
            "",
            "Scenes: " + ", ".join(scene.scene for scene in scenes) + ".",
            "",
            *monitored_lines,
            "## Skipped scenes",
            "",
            *skipped_lines,
            "",
        ]
    )
    make_folder(out_dir)
    atomic_write(out_dir / f"{run.stem}.md", text)
    title = f"{run.title} scenes, online ({run.predictor} predictor)"
    atomic_write(out_dir / f"{run.stem}_diagnostics.md", diagnostics_page(run.command, run.data_dir, title, notes))
    payload = {
        "schema": SCHEMA,
        "command": run.command,
        "machine": machine,
        "provenance": {**provenance(run.data_dir), "command": run.command},
        "predictor": run.predictor,
        "solver": solver_json(run.mode, run.options),
        "columns": list(columns),
        "table": json_table(table),
        "scenes": scenes_json(scenes),
        "diagnostics": diagnostics_json(scenes, run.variants),
        "skipped": {str(number): reason for number, reason in run.skipped.items()},
        "data_dir": run.data_dir,
        "weight_sets": weight_sets_json(run.weight_sets),
        "variants": variants_json(run.variants),
        "nmpc_latency_ms": latencies,
        "notes": notes,
        "monitored": monitored_payload,
    }
    atomic_write(out_dir / f"{run.stem}.json", json.dumps(payload, indent=1) + "\n")


def write_paper_table(
    evaluations: Sequence[SceneEvaluation],
    table: Table,
    scenes: Sequence[int],
    out_dir: Path,
    command: str,
    data_dir: Path,
    mode: str,
    options: SolverOptions,
    weight_sets: Sequence[WeightSet],
    variants: Sequence[Variant],
) -> None:
    """Write ``paper_table.md`` and ``paper_table.json`` of the paper scenes ``scenes`` into ``out_dir``."""
    machine = machine_description()
    latencies = {column: pooled_latency(evaluations, column) for column in nmpc_columns(variants)}
    notes = [
        f"Machine: {machine}; data folder {Path(data_dir).resolve()}; casadi_hri {version()}.",
        *solver_notes(evaluations, mode, options, planner_columns(variants)),
    ]
    for column, lat in latencies.items():
        notes += [
            latency_note(evaluations, column, lat, mode),
            f"The paper's 318 ms (mean of paper-latencies-ms.txt, {PAPER_LATENCY_MS} ms, Julia, another machine) / "
            f"our {column} median {lat['median']:.2f} ms = {PAPER_LATENCY_MS / lat['median']:.1f}x.",
        ]
    notes += [
        *variant_notes(table, evaluations, variants),
        weight_sets_note(weight_sets) + " No paper scenario took part in any fit: out of sample here.",
        *choices_notes(),
    ]
    columns = [*variant_columns(variants), *PAPER_COLUMNS]
    short = short_notes(evaluations, latencies, mode, variants, weight_sets, "paper_table_diagnostics.md")
    short.insert(
        1, f"The paper's NMPC: {PAPER_LATENCY_MS} ms mean (Julia, another machine); quoted, never re-measured."
    )
    monitored_lines, monitored_payload = monitored_section(evaluations)
    text = "\n".join(
        [
            f"<!-- Made by: {command}; data folder {Path(data_dir).resolve()}; "
            f"casadi_hri {version()}; {machine_description()} -->",
            "# Paper Table I, remade: scenarios " + ", ".join(str(n) for n in scenes),
            "",
            *headline(table, variants),
            "",
            "Cells: mean (population std) over the scenarios. ↑ higher is better, ↓ lower is better.",
            "",
            markdown_table(table, columns),
            *missing_notes(table, columns, evaluations),
            "",
            *[f"- {note}" for note in short],
            "",
            *monitored_lines,
        ]
    )
    make_folder(out_dir)
    title = "Paper Table I, remade"
    page = diagnostics_page(command, str(data_dir), title, notes)
    atomic_write(out_dir / "paper_table_diagnostics.md", page)
    atomic_write(out_dir / "paper_table.md", text)
    payload = {
        "schema": SCHEMA,
        "command": command,
        "machine": machine,
        "provenance": provenance(data_dir),
        "solver": solver_json(mode, options),
        "columns": columns,
        "table": json_table(table),
        "scenes": scenes_json(evaluations),
        "diagnostics": diagnostics_json(evaluations, variants),
        "data_dir": str(data_dir),
        "weight_sets": weight_sets_json(weight_sets),
        "variants": variants_json(variants),
        "nmpc_latency_ms": latencies,
        "paper_latency_ratio": {column: PAPER_LATENCY_MS / lat["median"] for column, lat in latencies.items()},
        "notes": notes,
        "monitored": monitored_payload,
    }
    atomic_write(out_dir / "paper_table.json", json.dumps(payload, indent=1) + "\n")
