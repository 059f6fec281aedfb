"""Point-pair features: pose hypotheses for a model in a scene (after Drost et al., 2010).

A pair of oriented points (p1, n1), (p2, n2) has the rigid-invariant feature
``(|d|, angle(n1, d), angle(n2, d), angle(n1, n2))`` with ``d = p2 - p1``; for axial
directions (edges) each angle is folded to [0, pi/2]. Model pairs are hashed by their
quantised feature. A scene pair with the same feature, matched to a model pair, fixes the
model-to-scene pose up to nothing: move p1 to the origin, turn n1 onto the x axis, and the
remaining rotation about x is the difference of the two pairs' angles about that axis. For
each scene reference point, matches vote for (model point, direction sign, angle); the
winners of each vote are the hypotheses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["ModelFeatures", "dominant_plane", "rotations_to_x", "voxel_sample"]

_MAX_SCENE_POINTS = 2500
_MAX_MODEL_POINTS = 500
_VOTE_CHUNK_BINS = 4_000_000
# Flat and cylindrical regions give many model pairs one feature; keeping at most this many
# pairs per feature bounds the votes, which they would otherwise swamp (and cost).
_MAX_PAIRS_PER_KEY = 24
# Scene partners paired with each reference point.
_MAX_PARTNERS = 160


def voxel_sample(
    points: np.ndarray,
    directions: np.ndarray,
    step: float,
    *,
    axial: bool,
    rng: np.random.Generator,
) -> np.ndarray:
    """Indices of one random point per (voxel of side ``step``, direction class).

    The direction class (dominant axis, and its sign unless axial) keeps both sides of a
    thin wall, whose normals are opposite, in the same voxel.

    Returns
    -------
    ndarray of shape (k,), int
    """
    perm = rng.permutation(len(points))
    cells = np.floor(points[perm] / step).astype(np.int64)
    d = directions[perm]
    axis = np.argmax(np.abs(d), axis=1)
    cls = axis if axial else 2 * axis + (d[np.arange(len(d)), axis] > 0)
    keys = np.column_stack([cells, cls])
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(perm[first])


def dominant_plane(
    points: np.ndarray,
    directions: np.ndarray,
    step: float,
    axial: bool,
    rng: np.random.Generator,
    *,
    trials: int = 60,
    min_share: float = 0.4,
) -> np.ndarray:
    """Mask of the points on the scene's dominant plane, if it holds >= ``min_share``.

    RANSAC over planes through a point with its own normal (directed normals only; edges
    have no normals, so the mask is empty for axial data). Inliers lie within ``step / 2``
    of the plane with normals within 15 degrees of its normal.
    """
    none = np.zeros(len(points), dtype=bool)
    if axial or len(points) < 10:
        return none
    best, best_count = none, 0
    cos_tol = math.cos(math.radians(15.0))
    for i in rng.integers(0, len(points), size=trials):
        n = directions[i]
        inliers = (np.abs((points - points[i]) @ n) < step / 2) & (directions @ n > cos_tol)
        count = int(inliers.sum())
        if count > best_count:
            best, best_count = inliers, count
    return best if best_count >= min_share * len(points) else none


def rotations_to_x(n: np.ndarray) -> np.ndarray:
    """Rotation matrices (k, 3, 3) turning each unit vector of ``n`` (k, 3) onto +x."""
    x = np.array([1.0, 0.0, 0.0])
    v = np.cross(n, x)
    c = n @ x
    vx = np.zeros((len(n), 3, 3))
    vx[:, 0, 1], vx[:, 0, 2] = -v[:, 2], v[:, 1]
    vx[:, 1, 0], vx[:, 1, 2] = v[:, 2], -v[:, 0]
    vx[:, 2, 0], vx[:, 2, 1] = -v[:, 1], v[:, 0]
    scale = 1.0 / np.maximum(1.0 + c, 1e-12)
    R = np.eye(3) + vx + np.einsum("kij,kjl->kil", vx, vx) * scale[:, None, None]
    flip = c < -1.0 + 1e-9
    R[flip] = np.diag([-1.0, -1.0, 1.0])
    return R


def _angles(a: np.ndarray, b: np.ndarray, axial: bool) -> np.ndarray:
    cos = np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)
    return np.arccos(np.abs(cos) if axial else cos)


@dataclass(frozen=True, eq=False)
class ModelFeatures:
    """Hashed point-pair features of a model, ready to vote for poses in scenes.

    Attributes
    ----------
    points, directions : ndarray of shape (m, 3)
        The voxel-sampled model points (metres) and unit directions.
    step : float, metres
        Distance quantum and voxel size.
    angle_step : float, radians
    axial : bool
    keys : ndarray of shape (p,), int64
        Sorted quantised features of all model pairs.
    first, phi : ndarray of shape (p,) and (p, s)
        Reference point of each pair and its angle about x (one column per sign of the
        reference direction: 2 if axial, else 1).
    frames : ndarray of shape (m, s, 4, 4)
        Transforms moving each model point to the origin with its (signed) direction on x.
    diameter : float, metres
        Largest pair distance.
    vote_weights : ndarray of shape (p,)
        Weight of each pair's vote, 1 / sqrt(pairs sharing its feature): rare features
        (a handle) outvote common ones (a body of revolution).
    """

    points: np.ndarray
    directions: np.ndarray
    step: float
    angle_step: float
    axial: bool
    keys: np.ndarray
    first: np.ndarray
    phi: np.ndarray
    frames: np.ndarray
    diameter: float
    vote_weights: np.ndarray | None = None

    @property
    def n_angle_bins(self) -> int:
        """Bins of each feature angle."""
        return math.ceil((math.pi / 2 if self.axial else math.pi) / self.angle_step) + 1

    @classmethod
    def build(
        cls,
        points: np.ndarray,
        directions: np.ndarray,
        *,
        step: float,
        angle_step: float,
        axial: bool,
        rng: np.random.Generator,
    ) -> ModelFeatures:
        """Sample the model on a voxel grid and hash all its point pairs."""
        idx = voxel_sample(points, directions, step, axial=axial, rng=rng)
        while len(idx) > _MAX_MODEL_POINTS:
            step *= math.sqrt(len(idx) / _MAX_MODEL_POINTS)
            idx = voxel_sample(points, directions, step, axial=axial, rng=rng)
        p, d = points[idx], directions[idx]
        m = len(p)
        i, j = np.nonzero(~np.eye(m, dtype=bool))
        signs = (1.0, -1.0) if axial else (1.0,)
        frames = np.zeros((m, len(signs), 4, 4))
        for s, sign in enumerate(signs):
            R = rotations_to_x(sign * d)
            frames[:, s, :3, :3] = R
            frames[:, s, :3, 3] = -np.einsum("kij,kj->ki", R, p)
            frames[:, s, 3, 3] = 1.0
        diameter = float(np.max(np.linalg.norm(p[i] - p[j], axis=1))) if m > 1 else 0.0
        self = cls(
            points=p,
            directions=d,
            step=float(step),
            angle_step=float(angle_step),
            axial=axial,
            keys=np.zeros(0, dtype=np.int64),
            first=np.zeros(0, dtype=np.int64),
            phi=np.zeros((0, len(signs))),
            frames=frames,
            diameter=diameter,
        )
        keys, phi, ok = self._features(p[i], d[i], p[j], d[j], frames[:, :, 1:3, :3], i)
        keys, phi, i = keys[ok], phi[ok], i[ok]
        # Random order within each key, then keep the first _MAX_PAIRS_PER_KEY of each key.
        order = np.lexsort((rng.random(len(keys)), keys))
        keys, phi, i = keys[order], phi[order], i[order]
        start = np.searchsorted(keys, keys, side="left")
        rank = np.arange(len(keys)) - start
        sel = rank < _MAX_PAIRS_PER_KEY
        # Rare features say more about the pose than common ones (a mug's handle against its
        # body): each kept pair votes 1 / (pairs sharing its feature)^(1/2).
        frequency = np.searchsorted(keys, keys, side="right") - start
        object.__setattr__(self, "keys", keys[sel])
        object.__setattr__(self, "first", i[sel])
        object.__setattr__(self, "phi", phi[sel])
        object.__setattr__(self, "vote_weights", 1.0 / np.sqrt(frequency[sel]))
        return self

    def _features(self, p1, n1, p2, n2, basis, ref):
        """Quantised features, angles about x, and a validity mask of pairs.

        ``basis[ref[k], s]`` holds the y and z axes (2, 3) of pair k's reference frame for
        direction sign s.
        """
        d = p2 - p1
        dist = np.linalg.norm(d, axis=1)
        ok = dist >= self.step
        du = d / np.maximum(dist, 1e-12)[:, None]
        nb = self.n_angle_bins
        a1 = np.floor(_angles(n1, du, self.axial) / self.angle_step).astype(np.int64)
        a2 = np.floor(_angles(n2, du, self.axial) / self.angle_step).astype(np.int64)
        a3 = np.floor(_angles(n1, n2, self.axial) / self.angle_step).astype(np.int64)
        db = np.floor(dist / self.step).astype(np.int64)
        keys = ((db * nb + a1) * nb + a2) * nb + a3
        # Angle of p2 about x once p1 is at the origin with n1 along x.
        phi = np.empty((len(d), basis.shape[1]))
        for s in range(basis.shape[1]):
            y = np.einsum("kj,kj->k", basis[ref, s, 0], d)
            z = np.einsum("kj,kj->k", basis[ref, s, 1], d)
            phi[:, s] = np.arctan2(z, y)
        return keys, phi, ok

    def vote(
        self,
        scene_points: np.ndarray,
        scene_directions: np.ndarray,
        *,
        n_references: int,
        keep: int,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pose hypotheses of the model in a scene.

        Parameters
        ----------
        scene_points, scene_directions : ndarray of shape (n, 3)
        n_references : int
            Scene reference points that vote (drawn at random).
        keep : int
            Hypotheses kept per reference point.
        rng : numpy.random.Generator

        Returns
        -------
        poses : ndarray of shape (h, 4, 4)
            Model-to-scene transforms.
        votes : ndarray of shape (h,)
            Votes each received.
        """
        step = self.step
        idx = voxel_sample(scene_points, scene_directions, step, axial=self.axial, rng=rng)
        while len(idx) > _MAX_SCENE_POINTS:
            step *= math.sqrt(len(idx) / _MAX_SCENE_POINTS)
            idx = voxel_sample(scene_points, scene_directions, step, axial=self.axial, rng=rng)
        sp, sd = scene_points[idx], scene_directions[idx]
        n_ref = min(n_references, len(sp))
        if len(self.keys) == 0 or n_ref == 0:
            return np.zeros((0, 4, 4)), np.zeros(0)
        # Reference points come mostly from off the scene's dominant plane (a table under
        # the object): it holds no information about the pose and can swamp the votes.
        on_plane = dominant_plane(sp, sd, step, self.axial, rng)
        p_ref = np.where(on_plane, 0.1, 1.0)
        refs = np.sort(rng.choice(len(sp), size=n_ref, replace=False, p=p_ref / p_ref.sum()))
        R_ref = rotations_to_x(sd[refs])
        ref_frames = np.zeros((n_ref, 1, 4, 4))
        ref_frames[:, 0, :3, :3] = R_ref
        ref_frames[:, 0, :3, 3] = -np.einsum("kij,kj->ki", R_ref, sp[refs])
        ref_frames[:, 0, 3, 3] = 1.0
        tree = cKDTree(sp)
        neighbours = tree.query_ball_point(sp[refs], r=self.diameter + step)
        neighbours = [
            nb if len(nb) <= _MAX_PARTNERS else rng.choice(nb, _MAX_PARTNERS, replace=False)
            for nb in neighbours
        ]
        n_alpha = round(2 * math.pi / self.angle_step)
        n_sign = self.phi.shape[1]
        m = len(self.points)
        per_ref = m * n_sign * n_alpha
        chunk = max(1, _VOTE_CHUNK_BINS // per_ref)
        poses, counts = [], []
        for c0 in range(0, n_ref, chunk):
            rows = np.arange(c0, min(c0 + chunk, n_ref))
            r_idx = np.concatenate([np.full(len(neighbours[r]), r) for r in rows])
            o_idx = np.concatenate([np.asarray(neighbours[r], dtype=np.int64) for r in rows])
            if len(o_idx) == 0:
                continue
            p1 = sp[refs[r_idx]]
            keys, phi_s, ok = self._features(
                p1, sd[refs[r_idx]], sp[o_idx], sd[o_idx], ref_frames[:, :, 1:3, :3], r_idx
            )
            keys, phi_s, r_idx = keys[ok], phi_s[ok, 0], r_idx[ok]
            lo = np.searchsorted(self.keys, keys, side="left")
            hi = np.searchsorted(self.keys, keys, side="right")
            n_match = hi - lo
            total = int(n_match.sum())
            if total == 0:
                continue
            which = np.repeat(np.arange(len(keys)), n_match)
            offsets = np.arange(total) - np.repeat(np.cumsum(n_match) - n_match, n_match)
            pair = lo[which] + offsets
            local_ref = r_idx[which] - c0
            first = self.first[pair]
            acc = np.zeros(len(rows) * per_ref)
            weights = self.vote_weights[pair] if self.vote_weights is not None else None
            for s in range(n_sign):
                alpha = np.mod(phi_s[which] - self.phi[pair, s], 2 * math.pi)
                a_bin = np.minimum((alpha / (2 * math.pi) * n_alpha).astype(np.int64), n_alpha - 1)
                key = ((local_ref * m + first) * n_sign + s) * n_alpha + a_bin
                acc += np.bincount(key, weights=weights, minlength=len(acc))
            acc = acc.reshape(len(rows), per_ref)
            k = min(keep, per_ref)
            top = np.argpartition(-acc, k - 1, axis=1)[:, :k]
            for li, r in enumerate(rows):
                for cell in top[li]:
                    n_votes = acc[li, cell]
                    if n_votes <= 0:
                        continue
                    a_bin = cell % n_alpha
                    s = (cell // n_alpha) % n_sign
                    mi = cell // (n_alpha * n_sign)
                    alpha = (a_bin + 0.5) * 2 * math.pi / n_alpha
                    rx = np.eye(4)
                    ca, sa = math.cos(alpha), math.sin(alpha)
                    rx[1, 1], rx[1, 2], rx[2, 1], rx[2, 2] = ca, -sa, sa, ca
                    scene_frame = ref_frames[r, 0]
                    inv = np.eye(4)
                    inv[:3, :3] = scene_frame[:3, :3].T
                    inv[:3, 3] = -scene_frame[:3, :3].T @ scene_frame[:3, 3]
                    poses.append(inv @ rx @ self.frames[mi, s])
                    counts.append(n_votes)
        if not poses:
            return np.zeros((0, 4, 4)), np.zeros(0)
        return np.array(poses), np.array(counts, dtype=np.float64)
