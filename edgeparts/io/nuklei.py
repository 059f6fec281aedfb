"""Nuklei's plain text (TXT) and XML formats: import and export of densities.

Nuklei, the C++ library of the paper's authors, reads and writes two formats, matched here
against its sources (renauddetry/nuklei: ``libnuklei/io/TxtObservationIO.cpp``,
``libnuklei/io/NukleiObservationIO.cpp`` in its tinyxml2 and ticpp variants, and the example
files ``examples/data/density1.xml`` and ``points1.xml``; ``kernelCollection`` version
"1.0"). The files were not loaded into a Nuklei build here; see :func:`export_nuklei_xml`
and :func:`export_nuklei_txt` for what that leaves unverified. Nuklei users often work in
millimetres, so both take a ``length_unit``; edgeparts itself works in metres and radians.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import IO

import numpy as np

from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import FileFormatError, InputError
from edgeparts.io.densities import _fitted, _plain
from edgeparts.io.files import _write_atomic
from edgeparts.kernels import KernelFamily, Symmetry

__all__ = [
    "LengthUnit",
    "export_nuklei_txt",
    "export_nuklei_xml",
    "import_nuklei_txt",
    "import_nuklei_xml",
]

_WIDTH_RTOL = 1e-9  # widths printed with 17 digits agree far better than this


class LengthUnit(StrEnum):
    """Length unit of an exchange file; edgeparts itself always works in metres."""

    M = "m"
    MM = "mm"


def _units_per_metre(length_unit: LengthUnit | str) -> float:
    try:
        unit = LengthUnit(length_unit)
    except ValueError:
        msg = f"Expected length_unit 'm' or 'mm', got {length_unit!r}."
        raise InputError(msg) from None
    return 1.0 if unit is LengthUnit.M else 1000.0


# ---------------------------------------------------------------------------------------
# Nuklei TXT


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except FileNotFoundError as err:
        msg = f"{path}: no such file."
        raise FileFormatError(msg) from err
    except OSError as err:
        msg = f"{path}: cannot be read ({err.strerror or err})."
        raise FileFormatError(msg) from err
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        msg = f"{path} is not UTF-8 text (byte {err.start} is {data[err.start]:#04x})."
        raise FileFormatError(msg) from err


def _is_uniform(weights: np.ndarray) -> bool:
    return bool(np.ptp(weights) <= 1e-9 * np.max(np.abs(weights)))


def _symmetry(density: OrientedPointDensity) -> Symmetry:
    return Symmetry.parse(density.get_params()["symmetry"])


def export_nuklei_txt(
    path: str | os.PathLike[str],
    density: OrientedPointDensity | PoseDensity,
    *,
    length_unit: LengthUnit | str = "m",
    allow_weight_loss: bool = False,
    allow_symmetry_loss: bool = False,
) -> Path:
    """Write a density's kernel centres in Nuklei's plain text format, atomically.

    One kernel per line, single spaces, no header, 17 significant digits:
    ``x y z nx ny nz`` for an oriented-point density, ``x y z qw qx qy qz`` for a pose
    density. Neither weights nor bandwidths are written: TXT holds points, and whoever reads
    it chooses the bandwidths.

    Nuklei reads a 6-column line as an axial (r3xs2p) oriented point and a 7-column line as
    an SE(3) pose, normalising directions and quaternions (its ``TxtReader``). Not verified:
    of the two versions of ``TxtObservationIO.cpp`` seen (commits 951b0c7 and 4d248b5), the
    older has no 6-column case and the newer parses 6 columns but its up-front check still
    accepts only 3 or 7, so an old Nuklei build may refuse 6-column files.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.
    density : OrientedPointDensity or PoseDensity
        A fitted density.
    length_unit : {"m", "mm"}, default "m"
        Unit of the positions in the file.
    allow_weight_loss : bool, default False
        Write even if the kernel weights differ; they are lost.
    allow_symmetry_loss : bool, default False
        Write a directed oriented-point density even though Nuklei will read it as axial.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        Unequal weights or a directed density without the matching ``allow_*``, an unknown
        length unit, or an unfitted density. Nothing is written.
    """
    scale = _units_per_metre(length_unit)
    _, positions, orientations, weights = _fitted(density)
    if not allow_weight_loss and not _is_uniform(weights):
        msg = (
            f"Cannot write {path} as Nuklei TXT: it has no weights, and this density's weights "
            f"range from {weights.min():.6g} to {weights.max():.6g}; use export_nuklei_xml, "
            "or pass allow_weight_loss=True."
        )
        raise InputError(msg)
    if (
        isinstance(density, OrientedPointDensity)
        and not allow_symmetry_loss
        and _symmetry(density) is Symmetry.DIRECTED
    ):
        msg = (
            f"Cannot write {path} as Nuklei TXT: Nuklei reads its oriented points as axial, and "
            "this density is directed; use export_nuklei_xml, or pass allow_symmetry_loss=True."
        )
        raise InputError(msg)
    table = np.hstack([positions * scale, orientations])

    def write(fh: IO[bytes]) -> None:
        np.savetxt(fh, table, fmt="%.17g", delimiter=" ")

    return _write_atomic(path, write)


def _txt_columns_message(path: Path, line_no: int, count: int) -> str:
    what = " (x y z: positions only)" if count == 3 else ""
    return (
        f"{path}, line {line_no}: {count} columns{what}; expected 6 (x y z nx ny nz, an "
        "oriented point) or 7 (x y z qw qx qy qz, a pose)."
    )


def _txt_number(path: Path, line_no: int, field: str) -> float:
    try:
        return float(field)
    except ValueError:
        msg = f"{path}, line {line_no}: {field!r} is not a number."
        raise FileFormatError(msg) from None


def _normalised_rows(path: Path, rows: np.ndarray, where: Callable[[int], str]) -> np.ndarray:
    norms = np.linalg.norm(rows, axis=1)
    zero = np.flatnonzero(~(norms > 1e-12))
    if zero.size:
        msg = f"{path}, {where(int(zero[0]))}: the orientation has zero length."
        raise FileFormatError(msg)
    return rows / norms[:, None]


def import_nuklei_txt(
    path: str | os.PathLike[str],
    *,
    position_bandwidth: float,
    orientation_bandwidth: float,
    kernel: KernelFamily | str = "nuklei",
    length_unit: LengthUnit | str = "m",
    symmetry: Symmetry | str = "axial",
) -> OrientedPointDensity | PoseDensity:
    """Read a Nuklei plain text file as a density with uniform weights.

    Lines of 6 numbers (``x y z nx ny nz``) give an :class:`OrientedPointDensity`, lines of 7
    (``x y z qw qx qy qz``) a :class:`PoseDensity`. Numbers are separated by any whitespace;
    blank lines are skipped; directions and quaternions are normalised, as Nuklei does.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    position_bandwidth : float
        Position bandwidth of the density, metres (whatever ``length_unit`` is).
    orientation_bandwidth : float
        Orientation bandwidth, radians.
    kernel : {"nuklei", "paper"}, default "nuklei"
        Kernel family of the density.
    length_unit : {"m", "mm"}, default "m"
        Unit of the positions in the file; they are converted to metres.
    symmetry : {"axial", "directed"}, default "axial"
        Symmetry of oriented points (Nuklei's are axial); ignored for poses.

    Returns
    -------
    OrientedPointDensity or PoseDensity
        The fitted density.

    Raises
    ------
    FileFormatError
        A missing or non-text file, no points, a line without 6 or 7 columns, lines with
        different column counts, a value that is not a finite number, or a zero orientation;
        the message names the line.
    InputError
        Bad bandwidths, kernel, symmetry or length unit.
    """
    target = Path(os.fspath(path))
    scale = _units_per_metre(length_unit)
    text = _read_text(target)
    line_numbers: list[int] = []
    tokens: list[str] = []
    columns = first = 0
    for line_no, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if not columns:
            if len(fields) not in (6, 7):
                raise FileFormatError(_txt_columns_message(target, line_no, len(fields)))
            columns, first = len(fields), line_no
        elif len(fields) != columns:
            msg = (
                f"{target}, line {line_no}: {len(fields)} columns, but line {first} has "
                f"{columns}; every line must have the same columns."
            )
            raise FileFormatError(msg)
        line_numbers.append(line_no)
        tokens.extend(fields)
    if not columns:
        msg = f"{target} holds no points: expected lines of 6 or 7 numbers."
        raise FileFormatError(msg)
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:  # find the culprit, one field at a time
        values = np.array(
            [
                _txt_number(target, line_numbers[i // columns], field)
                for i, field in enumerate(tokens)
            ]
        )
    values = values.reshape(-1, columns)
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad.size:
        msg = f"{target}, line {line_numbers[bad[0]]}: values must be finite, not NaN or infinity."
        raise FileFormatError(msg)
    positions = values[:, :3] / scale
    orientations = _normalised_rows(target, values[:, 3:], lambda row: f"line {line_numbers[row]}")
    if columns == 6:
        points = OrientedPointDensity(
            position_bandwidth, orientation_bandwidth, kernel=kernel, symmetry=symmetry
        )
        return points.fit(positions, orientations, None)
    poses = PoseDensity(position_bandwidth, orientation_bandwidth, kernel=kernel)
    return poses.fit(positions, orientations, None)


# ---------------------------------------------------------------------------------------
# Nuklei XML

# Nuklei's orientation domains: "so3" (and "se3", written by an old buggy build) hold a
# quaternion, "s2p" an axial direction (kernel r3xs2p), "s2" a directed one (kernel r3xs2).
_XML_DOMAINS = {"so3": "so3", "se3": "so3", "s2p": "s2p", "s2": "s2"}


def _format_number(value: float) -> str:
    return format(float(value), ".17g")


def _format_row(row: np.ndarray) -> str:
    return " ".join(format(float(value), ".17g") for value in row)


def export_nuklei_xml(
    path: str | os.PathLike[str],
    density: OrientedPointDensity | PoseDensity,
    *,
    length_unit: LengthUnit | str = "m",
) -> Path:
    """Write a density in Nuklei's XML format (``kernelCollection`` 1.0), atomically.

    The layout is the one Nuklei's ``NukleiWriter`` produces::

        <?xml version="1.0" encoding="UTF-8" ?>
        <kernelCollection version="1.0">
            <kernel>
                <weight>w</weight>
                <location domain="r3">
                    <vector3>x y z</vector3>
                    <width>h</width>
                </location>
                <orientation domain="s2p">       ("s2p", "s2" or "so3")
                    <vector3>nx ny nz</vector3>  (so3: <quaternion format="wxyz">w x y z)
                    <width>sigma</width>
                </orientation>
            </kernel>
            ...
        </kernelCollection>

    with 17 significant digits, plus one XML comment naming edgeparts, the length unit and
    the kernel family. Domains: ``s2p`` for an axial oriented-point density (Nuklei's
    r3xs2p kernel), ``s2`` for a directed one (r3xs2), ``so3`` for a pose density (se3).

    The widths are the density's bandwidths as they are: the location width is
    ``position_bandwidth`` (in ``length_unit``), the orientation width is
    ``orientation_bandwidth`` (radians), the h and sigma of Nuklei's kernels. Nuklei
    evaluates them with its own kernels, so a density of the ``"paper"`` family is a
    different (similar) density in Nuklei. Matched against Nuklei's reader and writer source
    and its example files; not verified by loading the output into a Nuklei build.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.
    density : OrientedPointDensity or PoseDensity
        A fitted density; its weights are written per kernel.
    length_unit : {"m", "mm"}, default "m"
        Unit of positions and location widths in the file.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        An unfitted density or an unknown length unit; nothing is written.
    """
    scale = _units_per_metre(length_unit)
    _, positions, orientations, weights = _fitted(density)
    params = _plain(density.get_params())
    if isinstance(density, PoseDensity):
        domain, element = "so3", 'quaternion format="wxyz"'
        closing = "quaternion"
    else:
        axial = _symmetry(density) is Symmetry.AXIAL
        domain, element, closing = ("s2p" if axial else "s2"), "vector3", "vector3"
    location_width = _format_number(float(params["position_bandwidth"]) * scale)
    orientation_width = _format_number(float(params["orientation_bandwidth"]))
    unit = LengthUnit(length_unit).value
    parts = [
        '<?xml version="1.0" encoding="UTF-8" ?>\n',
        f"<!-- Written by edgeparts: lengths in {unit}, angles in radians; "
        f"edgeparts kernel family {params['kernel']}. -->\n",
        '<kernelCollection version="1.0">\n',
    ]
    for weight, position, orientation in zip(weights, positions * scale, orientations, strict=True):
        parts.append(
            "    <kernel>\n"
            f"        <weight>{_format_number(weight)}</weight>\n"
            '        <location domain="r3">\n'
            f"            <vector3>{_format_row(position)}</vector3>\n"
            f"            <width>{location_width}</width>\n"
            "        </location>\n"
            f'        <orientation domain="{domain}">\n'
            f"            <{element}>{_format_row(orientation)}</{closing}>\n"
            f"            <width>{orientation_width}</width>\n"
            "        </orientation>\n"
            "    </kernel>\n"
        )
    parts.append("</kernelCollection>\n")
    data = "".join(parts).encode("utf-8")
    return _write_atomic(path, lambda fh: fh.write(data))


def _parse_xml(path: Path, text: str) -> ET.Element:
    # No DTD means no entity can be declared, so no entity expansion and no external fetch.
    if re.search(r"<!\s*(DOCTYPE|ENTITY)", text, flags=re.IGNORECASE):
        msg = (
            f"{path} declares a DTD or entities (<!DOCTYPE or <!ENTITY); Nuklei XML has none, "
            "and edgeparts refuses them for safety."
        )
        raise FileFormatError(msg)
    try:
        return ET.fromstring(text)
    except ET.ParseError as err:
        msg = f"{path} is not well-formed XML: {err}."
        raise FileFormatError(msg) from err


@dataclass
class _XmlKernel:
    weight: float
    location: list[float]
    location_width: float | None
    domain: str
    orientation: list[float]
    orientation_width: float | None


def _xml_numbers(path: Path, element: ET.Element, count: int, where: str) -> list[float]:
    fields = (element.text or "").split()
    if len(fields) != count:
        msg = f"{path}, {where}: <{element.tag}> has {len(fields)} numbers, expected {count}."
        raise FileFormatError(msg)
    try:
        values = [float(field) for field in fields]
    except ValueError:
        msg = f"{path}, {where}: <{element.tag}> holds {element.text!r}, expected numbers."
        raise FileFormatError(msg) from None
    if not all(map(math.isfinite, values)):
        msg = f"{path}, {where}: <{element.tag}> holds NaN or infinity."
        raise FileFormatError(msg)
    return values


def _xml_value_and_width(
    path: Path, parent: ET.Element, tag: str, count: int, where: str
) -> tuple[list[float], float | None]:
    children = list(parent)
    if not children or children[0].tag != tag:
        found = f"<{children[0].tag}>" if children else "nothing"
        msg = f"{path}, {where}: <{parent.tag}> starts with {found}, expected <{tag}>."
        raise FileFormatError(msg)
    value = _xml_numbers(path, children[0], count, where)
    width = None
    if len(children) > 1:
        if children[1].tag != "width" or len(children) > 2:
            names = ", ".join(f"<{child.tag}>" for child in children[1:])
            msg = f"{path}, {where}: <{parent.tag}> holds {names} after <{tag}>; expected <width>."
            raise FileFormatError(msg)
        width = _xml_numbers(path, children[1], 1, where)[0]
    return value, width


def _xml_kernel(path: Path, element: ET.Element, where: str) -> _XmlKernel:
    children = list(element)
    weight = 1.0  # Nuklei's default
    if children and children[0].tag == "weight":
        weight = _xml_numbers(path, children[0], 1, where)[0]
        children = children[1:]
    if not children or children[0].tag != "location":
        msg = f"{path}, {where}: expected <location> (after an optional <weight>)."
        raise FileFormatError(msg)
    location, location_width = _xml_value_and_width(path, children[0], "vector3", 3, where)
    if len(children) == 1:
        msg = (
            f"{path}, {where}: no <orientation>, so a position-only (r3) kernel; edgeparts reads "
            "oriented points (s2p, s2) and poses (so3)."
        )
        raise FileFormatError(msg)
    if children[1].tag != "orientation" or len(children) > 2:
        names = ", ".join(f"<{child.tag}>" for child in children[1:])
        msg = f"{path}, {where}: found {names} after <location>; expected one <orientation>."
        raise FileFormatError(msg)
    orientation_element = children[1]
    domain = _XML_DOMAINS.get(orientation_element.get("domain", ""))
    if domain is None:
        msg = (
            f"{path}, {where}: orientation domain {orientation_element.get('domain')!r}; "
            "expected 's2p', 's2' or 'so3'."
        )
        raise FileFormatError(msg)
    if domain == "so3":
        quaternion = orientation_element.find("quaternion")
        order = "wxyz" if quaternion is None else quaternion.get("format", "wxyz")
        if order != "wxyz":
            msg = f"{path}, {where}: quaternion format {order!r}; expected 'wxyz'."
            raise FileFormatError(msg)
        tag, count = "quaternion", 4
    else:
        tag, count = "vector3", 3
    orientation, orientation_width = _xml_value_and_width(
        path, orientation_element, tag, count, where
    )
    return _XmlKernel(weight, location, location_width, domain, orientation, orientation_width)


def _common_width(
    path: Path, widths: list[float | None], what: str, unit: str, override: str
) -> float:
    if any(width is None for width in widths):
        msg = f"{path}: some kernels have no {what} width; pass {override}= to set it."
        raise FileFormatError(msg)
    values = np.array(widths, dtype=np.float64)
    low, high = values.min(), values.max()
    if high - low > _WIDTH_RTOL * abs(high):
        msg = (
            f"{path}: the {what} widths differ across kernels (from {low:.6g} to {high:.6g} "
            f"{unit}); edgeparts uses one bandwidth per density: pass {override}= to override."
        )
        raise FileFormatError(msg)
    if not high > 0:
        msg = (
            f"{path}: the {what} width is {high:g}, so the file holds points rather than a "
            f"density; pass {override}= to set a bandwidth."
        )
        raise FileFormatError(msg)
    return float(high)


def import_nuklei_xml(
    path: str | os.PathLike[str],
    *,
    length_unit: LengthUnit | str = "m",
    position_bandwidth: float | None = None,
    orientation_bandwidth: float | None = None,
) -> OrientedPointDensity | PoseDensity:
    """Read a density from Nuklei's XML format (see :func:`export_nuklei_xml`).

    Follows Nuklei's ``NukleiReader``: a root ``<kernelCollection>`` (``version`` "1.0" or
    absent) of ``<kernel>`` elements, each an optional ``<weight>`` (default 1), a
    ``<location>`` with ``<vector3>`` and an optional ``<width>``, and an ``<orientation>``
    whose ``domain`` is ``s2p`` (axial, Nuklei's r3xs2p), ``s2`` (directed, r3xs2) or ``so3``
    (``se3`` too, as Nuklei accepts) with a ``<vector3>`` or a ``<quaternion>`` (w x y z) and
    an optional ``<width>``. Directions and quaternions are normalised, as Nuklei does.
    Position-only (r3) kernels and mixed domains are refused. The kernel family of the
    result is ``"nuklei"``. DTDs and entity declarations are refused.

    Parameters
    ----------
    path : str or os.PathLike
        The file, UTF-8.
    length_unit : {"m", "mm"}, default "m"
        Unit of positions and location widths in the file; converted to metres.
    position_bandwidth : float, optional
        Position bandwidth in metres, replacing the file's location widths (needed for
        Nuklei point files, whose widths are 0, and for widths that differ across kernels).
    orientation_bandwidth : float, optional
        Orientation bandwidth in radians, replacing the file's orientation widths.

    Returns
    -------
    OrientedPointDensity or PoseDensity
        The fitted density, with the file's weights.

    Raises
    ------
    FileFormatError
        Malformed XML, a DTD, an unexpected element, a bad number, mixed domains, missing,
        zero or differing widths (without an override), or bad weights; the message names
        the kernel.
    InputError
        An unknown length unit or a bad bandwidth override.
    """
    target = Path(os.fspath(path))
    scale = _units_per_metre(length_unit)
    root = _parse_xml(target, _read_text(target))
    if root.tag != "kernelCollection":
        msg = f"{target}: the root element is <{root.tag}>, expected <kernelCollection>."
        raise FileFormatError(msg)
    version = root.get("version")
    if version not in (None, "1.0"):
        msg = f"{target}: kernelCollection version {version!r}; edgeparts reads version 1.0."
        raise FileFormatError(msg)
    children = list(root)
    kernels: list[_XmlKernel] = []
    for index, element in enumerate(children, start=1):
        where = f"kernel {index} of {len(children)}"
        if element.tag != "kernel":
            msg = f"{target}: element {index} is <{element.tag}>, expected <kernel>."
            raise FileFormatError(msg)
        kernel = _xml_kernel(target, element, where)
        if kernels and kernel.domain != kernels[0].domain:
            msg = (
                f"{target}, {where}: domain {kernel.domain!r}, but kernel 1 has "
                f"{kernels[0].domain!r}; a density has one kind of kernel."
            )
            raise FileFormatError(msg)
        kernels.append(kernel)
    if not kernels:
        msg = f"{target}: the kernelCollection holds no kernels."
        raise FileFormatError(msg)
    weights = np.array([kernel.weight for kernel in kernels])
    if np.any(weights < 0) or not weights.sum() > 0:
        msg = f"{target}: weights must be >= 0 with a positive sum, got min {weights.min():.6g}."
        raise FileFormatError(msg)
    unit = LengthUnit(length_unit).value
    if position_bandwidth is None:
        location_width = _common_width(
            target,
            [kernel.location_width for kernel in kernels],
            "location",
            unit,
            "position_bandwidth",
        )
        position_bandwidth = location_width / scale
    if orientation_bandwidth is None:
        orientation_bandwidth = _common_width(
            target,
            [kernel.orientation_width for kernel in kernels],
            "orientation",
            "rad",
            "orientation_bandwidth",
        )
    positions = np.array([kernel.location for kernel in kernels]) / scale
    orientations = _normalised_rows(
        target,
        np.array([kernel.orientation for kernel in kernels]),
        lambda row: f"kernel {row + 1}",
    )
    domain = kernels[0].domain
    if domain == "so3":
        poses = PoseDensity(position_bandwidth, orientation_bandwidth, kernel="nuklei")
        return poses.fit(positions, orientations, weights)
    points = OrientedPointDensity(
        position_bandwidth,
        orientation_bandwidth,
        kernel="nuklei",
        symmetry="axial" if domain == "s2p" else "directed",
    )
    return points.fit(positions, orientations, weights)
