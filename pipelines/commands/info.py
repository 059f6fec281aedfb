"""Print what an edgeparts file holds, without loading its arrays.

Example:
  edgeparts info demo_output/mug_surface.npz
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from edgeparts import io

NAME = "info"
HELP = "print what an edgeparts file holds"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts info``."""
    parser.add_argument(
        "files", nargs="+", type=Path, metavar="FILE", help="an edgeparts .npz file"
    )
    parser.add_argument("--json", action="store_true", help="print the raw JSON header")


def run(args: argparse.Namespace) -> int:
    """Print the header of each file."""
    for path in args.files:
        header = io.read_header(path)
        if args.json:
            print(json.dumps(header, indent=2, sort_keys=True))
            continue
        print(f"{path}:")
        print(f"  schema      {header.get('schema')} v{header.get('version')}")
        if "class" in header:
            print(f"  class       {header['class']}")
        if "n_kernels" in header:
            print(f"  kernels     {header['n_kernels']}")
        for key, value in header.get("params", {}).items():
            print(f"  {key:<11} {value}")
        for key, value in header.get("metadata", {}).items():
            print(f"  {key:<11} {value}")
    return 0
