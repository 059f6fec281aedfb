"""Tests of edgeparts.edges on a real photograph pair, on large images and on bad pairs.

The real pair is Middlebury 2014 "Motorcycle" (D. Scharstein et al., "High-resolution stereo
datasets with subpixel-accurate ground truth", GCPR 2014) as scikit-image ships it inside its
wheel (``skimage.data.stereo_motorcycle``: 741 x 500 px, the benchmark's images down-sampled
4x, rectified, with the ground-truth disparity of the left image; ``inf`` where unknown). Its
calibration at that size: f = 994.978 px, principal point (311.193, 254.877) px in the left
image and 31.086 px further right in the right one, baseline 193.001 mm; a left pixel
(x, y) is seen at (x - d, y) in the right image and ``Z = f B / (d + 31.086)``.

Our rigs share one principal point, so the right image is shifted left by 31 whole pixels
(exact, no resampling): our disparity is then ``d + 31`` and depths are off by the remaining
0.086 px (0.1-0.2 %). The primitives' disparities are compared with the ground truth at the
pixel nearest to each left segment centre (``StereoEdges.pixels``). The pair is also
up-sampled (bicubic) to 1482 x 1000 (1.48 MP) and 6x, cropped to 4000 x 3000, to exercise
the size limits (those have no finer detail than the original).

Synthetic pairs: a plane covered with random polygons seen by a rectified rig, drawn with
exactly Gaussian-blurred edges (each pixel's coverage is the normal CDF of its signed
distance to the polygon's sides, sigma 0.8 px); the right image's polygons are the left
ones moved by the plane's disparity ``d(x, y) = a x + b y + c`` (affine for a plane), so
the true disparity of every left pixel is known exactly.

A second real pair, 1.4 MP as its camera wrote it: Middlebury 2006 "Aloe" (Scharstein & Pal,
CVPR 2007; Hirschmüller & Scharstein, CVPR 2007), 1282 x 1110, rectified, JPEG, as OpenCV's
samples/data ships it (copied from Debian's opencv-doc 4.6.0+dfsg-12 into
tests/data/opencv_samples/aloe; see tests/data/README.md), with its ground truth
``aloeGT.png``: uint8, pixel value = disparity in px (integers 43-211), 0 = unknown (3.5 %).
The scale was checked on the images: of 1605 SIFT matches (ratio test 0.7) on one row (|dy|
< 0.5 px), 1584 have ground truth, and 98.7 % of those are within 1 px of ``GT = dx`` (their
x difference; median GT - dx = -0.19 px); a fit to the 1578 within 2 px of that gives ``GT =
0.996 dx + 0.006``. So the two images share one principal point and any rectified rig with
one K fits: f = 1000 px, B = 0.1 m, the principal point at the centre, depths 0.45-2.5 m
(disparities 40-222 px).
"""

from __future__ import annotations

import argparse
import math

import cv2
import numpy as np
import pytest
from repo_paths import TEST_DATA
from scipy.special import ndtr

from edgeparts.camera import CameraInfo, StereoRig, write_camera_info
from edgeparts.camera.rig import _remap
from edgeparts.edges import (
    EdgeSegments2D,
    StereoSettings,
    detect_segments,
    match_segments,
    stereo_edges,
)
from edgeparts.edges.image import _remap_points
from edgeparts.errors import EdgepartsError, InputError
from edgeparts.io import read_ply
from edgeparts.pipelines.commands import edges as edges_command

# Middlebury 2014 Motorcycle at scikit-image's size (its docstring)
MOTO_F, MOTO_CX, MOTO_CY, MOTO_DOFFS, MOTO_BASELINE = 994.978, 311.193, 254.877, 31.086, 0.193001
MOTO_SHIFT = 31  # whole pixels of the principal point offset, taken out of the right image
MOTO_SETTINGS = StereoSettings(min_depth=1.5, max_depth=8.0)  # the scene is 2.1-5.0 m away

# Middlebury 2006 Aloe as OpenCV's samples/data ships it (tests/data/README.md)
ALOE = TEST_DATA / "opencv_samples" / "aloe"
ALOE_F, ALOE_BASELINE = 1000.0, 0.1  # any rectified rig: the pair has one principal point
ALOE_SETTINGS = StereoSettings(min_depth=0.45, max_depth=2.5)  # 40-222 px; GT 43-211 px

