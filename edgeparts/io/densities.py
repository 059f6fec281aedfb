"""Densities in edgeparts' own format: :func:`save_density` and :func:`load_density`.

A density file is a versioned ``.npz`` container of :mod:`edgeparts.io.files` with schema
:data:`DENSITY_SCHEMA` and version :data:`DENSITY_VERSION`; :func:`load_density` validates
everything it reads and raises :class:`~edgeparts.errors.FileFormatError` with a one-line
message that names the file and what is wrong.

:func:`arrays_from_density` and :func:`density_from_arrays` turn a density into a header
entry plus prefixed arrays and back; files that hold several densities (the object models,
libraries and part dictionaries of :mod:`edgeparts.io.model_files`) are built on them.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import FileFormatError, InputError
from edgeparts.geometry import is_integer
from edgeparts.io.files import check_npz_array, read_npz, write_npz_atomic

__all__ = [
    "DENSITY_SCHEMA",
    "DENSITY_VERSION",
    "UNITS",
    "arrays_from_density",
    "check_conventions",
    "density_array_names",
    "density_from_arrays",
    "load_density",
    "save_density",
]

DENSITY_SCHEMA = "edgeparts.density"
"""The ``schema`` of a density file written by :func:`save_density`."""
DENSITY_VERSION = 1
"""The newest density file version this edgeparts writes and reads."""

UNITS = {"position": "m", "orientation": "rad"}
"""The ``units`` header entry of every edgeparts file: metres and radians."""

_UNIT_TOLERANCE = 1e-6  # allowed | |v| - 1 | for stored unit vectors and quaternions


@dataclass(frozen=True)
class _Kind:
    name: str
    cls: type[OrientedPointDensity] | type[PoseDensity]
    orientation: str  # fitted attribute (without "_") and array name
    width: int  # 3 for directions, 4 for quaternions
    params: tuple[str, ...]


_OPD = _Kind(
    "OrientedPointDensity",
    OrientedPointDensity,
    "directions",
    3,
    ("position_bandwidth", "orientation_bandwidth", "kernel", "symmetry", "cutoff"),
)
_PD = _Kind(
    "PoseDensity",
    PoseDensity,
    "quaternions",
    4,
    ("position_bandwidth", "orientation_bandwidth", "kernel", "cutoff"),
)
_KINDS = {kind.name: kind for kind in (_OPD, _PD)}


def _plain(value: Any) -> Any:
    """Enums to their values and numpy scalars to Python ones, for JSON."""
    if isinstance(value, Enum):
        return _plain(value.value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(key): _plain(item) for key, item in value.items()}
    return value


def _fitted(
    density: OrientedPointDensity | PoseDensity,
) -> tuple[_Kind, np.ndarray, np.ndarray, np.ndarray]:
    """The kind of a fitted density and its positions, orientations and weights."""
    if isinstance(density, OrientedPointDensity):
        kind = _OPD
    elif isinstance(density, PoseDensity):
        kind = _PD
    else:
        msg = f"Expected an OrientedPointDensity or a PoseDensity, got {type(density).__name__}."
        raise InputError(msg)
    if not hasattr(density, "positions_"):
        msg = f"The {kind.name} is not fitted: fit it before writing it."
        raise InputError(msg)
    positions = np.asarray(density.positions_, dtype=np.float64)
    orientations = np.asarray(getattr(density, f"{kind.orientation}_"), dtype=np.float64)
    weights = np.asarray(density.weights_, dtype=np.float64)
    return kind, positions, orientations, weights


def save_density(
    path: str | os.PathLike[str],
    density: OrientedPointDensity | PoseDensity,
    *,
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Save a fitted density to an edgeparts ``.npz`` file, atomically.

    The file holds the arrays ``positions`` (n, 3) metres, ``directions`` (n, 3) unit or
    ``quaternions`` (n, 4) unit (w, x, y, z), and ``weights`` (n,), all float64, and the
    header ``{"schema": "edgeparts.density", "version": 1, "class": ..., "params":
    density.get_params(), "units": {"position": "m", "orientation": "rad"},
    "quaternion_order": "wxyz", "n_kernels": n}`` plus ``"metadata"`` if given.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write (conventionally ``*.npz``; used as given).
    density : OrientedPointDensity or PoseDensity
        A fitted density.
    metadata : mapping of str to JSON values, optional
        Provenance to keep with it (source bag, frame, seed, ...); plain JSON only.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        An unfitted density or metadata that is not plain JSON; nothing is written.
    """
    entry, arrays = arrays_from_density(density)
    header: dict[str, Any] = {
        "schema": DENSITY_SCHEMA,
        "version": DENSITY_VERSION,
        "class": entry["class"],
        "params": entry["params"],
        "units": dict(UNITS),
        "quaternion_order": "wxyz",
        "n_kernels": entry["n_kernels"],
    }
    if metadata is not None:
        if not isinstance(metadata, Mapping):
            msg = f"Expected metadata as a dict, got {type(metadata).__name__}."
            raise InputError(msg)
        header["metadata"] = dict(metadata)
    return write_npz_atomic(path, arrays, header)


