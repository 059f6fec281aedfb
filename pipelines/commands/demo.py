"""Run everything edgeparts can do so far on generated and bundled data, offline.

The bundled data are the sample recordings installed with edgeparts (package data
edgeparts.sample_data); --data DIR takes pan.bag, knife.mcap and mug.db3 from DIR instead
(`edgeparts generate sample-data -o DIR --seed 0` writes them). The output folder must be
new or empty, or --force given (its files are then replaced).

Example:
  edgeparts demo --output demo_output --seed 0
"""

from __future__ import annotations

import argparse
from pathlib import Path

from edgeparts.pipelines.commands.common import Console, add_common, check_int, check_output_folder
from edgeparts.pipelines.demo import check_sample_data, run_demo, sample_data_dir

NAME = "demo"
HELP = "run the whole pipeline on sample data and print a summary"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts demo``."""
    parser.add_argument(
        "--output", type=Path, default=Path("demo_output"), help="folder for the demo's files"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed, >= 0")
    parser.add_argument(
        "--data",
        type=Path,
        metavar="DIR",
        help="folder of the sample recordings (default: the bundled ones)",
    )
    add_common(parser)


def check(args: argparse.Namespace) -> Path:
    """Validate every argument and path before any work; return the sample data folder."""
    check_int("--seed", args.seed, low=0)
    data = check_sample_data(sample_data_dir() if args.data is None else args.data)
    check_output_folder(args.output, force=args.force, flag="--output")
    return data


def run(args: argparse.Namespace) -> int:
    """Run the demo and print its summary table."""
    data = check(args)
    console = Console(args)
    console.status(f"edgeparts demo: seed {args.seed}, writing to {args.output}/")
    report = run_demo(args.output, seed=args.seed, sample_data=data, force=args.force)
    console.result(report.table())
    console.result("files:\n" + "\n".join(f"  {path}" for path in report.files))
    console.summary(
        {
            "seed": args.seed,
            "output": args.output,
            "steps": [{"step": step, "result": result} for step, result in report.rows],
            "files": report.files,
        }
    )
    return 0
