"""Generated code size against the horizon: C lines and cold compile time for N = 5, 10, 20, 40.

The problem is the paper configuration (iiwa14, dt 0.25 s, 11 human joints) with N intervals; without the data
folder, the Panda. Each N is generated and compiled with the default flags into a fresh temporary cache. Because
the NLP functions call one per-knot function through ``map``, the C code should not grow with N.

Usage: python scripts/codegen_scaling.py [--data-dir ../shared/data] [--out results/codegen_scaling.md]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from casadi_hri.core import codegen, factory
from casadi_hri.core.solver import SolverOptions
from casadi_hri.provenance import machine_description

REPO = Path(__file__).resolve().parents[1]
HORIZONS = (5, 10, 20, 40)
DT = 0.25  # [s]
HUMAN_JOINTS = 11
BACKENDS = ("ipopt", "fatrop")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--out", type=Path, default=REPO / "results" / "codegen_scaling.md")
    args = parser.parse_args()
    command = f"python scripts/codegen_scaling.py --data-dir {args.data_dir}"
    data_dir = args.data_dir if args.data_dir.is_dir() else None
    robot = "iiwa14" if data_dir is not None else "panda"

    rows = []
    for horizon in HORIZONS:
        start = time.perf_counter()
        problem = factory.synthetic_problem(robot, horizon, DT, HUMAN_JOINTS, data_dir)
        build = time.perf_counter() - start
        for backend in BACKENDS:
            with tempfile.TemporaryDirectory(prefix="casadi_hri_scaling_") as fresh:
                print(f"N={horizon} {backend}: generating and compiling", flush=True)
                artifact, _ = codegen.build_artifact(problem, SolverOptions(backend=backend), cache_dir=Path(fresh))
            rows.append(
                f"| {horizon} | {backend} | {build:.2f} | {artifact.generate_time:.2f} | {artifact.c_lines} | "
                f"{artifact.compile_time:.1f} | {artifact.size / 1e6:.2f} |"
            )
            print(rows[-1], flush=True)

    lines = [
        "# Generated code against the horizon N",
        "",
        f"Made by `{command}`.",
        "",
        f"- Machine: {machine_description()} (shared with other jobs: compile times carry its noise).",
        f"- Problem: {robot}, dt {DT} s, {HUMAN_JOINTS} human joints, N intervals (N+1 knots); flags "
        f"`{' '.join(codegen.DEFAULT_FLAGS)}`; each build into a fresh cache (cold compile).",
        "",
        "| N | solver | symbolic build [s] | generate C [s] | C lines | cold compile [s] | .so [MB] |",
        "|---|---|---|---|---|---|---|",
        *rows,
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