def arrays_from_density(
    density: OrientedPointDensity | PoseDensity, prefix: str = ""
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The header entry and the arrays that store a fitted density in an edgeparts file.

    The building block of :func:`save_density` and of the model files of
    :mod:`edgeparts.io.model_files`, which keep several densities in one file under array-name
    prefixes; :func:`density_from_arrays` reverses it.

    Parameters
    ----------
    density : OrientedPointDensity or PoseDensity
        A fitted density.
    prefix : str, default ""
        Prepended to every array name (e.g. ``"o0_visual_"``).

    Returns
    -------
    entry : dict
        ``{"class": ..., "params": density.get_params(), "n_kernels": n}``, plain JSON.
    arrays : dict of str to ndarray
        ``prefix + "positions"`` (n, 3) metres, ``prefix + "directions"`` (n, 3) unit or
        ``prefix + "quaternions"`` (n, 4) unit (w, x, y, z), and ``prefix + "weights"``
        (n,), all float64.

    Raises
    ------
    InputError
        Not a density, or not fitted.
    """
    kind, positions, orientations, weights = _fitted(density)
    entry = {
        "class": kind.name,
        "params": _plain(density.get_params()),
        "n_kernels": len(positions),
    }
    arrays = {
        f"{prefix}positions": positions,
        f"{prefix}{kind.orientation}": orientations,
        f"{prefix}weights": weights,
    }
    return entry, arrays


def density_array_names(
    density: OrientedPointDensity | PoseDensity, prefix: str = ""
) -> tuple[str, str, str]:
    """The names of the three arrays that store ``density`` under ``prefix``."""
    kind = _OPD if isinstance(density, OrientedPointDensity) else _PD
    return (f"{prefix}positions", f"{prefix}{kind.orientation}", f"{prefix}weights")


def check_conventions(path: str | os.PathLike[str], header: Mapping[str, Any]) -> None:
    """Check a header's ``units`` (metres, radians) and ``quaternion_order`` (wxyz).

    Raises
    ------
    FileFormatError
        Either key missing or with another value.
    """
    target = Path(os.fspath(path))
    for key in ("units", "quaternion_order"):
        if key not in header:
            msg = f"{target}: its header has no {key!r}."
            raise FileFormatError(msg)
    if header["units"] != UNITS:
        msg = f"{target}: units {header['units']!r}, expected metres and radians ('m', 'rad')."
        raise FileFormatError(msg)
    if header["quaternion_order"] != "wxyz":
        msg = f"{target}: quaternion_order {header['quaternion_order']!r}, expected 'wxyz'."
        raise FileFormatError(msg)


def _check_unit_rows(path: Path, name: str, rows: np.ndarray) -> None:
    norms = np.linalg.norm(rows, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > _UNIT_TOLERANCE)
    if bad.size:
        msg = (
            f"{path}: {bad.size} rows of {name!r} are not unit vectors (row {bad[0]} has norm "
            f"{norms[bad[0]]:.6g}); expected norm 1 within {_UNIT_TOLERANCE:g}."
        )
        raise FileFormatError(msg)


def load_density(path: str | os.PathLike[str]) -> OrientedPointDensity | PoseDensity:
    """Load a density saved by :func:`save_density`, validating everything.

    Parameters
    ----------
    path : str or os.PathLike
        The file.

    Returns
    -------
    OrientedPointDensity or PoseDensity
        A fitted density with the stored parameters, positions (metres), orientations and
        weights. The caller's metadata is in ``read_header(path)["metadata"]``.

    Raises
    ------
    FileFormatError
        A missing, truncated or corrupt file; another schema or a newer version; a header
        key missing or wrong; arrays missing, of the wrong dtype or shape, non-finite, not
        unit or with negative weights; parameters the density class refuses.
    """
    target = Path(os.fspath(path))
    header, arrays = read_npz(target, DENSITY_SCHEMA, DENSITY_VERSION)
    for key in ("class", "params", "units", "quaternion_order", "n_kernels"):
        if key not in header:
            msg = f"{target}: its header has no {key!r}."
            raise FileFormatError(msg)
    check_conventions(target, header)
    kind = _kind(target, header, "its header")
    expected = {"positions", kind.orientation, "weights"}
    unexpected = sorted(set(arrays) - expected)
    if unexpected:
        msg = f"{target}: unexpected arrays {unexpected} in a {kind.name} file."
        raise FileFormatError(msg)
    return density_from_arrays(target, header, arrays)


def _kind(path: Path, entry: Mapping[str, Any], where: str) -> _Kind:
    if not isinstance(entry, Mapping):
        msg = f"{path}: {where} is a JSON {type(entry).__name__}, expected an object."
        raise FileFormatError(msg)
    if "class" not in entry:
        msg = f"{path}: {where} has no 'class'."
        raise FileFormatError(msg)
    kind = _KINDS.get(entry["class"]) if isinstance(entry["class"], str) else None
    if kind is None:
        msg = f"{path}: class {entry['class']!r} is not one of {', '.join(_KINDS)}."
        raise FileFormatError(msg)
    return kind


def density_from_arrays(
    path: str | os.PathLike[str],
    entry: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
    prefix: str = "",
    *,
    where: str = "its header",
) -> OrientedPointDensity | PoseDensity:
    """Rebuild a density from the entry and arrays of :func:`arrays_from_density`, validated.

    Parameters
    ----------
    path : str or os.PathLike
        The file they were read from, for messages.
    entry : mapping
        A header entry with ``class``, ``params`` and ``n_kernels``.
    arrays : mapping of str to ndarray
        The file's arrays, as returned by :func:`~edgeparts.io.files.read_npz`.
    prefix : str, default ""
        The prefix of this density's array names.
    where : str, default "its header"
        Where ``entry`` sits in the header, for messages (e.g. ``"its 'visual' entry"``).

    Returns
    -------
    OrientedPointDensity or PoseDensity
        A fitted density.

    Raises
    ------
    FileFormatError
        An entry key missing or wrong; arrays missing, of the wrong dtype or shape,
        non-finite, not unit or with negative weights; parameters the class refuses.
    """
    target = Path(os.fspath(path))
    kind = _kind(target, entry, where)
    for key in ("params", "n_kernels"):
        if key not in entry:
            msg = f"{target}: {where} has no {key!r}."
            raise FileFormatError(msg)
    n = entry["n_kernels"]
    if not is_integer(n) or n < 1:
        msg = f"{target}: n_kernels is {n!r}, expected an int >= 1."
        raise FileFormatError(msg)
    params = entry["params"]
    if not isinstance(params, dict):
        msg = f"{target}: params is a {type(params).__name__}, expected a JSON object."
        raise FileFormatError(msg)
    missing = [key for key in kind.params if key not in params]
    if missing:
        msg = f"{target}: params lack {', '.join(missing)}."
        raise FileFormatError(msg)
    orientation_name = f"{prefix}{kind.orientation}"
    positions = check_npz_array(target, arrays, f"{prefix}positions", (n, 3))
    orientations = check_npz_array(target, arrays, orientation_name, (n, kind.width))
    weights = check_npz_array(target, arrays, f"{prefix}weights", (n,))
    _check_unit_rows(target, orientation_name, orientations)
    if np.any(weights < 0) or not weights.sum() > 0:
        msg = (
            f"{target}: {prefix}weights must be >= 0 with a positive sum, "
            f"got min {weights.min():.6g}."
        )
        raise FileFormatError(msg)
    try:
        density = kind.cls(**params)
        density.fit(positions, orientations, weights)
    except (TypeError, ValueError) as err:
        msg = f"{target}: its {kind.name} parameters or arrays are refused: {err}"
        raise FileFormatError(msg) from err
    return density
