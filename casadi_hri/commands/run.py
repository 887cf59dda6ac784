"""``casadi-hri run`` and ``casadi-hri codegen``: plan a scenario, build a compiled solver.

A ``run`` whose goal was not reached warns; one in which more than :data:`MAX_FALLBACK_SHARE` of the windows fell
back (their solve or prediction failed) warns and exits with status 1, after writing its result.
"""

from __future__ import annotations

import argparse
import logging

import numpy as np

from casadi_hri.commands import printable
from casadi_hri.exceptions import ConfigError
from casadi_hri.progress import activity, write

MAX_FALLBACK_SHARE = 0.5  # a run whose windows fell back more often than this exits with status 1
log = logging.getLogger("casadi_hri")


def _solver_options(args: argparse.Namespace):
    """The SolverOptions of ``--solver`` (``rti``: fatrop for the converged windows, ``--rti-steps`` SQP steps)."""
    from casadi_hri.core.solver import SolverOptions

    if args.solver == "rti":
        return SolverOptions(backend="fatrop", rti_steps=args.rti_steps)
    return SolverOptions(backend=args.solver)


def _planner(args: argparse.Namespace, scenario):
    """The planner of ``run``: its solver compiled (cached) unless ``--no-codegen``."""
    from casadi_hri.sim.planners import make_planner

    options = _solver_options(args)
    if args.no_codegen:
        return make_planner(scenario, options=options, codegen=False)
    with activity("compiling the solver (first use of this structure; cached afterwards)"):
        return make_planner(scenario, options=options, flags=args.flags, compiler=args.compiler, progress=write)


def cmd_run(args: argparse.Namespace) -> int:
    from casadi_hri.sim.scenario import load_scenario, run_scenario
    from casadi_hri.storage import check_target

    if args.out is not None:
        check_target(args.out)  # before the run, not after it

    scenario = load_scenario(
        args.scenario,
        args.data_dir,
        robot=args.robot,
        predictor=args.predictor,
        weights=args.weights,
        clamp_start=args.clamp_start or None,
        monitor=not args.no_monitor,
    )
    chosen = " (--robot)" if args.robot else ""
    print(printable(f"scenario {scenario.name}, robot {scenario.robot.name}{chosen}: {scenario.description}"))
    print(
        f"robot {printable(scenario.robot.name)} ({scenario.robot.nq} joints), N={scenario.spec.horizon}, "
        f"dt={scenario.spec.dt} s, replan every {scenario.planning.replan_every} knots"
    )
    planner = _planner(args, scenario)
    solver = planner.solver
    kind = "interpreted (SX)" if args.no_codegen else "compiled"
    rti = f" RTI, {solver.options.rti_steps} SQP steps per window" if solver.options.rti_steps else ""
    print(f"solver: {kind} {solver.options.backend}{rti}")
    viewer = None
    if args.viz:
        from casadi_hri.viz.live import LiveViewer

        viewer = LiveViewer(
            scenario.robot,
            scenario.task.to_dict(),
            scenario.spec.human_joints[scenario.spec.person_slices[0]],
            host=args.host,
        )
    print(f"{'window':>6} {'t [s]':>7} {'latency [ms]':>13} {'iter':>5}  status / fallback")

    def report(record, q) -> None:
        fallback = "" if record.fallback == "none" else f" -> {record.fallback}"
        print(
            f"{record.knot // scenario.planning.replan_every:>6} {record.time:>7.2f} {1e3 * record.latency:>13.2f} "
            f"{record.iterations:>5}  {record.status}{fallback}",
            flush=True,
        )
        if viewer is not None:
            viewer.update(record, q)

    result = run_scenario(scenario, planner, on_window=report)
    lat = 1e3 * result.latencies
    task = result.task
    if len(lat):
        print(f"latency [ms]: median {np.median(lat):.2f}, max {np.max(lat):.2f} over {len(lat)} replans")
    else:
        print("no replan: the start already satisfies the goal")
    print(
        f"final EE position error {1e3 * result.metrics['final_position_error']:.2f} mm, "
        f"orientation error {result.metrics['final_orientation_error']:.4f} rad "
        f"(goal {np.round(task['goal_pos'], 3).tolist()} m)"
    )
    from casadi_hri.metrics.paper import CLEARANCE_DEFINITION, SEPARATION_DEFINITION

    knots = f"at the {len(result.times)} executed knots"
    knots += f", to the nearest of {len(result.people)} people" if result.people else ""
    print(f"min clearance  {result.metrics['min_point_distance']:.3f} m {knots} ({CLEARANCE_DEFINITION})")
    print(f"min separation {result.metrics['min_separation']:+.3f} m {knots} ({SEPARATION_DEFINITION})")
    if args.out:
        result.save(args.out)
        print(f"wrote {args.out}")
    status = _report_degradation(result, scenario.sim)
    if viewer is not None:
        from casadi_hri.viz.live import keep_serving, send
        from casadi_hri.viz.replay import build_scene

        viewer.vis.delete()
        send(viewer.vis, build_scene(result, args.data_dir).commands)
        try:
            keep_serving(viewer.vis)
        except KeyboardInterrupt:
            print("stopped")
    return status


