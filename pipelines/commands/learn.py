"""Learn a part dictionary from object models: rank candidate parts by generality (Sec. IV).

Loads the object models (model or library files; at least two objects, all with grasps),
cuts --parts random candidate parts, scores each by its mean Bhattacharyya coefficient over
the objects it was not cut from (Eq. 11), and saves the --keep best as a dictionary.

Each finished part is checkpointed in --checkpoint (default: OUTPUT.parts/ next to the
output), so an interrupted run resumes where it stopped when rerun with the same command.
A rerun on changed models (their contents are in the checkpoint's key) or other settings
is refused, naming what changed; --restart discards the finished parts and starts over.
Resuming is not an overwrite; an existing OUTPUT (or --rrd) file is, and needs --force.

With --rrd, also writes a rerun recording of the result: every object, the kept parts on
their sources and the generality of every candidate on the part timeline (docs/replay.md).

Example:
  edgeparts learn models/*.npz -o parts.npz --parts 100 --keep 10 --workers 2 --seed 0
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from edgeparts import io, viz
from edgeparts.errors import EdgepartsError, InputError
from edgeparts.parts import TransferSettings, rank_parts
from edgeparts.pipelines.commands.common import (
    Console,
    add_common,
    add_parallel,
    check_float,
    check_input_file,
    check_int,
    check_output_file,
    check_parallel,
)

NAME = "learn"
HELP = "learn a part dictionary from object models"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts learn``."""
    parser.add_argument(
        "models", nargs="+", type=Path, metavar="MODEL", help="object model or library files"
    )
    parser.add_argument("-o", "--output", type=Path, required=True, help="dictionary file")
    parser.add_argument("--parts", type=int, default=100, help="candidate parts P, >= 1")
    parser.add_argument("--keep", type=int, default=10, help="parts kept, k, in 1..P")
    parser.add_argument("--c", type=float, default=5.0, help="exponent of Eq. 7, > 0")
    parser.add_argument("--seed", type=int, default=0, help="random seed, >= 0")
    add_parallel(parser)
    parser.add_argument(
        "--samples", type=int, default=4000, help="Bhattacharyya samples per f(p, o), >= 2"
    )
    parser.add_argument(
        "--min-points", type=int, default=20, help="fewest visual points per part, >= 1"
    )
    parser.add_argument(
        "--dedupe",
        type=float,
        metavar="FRACTION",
        help="drop candidates within FRACTION * radius of an earlier one, FRACTION in 0..1 "
        "(default: keep all)",
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        metavar="DIR",
        help="folder of finished parts; a rerun resumes from it (default OUTPUT.parts/)",
    )
    parser.add_argument(
        "--restart",
        action="store_true",
        help="discard the finished parts in the checkpoint folder and start over",
    )
    parser.add_argument(
        "--rrd", type=Path, metavar="PATH", help="also write a rerun recording (.rrd)"
    )
    add_common(parser)


def check(args: argparse.Namespace) -> Path:
    """Validate every argument and path before the long run; return the checkpoint dir.

    Resuming into an existing checkpoint folder is not an overwrite; an existing dictionary
    file (or --rrd) is, and needs --force.
    """
    parts = check_int("--parts", args.parts, low=1)
    check_int("--keep", args.keep, low=1)
    if args.keep > parts:
        msg = f"Expected --keep <= --parts ({parts}), got {args.keep}."
        raise InputError(msg)
    check_float("--c", args.c, low=0.0)
    check_int("--seed", args.seed, low=0)
    check_parallel(args)
    check_int("--samples", args.samples, low=2)
    check_int("--min-points", args.min_points, low=1)
    if args.dedupe is not None:
        check_float("--dedupe", args.dedupe, low=0.0, high=1.0, inclusive=True, unit="fraction")
    for path in args.models:
        check_input_file(path, "MODEL", "edgeparts model or library file")
    check_output_file(args.output, force=args.force, suffixes=(".npz",))
    if args.rrd is not None:
        check_output_file(args.rrd, force=args.force, flag="--rrd", suffixes=(".rrd",))
    checkpoint: Path = args.checkpoint or args.output.with_name(args.output.name + ".parts")
    if checkpoint.exists() and not checkpoint.is_dir():
        msg = f"--checkpoint {checkpoint} is a file; give a folder."
        raise InputError(msg)
    if not checkpoint.parent.is_dir():
        msg = f"Cannot write --checkpoint {checkpoint}: folder {checkpoint.parent} does not exist."
        raise InputError(msg)
    return checkpoint


def run(args: argparse.Namespace) -> int:
    """Rank the candidate parts, save the dictionary and print the top of the ranking."""
    checkpoint = check(args)
    console = Console(args)
    library = io.load_models(args.models).check_learnable()
    fresh = not checkpoint.exists()
    console.status(
        f"edgeparts learn: seed {args.seed}, {len(library)} objects {list(library.names)}"
    )
    console.status(f"checkpoint: {checkpoint}/ (rerun the same command to resume)")
    if args.restart:
        n = len(list(checkpoint.glob("task-*.npz")))
        console.warn(f"--restart: discarding {n} finished parts in {checkpoint}/ and starting over")
    try:
        dictionary, report = rank_parts(
            library,
            n_parts=args.parts,
            keep=args.keep,
            settings=TransferSettings(c=args.c),
            seed=args.seed,
            n_samples=args.samples,
            min_points=args.min_points,
            dedupe=args.dedupe,
            workers=args.workers,
            scheduler=args.scheduler,
            checkpoint=checkpoint,
            restart=args.restart,
        )
    except KeyboardInterrupt:
        again = "rerun without --restart" if args.restart else "rerun"
        console.warn(f"finished parts are kept in {checkpoint}/; {again} to resume")
        raise
    except EdgepartsError:
        # Do not leave behind an empty checkpoint folder that this run created.
        if fresh and checkpoint.is_dir() and not any(checkpoint.glob("task-*.npz")):
            shutil.rmtree(checkpoint, ignore_errors=True)
        raise
    if report.resumed:
        console.status(f"resumed {report.resumed} finished parts")
    rejected = ", ".join(f"{n} {r.value}" for r, n in report.rejections.most_common())
    console.result(f"rejected draws: {rejected or 'none'}")
    io.save_dictionary(args.output, dictionary)
    if args.rrd is not None:
        key = {
            "command": "learn",
            "models": [p.name for p in args.models],
            **dict(dictionary.params),
        }
        try:
            viz.replay_ranking(args.rrd, library, dictionary, report, key=key)
        except BaseException:  # no partial output: the dictionary goes with its recording
            args.output.unlink(missing_ok=True)
            raise
        console.result(f"wrote {args.rrd} (rerun recording)")
    console.result(report.table(top=args.keep))
    console.result(
        f"wrote {args.output} ({dictionary.k} of {len(report.ranked)} parts, c={dictionary.c:g})"
    )
    console.summary(
        {
            "output": args.output,
            "rrd": args.rrd,
            "checkpoint": checkpoint,
            "seed": args.seed,
            "objects": list(library.names),
            "c": dictionary.c,
            "candidates": len(report.ranked),
            "resumed": report.resumed,
            "rejected_draws": {r.value: n for r, n in report.rejections.most_common()},
            "kept": [
                {
                    "rank": rank,
                    "part": rp.index,
                    "source": rp.part.source,
                    "radius_m": rp.part.radius,
                    "points": rp.part.n_points,
                    "grasps": rp.part.n_grasps,
                    "generality": rp.generality,
                    "stderr": rp.stderr,
                }
                for rank, rp in enumerate(dictionary, start=1)
            ],
        }
    )
    return 0
