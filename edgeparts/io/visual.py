"""An object's visual density from whichever file holds it: what grasps are transferred to.

:func:`load_visual` reads an edgeparts object model (its visual density, in its frame), an
oriented-point density file, or a PLY of points with normals (vertex properties x y z nx
ny nz, optional weight) fitted with the kernel of a given density (a dictionary part's).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from edgeparts.density import OrientedPointDensity
from edgeparts.errors import FileFormatError, InputError
from edgeparts.io.densities import DENSITY_SCHEMA, load_density
from edgeparts.io.files import read_header
from edgeparts.io.model_files import MODEL_SCHEMA, load_model
from edgeparts.io.ply import read_ply

__all__ = ["load_visual"]

_OBJECT_FRAME = "object"  # ObjectModel.frame's default (docs/frames.md)


def load_visual(
    path: str | os.PathLike[str], *, like: OrientedPointDensity | None = None
) -> tuple[OrientedPointDensity, str]:
    """The visual density in ``path`` and the frame it is in.

    Parameters
    ----------
    path : path
        An object model file (``.npz``, its visual density and frame), an oriented-point
        density file (``.npz``, frame ``"object"``) or a PLY file of points with normals
        (``.ply``: x y z in metres, nx ny nz, normalised here; an optional per-point weight).
    like : OrientedPointDensity, optional
        Needed for a PLY file: its kernel, bandwidths, symmetry and cutoff are those the
        points are fitted with (e.g. a dictionary part's visual density).

    Returns
    -------
    density : OrientedPointDensity
    frame : str

    Raises
    ------
    FileFormatError
        A PLY without the x y z nx ny nz properties or with a zero normal, or an ``.npz``
        that holds something else (a pose density, a dictionary, ...).
    InputError
        A PLY file without ``like``.
    """
    path = Path(path)
    if path.suffix.lower() == ".ply":
        if like is None:
            msg = f"{path}: a PLY of points needs like=, the density whose kernel fits them."
            raise InputError(msg)
        return _ply_density(path, like), _OBJECT_FRAME
    schema = read_header(path)["schema"]
    if schema == MODEL_SCHEMA:
        model = load_model(path)
        return model.visual, model.frame
    if schema == DENSITY_SCHEMA:
        loaded = load_density(path)
        if isinstance(loaded, OrientedPointDensity):
            return loaded, _OBJECT_FRAME
    msg = (
        f"{path} holds {schema!r}{' (a pose density)' if schema == DENSITY_SCHEMA else ''}; "
        "give an object model, an oriented-point density or a PLY of points with normals."
    )
    raise FileFormatError(msg)


def _ply_density(path: Path, like: OrientedPointDensity) -> OrientedPointDensity:
    columns = read_ply(path)
    missing = [c for c in ("x", "y", "z", "nx", "ny", "nz") if c not in columns]
    if missing:
        msg = f"{path}: no {' '.join(missing)} vertex properties; need x y z nx ny nz."
        raise FileFormatError(msg)
    p = np.column_stack([columns[c] for c in "xyz"]).astype(np.float64)
    d = np.column_stack([columns[c] for c in ("nx", "ny", "nz")]).astype(np.float64)
    norms = np.linalg.norm(d, axis=1, keepdims=True)
    if not np.all(norms > 0):
        msg = f"{path}: {int(np.sum(norms == 0))} points have a zero normal."
        raise FileFormatError(msg)
    weights = columns["weight"].astype(np.float64) if "weight" in columns else None
    params = like.get_params()
    return OrientedPointDensity(
        params["position_bandwidth"],
        params["orientation_bandwidth"],
        kernel=params["kernel"],
        symmetry=params["symmetry"],
        cutoff=params["cutoff"],
    ).fit(p, d / norms, weights)
