"""Stereo edge primitives: matched 2D segments triangulated into 3D oriented points.

The paper's real-robot object models (Sec. V-B) are edge densities built from "the 3D
position and orientation of short edge segments" that a stereo system extracts (ref. [30]).
This module is that system, for a calibrated, rectified (or rectifiable) stereo rig
(:class:`edgeparts.camera.StereoRig`):

1. :meth:`StereoRig.rectify <edgeparts.camera.StereoRig.rectify>` the raw pair (images
   that are rectified already pass through) and :func:`~edgeparts.edges2d.detect_segments`
   in both images, the invalid border of the rectification masked out;
2. :func:`match_segments`: for each left segment, the right segments whose line crosses
   its centre row within their extent, with a disparity in the depth range, the same
   polarity, a similar orientation, side colours and contrast; the best candidate must be
   clearly better than any candidate at another disparity (uniqueness), and matching the
   right segment back must land on the same left edge (left-right consistency). Segments
   within ``min_epipolar_angle`` (20 deg) of the rows are not matched: their disparity is
   ill-defined, and the depth part of their direction error grows as Z / (B sin psi);
3. the disparity is the horizontal distance between the left segment's centre and the
   right segment's *line* (its parabola, if curved) on the same row, sub-pixel on both
   sides; the position is triangulated, and the 3D direction is the intersection of the
   two planes through each camera centre and its image line (the cross product of their
   normals), with the right tangent taken at that same row;
4. per primitive: a position uncertainty ``sigma`` (the localisation uncertainty of both
   lines, propagated as ``sigma_Z = Z^2 / (fx B) sigma_d`` along the viewing ray), a
   direction uncertainty, a confidence in (0, 1] and an ``occluding`` flag (a side whose
   surroundings disagree between the views, or a depth discontinuity to the neighbouring
   primitives; see :class:`StereoSettings`).

Positions and directions of :class:`StereoEdges` are in the LEFT CAMERA OPTICAL FRAME
(x right, y down, z forward; the raw, unrectified left camera), metres; directions are unit
and axial (d and -d are the same edge), signed to agree with the left image segment.
:func:`edge_density` turns primitives into an axial :class:`~edgeparts.density.
OrientedPointDensity`, :func:`fuse_views` merges the primitives of several views, and
:func:`write_edges_ply` / :func:`draw_matches` export them. See ``docs/edges.md``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import cv2
import numba
import numpy as np
from scipy.spatial import cKDTree

from edgeparts.camera import StereoRig
from edgeparts.density import OrientedPointDensity
from edgeparts.edges2d import EdgeSegments2D, EdgeSettings, detect_segments, side_points
from edgeparts.errors import InputError
from edgeparts.geometry import check_scalar, check_transforms
from edgeparts.io.ply import export_ply
from edgeparts.kernels import KernelFamily, Symmetry

__all__ = [
    "EdgeSegments2D",
    "EdgeSettings",
    "FusedEdges",
    "StereoEdges",
    "StereoMatches",
    "StereoSettings",
    "detect_segments",
    "draw_matches",
    "edge_density",
    "fuse_views",
    "match_segments",
    "stereo_edges",
    "write_edges_ply",
]


def _readonly(a: Any, dtype: Any = np.float64) -> np.ndarray:
    out = np.array(a, dtype=dtype, copy=True)
    out.flags.writeable = False
    return out


def _check_number(name: str, value: object, lo: float, hi: float, unit: str) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    x = float(value) if ok else math.nan  # type: ignore[arg-type]
    if not (math.isfinite(x) and lo < x < hi):
        msg = f"Expected {name} in ({lo:g}, {hi:g}) {unit}, got {value!r}."
        raise InputError(msg)
    return x


@dataclass(frozen=True)
class StereoSettings:
    """Parameters of :func:`stereo_edges` (SI units; pixels and 0-255 grey levels).

    Parameters
    ----------
    edges : EdgeSettings
        The 2D detector's settings, used for both images.
    min_depth, max_depth : float, default 0.2, 3.0
        Depth range searched, metres (converted to a disparity range ``fx B / Z``).
    min_epipolar_angle : float, default 20 deg
        Segments closer than this to the rows (radians) are not matched.
    max_angle_difference : float, default 20 deg
        Largest 2D orientation difference between matched segments, radians.
    max_colour_difference : float, default 40
        Largest difference of the side colours (mean absolute over channels) on the side
        that agrees better, grey levels; the other side may differ by twice that.
    max_contrast_ratio : float, default 2.5
        Largest ratio of the two segments' contrasts.
    row_tolerance : float, default 1.0
        How far (px) beyond a segment's end its line may be used.
    uniqueness : float, default 0.7
        The best candidate's cost must be below ``uniqueness`` times that of the best
        candidate at a disparity more than ``consistency`` px away.
    consistency : float, default 1.0
        Pixels: the left-right check accepts a match if matching the right segment back
        lands on a left segment whose line passes within this of the first one's.
    localisation_sigma : float, default 0.03
        Floor of the sub-pixel localisation uncertainty of one edge point, px.
    occlusion_colour : float, default 12
        Grey levels: a match whose surroundings on one side (a band up to
        ``occlusion_band`` px wide) differ by more than this between the views, at the
        match's disparity +-2 px, while the other side agrees within half of it, is flagged
        ``occluding``: the background behind an occluding contour is seen at another
        disparity (see ``docs/edges.md``).
    occlusion_band : float, default 8
        Pixels.
    depth_jump : float, default 0.01
        Metres; a match is also flagged ``occluding`` if, on one side of it, every other
        match within ``occlusion_radius`` px (and at least 2 px off its line) is farther
        by more than this, and at least one is: a depth discontinuity.
    occlusion_radius : float, default 12
        Pixels.
    occluding_weight : float, default 0.25
        Factor applied to the confidence of occluding primitives, in (0, 1].
    """

    edges: EdgeSettings = field(default_factory=EdgeSettings)
    min_depth: float = 0.2
    max_depth: float = 3.0
    min_epipolar_angle: float = math.radians(20.0)
    max_angle_difference: float = math.radians(20.0)
    max_colour_difference: float = 40.0
    max_contrast_ratio: float = 2.5
    row_tolerance: float = 1.0
    uniqueness: float = 0.7
    consistency: float = 1.0
    localisation_sigma: float = 0.03
    occlusion_colour: float = 12.0
    occlusion_band: float = 8.0
    depth_jump: float = 0.01
    occlusion_radius: float = 12.0
    occluding_weight: float = 0.25

    def __post_init__(self) -> None:
        if not isinstance(self.edges, EdgeSettings):
            msg = f"Expected edges to be an EdgeSettings, got {type(self.edges).__name__}."
            raise InputError(msg)
        lo = check_scalar("min_depth", self.min_depth, "metres")
        hi = check_scalar("max_depth", self.max_depth, "metres")
        if not hi > lo:
            msg = f"Expected max_depth > min_depth, got {hi:g} <= {lo:g} metres."
            raise InputError(msg)
        half_pi = math.pi / 2
        _check_number("min_epipolar_angle", self.min_epipolar_angle, 0.0, half_pi, "radians")
        _check_number("max_angle_difference", self.max_angle_difference, 0.0, half_pi, "radians")
        _check_number("uniqueness", self.uniqueness, 0.0, 1.0 + 1e-12, "")
        _check_number("max_contrast_ratio", self.max_contrast_ratio, 1.0, math.inf, "")
        _check_number("occluding_weight", self.occluding_weight, 0.0, 1.0 + 1e-12, "")
        for name in (
            "max_colour_difference",
            "row_tolerance",
            "consistency",
            "localisation_sigma",
            "occlusion_colour",
            "occlusion_band",
            "depth_jump",
            "occlusion_radius",
        ):
            check_scalar(name, getattr(self, name), "pixels or grey levels")


# ------------------------------------------------------------------------------- matching


@dataclass(frozen=True, eq=False)
class StereoMatches:
    """Matched segment pairs of a rectified image pair (:func:`match_segments`).

    Attributes
    ----------
    left_index, right_index : ndarray of shape (n,), int
        Rows of the left and right :class:`EdgeSegments2D`.
    disparity : ndarray of shape (n,), pixels
        ``x_left - x_right`` at the left segment's centre row (right line intersected).
    cost : ndarray of shape (n,)
        Matching cost (angle, colour and contrast terms, each 1 at its limit).
    colour_difference : ndarray of shape (n, 2)
        Per side, mean absolute colour difference between the views, grey levels.
    right_direction : ndarray of shape (n, 2)
        Unit tangent of the right curve at the left segment's centre row.
    """

    left_index: np.ndarray
    right_index: np.ndarray
    disparity: np.ndarray
    cost: np.ndarray
    colour_difference: np.ndarray
    right_direction: np.ndarray

    def __post_init__(self) -> None:
        for name in ("left_index", "right_index"):
            object.__setattr__(self, name, _readonly(getattr(self, name), np.int64))
        for name in ("disparity", "cost", "colour_difference", "right_direction"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))

    def __len__(self) -> int:
        return len(self.left_index)


def _x_at_row(seg: EdgeSegments2D, idx: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """x of the lines of segments ``idx`` at image rows ``rows`` (segments not horizontal)."""
    c = seg.positions[idx]
    u = seg.directions[idx]
    slope = u[:, 0] / np.maximum(u[:, 1], 1e-12)  # canonical: u_y >= 0
    return c[:, 0] + (rows - c[:, 1]) * slope


def _curve_at_row(
    seg: EdgeSegments2D, idx: np.ndarray, rows: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """x at ``rows`` and the unit tangent there of segments ``idx``, with their curvature
    (the parabola ``c + t d + k t^2 / 2 n``; ``t`` is kept within the segment + 2 px)."""
    c = seg.positions[idx]
    u = seg.directions[idx]
    k = seg.curvature[idx]
    n = np.stack([u[:, 1], -u[:, 0]], axis=1)
    uy = np.maximum(u[:, 1], 1e-12)
    reach = 0.5 * seg.length[idx] + 2.0
    t = (rows - c[:, 1]) / uy
    for _ in range(2):
        t = np.clip((rows - c[:, 1] - 0.5 * k * t * t * n[:, 1]) / uy, -reach, reach)
    x = c[:, 0] + t * u[:, 0] + 0.5 * k * t * t * n[:, 0]
    tangent = u + (k * t)[:, None] * n
    return x, tangent / np.linalg.norm(tangent, axis=1, keepdims=True)


def _candidates(
    query: EdgeSegments2D,
    q_ok: np.ndarray,
    target: EdgeSegments2D,
    t_ok: np.ndarray,
    height: int,
    tolerance: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (q, t): target segments whose extent (+ tolerance) covers the query's row."""
    ti = np.flatnonzero(t_ok)
    qi = np.flatnonzero(q_ok)
    if len(ti) == 0 or len(qi) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    half = 0.5 * target.length[ti] * target.directions[ti, 1] + tolerance
    cy = target.positions[ti, 1]
    r0 = np.clip(np.floor(cy - half), 0, height - 1).astype(np.int64)
    r1 = np.clip(np.ceil(cy + half), 0, height - 1).astype(np.int64)
    counts = r1 - r0 + 1
    total = int(counts.sum())
    seg = np.repeat(ti, counts)
    rows = np.repeat(r0, counts) + (
        np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    )
    order = np.argsort(rows, kind="stable")
    seg = seg[order]
    starts = np.searchsorted(rows[order], np.arange(height + 1))
    qrow = np.clip(np.rint(query.positions[qi, 1]).astype(np.int64), 0, height - 1)
    a, b = starts[qrow], starts[qrow + 1]
    n = b - a
    pairs_q = np.repeat(qi, n)
    offsets = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    pairs_t = seg[np.repeat(a, n) + offsets]
    # exact coverage test
    dy = np.abs(query.positions[pairs_q, 1] - target.positions[pairs_t, 1])
    reach = 0.5 * target.length[pairs_t] * target.directions[pairs_t, 1] + tolerance
    keep = dy <= reach
    return pairs_q[keep], pairs_t[keep]


