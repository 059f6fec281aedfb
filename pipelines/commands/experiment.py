"""Reproduce an experiment of the paper.

paper-sim: the simulated leave-one-out experiment of Sec. V-A (Tables I-III); select: the
nested leave-one-out choice of its settings; pool: its Table III over several seeds;
real-robot: Sec. V-B on the pan and the knife (Fig. 11-13). Each has its own help
(`edgeparts experiment paper-sim --help`). Rerunning paper-sim or select into the same
folder resumes from its checkpoints; other outputs already in a folder need --force.

Examples:
  edgeparts experiment paper-sim -o paper_sim --workers 2 --seed 0
  edgeparts experiment select -o paper_sim --workers 2 --seed 0
  edgeparts experiment pool paper_sim_s0 paper_sim_s1 paper_sim_s2 -o results
  edgeparts experiment real-robot -o real_robot --parts 100 --seed 0 --workers 2
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from edgeparts import io
from edgeparts.errors import InputError
from edgeparts.pipelines.commands.common import (
    Console,
    HelpFormatter,
    add_common,
    add_parallel,
    check_float,
    check_input_file,
    check_int,
    check_output_file,
    check_output_folder,
    check_parallel,
)

NAME = "experiment"
DEFAULT_CONFIGS = ("default", "paper")
RESTART_HELP = "discard the results in every checkpoint the run uses and start over"
HELP = "reproduce the paper's experiments (paper-sim: Tables I-III; real-robot: Fig. 11-13)"
OBJECTS = ["goblet", "mug", "teapot", "wine_glass"]
OBJECTS_HELP = "the simulated objects, at least three distinct ones, each held out in turn"

PAPER_SIM_DOC = """Run the simulated leave-one-out experiment of Sec. V-A (Tables I-III).

