"""Densities in edgeparts' own format: :func:`save_density` and :func:`load_density`.

A density file is a versioned ``.npz`` container of :mod:`edgeparts.io.files` with schema
:data:`DENSITY_SCHEMA` and version :data:`DENSITY_VERSION`; :func:`load_density` validates
everything it reads and raises :class:`~edgeparts.errors.FileFormatError` with a one-line
message that names the file and what is wrong.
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
from edgeparts.io.files import _is_int, check_npz_array, read_npz, write_npz_atomic

__all__ = ["DENSITY_SCHEMA", "DENSITY_VERSION", "load_density", "save_density"]

DENSITY_SCHEMA = "edgeparts.density"
"""The ``schema`` of a density file written by :func:`save_density`."""
DENSITY_VERSION = 1
"""The newest density file version this edgeparts writes and reads."""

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
    kind, positions, orientations, weights = _fitted(density)
    header: dict[str, Any] = {
        "schema": DENSITY_SCHEMA,
        "version": DENSITY_VERSION,
        "class": kind.name,
        "params": _plain(density.get_params()),
        "units": {"position": "m", "orientation": "rad"},
        "quaternion_order": "wxyz",
        "n_kernels": len(positions),
    }
    if metadata is not None:
        if not isinstance(metadata, Mapping):
            msg = f"Expected metadata as a dict, got {type(metadata).__name__}."
            raise InputError(msg)
        header["metadata"] = dict(metadata)
    arrays = {"positions": positions, kind.orientation: orientations, "weights": weights}
    return write_npz_atomic(path, arrays, header)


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
    kind = _KINDS.get(header["class"])
    if kind is None:
        msg = f"{target}: class {header['class']!r} is not one of {', '.join(_KINDS)}."
        raise FileFormatError(msg)
    if header["units"] != {"position": "m", "orientation": "rad"}:
        msg = f"{target}: units {header['units']!r}, expected metres and radians ('m', 'rad')."
        raise FileFormatError(msg)
    if header["quaternion_order"] != "wxyz":
        msg = f"{target}: quaternion_order {header['quaternion_order']!r}, expected 'wxyz'."
        raise FileFormatError(msg)
    n = header["n_kernels"]
    if not _is_int(n) or n < 1:
        msg = f"{target}: n_kernels is {n!r}, expected an int >= 1."
        raise FileFormatError(msg)
    params = header["params"]
    if not isinstance(params, dict):
        msg = f"{target}: params is a {type(params).__name__}, expected a JSON object."
        raise FileFormatError(msg)
    missing = [key for key in kind.params if key not in params]
    if missing:
        msg = f"{target}: params lack {', '.join(missing)}."
        raise FileFormatError(msg)
    expected = {"positions", kind.orientation, "weights"}
    unexpected = sorted(set(arrays) - expected)
    if unexpected:
        msg = f"{target}: unexpected arrays {unexpected} in a {kind.name} file."
        raise FileFormatError(msg)
    positions = check_npz_array(target, arrays, "positions", (n, 3))
    orientations = check_npz_array(target, arrays, kind.orientation, (n, kind.width))
    weights = check_npz_array(target, arrays, "weights", (n,))
    _check_unit_rows(target, kind.orientation, orientations)
    if np.any(weights < 0) or not weights.sum() > 0:
        msg = f"{target}: weights must be >= 0 with a positive sum, got min {weights.min():.6g}."
        raise FileFormatError(msg)
    try:
        density = kind.cls(**params)
        density.fit(positions, orientations, weights)
    except (TypeError, ValueError) as err:
        msg = f"{target}: its {kind.name} parameters or arrays are refused: {err}"
        raise FileFormatError(msg) from err
    return density
