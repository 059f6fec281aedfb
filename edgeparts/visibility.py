"""Which surface points a camera sees: a point z-buffer with back-face culling.

:func:`visible_points` is used by :func:`edgeparts.pose.align` (a viewpoint's explained
points) and by the generated observation scenes of :mod:`edgeparts.datasets.observations`.
Frames follow docs/frames.md (cameras in the OpenCV optical frame: z forward, x right,
y down); lengths are metres and angles radians.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from edgeparts import geometry
from edgeparts.errors import InputError

__all__ = ["DEPTH_TOLERANCE", "PIXEL_SIZE", "visible_points"]

PIXEL_SIZE = 0.003  # radians: the default z-buffer pixel, 1.8 mm at 0.6 m
DEPTH_TOLERANCE = 0.002  # metres: the default constant part of the depth bias
_MAX_SLOPE = math.tan(math.radians(85.0))  # cap of the slope-scaled depth bias
_MAX_FIELD_OF_VIEW = math.tan(math.radians(80.0))  # |x/z| and |y/z| beyond this: off the image


def visible_points(
    positions: ArrayLike,
    normals: ArrayLike,
    cam2world: ArrayLike,
    *,
    pixel_size: float = PIXEL_SIZE,
    depth_tolerance: float = DEPTH_TOLERANCE,
) -> NDArray[np.bool_]:
    """Which surface points a camera sees: facing it and not hidden behind other points.

    A point is visible when all three hold:

    1. it is in the image: in front of the camera (z > 0 in the camera frame) and less than
       80 degrees off the optical axis in x and in y (|x/z|, |y/z| < tan 80 deg);
    2. back-face culling: its outward normal faces the camera, n . (c - p) > 0 for the
       camera centre c;
    3. z-buffer: its depth (camera z) is at most ``bias`` behind the front sample of its
       pixel, the nearest of *all* the in-image points (facing or not: every point is an
       occluder) that fall in the same pixel. Pixels are squares of ``pixel_size`` on the
       normalised image plane (x/z, y/z), i.e. ``pixel_size`` radians wide at the optical
       centre. The bias is slope-scaled, as in shadow mapping:
       ``bias = depth_tolerance + sqrt(2) * depth * pixel_size * tan(theta)``, where theta
       is the smaller of the incidence angles (between the normal and the line of sight) of
       the point and of the front sample, capped at 85 degrees (a back-facing front sample
       counts as 85 degrees). A surface seen at a grazing angle spans that much depth within
       one pixel, so it is not culled by its own samples, while a steep surface behind a
       thin wall (the mug's inner bottom behind its 3 mm wall) stays hidden.

    This handles self-occlusion (a mug's inner wall behind its outer wall, the handle in
    front of the body) and occlusion between objects, provided the sampling is dense. An
    occluder hides what lies behind it only in pixels where it has a sample, so the expected
    number of samples per pixel footprint, ``density * (depth * pixel_size)^2`` (``density``
    in points per m^2 of surface), should be at least about 3 to 5: sample densely (50-100k
    points on the mug, 20-50k on the bracket, seen from 0.6 m with the default pixel),
    compute visibility, then subsample the visible points. Compared with exact ray casting
    on the mug from random cameras at 0.6 m, about 0.5% of the points are wrongly seen
    through holes with 50k points (0.1% with 100k, 5% with 20k), and 1.5-2.5% of the truly
    visible points are wrongly hidden: those within about one pixel footprint of an
    occluding silhouette or an edge, and those seen at more than 85 degrees incidence.

    Parameters
    ----------
    positions : array_like of shape (n, 3), metres, world frame
    normals : array_like of shape (n, 3)
        Outward unit normals, world frame.
    cam2world : array_like of shape (4, 4)
        Camera pose, OpenCV optical frame (z forward, x right, y down).
    pixel_size : float, radians
        Angular size of a z-buffer pixel, > 0 (default 0.003: 1.8 mm at 0.6 m).
    depth_tolerance : float, metres
        The constant part of the depth bias, >= 0 (default 2 mm): keep it below the gap
        between surfaces that should occlude each other.

    Returns
    -------
    ndarray of shape (n,), bool

    Raises
    ------
    InputError
        On bad shapes, non-finite values, non-unit normals, a non-rigid ``cam2world`` or
        bad ``pixel_size`` / ``depth_tolerance``.
    """
    p = geometry.check_positions(positions, name="positions")
    nrm = geometry.check_directions(normals, name="normals")
    if len(nrm) != len(p):
        msg = f"Expected as many normals as positions, got {len(nrm)} and {len(p)}."
        raise InputError(msg)
    cam2world = geometry.check_transform(cam2world, "cam2world")
    pixel = geometry.check_scalar("pixel_size", pixel_size, "radians")
    tolerance = geometry.check_scalar("depth_tolerance", depth_tolerance, "metres", allow_zero=True)

    rotation, centre = cam2world[:3, :3], cam2world[:3, 3]
    pc = (p - centre) @ rotation  # world -> camera: R^T (p - c), row-wise
    nc = nrm @ rotation
    z = pc[:, 2]
    in_front = z > 1e-9
    safe_z = np.where(in_front, z, 1.0)
    u, v = pc[:, 0] / safe_z, pc[:, 1] / safe_z
    in_image = in_front & (np.abs(u) < _MAX_FIELD_OF_VIEW) & (np.abs(v) < _MAX_FIELD_OF_VIEW)
    facing = np.einsum("ij,ij->i", nc, pc) < 0.0

    visible = np.zeros(len(p), dtype=bool)
    idx = np.flatnonzero(in_image)
    if idx.size == 0:
        return visible
    half = math.ceil(_MAX_FIELD_OF_VIEW / pixel) + 1
    col = np.floor(u[idx] / pixel).astype(np.int64) + half
    row = np.floor(v[idx] / pixel).astype(np.int64) + half
    _, which = np.unique(row * (2 * half + 1) + col, return_inverse=True)
    depth = z[idx]
    # The front sample of each pixel: sort by (pixel, depth), take each run's first.
    order = np.lexsort((depth, which))
    starts = order[np.r_[0, np.flatnonzero(np.diff(which[order])) + 1]]
    front = np.empty(int(which.max()) + 1, dtype=np.int64)
    front[which[starts]] = starts
    front_of = front[which]
    # Slope-scaled depth bias: inside one pixel a surface seen at incidence theta spans up
    # to sqrt(2) * depth * pixel_size * tan(theta) of depth. The smaller of the two slopes
    # (the point's and its pixel's front sample's) is used, so that a steep surface behind
    # a thin wall stays hidden; back-facing samples count as the steepest.
    distance = np.linalg.norm(pc[idx], axis=1)
    cos_incidence = np.clip(-np.einsum("ij,ij->i", nc[idx], pc[idx]) / distance, 1e-12, 1.0)
    slope = np.minimum(np.sqrt(1.0 - cos_incidence**2) / cos_incidence, _MAX_SLOPE)
    slope = np.minimum(slope, slope[front_of])
    bias = tolerance + math.sqrt(2.0) * pixel * depth * slope
    visible[idx] = facing[idx] & (depth <= depth[front_of] + bias)
    return visible
