"""Extract 3D edge primitives from one stereo image pair and write them as PLY.

Rectifies the pair with the two ROS camera_info files (raw images; images that are already
rectified need camera_info with identity R and no distortion), detects short edge segments
in both images, matches them along the rows and triangulates each match into a 3D point
with a direction, in the LEFT camera's optical frame (x right, y down, z forward), metres.
The PLY vertices hold x y z, the unit direction nx ny nz and the scalars confidence,
sigma (metres), occluding (0/1) and direction_sigma (radians); see docs/edges.md. Images
of any size are taken; a pair whose sizes differ from the camera_info files, or that looks
swapped (the right camera's image given first), is refused with a one-line error.
Prints one summary line (with --json, one JSON object): segments, primitives, timing.

Example:
  edgeparts edges left.png right.png --left-info left.yaml --right-info right.yaml \\
      -o edges.ply --preview preview.png --min-depth 0.3 --max-depth 1.0
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from edgeparts import io
from edgeparts.camera import StereoRig, read_camera_info
from edgeparts.edges import StereoSettings, draw_matches, stereo_edges, write_edges_ply
from edgeparts.errors import InputError
from edgeparts.io.files import write_bytes_atomic
from edgeparts.pipelines.commands.common import (
    Console,
    add_common,
    check_float,
    check_input_file,
    check_output_file,
)

NAME = "edges"
HELP = "stereo pair + camera_info -> 3D edge primitives (PLY)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts edges``."""
    parser.add_argument("left", type=Path, metavar="LEFT_IMAGE", help="left image (png, jpg...)")
    parser.add_argument("right", type=Path, metavar="RIGHT_IMAGE", help="right image")
    parser.add_argument("--left-info", type=Path, required=True, help="left camera_info YAML")
    parser.add_argument("--right-info", type=Path, required=True, help="right camera_info YAML")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output PLY file")
    parser.add_argument("--preview", type=Path, help="also draw the matches into this PNG")
    parser.add_argument(
        "--min-depth", type=float, default=0.2, metavar="METRES", help="nearest depth searched"
    )
    parser.add_argument(
        "--max-depth",
        type=float,
        default=3.0,
        metavar="METRES",
        help="farthest depth searched, > --min-depth",
    )
    parser.add_argument("--ascii", action="store_true", help="write an ASCII PLY")
    add_common(parser)


def check(args: argparse.Namespace) -> None:
    """Validate every argument and path before any work."""
    low = check_float("--min-depth", args.min_depth, low=0.0, unit="metres")
    check_float("--max-depth", args.max_depth, low=low, unit="metres")
    for path, side in ((args.left, "left"), (args.right, "right")):
        check_input_file(path, f"{side.upper()}_IMAGE", f"{side} image file")
    check_input_file(args.left_info, "--left-info", "camera_info YAML file")
    check_input_file(args.right_info, "--right-info", "camera_info YAML file")
    check_output_file(args.output, force=args.force, suffixes=(".ply",))
    if args.preview is not None:
        check_output_file(args.preview, force=args.force, flag="--preview", suffixes=(".png",))
        if args.preview.resolve() == args.output.resolve():
            msg = f"Expected --preview and -o to be different files, got {args.output} twice."
            raise InputError(msg)


def run(args: argparse.Namespace) -> int:
    """Read the inputs, extract the primitives, write the PLY (and the preview)."""
    check(args)
    console = Console(args)
    left_info = read_camera_info(args.left_info)
    right_info = read_camera_info(args.right_info)
    try:
        rig = StereoRig(left_info, right_info)
    except InputError as err:
        msg = f"{args.left_info} and {args.right_info} do not form a stereo rig: {err}"
        raise InputError(msg) from err
    left = io.read_image(args.left, "left image")
    right = io.read_image(args.right, "right image")
    left_info.check_image(left, f"left image {args.left}")
    right_info.check_image(right, f"right image {args.right}")
    settings = StereoSettings(min_depth=args.min_depth, max_depth=args.max_depth)
    start = time.perf_counter()
    try:
        edges = stereo_edges(left, right, rig, settings)
    except InputError as err:  # e.g. a swapped pair: name the files
        msg = f"{args.left} and {args.right}: {err}"
        raise InputError(msg) from err
    elapsed = time.perf_counter() - start
    if len(edges) == 0:
        msg = (
            f"No edge primitive matched between {args.left} and {args.right} (depths "
            f"{args.min_depth:g}-{args.max_depth:g} m); check the camera_info files and the range."
        )
        raise InputError(msg)
    preview = None
    if args.preview is not None:
        image = left if left.dtype == np.uint8 else cv2.convertScaleAbs(left, alpha=255 / 65535)
        preview = io.encode_png(draw_matches(image, edges), f"preview image for {args.preview}")
    write_edges_ply(args.output, edges, binary=not args.ascii)
    if preview is not None:
        try:
            write_bytes_atomic(args.preview, preview)
        except BaseException:  # no partial output: the PLY goes with its preview
            args.output.unlink(missing_ok=True)
            raise
    c = edges.counts
    console.result(
        f"segments left {c['left']} right {c['right']}, {c['matches']} primitives "
        f"({c['occluding']} occluding), {1e3 * elapsed:.1f} ms; wrote {args.output}"
        + (f" and {args.preview}" if args.preview is not None else "")
    )
    console.summary(
        {
            "output": args.output,
            "preview": args.preview,
            "segments_left": c["left"],
            "segments_right": c["right"],
            "primitives": c["matches"],
            "occluding": c["occluding"],
            "seconds": elapsed,
        }
    )
    return 0
