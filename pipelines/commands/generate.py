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
  edgeparts generate sample-data -o sample_data --seed 0 --force
  edgeparts generate recording knife -o knife200.mcap --trials 200 --seed 0
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from edgeparts import io
from edgeparts.datasets import testbed
from edgeparts.errors import InputError
from edgeparts.pipelines.commands.common import (
    Console,
    add_common,
    check_int,
    check_output_file,
    check_output_folder,
)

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
        "--trials", type=int, default=None, help="recording only: grasp trials, >= 1 (default 20)"
    )
    parser.add_argument(
        "--bodies",
        default="cylinder,box,sphere",
        help=f"handles only: comma-separated, of {','.join(testbed.BODIES)}",
    )
    parser.add_argument(
        "--points", type=int, default=1500, help="handles only: surface points, >= 10"
    )
    parser.add_argument(
        "--grasps", type=int, default=200, help="handles only: successful grasps, >= 2"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed, >= 0")
    add_common(parser)
    # The recording's former flag, the same as --force.
    parser.add_argument("--overwrite", dest="force", action="store_true", help=argparse.SUPPRESS)


def _bodies(args: argparse.Namespace) -> tuple[str, ...]:
    bodies = tuple(b.strip() for b in args.bodies.split(",") if b.strip())
    unknown = [b for b in bodies if b not in testbed.BODIES]
    if not bodies or unknown or len(set(bodies)) != len(bodies):
        msg = (
            f"Expected --bodies as distinct names of {', '.join(testbed.BODIES)}, "
            f"got {args.bodies!r}."
        )
        raise InputError(msg)
    return bodies


def check(args: argparse.Namespace) -> None:
    """Validate every argument and the output before any work."""
    check_int("--seed", args.seed, low=0)
    if args.kind == "recording":
        _check_recording(args)
        return
    for name, given in (("OBJECT", args.object), ("--trials", args.trials)):
        if given is not None:
            msg = f"{name} is for `edgeparts generate recording`, not {args.kind}."
            raise InputError(msg)
    if args.kind == "sample-data":
        from edgeparts.sim.recorder import SAMPLE_DATA_FILES

        check_output_folder(args.output, force=args.force, outputs=SAMPLE_DATA_FILES)
        return
    bodies = _bodies(args)
    check_int("--points", args.points, low=10)
    check_int("--grasps", args.grasps, low=2)
    check_output_folder(args.output, force=args.force, outputs=[f"{b}.npz" for b in bodies])


def run(args: argparse.Namespace) -> int:
    """Generate the library and write one model file per object (or the sample data, or a
    recording)."""
    check(args)
    console = Console(args)
    if args.kind == "recording":
        return _recording(args, console)
    if args.kind == "sample-data":
        return _sample_data(args, console)
    rng = np.random.default_rng(args.seed)
    library = testbed.handle_library(
        _bodies(args), rng=rng, n_points=args.points, n_grasps=args.grasps
    )
    args.output.mkdir(exist_ok=True)
    console.status(f"edgeparts generate: seed {args.seed}")
    files = []
    for model in library:
        path = io.save_model(args.output / f"{model.name}.npz", model)
        console.result(f"wrote {path} ({model.n_points} points, {model.n_grasps} grasps)")
        files.append({"path": path, "points": model.n_points, "grasps": model.n_grasps})
    console.summary({"kind": args.kind, "seed": args.seed, "files": files})
    return 0


def _sample_data(args: argparse.Namespace, console: Console) -> int:
    from edgeparts.sim.recorder import write_sample_data

    console.status(f"edgeparts generate sample-data: seed {args.seed}, into {args.output}/")
    paths = write_sample_data(args.output, seed=args.seed, progress=not console.quiet)
    files = []
    for path in paths:
        size = path.stat().st_size if path.is_file() else 0
        console.result(f"wrote {path} ({size / 1e6:.2f} MB)")
        files.append({"path": path, "bytes": size})
    console.summary({"kind": args.kind, "seed": args.seed, "files": files})
    return 0


def _check_recording(args: argparse.Namespace) -> None:
    from edgeparts.sim.objects import OBJECTS
    from edgeparts.sim.recorder import storage_formats, truth_path

    if args.object not in OBJECTS:
        valid = ", ".join(OBJECTS)
        msg = f"Expected OBJECT, one of {valid}, got {args.object!r}."
        raise InputError(msg)
    if args.trials is not None:
        check_int("--trials", args.trials, low=1)
    storage_formats(args.output)  # the suffix names a storage
    check_output_file(args.output, force=args.force)
    check_output_file(truth_path(args.output), force=args.force, flag="-o's ground truth")


def _recording(args: argparse.Namespace, console: Console) -> int:
    from edgeparts.sim.recorder import (
        ExplorationSettings,
        exploration_rng,
        record_exploration,
        storage_formats,
        truth_path,
    )

    trials = ExplorationSettings().n_trials if args.trials is None else args.trials
    out: Path = args.output
    settings = ExplorationSettings(n_trials=trials, **storage_formats(out))
    console.status(
        f"edgeparts generate recording: {args.object}, {trials} trials, seed {args.seed}, "
        f"into {out}"
    )
    started = time.perf_counter()
    truth = record_exploration(
        out,
        args.object,
        exploration_rng(args.object, args.seed),
        settings=settings,
        progress=None if console.quiet else args.object,
        overwrite=args.force,
    )
    seconds = time.perf_counter() - started
    size = out.stat().st_size if out.is_file() else 0
    successes = int(truth.trial_success.sum())
    console.result(
        f"wrote {out} ({size / 1e6:.2f} MB) and {truth_path(out)}: {truth.n_trials} trials, "
        f"{successes} successful, in {seconds:.1f} s"
    )
    console.summary(
        {
            "kind": args.kind,
            "object": args.object,
            "seed": args.seed,
            "output": out,
            "truth": truth_path(out),
            "bytes": size,
            "trials": truth.n_trials,
            "successes": successes,
            "seconds": seconds,
        }
    )
    return 0