# ------------------------------------------------------------------------ helpers


def _rectified_rig(width: int, height: int, K: np.ndarray, baseline: float) -> StereoRig:
    """A rig whose images are rectified already (identity R, no distortion, shared K)."""
    P = np.c_[K, np.zeros(3)]
    P_right = P.copy()
    P_right[0, 3] = -K[0, 0] * baseline
    return StereoRig(
        CameraInfo(width, height, K, np.zeros(5), R=np.eye(3), P=P, name="left"),
        CameraInfo(width, height, K, np.zeros(5), R=np.eye(3), P=P_right, name="right"),
    )


def _moto_rig(width: int, height: int, scale: float) -> StereoRig:
    """The Motorcycle rig for the images resized by ``scale`` (pixel centres kept, as
    ``cv2.resize`` does: x' = (x + 0.5) scale - 0.5)."""
    f = MOTO_F * scale
    K = np.array(
        [
            [f, 0.0, (MOTO_CX + 0.5) * scale - 0.5],
            [0.0, f, (MOTO_CY + 0.5) * scale - 0.5],
            [0, 0, 1],
        ]
    )
    return _rectified_rig(width, height, K, MOTO_BASELINE)


@pytest.fixture(scope="module")
def motorcycle():
    """(left BGR, right BGR shifted by MOTO_SHIFT px, ground-truth disparity (500, 741))."""
    data = pytest.importorskip("skimage.data")
    left, right, disparity = data.stereo_motorcycle()
    left = np.ascontiguousarray(left[:, :, ::-1])
    right = np.ascontiguousarray(right[:, :, ::-1])
    shifted = np.empty_like(right)
    shifted[:, :-MOTO_SHIFT] = right[:, MOTO_SHIFT:]
    shifted[:, -MOTO_SHIFT:] = right[:, -1:]  # replicated: no artificial edge
    return left, shifted, np.asarray(disparity, dtype=np.float64)


@pytest.fixture(scope="module")
def aloe():
    """(left BGR, right BGR, ground-truth disparity (1110, 1282), NaN where unknown, rig)."""
    left = cv2.imread(str(ALOE / "aloeL.jpg"), cv2.IMREAD_COLOR)
    right = cv2.imread(str(ALOE / "aloeR.jpg"), cv2.IMREAD_COLOR)
    truth = cv2.imread(str(ALOE / "aloeGT.png"), cv2.IMREAD_UNCHANGED)
    assert truth.shape == left.shape[:2] == right.shape[:2] == (1110, 1282)
    h, w = truth.shape
    K = np.array([[ALOE_F, 0.0, (w - 1) / 2], [0.0, ALOE_F, (h - 1) / 2], [0.0, 0.0, 1.0]])
    rig = _rectified_rig(w, h, K, ALOE_BASELINE)
    return left, right, np.where(truth > 0, truth.astype(np.float64), np.nan), rig


