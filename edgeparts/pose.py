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
from edgeparts.visibility import visible_points

__all__ = [
    "AlignmentOptions",
    "AlignmentResult",
    "PoseScorer",
    "SearchChain",
    "align",
    "powered_pose_samples",
    "widened",
]


def _check_visual(density: object, name: str) -> OrientedPointDensity:
    if not isinstance(density, OrientedPointDensity) or not hasattr(density, "n_kernels_"):
        msg = f"Expected {name} to be a fitted OrientedPointDensity, got {type(density).__name__}."
        raise InputError(msg)
    return density


def _check_pair(model: object, scene: object) -> tuple[OrientedPointDensity, OrientedPointDensity]:
    m = _check_visual(model, "the model (part) visual density")
    s = _check_visual(scene, "the scene (object) visual density")
    if Symmetry.parse(m.symmetry) is not Symmetry.parse(s.symmetry):
        msg = (
            f"Cannot align a {Symmetry.parse(m.symmetry).value} density with a "
            f"{Symmetry.parse(s.symmetry).value} one; surface normals and edges do not mix."
        )
        raise InputError(msg)
    return m, s


class PoseScorer:
    """Monte Carlo estimate of the pose density q(x) of Eq. 6.

    ``q(x) = E_{z ~ v_p}[v_o(t_x(z))]``. With ``method="centres"`` (the default) z runs over
    the kernel centres of ``v_p`` (all of them, or a weighted random subset of
    ``n_samples``) and each kernel's own spread is integrated analytically: a Gaussian
    kernel of width h_p averaged over a Gaussian density of width h_o is that density with
    width sqrt(h_o^2 + h_p^2) (and likewise, to first order, for the orientation kernels).
    This Rao-Blackwellised estimate has far less variance than drawing noisy samples, which
    is what lets the handle of a mug decide its roll. ``method="samples"`` is the literal
    Eq. 4: M samples of ``v_p`` evaluated in ``v_o``. For the ``nuklei`` cone the widened
    density is the same width rule applied to cones (an approximation). Either way the
    points are drawn once, so q is a smooth function of x and poses compare on equal terms.

    Parameters
    ----------
    model : OrientedPointDensity
        ``v_p``, the part's (model's) visual density, in the model frame.
    scene : OrientedPointDensity
        ``v_o``, the object's (scene's) visual density, in the scene frame.
    n_samples : int
        Points of ``v_p`` used.
    rng : numpy.random.Generator
    method : {"centres", "samples"}

    Attributes
    ----------
    points, directions : ndarray of shape (M, 3)
        The points of ``v_p`` used (model frame).
    weights : ndarray of shape (M,)
        Their weights, summing to 1.
    target : OrientedPointDensity
        The scene density they are evaluated in.
    """

    def __init__(
        self,
        model: OrientedPointDensity,
        scene: OrientedPointDensity,
        *,
        n_samples: int = 1000,
        rng: np.random.Generator,
        method: str = "centres",
    ) -> None:
        self.model, self.scene = _check_pair(model, scene)
        if (
            isinstance(n_samples, bool)
            or not isinstance(n_samples, int | np.integer)
            or n_samples < 1
        ):
            msg = f"Expected n_samples to be an integer >= 1, got {n_samples!r}."
            raise InputError(msg)
        if method == "samples":
            self.points, self.directions = self.model.sample(int(n_samples), rng=rng)
            self.weights = np.full(len(self.points), 1.0 / len(self.points))
            self.target = self.scene
        elif method == "centres":
            w = self.model.weights_ / self.model.total_weight_
            if self.model.n_kernels_ > n_samples:
                idx = rng.choice(self.model.n_kernels_, size=int(n_samples), replace=False, p=None)
                idx.sort()
                w = w[idx] / w[idx].sum()
            else:
                idx = np.arange(self.model.n_kernels_)
            self.points = self.model.positions_[idx]
            self.directions = self.model.directions_[idx]
            self.weights = w
            self.target = widened(self.scene, self.model)
        else:
            msg = f"Unknown scoring method {method!r}; valid methods are 'centres' and 'samples'."
            raise InputError(msg)
        # Shuffled, so that any prefix is a random subset (see ``max_points``).
        perm = rng.permutation(len(self.points))
        self.points, self.directions = self.points[perm], self.directions[perm]
        self.weights = self.weights[perm]

    def log_q(
        self,
        poses: np.ndarray,
        *,
        density: OrientedPointDensity | None = None,
        max_points: int | None = None,
    ) -> np.ndarray:
        """log q(x) for each model-to-scene pose.

        Parameters
        ----------
        poses : ndarray of shape (k, 4, 4)
            Model-to-scene rigid transforms.
        density : OrientedPointDensity, optional
            Evaluate against this scene density instead of ``target``.
        max_points : int, optional
            Use only this many of the points (a random subset), for a quick estimate.

        Returns
        -------
        ndarray of shape (k,)
            log q, in log(1 / (m^3 sr)); ``-inf`` where the part overlaps nothing.
        """
        t = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        target = self.target if density is None else density
        m = len(self.points) if max_points is None else min(max_points, len(self.points))
        pts, dirs, wts = (
            self.points[:m],
            self.directions[:m],
            self.weights[:m] / self.weights[:m].sum(),
        )
        moved_p = np.einsum("kij,nj->kni", t[:, :3, :3], pts) + t[:, None, :3, 3]
        moved_d = np.einsum("kij,nj->kni", t[:, :3, :3], dirs)
        logs = target.score_samples(moved_p.reshape(-1, 3), moved_d.reshape(-1, 3)).reshape(
            len(t), m
        )
        top = logs.max(axis=1)
        finite = np.isfinite(top)
        out = np.full(len(t), -np.inf)
        if finite.any():
            # An elementwise sum, not a BLAS matrix product: BLAS sums in an order that depends
            # on its thread count, and results must not depend on where a task runs.
            shifted = np.sum(np.exp(logs[finite] - top[finite, None]) * wts, axis=1)
            out[finite] = top[finite] + np.log(shifted)
        return out