def _pair_cost(
    left: EdgeSegments2D,
    right: EdgeSegments2D,
    i: np.ndarray,
    j: np.ndarray,
    disparity: np.ndarray,
    d_range: tuple[float, float],
    s: StereoSettings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(valid, cost, side colour differences (n, 2)) of candidate pairs."""
    ul, ur = left.directions[i], right.directions[j]
    sin_diff = np.abs(ul[:, 0] * ur[:, 1] - ul[:, 1] * ur[:, 0])
    colour = np.abs(left.colours[i] - right.colours[j]).mean(axis=2)  # (n, 2)
    near = colour.min(axis=1)
    far = colour.max(axis=1)
    ratio = np.abs(np.log(np.maximum(left.contrast[i], 1e-9) / np.maximum(right.contrast[j], 1e-9)))
    sin_max = math.sin(s.max_angle_difference)
    log_ratio = math.log(s.max_contrast_ratio)
    valid = (
        (left.polarity[i] == right.polarity[j])
        & (disparity >= d_range[0])
        & (disparity <= d_range[1])
        & (sin_diff <= sin_max)
        & (np.einsum("ij,ij->i", ul, ur) > 0)
        & (near <= s.max_colour_difference)
        & (far <= 2.0 * s.max_colour_difference)
        & (ratio <= log_ratio)
    )
    cost = (
        sin_diff / sin_max
        + (near + 0.25 * far) / (1.25 * s.max_colour_difference)
        + ratio / log_ratio
    )
    return valid, cost, colour


def _best(group: np.ndarray, cost: np.ndarray, size: int) -> np.ndarray:
    """Index (into the pair arrays) of the lowest-cost pair of each group, -1 if none."""
    best = np.full(size, -1, np.int64)
    if len(group) == 0:
        return best
    order = np.lexsort((cost, group))
    first = np.r_[True, group[order][1:] != group[order][:-1]]
    best[group[order][first]] = order[first]
    return best


def match_segments(
    left: EdgeSegments2D,
    right: EdgeSegments2D,
    disparity_range: tuple[float, float],
    settings: StereoSettings | None = None,
) -> StereoMatches:
    """Match segments of a rectified pair along the rows (see the module docstring).

    Parameters
    ----------
    left, right : EdgeSegments2D
        Segments of the rectified left and right images (same size).
    disparity_range : (float, float), pixels
        Smallest and largest disparity ``x_left - x_right`` searched, > 0.
    settings : StereoSettings, optional

    Returns
    -------
    StereoMatches
        One match per accepted left segment, in left-segment order.
    """
    s = StereoSettings() if settings is None else settings
    d_lo, d_hi = (float(v) for v in disparity_range)
    if not (math.isfinite(d_lo) and math.isfinite(d_hi) and 0 < d_lo < d_hi):
        msg = f"Expected a disparity range 0 < low < high (pixels), got {disparity_range!r}."
        raise InputError(msg)
    if left.image_size != right.image_size:
        sizes = f"{left.image_size} and {right.image_size}"
        msg = f"Expected segments of images of one size, got {sizes}."
        raise InputError(msg)
    height = max(int(left.image_size[1]), 1)
    sin_min = math.sin(s.min_epipolar_angle)
    l_ok = left.directions[:, 1] >= sin_min
    r_ok = right.directions[:, 1] >= sin_min
    # forward: left centre rows against right lines
    fi, fj = _candidates(left, l_ok, right, r_ok, height, s.row_tolerance)
    fd = left.positions[fi, 0] - _x_at_row(right, fj, left.positions[fi, 1])
    valid, cost, colour = _pair_cost(left, right, fi, fj, fd, (d_lo, d_hi), s)
    fi, fj, fd, cost, colour = fi[valid], fj[valid], fd[valid], cost[valid], colour[valid]
    best = _best(fi, cost, len(left))
    has = best >= 0
    # uniqueness against candidates at another disparity
    b_d = np.where(has, fd[np.maximum(best, 0)], np.nan)
    other = np.abs(fd - b_d[fi]) > s.consistency
    second = np.full(len(left), np.inf)
    np.minimum.at(second, fi[other], cost[other])
    b_cost = np.where(has, cost[np.maximum(best, 0)], np.inf)
    unique = has & (b_cost < s.uniqueness * second)
    # backward: right centre rows against left lines
    bj, bi = _candidates(right, r_ok, left, l_ok, height, s.row_tolerance)
    bd = _x_at_row(left, bi, right.positions[bj, 1]) - right.positions[bj, 0]
    valid_b, cost_b, _ = _pair_cost(left, right, bi, bj, bd, (d_lo, d_hi), s)
    bi, bj, cost_b = bi[valid_b], bj[valid_b], cost_b[valid_b]
    back = _best(bj, cost_b, len(right))
    rows = np.flatnonzero(unique)
    pick = best[rows]
    j = fj[pick]
    k = back[j]
    back_ok = k >= 0
    i_back = np.where(back_ok, bi[np.maximum(k, 0)], -1)
    # consistent if the back match is the same segment or lies on the same line
    y_j = right.positions[j, 1]
    x_a = _x_at_row(left, rows, y_j)
    x_b = _x_at_row(left, np.maximum(i_back, 0), y_j)
    same_line = np.abs(x_a - x_b) <= s.consistency
    ok = back_ok & ((i_back == rows) | same_line)
    rows, pick = rows[ok], pick[ok]
    j = fj[pick]
    y = left.positions[rows, 1]
    x_r, u_r = _curve_at_row(right, j, y)
    disparity = left.positions[rows, 0] - x_r
    return StereoMatches(rows, j, disparity, cost[pick], colour[pick], u_r)


# ------------------------------------------------------------------------------- 3D


@dataclass(frozen=True, eq=False)
class StereoEdges:
    """3D edge primitives of one stereo pair (:func:`stereo_edges`); read-only arrays.

    Attributes
    ----------
    positions : ndarray of shape (n, 3), metres
        In the left camera's optical frame.
    directions : ndarray of shape (n, 3), unit
        In the left camera's optical frame; axial, signed to agree with the left segment.
    sigma : ndarray of shape (n,), metres
        Standard deviation of the position along the viewing ray (from the disparity).
    direction_sigma : ndarray of shape (n,), radians
        Approximate standard deviation of the direction.
    confidence : ndarray of shape (n,), in (0, 1]
        ``exp(-cost)`` of the match, times ``occluding_weight`` if occluding.
    occluding : ndarray of shape (n,), bool
        Flagged as lying on an occluding contour (see :class:`StereoSettings`).
    disparity : ndarray of shape (n,), pixels
    pixels : ndarray of shape (n, 2), pixels
        Left segment centres in the rectified left image.
    raw_pixels : ndarray of shape (n, 2), pixels
        The same points in the raw (distorted) left image.
    left_index, right_index : ndarray of shape (n,), int
        Rows of ``left_segments`` and ``right_segments``.
    left_segments, right_segments : EdgeSegments2D
        All segments of the rectified images.
    rig : StereoRig
    """

    positions: np.ndarray
    directions: np.ndarray
    sigma: np.ndarray
    direction_sigma: np.ndarray
    confidence: np.ndarray
    occluding: np.ndarray
    disparity: np.ndarray
    pixels: np.ndarray
    raw_pixels: np.ndarray
    left_index: np.ndarray
    right_index: np.ndarray
    left_segments: EdgeSegments2D
    right_segments: EdgeSegments2D
    rig: StereoRig

    def __post_init__(self) -> None:
        for name in (
            "positions",
            "directions",
            "sigma",
            "direction_sigma",
            "confidence",
            "disparity",
            "pixels",
            "raw_pixels",
        ):
            object.__setattr__(self, name, _readonly(getattr(self, name)))
        object.__setattr__(self, "occluding", _readonly(self.occluding, np.bool_))
        for name in ("left_index", "right_index"):
            object.__setattr__(self, name, _readonly(getattr(self, name), np.int64))

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def counts(self) -> dict[str, int]:
        """Segments per image, matches and occluding matches."""
        return {
            "left": len(self.left_segments),
            "right": len(self.right_segments),
            "matches": len(self.positions),
            "occluding": int(self.occluding.sum()),
        }


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (n, 3) arrays (np.cross is slow on small batches)."""
    return np.stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ],
        axis=1,
    )


