"""Readable summaries of edgeparts files, from their headers alone (``edgeparts info``).

:func:`describe_file` turns the JSON header of a density, model, library, dictionary or
grasps file into lines of text (lengths in millimetres), without loading any array.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from edgeparts.errors import FileFormatError
from edgeparts.io.densities import DENSITY_SCHEMA, DENSITY_VERSION
from edgeparts.io.files import read_header
from edgeparts.io.grasps import GRASPS_SCHEMA, GRASPS_VERSION
from edgeparts.io.model_files import (
    DICTIONARY_SCHEMA,
    DICTIONARY_VERSION,
    LIBRARY_SCHEMA,
    LIBRARY_VERSION,
    MODEL_SCHEMA,
    MODEL_VERSION,
)

__all__ = ["DESCRIBED_SCHEMAS", "describe_file"]

_MM = 1000.0  # millimetres per metre, for display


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
    DENSITY_SCHEMA: (DENSITY_VERSION, _describe_density),
    MODEL_SCHEMA: (MODEL_VERSION, _describe_model),
    LIBRARY_SCHEMA: (LIBRARY_VERSION, _describe_library),
    DICTIONARY_SCHEMA: (DICTIONARY_VERSION, _describe_dictionary),
    GRASPS_SCHEMA: (GRASPS_VERSION, _describe_grasps),
}

#: The schemas :func:`describe_file` describes, with the newest version this edgeparts reads.
DESCRIBED_SCHEMAS: dict[str, int] = {schema: v for schema, (v, _) in _SUMMARIES.items()}


def describe_file(path: str | os.PathLike[str], header: Mapping[str, Any] | None = None) -> str:
    """What an edgeparts file holds, as readable lines, from its JSON header alone.

    No arrays are loaded; lengths are shown in millimetres. Densities (class, kernels,
    parameters), object models (frame, counts, diameter, kernels, metadata), libraries and
    part dictionaries (a table per object or part) and grasps files (per part: source,
    radius, grasps, share of the mass). A version newer than this edgeparts reads is noted.

    Parameters
    ----------
    path : path-like
        The file (named in the first line).
    header : mapping, optional
        Its header, if read already (:func:`~edgeparts.io.files.read_header`).

    Raises
    ------
    FileFormatError
        An unreadable file, a schema not among :data:`DESCRIBED_SCHEMAS`, or a header whose
        lists are malformed.
    """
    path = Path(path)
    header = read_header(path) if header is None else header
    schema, version = header["schema"], header["version"]
    if schema not in _SUMMARIES:
        msg = (
            f"{path} holds schema {schema!r}, which this edgeparts does not describe; it "
            f"describes {', '.join(sorted(_SUMMARIES))}."
        )
        raise FileFormatError(msg)
    supported, summary = _SUMMARIES[schema]
    newer = f" (newer than v{supported}, which this edgeparts reads)" if version > supported else ""
    lines = [f"{path}:", f"  schema      {schema} v{version}{newer}", *summary(path, header)]
    return "\n".join(lines)
