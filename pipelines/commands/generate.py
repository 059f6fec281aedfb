"""Generate object models with a known answer, to try learn and transfer on.

"handles": objects whose bodies differ (cylinder, box, sphere, cone) but which share one
half-torus handle; most successful grasps hold the handle, so the handle is the part that
predicts grasps across objects. Writes one model file per body, DIR/<body>.npz.

"sample-data": the bundled recordings of sample_data/ (a simulated robot exploring grasps on
a pan, a knife and a mug, recorded as ROS bags in the contract of docs/recording.md, with
ground truth beside them): PyBullet renders, hand and outcomes (see sample_data/README.md).

Example:
  edgeparts generate handles -o models --bodies cylinder,box,sphere --seed 0
  edgeparts generate handles -o novel --bodies cone --seed 1
  edgeparts generate sample-data -o sample_data --seed 0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from edgeparts import io, testbed
from edgeparts.errors import InputError

NAME = "generate"
HELP = "generate object models to try learn and transfer on"
KINDS = ("handles", "sample-data")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts generate``."""
    parser.add_argument("kind", choices=KINDS, help="what to generate")
    parser.add_argument("-o", "--output", type=Path, required=True, help="folder for the models")
    parser.add_argument(
        "--bodies",
        default="cylinder,box,sphere",
        help=f"comma-separated, of {','.join(testbed.BODIES)} (default cylinder,box,sphere)",
    )
    parser.add_argument("--points", type=int, default=1500, help="surface points (default 1500)")
    parser.add_argument("--grasps", type=int, default=200, help="successful grasps (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def run(args: argparse.Namespace) -> int:
    """Generate the library and write one model file per object (or the sample data)."""
    if args.kind == "sample-data":
        return _sample_data(args)
    bodies = tuple(b.strip() for b in args.bodies.split(",") if b.strip())
    unknown = [b for b in bodies if b not in testbed.BODIES]
    if not bodies or unknown or len(set(bodies)) != len(bodies):
        msg = (
            f"Expected --bodies as distinct names of {', '.join(testbed.BODIES)}, "
            f"got {args.bodies!r}."
        )
        raise InputError(msg)
    for name, value, low in (
        ("--points", args.points, 10),
        ("--grasps", args.grasps, 2),
        ("--seed", args.seed, 0),
    ):
        if value < low:
            msg = f"Expected {name} >= {low}, got {value}."
            raise InputError(msg)
    rng = np.random.default_rng(args.seed)
    library = testbed.handle_library(bodies, rng=rng, n_points=args.points, n_grasps=args.grasps)
    try:
        args.output.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        msg = f"Cannot create {args.output}: {err.strerror or err}."
        raise InputError(msg) from err
    print(f"edgeparts generate: seed {args.seed}")
    for model in library:
        path = io.save_model(args.output / f"{model.name}.npz", model)
        print(f"wrote {path} ({model.n_points} points, {model.n_grasps} grasps)")
    return 0


def _sample_data(args: argparse.Namespace) -> int:
    from edgeparts.sim.recorder import write_sample_data

    if args.seed < 0:
        msg = f"Expected --seed >= 0, got {args.seed}."
        raise InputError(msg)
    print(f"edgeparts generate sample-data: seed {args.seed}, into {args.output}/")
    paths = write_sample_data(args.output, seed=args.seed, progress=True)
    for path in paths:
        size = path.stat().st_size if path.is_file() else 0
        print(f"wrote {path} ({size / 1e6:.2f} MB)")
    return 0
