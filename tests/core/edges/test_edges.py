"""Tests of edgeparts.edges: 2D segments (edgeparts.edges.image), stereo matching, 3D primitives,
densities, fusion, PLY and the ``edgeparts edges`` command.

Scenes are rendered analytically: a plane painted with convex polygons, seen by pinhole
cameras. A plane maps to an image by a homography, so each polygon's image is the convex
polygon of its projected corners; pixels are averaged over ``ss x ss`` sub-pixel centres
tested exactly against its sides (anti-aliasing with exact ground truth).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgeparts.camera import CameraInfo, StereoRig, write_camera_info
from edgeparts.density import OrientedPointDensity
from edgeparts.edges import (
    EdgeSegments2D,
    EdgeSettings,
    FusedEdges,
    StereoSettings,
    detect_segments,
    draw_matches,
    edge_density,
    fuse_views,
    match_segments,
    stereo_edges,
    write_edges_ply,
)
from edgeparts.edges.image import side_points
from edgeparts.errors import EdgepartsError, FileFormatError, InputError
from edgeparts.io import read_image
from edgeparts.io.ply import read_ply
from edgeparts.pipelines.commands import edges as edges_command

W, H, F = 320, 240, 450.0
K = np.array([[F, 0.0, (W - 1) / 2], [0.0, F, (H - 1) / 2], [0.0, 0.0, 1.0]])
BASELINE = 0.09
BOARD = (0.16, 0.12)


# ------------------------------------------------------------------------ scene helpers


def _rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rotation matrix of x, then y, then z rotations (degrees)."""
    out = np.eye(3)
    for axis, deg in zip(range(3), (rx, ry, rz), strict=True):
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        R = np.eye(3)
        i, j = [k for k in range(3) if k != axis]
        R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
        out = R @ out
    return out


