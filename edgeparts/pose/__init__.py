"""Pose density of a part in an object (Eq. 2-4, 6) and the search for its modes.

The pose density of a model (a part's visual density ``v_p``) in a scene (an object's visual
density ``v_o``) is the SE(3) cross-correlation of Eq. 6,

    q(x) = integral v_p(y - x) v_o(y) dy = E_{z ~ v_p} [ v_o(t_x(z)) ],

the second form because a rigid motion preserves volume. :class:`PoseScorer` estimates it by
Monte Carlo (Eq. 4) with M samples of ``v_p`` drawn once, so that q is a smooth function of
x (common random numbers) and poses are compared on equal terms.

:func:`align` finds the modes of q. Hypotheses come from point-pair features
(:mod:`edgeparts.ppf`): a pair of oriented points of the scene and a pair of the model with
the same distance and angles determine a pose, and per scene reference point the poses are
voted in (model point, rotation angle) space, so the handle of a mug or a small part gets
its own votes however much surface surrounds it. The best-voted hypotheses are scored with
a widened density, the best distinct ones refined by robust iterative closest points
(point-to-plane for surfaces, point-to-line for edges), and the refined poses ranked by
the Monte Carlo q of the actual densities. The search is deterministic for a given ``rng``.

- :mod:`edgeparts.pose.scorer`: the Monte Carlo pose density, :class:`PoseScorer` and
  :func:`widened`.
- :mod:`edgeparts.pose.search`: :func:`align` and its :class:`AlignmentOptions`,
  :class:`AlignmentResult` and :class:`SearchChain` (hypotheses, clusters, ranking).
- :mod:`edgeparts.pose.icp`: :func:`refine_icp`, the robust ICP that refines hypotheses.
- :mod:`edgeparts.pose.support`: the explained fractions that rank refined poses.
- :mod:`edgeparts.pose.sampling`: :func:`powered_pose_samples`, weighted samples of q^c
  around the modes.
"""

from edgeparts.pose.icp import refine_icp
from edgeparts.pose.sampling import powered_pose_samples
from edgeparts.pose.scorer import PoseScorer, widened
from edgeparts.pose.search import AlignmentOptions, AlignmentResult, SearchChain, align

__all__ = [
    "AlignmentOptions",
    "AlignmentResult",
    "PoseScorer",
    "SearchChain",
    "align",
    "powered_pose_samples",
    "refine_icp",
    "widened",
]