def _report_degradation(result, loop) -> int:
    """Warn when the run did not reach its goal or fell back in too many windows; the exit status (0 or 1)."""
    fell_back = sum(record.fallback != "none" for record in result.replans)
    share = fell_back / len(result.replans) if result.replans else 0.0
    position, rotation = result.metrics["final_position_error"], result.metrics["final_orientation_error"]
    if not (position <= loop.goal_tolerance and rotation <= loop.rot_tolerance):
        log.warning(
            f"the goal was not reached: EE {1e3 * position:.1f} mm from the goal (tolerance "
            f"{1e3 * loop.goal_tolerance:.1f} mm), orientation error {rotation:.3f} rad "
            f"(tolerance {loop.rot_tolerance} rad)"
        )
    if share > MAX_FALLBACK_SHARE:
        log.warning(
            f"{fell_back} of {len(result.replans)} windows ({100 * share:.0f}%) fell back (solve or prediction "
            f"failed; the limit is {100 * MAX_FALLBACK_SHARE:.0f}%): exit status 1"
        )
        return 1
    return 0


def cmd_codegen(args: argparse.Namespace) -> int:
    """Build (or find in the cache) a compiled solver and print its key, path, size, C lines and compile time."""
    import time

    from casadi_hri.core.codegen import build_artifact, load_nlpsol
    from casadi_hri.core.factory import synthetic_problem
    from casadi_hri.core.problem import Problem
    from casadi_hri.core.solver import SolverOptions
    from casadi_hri.sim.scenario import load_scenario

    shape = {"--horizon": (args.horizon, 5), "--dt": (args.dt, 0.25), "--human-joints": (args.human_joints, 11)}
    if args.robot:
        horizon, dt, joints = (default if value is None else value for value, default in shape.values())
        problem = synthetic_problem(args.robot, horizon, dt, joints, args.data_dir)
    else:
        given = [name for name, (value, _) in shape.items() if value is not None]
        if given:
            raise ConfigError(f"{', '.join(given)}: only with --robot; a scenario fixes its own N, dt and human joints")
        scenario = load_scenario(args.scenario or "default", args.data_dir, clamp_start=True)
        problem = Problem(scenario.robot, scenario.spec)
    spec = problem.spec
    print(
        f"structure: {problem.robot.name} ({problem.robot.nq} joints), N={spec.horizon}, dt={spec.dt} s, "
        f"{len(spec.human_joints)} human joints, solver {args.solver}"
    )
    options = SolverOptions(backend=args.solver)
    with activity("compiling the solver"):
        artifact, built = build_artifact(
            problem, options, flags=args.flags, compiler=args.compiler, progress=write, force=args.force
        )
    start = time.perf_counter()
    load_nlpsol(problem, options, artifact)
    load_time = time.perf_counter() - start
    print(f"key:          {artifact.key}")
    print(f"path:         {artifact.path}")
    print(f"size:         {artifact.size / 1e6:.2f} MB")
    print(f"C lines:      {artifact.c_lines}")
    print(f"compiler:     {artifact.compiler} {' '.join(artifact.flags)} ({artifact.compiler_version})")
    origin = "built now" if built else "from the cache (built earlier)"
    print(f"compile time: {artifact.compile_time:.1f} s, generate {artifact.generate_time:.1f} s, {origin}")
    print(f"load time:    {1e3 * load_time:.1f} ms")
    return 0
