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
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from edgeparts import io
from edgeparts.bags import is_recording
from edgeparts.errors import FileFormatError, InputError
from edgeparts.pipelines.commands.common import Console

NAME = "info"
HELP = "print what an edgeparts file holds"

_MM = 1000.0  # millimetres per metre, for display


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


def _mm(value: Any) -> str:
    return f"{value * _MM:.1f}" if isinstance(value, int | float) else "?"


def _kernel(entry: Any) -> str:
    """A density entry as 'kernel h=.. mm sigma=.. rad [symmetry]'."""
    if not isinstance(entry, Mapping):
        return "none"
    params = entry.get("params", {})
    if not isinstance(params, Mapping):
        return str(entry.get("class", "?"))
    text = (
        f"{params.get('kernel', '?')} h={_mm(params.get('position_bandwidth'))} mm "
        f"sigma={params.get('orientation_bandwidth', '?')} rad"
    )
    return f"{text} {params['symmetry']}" if "symmetry" in params else text


def _diameter(entry: Mapping[str, Any]) -> str:
    sphere = entry.get("bounding_sphere")
    radius = sphere.get("radius") if isinstance(sphere, Mapping) else None
    return _mm(2 * radius) if isinstance(radius, int | float) else "?"


def _pairs(value: Any) -> list[tuple[str, str]]:
    """The items of a JSON object, values as text (lists and objects as JSON)."""
    if not isinstance(value, Mapping):
        return []
    return [
        (str(key), json.dumps(item) if isinstance(item, list | dict) else str(item))
        for key, item in value.items()
    ]


def _items(path: Path, header: Mapping[str, Any], key: str) -> list[Mapping[str, Any]]:
    items = header.get(key, [])
    if not isinstance(items, list) or not all(isinstance(item, Mapping) for item in items):
        msg = f"{path}: its header's {key!r} is not a list of JSON objects."
        raise FileFormatError(msg)
    return items


def _describe_density(path: Path, header: Mapping[str, Any]) -> list[str]:
    lines: list[str] = []
    if "class" in header:
        lines.append(f"  class       {header['class']}")
    if "n_kernels" in header:
        lines.append(f"  kernels     {header['n_kernels']}")
    for key, value in _pairs(header.get("params")) + _pairs(header.get("metadata")):
        lines.append(f"  {key:<11} {value}")
    return lines


def _describe_model(path: Path, header: Mapping[str, Any]) -> list[str]:
    lines = [
        f"  name        {header.get('name')}",
        f"  frame       {header.get('frame')}",
        f"  points      {header.get('n_points')}",
        f"  grasps      {header.get('n_grasps')}",
        f"  failed      {header.get('n_failed_grasps')}",
        f"  diameter    {_diameter(header)} mm",
        f"  visual      {_kernel(header.get('visual'))}",
        f"  grasp kde   {_kernel(header.get('grasps'))}",
    ]
    for key, value in _pairs(header.get("metadata")):
        lines.append(f"  {key:<11} {_short(value)}")
    return lines


def _short(text: str, limit: int = 200) -> str:
    """Long metadata values (per-trial lists) cut to ``limit`` characters; --json has all."""
    return text if len(text) <= limit else text[: limit - 25] + f"... ({len(text)} chars)"


def _describe_library(path: Path, header: Mapping[str, Any]) -> list[str]:
    objects = _items(path, header, "objects")
    lines = [f"  objects     {header.get('n_objects', len(objects))}"]
    rows = [
        (
            str(o.get("name")),
            str(o.get("frame")),
            str(o.get("n_points")),
            str(o.get("n_grasps")),
            str(o.get("n_failed_grasps")),
            _diameter(o),
            _kernel(o.get("visual")),
        )
        for o in objects
    ]
    titles = ("name", "frame", "points", "grasps", "failed", "diam mm", "visual kernel")
    return lines + _table(titles, rows)


def _describe_dictionary(path: Path, header: Mapping[str, Any]) -> list[str]:
    parts = _items(path, header, "parts")
    lines = [
        f"  c           {header.get('c')}",
        f"  parts       {header.get('n_parts', len(parts))}",
    ]
    for key, value in _pairs(header.get("params")):
        lines.append(f"  {key:<11} {value}")
    rows = []
    for rank, part in enumerate(parts, start=1):
        generality, stderr = part.get("generality"), part.get("stderr")
        score = (
            f"{generality:.3f} +/- {stderr:.3f}"
            if isinstance(generality, int | float) and isinstance(stderr, int | float)
            else "?"
        )
        rows.append(
            (
                str(rank),
                str(part.get("source")),
                _mm(part.get("radius")),
                score,
                str(part.get("n_points")),
                str(part.get("n_grasps")),
            )
        )
    return lines + _table(("rank", "source", "radius mm", "generality", "points", "grasps"), rows)


def _describe_grasps(path: Path, header: Mapping[str, Any]) -> list[str]:
    lines = [
        f"  {key:<11} {header.get(key)}"
        for key in ("n_grasps", "frame", "object", "dictionary", "seed", "c")
    ]
    parts = _items(path, header, "parts")
    weights, counts = header.get("part_weights", []), header.get("grasps_per_part", [])
    rows = []
    for k, part in enumerate(parts):
        weight = weights[k] if isinstance(weights, list) and k < len(weights) else None
        count = counts[k] if isinstance(counts, list) and k < len(counts) else "?"
        share = f"{weight:.3f}" if isinstance(weight, int | float) else "?"
        rows.append((str(k), str(part.get("source")), _mm(part.get("radius")), str(count), share))
    return lines + _table(("part", "source", "radius mm", "grasps", "share of mass"), rows)


def _table(titles: tuple[str, ...], rows: Sequence[tuple[str, ...]]) -> list[str]:
    widths = [max(len(cell) for cell in column) for column in zip(titles, *rows, strict=True)]
    lines = []
    for row in (titles, *rows):
        cells = (cell.ljust(width) for cell, width in zip(row, widths, strict=True))
        lines.append(("  " + "  ".join(cells)).rstrip())
    return lines


_SUMMARIES: dict[str, tuple[int, Callable[[Path, Mapping[str, Any]], list[str]]]] = {
    io.DENSITY_SCHEMA: (io.DENSITY_VERSION, _describe_density),
    io.MODEL_SCHEMA: (io.MODEL_VERSION, _describe_model),
    io.LIBRARY_SCHEMA: (io.LIBRARY_VERSION, _describe_library),
    io.DICTIONARY_SCHEMA: (io.DICTIONARY_VERSION, _describe_dictionary),
    io.GRASPS_SCHEMA: (io.GRASPS_VERSION, _describe_grasps),
}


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


def _summary(path: Path, header: Mapping[str, Any]) -> str:
    """The readable summary of an edgeparts file's header."""
    schema, version = header["schema"], header["version"]
    if schema not in _SUMMARIES:
        msg = (
            f"{path} holds schema {schema!r}, which edgeparts info does not know; it reads "
            f"{', '.join(sorted(_SUMMARIES))} (try --json)."
        )
        raise FileFormatError(msg)
    supported, summary = _SUMMARIES[schema]
    newer = f" (newer than v{supported}, which this edgeparts reads)" if version > supported else ""
    lines = [f"{path}:", f"  schema      {schema} v{version}{newer}", *summary(path, header)]
    return "\n".join(lines)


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
            text = "" if args.json else _summary(path, header)
            entries.append({"path": str(path), "header": header})
        console.result(text)  # each file as soon as it is read
    console.summary({"files": entries})
    return 0
