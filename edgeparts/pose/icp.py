"""Robust iterative closest points, the refinement step of :func:`edgeparts.pose.align`."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from edgeparts import geometry

__all__ = ["refine_icp"]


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
