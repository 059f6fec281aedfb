"""A density in every format edgeparts exports: Nuklei TXT and XML, PLY, or its kernels as poses.

:func:`export_density` writes an :class:`~edgeparts.density.OrientedPointDensity` or a
:class:`~edgeparts.density.PoseDensity` in a :class:`DensityFormat` (Nuklei TXT or XML,
PLY of oriented points) or, for a pose density, in a
:class:`~edgeparts.io.pose_export.PoseFormat`: one pose per kernel, its weight the kernel's
normalised to sum 1. :func:`export_format` tells the format from a file's suffix.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import Choice, InputError
from edgeparts.io.nuklei import LengthUnit, export_nuklei_txt, export_nuklei_xml
from edgeparts.io.ply import export_density_ply
from edgeparts.io.pose_export import DEFAULT_POSE_TOPIC, PoseFormat, PoseList, export_poses

__all__ = ["EXPORT_FORMATS", "DensityFormat", "export_density", "export_format"]


class DensityFormat(Choice):
    """The formats of a density's kernels (beside the :class:`PoseFormat` of poses)."""

    NUKLEI_TXT = "nuklei-txt"
    NUKLEI_XML = "nuklei-xml"
    PLY = "ply"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("density format", "formats")


#: Every format :func:`export_density` takes, by name: the density formats, then the poses'.
EXPORT_FORMATS = tuple(f.value for f in DensityFormat) + tuple(f.value for f in PoseFormat)
_SUFFIXES = {".txt": DensityFormat.NUKLEI_TXT, ".xml": DensityFormat.NUKLEI_XML}
_SUFFIXES[".ply"] = DensityFormat.PLY


def export_format(path: str | os.PathLike[str]) -> str | None:
    """The export format named by the suffix of ``path`` (``.txt`` nuklei-txt, ``.xml``
    nuklei-xml, ``.ply`` ply, and the :class:`PoseFormat` suffixes), or None."""
    suffix = Path(path).suffix.lower()
    if suffix in _SUFFIXES:
        return _SUFFIXES[suffix].value
    fmt = PoseFormat.from_suffix(path)
    return None if fmt is None else fmt.value


def export_density(
    path: str | os.PathLike[str],
    density: OrientedPointDensity | PoseDensity,
    fmt: DensityFormat | PoseFormat | str | None = None,
    *,
    length_unit: LengthUnit | str = "m",
    allow_weight_loss: bool = False,
    frame_id: str = "object",
    topic: str = DEFAULT_POSE_TOPIC,
    stamp_ns: int = 0,
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``density`` to ``path`` in ``fmt``, atomically.

    Parameters
    ----------
    path : path
        The file (or, for a ROS 2 bag format, the bag folder) to write.
    density : OrientedPointDensity or PoseDensity
        A fitted density.
    fmt : str, optional
        One of :data:`EXPORT_FORMATS` (default: :func:`export_format` of ``path``). The pose
        formats take pose densities only, ``ply`` oriented points only.
    length_unit : {"m", "mm"}
        Nuklei files only.
    allow_weight_loss : bool
        nuklei-txt only: write weighted kernels although TXT drops the weights.
    frame_id, topic, stamp_ns, metadata
        Pose formats only (:func:`~edgeparts.io.pose_export.export_poses`): the poses'
        frame, and a bag's topic and header stamp (nanoseconds); metadata for CSV / JSON.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        An unknown format, a suffix that names none, or a format the density cannot take.
    """
    if fmt is None:
        fmt = export_format(path)
        if fmt is None:
            msg = (
                f"Cannot tell the format of {path} from its suffix; give fmt, one of "
                f"{', '.join(EXPORT_FORMATS)}."
            )
            raise InputError(msg)
    name = str(getattr(fmt, "value", fmt))
    if name not in EXPORT_FORMATS:
        msg = f"Unknown export format {name!r}; valid formats are {', '.join(EXPORT_FORMATS)}."
        raise InputError(msg)
    if name == DensityFormat.NUKLEI_TXT:
        return export_nuklei_txt(
            path, density, length_unit=length_unit, allow_weight_loss=allow_weight_loss
        )
    if name == DensityFormat.NUKLEI_XML:
        return export_nuklei_xml(path, density, length_unit=length_unit)
    if name == DensityFormat.PLY:
        if not isinstance(density, OrientedPointDensity):
            msg = "Expected oriented points for PLY export, got a pose density (use nuklei-xml)."
            raise InputError(msg)
        return export_density_ply(path, density)
    if not isinstance(density, PoseDensity):
        valid = ", ".join(f.value for f in DensityFormat)
        msg = f"Expected a pose density for {name}, got oriented points; export them as {valid}."
        raise InputError(msg)
    weights = np.asarray(density.weights_, dtype=np.float64)
    poses = PoseList(
        density.positions_, density.quaternions_, frame_id, weights=weights / weights.sum()
    )
    return export_poses(path, poses, fmt=name, topic=topic, stamp_ns=stamp_ns, metadata=metadata)