For each of the --objects (default the goblet, mug, teapot and wine glass): a training model
from --grasps surface-normal grasps (Table II), --parts candidate parts ranked over the
other objects, the best part (K = 1, Table I) and the --k best transferring grasps to the
held-out object from its visual model alone (Eq. 12), and --eval-grasps grasps sampled from
each transferred density executed in simulation (Table III compares the two planners,
beside a reference: --reference-grasps grasps drawn from each object's own grasp density).
Writes Markdown and CSV tables, a bar chart of Table III and experiment.json (every
parameter and seed) to --output; with --dynamic N, N planner and N transferred grasps per
object are replayed with dynamics (lift and shake) into table_dynamic.md, a second opinion
on epsilon. Rerunning the same command resumes from the checkpoints in OUTPUT/checkpoints/
and reproduces the numbers exactly (a checkpoint of other meshes or settings is refused,
naming what changed; --restart discards every checkpoint the run uses and starts over); a
folder that holds other files but no checkpoints needs --force. With --rrd PATH, also
writes a rerun recording of the run: the training models, and per fold the held-out
object, its best part and the executed transferred grasps (K = 1) coloured by success
(docs/replay.md).

Examples:
  edgeparts experiment paper-sim -o paper_sim --workers 2 --seed 0
  edgeparts experiment paper-sim -o small --grasps 2000 --parts 20 --eval-grasps 500
"""

REAL_ROBOT_DOC = """Run Sec. V-B on two objects explored by a robot (Fig. 11-13).

The objects are the pan and the knife: a recording is ingested first, an .npz model file is
loaded; by default the bundled sample recordings, or pan.bag and knife.mcap from --data
DIR. --parts parts are cut from each object and scored on the other; writes pan_parts.csv,
knife_parts.csv, Fig. 11a/b (generality against part diameter), Fig. 12 (the best knife
part), Fig. 13 (three pan parts), real_robot.md (the best parts and whether generality
peaks at an intermediate size) and real_robot.json; a folder already holding them needs
--force.

Examples:
  edgeparts experiment real-robot -o real_robot --parts 100 --seed 0 --workers 2
  edgeparts experiment real-robot --pan models/pan.npz --knife models/knife.npz -o rr
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``edgeparts experiment paper-sim`` and ``edgeparts experiment real-robot``."""
    sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)
    e = sub.add_parser(
        "paper-sim",
        help="Sec. V-A: leave-one-out transfer over four simulated objects",
        description=PAPER_SIM_DOC,
        formatter_class=HelpFormatter,
    )
    e.add_argument("-o", "--output", type=Path, default=Path("paper_sim"), help="folder")
    e.add_argument("--grasps", type=int, default=20_000, help="grasps per training object, >= 1")
    e.add_argument("--parts", type=int, default=100, help="candidate parts per fold, >= 1")
    e.add_argument("--eval-grasps", type=int, default=5000, help="grasps per transfer, >= 1")
    e.add_argument(
        "--reference-grasps",
        type=int,
        metavar="N",
        help="grasps drawn from each object's own g_o for Table III's reference column, >= 1 "
        "(default: --eval-grasps, at most 1000)",
    )
    e.add_argument("--k", type=int, nargs="+", default=[1, 3], help="dictionary sizes, >= 1")
    e.add_argument(
        "--mu", type=float, default=0.3, help="friction of the finger links, > 0 (wood on glass)"
    )
    e.add_argument(
        "--palm-mu", type=float, default=0.2, help="friction of the palm, > 0 (plastic on glass)"
    )
    e.add_argument(
        "--configs",
        nargs="+",
        default=None,
        metavar="NAME",
        help="ranking and transfer configurations to evaluate, the first the main one: "
        + ", ".join(_config_names())
        + " (default: "
        + " ".join(DEFAULT_CONFIGS)
        + ")",
    )
    e.add_argument("--objects", nargs="+", default=OBJECTS, metavar="NAME", help=OBJECTS_HELP)
    e.add_argument(
        "--dynamic",
        type=int,
        default=0,
        metavar="N",
        help="also replay N planner and N transferred grasps per object with dynamics, >= 0",
    )
    e.add_argument("--seed", type=int, default=0, help="random seed, >= 0")
    add_parallel(e)
    e.add_argument("--rrd", type=Path, metavar="PATH", help="also write a rerun recording (.rrd)")
    e.add_argument("--restart", action="store_true", help=RESTART_HELP)
    add_common(e)
    sel = sub.add_parser(
        "select",
        help="nested leave-one-out choice of the ranking and transfer settings",
        description=SELECT_DOC,
        formatter_class=HelpFormatter,
    )
    sel.add_argument("-o", "--output", type=Path, default=Path("paper_sim"), help="folder")
    sel.add_argument("--grasps", type=int, default=20_000, help="grasps per training object, >= 1")
    sel.add_argument("--objects", nargs="+", default=OBJECTS, metavar="NAME", help=OBJECTS_HELP)
    sel.add_argument(
        "--candidates",
        nargs="+",
        metavar="NAME",
        help="configurations to choose from (default: all of "
        + ", ".join(_candidate_names())
        + ")",
    )
    sel.add_argument("--inner-parts", type=int, default=30, help="parts per inner library, >= 1")
    sel.add_argument(
        "--inner-grasps", type=int, default=300, help="grasps per inner transfer, >= 1"
    )
    sel.add_argument("--seed", type=int, default=0, help="random seed, >= 0")
    add_parallel(sel)
    sel.add_argument("--restart", action="store_true", help=RESTART_HELP)
    add_common(sel)
    pool = sub.add_parser(
        "pool",
        help="Table III over several seeds: per-seed rows and pooled ratios",
        description=POOL_DOC,
        formatter_class=HelpFormatter,
    )
    pool.add_argument(
        "runs", nargs="+", type=Path, metavar="RUN", help="finished paper-sim folders"
    )
    pool.add_argument("-o", "--output", type=Path, required=True, help="folder for the tables")
    add_common(pool, quiet=False)
    r = sub.add_parser(
        "real-robot",
        help="Sec. V-B: generality of pan parts on the knife and knife parts on the pan",
        description=REAL_ROBOT_DOC,
        formatter_class=HelpFormatter,
        epilog="With --trials N, simulated explorations of N trials per object are recorded\n"
        "(about 1 s per trial) into OUTPUT/recordings/, reused by later runs with the same\n"
        "trials and seed while their provenance (OUTPUT/recordings/*.json) matches, and\n"
        "ingested; a later run into the same folder needs --force to replace the results.\n"
        "Examples:\n"
        "  edgeparts experiment real-robot -o rr200 --trials 200 --seed 0 --workers 2\n"
        "  edgeparts experiment real-robot -o rr200 --trials 200 --settings modes --force",
    )
    r.add_argument(
        "--pan",
        type=Path,
        help="recording or .npz (default: DATA/pan.bag; not with --trials)",
    )
    r.add_argument(
        "--knife",
        type=Path,
        help="recording or .npz (default: DATA/knife.mcap; not with --trials)",
    )
    r.add_argument(
        "--data",
        type=Path,
        metavar="DIR",
        help="folder of the default recordings (default: the bundled sample data)",
    )
    r.add_argument(
        "--trials",
        type=int,
        metavar="N",
        help="record (or reuse) simulated explorations of N trials per object instead, >= 1",
    )
    r.add_argument("-o", "--output", type=Path, default=Path("real_robot"), help="folder")
    r.add_argument("--parts", type=int, default=100, help="parts cut from each object, >= 1")
    r.add_argument("--samples", type=int, default=4000, help="Monte Carlo samples, >= 2")
    r.add_argument(
        "--settings",
        metavar="NAME",
        help="transfer settings of f(p, o), a configuration of paper-sim: "
        + ", ".join(_config_names())
        + " (default: paper)",
    )
    r.add_argument(
        "--default-alignment",
        action="store_true",
        help="use AlignmentOptions() instead of the configuration's alignment search (its "
        "upright prior assumes z-up object frames; the recorded knife's z is its long axis)",
    )
    r.add_argument("--c", type=float, help="exponent of Eq. 7, > 0 (default: the settings', 5)")
    r.add_argument("--min-points", type=int, default=20, help="fewest points of a part, >= 1")
    r.add_argument(
        "--grasp-bandwidth",
        type=float,
        nargs=2,
        metavar=("METRES", "RADIANS"),
        help="refit both grasp densities with this kernel first, both > 0, e.g. 0.005 0.3 "
        "(default: the models' own)",
    )
    r.add_argument("--seed", type=int, default=0, help="random seed, >= 0")
    add_parallel(r)
    r.add_argument("--rrd", type=Path, metavar="PATH", help="also write a rerun recording (.rrd)")
    add_common(r)


def _candidate_names() -> list[str]:
    from edgeparts.sim.experiment import CANDIDATES

    return list(CANDIDATES)


def _config_names() -> list[str]:
    from edgeparts.sim.experiment import CONFIGS

    return list(CONFIGS)


def _real_robot_inputs(args: argparse.Namespace) -> dict[str, Path]:
    """The two objects' files (none with --trials), checked to exist and be of a kind
    real-robot reads (an .npz model or a recording)."""
    from edgeparts.bags import check_recording
    from edgeparts.pipelines.demo import check_sample_data, sample_data_dir

    paths: dict[str, Path] = {}
    if args.trials is not None:
        return paths
    for role, given, default in (
        ("pan", args.pan, "pan.bag"),
        ("knife", args.knife, "knife.mcap"),
    ):
        if given is None:
            data = sample_data_dir() if args.data is None else args.data
            given = check_sample_data(data, (default,)) / default
        elif not given.exists():
            msg = f"--{role} {given}: no such recording or model file."
            raise InputError(msg)
        elif given.suffix.lower() == ".npz":
            check_input_file(given, f"--{role}", "model file")
            io.read_header(given)  # a readable edgeparts file
        else:
            check_recording(given, f"--{role}")
        paths[role] = given
    return paths


def check_real_robot(args: argparse.Namespace) -> dict[str, Path]:
    """Validate every argument and path of real-robot before any work; return the inputs."""
    from edgeparts.sim.experiment import CONFIGS

    if args.trials is not None:
        if args.pan is not None or args.knife is not None or args.data is not None:
            msg = "--trials records both objects; give either --trials N or --pan/--knife/--data."
            raise InputError(msg)
        check_int("--trials", args.trials, low=1)
    if args.settings is not None and args.settings not in CONFIGS:
        msg = f"Unknown --settings {args.settings}; valid ones are {', '.join(CONFIGS)}."
        raise InputError(msg)
    check_int("--parts", args.parts, low=1)
    check_int("--samples", args.samples, low=2)
    if args.c is not None:
        check_float("--c", args.c, low=0.0)
    check_int("--min-points", args.min_points, low=1)
    if args.grasp_bandwidth is not None:
        metres, radians = args.grasp_bandwidth
        check_float("--grasp-bandwidth METRES", metres, low=0.0, unit="metres")
        check_float("--grasp-bandwidth RADIANS", radians, low=0.0, unit="radians")
    check_int("--seed", args.seed, low=0)
    check_parallel(args)
    paths = _real_robot_inputs(args)
    from edgeparts.pipelines.real_robot import OUTPUT_FILES

    check_output_folder(args.output, force=args.force, outputs=OUTPUT_FILES)
    if args.rrd is not None:
        check_output_file(args.rrd, force=args.force, flag="--rrd", suffixes=(".rrd",))
    return paths


def run_real_robot_command(args: argparse.Namespace) -> int:
    """Record, ingest or load the two models, run Sec. V-B and print the best parts."""
    import dataclasses

    from edgeparts.pipelines.real_robot import load_object, record_explorations, run_real_robot
    from edgeparts.pose import AlignmentOptions
    from edgeparts.sim.experiment import CONFIGS

    paths = check_real_robot(args)
    console = Console(args)
    name = args.settings or "paper"
    settings = CONFIGS[name].settings
    if args.default_alignment:
        settings = dataclasses.replace(settings, alignment=AlignmentOptions())
        name += " (alignment: AlignmentOptions())"
    elif settings.alignment.max_tilt is not None:
        console.warn(
            f"note: --settings {args.settings} keeps upright alignments (max_tilt), which "
            "assumes z-up object frames; see --default-alignment"
        )
    bandwidth = None if args.grasp_bandwidth is None else tuple(args.grasp_bandwidth)
    console.status(f"edgeparts experiment real-robot: seed {args.seed}, output {args.output}/")
    started = time.perf_counter()
    recorded: dict[str, dict[str, Any]] = {}
    if args.trials is not None:
        found = record_explorations(
            args.output / "recordings",
            args.trials,
            seed=args.seed,
            progress=not console.quiet,
            log=console.log,
        )
        paths = {role: path for role, (path, _) in found.items()}
        recorded = {role: meta for role, (_, meta) in found.items()}
    models, inputs = [], {}
    for role in ("pan", "knife"):
        path = paths[role]
        console.status(f"{role}: {path}")
        model, info = load_object(path, seed=args.seed, progress=console.progress_factory("view"))
        if role in recorded:
            info["recording"] = recorded[role]
        models.append(model)
        inputs[role] = info
    result = run_real_robot(
        models[0],
        models[1],
        args.output,
        n_parts=args.parts,
        seed=args.seed,
        n_samples=args.samples,
        c=args.c,
        settings=settings,
        settings_name=name,
        min_points=args.min_points,
        workers=args.workers,
        scheduler=args.scheduler,
        grasp_bandwidth=bandwidth,
        inputs=inputs,
        rrd=args.rrd,
        progress=None if console.quiet else "scoring parts",
    )
    lines = [
        "| object | points | grasps | best part: diameter mm | generality | interior optimum |",
        "|---|---|---|---|---|---|",
    ]
    rows = []
    for role, model in zip(("pan", "knife"), models, strict=True):
        best, test = result["best"][role], result["optimum"][role]
        verdict = "n/a" if test is None else ("yes" if test["appears"] else "no")
        lines.append(
            f"| {model.name} | {model.n_points} | {model.n_grasps} | {best['diameter_mm']:.1f} "
            f"| {best['generality']:.3f} +/- {best['stderr']:.3f} | {verdict} |"
        )
        rows.append(
            {
                "role": role,
                "object": model.name,
                "points": model.n_points,
                "grasps": model.n_grasps,
                "best": best,
                "interior_optimum": None if test is None else bool(test["appears"]),
            }
        )
    console.result("\n".join(lines))
    if args.rrd is not None:
        console.result(f"wrote {args.rrd} (rerun recording)")
    total = time.perf_counter() - started
    console.status(
        f"wall time {total:.1f} s (scoring {result['wall_time_s']:.1f} s); report, tables and "
        f"figures in {args.output}/"
    )
    console.summary(
        {
            "output": args.output,
            "rrd": args.rrd,
            "seed": args.seed,
            "settings": name,
            "objects": rows,
            "wall_time_s": total,
        }
    )
    return 0


SELECT_DOC = """Choose the ranking and transfer settings of paper-sim by nested leave-one-out.

For every fold (held-out object), each candidate configuration is scored on the three
training objects only: each is transferred to from parts ranked on the other two, and the
transferred grasps are executed. The fold takes the candidate with the best geometric-mean
ratio of transfer to planner success; the held-out object is never used. Shares the
training grasps (and the output folder) with paper-sim; writes selection.json and
selection.md.

Example:
  edgeparts experiment select -o paper_sim --workers 2 --seed 0
"""


POOL_DOC = """Pool Table III over the seeds of several finished paper-sim runs.

Reads each RUN/table3.csv and writes OUTPUT/table3.csv (every seed's rows: config, seed,
object, the planner's and the transfer's counts, the seed's ratio with its 95% interval),
OUTPUT/table3_pooled.csv and OUTPUT/table3_pooled.md (per configuration and object: the
summed counts, the pooled ratio with its 95% Katz interval, the seeds' ratios).

Example:
  edgeparts experiment pool paper_sim_s0 paper_sim_s1 paper_sim_s2 -o results
"""


def check_pool(args: argparse.Namespace) -> None:
    """Validate the runs and the output folder of pool before any work."""
    for run in args.runs:
        if not run.is_dir():
            msg = f"RUN {run}: no such folder; give finished paper-sim output folders."
            raise InputError(msg)
        check_input_file(run / "table3.csv", "RUN", "paper-sim table (is the run finished?)")
    from edgeparts.sim.pooling import POOLED_FILES

    check_output_folder(args.output, force=args.force, outputs=POOLED_FILES)


def run_pool_command(args: argparse.Namespace) -> int:
    """Pool the runs' Table III and print the pooled table."""
    from edgeparts.sim.pooling import POOLED_FILES, read_table3, write_pooled

    check_pool(args)
    console = Console(args)
    runs = [read_table3(r) for r in args.runs]
    pooled = write_pooled(runs, args.output)
    console.result((args.output / "table3_pooled.md").read_text(encoding="utf-8"))
    console.summary(
        {"output": args.output, "runs": args.runs, "pooled": pooled, "files": POOLED_FILES}
    )
    return 0


def _say_restart(output: Path) -> None:
    """The one line on stderr that --restart prints before the run discards anything."""
    from edgeparts.sim.run_layout import RunLayout

    Console(argparse.Namespace()).warn(
        f"--restart: discarding the results in every checkpoint under "
        f"{RunLayout(output).checkpoints}/ that this run uses, and starting over"
    )


def _sim_folder(args: argparse.Namespace) -> None:
    """paper-sim and select share an output folder; rerunning into one that holds their
    checkpoints resumes them, anything else already in it needs --force."""
    from edgeparts.sim.run_layout import RunLayout

    checkpoints = RunLayout(args.output).checkpoints.name
    check_output_folder(args.output, force=args.force, resume=checkpoints)


def check_select(args: argparse.Namespace) -> tuple[Any, Any, list[str]]:
    """Validate every argument of select before any work; return (config, scale, names)."""
    from edgeparts.sim.experiment import CANDIDATES, ExperimentConfig
    from edgeparts.sim.selection import InnerScale

    names = args.candidates or list(CANDIDATES)
    unknown = [n for n in names if n not in CANDIDATES]
    if unknown:
        valid = ", ".join(CANDIDATES)
        msg = f"Unknown --candidates {', '.join(unknown)}; valid ones are {valid}."
        raise InputError(msg)
    check_int("--grasps", args.grasps, low=1)
    check_int("--inner-parts", args.inner_parts, low=1)
    check_int("--inner-grasps", args.inner_grasps, low=1)
    check_int("--seed", args.seed, low=0)
    check_parallel(args)
    config = ExperimentConfig(objects=tuple(args.objects), n_grasps=args.grasps, seed=args.seed)
    scale = InnerScale(n_parts=args.inner_parts, n_eval=args.inner_grasps)
    _sim_folder(args)
    return config, scale, names


def run_select_command(args: argparse.Namespace) -> int:
    """Run the nested leave-one-out selection and print its table."""
    from edgeparts.sim.experiment import CANDIDATES
    from edgeparts.sim.selection import select_settings

    config, scale, names = check_select(args)
    console = Console(args)
    console.status(f"edgeparts experiment select: seed {args.seed}, output {args.output}/")
    if args.restart:
        _say_restart(args.output)
    result = select_settings(
        config,
        args.output,
        candidates={n: CANDIDATES[n] for n in names},
        scale=scale,
        workers=args.workers,
        scheduler=args.scheduler,
        restart=args.restart,
        log=console.log,
    )
    console.result((args.output / "selection.md").read_text(encoding="utf-8"))
    chosen = ", ".join(f"{fold}: {v['chosen']}" for fold, v in result["folds"].items())
    console.result(f"chosen: {chosen}")
    console.summary(
        {
            "output": args.output,
            "seed": args.seed,
            "chosen": {fold: v["chosen"] for fold, v in result["folds"].items()},
            "folds": result["folds"],
        }
    )
    return 0


def _paper_sim_config(args: argparse.Namespace) -> Any:
    from edgeparts.sim.experiment import CONFIGS, ExperimentConfig
    from edgeparts.sim.simulate import SimSettings

    names = args.configs or list(DEFAULT_CONFIGS)
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        msg = f"Unknown --configs {', '.join(unknown)}; valid ones are {', '.join(CONFIGS)}."
        raise InputError(msg)
    return ExperimentConfig(
        objects=tuple(args.objects),
        n_grasps=args.grasps,
        n_parts=args.parts,
        n_eval=args.eval_grasps,
        n_reference=args.reference_grasps,
        ks=tuple(sorted(set(args.k))),
        configs=tuple(CONFIGS[name] for name in names),
        seed=args.seed,
        sim=SimSettings(mu=args.mu, palm_mu=args.palm_mu),
    )


def check_paper_sim(args: argparse.Namespace) -> Any:
    """Validate every argument of paper-sim before any work; return its ExperimentConfig."""
    check_int("--grasps", args.grasps, low=1)
    check_int("--parts", args.parts, low=1)
    check_int("--eval-grasps", args.eval_grasps, low=1)
    if args.reference_grasps is not None:
        check_int("--reference-grasps", args.reference_grasps, low=1)
    for k in args.k:
        check_int("--k", k, low=1)
    check_float("--mu", args.mu, low=0.0)
    check_float("--palm-mu", args.palm_mu, low=0.0)
    check_int("--dynamic", args.dynamic, low=0)
    check_int("--seed", args.seed, low=0)
    check_parallel(args)
    config = _paper_sim_config(args)
    _sim_folder(args)
    if args.rrd is not None:
        check_output_file(args.rrd, force=args.force, flag="--rrd", suffixes=(".rrd",))
    return config


def check(args: argparse.Namespace) -> None:
    """Validate every argument and path of the chosen experiment before any work."""
    {
        "paper-sim": check_paper_sim,
        "select": check_select,
        "pool": check_pool,
        "real-robot": check_real_robot,
    }[args.experiment](args)


def run(args: argparse.Namespace) -> int:
    """Run the experiment and print its tables."""
    if args.experiment == "real-robot":
        return run_real_robot_command(args)
    if args.experiment == "select":
        return run_select_command(args)
    if args.experiment == "pool":
        return run_pool_command(args)
    from edgeparts.sim.experiment import dynamic_check, run_paper_sim
    from edgeparts.sim.run_layout import RunLayout

    config = check_paper_sim(args)
    console = Console(args)
    console.status(f"edgeparts experiment paper-sim: seed {args.seed}, output {args.output}/")
    if args.restart:
        _say_restart(args.output)
    try:
        result = run_paper_sim(
            config,
            args.output,
            workers=args.workers,
            scheduler=args.scheduler,
            restart=args.restart,
            log=console.log,
        )
    except KeyboardInterrupt:
        console.warn(
            f"finished work is kept in {RunLayout(args.output).checkpoints}; "
            f"{'rerun without --restart' if args.restart else 'rerun'} to resume"
        )
        raise
    console.result((args.output / "table3.md").read_text(encoding="utf-8"))
    dynamic = None
    if args.dynamic:
        dynamic = dynamic_check(config, args.output, n=args.dynamic, workers=args.workers)
        console.result((args.output / "table_dynamic.md").read_text(encoding="utf-8"))
    if args.rrd is not None:
        from edgeparts.sim.finished_run import record_paper_sim

        record_paper_sim(config, args.output, args.rrd)
        console.result(f"wrote {args.rrd} (rerun recording)")
    console.status(
        f"wall time {result['wall_time_s']:.0f} s; tables, chart and JSON in {args.output}/"
    )
    console.summary(
        {
            "output": args.output,
            "rrd": args.rrd,
            "seed": args.seed,
            "table3": result["table3"],
            "dynamic": dynamic,
            "wall_time_s": result["wall_time_s"],
        }
    )
    return 0