def _texture(seed: int, n: int = 14) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Random convex polygons (board coordinates, metres) and their BGR colours."""
    rng = np.random.default_rng(seed)
    polygons, colours = [], []
    for _ in range(n):
        centre = rng.uniform([0.02, 0.02], [BOARD[0] - 0.02, BOARD[1] - 0.02])
        angles = np.sort(rng.uniform(0.0, 2 * np.pi, rng.integers(3, 6)))
        radius = rng.uniform(0.008, 0.018)
        polygons.append(centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1))
        colours.append(rng.integers(20, 236, 3))
    return polygons, colours


def _board_outline(size=BOARD) -> np.ndarray:
    return np.array([[0.0, 0.0], [size[0], 0.0], [size[0], size[1]], [0.0, size[1]]])


def _render(
    cam2world: np.ndarray,
    plane2world: np.ndarray,
    texture: tuple[list[np.ndarray], list[np.ndarray]],
    *,
    ss: int = 6,
    base=(128, 128, 128),
    background=(60, 60, 60),
    size=BOARD,
    behind=(),
) -> np.ndarray:
    """Anti-aliased uint8 BGR image of the textured board (exact coverage at ss x ss).

    ``behind``: (plane2world, texture, size, base) boards painted first (farther away: the
    painter's order is exact for boards that do not intersect).
    """
    Kss = K.copy()
    Kss[:2, :2] *= ss
    Kss[:2, 2] = (K[:2, 2] + 0.5) * ss - 0.5
    big = np.empty((H * ss, W * ss, 3), np.uint8)
    big[:] = background
    for board2world, (polygons, colours), extent, grey in [
        *behind,
        (plane2world, texture, size, base),
    ]:
        T = np.linalg.inv(cam2world) @ board2world
        shapes = [(_board_outline(extent), grey), *zip(polygons, colours, strict=True)]
        for poly, colour in shapes:
            X = np.c_[poly, np.zeros(len(poly)), np.ones(len(poly))] @ T.T
            uv = X[:, :3] @ Kss.T
            uv = uv[:, :2] / uv[:, 2:3]
            x0, y0 = np.maximum(np.floor(uv.min(axis=0)).astype(int), 0)
            x1, y1 = np.minimum(np.ceil(uv.max(axis=0)).astype(int) + 1, [W * ss, H * ss])
            if x1 <= x0 or y1 <= y0:
                continue
            ys, xs = np.mgrid[y0:y1, x0:x1].astype(np.float64)
            a, b = uv, np.roll(uv, -1, axis=0)
            turn = np.sign(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
            inside = np.ones(xs.shape, bool)
            for p, q in zip(a, b, strict=True):
                inside &= turn * ((q[0] - p[0]) * (ys - p[1]) - (q[1] - p[1]) * (xs - p[0])) > 0
            big[y0:y1, x0:x1][inside] = colour
    small = big.reshape(H, ss, W, ss, 3).mean(axis=(1, 3))
    return np.rint(small).astype(np.uint8)


def _gt_segments(plane2frame: np.ndarray, texture) -> np.ndarray:
    """The visible-or-not sides of every polygon and the board, (k, 2, 3) in ``frame``."""
    segments = []
    for poly in [_board_outline(), *texture[0]]:
        segments += [[a, b] for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True)]
    seg = np.array(segments)
    X = np.concatenate([seg, np.zeros((*seg.shape[:2], 1)), np.ones((*seg.shape[:2], 1))], axis=2)
    return (X @ plane2frame.T)[..., :3]


def _nearest_segment(points: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance to the nearest segment and that segment's unit tangent (slow, exact)."""
    a, b = segments[:, 0], segments[:, 1]
    ab = b - a
    t = np.clip(np.einsum("nkd,kd->nk", points[:, None] - a[None], ab) / (ab * ab).sum(1), 0, 1)
    dist = np.linalg.norm(points[:, None] - (a[None] + t[..., None] * ab[None]), axis=2)
    k = dist.argmin(axis=1)
    tangent = ab[k] / np.linalg.norm(ab[k], axis=1, keepdims=True)
    return dist[np.arange(len(points)), k], tangent


def _nearest_point(points: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest of ``others`` (slow, exact)."""
    return np.linalg.norm(points[:, None] - others[None], axis=2).min(axis=1)


def _axial_angle(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", d1, d2)), 0.0, 1.0))


def _plane_pose(distance: float = 0.4, tilt=(12.0, -8.0, 20.0), shift=(0.0, 0.0)) -> np.ndarray:
    """board -> left camera: the board's centre ``distance`` ahead, tilted."""
    T = np.eye(4)
    T[:3, :3] = _rotation(*tilt)
    centre = T[:3, :3] @ np.array([BOARD[0] / 2, BOARD[1] / 2, 0.0])
    T[:3, 3] = np.array([BASELINE / 2 + shift[0], shift[1], distance]) - centre
    return T


def _parallel_rig() -> StereoRig:
    left2right = np.eye(4)
    left2right[0, 3] = -BASELINE
    return StereoRig.from_calibration(K, np.zeros(5), K, np.zeros(5), left2right, W, H)


@pytest.fixture(scope="module")
def plane_pair():
    """A tilted textured board 0.4 m ahead of a parallel rig: images, rig, ground truth."""
    texture = _texture(3)
    plane2left = _plane_pose()
    left2world = np.eye(4)
    right2world = np.eye(4)
    right2world[0, 3] = BASELINE
    left = _render(left2world, plane2left, texture)
    right = _render(right2world, plane2left, texture)
    return left, right, _parallel_rig(), plane2left, texture


@pytest.fixture(scope="module")
def plane_edges(plane_pair):
    left, right, rig, _, _ = plane_pair
    return stereo_edges(left, right, rig)


def _step(angle_deg: float, offset: float, size: int = 64, ss: int = 32, lo=60, hi=190):
    """A step edge through the image centre + offset along its normal, at ``angle_deg``."""
    ys, xs = np.mgrid[0 : size * ss, 0 : size * ss]
    x = (xs + 0.5) / ss - 0.5
    y = (ys + 0.5) / ss - 0.5
    theta = math.radians(angle_deg)
    normal = np.array([-math.sin(theta), math.cos(theta)])
    centre = np.array([(size - 1) / 2, (size - 1) / 2]) + offset * normal
    side = (x - centre[0]) * normal[0] + (y - centre[1]) * normal[1] > 0
    image = np.where(side, hi, lo).astype(np.float64).reshape(size, ss, size, ss).mean(axis=(1, 3))
    return np.rint(image).astype(np.uint8), centre, normal


# ------------------------------------------------------------------------ 2D segments


@pytest.mark.parametrize(
    ("angle", "offset"), [(30.0, 0.13), (63.0, 0.41), (80.0, 0.77), (135.0, 0.3)]
)
def test_segments_locate_a_step_edge_to_subpixel_accuracy(angle, offset):
    image, centre, normal = _step(angle, offset)
    seg = detect_segments(image)
    assert isinstance(seg, EdgeSegments2D)
    assert len(seg) >= 6
    distance = (seg.positions - centre) @ normal
    assert np.abs(distance).max() < 0.05
    tangent = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
    assert np.degrees(np.arccos(np.abs(seg.directions @ tangent))).max() < 0.5
    # canonical unit directions pointing down the image
    np.testing.assert_allclose(np.linalg.norm(seg.directions, axis=1), 1.0, atol=1e-12)
    assert (seg.directions[:, 1] >= 0).all()
    assert (seg.length > 3).all()
    assert (seg.counts >= EdgeSettings().min_points).all()
    # side colours: the bright side is where the intensity increases
    bright = np.where(seg.polarity > 0, 0, 1)
    np.testing.assert_allclose(seg.colours[np.arange(len(seg)), bright], 190, atol=8)
    np.testing.assert_allclose(seg.colours[np.arange(len(seg)), 1 - bright], 60, atol=8)


def test_curved_edges_get_their_tangent_and_curvature():
    size, ss, radius = 96, 16, 30.0
    ys, xs = np.mgrid[0 : size * ss, 0 : size * ss]
    x = (xs + 0.5) / ss - 0.5
    y = (ys + 0.5) / ss - 0.5
    centre = np.array([47.3, 48.6])
    inside = np.hypot(x - centre[0], y - centre[1]) < radius
    image = np.where(inside, 200.0, 50.0).reshape(size, ss, size, ss).mean(axis=(1, 3))
    seg = detect_segments(np.rint(image).astype(np.uint8))
    assert len(seg) > 15
    r = np.linalg.norm(seg.positions - centre, axis=1)
    assert np.abs(r - radius).max() < 0.05
    radial = (seg.positions - centre) / r[:, None]
    assert np.abs(np.einsum("ij,ij->i", seg.directions, radial)).max() < 0.02  # tangents
    curved = seg.curvature != 0
    assert curved.mean() > 0.8
    # bending towards the centre: the normal (dy, -dx) points out where curvature < 0
    outward = np.sign(np.einsum("ij,ij->i", seg.normals, radial))
    k = seg.curvature[curved] * outward[curved]
    np.testing.assert_allclose(np.median(k), -1.0 / radius, rtol=0.25)
    # a straight edge stays a line
    straight = detect_segments(_step(63.0, 0.2)[0])
    np.testing.assert_array_equal(straight.curvature, 0.0)


def test_polarity_follows_the_contrast_and_flips_with_it():
    image, _, normal = _step(63.0, 0.2)
    seg = detect_segments(image)
    # the intensity rises towards +normal of the step (hi on that side)
    expected = np.sign(seg.normals @ normal)
    np.testing.assert_array_equal(seg.polarity, expected.astype(np.int8))
    flipped = detect_segments(255 - image)
    assert len(flipped) == len(seg)
    np.testing.assert_array_equal(flipped.polarity, -seg.polarity)
    np.testing.assert_allclose(flipped.positions, seg.positions, atol=0.01)
    np.testing.assert_allclose(flipped.colours, 255 - seg.colours, atol=1.0)
    assert flipped.contrast == pytest.approx(seg.contrast, rel=0.02)


def test_segments_respect_the_validity_mask():
    image, _, _ = _step(70.0, 0.0, size=96)
    # a black invalid border (as rectification leaves) would make edges of its own
    image = image.copy()
    image[:, 70:] = 0
    mask = np.zeros(image.shape, bool)
    mask[:, :70] = True
    without = detect_segments(image)
    assert (without.positions[:, 0] > 66).any()  # the border's edge
    seg = detect_segments(image, mask=mask)
    assert len(seg) > 0
    erosion = EdgeSettings().mask_erosion
    assert (seg.positions[:, 0] < 70 - erosion).all()
    assert detect_segments(image, mask=np.zeros(image.shape, bool)).positions.shape == (0, 2)


def test_segments_of_a_colour_image_and_of_16_bit_images():
    image, centre, normal = _step(40.0, 0.25)
    colour = np.stack([image, image // 2, image], axis=2)
    seg = detect_segments(colour)
    assert np.abs((seg.positions - centre) @ normal).max() < 0.06
    assert seg.colours.shape == (len(seg), 2, 3)
    wide = detect_segments(image.astype(np.uint16) * 257)
    np.testing.assert_allclose(wide.positions, detect_segments(image).positions, atol=1e-6)


def test_detect_segments_rejects_bad_input():
    with pytest.raises(InputError, match="dtype uint8 or uint16"):
        detect_segments(np.zeros((32, 32), np.float32))
    with pytest.raises(InputError, match=r"shape \(h, w\)"):
        detect_segments(np.zeros((32, 32, 2), np.uint8))
    with pytest.raises(InputError, match="mask with shape"):
        detect_segments(np.zeros((32, 32), np.uint8), mask=np.ones((30, 32), bool))
    with pytest.raises(InputError, match="EdgeSettings"):
        detect_segments(np.zeros((32, 32), np.uint8), settings=StereoSettings())  # type: ignore[arg-type]
    with pytest.raises(InputError, match="high_threshold >= low_threshold"):
        EdgeSettings(low_threshold=5.0, high_threshold=2.0)
    with pytest.raises(InputError, match="segment_points"):
        EdgeSettings(segment_points=2)
    with pytest.raises(InputError, match="max_turn"):
        EdgeSettings(max_turn=2.0)


# ------------------------------------------------------------------------ stereo


def test_stereo_primitives_lie_on_the_plane_along_its_texture_edges(plane_pair, plane_edges):
    _, _, rig, plane2left, texture = plane_pair
    e = plane_edges
    c = e.counts
    assert c["matches"] == len(e) >= 40
    assert c["left"] >= c["matches"]
    assert c["right"] >= c["matches"]
    # signed distance to the plane, and distance / angle to the nearest polygon side
    normal, origin = plane2left[:3, 2], plane2left[:3, 3]
    off_plane = np.abs((e.positions - origin) @ normal)
    distance, tangent = _nearest_segment(e.positions, _gt_segments(plane2left, texture))
    angle = np.degrees(_axial_angle(e.directions, tangent))
    assert np.median(off_plane) < 5e-5
    assert np.median(distance) < 1e-4
    assert np.percentile(distance, 90) < 1e-3
    assert np.median(angle) < 1.5
    assert np.percentile(angle, 75) < 3.0
    # directions are unit and lie in the plane
    np.testing.assert_allclose(np.linalg.norm(e.directions, axis=1), 1.0, atol=1e-12)
    assert np.median(np.abs(e.directions @ normal)) < 0.03
    # disparity, pixels and triangulation agree; raw = rectified for this rig
    np.testing.assert_allclose(e.positions[:, 2], rig.fx * rig.baseline / e.disparity, rtol=1e-9)
    np.testing.assert_allclose(e.raw_pixels, e.pixels, atol=1e-6)
    # uncertainties
    assert (e.sigma > 0).all()
    assert np.median(e.sigma) < 5e-4
    assert ((e.confidence > 0) & (e.confidence <= 1)).all()
    assert (e.direction_sigma > 0).all()
    # matched segments: same polarity, no near-horizontal segment
    left, right = e.left_segments, e.right_segments
    np.testing.assert_array_equal(left.polarity[e.left_index], right.polarity[e.right_index])
    assert (left.directions[e.left_index, 1] >= math.sin(math.radians(20)) - 1e-12).all()
    assert len(np.unique(e.left_index)) == len(e)


def test_disparity_is_subpixel_against_the_analytic_plane(plane_pair, plane_edges):
    _, _, rig, plane2left, _ = plane_pair
    e = plane_edges
    normal, origin = plane2left[:3, 2], plane2left[:3, 3]
    rays = np.c_[(e.pixels - [rig.cx, rig.cy]) / rig.fx, np.ones(len(e))]
    depth = (origin @ normal) / (rays @ normal)
    error = e.disparity - rig.fx * rig.baseline / depth
    assert np.median(np.abs(error)) < 0.02
    assert abs(np.median(error)) < 0.01


def test_inverting_the_images_keeps_the_matches(plane_pair, plane_edges):
    left, right, rig, _, _ = plane_pair
    inverted = stereo_edges(255 - left, 255 - right, rig)
    e = plane_edges
    assert abs(len(inverted) - len(e)) <= max(2, len(e) // 20)
    d = _nearest_point(inverted.positions, e.positions)
    assert np.mean(d < 1e-5) > 0.9
    # channel order does not matter either (only the grey weights change)
    swapped = stereo_edges(left[:, :, ::-1].copy(), right[:, :, ::-1].copy(), rig)
    d = _nearest_point(swapped.positions, e.positions)
    assert np.mean(d < 1e-4) > 0.8


def test_near_horizontal_edges_are_not_matched():
    # a board whose only texture is stripes 10 deg from the rows
    stripes = []
    for k in range(5):
        y0 = 0.015 + 0.02 * k
        stripes.append(
            np.array([[0.0, y0], [BOARD[0], y0 + 0.028], [BOARD[0], y0 + 0.036], [0.0, y0 + 0.008]])
        )
    texture = (stripes, [np.array([230, 230, 230])] * len(stripes))
    plane2left = _plane_pose(tilt=(0.0, 0.0, 0.0))
    right2world = np.eye(4)
    right2world[0, 3] = BASELINE
    left = _render(np.eye(4), plane2left, texture)
    right = _render(right2world, plane2left, texture)
    rig = _parallel_rig()
    e = stereo_edges(left, right, rig)
    assert e.counts["left"] > 20
    # only the board's vertical sides are matched: nothing within 20 deg of the rows
    psi = np.degrees(np.arcsin(e.left_segments.directions[e.left_index, 1]))
    assert (psi >= 20).all()
    stripes_seen = np.degrees(np.arcsin(e.left_segments.directions[:, 1])) < 15
    assert stripes_seen.sum() > 10
    loose = stereo_edges(left, right, rig, StereoSettings(min_epipolar_angle=math.radians(5)))
    assert len(loose) > len(e)


def test_outputs_are_in_the_left_optical_frame_of_a_verged_rig():
    # raw cameras toed in by 3 deg each: rectification rotates both (R != I)
    verge = 3.0
    left2world = np.eye(4)
    left2world[:3, :3] = _rotation(0.0, verge, 0.0)
    right2world = np.eye(4)
    right2world[:3, :3] = _rotation(0.0, -verge, 0.0)
    right2world[0, 3] = BASELINE
    left2right = np.linalg.inv(right2world) @ left2world
    rig = StereoRig.from_calibration(K, np.zeros(5), K, np.zeros(5), left2right, W, H)
    assert not np.allclose(rig.left.R, np.eye(3))
    texture = _texture(5)
    plane2world = _plane_pose(distance=0.42, tilt=(-10.0, 15.0, 35.0))
    left = _render(left2world, plane2world, texture)
    right = _render(right2world, plane2world, texture)
    e = stereo_edges(left, right, rig)
    assert len(e) >= 30
    plane2left = np.linalg.inv(left2world) @ plane2world
    distance, tangent = _nearest_segment(e.positions, _gt_segments(plane2left, texture))
    assert np.median(distance) < 2e-4
    assert np.median(np.degrees(_axial_angle(e.directions, tangent))) < 2.0
    # raw pixels: where the left camera sees the primitives, on the raw image's edges
    np.testing.assert_allclose(e.raw_pixels, rig.left.project(e.positions), atol=1e-9)
    segs = _gt_segments(plane2left, texture)
    uv = segs @ K.T
    uv = uv[..., :2] / uv[..., 2:3]
    uv3 = np.concatenate([uv, np.zeros((*uv.shape[:2], 1))], axis=2)
    d2, _ = _nearest_segment(np.c_[e.raw_pixels, np.zeros(len(e))], uv3)
    assert np.median(d2) < 0.1
    # the rectified pixels are the raw ones moved by the rectification
    np.testing.assert_allclose(rig.left.rectify_pixels(e.raw_pixels), e.pixels, atol=1e-6)
    # side colours were sampled in the raw images: as in the rectified colour image
    pair = rig.rectify(left, right)
    for seg, rect in ((e.left_segments, pair.left), (e.right_segments, pair.right)):
        pts = side_points(seg.positions, seg.directions, EdgeSettings().side_offset)
        ref = cv2.remap(
            rect.astype(np.float32),
            pts[..., 0].reshape(1, -1).astype(np.float32),
            pts[..., 1].reshape(1, -1).astype(np.float32),
            cv2.INTER_LINEAR,
        ).reshape(*pts.shape[:3], 3)
        diff = np.abs(seg.colours - ref.mean(axis=2))
        assert np.median(diff) < 2.0
        assert np.percentile(diff, 90) < 8.0


def test_primitives_on_an_occluding_outline_are_flagged_more_often():
    # a small board 0.35 m away in front of a textured one at 0.6 m
    back_size = (0.5, 0.4)
    rng = np.random.default_rng(11)
    back_polys, back_colours = [], []
    for _ in range(500):
        centre = rng.uniform([0.02, 0.02], [back_size[0] - 0.02, back_size[1] - 0.02])
        angles = np.sort(rng.uniform(0.0, 2 * np.pi, 4))
        back_polys.append(centre + 0.012 * np.stack([np.cos(angles), np.sin(angles)], axis=1))
        back_colours.append(rng.integers(20, 236, 3))
    back2world = np.eye(4)
    back2world[:3, 3] = [BASELINE / 2 - back_size[0] / 2, -back_size[1] / 2, 0.6]
    front2world = np.eye(4)
    front2world[:3, :3] = _rotation(0.0, 0.0, 8.0)
    front2world[:3, 3] = [BASELINE / 2 - 0.045, -0.035, 0.35]
    behind = [(back2world, (back_polys, back_colours), back_size, (95, 95, 95))]
    right2world = np.eye(4)
    right2world[0, 3] = BASELINE
    images = [
        _render(cam, front2world, ([], []), size=(0.09, 0.07), base=(170, 170, 170), behind=behind)
        for cam in (np.eye(4), right2world)
    ]
    e = stereo_edges(*images, _parallel_rig())
    outline = _board_outline((0.09, 0.07))
    sides = np.array([[a, b] for a, b in zip(outline, np.roll(outline, -1, axis=0), strict=True)])
    sides3 = np.concatenate([sides, np.zeros((4, 2, 1)), np.ones((4, 2, 1))], axis=2)
    d_outline, _ = _nearest_segment(e.positions, (sides3 @ front2world.T)[..., :3])
    on_outline = d_outline < 1e-3
    background = e.positions[:, 2] > 0.55
    assert on_outline.sum() >= 5
    assert background.sum() >= 20
    assert e.occluding[on_outline].any()
    assert e.occluding[on_outline].mean() > 3 * e.occluding[background].mean()
    assert e.counts["occluding"] == e.occluding.sum()
    weight = StereoSettings().occluding_weight
    assert e.confidence[e.occluding].max() <= weight + 1e-12


def test_occlusion_tests_on_constructed_matches():
    from edgeparts.edges.triangulation import _depth_discontinuity, _side_change

    s = StereoSettings()
    # an edge along x = 100 (rows 80-120) at 0.4 m; matches 6 px to its right at 0.7 m
    ys = np.arange(80.0, 121.0, 5.0)
    edge = np.stack([np.full_like(ys, 100.0), ys], axis=1)
    step = np.array([6.0, 0.0])
    right_side = edge + step
    left_side = edge - step
    # the normal (dy, -dx) of a downward segment is +x
    pixels = np.concatenate([edge, right_side])
    depth = np.r_[np.full(len(ys), 0.4), np.full(len(ys), 0.7)]
    flags = _depth_discontinuity(pixels, np.tile([1.0, 0.0], (len(pixels), 1)), depth, s)
    assert flags[: len(ys)].all()  # the edge: only farther matches on its right
    assert not flags[len(ys) :].any()
    # with surface matches on the other side too the edge stays a depth discontinuity ...
    pixels = np.concatenate([edge, right_side, left_side])
    depth = np.r_[depth, np.full(len(ys), 0.4)]
    flags = _depth_discontinuity(pixels, np.tile([1.0, 0.0], (len(pixels), 1)), depth, s)
    assert flags[: len(ys)].all()
    # ... but not when its right side has surface matches as well
    depth[len(ys) : 2 * len(ys)] = 0.41
    flags = _depth_discontinuity(pixels, np.tile([1.0, 0.0], (len(pixels), 1)), depth, s)
    assert not flags.any()
    # side bands: left image = right image shifted by the disparity (10 px), except for the
    # texture right of the edge, which moved by 25 px (farther)
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (200, 300)).astype(np.float32), (0, 0), 1.5)
    texture = cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    right = texture.copy()
    left = np.roll(texture, 10, axis=1)
    background = np.roll(texture, 25, axis=1)
    left[:, 101:] = background[:, 101:]
    d = np.full(len(ys), 10.0)
    down = np.tile([0.0, 1.0], (len(ys), 1))
    assert _side_change((left, right), edge, d, down, s).all()
    assert not _side_change((np.roll(texture, 10, axis=1), right), edge, d, down, s).any()


def test_stereo_rejects_bad_input(plane_pair):
    left, right, rig, _, _ = plane_pair
    with pytest.raises(InputError, match="StereoRig"):
        stereo_edges(left, right, "rig")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="320x240 as in its camera_info"):
        stereo_edges(left[:200], right, rig)
    with pytest.raises(InputError, match="max_depth > min_depth"):
        StereoSettings(min_depth=1.0, max_depth=0.5)
    with pytest.raises(InputError, match="min_epipolar_angle"):
        StereoSettings(min_epipolar_angle=2.0)
    seg = detect_segments(left)
    with pytest.raises(InputError, match="disparity range"):
        match_segments(seg, seg, (10.0, 5.0))


def test_an_empty_scene_gives_no_primitives():
    rig = _parallel_rig()
    flat = np.full((H, W, 3), 90, np.uint8)
    e = stereo_edges(flat, flat, rig)
    assert len(e) == 0
    assert e.positions.shape == (0, 3)
    assert e.counts == {"left": 0, "right": 0, "matches": 0, "occluding": 0}
    with pytest.raises(InputError, match="at least one edge primitive"):
        edge_density(e)


# ------------------------------------------------------------------------ densities, fusion


def test_edge_density_is_axial_with_one_kernel_per_primitive(plane_edges):
    e = plane_edges
    density = edge_density(e, (0.004, 0.2))
    assert isinstance(density, OrientedPointDensity)
    assert density.n_kernels_ == len(e)
    assert density.get_params()["symmetry"] == "axial"
    np.testing.assert_allclose(density.weights_, e.confidence)
    p, d = e.positions[:10], e.directions[:10]
    np.testing.assert_allclose(density.score_samples(p, d), density.score_samples(p, -d))
    uniform = edge_density(e, (0.004, 0.2), weights=None)
    np.testing.assert_allclose(uniform.weights_, 1.0)
    with pytest.raises(InputError, match="one per primitive"):
        edge_density(e, weights=np.ones(3))
    with pytest.raises(InputError, match="StereoEdges or FusedEdges"):
        edge_density("edges")  # type: ignore[arg-type]


def test_fuse_views_merges_the_duplicates_of_two_poses():
    texture = _texture(8)
    plane2world = _plane_pose(distance=0.4, tilt=(5.0, 0.0, 25.0))
    views, transforms = [], []
    rig = _parallel_rig()
    for yaw, shift in ((0.0, 0.0), (6.0, -0.03)):
        left2world = np.eye(4)
        left2world[:3, :3] = _rotation(0.0, yaw, 0.0)
        left2world[0, 3] = shift
        right2world = left2world.copy()
        right2world[:3, 3] += left2world[:3, 0] * BASELINE
        e = stereo_edges(
            _render(left2world, plane2world, texture),
            _render(right2world, plane2world, texture),
            rig,
        )
        views.append(e)
        transforms.append(np.linalg.inv(plane2world) @ left2world)  # left -> board
    total = sum(len(v) for v in views)
    fused = fuse_views(
        views, np.stack(transforms), merge_radius=0.003, min_support=1, min_neighbours=0
    )
    assert isinstance(fused, FusedEdges)
    assert len(fused) < 0.8 * total
    assert fused.members.sum() == total
    assert (fused.support <= 2).all()
    assert (fused.support == 2).mean() > 0.3
    # merged primitives stay on the board (z = 0) and along its edges
    assert np.median(np.abs(fused.positions[:, 2])) < 2e-4
    distance, tangent = _nearest_segment(fused.positions, _gt_segments(np.eye(4), texture))
    assert np.median(distance) < 3e-4
    assert np.median(np.degrees(_axial_angle(fused.directions, tangent))) < 3.0
    np.testing.assert_allclose(np.linalg.norm(fused.directions, axis=1), 1.0, atol=1e-12)
    assert ((fused.confidence > 0) & (fused.confidence <= 1)).all()
    # the default keeps primitives seen in both views only
    strict = fuse_views(views, np.stack(transforms), merge_radius=0.003)
    assert (strict.support == 2).all()
    assert 0 < len(strict) < len(fused)
    assert edge_density(strict).n_kernels_ == len(strict)


def test_fusing_a_view_with_itself_merges_every_primitive_with_its_copy(plane_edges):
    e = plane_edges
    T = np.stack([np.eye(4), np.eye(4)])
    fused = fuse_views([e, e], T, merge_radius=1e-4, min_neighbours=0)
    assert len(fused) == len(e)
    np.testing.assert_array_equal(fused.members, 2)
    np.testing.assert_array_equal(fused.support, 2)
    order = np.lexsort(fused.positions.T)
    ref = np.lexsort(e.positions.T)
    np.testing.assert_allclose(fused.positions[order], e.positions[ref], atol=1e-12)
    np.testing.assert_allclose(
        np.abs(np.einsum("ij,ij->i", fused.directions[order], e.directions[ref])), 1.0, atol=1e-9
    )
    np.testing.assert_allclose(fused.confidence[order], 1 - (1 - e.confidence[ref]) ** 2)
    np.testing.assert_allclose(fused.sigma[order], e.sigma[ref] / np.sqrt(2))
    # a rigid transform of one view moves the fused set
    shift = np.eye(4)
    shift[:3, 3] = [0.1, -0.2, 0.3]
    moved = fuse_views([e], shift[None], min_neighbours=0)
    np.testing.assert_allclose(np.sort(moved.positions[:, 0]), np.sort(e.positions[:, 0] + 0.1))


def test_fuse_views_rejects_bad_input(plane_edges):
    with pytest.raises(InputError, match="one view2frame transform per view"):
        fuse_views([plane_edges, plane_edges], np.eye(4)[None])
    with pytest.raises(InputError, match="non-empty sequence"):
        fuse_views([], np.zeros((0, 4, 4)))
    with pytest.raises(InputError, match="min_support"):
        fuse_views([plane_edges], np.eye(4)[None], min_support=-1)
    with pytest.raises(InputError, match="merge_radius"):
        fuse_views([plane_edges], np.eye(4)[None], merge_radius=0.0)


def test_isolated_primitives_are_removed(plane_edges):
    e = plane_edges
    kept = fuse_views([e], np.eye(4)[None], min_neighbours=1, neighbour_radius=0.01)
    everything = fuse_views([e], np.eye(4)[None], min_neighbours=0)
    assert len(everything) == len(e)
    assert len(kept) <= len(e)
    # every kept primitive has another within 1 cm
    d = np.linalg.norm(kept.positions[:, None] - kept.positions[None], axis=2)
    np.fill_diagonal(d, np.inf)
    assert (d.min(axis=1) <= 0.01).all()


# ------------------------------------------------------------------------ export


def test_ply_round_trip(tmp_path, plane_edges):
    e = plane_edges
    path = write_edges_ply(tmp_path / "edges.ply", e)
    ply = read_ply(path)
    np.testing.assert_array_equal(np.c_[ply["x"], ply["y"], ply["z"]], e.positions)
    np.testing.assert_allclose(np.c_[ply["nx"], ply["ny"], ply["nz"]], e.directions, atol=1e-7)
    np.testing.assert_allclose(ply["confidence"], e.confidence, rtol=1e-7)
    np.testing.assert_allclose(ply["sigma"], e.sigma, rtol=1e-7)
    np.testing.assert_array_equal(ply["occluding"], e.occluding.astype(np.float32))
    assert "direction_sigma" in ply
    fused = fuse_views([e], np.eye(4)[None], min_neighbours=0)
    ply = read_ply(write_edges_ply(tmp_path / "fused.ply", fused, binary=False))
    np.testing.assert_array_equal(ply["support"], 1.0)
    np.testing.assert_array_equal(ply["x"], fused.positions[:, 0])


def test_draw_matches_draws_on_a_copy(plane_pair, plane_edges):
    left, _, _, _, _ = plane_pair
    before = left.copy()
    out = draw_matches(left, plane_edges)
    np.testing.assert_array_equal(left, before)
    assert out.shape == (H, W, 3)
    assert out.dtype == np.uint8
    changed = np.any(out != left, axis=2)
    assert changed.sum() > 5 * len(plane_edges)
    grey = draw_matches(cv2.cvtColor(left, cv2.COLOR_BGR2GRAY), plane_edges, rectified=True)
    assert grey.shape == (H, W, 3)
    with pytest.raises(InputError, match="320x240"):
        draw_matches(left[:100], plane_edges)


# ------------------------------------------------------------------------ command line


def _cli(argv: list[str]) -> int:
    """Run ``edgeparts edges`` as pipelines/cli.py does: errors -> message, exit code 2."""
    parser = argparse.ArgumentParser(prog="edgeparts edges")
    edges_command.add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return edges_command.run(args)
    except EdgepartsError as err:
        print(f"edgeparts edges: error: {err}")
        return 2


@pytest.fixture
def cli_inputs(tmp_path, plane_pair):
    left, right, rig, _, _ = plane_pair
    cv2.imwrite(str(tmp_path / "left.png"), left)
    cv2.imwrite(str(tmp_path / "right.png"), right)
    write_camera_info(tmp_path / "left.yaml", rig.left)
    write_camera_info(tmp_path / "right.yaml", rig.right)
    return tmp_path


def _args(d, left="left.png", right="right.png", **extra) -> list[str]:
    argv = [str(d / left), str(d / right), "--left-info", str(d / "left.yaml")]
    argv += ["--right-info", str(d / "right.yaml"), "-o", str(d / "out.ply")]
    for key, value in extra.items():
        argv += [f"--{key.replace('_', '-')}", str(value)]
    return argv


def test_cli_writes_the_ply_and_the_preview(cli_inputs, capsys, plane_edges):
    d = cli_inputs
    assert _cli(_args(d, preview=d / "preview.png", min_depth=0.3, max_depth=0.6)) == 0
    out = capsys.readouterr().out
    assert "primitives" in out
    assert "ms" in out
    ply = read_ply(d / "out.ply")
    assert len(ply["x"]) == len(plane_edges)
    np.testing.assert_allclose(np.sort(ply["z"]), np.sort(plane_edges.positions[:, 2]))
    preview = cv2.imread(str(d / "preview.png"))
    assert preview.shape == (H, W, 3)


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("size", "320x240 as in its camera_info"),
        ("garbage", "cannot be read as an image"),
        ("missing", "LEFT_IMAGE"),
        ("yaml", "YAML"),
    ],
)
def test_cli_errors_write_nothing(cli_inputs, capsys, case, match):
    d = cli_inputs
    left = "left.png"
    if case == "size":
        cv2.imwrite(str(d / "small.png"), np.zeros((100, 120, 3), np.uint8))
        left = "small.png"
    elif case == "garbage":
        (d / "garbage.png").write_bytes(b"not an image at all")
        left = "garbage.png"
    elif case == "missing":
        left = "nothing.png"
    else:
        (d / "left.yaml").write_text("image_width: [unclosed\n")
    assert _cli(_args(d, left=left, preview=d / "preview.png")) == 2
    assert match in capsys.readouterr().out
    assert not (d / "out.ply").exists()
    assert not (d / "preview.png").exists()


