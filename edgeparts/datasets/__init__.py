"""Generated data with a known answer, for tests, the demo and benchmarks.

Nothing here is used by the method itself; every generator takes an explicit
``numpy.random.Generator`` and returns data in the units and frames of docs/frames.md.

- :mod:`~edgeparts.datasets.solids`: two analytic solids (a mug, a bracket) sampled
  uniformly by area with outward normals, grasps on their surfaces, and Gaussian noise;
- :mod:`~edgeparts.datasets.observations`: what one camera sees of a solid under a known
  pose (full, partial, partial on a table), and pose-error metrics;
- :mod:`~edgeparts.datasets.testbed`: object libraries sharing one handle, with grasp
  densities that make the handle the predictive part (the paper's Sec. IV with the answer
  known).

Submodules load on first use (``from edgeparts.datasets import testbed``).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["observations", "solids", "testbed"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    msg = f"module {__name__!r} has no attribute {name!r}"
    raise AttributeError(msg)
