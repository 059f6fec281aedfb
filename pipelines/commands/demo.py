"""Run everything edgeparts can do so far on generated and bundled data, offline.

Example:
  edgeparts demo --output demo_output --seed 0
"""

from __future__ import annotations

import argparse
from pathlib import Path

from edgeparts.pipelines.demo import run_demo

NAME = "demo"
HELP = "run the whole pipeline on sample data and print a summary"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts demo``."""
    parser.add_argument(
        "--output", type=Path, default=Path("demo_output"), help="folder for the demo's files"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def run(args: argparse.Namespace) -> int:
    """Run the demo and print its summary table."""
    print(f"edgeparts demo: seed {args.seed}, writing to {args.output}/")
    report = run_demo(args.output, seed=args.seed)
    print(report.table())
    print("files:")
    for path in report.files:
        print(f"  {path}")
    return 0