def _rays(pixels: np.ndarray, rig: StereoRig) -> np.ndarray:
    """Rays (n, 3) with z = 1 of rectified pixels, in the rectified frame."""
    return np.stack(
        [
            (pixels[:, 0] - rig.cx) / rig.fx,
            (pixels[:, 1] - rig.cy) / rig.fy,
            np.ones(len(pixels)),
        ],
        axis=1,
    )


def _plane_normals(points: np.ndarray, directions: np.ndarray, rig: StereoRig) -> np.ndarray:
    """Normals of the planes through the camera centre and the image lines (rectified)."""
    return _cross(_rays(points, rig), _rays(points + directions, rig))


def _triangulate(
    left: EdgeSegments2D,
    right: EdgeSegments2D,
    m: StereoMatches,
    rig: StereoRig,
    s: StereoSettings,
    greys: tuple[np.ndarray, np.ndarray],
) -> dict[str, np.ndarray]:
    i, j, d = m.left_index, m.right_index, m.disparity
    pix = left.positions[i]
    rect = rig.triangulate(pix, d)
    right_point = pix - np.stack([d, np.zeros(len(d))], axis=1)
    direction = _cross(
        _plane_normals(pix, left.directions[i], rig),
        _plane_normals(right_point, m.right_direction, rig),
    )
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    # sign: agree with the left segment's image direction
    u = left.directions[i]
    z = rect[:, 2]
    du = rig.fx * (direction[:, 0] * z - rect[:, 0] * direction[:, 2])
    dv = rig.fy * (direction[:, 1] * z - rect[:, 1] * direction[:, 2])
    direction *= np.where(du * u[:, 0] + dv * u[:, 1] < 0, -1.0, 1.0)[:, None]
    R = rig.rect2left[:3, :3]
    positions = rect @ R.T
    directions = direction @ R.T
    # uncertainty: perpendicular line uncertainty -> horizontal, both views
    floor = s.localisation_sigma
    res_l = np.maximum(left.residual[i], floor)
    res_r = np.maximum(right.residual[j], floor)
    n_l, n_r = left.counts[i], right.counts[j]
    len_l = np.maximum(left.length[i], 1.0)
    len_r = np.maximum(right.length[j], 1.0)
    ang_l = res_l * np.sqrt(12.0 / n_l) / len_l  # radians
    ang_r = res_r * np.sqrt(12.0 / n_r) / len_r
    t_r = (pix[:, 1] - right.positions[j, 1]) / right.directions[j, 1]  # along the right line
    perp_l2 = res_l**2 / n_l
    perp_r2 = res_r**2 / n_r + (t_r * ang_r) ** 2
    sin_l, sin_r = left.directions[i, 1], right.directions[j, 1]
    sigma_d = np.sqrt(perp_l2 / sin_l**2 + perp_r2 / sin_r**2)
    sigma_z = z**2 / (rig.fx * rig.baseline) * sigma_d
    sigma = sigma_z * np.linalg.norm(rect / z[:, None], axis=1)
    direction_sigma = np.hypot(ang_l, ang_r) * (1.0 + z / (rig.baseline * np.minimum(sin_l, sin_r)))
    occluding = _side_change(greys, pix, d, left.directions[i], s)
    occluding |= _depth_discontinuity(pix, left.normals[i], z, s)
    confidence = np.exp(-m.cost) * np.where(occluding, s.occluding_weight, 1.0)
    return {
        "positions": positions,
        "directions": directions,
        "sigma": sigma,
        "direction_sigma": np.minimum(direction_sigma, math.pi / 2),
        "confidence": np.clip(confidence, 1e-12, 1.0),
        "occluding": occluding,
        "disparity": d,
        "pixels": pix,
        "raw_pixels": rig.left.project(positions),
    }


