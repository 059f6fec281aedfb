"""Export a density file to Nuklei's TXT or XML format, or oriented points to PLY.

Examples:
  edgeparts export demo_output/mug_surface.npz --to ply -o mug.ply
  edgeparts export demo_output/mug_grasps.npz --to nuklei-xml --length-unit mm -o grasps.xml
"""

from __future__ import annotations

import argparse
from pathlib import Path

from edgeparts import io
from edgeparts.density import OrientedPointDensity
from edgeparts.errors import InputError

NAME = "export"
HELP = "export a density to Nuklei TXT/XML or PLY"
FORMATS = ("nuklei-txt", "nuklei-xml", "ply")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts export``."""
    parser.add_argument("density", type=Path, metavar="DENSITY", help="an edgeparts density .npz")
    parser.add_argument("--to", choices=FORMATS, required=True, help="output format")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output file")
    parser.add_argument(
        "--length-unit", choices=("m", "mm"), default="m", help="Nuklei files only (default m)"
    )
    parser.add_argument(
        "--allow-weight-loss",
        action="store_true",
        help="nuklei-txt only: write weighted kernels even though TXT drops weights",
    )


def run(args: argparse.Namespace) -> int:
    """Load the density and write it in the chosen format."""
    density = io.load_density(args.density)
    if args.to == "nuklei-txt":
        io.export_nuklei_txt(
            args.output,
            density,
            length_unit=args.length_unit,
            allow_weight_loss=args.allow_weight_loss,
        )
    elif args.to == "nuklei-xml":
        io.export_nuklei_xml(args.output, density, length_unit=args.length_unit)
    elif isinstance(density, OrientedPointDensity):
        io.export_density_ply(args.output, density)
    else:
        msg = f"{args.density} holds poses; PLY export takes oriented points (use nuklei-xml)."
        raise InputError(msg)
    print(f"wrote {args.output} ({density.n_kernels_} kernels, {args.to})")
    return 0
