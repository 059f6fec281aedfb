"""Reproduce an experiment of the paper.

paper-sim: the simulated leave-one-out experiment of Sec. V-A. For each of the goblet,
mug, teapot and wine glass: a training model from --grasps surface-normal grasps (Table II),
--parts candidate parts ranked over the three other objects, the best part (K = 1, Table I)
and the --k best transferring grasps to the held-out object from its visual model alone
(Eq. 12), and --eval-grasps grasps sampled from each transferred density executed in
simulation (Table III compares the two planners). Writes Markdown and CSV tables, a bar
chart of Table III and experiment.json (every parameter and seed) to --output; with
--dynamic N, N planner and N transferred grasps per object are replayed with dynamics (lift
and shake) into table_dynamic.md, a second opinion on epsilon. Rerunning
the same command resumes from the checkpoints in OUTPUT/checkpoints/ and reproduces the
numbers exactly. With --rrd PATH, also writes a rerun recording of the run: the training
models, and per fold the held-out object, its best part and the executed transferred
grasps (K = 1) coloured by success (docs/replay.md).

Example:
  edgeparts experiment paper-sim -o paper_sim --workers 2 --seed 0
  edgeparts experiment paper-sim -o small --grasps 2000 --parts 20 --eval-grasps 500
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from edgeparts.errors import InputError

NAME = "experiment"
HELP = "reproduce the paper's experiments (paper-sim: Tables I-III)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``edgeparts experiment paper-sim``."""
    sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)
    e = sub.add_parser(
        "paper-sim",
        help="Sec. V-A: leave-one-out transfer over four simulated objects",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    e.add_argument("-o", "--output", type=Path, default=Path("paper_sim"), help="folder")
    e.add_argument("--grasps", type=int, default=20_000, help="grasps per training object")
    e.add_argument("--parts", type=int, default=100, help="candidate parts per fold (100)")
    e.add_argument("--eval-grasps", type=int, default=5000, help="grasps per transfer (5000)")
    e.add_argument("--k", type=int, nargs="+", default=[1, 3], help="dictionary sizes (1 3)")
    e.add_argument("--mu", type=float, default=0.3, help="friction coefficient (0.3)")
    e.add_argument("--c", type=float, default=5.0, help="exponent of Eq. 7 (5)")
    e.add_argument("--objects", nargs="+", default=["goblet", "mug", "teapot", "wine_glass"])
    e.add_argument(
        "--dynamic",
        type=int,
        default=0,
        metavar="N",
        help="also replay N planner and N transferred grasps per object with dynamics",
    )
    e.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    e.add_argument("--workers", type=int, default=1, help="local processes (default 1)")
    e.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler tcp://HOST:PORT")
    e.add_argument("--rrd", type=Path, metavar="PATH", help="also write a rerun recording")


def record_paper_sim(config: Any, output: Path, rrd: Path) -> Path:
    """Write a rerun recording of a finished paper-sim run in ``output`` to ``rrd``.

    Training models (``world/objects``) and, per fold (``fold`` timeline), the held-out
    object, the best part of its dictionary and the executed K = 1 transferred grasps,
    green where they succeeded (read back from ``checkpoints/transfer-k1-NAME``).
    """
    import numpy as np

    from edgeparts import io, viz
    from edgeparts.models import ObjectLibrary
    from edgeparts.sim.simulate import load_batches

    names = list(config.objects)
    models = [io.load_model(output / "models" / f"{name}.npz") for name in names]
    k = 1 if 1 in config.ks else min(config.ks)
    key = {"command": "experiment paper-sim", "config": config.as_dict()}
    with viz.open_recording(rrd, key=key, name="paper-sim") as stream:
        viz.log_library(stream, ObjectLibrary(models))
        x = 0.0
        for i, (name, model) in enumerate(zip(names, models, strict=True)):
            dictionary = io.load_dictionary(output / "dictionaries" / f"{name}.npz")
            batch = load_batches(
                output / "checkpoints" / f"transfer-k{k}-{name}", config.sim.threshold
            )
            offset = np.array([x, 0.0, -0.5])  # below the training models
            viz.log_experiment_fold(
                stream, i, model, dictionary[0], batch.requested, batch.success, offset=offset
            )
            x += 2.0 * model.diameter + 0.15
    return rrd


def run(args: argparse.Namespace) -> int:
    """Run the experiment and print its tables."""
    from edgeparts.sim.experiment import ExperimentConfig, dynamic_check, run_paper_sim
    from edgeparts.sim.simulate import SimSettings

    if args.output.exists() and not args.output.is_dir():
        msg = f"--output {args.output} is a file; give a folder."
        raise InputError(msg)
    if args.rrd is not None and not args.rrd.parent.is_dir():
        msg = f"Cannot write --rrd {args.rrd}: folder {args.rrd.parent} does not exist."
        raise InputError(msg)
    config = ExperimentConfig(
        objects=tuple(args.objects),
        n_grasps=args.grasps,
        n_parts=args.parts,
        n_eval=args.eval_grasps,
        ks=tuple(sorted(set(args.k))),
        c=args.c,
        seed=args.seed,
        sim=SimSettings(mu=args.mu),
    )
    print(f"edgeparts experiment paper-sim: seed {args.seed}, output {args.output}/")
    try:
        result = run_paper_sim(config, args.output, workers=args.workers, scheduler=args.scheduler)
    except KeyboardInterrupt:
        print(
            f"finished work is kept in {args.output}/checkpoints; rerun to resume", file=sys.stderr
        )
        raise
    print((args.output / "table3.md").read_text(encoding="utf-8"))
    if args.dynamic < 0:
        msg = f"Expected --dynamic N >= 0, got {args.dynamic}."
        raise InputError(msg)
    if args.dynamic:
        dynamic_check(config, args.output, n=args.dynamic, workers=args.workers)
        print((args.output / "table_dynamic.md").read_text(encoding="utf-8"))
    if args.rrd is not None:
        record_paper_sim(config, args.output, args.rrd)
        print(f"wrote {args.rrd} (rerun recording)")
    print(f"wall time {result['wall_time_s']:.0f} s; tables, chart and JSON in {args.output}/")
    return 0
