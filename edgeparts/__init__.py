"""edgeparts: learn predictive object parts from grasp exploration and transfer grasps.

The core package. Its public names are importable from here (``edgeparts.PoseDensity``) or
from their modules (``edgeparts.density.PoseDensity``); submodules load on first use, so
``import edgeparts`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "EdgepartsError": "errors",
    "FileFormatError": "errors",
    "InputError": "errors",
    "KernelFamily": "kernels",
    "Symmetry": "kernels",
    "OrientedPointDensity": "density",
    "PoseDensity": "density",
    "BhattacharyyaEstimate": "density",
    "bhattacharyya": "density",
    "concatenate": "density",
    "save_density": "io",
    "load_density": "io",
    "CameraInfo": "camera",
    "StereoRig": "camera",
    "ObjectModel": "models",
    "ObjectLibrary": "models",
    "Part": "models",
    "PartDictionary": "models",
    "align": "pose",
    "rank_parts": "parts",
    "transfer": "parts",
}

_SUBMODULES = (
    "bags",
    "camera",
    "datasets",
    "density",
    "edges",
    "edges2d",
    "errors",
    "geometry",
    "intervals",
    "io",
    "kernels",
    "models",
    "parallel",
    "parts",
    "pose",
    "ppf",
    "progress",
    "visibility",
    "viz",
)

__all__ = ["__version__", *sorted(_EXPORTS), *_SUBMODULES]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"edgeparts.{_EXPORTS[name]}"), name)
    if name in _SUBMODULES:
        return importlib.import_module(f"edgeparts.{name}")
    msg = f"module 'edgeparts' has no attribute {name!r}"
    raise AttributeError(msg)