def _agreement(edges, disparity: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """|our disparity - ground truth| (original pixels) of the primitives that have ground
    truth at the original pixel nearest to their left segment centre, and that mask."""
    h, w = disparity.shape
    centre = (edges.pixels + 0.5) / scale - 0.5
    ix = np.clip(np.rint(centre).astype(np.int64), 0, [w - 1, h - 1])
    truth = disparity[ix[:, 1], ix[:, 0]]
    known = np.isfinite(truth)
    ours = edges.disparity / scale - MOTO_SHIFT
    return np.abs(ours - truth)[known], known


def _plane_polygons(rng: np.random.Generator, n: int, size: tuple[int, int], radius=(10, 45)):
    """``n`` random convex polygons (pixels of the left image) and their grey levels."""
    w, h = size
    polygons, greys = [], []
    for _ in range(n):
        centre = rng.uniform([0.05 * w, 20], [w - 20, h - 20])
        angles = np.sort(rng.uniform(0.0, 2 * np.pi, rng.integers(3, 7)))
        r = rng.uniform(*radius)
        polygons.append(centre + r * np.stack([np.cos(angles), np.sin(angles)], axis=1))
        greys.append(float(rng.integers(20, 236)))
    return polygons, greys


def _draw(polygons, greys, size, disparity=None, sigma=0.8, background=128.0) -> np.ndarray:
    """uint8 image of the polygons (painter's order) with Gaussian-blurred edges; with
    ``disparity = (a, b, c)`` the polygons are first moved to x - (a x + b y + c)."""
    w, h = size
    image = np.full((h, w), background)
    for poly, grey in zip(polygons, greys, strict=True):
        if disparity is not None:
            a, b, c = disparity
            poly = np.stack([(1 - a) * poly[:, 0] - b * poly[:, 1] - c, poly[:, 1]], axis=1)
        x0, y0 = np.maximum(np.floor(poly.min(axis=0) - 4 * sigma).astype(int), 0)
        x1, y1 = np.minimum(np.ceil(poly.max(axis=0) + 4 * sigma).astype(int) + 1, [w, h])
        if x1 <= x0 or y1 <= y0:
            continue
        ys, xs = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        p, q = poly, np.roll(poly, -1, axis=0)
        turn = np.sign(np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))
        inside = np.full(xs.shape, np.inf)  # signed distance, > 0 inside
        for (px, py), (qx, qy) in zip(p, q, strict=True):
            length = math.hypot(qx - px, qy - py)
            side = turn * ((qx - px) * (ys - py) - (qy - py) * (xs - px)) / length
            inside = np.minimum(inside, side)
        patch = image[y0:y1, x0:x1]
        patch += ndtr(inside / sigma) * (grey - patch)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def _plane_pair(size, n, disparity, seed=0, f=None, baseline=0.1):
    """(left, right, rig) of the polygon plane; ``disparity`` = (a, b, c), pixels."""
    w, h = size
    f = float(max(w, h)) if f is None else f
    polygons, greys = _plane_polygons(np.random.default_rng(seed), n, size)
    left = _draw(polygons, greys, size)
    right = _draw(polygons, greys, size, disparity)
    K = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return left, right, _rectified_rig(w, h, K, baseline)


@pytest.fixture(scope="module")
def small_plane():
    """An 800 x 600 polygon plane at 2-2.7 m (disparity 30-40 px), 200 polygons."""
    disparity = (0.01, 0.005, 30.0)
    left, right, rig = _plane_pair((800, 600), 200, disparity, seed=1, f=800.0)
    return left, right, rig, disparity


# ------------------------------------------------------------------------ the real pair


def test_motorcycle_disparities_agree_with_the_ground_truth(motorcycle):
    left, right, disparity = motorcycle
    rig = _moto_rig(741, 500, 1.0)
    edges = stereo_edges(left, right, rig, MOTO_SETTINGS)
    err, known = _agreement(edges, disparity, 1.0)
    # measured: 761 primitives, 78.4 % with ground truth; of those 90.3 % within 1 px and
    # 91.6 % within 2 px (median 0.157 px): bounds about 5 points below
    assert len(edges) > 600
    assert known.mean() > 0.7
    assert np.mean(err < 1.0) > 0.85
    assert np.mean(err < 2.0) > 0.87
    assert np.median(err) < 0.3
    # and the metric depth follows Z = f B / (d + doffs) to the 0.086 px left in the rig
    h, w = disparity.shape
    ix = np.clip(np.rint(edges.pixels).astype(np.int64), 0, [w - 1, h - 1])
    truth = disparity[ix[:, 1], ix[:, 0]]
    good = np.isfinite(truth) & (np.abs(edges.disparity - MOTO_SHIFT - truth) < 0.5)
    z_true = MOTO_F * MOTO_BASELINE / (truth[good] + MOTO_DOFFS)
    np.testing.assert_allclose(edges.positions[good, 2], z_true, rtol=0.02)


def test_motorcycle_upsampled_to_1_5_megapixels(motorcycle):
    left, right, disparity = motorcycle
    size = (1482, 1000)
    left2 = cv2.resize(left, size, interpolation=cv2.INTER_CUBIC)
    right2 = cv2.resize(right, size, interpolation=cv2.INTER_CUBIC)
    edges = stereo_edges(left2, right2, _moto_rig(*size, 2.0), MOTO_SETTINGS)
    err, known = _agreement(edges, disparity, 2.0)
    # measured: 6884 / 6826 segments (6 side samples each: > 32767 remapped points),
    # 3043 primitives, 82.2 % with ground truth, 90.7 % within 1 px, 92.4 % within 2 px
    assert 6 * min(edges.counts["left"], edges.counts["right"]) > 32767
    assert len(edges) > 2500
    assert known.mean() > 0.7
    assert np.mean(err < 1.0) > 0.85
    assert np.mean(err < 2.0) > 0.87


