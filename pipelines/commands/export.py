"""Export grasps or a density: poses for a robot (CSV, JSON, PoseArray bags), Nuklei, PLY.

INPUT is a grasps file of `edgeparts transfer` or an edgeparts density file. The format is
--format (alias --to) or the output's suffix: .csv .json .bag (ROS 1) .db3 .mcap (a bare
ROS 2 storage file) for poses; .txt .xml (Nuklei) and .ply (oriented points) for densities.
A ROS 2 bag folder (what `ros2 bag play` wants) is any other name with --format
ros2-sqlite3 or ros2-mcap.

Poses are written one per grasp: x y z (m), qx qy qz qw (ROS order), frame_id, weight
(h_delta at the grasp, normalised to sum 1; a density's kernel weights), part and
part_source (the dictionary part a transferred grasp came from). Bags hold one
geometry_msgs/PoseArray on --topic with header stamp --stamp (default 0). docs/export.md.

Examples:
  edgeparts export grasps.npz -o grasps.csv
  edgeparts export grasps.npz -o grasps_bag --format ros2-sqlite3 --topic /mug/grasps
  edgeparts export demo_output/mug_surface.npz --to ply -o mug.ply
  edgeparts export demo_output/mug_grasps.npz --to nuklei-xml --length-unit mm -o grasps.xml
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from edgeparts import io
from edgeparts.density import PoseDensity
from edgeparts.errors import FileFormatError, InputError
from edgeparts.pipelines.commands.common import (
    Console,
    add_common,
    check_input_file,
    check_int,
    check_output_file,
)

NAME = "export"
HELP = "export grasps as CSV/JSON/PoseArray bags, or a density to Nuklei TXT/XML or PLY"
DENSITY_FORMATS = tuple(f.value for f in io.DensityFormat)
POSE_FORMATS = tuple(f.value for f in io.PoseFormat)
FORMATS = io.EXPORT_FORMATS
DEFAULT_FRAME = "object"  # ObjectModel.frame's default: the object frame (docs/frames.md)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts export``."""
    parser.add_argument(
        "input", type=Path, metavar="INPUT", help="a grasps file (transfer) or a density .npz"
    )
    parser.add_argument("-o", "--output", type=Path, required=True, help="output file or folder")
    parser.add_argument(
        "--format",
        "--to",
        dest="format",
        choices=FORMATS,
        help="output format (default: by the output's suffix)",
    )
    parser.add_argument(
        "--length-unit", choices=("m", "mm"), default="m", help="Nuklei files only (default m)"
    )
    parser.add_argument(
        "--allow-weight-loss",
        action="store_true",
        help="nuklei-txt only: write weighted kernels even though TXT drops weights",
    )
    parser.add_argument(
        "--frame-id",
        help=f"poses: frame id to write (default: the file's frame, else {DEFAULT_FRAME!r})",
    )
    parser.add_argument(
        "--topic",
        default=io.DEFAULT_POSE_TOPIC,
        help=f"bags: topic (default {io.DEFAULT_POSE_TOPIC})",
    )
    parser.add_argument(
        "--stamp", type=int, default=0, metavar="NS", help="bags: header stamp, ns, >= 0"
    )
    add_common(parser)


def _format(args: argparse.Namespace) -> str:
    if args.format is not None:
        return str(args.format)
    fmt = io.export_format(args.output)
    if fmt is None:
        suffixes = [".txt", ".xml", ".ply", *(f.suffix for f in io.PoseFormat)]
        msg = (
            f"Cannot tell the format of {args.output} from its suffix "
            f"{args.output.suffix or '(none)'!r}; use one of {', '.join(suffixes)} or give "
            f"--format ({', '.join(FORMATS)})."
        )
        raise InputError(msg)
    return fmt


def _frame(args: argparse.Namespace, stored: object) -> str:
    if args.frame_id is not None:
        if isinstance(stored, str) and stored and stored != args.frame_id:
            Console(args).status(
                f"frame_id {args.frame_id!r} (overrides {stored!r} stored in {args.input})"
            )
        return str(args.frame_id)
    return stored if isinstance(stored, str) and stored else DEFAULT_FRAME


