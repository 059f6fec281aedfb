"""Generate object models with a known answer, to try learn and transfer on.

"handles": objects whose bodies differ (cylinder, box, sphere, cone) but which share one
half-torus handle; most successful grasps hold the handle, so the handle is the part that
predicts grasps across objects. Writes one model file per body, DIR/<body>.npz.

"sample-data": the bundled recordings of sample_data/ (a simulated robot exploring grasps on
a pan, a knife and a mug, recorded as ROS bags in the contract of docs/recording.md, with
ground truth beside them): PyBullet renders, hand and outcomes (see sample_data/README.md).

"recording": one such simulated exploration of OBJECT with --trials grasp trials, written to
-o PATH (.bag: ROS 1, .mcap or .db3: ROS 2, in the formats of the sample recording with the
same suffix) with PATH's .truth.npz beside it; about 1 s per trial. Its seed is [SEED, k]
with k fixed per object (pan 0, knife 1, mug 2, ...), so the default 20 trials with seed 0
repeat the sample recording of that object and suffix.

Example:
  edgeparts generate handles -o models --bodies cylinder,box,sphere --seed 0
  edgeparts generate handles -o novel --bodies cone --seed 1
  edgeparts generate sample-data -o sample_data --seed 0
  edgeparts generate recording knife -o knife200.mcap --trials 200 --seed 0
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from edgeparts import io, testbed
from edgeparts.errors import InputError

NAME = "generate"
HELP = "generate object models, the sample data or a simulated recording to try things on"
KINDS = ("handles", "sample-data", "recording")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts generate``."""
    parser.add_argument("kind", choices=KINDS, help="what to generate")
    parser.add_argument(
        "object", nargs="?", help="recording only: the object explored (pan, knife, mug, ...)"
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        help="folder for the models or the sample data; the recording's path (.bag, .mcap, .db3)",
    )
    parser.add_argument(
        "--trials", type=int, default=None, help="recording only: grasp trials (default 20)"
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="recording only: replace an existing recording"
    )
    parser.add_argument(
        "--bodies",
        default="cylinder,box,sphere",
        help=f"comma-separated, of {','.join(testbed.BODIES)} (default cylinder,box,sphere)",
    )
    parser.add_argument("--points", type=int, default=1500, help="surface points (default 1500)")
    parser.add_argument("--grasps", type=int, default=200, help="successful grasps (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def run(args: argparse.Namespace) -> int:
    """Generate the library and write one model file per object (or the sample data, or a
    recording)."""
    if args.kind == "recording":
        return _recording(args)
    for name, given in (
        ("OBJECT", args.object),
        ("--trials", args.trials),
        ("--overwrite", args.overwrite or None),
    ):
        if given is not None:
            msg = f"{name} is for `edgeparts generate recording`, not {args.kind}."
            raise InputError(msg)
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


def _recording(args: argparse.Namespace) -> int:
    from edgeparts.sim.objects import OBJECTS
    from edgeparts.sim.recorder import (
        ExplorationSettings,
        exploration_rng,
        record_exploration,
        storage_formats,
        truth_path,
    )

    if args.object not in OBJECTS:
        valid = ", ".join(OBJECTS)
        msg = f"Expected OBJECT, one of {valid}, got {args.object!r}."
        raise InputError(msg)
    trials = ExplorationSettings().n_trials if args.trials is None else args.trials
    if trials < 1:
        msg = f"Expected --trials >= 1, got {trials}."
        raise InputError(msg)
    if args.seed < 0:
        msg = f"Expected --seed >= 0, got {args.seed}."
        raise InputError(msg)
    out: Path = args.output
    formats = storage_formats(out)
    if not out.parent.is_dir():
        msg = f"Cannot write {out}: {out.parent} is not an existing folder."
        raise InputError(msg)
    if out.is_dir():
        msg = f"Cannot write {out}: it is a folder; give a file path ending in {out.suffix}."
        raise InputError(msg)
    if not args.overwrite and (out.exists() or truth_path(out).exists()):
        msg = f"Refusing to overwrite the existing {out}; pass --overwrite or another -o."
        raise InputError(msg)
    settings = ExplorationSettings(n_trials=trials, **formats)
    print(
        f"edgeparts generate recording: {args.object}, {trials} trials, seed {args.seed}, "
        f"into {out}"
    )
    started = time.perf_counter()
    try:
        truth = record_exploration(
            out,
            args.object,
            exploration_rng(args.object, args.seed),
            settings=settings,
            progress=args.object,
            overwrite=args.overwrite,
        )
    except OSError as err:
        msg = f"Cannot write {out}: {err.strerror or err}."
        raise InputError(msg) from err
    seconds = time.perf_counter() - started
    size = out.stat().st_size if out.is_file() else 0
    print(
        f"wrote {out} ({size / 1e6:.2f} MB) and {truth_path(out)}: {truth.n_trials} trials, "
        f"{int(truth.trial_success.sum())} successful, in {seconds:.1f} s"
    )
    return 0