def _grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def _rectified_segments(
    left_image: np.ndarray, right_image: np.ndarray, rig: StereoRig, settings: EdgeSettings
) -> tuple[EdgeSegments2D, EdgeSegments2D, tuple[np.ndarray, np.ndarray]]:
    """Segments of the rectified pair. Cameras that need rectifying have their grey image
    remapped (a third of the work of a colour image) and the side colours sampled in the
    raw colour image, at the raw pixels of the rectified sample points. Also returns the
    rectified grey images."""
    images = []
    for image, cam, name in ((left_image, rig.left, "left"), (right_image, rig.right, "right")):
        arr = cam.check_image(image, f"{name} image")
        if arr.dtype not in (np.uint8, np.uint16) or not (
            arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] in (1, 3))
        ):
            msg = (
                f"Expected the {name} image as uint8 or uint16 with 1 or 3 channels, got "
                f"dtype {arr.dtype} and shape {arr.shape}."
            )
            raise InputError(msg)
        images.append(arr)
    direct = [cam.is_rectified for cam in (rig.left, rig.right)]
    pair = rig.rectify(*(im if ok else _grey(im) for im, ok in zip(images, direct, strict=True)))
    out = []
    for k, (cam, rect, valid) in enumerate(
        ((rig.left, pair.left, pair.valid_left), (rig.right, pair.right, pair.valid_right))
    ):
        mask = None if bool(valid.all()) else valid
        seg = detect_segments(rect, mask=mask, settings=settings)
        raw = images[k]
        if not direct[k] and raw.ndim == 3 and raw.shape[2] == 3 and len(seg):
            points = side_points(seg.positions, seg.directions, settings.side_offset)
            flat = points.reshape(-1, 2)
            rays = _rays(flat, rig) @ cam.R  # rectified frame -> this camera's optical frame
            uv = cam.project(rays).reshape(points.shape).astype(np.float32)
            colours = cv2.remap(
                raw,
                uv[..., 0].reshape(1, -1),
                uv[..., 1].reshape(1, -1),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            ).astype(np.float64)
            if raw.dtype == np.uint16:
                colours *= 255.0 / 65535.0
            seg = dataclasses.replace(
                seg, colours=colours.reshape(*points.shape[:3], 3).mean(axis=2)
            )
        out.append(seg)
    greys = (_grey(np.asarray(pair.left)), _grey(np.asarray(pair.right)))
    return out[0], out[1], greys