def _export_grasps(args: argparse.Namespace, fmt: str, header: dict[str, Any]) -> int:
    if fmt not in POSE_FORMATS:
        msg = (
            f"{args.input} holds grasps ({io.GRASPS_SCHEMA}); export them as "
            f"{', '.join(POSE_FORMATS)}, not {fmt}."
        )
        raise InputError(msg)
    poses = io.load_grasps(args.input, _frame(args, header.get("frame")))
    metadata = {"source": str(args.input), "schema": io.GRASPS_SCHEMA, "seed": header.get("seed")}
    io.export_poses(
        args.output, poses, fmt=fmt, topic=args.topic, stamp_ns=args.stamp, metadata=metadata
    )
    console = Console(args)
    console.result(f"wrote {args.output} ({len(poses)} grasps in frame {poses.frame_id!r}, {fmt})")
    console.summary(
        {"output": args.output, "format": fmt, "n_grasps": len(poses), "frame_id": poses.frame_id}
    )
    return 0


def _export_density(args: argparse.Namespace, fmt: str, header: dict[str, Any]) -> int:
    density = io.load_density(args.input)
    if fmt == "ply" and isinstance(density, PoseDensity):
        msg = f"{args.input} holds poses; PLY export takes oriented points (use nuklei-xml)."
        raise InputError(msg)
    if fmt in POSE_FORMATS and not isinstance(density, PoseDensity):
        msg = (
            f"{args.input} holds oriented points, not poses; export them as "
            f"{', '.join(DENSITY_FORMATS)}, not {fmt}."
        )
        raise InputError(msg)
    metadata = header.get("metadata")
    stored = metadata.get("frame") if isinstance(metadata, dict) else None
    frame = _frame(args, stored) if fmt in POSE_FORMATS else DEFAULT_FRAME
    io.export_density(
        args.output, density, fmt, length_unit=args.length_unit,
        allow_weight_loss=args.allow_weight_loss, frame_id=frame, topic=args.topic,
        stamp_ns=args.stamp, metadata={"source": str(args.input), "schema": io.DENSITY_SCHEMA},
    )  # fmt: skip
    console = Console(args)
    console.result(f"wrote {args.output} ({density.n_kernels_} kernels, {fmt})")
    console.summary({"output": args.output, "format": fmt, "n_kernels": density.n_kernels_})
    return 0


def _is_ros2_bag(path: Path) -> bool:
    return (path / "metadata.yaml").is_file()


def check(args: argparse.Namespace) -> None:
    """Validate every argument and path before any work."""
    check_int("--stamp", args.stamp, low=0)
    if args.frame_id is not None and (
        not args.frame_id.strip("/ ") or any(c.isspace() for c in args.frame_id)
    ):
        msg = f"Expected --frame-id to be a ROS frame name without spaces, got {args.frame_id!r}."
        raise InputError(msg)
    _format(args)
    check_input_file(args.input, "INPUT", "grasps or density file")
    if args.output.is_dir() and not _is_ros2_bag(args.output):
        msg = (
            f"Cannot write {args.output}: it is a folder that is not a ROS 2 bag (no "
            "metadata.yaml); remove it or choose another name."
        )
        raise InputError(msg)
    check_output_file(args.output, force=args.force, folder_ok=_is_ros2_bag)


def run(args: argparse.Namespace) -> int:
    """Load the grasps or the density and write it in the chosen format."""
    check(args)
    fmt = _format(args)
    header = io.read_header(args.input)
    schema = header["schema"]
    if schema == io.GRASPS_SCHEMA:
        return _export_grasps(args, fmt, header)
    if schema == io.DENSITY_SCHEMA:
        return _export_density(args, fmt, header)
    msg = (
        f"{args.input} holds {schema!r}; export reads a grasps file ({io.GRASPS_SCHEMA}, written "
        f"by edgeparts transfer) or a density file ({io.DENSITY_SCHEMA})."
    )
    raise FileFormatError(msg)
