"""PyBullet objects, a three-finger hand, grasp quality and the paper's simulated experiment.

``edgeparts.sim`` is the simulation package (folder ``sim/``): generated objects and surface
points (:mod:`~edgeparts.sim.objects`, :mod:`~edgeparts.sim.surface`), the kinematic
Barrett hand built from GraspIt's meshes and grasp execution (:mod:`~edgeparts.sim.hand`,
:mod:`~edgeparts.sim.grasping`), Ferrari-Canny epsilon (:mod:`~edgeparts.sim.quality`), a
dynamic lift-and-shake oracle (:mod:`~edgeparts.sim.dynamics`), batches of simulated grasps
and object models (:mod:`~edgeparts.sim.simulate`) and the leave-one-out experiment of the
paper's Sec. V-A (:mod:`~edgeparts.sim.experiment`, its nested leave-one-out choice of
settings :mod:`~edgeparts.sim.selection`, tables via :mod:`~edgeparts.sim.stats`, seeds
pooled by :mod:`~edgeparts.sim.pooling`, its output folder's layout
:mod:`~edgeparts.sim.run_layout`, a finished run read back by
:mod:`~edgeparts.sim.finished_run`),
and textured stereo scenes with exact edge ground truth for perception tests and benchmarks
(:mod:`~edgeparts.sim.render`, scenes in :mod:`~edgeparts.sim.scenes`, patterns and UV maps
in :mod:`~edgeparts.sim.textures`).

Importing it imports PyBullet once with its build banner (printed on file descriptor 2)
silenced, so command output and progress bars stay clean.
"""

from __future__ import annotations

import os
import sys


def _flush_c_stdio() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - no C library to flush
        pass


def _import_pybullet_quietly() -> None:
    if "pybullet" in sys.modules:
        return
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            import pybullet  # noqa: F401

            _flush_c_stdio()  # in case C buffered the banner
    finally:
        os.dup2(saved, 2)
        os.close(saved)


_import_pybullet_quietly()