def test_cli_help_has_an_example(capsys):
    with pytest.raises(SystemExit):
        _cli(["--help"])
    assert "edgeparts edges" in edges_command.__doc__
    assert "Example" in edges_command.__doc__


def test_registered_command_runs_through_main(cli_inputs, capsys):
    from edgeparts.pipelines import cli

    assert "edges" in cli.COMMANDS
    d = cli_inputs
    assert cli.main(["edges", *_args(d)]) == 0
    (d / "out.ply").unlink()
    assert cli.main(["edges", *_args(d, left="nothing.png")]) == 2
    assert "nothing.png: no such file; give a left image file" in capsys.readouterr().err
    assert not (d / "out.ply").exists()


# ------------------------------------------------------------------------ rendered scene


def test_rendered_board_primitives_match_the_ground_truth():
    from edgeparts.sim import render

    scene = render.board_scene(np.random.default_rng(4))
    cam = render.StereoRender(supersample=3)
    centre = scene.edges("texture").reshape(-1, 3).mean(axis=0)
    eye = centre + np.array([0.05, -0.08, 0.43])
    eye = centre + 0.45 * (eye - centre) / np.linalg.norm(eye - centre)
    left2world = cam.look_at(centre, eye, up=(0.6, 0.8, 0.0))
    frame = render.render_stereo(scene, cam, left2world)
    rig = StereoRig.from_calibration(
        cam.K, np.zeros(5), cam.K, np.zeros(5), cam.left2right, cam.width, cam.height
    )
    e = stereo_edges(frame.left, frame.right, rig)
    assert len(e) > 100
    R, t = left2world[:3, :3], left2world[:3, 3]
    distance, angle = render.edge_ground_truth(scene, e.positions @ R.T + t, e.directions @ R.T)
    assert np.median(distance) < 1e-4
    assert np.degrees(np.median(angle)) < 2.0
    assert np.mean(distance > 5e-3) < 0.02


