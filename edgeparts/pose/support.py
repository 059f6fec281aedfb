"""How much of each cloud the other explains under a pose: ``AlignmentResult.support``.

Explained fractions judge candidate poses of :func:`edgeparts.pose.align` where the kernel
sum of q cannot: each point counts once, and with a viewpoint only what the camera would
see counts (see :func:`_explained`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from edgeparts import ppf
from edgeparts.visibility import visible_points

__all__: list[str] = []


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