def _side_change(
    greys: tuple[np.ndarray, np.ndarray],
    pixels: np.ndarray,
    disparity: np.ndarray,
    directions: np.ndarray,
    s: StereoSettings,
) -> np.ndarray:
    """Matches whose surroundings agree between the views on one side only.

    On each side, a band of grey samples (every 2 px from 2 px to ``occlusion_band`` px
    off the left segment, at -2, 0 and 2 px along it) is compared with the right image at
    the match's disparity, shifted by up to +-2 px (surfaces slant); the side's mismatch is
    the smallest mean absolute difference. An occluding edge has the background on one
    side, which the two cameras see at another disparity."""
    n = len(pixels)
    if n == 0:
        return np.zeros(0, bool)
    normals = np.stack([directions[:, 1], -directions[:, 0]], axis=1)
    offsets = np.arange(2.0, s.occlusion_band + 1e-9, 2.0)
    along = np.array([-2.0, 0.0, 2.0])
    sign = np.array([1.0, -1.0])
    # (n, side, offset, along, 2)
    band = (
        pixels[:, None, None, None, :]
        + (sign[None, :, None, None] * offsets[None, None, :, None])[..., None]
        * normals[:, None, None, None, :]
        + along[None, None, None, :, None] * directions[:, None, None, None, :]
    )
    left = _sample_grey(greys[0], band)
    shifts = np.arange(-2.0, 2.5, 1.0)
    best = np.full((n, 2), np.inf)
    for shift in shifts:
        moved = band.copy()
        moved[..., 0] -= (disparity + shift)[:, None, None, None]
        diff = np.abs(left - _sample_grey(greys[1], moved)).mean(axis=(2, 3))
        best = np.minimum(best, diff)
    hi, lo = best.max(axis=1), best.min(axis=1)
    return np.asarray((hi > s.occlusion_colour) & (lo <= 0.5 * s.occlusion_colour), dtype=bool)