def test_motorcycle_upsampled_to_4000_by_3000(motorcycle):
    left, right, disparity = motorcycle
    big = (4446, 3000)  # 6x, then the left 4000 columns (both images: still rectified)
    left6 = np.ascontiguousarray(cv2.resize(left, big, interpolation=cv2.INTER_CUBIC)[:, :4000])
    right6 = np.ascontiguousarray(cv2.resize(right, big, interpolation=cv2.INTER_CUBIC)[:, :4000])
    edges = stereo_edges(left6, right6, _moto_rig(4000, 3000, 6.0), MOTO_SETTINGS)
    err, _ = _agreement(edges, disparity, 6.0)
    # measured: 20611 / 21353 segments, 6798 primitives, 84.7 % within 1 original px (the
    # 6x blur makes edges 6 px wide), 85.9 % within 2
    assert len(edges) > 6000
    assert np.mean(err < 1.0) > 0.80
    assert np.mean(err < 2.0) > 0.81


def test_a_swapped_real_pair_is_refused(motorcycle):
    left, right, _ = motorcycle
    rig = _moto_rig(741, 500, 1.0)
    with pytest.raises(InputError, match="look swapped") as info:
        stereo_edges(right, left, rig, MOTO_SETTINGS)
    assert "\n" not in str(info.value)
    # the check can be turned off: then the pair gives few, mostly chance, matches
    unchecked = stereo_edges(
        right, left, rig, StereoSettings(min_depth=1.5, max_depth=8.0, swap_check=False)
    )
    assert len(unchecked) < 0.5 * len(stereo_edges(left, right, rig, MOTO_SETTINGS))


def test_real_images_of_the_wrong_size_are_refused(motorcycle):
    left, right, _ = motorcycle
    rig = _moto_rig(741, 500, 1.0)
    with pytest.raises(InputError, match=r"right image to be 741x500 as in its camera_info"):
        stereo_edges(left, right[:, :-1], rig)
    with pytest.raises(InputError, match=r"left image to be 741x500 .* got 1482x1000"):
        stereo_edges(cv2.resize(left, (1482, 1000)), right, rig)


def test_aloe_1_4_megapixels_agrees_with_the_ground_truth(aloe):
    left, right, disparity, rig = aloe
    edges = stereo_edges(left, right, rig, ALOE_SETTINGS)
    h, w = disparity.shape
    ix = np.clip(np.rint(edges.pixels).astype(np.int64), 0, [w - 1, h - 1])
    truth = disparity[ix[:, 1], ix[:, 0]]
    known = np.isfinite(truth)
    signed = (edges.disparity - truth)[known]
    err = np.abs(signed)
    # measured (OpenCV 5.1.0, numba 0.68.1): 5393 / 5616 segments, 1581 primitives, 96.3 % with
    # ground truth; of those 80.8 % within 1 px, 84.2 % within 2 px, median 0.391 px (the
    # ground truth is whole pixels: |uniform(-0.5, 0.5)| alone has a median of 0.25). 15 %
    # are off by > 5 px, 64 % of those on the background cloth, whose print repeats every
    # 139 px along the rows, inside the disparity range. Bounds 4 points below: with 1522
    # primitives a share's binomial standard deviation is 0.9 points, so a JPEG decoder or
    # OpenCV version that moves a few segments cannot fail them, a broken matcher does.
    assert edges.counts["left"] > 4500
    assert len(edges) > 1300
    assert known.mean() > 0.9
    assert np.mean(err < 2.0) > 0.80
    assert np.mean(err < 1.0) > 0.77
    assert np.median(err) < 0.5
    # our disparities are 0.2-0.5 px above the ground truth (SIFT matches are too): the
    # ground truth is 0.996-0.998 times the x difference in these images
    assert 0.0 < np.median(signed) < 0.6
    # the depth is f B / d for the rig given
    good = known & (np.abs(edges.disparity - truth) < 1.0)
    z_true = ALOE_F * ALOE_BASELINE / truth[good]
    np.testing.assert_allclose(edges.positions[good, 2], z_true, rtol=0.03)


