"""Simulate grasps on an object and build its model (paper Sec. V-A-1).

Plans --grasps surface-normal grasps (a random point of the object's dense point cloud,
palm facing its 16-neighbour normal, random roll), executes each with the kinematic
three-finger hand in PyBullet and scores it by Ferrari-Canny epsilon (success: epsilon >
--threshold at friction --mu). The model holds the surface density v_o (--points surface
points) and the grasp density g_o of the successful grasps; failures are kept too.

OBJECT is one of goblet, mug, teapot, wine_glass (generated), pybullet_mug (pybullet_data's
objects/mug.obj), or a mesh file in metres: .obj, .stl, .ply, .dae (needs the `meshes`
extra) or .urdf (package:// meshes found in --package-path, then ROS_PACKAGE_PATH).
Finished batches are checkpointed in --checkpoint (default OUTPUT.grasps/); rerun the same
command to resume. A rerun on a changed mesh (its contents are in the checkpoint's key) or
other settings is refused, naming what changed; --restart discards the batches and starts
over. Resuming is not an overwrite; an existing OUTPUT file is, and needs --force.

Example:
  edgeparts simulate grasps mug --grasps 20000 -o models/mug.npz --workers 2 --seed 0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from edgeparts import io
from edgeparts.errors import InputError
from edgeparts.pipelines.commands.common import (
    Console,
    HelpFormatter,
    add_common,
    add_parallel,
    check_float,
    check_int,
    check_output_file,
    check_parallel,
)

NAME = "simulate"
HELP = "simulate grasps on an object in PyBullet and build its model"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``edgeparts simulate grasps``."""
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    g = sub.add_parser(
        "grasps",
        help="surface-normal grasps -> object model",
        description=__doc__,
        formatter_class=HelpFormatter,
    )
    g.add_argument("object", metavar="OBJECT", help="object name or .obj/.stl/.ply/.dae/.urdf file")
    g.add_argument(
        "--package-path",
        action="append",
        type=Path,
        metavar="DIR",
        help="folder holding package:// URDF meshes (before ROS_PACKAGE_PATH; repeatable)",
    )
    g.add_argument("-o", "--output", type=Path, required=True, help="model file (.npz)")
    g.add_argument("--grasps", type=int, default=20_000, help="grasps to simulate, >= 1")
    g.add_argument("--points", type=int, default=2000, help="surface points in v_o, >= 1")
    g.add_argument("--mu", type=float, default=0.3, help="friction coefficient, > 0")
    g.add_argument("--threshold", type=float, default=0.05, help="success: epsilon > this, >= 0")
    g.add_argument("--seed", type=int, default=0, help="random seed, >= 0")
    add_parallel(g)
    g.add_argument(
        "--checkpoint",
        type=Path,
        metavar="DIR",
        help="folder of finished batches; a rerun resumes from it (default OUTPUT.grasps/)",
    )
    g.add_argument(
        "--restart",
        action="store_true",
        help="discard the finished batches in the checkpoint folder and start over",
    )
    g.add_argument(
        "--grasp-bandwidth",
        type=float,
        nargs=2,
        default=(0.004, 0.05),
        metavar=("METRES", "RADIANS"),
        help="kernel of g_o, both > 0 (default 0.004 0.05)",
    )
    add_common(g)


def check(args: argparse.Namespace) -> Path:
    """Validate every argument and path before any work; return the checkpoint folder.

    Resuming into an existing checkpoint folder is not an overwrite; an existing model file
    is, and needs --force.
    """
    from edgeparts.sim import objects
    from edgeparts.sim.simulate import SimSettings

    check_int("--grasps", args.grasps, low=1)
    check_int("--points", args.points, low=1)
    check_float("--mu", args.mu, low=0.0)
    check_float("--threshold", args.threshold, low=0.0, inclusive=True)
    SimSettings(mu=args.mu, threshold=args.threshold)
    check_int("--seed", args.seed, low=0)
    check_parallel(args)
    metres, radians = args.grasp_bandwidth
    check_float("--grasp-bandwidth METRES", metres, low=0.0, unit="metres")
    check_float("--grasp-bandwidth RADIANS", radians, low=0.0, unit="radians")
    objects.check_object_spec(args.object)
    check_output_file(args.output, force=args.force, suffixes=(".npz",))
    checkpoint: Path = args.checkpoint or args.output.with_name(args.output.name + ".grasps")
    if checkpoint.exists() and not checkpoint.is_dir():
        msg = f"--checkpoint {checkpoint} is a file; give a folder."
        raise InputError(msg)
    if not checkpoint.parent.is_dir():
        msg = f"Cannot write --checkpoint {checkpoint}: folder {checkpoint.parent} does not exist."
        raise InputError(msg)
    return checkpoint


def run(args: argparse.Namespace) -> int:
    """Simulate, build the model, save it and print a summary."""
    from edgeparts.sim import objects
    from edgeparts.sim.simulate import SimSettings, build_model, planner_points, simulate_grasps

    checkpoint = check(args)
    console = Console(args)
    settings = SimSettings(mu=args.mu, threshold=args.threshold)
    mesh = objects.object_from_spec(args.object, package_path=args.package_path)
    rng = np.random.default_rng(np.random.SeedSequence([args.seed, 0]))
    console.status(
        f"edgeparts simulate: {mesh.name}, {len(mesh.faces)} triangles, seed {args.seed}"
    )
    console.status(f"checkpoint: {checkpoint}/ (rerun the same command to resume)")
    if args.restart:
        n = len(list(checkpoint.glob("task-*.npz")))
        console.warn(
            f"--restart: discarding {n} finished batches in {checkpoint}/ and starting over"
        )
    points, normals = planner_points(mesh, rng)
    try:
        grasps = simulate_grasps(
            mesh,
            points,
            normals,
            args.grasps,
            seed=args.seed,
            settings=settings,
            workers=args.workers,
            scheduler=args.scheduler,
            checkpoint=checkpoint,
            progress=None if console.quiet else f"grasps on {mesh.name}",
            restart=args.restart,
        )
    except KeyboardInterrupt:
        again = "rerun without --restart" if args.restart else "rerun"
        console.warn(f"finished batches are kept in {checkpoint}/; {again} to resume")
        raise
    model = build_model(
        mesh,
        points,
        normals,
        grasps,
        rng,
        n_points=args.points,
        grasp_bandwidth=tuple(args.grasp_bandwidth),
        metadata={"settings": settings.as_dict(), "seed": args.seed},
    )
    io.save_model(args.output, model)
    counts = {s.value: 0 for s in set(grasps.statuses)}
    for s in grasps.statuses:
        counts[s.value] += 1
    ok = int(grasps.success.sum())
    console.result(f"executions: {', '.join(f'{n} {k}' for k, n in sorted(counts.items()))}")
    console.result(
        f"successes: {ok} of {len(grasps)} ({100 * ok / len(grasps):.1f}%) at mu={settings.mu:g}, "
        f"{settings.n_edges}-edge cones, epsilon > {settings.threshold:g}"
    )
    console.result(
        f"wrote {args.output} ({model.n_points} surface points, {model.n_grasps} grasps)"
    )
    console.summary(
        {
            "output": args.output,
            "checkpoint": checkpoint,
            "object": mesh.name,
            "triangles": len(mesh.faces),
            "seed": args.seed,
            "grasps": len(grasps),
            "successes": ok,
            "executions": dict(sorted(counts.items())),
            "settings": settings.as_dict(),
            "model": {"points": model.n_points, "grasps": model.n_grasps},
        }
    )
    return 0
