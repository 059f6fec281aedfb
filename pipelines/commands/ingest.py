"""Build an object model (edge density v_o + grasp density g_o) from recorded bags.

BAG... are ROS1 .bag, ROS2 .mcap / .db3 files or ROS2 bag folders of one object's grasp
exploration, recorded as docs/recording.md describes (stereo images + camera_info, /tf,
/joint_states, grasp outcomes). Topic and frame names can be changed with --config
robot.toml; bags without message definitions (ROS 2 before Iron) are read as the typestore
of --typestore NAME (or the config's key typestore) defines their types, default
ros2_humble. Survey views give the edge model; each trial's gripper pose at closing and the
object's pose (the tracker's, or our own alignment with --object-pose align) are refined
jointly by a gtsam factor graph; successful grasps form g_o, failures are kept. With
--rrd PATH, also writes a rerun recording of what the robot saw and did: every view's image,
camera pose and edge primitives, the tf frames, each trial's refined and naive grasp
(docs/replay.md). Damaged messages (unreadable, or listed by the bag's index but lost) are
skipped and reported; more than 5% of any topic's is an error unless --max-damaged
FRACTION allows it. A configured frame that tf never publishes is an error listing those
that it does.

Example:
  edgeparts ingest sample_data/pan.bag -o models/pan.npz --seed 0
  edgeparts ingest run1.mcap run2.mcap --config robot.toml -o models/knife.npz
  edgeparts ingest sample_data/pan.bag -o pan.npz --rrd pan.rrd && rerun pan.rrd
  edgeparts ingest foxy_run/ --typestore ros2_foxy -o models/mug.npz
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import io
from edgeparts.errors import InputError
from edgeparts.pipelines.commands.common import (
    Console,
    add_common,
    check_input_file,
    check_int,
    check_output_file,
)

NAME = "ingest"
HELP = "build an object model from recorded bags (edges + refined grasps)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts ingest``."""
    parser.add_argument("bags", nargs="+", type=Path, metavar="BAG", help="recording(s)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="model file (.npz)")
    parser.add_argument("--config", type=Path, metavar="TOML", help="topic and frame names")
    parser.add_argument(
        "--typestore",
        metavar="NAME",
        help="message types for bags without definitions, e.g. ros2_foxy (default: the "
        "config's typestore, else ros2_humble, ros1_noetic for ROS 1)",
    )
    parser.add_argument("--name", help="model name (default: the trials' object_id)")
    parser.add_argument(
        "--object-pose",
        choices=("auto", "tf", "align"),
        default="auto",
        help="per-trial object pose: the tracker's tf when present (auto), only tf, or "
        "our alignment of the edge model to the trial's view",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed, >= 0")
    parser.add_argument(
        "--rrd", type=Path, metavar="PATH", help="also write a rerun recording (.rrd)"
    )
    parser.add_argument(
        "--rrd-images",
        choices=("jpeg", "png", "raw"),
        default="jpeg",
        help="how --rrd stores the images: jpeg (default, a fraction of the size), png "
        "(lossless) or raw pixels",
    )
    parser.add_argument(
        "--max-damaged",
        type=float,
        default=0.05,
        metavar="FRACTION",
        help="go on when at most this share of any topic's messages is damaged (default "
        "0.05; 1.0 uses whatever can be read); the damage is always reported",
    )
    add_common(parser)


def _config(args: argparse.Namespace) -> Any:
    """The recording config of --config and --typestore, or None."""
    from edgeparts.bags import RecordingConfig

    if args.config is not None:
        check_input_file(args.config, "--config", "TOML file")
    config = RecordingConfig.from_toml(args.config) if args.config else None
    if args.typestore is not None:  # over the config's; validated (one line) here
        config = dataclasses.replace(config or RecordingConfig(), typestore=args.typestore)
    return config


def check(args: argparse.Namespace) -> None:
    """Validate every argument and path before any work (the recordings are opened)."""
    from edgeparts.bags import check_recording

    check_int("--seed", args.seed, low=0)
    if args.typestore is not None:
        from edgeparts.bags import parse_typestore

        parse_typestore(args.typestore)
    config = _config(args)
    for bag in args.bags:
        check_recording(bag, "BAG", config)
    if not 0.0 <= args.max_damaged <= 1.0:  # also NaN
        msg = f"Expected --max-damaged as a fraction in [0, 1], got {args.max_damaged}."
        raise InputError(msg)
    check_output_file(args.output, force=args.force, suffixes=(".npz",))
    if args.rrd is not None:
        check_output_file(args.rrd, force=args.force, flag="--rrd", suffixes=(".rrd",))


def run(args: argparse.Namespace) -> int:
    """Ingest, save the model and print the report."""
    from edgeparts.pipelines.ingest import IngestSettings, ingest

    check(args)
    console = Console(args)
    config = _config(args)
    settings = IngestSettings(object_pose=args.object_pose, max_damaged=args.max_damaged)
    rng = np.random.default_rng(np.random.SeedSequence([args.seed, 6]))
    console.status(f"edgeparts ingest: {', '.join(str(b) for b in args.bags)}, seed {args.seed}")
    result = ingest(
        args.bags,
        rng=rng,
        config=config,
        settings=settings,
        name=args.name,
        progress=console.progress_factory("view"),
    )
    if args.rrd is not None:  # before the model, so a failing replay leaves no output
        from edgeparts.pipelines.ingest.rerun_replay import replay_ingest

        replay_ingest(args.rrd, args.bags, result, config=config, image_format=args.rrd_images)
    try:
        io.save_model(args.output, result.model)
    except BaseException:
        if args.rrd is not None:
            args.rrd.unlink(missing_ok=True)
        raise
    console.result(result.report.format())
    model = result.model
    console.result(
        f"wrote {args.output} ({model.name}: {model.n_points} edge primitives, "
        f"{model.n_grasps} grasps, {model.n_failed_grasps} failed)"
    )
    if args.rrd is not None:
        console.result(f"wrote {args.rrd} (rerun recording of {len(result.views)} views)")
    console.summary(
        {
            "output": args.output,
            "rrd": args.rrd,
            "seed": args.seed,
            "model": {
                "name": model.name,
                "frame": model.frame,
                "points": model.n_points,
                "grasps": model.n_grasps,
                "failed_grasps": model.n_failed_grasps,
            },
            "report": result.report.to_json(),
        }
    )
    return 0