def test_aloe_swapped_is_refused_by_the_library_and_the_command(aloe, tmp_path, capsys):
    left, right, _, rig = aloe
    with pytest.raises(InputError, match="look swapped") as info:
        stereo_edges(right, left, rig, ALOE_SETTINGS)
    assert "\n" not in str(info.value)
    # the command, on the JPEG files themselves, with camera_info files of the rig
    write_camera_info(tmp_path / "left.yaml", rig.left)
    write_camera_info(tmp_path / "right.yaml", rig.right)
    argv = [
        str(ALOE / "aloeR.jpg"), str(ALOE / "aloeL.jpg"),
        "--left-info", str(tmp_path / "left.yaml"), "--right-info", str(tmp_path / "right.yaml"),
        "-o", str(tmp_path / "aloe.ply"), "--preview", str(tmp_path / "aloe.png"),
        "--min-depth", "0.45", "--max-depth", "2.5",
    ]  # fmt: skip
    assert _cli(argv) == 2
    out = capsys.readouterr().out
    assert "look swapped" in out
    assert str(ALOE / "aloeR.jpg") in out
    assert out.count("\n") == 1
    assert not (tmp_path / "aloe.ply").exists()
    assert not (tmp_path / "aloe.png").exists()
    argv[0], argv[1] = argv[1], argv[0]
    assert _cli(argv) == 0
    vertices = read_ply(tmp_path / "aloe.ply")
    n = len(vertices["z"])
    assert n > 1300
    assert f", {n} primitives" in capsys.readouterr().out
    assert (vertices["z"] > 0.45 - 1e-6).all()  # the depth range asked for
    assert (vertices["z"] < 2.5 + 1e-6).all()
    assert cv2.imread(str(tmp_path / "aloe.png")).shape == (1110, 1282, 3)


# ------------------------------------------------------------------------ large synthetic


def test_a_4000_by_3000_pair_with_many_edges_keeps_its_accuracy():
    disparity = (0.01, 0.005, 120.0)  # 120-175 px: 1.7-2.5 m at f 3000 px, B 0.1 m
    left, right, rig = _plane_pair((4000, 3000), 3000, disparity, seed=0, f=3000.0)
    edges = stereo_edges(left, right, rig, StereoSettings(min_depth=1.0, max_depth=4.0))
    a, b, c = disparity
    truth = a * edges.pixels[:, 0] + b * edges.pixels[:, 1] + c
    err = np.abs(edges.disparity - truth)
    # measured: 23031 / 22821 segments, 16503 primitives; median error 0.0046 px,
    # 98 % within 0.1 px, 99.98 % within 1 px
    assert min(edges.counts["left"], edges.counts["right"]) > 20000
    assert len(edges) > 14000
    assert np.median(err) < 0.01
    assert np.mean(err < 0.1) > 0.95
    assert np.mean(err < 1.0) > 0.99
    # the 3D points lie on the plane 1 / Z = (a x' + b y' + c) / (f B), x' = f X / Z + cx
    z = edges.positions[:, 2]
    u = rig.fx * edges.positions[:, 0] / z + rig.cx
    v = rig.fy * edges.positions[:, 1] / z + rig.cy
    plane_z = rig.fx * rig.baseline / (a * u + b * v + c)
    assert np.median(np.abs(z - plane_z) / plane_z) < 1e-4


def test_a_swapped_synthetic_pair_is_refused(small_plane):
    left, right, rig, _ = small_plane
    settings = StereoSettings(min_depth=1.0, max_depth=5.0)
    assert len(stereo_edges(left, right, rig, settings)) > 300
    with pytest.raises(InputError, match="look swapped"):
        stereo_edges(right, left, rig, settings)


def _one_segment(x: float, polarity: int) -> EdgeSegments2D:
    """One vertical segment at (x, 50) of a 100 x 100 image."""
    return EdgeSegments2D(
        positions=np.array([[x, 50.0]]),
        directions=np.array([[0.0, 1.0]]),
        polarity=np.array([polarity]),
        contrast=np.array([10.0]),
        colours=np.full((1, 2, 3), 100.0),
        length=np.array([8.0]),
        residual=np.array([0.01]),
        curvature=np.zeros(1),
        counts=np.array([8]),
        chain=np.zeros(1, np.int64),
        image_size=(100, 100),
    )