def widened(scene: OrientedPointDensity, model: OrientedPointDensity) -> OrientedPointDensity:
    """``scene`` refitted with bandwidths sqrt(h_s^2 + h_m^2), sqrt(sigma_s^2 + sigma_m^2)."""
    h = math.hypot(scene.position_bandwidth, model.position_bandwidth)
    sigma = min(math.hypot(scene.orientation_bandwidth, model.orientation_bandwidth), math.pi)
    return OrientedPointDensity(
        h, sigma, kernel=scene.kernel, symmetry=scene.symmetry, cutoff=scene.cutoff
    ).fit(scene.positions_, scene.directions_, scene.weights_)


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


def _rms_radius(points: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((points - points.mean(0)) ** 2, axis=1))))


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


def refine_icp(
    pose: np.ndarray,
    model_points: np.ndarray,
    model_directions: np.ndarray,
    scene_tree: cKDTree,
    scene_points: np.ndarray,
    scene_directions: np.ndarray,
    *,
    axial: bool,
    start_distance: float,
    end_distance: float,
    iterations: int,
    iterates: list[np.ndarray] | None = None,
) -> np.ndarray:
    """Robust ICP from ``pose``: point-to-plane (directed normals) or point-to-line (axial edges).

    Correspondences are nearest scene points within a distance that shrinks geometrically
    from ``start_distance`` to ``end_distance`` (metres), with directions within 45 degrees;
    each Gauss-Newton step solves the 6x6 normal equations with Huber weights.

    Parameters
    ----------
    iterates : list, optional
        If given, receives the (4, 4) pose before the first step, after every step (its
        rotation block not yet re-orthonormalised) and the returned pose, in order.

    Returns
    -------
    ndarray of shape (4, 4)
        The refined model-to-scene pose.
    """
    R = pose[:3, :3].copy()
    t = pose[:3, 3].copy()
    if iterates is not None:
        iterates.append(np.array(pose, dtype=np.float64, copy=True))
    cos_max = math.cos(math.radians(45.0))
    ratio = (end_distance / start_distance) ** (1.0 / max(iterations - 1, 1))
    eye = np.eye(3)
    for it in range(iterations):
        limit = start_distance * ratio**it
        mp = model_points @ R.T + t
        md = model_directions @ R.T
        dist, idx = scene_tree.query(mp, distance_upper_bound=limit)
        ok = np.isfinite(dist)
        if ok.sum() < 6:
            break
        idx = idx[ok]
        p, d = mp[ok], md[ok]
        s, n = scene_points[idx], scene_directions[idx]
        dots = np.einsum("ij,ij->i", d, n)
        ok2 = (np.abs(dots) if axial else dots) > cos_max
        if ok2.sum() < 6:
            break
        p, s, n = p[ok2], s[ok2], n[ok2]
        outer = n[:, :, None] * n[:, None, :]
        # Point-to-plane for normals; point-to-line for edges; a little point-to-point keeps
        # the system well posed on planes and lines.
        W = (outer + 0.02 * eye) if not axial else (eye - 0.98 * outer)
        r = p - s
        res = np.sqrt(np.einsum("ni,nij,nj->n", r, W, r))
        huber = np.minimum(1.0, (0.5 * limit) / np.maximum(res, 1e-12))
        W = W * huber[:, None, None]
        J = np.zeros((len(p), 3, 6))
        J[:, 0, 1], J[:, 0, 2] = p[:, 2], -p[:, 1]
        J[:, 1, 0], J[:, 1, 2] = -p[:, 2], p[:, 0]
        J[:, 2, 0], J[:, 2, 1] = p[:, 1], -p[:, 0]
        J[:, :, 3:] = eye
        JW = np.einsum("nki,nkj->nij", J, W)
        H = np.einsum("nij,njk->ik", JW, J)
        g = np.einsum("nij,nj->i", JW, r)
        try:
            delta = -np.linalg.solve(H + 1e-12 * np.eye(6), g)
        except np.linalg.LinAlgError:
            break
        dR = geometry.matrix_from_rotvec(delta[:3])
        R = dR @ R
        t = dR @ t + delta[3:]
        if iterates is not None:
            step = np.eye(4)
            step[:3, :3], step[:3, 3] = R, t
            iterates.append(step)
        if np.linalg.norm(delta[:3]) < 1e-7 and np.linalg.norm(delta[3:]) < 1e-7:
            break
    u, _, vt = np.linalg.svd(R)
    out = np.eye(4)
    out[:3, :3] = u @ vt
    out[:3, 3] = t
    if iterates is not None:
        iterates.append(out.copy())
    return out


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


