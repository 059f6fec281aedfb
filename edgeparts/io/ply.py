"""PLY point sets: :func:`export_ply`, :func:`export_density_ply` and :func:`read_ply`.

The writers produce a single ``vertex`` element of scalar properties, ``ascii`` or
``binary_little_endian``; :func:`read_ply` reads such files back.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import FileFormatError, InputError
from edgeparts.io.densities import _fitted
from edgeparts.io.files import _NAME, _write_atomic

__all__ = ["export_density_ply", "export_ply", "read_ply"]

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "<i2",
    "int16": "<i2",
    "ushort": "<u2",
    "uint16": "<u2",
    "int": "<i4",
    "int32": "<i4",
    "uint": "<u4",
    "uint32": "<u4",
    "float": "<f4",
    "float32": "<f4",
    "double": "<f8",
    "float64": "<f8",
}
_PLY_FORMATS = ("ascii", "binary_little_endian")


def _check_rows(name: str, values: Any, width: int) -> np.ndarray:
    try:
        rows = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"Expected {name} as numbers of shape (n, {width}): {err}."
        raise InputError(msg) from err
    if rows.ndim != 2 or rows.shape[1] != width:
        msg = f"Expected {name} with shape (n, {width}), got {rows.shape}."
        raise InputError(msg)
    if not np.isfinite(rows).all():
        msg = f"Expected finite {name}, got NaN or infinity."
        raise InputError(msg)
    return rows


def export_ply(
    path: str | os.PathLike[str],
    positions: np.ndarray,
    directions: np.ndarray | None = None,
    *,
    scalars: Mapping[str, np.ndarray] | None = None,
    binary: bool = True,
) -> Path:
    """Write a point set as a PLY file of vertices, atomically.

    Vertex properties: ``double x y z``, then ``float nx ny nz`` if ``directions`` are
    given, then one ``float`` property per scalar, in order. No faces.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.
    positions : array_like of shape (n, 3), metres
        The points.
    directions : array_like of shape (n, 3), optional
        Directions or normals, written as ``nx ny nz`` (float32).
    scalars : mapping of str to array_like of shape (n,), optional
        Extra per-vertex values (``weight``, ``confidence``, ...), written as float32. Names
        are letters, digits and underscores, distinct from ``x y z nx ny nz``.
    binary : bool, default True
        ``binary_little_endian`` if true, else ``ascii`` (17 digits for doubles, 9 for
        floats, so both read back exactly).

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        A wrong shape, a non-finite position or direction, or a bad scalar name.
    """
    points = _check_rows("positions", positions, 3)
    n = len(points)
    columns: list[tuple[str, str, np.ndarray]] = [
        (axis, "double", points[:, i]) for i, axis in enumerate("xyz")
    ]
    if directions is not None:
        normals = _check_rows("directions", directions, 3)
        if len(normals) != n:
            msg = f"Expected {n} directions, one per position, got {len(normals)}."
            raise InputError(msg)
        columns += [(axis, "float", normals[:, i]) for i, axis in enumerate(("nx", "ny", "nz"))]
    for name, values in (scalars or {}).items():
        if not isinstance(name, str) or not _NAME.match(name):
            msg = f"Expected a scalar name of letters, digits and underscores, got {name!r}."
            raise InputError(msg)
        if name in {column[0] for column in columns}:
            msg = f"Scalar name {name!r} is taken by another vertex property."
            raise InputError(msg)
        try:
            column = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError) as err:
            msg = f"Expected scalar {name!r} as numbers: {err}."
            raise InputError(msg) from err
        if column.shape != (n,):
            msg = f"Expected scalar {name!r} with shape ({n},), got {column.shape}."
            raise InputError(msg)
        columns.append((name, "float", column))
    header = "".join(
        [
            "ply\n",
            f"format {'binary_little_endian' if binary else 'ascii'} 1.0\n",
            "comment written by edgeparts\n",
            f"element vertex {n}\n",
            *(f"property {kind} {name}\n" for name, kind, _ in columns),
            "end_header\n",
        ]
    ).encode("ascii")
    if binary:
        table = np.empty(n, dtype=[(name, _PLY_TYPES[kind]) for name, kind, _ in columns])
        for name, _, values in columns:
            table[name] = values

        def write(fh: IO[bytes]) -> None:
            fh.write(header)
            fh.write(table.tobytes())

    else:
        # float columns go through float32 first, so the text is the value stored.
        text_table = np.column_stack(
            [v if kind == "double" else v.astype(np.float32) for _, kind, v in columns]
        ).astype(np.float64)
        formats = ["%.17g" if kind == "double" else "%.9g" for _, kind, _ in columns]

        def write(fh: IO[bytes]) -> None:
            fh.write(header)
            np.savetxt(fh, text_table, fmt=formats, delimiter=" ")

    return _write_atomic(path, write)


def export_density_ply(
    path: str | os.PathLike[str], density: OrientedPointDensity, *, binary: bool = True
) -> Path:
    """Write an oriented-point density as PLY: positions, directions and a ``weight``.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.
    density : OrientedPointDensity
        A fitted density; positions in metres, directions as ``nx ny nz``, weights as the
        float property ``weight``.
    binary : bool, default True
        ``binary_little_endian`` if true, else ``ascii``.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        A pose density or an unfitted one.
    """
    if isinstance(density, PoseDensity):
        msg = (
            "export_density_ply writes oriented-point densities; for a PoseDensity call "
            "export_ply(path, density.positions_, scalars=...) with what you want to see."
        )
        raise InputError(msg)
    _, positions, directions, weights = _fitted(density)
    return export_ply(path, positions, directions, scalars={"weight": weights}, binary=binary)


def _ply_header(path: Path, lines: list[str]) -> tuple[str, int, list[tuple[str, str]]]:
    if not lines or lines[0].strip() != "ply":
        msg = f"{path} is not a PLY file: it does not start with 'ply'."
        raise FileFormatError(msg)
    file_format, count = "", -1
    properties: list[tuple[str, str]] = []
    for line_no, line in enumerate(lines[1:], start=2):
        fields = line.split()
        if not fields or fields[0] in ("comment", "obj_info"):
            continue
        keyword = fields[0]
        if keyword == "format":
            if len(fields) != 3 or fields[1] not in _PLY_FORMATS or fields[2] != "1.0":
                msg = (
                    f"{path}, line {line_no}: {line.strip()!r}; read_ply reads format ascii 1.0 "
                    "and binary_little_endian 1.0."
                )
                raise FileFormatError(msg)
            file_format = fields[1]
        elif keyword == "element":
            if count >= 0 or len(fields) != 3 or fields[1] != "vertex" or not fields[2].isdigit():
                msg = (
                    f"{path}, line {line_no}: {line.strip()!r}; read_ply reads files with a "
                    "single vertex element, like those export_ply writes."
                )
                raise FileFormatError(msg)
            count = int(fields[2])
        elif keyword == "property":
            if count < 0:
                msg = f"{path}, line {line_no}: a property before 'element vertex'."
                raise FileFormatError(msg)
            if len(fields) != 3 or fields[1] not in _PLY_TYPES:
                msg = (
                    f"{path}, line {line_no}: {line.strip()!r}; read_ply reads scalar properties "
                    f"of types {', '.join(_PLY_TYPES)} (no lists)."
                )
                raise FileFormatError(msg)
            if fields[2] in {name for name, _ in properties}:
                msg = f"{path}, line {line_no}: property {fields[2]!r} appears twice."
                raise FileFormatError(msg)
            properties.append((fields[2], _PLY_TYPES[fields[1]]))
        else:
            msg = f"{path}, line {line_no}: unknown header line {line.strip()!r}."
            raise FileFormatError(msg)
    if not file_format or count < 0 or not properties:
        msg = f"{path}: the header needs a format line, 'element vertex N' and properties."
        raise FileFormatError(msg)
    return file_format, count, properties


def read_ply(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read the vertices of a PLY file such as :func:`export_ply` writes.

    Parameters
    ----------
    path : str or os.PathLike
        A PLY file, ``ascii`` or ``binary_little_endian``, with a single ``vertex`` element
        of scalar properties.

    Returns
    -------
    dict of str to ndarray of shape (n,)
        One array per vertex property, by name, in file order and with the file's type
        (``double`` as float64, ``float`` as float32, ...).

    Raises
    ------
    FileFormatError
        Not PLY, a big-endian file, other elements or list properties, a truncated file or
        data of the wrong length.
    """
    target = Path(os.fspath(path))
    try:
        data = target.read_bytes()
    except FileNotFoundError as err:
        msg = f"{target}: no such file."
        raise FileFormatError(msg) from err
    end = re.search(rb"(?m)^end_header[ \t]*\r?\n", data)
    if not data.startswith(b"ply") or end is None:
        msg = f"{target} is not a PLY file: it needs 'ply' first and an 'end_header' line."
        raise FileFormatError(msg)
    try:
        header_text = data[: end.start()].decode("ascii")
    except UnicodeDecodeError as err:
        msg = f"{target}: its PLY header is not ASCII."
        raise FileFormatError(msg) from err
    file_format, count, properties = _ply_header(target, header_text.splitlines())
    body = data[end.end() :]
    dtype = np.dtype(properties)
    if file_format == "binary_little_endian":
        expected = count * dtype.itemsize
        if len(body) != expected:
            msg = (
                f"{target}: {len(body)} bytes of vertex data, expected {expected} "
                f"({count} vertices of {dtype.itemsize} bytes); the file is truncated or corrupt."
            )
            raise FileFormatError(msg)
        table = np.frombuffer(body, dtype=dtype, count=count)
        return {name: table[name].copy() for name, _ in properties}
    try:
        fields = body.decode("ascii").split()
    except UnicodeDecodeError as err:
        msg = f"{target}: its ASCII vertex data is not ASCII."
        raise FileFormatError(msg) from err
    width = len(properties)
    if len(fields) != count * width:
        msg = (
            f"{target}: {len(fields)} values of vertex data, expected {count * width} "
            f"({count} vertices of {width} properties); the file is truncated or corrupt."
        )
        raise FileFormatError(msg)
    try:
        values = np.array(fields, dtype=np.float64).reshape(count, width)
    except ValueError as err:
        msg = f"{target}: its vertex data holds a value that is not a number ({err})."
        raise FileFormatError(msg) from err
    return {name: values[:, i].astype(type_) for i, (name, type_) in enumerate(properties)}
