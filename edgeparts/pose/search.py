"""The search for the modes of the pose density: :func:`align`.

Hypotheses come from point-pair features (:mod:`edgeparts.ppf`): a pair of oriented points
of the scene and a pair of the model with the same distance and angles determine a pose,
and per scene reference point the poses are voted in (model point, rotation angle) space,
so the handle of a mug or a small part gets its own votes however much surface surrounds
it. The best-voted hypotheses are scored with a widened density, the best distinct ones
refined by robust iterative closest points (:func:`~edgeparts.pose.icp.refine_icp`:
point-to-plane for surfaces, point-to-line for edges), and the refined poses ranked by the
Monte Carlo q of the actual densities (:class:`~edgeparts.pose.scorer.PoseScorer`) and by
how much of each cloud the other explains (:mod:`edgeparts.pose.support`). The search is
deterministic for a given ``rng``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from edgeparts import geometry, ppf
from edgeparts.density import OrientedPointDensity
from edgeparts.errors import InputError
from edgeparts.kernels import Symmetry
from edgeparts.pose.icp import refine_icp
from edgeparts.pose.scorer import PoseScorer, _check_pair
from edgeparts.pose.support import _explained

__all__ = ["AlignmentOptions", "AlignmentResult", "SearchChain", "align"]


@dataclass(frozen=True)
class AlignmentOptions:
    """Settings of :func:`align`; the defaults suit objects of 5-50 cm.

    Attributes
    ----------
    n_samples : int
        Points of the model used by the Monte Carlo pose density (Eq. 4).
    feature_step : float or None, metres
        Distance step of the point-pair features and voxel size of their sampling; default
        ``max(diameter / 20, 1.5 mm)`` of the model.
    angle_step : float, radians
        Angle step of the point-pair features.
    n_references : int
        Scene reference points that vote.
    votes_kept : int
        Hypotheses kept per reference point.
    n_refine : int
        Distinct hypotheses refined by ICP.
    icp_iterations : int
    n_modes : int
        Distinct refined poses returned.
    coarse_points : int
        Model points used to rank the raw hypotheses.
    coarse_shortlist : int
        Hypotheses (best by q) whose explained fractions are computed before refinement.
    max_tilt : float or None, radians
        A prior that model and scene frames share their z axis (objects resting upright, as
        in the simulated experiment): three quarters of the refined hypotheses are drawn
        from those within the limit, and a refined pose that turns the model's z axis more
        than this from the scene's is returned only with evidence, a log q at least
        ``tilt_evidence`` above every pose within the limit (or if no pose is within it).
        None (default): no prior, every orientation is equally likely.
    tilt_evidence : float
        See ``max_tilt``; natural-log units of q.
    """

    n_samples: int = 1000
    feature_step: float | None = None
    angle_step: float = math.radians(12.0)
    n_references: int = 200
    votes_kept: int = 3
    n_refine: int = 14
    icp_iterations: int = 20
    n_modes: int = 6
    coarse_points: int = 150
    coarse_shortlist: int = 300
    max_tilt: float | None = None
    tilt_evidence: float = 1.0

    def __post_init__(self) -> None:
        tilt = self.max_tilt
        if tilt is not None and not (isinstance(tilt, int | float) and 0 <= tilt <= math.pi):
            msg = f"Expected max_tilt in [0, pi] radians or None, got {tilt!r}."
            raise InputError(msg)
        if not (isinstance(self.tilt_evidence, int | float) and self.tilt_evidence >= 0):
            msg = f"Expected tilt_evidence >= 0 (log q), got {self.tilt_evidence!r}."
            raise InputError(msg)
        for name in ("n_samples", "n_references", "votes_kept", "n_refine", "n_modes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                msg = f"Expected AlignmentOptions.{name} to be an integer >= 1, got {value!r}."
                raise InputError(msg)


@dataclass(frozen=True, eq=False)
class AlignmentResult:
    """Modes of the pose density of a model in a scene.

    Attributes
    ----------
    poses : ndarray of shape (k, 4, 4)
        Distinct refined model-to-scene poses, best first: by ``support`` when the search had
        a viewpoint or the model is at least half the scene's size, by ``log_q`` otherwise
        (a part inside a larger object).
    log_q : ndarray of shape (k,)
        Monte Carlo log q(x) of each pose (Eq. 6).
    weights : ndarray of shape (k,)
        q normalised over the returned poses: the poses as weighted samples of the modes.
    support : ndarray of shape (k,)
        The fraction of model points the scene explains plus the fraction of scene points
        the model explains, in [0, 2] (see ``_explained``).
    n_hypotheses : int
        Pose hypotheses the point-pair votes produced.
    """

    poses: np.ndarray
    log_q: np.ndarray
    weights: np.ndarray
    support: np.ndarray
    n_hypotheses: int
    scorer: PoseScorer = field(repr=False)

    @property
    def best_pose(self) -> np.ndarray:
        """The best-supported pose, (4, 4)."""
        return self.poses[0]

    @property
    def best_score(self) -> float:
        """log q of the best pose."""
        return float(self.log_q[0])

    @property
    def scores(self) -> np.ndarray:
        """Alias of ``log_q``."""
        return self.log_q


@dataclass(frozen=True, eq=False)
class SearchChain:
    """One refined hypothesis of :func:`align`'s search, recorded with ``trace=``.

    Attributes
    ----------
    hypothesis : int
        Index of the point-pair hypothesis the chain started from.
    votes : float
        Its point-pair votes.
    coarse_log_q : float
        Its log q against the widened scene density that ranked the raw hypotheses.
    poses : ndarray of shape (m, 4, 4)
        Model-to-scene poses: the hypothesis, every ICP iterate, and the refined pose last.
    log_q : ndarray of shape (m,)
        Monte Carlo log q (Eq. 6) of each of ``poses``, with the search's own scorer.
    support : float
        Explained fractions of the refined pose, in [0, 2] (see ``AlignmentResult``).
    mode : int
        Index of the refined pose in ``AlignmentResult.poses``, or -1 if it was not returned
        (a near-duplicate of a better pose, or beyond ``n_modes``).
    """

    hypothesis: int
    votes: float
    coarse_log_q: float
    poses: np.ndarray
    log_q: np.ndarray
    support: float
    mode: int


def _search_chains(
    scorer: PoseScorer,
    chains: list[list[np.ndarray]],
    picked: list[int],
    votes: np.ndarray,
    coarse: np.ndarray,
    explained: np.ndarray,
    mode_of: dict[int, int],
) -> list[SearchChain]:
    out = []
    for j, (i, iterates) in enumerate(zip(picked, chains, strict=True)):
        poses = np.array(iterates)
        u, _, vt = np.linalg.svd(poses[:, :3, :3])  # score proper rotations
        poses[:, :3, :3] = u @ vt
        poses.flags.writeable = False
        log_q = scorer.log_q(poses)
        log_q.flags.writeable = False
        out.append(
            SearchChain(
                hypothesis=int(i),
                votes=float(votes[i]),
                coarse_log_q=float(coarse[i]),
                poses=poses,
                log_q=log_q,
                support=float(explained[j]),
                mode=mode_of.get(j, -1),
            )
        )
    return out


def _distinct(
    poses: np.ndarray, order: np.ndarray, pos_tol: float, ang_tol: float, k: int
) -> list[int]:
    """Greedy non-maximum suppression of poses in the given order."""
    kept: list[int] = []
    for i in order:
        ok = True
        for j in kept:
            if np.linalg.norm(poses[i, :3, 3] - poses[j, :3, 3]) < pos_tol:
                rel = poses[i, :3, :3].T @ poses[j, :3, :3]
                angle = math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1.0) / 2.0)))
                if angle < ang_tol:
                    ok = False
                    break
        if ok:
            kept.append(int(i))
            if len(kept) == k:
                break
    return kept


def _cluster(
    poses: np.ndarray, votes: np.ndarray, centre: np.ndarray, pos_tol: float, ang_tol: float
) -> list[np.ndarray]:
    """Greedy clusters of poses, in order of votes: members move the model's ``centre``
    within ``pos_tol`` (metres) of the cluster's first pose and rotate within ``ang_tol``.

    Returns
    -------
    list of ndarray of int
        Member indices of each cluster.
    """
    moved = np.einsum("kij,j->ki", poses[:, :3, :3], centre) + poses[:, :3, 3]
    heads: list[int] = []
    members: list[list[int]] = []
    cos_half = math.cos(ang_tol / 2.0)
    quats = geometry.quaternion_from_matrix(poses[:, :3, :3])
    for i in np.argsort(-votes, kind="stable"):
        if heads:
            h = np.array(heads)
            close = np.linalg.norm(moved[h] - moved[i], axis=1) < pos_tol
            close &= np.abs(quats[h] @ quats[i]) > cos_half
            hit = np.flatnonzero(close)
            if hit.size:
                members[int(hit[0])].append(int(i))
                continue
        heads.append(int(i))
        members.append([int(i)])
    return [np.array(m) for m in members]


def align(
    model: OrientedPointDensity,
    scene: OrientedPointDensity,
    *,
    rng: np.random.Generator,
    options: AlignmentOptions | None = None,
    viewpoint: np.ndarray | None = None,
    trace: list[SearchChain] | None = None,
) -> AlignmentResult:
    """Find the modes of the pose density of ``model`` in ``scene``.

    Parameters
    ----------
    model : OrientedPointDensity
        The part's (or object model's) visual density, model frame.
    scene : OrientedPointDensity
        The object's (or observed scene's) visual density, scene frame. May be a partial
        view, include clutter, or be much larger than the model.
    rng : numpy.random.Generator
    options : AlignmentOptions, optional
    viewpoint : array_like of shape (3,), metres, optional
        Where the camera that saw a partial ``scene`` stood, in the scene frame (the origin
        if the scene is in the camera's frame). Candidate poses are then also judged by the
        model surfaces the camera should have seen (see ``_explained``).
    trace : list, optional
        If given, receives one :class:`SearchChain` per refined hypothesis, in the order they
        were refined: its ICP iterates and their log q, for replays
        (:func:`edgeparts.viz.log_alignment`). Tracing scores every iterate, which costs
        extra evaluations of q but draws no random numbers, so the result is unchanged.

    Returns
    -------
    AlignmentResult
        Distinct poses (model frame -> scene frame) best first, with their log q.
    """
    opts = options or AlignmentOptions()
    model, scene = _check_pair(model, scene)
    view = None
    if viewpoint is not None:
        view = geometry.check_positions(np.reshape(viewpoint, (1, 3)), name="viewpoint")[0]
    axial = Symmetry.parse(model.symmetry) is Symmetry.AXIAL
    scorer = PoseScorer(model, scene, n_samples=opts.n_samples, rng=rng)
    mp, md = model.positions_, model.directions_
    sp, sd = scene.positions_, scene.directions_
    diameter = 2.0 * float(np.max(np.linalg.norm(mp - mp.mean(0), axis=1)))
    step = opts.feature_step or max(diameter / 20.0, 0.0015)
    features = ppf.ModelFeatures.build(
        mp, md, step=step, angle_step=opts.angle_step, axial=axial, rng=rng
    )
    hypotheses, votes = features.vote(
        sp, sd, n_references=opts.n_references, keep=opts.votes_kept, rng=rng
    )
    if len(hypotheses) == 0:
        hypotheses = np.eye(4)[None]
        votes = np.zeros(1)
    # Score every hypothesis against a density widened to the features' resolution.
    wide = OrientedPointDensity(
        math.hypot(max(scene.position_bandwidth, step), model.position_bandwidth),
        min(
            math.hypot(
                max(scene.orientation_bandwidth, opts.angle_step * 1.5), model.orientation_bandwidth
            ),
            math.pi,
        ),
        kernel=scene.kernel,
        symmetry=scene.symmetry,
        cutoff=2.5,  # a rough ranking; a short cutoff keeps it cheap
    ).fit(sp, sd, scene.weights_)
    coarse = scorer.log_q(hypotheses, density=wide, max_points=opts.coarse_points)
    n_icp = min(len(mp), 600)
    sub = rng.choice(len(mp), size=n_icp, replace=False) if len(mp) > n_icp else np.arange(len(mp))
    tree = cKDTree(sp)
    end = max(scene.position_bandwidth, step / 4.0)
    # Cluster the hypotheses (Drost et al.): a pose many reference points vote for is
    # likely, whatever its local score; refine the best member of the biggest clusters.
    clusters = _cluster(hypotheses, votes, mp.mean(axis=0), 2.0 * step, 2.0 * opts.angle_step)
    # Alternate between the biggest clusters (by votes; each represented by its member of
    # highest coarse q) and the hypotheses of highest coarse q, so that both a pose many
    # references agree on and one few references see but that fits well get refined.
    order_c = np.argsort(-np.array([votes[m].sum() for m in clusters]), kind="stable")
    heads = [int(clusters[c][np.argmax(coarse[clusters[c]])]) for c in order_c]
    by_q = [int(i) for i in np.lexsort((-votes, -coarse))]
    merged: list[int] = []
    seen: set[int] = set()
    for pair in zip(heads, by_q[: len(heads)], strict=False):
        for i in pair:
            if i not in seen:
                seen.add(i)
                merged.append(i)
    merged += [i for i in by_q if i not in seen]
    order = np.array(merged)
    if opts.max_tilt is None:
        picked = _distinct(hypotheses, order, step, opts.angle_step, opts.n_refine)
    else:
        # The upright prior already steers the search: most refinements go to hypotheses
        # within max_tilt, a quarter to the others, so that a tilted fit with evidence for
        # it can still be found (and then kept by _plausible_tilts).
        tilted = np.arccos(np.clip(hypotheses[:, 2, 2], -1.0, 1.0)) > opts.max_tilt
        n_tilted = max(1, opts.n_refine // 4)
        picked = _distinct(
            hypotheses, order[~tilted[order]], step, opts.angle_step, opts.n_refine - n_tilted
        )
        picked += _distinct(hypotheses, order[tilted[order]], step, opts.angle_step, n_tilted)
    # ICP on a subsample of the model, against the scene's kernel centres.
    chains: list[list[np.ndarray]] | None = None if trace is None else [[] for _ in picked]
    refined = np.array(
        [
            refine_icp(
                hypotheses[i],
                mp[sub],
                md[sub],
                tree,
                sp,
                sd,
                axial=axial,
                start_distance=2.0 * step,
                end_distance=end,
                iterations=opts.icp_iterations,
                iterates=None if chains is None else chains[j],
            )
            for j, i in enumerate(picked)
        ]
    )
    log_q = scorer.log_q(refined)
    # How much of each cloud the other explains (robust to partial views and clutter).
    explained = _explained(
        refined,
        mp,
        md,
        sp,
        sd,
        tree,
        axial=axial,
        tolerance=0.5 * end,
        rng=rng,
        max_scene=4000,
        viewpoint=view,
    )
    # With a viewpoint (a partial view), what the camera saw decides; for a part inside a
    # larger object q (Eq. 6) judges the fit better than explained fractions do.
    # Likewise for a whole object against a scene of about its size.
    scene_diameter = 2.0 * float(np.max(np.linalg.norm(sp - sp.mean(0), axis=1)))
    by_support = view is not None or diameter >= 0.5 * scene_diameter
    order = np.lexsort((-log_q, -explained)) if by_support else np.lexsort((-explained, -log_q))
    if opts.max_tilt is not None:
        order = order[_plausible_tilts(refined, log_q, opts.max_tilt, opts.tilt_evidence)[order]]
    keep = _distinct(refined, order, step / 2.0, math.radians(4.0), opts.n_modes)
    if trace is not None and chains is not None:
        trace.extend(
            _search_chains(
                scorer, chains, picked, votes, coarse, explained, {k: r for r, k in enumerate(keep)}
            )
        )
    poses, log_q, support = refined[keep], log_q[keep], explained[keep]
    finite = np.isfinite(log_q)
    weights = np.zeros(len(log_q))
    if finite.any():
        weights[finite] = np.exp(log_q[finite] - log_q[finite].max())
        weights /= weights.sum()
    return AlignmentResult(
        poses=poses,
        log_q=log_q,
        weights=weights,
        support=support,
        n_hypotheses=len(hypotheses),
        scorer=scorer,
    )


def _plausible_tilts(
    poses: np.ndarray, log_q: np.ndarray, max_tilt: float, evidence: float
) -> np.ndarray:
    """Mask (k,) of the poses allowed by the upright prior of ``AlignmentOptions.max_tilt``:
    those turning z by at most ``max_tilt``, and the others whose log q beats every such
    pose by ``evidence``; all of them if none is within the limit."""
    tilt = np.arccos(np.clip(poses[:, 2, 2], -1.0, 1.0))
    upright = tilt <= max_tilt
    if not upright.any():
        return np.ones(len(poses), dtype=bool)
    best = float(np.max(log_q[upright]))
    return upright | (log_q >= best + evidence)