def _surface_gap(offsets: np.ndarray, directions: np.ndarray, axial: bool) -> np.ndarray:
    """Distance from points to the surface (normals) or line (edges) at their neighbours.

    Point-to-plane or point-to-line, so that the sampling density of the other cloud does
    not count as misfit.
    """
    along = np.einsum("ij,ij->i", offsets, directions)
    if not axial:
        return np.abs(along)
    return np.linalg.norm(offsets - along[:, None] * directions, axis=1)


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """cam2world (4, 4) of a camera at ``eye`` looking at ``target`` (OpenCV axes)."""
    z = target - eye
    z = z / max(float(np.linalg.norm(z)), 1e-12)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    out = np.eye(4)
    out[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    out[:3, 3] = eye
    return out


def _explained(
    poses: np.ndarray,
    model_points: np.ndarray,
    model_directions: np.ndarray,
    scene_points: np.ndarray,
    scene_directions: np.ndarray,
    scene_tree: cKDTree,
    *,
    axial: bool,
    tolerance: float,
    rng: np.random.Generator,
    max_scene: int = 1500,
    max_model: int | None = None,
    viewpoint: np.ndarray | None = None,
) -> np.ndarray:
    """Fraction of model points explained by the scene plus fraction of scene points
    explained by the model, for each model-to-scene pose.

    A point is explained by the other cloud's nearest point (within 4 tolerances) with weight
    exp(-d^2 / (2 tolerance^2)), d its point-to-plane (edges: point-to-line) distance, if
    their directions agree within 45 degrees. Unlike the
    kernel sum of q, each point counts once, so a pose cannot win by piling the model onto
    one dense region of the scene; and the scene term makes partial views pick the pose
    that accounts for what was seen (the paper's q cannot tell a partly seen mug from its
    upside-down twin). With a ``viewpoint`` (camera position, scene frame) and directed
    normals, the model term only counts the model points that camera would see under the
    pose (facing it and not hidden, by a z-buffer: :func:`edgeparts.visibility.visible_points`).
    """
    cos_max = math.cos(math.radians(45.0))
    camera = None
    if viewpoint is not None and not axial:
        camera = _look_at(viewpoint, scene_points.mean(axis=0))
        # Pixels about twice the model's point spacing at the model's distance, so that a
        # surface in front hides the ones behind it.
        spacing = float(np.median(cKDTree(model_points).query(model_points, k=2)[0][:, 1]))
        distance = float(np.linalg.norm(scene_points.mean(axis=0) - viewpoint))
        pixel = 2.0 * spacing / max(distance, 1e-6)
    idx = np.arange(len(scene_points))
    if len(idx) > max_scene:
        idx = np.sort(rng.choice(len(idx), size=max_scene, replace=False))
    sp, sd = scene_points[idx], scene_directions[idx]
    # Points of a dominant plane (a table under the object) say little about the pose and
    # would drown the scene term: they count a tenth.
    scene_weight = np.where(ppf.dominant_plane(sp, sd, tolerance * 2.0, axial, rng), 0.1, 1.0)
    scene_weight /= scene_weight.sum()
    if max_model is not None and len(model_points) > max_model:
        pick = rng.choice(len(model_points), size=max_model, replace=False)
        model_points, model_directions = model_points[pick], model_directions[pick]
    model_tree = cKDTree(model_points)
    out = np.empty(len(poses))
    for k, pose in enumerate(poses):
        R, t = pose[:3, :3], pose[:3, 3]
        # Model -> scene.
        moved = model_points @ R.T + t
        dist, j = scene_tree.query(moved, distance_upper_bound=4 * tolerance)
        ok = np.isfinite(dist)
        jj = np.where(ok, j, 0)
        dots = np.einsum("ij,ij->i", model_directions @ R.T, scene_directions[jj])
        agree = (np.abs(dots) if axial else dots) > cos_max
        gap = _surface_gap(moved - scene_points[jj], scene_directions[jj], axial)
        a = np.where(ok & agree, np.exp(-0.5 * (gap / tolerance) ** 2), 0.0)
        if camera is not None and not axial:
            seen = visible_points(
                model_points @ R.T + t,
                model_directions @ R.T,
                camera,
                pixel_size=pixel,
                depth_tolerance=2.0 * spacing,
            )
            a = a[seen] if seen.any() else np.zeros(1)
        # Scene -> model, in the model frame.
        local = (sp - t) @ R
        dist, j = model_tree.query(local, distance_upper_bound=4 * tolerance)
        ok = np.isfinite(dist)
        jj = np.where(ok, j, 0)
        dots = np.einsum("ij,ij->i", sd @ R, model_directions[jj])
        agree = (np.abs(dots) if axial else dots) > cos_max
        gap = _surface_gap(local - model_points[jj], model_directions[jj], axial)
        b = np.where(ok & agree, np.exp(-0.5 * (gap / tolerance) ** 2), 0.0)
        out[k] = float(np.mean(a)) + float(np.sum(b * scene_weight))
    return out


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


def powered_pose_samples(
    scorer: PoseScorer,
    modes: np.ndarray,
    *,
    c: float,
    n_samples: int,
    rng: np.random.Generator,
    window: float = 4.0,
    position_std: float | None = None,
    rotation_std: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted samples of q(z)^c restricted to the neighbourhood of its modes.

    The target is q(z)^c on the union of the windows around ``modes``: z within Mahalanobis
    radius ``window`` of a mode, in units of the nominal width of q^c near a mode. q^c has
    polynomial tails at the paper's c = 5 (a copy slid along its own surface still overlaps
    in part), so without the window its integral is dominated by poor alignments far from
    every mode and a finite sample never settles on it; with the window the estimate
    converges as ``n_samples`` grows (the same quantity for every sample size).

    Two-stage adaptive importance sampling: a pilot of at least 256 draws, spread evenly
    over the modes from isotropic Gaussians 1.5 times the nominal width, tells how much of
    q^c lies at each mode and its weighted mean and covariance there (in the mode's local
    coordinates: the rotation vector of ``m^-1 z`` about the model's centroid and the
    remaining translation). The returned ``n_samples`` draws come from the mixture adapted
    to that (each mode's share of the mass, plus a tenth spread evenly; 1.5 times its
    covariance), weighted by ``q^c / proposal``, zero outside the windows.

    Parameters
    ----------
    scorer : PoseScorer
    modes : ndarray of shape (k, 4, 4)
        Model-to-scene poses, e.g. ``AlignmentResult.poses``.
    c : float
        Exponent of Eq. 7 / 12 (> 0).
    n_samples : int
    rng : numpy.random.Generator
    window : float
        Radius of each mode's window in nominal widths (> 0; default 4).
    position_std : float, metres, optional
        Nominal width of q^c in translation; default sqrt(3 (h_scene^2 + h_model^2) / c).
    rotation_std : float, radians, optional
        Default: min(pi / 4, position_std / RMS radius of the model).

    Returns
    -------
    poses : ndarray of shape (n_samples, 4, 4)
    log_weights : ndarray of shape (n_samples,)
        log of ``q^c / proposal``, with the proposal normalised so that weights compare
        across parts (Eq. 12); ``-inf`` outside the windows or where q = 0.
    """
    modes = np.asarray(modes, dtype=np.float64).reshape(-1, 4, 4)
    if not (c > 0 and math.isfinite(c)):
        msg = f"Expected the exponent c > 0, got {c!r}."
        raise InputError(msg)
    if not (window > 0 and math.isfinite(window)):
        msg = f"Expected the window radius > 0, got {window!r}."
        raise InputError(msg)
    pts = scorer.model.positions_
    centre = pts.mean(0)
    # q is roughly Gaussian at a mode, a translation d costing |d|^2 / 3 of squared normal
    # displacement on average against the combined width h_s^2 + h_p^2; q^c is narrower by
    # sqrt(c).
    h2 = scorer.scene.position_bandwidth**2 + scorer.model.position_bandwidth**2
    ps = position_std or math.sqrt(3.0 * h2 / c)
    rs = rotation_std or min(math.pi / 4, ps / max(_rms_radius(pts), 1e-9))
    nominal = np.array([rs, rs, rs, ps, ps, ps])
    frame = _ModeFrame(modes, centre, nominal, window)
    k = len(modes)
    # Pilot: every mode equally, isotropic, 1.5 nominal widths; log q is cheap next to the
    # search, so the pilot is at least _PILOT draws whatever n_samples is.
    pilot = [(j, np.zeros(6), np.diag(1.5 * nominal), 1.0 / k) for j in range(k)]
    poses, log_w, x, which = frame.draw(scorer, c, pilot, max(n_samples, _PILOT), rng)
    if not np.isfinite(log_w).any():
        return poses[:n_samples], log_w[:n_samples]
    w = np.exp(log_w - log_w.max())
    pooled = _weighted_moments(x, w)
    # Adapted mixture: each mode in proportion to the mass of q^c the pilot found there
    # (with a tenth spread evenly, so no mode is dropped), its Gaussian from the pilot's
    # weighted moments about that mode (pooled over modes where it saw too little),
    # widened 1.5 times plus a quarter nominal width in every direction.
    mass = np.bincount(which, weights=w, minlength=k)
    probs = 0.9 * mass / mass.sum() + 0.1 / k
    components = []
    for j in range(k):
        wj = np.where(which == j, w, 0.0)
        ess = wj.sum() ** 2 / max((wj**2).sum(), 1e-300)
        mean, sigma = _weighted_moments(x, wj) if ess >= 12 else pooled
        cov = 2.25 * sigma + np.diag((0.25 * nominal) ** 2)
        components.append((j, mean, np.linalg.cholesky(cov), float(probs[j])))
    poses, log_w, _, _ = frame.draw(scorer, c, components, n_samples, rng)
    return poses, log_w


_PILOT = 256  # fewest pilot draws of powered_pose_samples


def _weighted_moments(x: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean (6,) and covariance (6, 6) of the rows of ``x``."""
    w = w / w.sum()
    mean = w @ x
    d = x - mean
    sigma = (d * w[:, None]).T @ d
    return mean, 0.5 * (sigma + sigma.T)


class _ModeFrame:
    """Draws z = mode_j @ local(x) from a mixture of Gaussians in the modes' local coordinates.

    A component is ``(j, mean (6,), cholesky factor (6, 6), probability)``; local coordinates
    are (rotation vector, translation) about the model's centroid, so the proposal density
    of a pose is the mixture of each component's Gaussian at the pose's coordinates about
    that component's mode.
    """

    def __init__(self, modes: np.ndarray, centre: np.ndarray, nominal: np.ndarray, window: float):
        self.modes, self.centre, self.nominal, self.window = modes, centre, nominal, window
        self.inverse = _invert(modes)

    def local(self, poses: np.ndarray) -> np.ndarray:
        """Local coordinates (n, k, 6) of every pose about every mode."""
        rel = np.einsum("kij,njl->nkil", self.inverse, poses)
        n, k = rel.shape[:2]
        w = geometry.rotvec_from_matrix(rel[..., :3, :3].reshape(-1, 3, 3)).reshape(n, k, 3)
        rot = rel[..., :3, :3]
        v = rel[..., :3, 3] - (self.centre - np.einsum("nkij,j->nki", rot, self.centre))
        return np.concatenate([w, v], axis=-1)

    def draw(
        self,
        scorer: PoseScorer,
        c: float,
        components: list[tuple[int, np.ndarray, np.ndarray, float]],
        n: int,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Poses, log weights, local coordinates about the drawn mode, and that mode."""
        probs = np.array([comp[3] for comp in components])
        pick = rng.choice(len(components), size=n, p=probs / probs.sum())
        eps = rng.normal(size=(n, 6))
        x = np.empty((n, 6))
        for i, (_, mean, chol, _) in enumerate(components):
            x[pick == i] = mean + eps[pick == i] @ chol.T
        which = np.array([comp[0] for comp in components])[pick]
        poses = self.modes[which] @ _local_transforms(x[:, :3], x[:, 3:], self.centre)
        loc = self.local(poses)  # (n, k, 6)
        log_prop_c = np.empty((n, len(components)))
        for i, (j, mean, chol, p) in enumerate(components):
            sol = np.linalg.solve(chol, (loc[:, j] - mean).T).T
            log_det = 2.0 * np.log(np.diag(chol)).sum()
            log_prop_c[:, i] = (
                math.log(p / probs.sum())
                - 0.5 * np.sum(sol**2, -1)
                - 0.5 * (6 * math.log(2 * math.pi) + log_det)
            )
        top = log_prop_c.max(axis=1)
        log_prop = top + np.log(np.exp(log_prop_c - top[:, None]).sum(axis=1))
        inside = (np.sum((loc / self.nominal) ** 2, -1) <= self.window**2).any(axis=1)
        log_w = np.full(n, -np.inf)
        if inside.any():
            log_w[inside] = c * scorer.log_q(poses[inside]) - log_prop[inside]
        return poses, log_w, x, which


def _invert(t: np.ndarray) -> np.ndarray:
    return geometry.invert_transforms(t)


def _local_transforms(omega: np.ndarray, shift: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Transforms rotating by ``omega`` about ``centre`` then translating by ``shift``."""
    R = geometry.matrix_from_rotvec(omega)
    out = np.tile(np.eye(4), (len(omega), 1, 1))
    out[:, :3, :3] = R
    out[:, :3, 3] = centre - R @ centre + shift
    return out