def test_matching_when_no_candidate_is_valid_gives_no_match(small_plane):
    # the bug this guards: candidates of which none was valid raised an IndexError
    left = _one_segment(60.25, 1)
    same = match_segments(left, _one_segment(40.0, 1), (10.0, 30.0))
    assert len(same) == 1
    assert same.disparity[0] == pytest.approx(20.25)
    assert len(match_segments(left, _one_segment(40.0, -1), (10.0, 30.0))) == 0  # polarity
    assert len(match_segments(left, _one_segment(40.0, 1), (25.0, 30.0))) == 0  # range
    assert len(match_segments(_one_segment(40.0, 1), left, (10.0, 30.0))) == 0  # exchanged
    # on a real-sized pair: the exchanged images give few, chance, matches
    a, b = detect_segments(small_plane[0]), detect_segments(small_plane[1])
    forward = len(match_segments(a, b, (10.0, 50.0)))
    assert forward > 300
    assert len(match_segments(b, a, (10.0, 50.0))) < 0.1 * forward


def test_a_mismatched_pair_is_refused(small_plane):
    left, right, rig, _ = small_plane
    with pytest.raises(InputError, match="right image to be 800x600 as in its camera_info"):
        stereo_edges(left, right[:-2], rig)
    with pytest.raises(InputError, match=r"left image to be 800x600 .*, got 600x800"):
        stereo_edges(np.ascontiguousarray(left.T), right, rig)


# ------------------------------------------------------------------------ the command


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
def plane_files(tmp_path, small_plane):
    left, right, rig, _ = small_plane
    cv2.imwrite(str(tmp_path / "left.png"), left)
    cv2.imwrite(str(tmp_path / "right.png"), right)
    write_camera_info(tmp_path / "left.yaml", rig.left)
    write_camera_info(tmp_path / "right.yaml", rig.right)
    return tmp_path


def _argv(d, left="left.png", right="right.png", left_info="left.yaml", right_info="right.yaml"):
    return [
        str(d / left),
        str(d / right),
        "--left-info",
        str(d / left_info),
        "--right-info",
        str(d / right_info),
        "-o",
        str(d / "out.ply"),
        "--preview",
        str(d / "preview.png"),
        "--min-depth",
        "1",
        "--max-depth",
        "5",
    ]


def test_cli_runs_on_the_pair_and_refuses_it_swapped(plane_files, capsys):
    d = plane_files
    assert _cli(_argv(d)) == 0
    assert "primitives" in capsys.readouterr().out
    (d / "out.ply").unlink()
    (d / "preview.png").unlink()
    assert _cli(_argv(d, left="right.png", right="left.png")) == 2
    out = capsys.readouterr().out
    assert "look swapped" in out
    assert str(d / "right.png") in out
    assert out.count("\n") == 1
    assert not (d / "out.ply").exists()
    assert not (d / "preview.png").exists()


@pytest.mark.parametrize("case", ["right image size", "both images", "camera_info sizes"])
def test_cli_refuses_images_that_do_not_match_the_calibration(plane_files, capsys, case):
    d = plane_files
    left = cv2.imread(str(d / "left.png"), cv2.IMREAD_UNCHANGED)
    if case == "right image size":
        cv2.imwrite(str(d / "other.png"), left[:, :700])
        argv, match = _argv(d, right="other.png"), "right image"
        expected = "to be 800x600 as in its camera_info, got 700x600"
    elif case == "both images":
        cv2.imwrite(str(d / "big.png"), cv2.resize(left, (1600, 1200)))
        argv, match = _argv(d, left="big.png", right="big.png"), "left image"
        expected = "to be 800x600 as in its camera_info, got 1600x1200"
    else:
        info = CameraInfo(640, 480, np.diag([800.0, 800.0, 1.0]), name="small")
        write_camera_info(d / "small.yaml", info)
        argv, match = _argv(d, right_info="small.yaml"), "do not form a stereo rig"
        expected = "same image size, got 800x600 and 640x480"
    assert _cli(argv) == 2
    out = capsys.readouterr().out
    assert match in out
    assert expected in out
    assert out.count("\n") == 1
    assert not (d / "out.ply").exists()


# ------------------------------------------------------------------------ cv2.remap limits