def _sample_grey(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Bilinear samples (float64, 0-255) of a grey image at (..., 2) points."""
    flat = points.reshape(1, -1, 2).astype(np.float32)
    out = cv2.remap(
        image, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).astype(np.float64)
    if image.dtype == np.uint16:
        out *= 255.0 / 65535.0
    return out.reshape(points.shape[:-1])


def _depth_discontinuity(
    pixels: np.ndarray, normals: np.ndarray, depth: np.ndarray, s: StereoSettings
) -> np.ndarray:
    """Matches with, on one side, only neighbours (within ``occlusion_radius`` px, off the
    edge's own line) that are farther by more than ``depth_jump``: an occluding edge
    in front of a background that has edges of its own."""
    n = len(pixels)
    out = np.zeros(n, bool)
    if n < 2:
        return out
    pairs = cKDTree(pixels).query_pairs(s.occlusion_radius, output_type="ndarray")
    if len(pairs) == 0:
        return out
    a = np.concatenate([pairs[:, 0], pairs[:, 1]])
    b = np.concatenate([pairs[:, 1], pairs[:, 0]])
    offset = np.einsum("ij,ij->i", pixels[b] - pixels[a], normals[a])
    off_line = np.abs(offset) >= 2.0
    a, b, offset = a[off_line], b[off_line], offset[off_line]
    side = (offset > 0).astype(np.int64)
    far = depth[b] - depth[a] > s.depth_jump
    near = np.abs(depth[b] - depth[a]) <= s.depth_jump
    key = 2 * a + side
    has_far = np.bincount(key[far], minlength=2 * n).reshape(n, 2) > 0
    has_near = np.bincount(key[near], minlength=2 * n).reshape(n, 2) > 0
    return np.asarray((has_far & ~has_near).any(axis=1), dtype=bool)


def stereo_edges(
    left_image: np.ndarray,
    right_image: np.ndarray,
    rig: StereoRig,
    settings: StereoSettings | None = None,
) -> StereoEdges:
    """3D edge primitives of a stereo pair, in the left camera's optical frame.

    Parameters
    ----------
    left_image, right_image : ndarray of shape (h, w) or (h, w, 3), uint8 or uint16
        Raw images of the rig's cameras (BGR if colour), or rectified ones if the rig's
        cameras say so (:attr:`CameraInfo.is_rectified`; see ``StereoRig.rectified``).
    rig : StereoRig
    settings : StereoSettings, optional

    Returns
    -------
    StereoEdges

    Raises
    ------
    InputError
        Images whose size differs from the camera_info, or of an unsupported dtype.
    """
    s = StereoSettings() if settings is None else settings
    if not isinstance(rig, StereoRig):
        msg = f"Expected rig to be an edgeparts.camera.StereoRig, got {type(rig).__name__}."
        raise InputError(msg)
    if not isinstance(s, StereoSettings):
        msg = f"Expected settings to be a StereoSettings, got {type(s).__name__}."
        raise InputError(msg)
    left, right, greys = _rectified_segments(left_image, right_image, rig, s.edges)
    fb = rig.fx * rig.baseline
    matches = match_segments(left, right, (fb / s.max_depth, fb / s.min_depth), s)
    fields = _triangulate(left, right, matches, rig, s, greys)
    return StereoEdges(
        **fields,
        left_index=matches.left_index,
        right_index=matches.right_index,
        left_segments=left,
        right_segments=right,
        rig=rig,
    )


# ------------------------------------------------------------------------------- densities


class Edges3D(Protocol):
    """Anything with edge primitives: :class:`StereoEdges` or :class:`FusedEdges`."""

    positions: np.ndarray
    directions: np.ndarray
    sigma: np.ndarray
    confidence: np.ndarray
    occluding: np.ndarray


def _check_edges(edges: object) -> None:
    if not isinstance(edges, StereoEdges | FusedEdges):
        msg = f"Expected StereoEdges or FusedEdges, got {type(edges).__name__}."
        raise InputError(msg)


def edge_density(
    edges: StereoEdges | FusedEdges,
    bandwidth: tuple[float, float] = (0.004, 0.2),
    *,
    weights: str | np.ndarray | None = "confidence",
    include_occluding: bool = True,
    kernel: KernelFamily | str = KernelFamily.PAPER,
) -> OrientedPointDensity:
    """An axial edge density with one kernel per primitive (the paper's v_o of edges).

    Parameters
    ----------
    edges : StereoEdges or FusedEdges
    bandwidth : (float, float)
        Position bandwidth (metres) and orientation bandwidth (radians).
    weights : "confidence", None or array_like of shape (n,)
        Kernel weights: the primitives' confidence (default), uniform, or given.
    include_occluding : bool, default True
        False drops the primitives flagged occluding.
    kernel : KernelFamily or str
        ``paper`` (Gaussian x von Mises-Fisher) or ``nuklei``.

    Returns
    -------
    OrientedPointDensity
        Fitted, ``symmetry="axial"`` (d and -d are one edge), in the primitives' frame.

    Raises
    ------
    InputError
        No primitive left, or weights of the wrong shape.
    """
    _check_edges(edges)
    keep = np.ones(len(edges.positions), bool)
    if not include_occluding:
        keep &= ~edges.occluding
    if isinstance(weights, str):
        if weights != "confidence":
            msg = f"Expected weights 'confidence', None or an array, got {weights!r}."
            raise InputError(msg)
        w: np.ndarray | None = edges.confidence
    elif weights is None:
        w = None
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != keep.shape:
            msg = f"Expected weights with shape {keep.shape}, one per primitive, got {w.shape}."
            raise InputError(msg)
    if not keep.any():
        msg = "Expected at least one edge primitive for a density, got none."
        raise InputError(msg)
    h, sigma = bandwidth
    density = OrientedPointDensity(h, sigma, kernel=kernel, symmetry=Symmetry.AXIAL)
    return density.fit(
        edges.positions[keep], edges.directions[keep], None if w is None else w[keep]
    )


# ------------------------------------------------------------------------------- fusion


@dataclass(frozen=True, eq=False)
class FusedEdges:
    """Edge primitives of several views merged in one frame (:func:`fuse_views`).

    Attributes
    ----------
    positions : ndarray of shape (n, 3), metres
    directions : ndarray of shape (n, 3), unit, axial
    sigma : ndarray of shape (n,), metres
        Inverse-variance combination of the members' sigma.
    confidence : ndarray of shape (n,), in (0, 1]
        ``1 - prod(1 - c)`` over the members.
    occluding : ndarray of shape (n,), bool
        The members flagged occluding carry more than half the confidence.
    support : ndarray of shape (n,), int
        Number of distinct views among the members.
    members : ndarray of shape (n,), int
        Number of merged primitives.
    """

    positions: np.ndarray
    directions: np.ndarray
    sigma: np.ndarray
    confidence: np.ndarray
    occluding: np.ndarray
    support: np.ndarray
    members: np.ndarray

    def __post_init__(self) -> None:
        for name in ("positions", "directions", "sigma", "confidence"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))
        object.__setattr__(self, "occluding", _readonly(self.occluding, np.bool_))
        for name in ("support", "members"):
            object.__setattr__(self, name, _readonly(getattr(self, name), np.int64))

    def __len__(self) -> int:
        return len(self.positions)


@numba.njit(cache=True, nogil=True)
def _greedy_clusters(order, indptr, indices, directions, cos_max):  # pragma: no cover
    """Seeds in ``order`` absorb their unassigned neighbours (CSR) within the angle."""
    n = order.shape[0]
    label = np.full(n, -1, np.int64)
    k = 0
    for o in range(n):
        i = order[o]
        if label[i] >= 0:
            continue
        label[i] = k
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if label[j] >= 0:
                continue
            c = (
                directions[i, 0] * directions[j, 0]
                + directions[i, 1] * directions[j, 1]
                + directions[i, 2] * directions[j, 2]
            )
            if abs(c) >= cos_max:
                label[j] = k
        k += 1
    return label


def fuse_views(
    views: Sequence[StereoEdges | FusedEdges],
    view2frame: np.ndarray,
    *,
    merge_radius: float = 0.002,
    merge_angle: float = math.radians(20.0),
    min_support: int | None = None,
    neighbour_radius: float = 0.01,
    min_neighbours: int = 1,
) -> FusedEdges:
    """Merge the primitives of several views into one set in a common frame.

    1. Move each view's primitives by its ``view2frame`` transform.
    2. Duplicates: taking primitives by decreasing confidence, each one not yet merged
       becomes a seed and absorbs every unmerged primitive within ``merge_radius`` whose
       direction is within ``merge_angle`` of its own (axially). A merged primitive has
       the confidence-weighted mean position and (sign-aligned) direction of its members.
    3. Outliers: merged primitives seen in fewer than ``min_support`` views, or with fewer
       than ``min_neighbours`` other merged primitives within ``neighbour_radius``
       (isolated), are removed.

    Parameters
    ----------
    views : sequence of StereoEdges or FusedEdges, length m >= 1
    view2frame : array_like of shape (m, 4, 4)
        Each view's frame (the left optical frame of a StereoEdges) -> the common frame.
    merge_radius : float, default 0.002
        Metres; keep it below the spacing of primitives along an edge in one view (~6 px,
        about 4 mm at 0.45 m) so that one view's neighbours stay apart.
    merge_angle : float, default 20 deg
        Radians.
    min_support : int, optional
        Default ``min(2, m)``.
    neighbour_radius : float, default 0.01
        Metres.
    min_neighbours : int, default 1
        0 keeps isolated primitives.

    Returns
    -------
    FusedEdges
    """
    if isinstance(views, StereoEdges | FusedEdges) or len(views) == 0:
        msg = "Expected a non-empty sequence of StereoEdges or FusedEdges (one per view)."
        raise InputError(msg)
    for v in views:
        _check_edges(v)
    m = len(views)
    T = check_transforms(np.asarray(view2frame, dtype=np.float64), "view2frame")
    if T.shape[0] != m:
        msg = f"Expected one view2frame transform per view ({m}), got {T.shape[0]}."
        raise InputError(msg)
    radius = check_scalar("merge_radius", merge_radius, "metres")
    angle = _check_number("merge_angle", merge_angle, 0.0, math.pi / 2 + 1e-12, "radians")
    nb_radius = check_scalar("neighbour_radius", neighbour_radius, "metres")
    support_min = min(2, m) if min_support is None else min_support
    for name, value in (("min_support", support_min), ("min_neighbours", min_neighbours)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            msg = f"Expected {name} to be a non-negative integer, got {value!r}."
            raise InputError(msg)
    P = np.concatenate(
        [v.positions @ t[:3, :3].T + t[:3, 3] for v, t in zip(views, T, strict=True)]
    )
    D = np.concatenate([v.directions @ t[:3, :3].T for v, t in zip(views, T, strict=True)])
    conf = np.concatenate([v.confidence for v in views])
    sig = np.concatenate([v.sigma for v in views])
    occ = np.concatenate([v.occluding for v in views])
    view = np.repeat(np.arange(m), [len(v.positions) for v in views])
    if len(P) == 0:
        return _fused_empty()
    tree = cKDTree(P)
    pairs = tree.query_pairs(radius, output_type="ndarray")
    both = np.concatenate([pairs, pairs[:, ::-1]])
    both = both[np.lexsort((both[:, 1], both[:, 0]))]
    indptr = np.searchsorted(both[:, 0], np.arange(len(P) + 1))
    order = np.lexsort((np.arange(len(P)), -conf))
    label = _greedy_clusters(order, indptr, both[:, 1].copy(), D, math.cos(angle))
    k = int(label.max()) + 1
    # the seed of each cluster is its first member in `order`
    _, first = np.unique(label[order], return_index=True)
    seed = order[first]
    sign = np.where(np.einsum("ij,ij->i", D, D[seed[label]]) < 0, -1.0, 1.0)
    w = conf
    wsum = np.bincount(label, w, k)
    pos = np.stack([np.bincount(label, w * P[:, a], k) for a in range(3)], axis=1) / wsum[:, None]
    dirs = np.stack([np.bincount(label, w * sign * D[:, a], k) for a in range(3)], axis=1)
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    sigma = 1.0 / np.sqrt(np.bincount(label, 1.0 / np.maximum(sig, 1e-12) ** 2, k))
    confidence = 1.0 - np.exp(np.bincount(label, np.log1p(-np.minimum(conf, 1.0 - 1e-12)), k))
    occluding = np.bincount(label, w * occ, k) > 0.5 * wsum
    members = np.bincount(label, minlength=k)
    support = np.bincount(np.unique(label * m + view) // m, minlength=k)
    keep = support >= support_min
    if min_neighbours > 0 and keep.any():
        idx = np.flatnonzero(keep)
        sub = cKDTree(pos[idx])
        n_nb = sub.query_ball_point(pos[idx], nb_radius, return_length=True) - 1
        keep[idx[n_nb < min_neighbours]] = False
    return FusedEdges(
        pos[keep],
        dirs[keep],
        sigma[keep],
        np.clip(confidence[keep], 1e-12, 1.0),
        occluding[keep],
        support[keep],
        members[keep],
    )


def _fused_empty() -> FusedEdges:
    z = np.zeros(0)
    return FusedEdges(np.zeros((0, 3)), np.zeros((0, 3)), z, z, z.astype(bool), z, z)


# ------------------------------------------------------------------------------- export


def write_edges_ply(
    path: str | os.PathLike[str], edges: StereoEdges | FusedEdges, *, binary: bool = True
) -> Path:
    """Write edge primitives as a PLY point set, atomically.

    Vertex properties: ``x y z`` (metres, double), ``nx ny nz`` (the unit direction), then
    the float scalars ``confidence``, ``sigma`` (metres), ``occluding`` (0 or 1) and
    ``direction_sigma`` (radians, :class:`StereoEdges`) or ``support`` (views,
    :class:`FusedEdges`). Read back with :func:`edgeparts.io.ply.read_ply`.

    Parameters
    ----------
    path : str or os.PathLike
    edges : StereoEdges or FusedEdges
    binary : bool, default True
        ``binary_little_endian``, else ``ascii``.

    Returns
    -------
    Path
    """
    _check_edges(edges)
    scalars: dict[str, np.ndarray] = {
        "confidence": edges.confidence,
        "sigma": edges.sigma,
        "occluding": edges.occluding.astype(np.float64),
    }
    if isinstance(edges, StereoEdges):
        scalars["direction_sigma"] = edges.direction_sigma
    else:
        scalars["support"] = edges.support.astype(np.float64)
    return export_ply(path, edges.positions, edges.directions, scalars=scalars, binary=binary)


def _to_raw(rig: StereoRig, pixels: np.ndarray) -> np.ndarray:
    """Rectified left pixels (n, 2) -> raw left pixels (n, 2)."""
    rays = _rays(pixels, rig) @ rig.rect2left[:3, :3].T
    return rig.left.project(rays)


def draw_matches(
    image: np.ndarray,
    edges: StereoEdges,
    *,
    rectified: bool = False,
    thickness: int = 1,
) -> np.ndarray:
    """A preview: the left segments drawn over the left image.

    Unmatched segments are grey, matched ones coloured by depth (near red to far blue,
    over the range of the matches), occluding ones magenta.

    Parameters
    ----------
    image : ndarray of shape (h, w) or (h, w, 3), uint8
        The raw left image, or the rectified one with ``rectified=True``.
    edges : StereoEdges
    rectified : bool, default False
    thickness : int, default 1

    Returns
    -------
    ndarray of shape (h, w, 3), uint8, BGR
        A new image.
    """
    if not isinstance(edges, StereoEdges):
        msg = f"Expected StereoEdges, got {type(edges).__name__}."
        raise InputError(msg)
    img = edges.rig.left.check_image(image, "left image")
    if img.dtype != np.uint8:
        msg = f"Expected a uint8 image to draw on, got {img.dtype}."
        raise InputError(msg)
    out = (
        cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 or img.shape[2] == 1 else img.copy()
    )
    seg = edges.left_segments
    flat = seg.endpoints().reshape(-1, 2)
    if not rectified and len(flat):
        flat = _to_raw(edges.rig, flat)
    ends = flat.reshape(-1, 2, 2)
    colours = np.full((len(seg), 3), 150, np.uint8)
    if len(edges):
        z = edges.positions[:, 2]
        span = max(float(z.max() - z.min()), 1e-9)
        level = np.clip(255.0 * (z - z.min()) / span, 0, 255).astype(np.uint8)
        # JET maps 0 to blue: invert, so near is red
        jet = cv2.applyColorMap((255 - level).reshape(-1, 1), cv2.COLORMAP_JET).reshape(-1, 3)
        jet[edges.occluding] = (255, 0, 255)
        colours[edges.left_index] = jet
    scale = 16  # 4 bits of sub-pixel precision
    finite = np.isfinite(ends).all(axis=(1, 2))
    for k in np.flatnonzero(finite):
        a = tuple(int(v) for v in np.rint(ends[k, 0] * scale))
        b = tuple(int(v) for v in np.rint(ends[k, 1] * scale))
        colour = tuple(int(c) for c in colours[k])
        cv2.line(out, a, b, colour, thickness, cv2.LINE_AA, shift=4)
    return out
