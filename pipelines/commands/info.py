"""Print what an edgeparts file or a recorded bag holds.

Model files (densities, object models, libraries, part dictionaries, transferred grasps)
are summarised from their header alone (no arrays are loaded); lengths are shown in mm.
Bags (ROS1 .bag, ROS2 .mcap / .db3 or a bag folder) get their topics, types, counts, time
span, the stereo pairs and trials ingest would use, what is missing for ingestion, and
whether the bag defines its message types (ROS 2 bags recorded before Iron do not: they are
read as the typestore of --typestore NAME, or the config's key typestore, defines them;
default ros2_humble, ros1_noetic for ROS 1), and the damaged messages found per topic
(unreadable, or listed by the bag's index but lost; image pixels are not decoded here).
A bag that cannot be read at all is a one-line error naming the file and where it broke.

With --json, prints one JSON object instead: {"files": [...]}, per file its path and the
file's JSON header ("header") or the recording's summary ("recording").

Example:
  edgeparts info demo_output/mug_surface.npz models/*.npz parts.npz
  edgeparts info --json parts.npz
  edgeparts info sample_data/pan.bag --config robot.toml
  edgeparts info foxy_run/ --typestore ros2_foxy
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from edgeparts import io
from edgeparts.bags import is_recording
from edgeparts.errors import FileFormatError, InputError
from edgeparts.pipelines.commands.common import Console

NAME = "info"
HELP = "print what an edgeparts file holds"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts info``."""
    parser.add_argument(
        "files",
        nargs="+",
        type=Path,
        metavar="FILE",
        help="an edgeparts .npz file or a recording (.bag, .mcap, .db3, ROS 2 bag folder)",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object on stdout: each file's header or recording summary",
    )
    parser.add_argument("--config", type=Path, metavar="TOML", help="topic and frame names of bags")
    parser.add_argument(
        "--typestore",
        metavar="NAME",
        help="message types for bags without definitions, e.g. ros2_foxy (default "
        "ros2_humble, ros1_noetic for ROS 1)",
    )


def _bag(path: Path, config_path: Path | None, typestore: str | None) -> tuple[str, dict]:
    """The readable summary of a recording and the same as a JSON object."""
    from edgeparts.bags import RecordingConfig, open_recording

    config = RecordingConfig.from_toml(config_path) if config_path else None
    with open_recording([path], config, typestore=typestore) as rec:
        summary = rec.summary()
        lines = [summary.format()]
        undefined, n_types = rec.types_from_typestore, len(set(rec.topic_types().values()))
        if undefined:
            lines.append(
                f"message definitions: none in the bag for {len(undefined)} of {n_types} "
                f"types, read as typestore {rec.typestore} defines them (--typestore NAME)"
            )
        else:
            lines.append("message definitions: from the bag")
        damage = rec.damage_report()  # what the summary's reads found (no image decoded)
        if damage:
            lines.append("damaged messages (skipped; ingest allows --max-damaged FRACTION):")
            lines += [f"  - {line}" for line in damage]
        else:
            lines.append("damaged messages: none found (image pixels are checked by ingest)")
        data = dataclasses.asdict(summary)
        data["types_from_typestore"] = list(undefined)
        data["typestore"] = str(rec.typestore) if undefined else None
        data["damaged"] = rec.damaged
    return "\n".join(lines), data


def check(args: argparse.Namespace) -> None:
    """Validate the arguments before reading any file."""
    if args.typestore is not None:  # an unknown name fails before any file is read
        from edgeparts.bags import parse_typestore

        parse_typestore(args.typestore)
    for path in args.files:
        if not path.exists():
            msg = f"{path}: no such file or folder."
            raise InputError(msg)
        if path.is_dir() and not is_recording(path):
            msg = f"{path} is a folder but not a ROS 2 bag (no metadata.yaml); give a file."
            raise InputError(msg)


def run(args: argparse.Namespace) -> int:
    """Print a summary of each file's header (or recording); with --json, one object."""
    check(args)
    console = Console(args)
    entries: list[dict[str, Any]] = []
    for path in args.files:
        if is_recording(path):
            text, data = _bag(path, args.config, args.typestore)
            entries.append({"path": str(path), "recording": data})
        else:
            header = io.read_header(path)
            if not args.json and header["schema"] not in io.DESCRIBED_SCHEMAS:
                msg = (
                    f"{path} holds schema {header['schema']!r}, which edgeparts info does not "
                    f"know; it reads {', '.join(sorted(io.DESCRIBED_SCHEMAS))} (try --json)."
                )
                raise FileFormatError(msg)
            text = "" if args.json else io.describe_file(path, header)
            entries.append({"path": str(path), "header": header})
        console.result(text)  # each file as soon as it is read
    console.summary({"files": entries})
    return 0