def _bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray, border: str) -> np.ndarray:
    """Reference bilinear samples of a float image (``cv2.remap`` of OpenCV 5 interpolates
    float32 images at the exact float32 coordinates); ``border`` "replicate" or "zero"."""
    h, w = image.shape[:2]
    xq = np.asarray(x, np.float32).astype(np.float64)
    yq = np.asarray(y, np.float32).astype(np.float64)
    x0, y0 = np.floor(xq).astype(np.int64), np.floor(yq).astype(np.int64)
    fx, fy = xq - x0, yq - y0
    out = np.zeros(xq.shape + image.shape[2:])
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            xi, yi = x0 + dx, y0 + dy
            inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            value = image[np.clip(yi, 0, h - 1), np.clip(xi, 0, w - 1)].astype(np.float64)
            if border == "zero":
                value = np.where(inside.reshape(inside.shape + (1,) * (image.ndim - 2)), value, 0)
            out += (wx * wy).reshape(wx.shape + (1,) * (image.ndim - 2)) * value
    return out


def test_remap_points_equals_one_remap_call_below_the_limit():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (120, 200, 3), dtype=np.uint8)
    x = rng.uniform(-5, 205, 30000).astype(np.float32)
    y = rng.uniform(-5, 125, 30000).astype(np.float32)
    direct = cv2.remap(
        image, x[None], y[None], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).reshape(-1, 3)
    np.testing.assert_array_equal(_remap_points(image, x, y), direct)
    # a grey image gives (n,); the source tiled (as for an image over 32766 px) is the same
    grey = image[:, :, 0].copy()
    direct_grey = cv2.remap(grey, x[None], y[None], cv2.INTER_LINEAR, borderMode=1)[0]
    np.testing.assert_array_equal(_remap_points(grey, x, y), direct_grey)
    np.testing.assert_array_equal(_remap_points(image, x, y, limit=37), direct)
    assert _remap_points(image, x[:0], y[:0]).shape == (0, 3)


def test_remap_points_samples_more_than_32767_points_and_wide_images():
    rng = np.random.default_rng(1)
    image = rng.uniform(0, 255, (300, 400)).astype(np.float32)
    n = 250_000
    x = rng.uniform(-3, 403, n).astype(np.float32)
    y = rng.uniform(-3, 303, n).astype(np.float32)
    with pytest.raises(cv2.error):  # the limit this works around
        cv2.remap(image, x[None], y[None], cv2.INTER_LINEAR)
    got = _remap_points(image, x, y)
    assert got.shape == (n,)
    np.testing.assert_allclose(got, _bilinear(image, x, y, "replicate"), atol=1e-3)
    # an image wider than cv2.remap takes at all
    wide = rng.uniform(0, 255, (3, 40000)).astype(np.float32)
    xw = rng.uniform(-2, 40002, 50000).astype(np.float32)
    yw = rng.uniform(-1, 3, 50000).astype(np.float32)
    np.testing.assert_allclose(
        _remap_points(wide, xw, yw), _bilinear(wide, xw, yw, "replicate"), atol=1e-3
    )


def test_dense_remap_in_parts_equals_one_call():
    rng = np.random.default_rng(2)
    src = rng.integers(0, 65535, (90, 130, 3), dtype=np.uint16)
    ys, xs = np.mgrid[0:70, 0:110].astype(np.float32)
    mx = (1.1 * xs + 0.07 * ys - 4.3).astype(np.float32)
    my = (0.05 * xs + 1.2 * ys - 2.2).astype(np.float32)
    direct = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    for limit in (200, 40, 17):
        np.testing.assert_array_equal(_remap(src, mx, my, limit=limit), direct)
    one = src[:, :, :1]
    np.testing.assert_array_equal(_remap(one, mx, my, limit=17)[..., 0], direct[..., 0])


def test_rectifying_images_wider_than_32767_pixels():
    w, h = 33000, 8
    K = np.array([[20000.0, 0.0, (w - 1) / 2], [0.0, 20000.0, (h - 1) / 2], [0.0, 0.0, 1.0]])
    left2right = np.eye(4)
    left2right[0, 3] = -0.1
    D = np.array([0.01, 0.0, 0.0, 0.0, 0.0])
    rig = StereoRig.from_calibration(K, D, K, np.zeros(5), left2right, w, h)
    rng = np.random.default_rng(3)
    left = rng.uniform(0, 1, (h, w)).astype(np.float32)
    pair = rig.rectify(left, left)
    mx, my, _ = rig._maps[0]
    assert pair.left.shape == (h, w)
    np.testing.assert_allclose(pair.left, _bilinear(left, mx, my, "zero"), atol=1e-4)
