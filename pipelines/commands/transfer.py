"""Transfer grasps to a novel object from its visual model alone, with a part dictionary (Eq. 12).

The object is an edgeparts model file (its visual density is used), an oriented-point
density file, or a PLY of points with normals (x y z nx ny nz, optional weight), fitted with
the bandwidths, kernel and symmetry of the dictionary's first part. Writes grasps.npz
(schema edgeparts.grasps v1): positions (n, 3) m, quaternions (n, 4) wxyz in the object's
frame, log_density (n,) of h_delta, and part (n,), the dictionary part of each grasp.

With --rrd, also writes a rerun recording: the object, the grasps by the part they came
from, each part's share of h_delta and the parts themselves (docs/replay.md).

Example:
  edgeparts transfer --dictionary parts.npz --object cone.npz -o grasps.npz --samples 100
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import io, viz
from edgeparts.parts import transfer
from edgeparts.pipelines.commands.common import (
    Console,
    add_common,
    check_input_file,
    check_int,
    check_output_file,
)

NAME = "transfer"
HELP = "transfer grasps to a novel object with a part dictionary"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts transfer``."""
    parser.add_argument("--dictionary", type=Path, required=True, help="part dictionary file")
    parser.add_argument(
        "--object", type=Path, required=True, help="model, density or PLY (x y z nx ny nz) file"
    )
    parser.add_argument("-o", "--output", type=Path, required=True, help="grasps file (.npz)")
    parser.add_argument("--samples", type=int, default=100, help="grasps drawn, >= 1")
    parser.add_argument("--seed", type=int, default=0, help="random seed, >= 0")
    parser.add_argument(
        "--rrd", type=Path, metavar="PATH", help="also write a rerun recording (.rrd)"
    )
    add_common(parser)


def check(args: argparse.Namespace) -> None:
    """Validate every argument and path before any work."""
    check_int("--samples", args.samples, low=1)
    check_int("--seed", args.seed, low=0)
    check_input_file(args.dictionary, "--dictionary", "part dictionary file")
    check_input_file(args.object, "--object", "model, density or PLY file")
    check_output_file(args.output, force=args.force, suffixes=(".npz",))
    if args.rrd is not None:
        check_output_file(args.rrd, force=args.force, flag="--rrd", suffixes=(".rrd",))


def run(args: argparse.Namespace) -> int:
    """Transfer grasps to the object, write them and print where they came from."""
    check(args)
    console = Console(args)
    dictionary = io.load_dictionary(args.dictionary)
    visual, frame = io.load_visual(args.object, like=dictionary.parts[0].part.visual)
    console.status(
        f"edgeparts transfer: seed {args.seed}, {dictionary.k} parts, {len(visual)} points"
    )
    rng = np.random.default_rng(args.seed)
    grasps = transfer(dictionary, visual, n_grasps=args.samples, rng=rng)
    io.save_grasps(
        args.output,
        grasps,
        dictionary,
        frame=frame,
        seed=args.seed,
        dictionary_path=args.dictionary,
        object_path=args.object,
    )
    if args.rrd is not None:
        key = {
            "command": "transfer",
            "dictionary": args.dictionary.name,
            "object": args.object.name,
            "samples": args.samples,
            "seed": args.seed,
        }
        blueprint = viz.default_blueprint(logs=None)
        try:
            with viz.open_rrd(args.rrd, key=key, name="transfer", blueprint=blueprint) as stream:
                viz.log_transfer(stream, visual, grasps, dictionary=dictionary)
        except BaseException:  # no partial output: the grasps go with their recording
            args.output.unlink(missing_ok=True)
            raise
        console.result(f"wrote {args.rrd} (rerun recording)")
    counts = np.bincount(grasps.part, minlength=dictionary.k)
    rows: list[dict[str, Any]] = [
        {
            "part": k,
            "source": rp.part.source,
            "radius_m": rp.part.radius,
            "grasps": int(counts[k]),
            "share_of_mass": float(grasps.part_weights[k]),
        }
        for k, rp in enumerate(dictionary)
    ]
    lines = ["| part | source | radius mm | grasps | share of mass |", "|---|---|---|---|---|"]
    lines += [
        f"| {r['part']} | {r['source']} | {r['radius_m'] * 1e3:.1f} | {r['grasps']} | "
        f"{r['share_of_mass']:.3f} |"
        for r in rows
    ]
    console.result("\n".join(lines))
    console.result(f"wrote {args.output} ({len(grasps.positions)} grasps in frame {frame!r})")
    console.summary(
        {
            "output": args.output,
            "rrd": args.rrd,
            "n_grasps": len(grasps.positions),
            "frame": frame,
            "seed": args.seed,
            "parts": rows,
        }
    )
    return 0
