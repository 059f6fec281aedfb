"""PyBullet objects, a three-finger hand, grasp quality and the paper's simulated experiment.

``edgeparts.sim`` is the simulation package (folder ``sim/``): generated objects and surface
points (:mod:`~edgeparts.sim.objects`, :mod:`~edgeparts.sim.surface`), the kinematic
Barrett-like hand and grasp execution (:mod:`~edgeparts.sim.hand`,
:mod:`~edgeparts.sim.grasping`), Ferrari-Canny epsilon (:mod:`~edgeparts.sim.quality`), a
dynamic lift-and-shake oracle (:mod:`~edgeparts.sim.dynamics`), batches of simulated grasps
and object models (:mod:`~edgeparts.sim.simulate`) and the leave-one-out experiment of the
paper's Sec. V-A (:mod:`~edgeparts.sim.experiment`, tables via :mod:`~edgeparts.sim.stats`).

Importing it imports PyBullet once with its build banner (printed on file descriptor 1)
silenced, so command output stays clean.
"""

from __future__ import annotations

import os
import sys


def _import_pybullet_quietly() -> None:
    if "pybullet" in sys.modules:
        return
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 1)
        os.close(saved)


_import_pybullet_quietly()
