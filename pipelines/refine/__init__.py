"""Refine logged grasp poses relative to the object with a gtsam factor graph.

:mod:`~edgeparts.pipelines.refine.graph` holds the graph (its docstring states the model,
what the data can and cannot tell and the conventions),
:mod:`~edgeparts.pipelines.refine.synthetic_exploration` a synthetic exploration under that
model. ``se3_exp`` and ``se3_log`` are
:func:`edgeparts.geometry.se3_exp` and :func:`edgeparts.geometry.se3_log`, re-exported here.
"""

from edgeparts.geometry import se3_exp, se3_log
from edgeparts.pipelines.refine.graph import (
    GraspObservations,
    RefinedGrasps,
    RefineSettings,
    RobustLoss,
    grasp_errors,
    mount_from_markers,
    naive_grasps,
    nees,
    refine_grasps,
)
from edgeparts.pipelines.refine.synthetic_exploration import simulate_observations

__all__ = [
    "GraspObservations",
    "RefineSettings",
    "RefinedGrasps",
    "RobustLoss",
    "grasp_errors",
    "mount_from_markers",
    "naive_grasps",
    "nees",
    "refine_grasps",
    "se3_exp",
    "se3_log",
    "simulate_observations",
]