def test_rendered_mug_primitives_agree_with_the_mesh_and_the_depth_buffer():
    # A textured mug rendered by PyBullet: texture and crease primitives lie on the mesh's
    # true edges, and their depth agrees with the renderer's depth buffer at their pixels.
    from edgeparts.sim import render

    scene = render.object_scene("mug", np.random.default_rng(2))
    cam = render.StereoRender(supersample=3)
    points = scene.edges().reshape(-1, 3)
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    direction = np.array([0.6, -0.5, 0.55]) / np.linalg.norm([0.6, -0.5, 0.55])
    left2world = cam.look_at(centre, centre + 0.45 * direction)
    frame = render.render_stereo(scene, cam, left2world)
    rig = StereoRig.from_calibration(
        cam.K, np.zeros(5), cam.K, np.zeros(5), cam.left2right, cam.width, cam.height
    )
    e = stereo_edges(frame.left, frame.right, rig)
    assert len(e) > 30
    R, t = left2world[:3, :3], left2world[:3, 3]
    distance, angle = render.edge_ground_truth(scene, e.positions @ R.T + t, e.directions @ R.T)
    on_edges = distance < 1e-3  # texture and crease primitives (silhouettes are farther)
    assert on_edges.mean() > 0.5
    assert np.median(distance[on_edges]) < 3e-4
    assert np.degrees(np.median(angle[on_edges])) < 5.0
    # The depth buffer, interpolated at the primitive's sub-pixel position in the left
    # image: texture edges lie on one continuous surface, so their depth matches it.
    texture = on_edges & ~e.occluding
    depth = cv2.remap(
        frame.depth_left.astype(np.float32),
        e.raw_pixels[texture, 0].astype(np.float32)[None, :],
        e.raw_pixels[texture, 1].astype(np.float32)[None, :],
        cv2.INTER_LINEAR,
    )[0]
    finite = np.isfinite(depth)
    # Near the silhouette of the round belly the interpolation reaches the background:
    # 74% of the texture primitives have four pixels on the mug (the straight old mug 80%).
    assert finite.mean() > 0.65
    error = np.abs(e.positions[texture, 2][finite] - depth[finite])
    assert np.median(error) < 3e-4  # measured 0.09 mm


def test_camera_info_of_a_rectified_pair_is_used_as_is(plane_pair, plane_edges):
    left, right, rig, _, _ = plane_pair
    rectified = StereoRig(
        CameraInfo(W, H, K, np.zeros(5), P=rig.left.P),
        CameraInfo(W, H, K, np.zeros(5), P=rig.right.P),
    )
    e = stereo_edges(left, right, rectified)
    np.testing.assert_allclose(e.positions, plane_edges.positions, atol=1e-12)
    with pytest.raises(FileFormatError):
        read_image(Path("/nonexistent.png"), "left image")
