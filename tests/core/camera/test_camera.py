"""edgeparts.camera: projection vs OpenCV, stereo rectification, ROS and OpenCV files."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest
import yaml

from edgeparts.camera import (
    CameraInfo,
    DistortionModel,
    RectifiedPair,
    StereoRig,
    camera_info_from_dict,
    camera_info_to_dict,
    read_camera_info,
    read_opencv_stereo,
    write_camera_info,
)
from edgeparts.errors import FileFormatError, InputError
from edgeparts.geometry import invert_transforms, matrix_from_rotvec

W, H = 640, 480
K1 = np.array([[520.3, 0.0, 321.7], [0.0, 522.1, 239.2], [0.0, 0.0, 1.0]])
K2 = np.array([[515.8, 0.0, 318.4], [0.0, 516.9, 242.6], [0.0, 0.0, 1.0]])
D_PLUMB = np.array([-0.12, 0.05, 0.0011, -0.0007, -0.01])
D_RATIONAL = np.array([0.3, -0.1, 0.001, -0.0005, 0.02, 0.5, -0.05, 0.05])
BASELINE = 0.09


def verged_left2right(angle_deg: float = 4.0) -> np.ndarray:
    """Right camera 90 mm to the right (plus a little y, z), turned towards the left one."""
    right2left = np.eye(4)
    right2left[:3, :3] = matrix_from_rotvec(np.deg2rad([0.3, -angle_deg, 0.5]))
    right2left[:3, 3] = [BASELINE, 0.001, -0.002]
    return invert_transforms(right2left[None])[0]


@pytest.fixture(scope="module")
def rig() -> StereoRig:
    D2 = np.array([-0.10, 0.04, -0.0008, 0.0004, 0.0])
    return StereoRig.from_calibration(K1, D_PLUMB, K2, D2, verged_left2right(), W, H)


def edited(M: np.ndarray, index: tuple[int, int], value: float) -> np.ndarray:
    out = M.copy()
    out[index] = value
    return out


def points_in_front(rng: np.random.Generator, n: int = 200) -> np.ndarray:
    """Points in the left optical frame, 0.35-1.2 m away, inside both fields of view."""
    z = rng.uniform(0.35, 1.2, n)
    xy = rng.uniform(-0.25, 0.25, (n, 2)) * z[:, None]
    return np.column_stack([xy, z])


def to_right(left2right: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ left2right[:3, :3].T + left2right[:3, 3]


# ----------------------------------------------------------------------------- CameraInfo


def test_camera_info_defaults_are_an_undistorted_rectified_camera():
    cam = CameraInfo(W, H, K1)
    assert cam.distortion_model is DistortionModel.PLUMB_BOB
    np.testing.assert_array_equal(cam.D, np.zeros(5))
    np.testing.assert_array_equal(cam.R, np.eye(3))
    np.testing.assert_array_equal(cam.P, np.hstack([K1, np.zeros((3, 1))]))
    assert cam.is_rectified
    for arr in (cam.K, cam.D, cam.R, cam.P):
        assert arr.dtype == np.float64
        assert not arr.flags.writeable


def test_short_distortion_is_zero_padded_and_inputs_are_copied():
    K = K1.copy()
    cam = CameraInfo(W, H, K, [0.1, -0.2, 0.0, 0.0], "rational_polynomial")
    np.testing.assert_array_equal(cam.D, [0.1, -0.2, 0, 0, 0, 0, 0, 0])
    assert cam.distortion_model is DistortionModel.RATIONAL_POLYNOMIAL
    assert not cam.is_rectified
    K[0, 0] = 1.0
    assert cam.K[0, 0] == K1[0, 0]


def test_is_rectified_needs_zero_distortion_identity_rotation_and_P_equal_to_K():
    assert CameraInfo(W, H, K1, P=np.hstack([K1, [[-45.0], [0.0], [0.0]]])).is_rectified
    assert not CameraInfo(W, H, K1, [1e-3]).is_rectified
    assert not CameraInfo(W, H, K1, R=matrix_from_rotvec(np.array([0, 0.01, 0]))).is_rectified
    assert not CameraInfo(W, H, K1, P=np.hstack([K2, np.zeros((3, 1))])).is_rectified


def test_unknown_distortion_model_lists_the_valid_ones():
    with pytest.raises(InputError, match="'plumb_bob', 'rational_polynomial'"):
        CameraInfo(W, H, K1, distortion_model="equidistant")
    with pytest.raises(InputError, match="valid models are 'plumb_bob'"):
        DistortionModel.parse("fisheye")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"width": 0}, "width to be a positive integer"),
        ({"height": 480.0}, "height to be a positive integer"),
        ({"K": K1 * [[1], [1], [-1]]}, r"Expected K to be \[\[fx, 0, cx\]"),
        ({"K": edited(K1, (0, 1), 0.5)}, "no skew"),
        ({"K": K1 * [[-1], [1], [1]]}, "fx, fy > 0"),
        ({"K": np.eye(4)}, r"K to hold 9 numbers \(3x3\), got 16"),
        ({"K": edited(K1, (0, 0), np.nan)}, "K to be finite"),
        ({"D": np.zeros(6)}, "at most 5 coefficients for plumb_bob, got 6"),
        ({"D": ["a"]}, "Expected D to be numbers"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "R to be a rotation matrix"),
        ({"R": 2 * np.eye(3)}, "R to be a rotation matrix"),
        ({"P": np.eye(3)}, r"P to hold 12 numbers \(3x4\)"),
        ({"P": np.zeros((3, 4))}, "left 3x3 block of P"),
        ({"name": 3}, "camera name to be a string"),
    ],
)
def test_camera_info_rejects_bad_fields(kwargs, match):
    args = {"width": W, "height": H, "K": K1, **kwargs}
    with pytest.raises(InputError, match=match):
        CameraInfo(**args)


@pytest.mark.parametrize(
    ("model", "D"), [("plumb_bob", D_PLUMB), ("rational_polynomial", D_RATIONAL)]
)
def test_project_matches_opencv(model, D):
    rng = np.random.default_rng(0)
    cam = CameraInfo(W, H, K1, D, model)
    points = points_in_front(rng, 500)
    expected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K1, D)
    uv = cam.project(points)
    assert uv.shape == (500, 2)
    np.testing.assert_allclose(uv, expected.reshape(-1, 2), rtol=0, atol=1e-9)


def test_project_returns_nan_behind_the_camera_and_validates():
    cam = CameraInfo(W, H, K1, D_PLUMB)
    uv = cam.project([[0.1, 0.0, 1.0], [0.1, 0.0, 0.0], [0.0, 0.0, -1.0]])
    assert np.isfinite(uv[0]).all()
    assert np.isnan(uv[1:]).all()
    assert cam.project(np.zeros((0, 3))).shape == (0, 2)
    with pytest.raises(InputError, match=r"points with shape \(n, 3\), got \(3,\)"):
        cam.project([0.0, 0.0, 1.0])
    with pytest.raises(InputError, match="finite, got NaN or infinity at row 1"):
        cam.project([[0, 0, 1], [np.nan, 0, 1]])


@pytest.mark.parametrize(
    ("model", "D"), [("plumb_bob", D_PLUMB), ("rational_polynomial", D_RATIONAL)]
)
def test_undistort_inverts_project_and_agrees_with_opencv(model, D):
    rng = np.random.default_rng(1)
    cam = CameraInfo(W, H, K1, D, model)
    points = points_in_front(rng, 500)
    uv = cam.project(points)
    xy = cam.undistort_pixels(uv)
    np.testing.assert_allclose(xy, points[:, :2] / points[:, 2:], rtol=0, atol=1e-12)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    ref = cv2.undistortPoints(uv.reshape(-1, 1, 2), K1, D, criteria=criteria).reshape(-1, 2)
    np.testing.assert_allclose(xy, ref, rtol=0, atol=1e-10)


def test_undistort_without_distortion_is_the_inverse_of_K():
    cam = CameraInfo(W, H, K1)
    uv = np.array([[K1[0, 2], K1[1, 2]], [K1[0, 2] + K1[0, 0], K1[1, 2] - 2 * K1[1, 1]]])
    np.testing.assert_allclose(cam.undistort_pixels(uv), [[0, 0], [1, -2]], atol=1e-15)
    with pytest.raises(InputError, match=r"pixels with shape \(n, 2\)"):
        cam.undistort_pixels(np.zeros((4, 3)))


def test_normalised_rays_do_not_depend_on_the_image_scale():
    """Binning: half the image size and half of K's first two rows see the same rays."""
    rng = np.random.default_rng(2)
    full = CameraInfo(W, H, K1, D_PLUMB)
    scale = np.diag([0.5, 0.5, 1.0])
    half = CameraInfo(W // 2, H // 2, scale @ K1, D_PLUMB)
    points = points_in_front(rng)
    np.testing.assert_allclose(half.project(points), 0.5 * full.project(points), atol=1e-10)
    uv = full.project(points)
    np.testing.assert_allclose(
        half.undistort_pixels(0.5 * uv), full.undistort_pixels(uv), rtol=0, atol=1e-12
    )


def test_project_is_invariant_to_scaling_the_points_along_their_rays():
    rng = np.random.default_rng(3)
    cam = CameraInfo(W, H, K1, D_RATIONAL, "rational_polynomial")
    points = points_in_front(rng)
    np.testing.assert_allclose(cam.project(points * 2.5), cam.project(points), atol=1e-10)


def test_check_image_names_the_image_and_both_sizes():
    cam = CameraInfo(W, H, K1)
    image = np.zeros((H, W, 3), np.uint8)
    assert cam.check_image(image) is image
    assert cam.check_image(np.zeros((H, W))).shape == (H, W)
    msg = "Expected the left image to be 640x480 as in its camera_info, got 320x240."
    with pytest.raises(InputError, match=re.escape(msg)):
        cam.check_image(np.zeros((240, 320)), "left image")
    with pytest.raises(InputError, match=r"shape \(height, width\)"):
        cam.check_image(np.zeros(W))
    with pytest.raises(InputError, match="dtype <U1"):
        cam.check_image(np.full((H, W), "a"))


# ----------------------------------------------------------------------------- stereo


def test_from_calibration_fills_R_and_P_in_the_ros_convention(rig):
    L, R = rig.left, rig.right
    assert (L.name, R.name) == ("left", "right")
    np.testing.assert_array_equal(L.P[:, 3], 0.0)
    assert R.P[0, 3] == pytest.approx(-rig.fx * rig.baseline, rel=1e-12)
    assert R.P[1, 3] == 0.0
    assert R.P[2, 3] == 0.0
    for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)):
        assert L.P[i, j] == R.P[i, j]
    assert (rig.fx, rig.fy, rig.cx, rig.cy) == (L.P[0, 0], L.P[1, 1], L.P[0, 2], L.P[1, 2])
    # The rectified baseline is the distance between the camera centres.
    left2right = verged_left2right()
    centre = -left2right[:3, :3].T @ left2right[:3, 3]
    assert rig.baseline == pytest.approx(np.linalg.norm(centre), rel=1e-12)
    assert rig.baseline == pytest.approx(BASELINE, rel=1e-3)
    assert rig.size == (W, H)
    np.testing.assert_allclose(rig.left2right, left2right, atol=1e-12)
    np.testing.assert_array_equal(rig.rect2left[:3, :3], L.R.T)
    np.testing.assert_array_equal(rig.rect2left[3], [0, 0, 0, 1])
    assert "baseline=0.09" in repr(rig)


def test_rectify_pixels_matches_opencv(rig):
    rng = np.random.default_rng(4)
    uv = rig.left.project(points_in_front(rng))
    ref = cv2.undistortPoints(
        uv.reshape(-1, 1, 2),
        rig.left.K,
        rig.left.D,
        R=rig.left.R,
        P=rig.left.P,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12),
    ).reshape(-1, 2)
    np.testing.assert_allclose(rig.left.rectify_pixels(uv), ref, rtol=0, atol=1e-8)


def test_rectified_points_share_rows_and_triangulate_back(rig):
    rng = np.random.default_rng(5)
    points = points_in_front(rng, 300)
    raw_left = rig.left.project(points)
    raw_right = rig.right.project(to_right(verged_left2right(), points))
    left = rig.left.rectify_pixels(raw_left)
    right = rig.right.rectify_pixels(raw_right)
    assert np.abs(left[:, 1] - right[:, 1]).max() < 1e-3
    disparity = left[:, 0] - right[:, 0]
    rectified = rig.triangulate(left, disparity)
    assert rectified.shape == (300, 3)
    in_left = rectified @ rig.rect2left[:3, :3].T + rig.rect2left[:3, 3]
    assert np.abs(in_left - points).max() < 1e-6
    # The same through OpenCV's linear triangulation with the two P.
    X = cv2.triangulatePoints(rig.left.P, rig.right.P, left.T.copy(), right.T.copy())
    np.testing.assert_allclose(rectified, (X[:3] / X[3]).T, atol=1e-9)


def test_triangulate_uses_fx_over_fy_for_y():
    P = np.array([[500.0, 0, 320, 0], [0, 400.0, 240, 0], [0, 0, 1, 0]])
    Pr = P.copy()
    Pr[0, 3] = -500.0 * 0.1
    rig = StereoRig(CameraInfo(W, H, P[:, :3], P=P), CameraInfo(W, H, P[:, :3], P=Pr))
    point = np.array([[0.05, -0.02, 0.8]])
    u, v = 500 * point[0, 0] / 0.8 + 320, 400 * point[0, 1] / 0.8 + 240
    d = 500 * 0.1 / 0.8
    np.testing.assert_allclose(rig.triangulate([[u, v]], [d]), point, atol=1e-14)


def test_triangulate_rejects_bad_disparity(rig):
    with pytest.raises(InputError, match=r"disparity > 0 \(pixels\), got 0.0 at row 1"):
        rig.triangulate([[300, 200], [310, 210]], [5.0, 0.0])
    with pytest.raises(InputError, match="at row 0"):
        rig.triangulate([[300, 200]], [-2.0])
    with pytest.raises(InputError, match=r"disparity with shape \(2,\)"):
        rig.triangulate([[300, 200], [310, 210]], [5.0])


def texture(points: np.ndarray) -> np.ndarray:
    """A smooth pattern on the plane z = const of the left frame (values in [0, 1])."""
    return 0.5 + 0.5 * np.sin(2 * np.pi * points[:, 0] / 0.02) * np.cos(
        2 * np.pi * points[:, 1] / 0.015
    )


def render_plane(rays_left: np.ndarray, origin: np.ndarray, depth: float = 0.5) -> np.ndarray:
    """Intersect rays (n, 3) of the left frame from ``origin`` with z = depth; texture them."""
    s = (depth - origin[2]) / rays_left[:, 2]
    return texture(origin + s[:, None] * rays_left)


def pixel_grid(width: int, height: int) -> np.ndarray:
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    return np.column_stack([u.ravel(), v.ravel()])


def render_raw(cam: CameraInfo, cam2left: np.ndarray) -> np.ndarray:
    xy = cam.undistort_pixels(pixel_grid(cam.width, cam.height))
    rays = np.column_stack([xy, np.ones(len(xy))]) @ cam2left[:3, :3].T
    return render_plane(rays, cam2left[:3, 3]).reshape(cam.height, cam.width)


def render_rectified(cam: CameraInfo, cam2left: np.ndarray) -> np.ndarray:
    uv = pixel_grid(cam.width, cam.height)
    P = cam.P
    rays = np.column_stack(
        [(uv[:, 0] - P[0, 2]) / P[0, 0], (uv[:, 1] - P[1, 2]) / P[1, 1], np.ones(len(uv))]
    )
    rays = rays @ cam.R @ cam2left[:3, :3].T  # rectified -> camera -> left
    return render_plane(rays, cam2left[:3, 3]).reshape(cam.height, cam.width)


def test_rectify_images_of_a_textured_plane():
    left2right = verged_left2right()
    rig = StereoRig.from_calibration(
        K1, D_PLUMB, K2, D_PLUMB, left2right, W, H, alpha=1.0, names=("l", "r")
    )
    right2left = invert_transforms(left2right[None])[0]
    raw = (
        render_raw(rig.left, np.eye(4)).astype(np.float32),
        render_raw(rig.right, right2left).astype(np.float32),
    )
    pair = rig.rectify(*raw)
    assert isinstance(pair, RectifiedPair)
    expected = (render_rectified(rig.left, np.eye(4)), render_rectified(rig.right, right2left))
    for image, valid, truth in zip(
        (pair.left, pair.right), (pair.valid_left, pair.valid_right), expected, strict=True
    ):
        assert image.shape == (H, W)
        assert image.dtype == np.float32
        assert valid.shape == (H, W)
        assert valid.dtype == np.bool_
        assert not image.flags.writeable
        # alpha = 1 keeps every raw pixel, so the rectified image has an invalid border.
        assert 0.6 < valid.mean() < 0.999
        assert not valid[0].all() or not valid[-1].all() or not valid[:, 0].all()
        inner = cv2.erode(valid.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        error = np.abs(image - truth)[inner]
        assert np.median(error) < 0.005
        assert error.max() < 0.03


def test_valid_masks_agree_with_remapping_an_all_white_image(rig):
    # A rig with alpha = 1 so that part of each rectified image sees nothing.
    wide = StereoRig.from_calibration(
        K1, D_PLUMB, K2, D_PLUMB, verged_left2right(), W, H, alpha=1.0
    )
    white = np.full((H, W), 255, np.uint8)
    pair = wide.rectify(white, np.dstack([white, white, white]))
    assert pair.right.shape == (H, W, 3)
    assert pair.right.dtype == np.uint8
    for image, valid in ((pair.left, pair.valid_left), (pair.right[..., 1], pair.valid_right)):
        assert (image[valid] == 255).all()
        assert (~valid).any()
        assert (image[~valid] < 255).mean() > 0.99


def test_rectify_keeps_dtype_and_channels(rig):
    rng = np.random.default_rng(6)
    for image in (
        rng.integers(0, 65535, (H, W), dtype=np.uint16),
        rng.random((H, W, 1)),
        rng.integers(0, 255, (H, W, 4), dtype=np.uint8),
    ):
        pair = rig.rectify(image, image)
        assert pair.left.shape == image.shape
        assert pair.left.dtype == image.dtype
        np.testing.assert_array_equal(pair.left, rig.rectify(image, image).left)
    with pytest.raises(InputError, match="Cannot rectify an image of dtype int64"):
        rig.rectify(np.zeros((H, W), np.int64), np.zeros((H, W), np.int64))


def test_rectify_checks_image_sizes(rig):
    small, full = np.zeros((240, 320), np.uint8), np.zeros((H, W), np.uint8)
    msg = "Expected the left image to be 640x480 as in its camera_info, got 320x240."
    with pytest.raises(InputError, match=re.escape(msg)):
        rig.rectify(small, full)
    with pytest.raises(InputError, match="right image to be 640x480"):
        rig.rectify(full, small)


def test_already_rectified_images_pass_through_unchanged(rig):
    rectified = rig.rectified()
    assert rectified.left.is_rectified
    assert rectified.right.is_rectified
    assert rectified.baseline == rig.baseline
    np.testing.assert_array_equal(rectified.right.P, rig.right.P)
    np.testing.assert_allclose(rectified.rect2left, np.eye(4))
    rng = np.random.default_rng(7)
    left = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    right = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    pair = rectified.rectify(left, right)
    assert np.shares_memory(pair.left, left)
    np.testing.assert_array_equal(pair.right, right)
    assert pair.valid_left.all()
    assert pair.valid_right.all()
    left[0, 0] = 0  # the caller's array stays writeable
    # Rectifying the raw images with the raw rig gives what the rectified rig sees.
    points = points_in_front(rng)
    uv = rig.left.rectify_pixels(rig.left.project(points))
    np.testing.assert_allclose(rectified.left.project(points @ rig.left.R.T), uv, atol=1e-8)


def test_rig_from_two_camera_info_files_is_the_same_rig(rig, tmp_path):
    write_camera_info(tmp_path / "left.yaml", rig.left)
    write_camera_info(tmp_path / "right.yaml", rig.right)
    again = StereoRig(
        read_camera_info(tmp_path / "left.yaml"), read_camera_info(tmp_path / "right.yaml")
    )
    assert again.baseline == rig.baseline
    np.testing.assert_array_equal(again.left2right, rig.left2right)
    image = np.random.default_rng(8).integers(0, 255, (H, W), dtype=np.uint8)
    np.testing.assert_array_equal(
        again.rectify(image, image).right, rig.rectify(image, image).right
    )


def test_stereo_rig_rejects_inconsistent_cameras(rig):
    L, R = rig.left, rig.right

    def with_P(cam: CameraInfo, P: np.ndarray, width: int = W) -> CameraInfo:
        return CameraInfo(width, cam.height, cam.K, cam.D, cam.distortion_model, cam.R, P)

    shifted = R.P.copy()
    shifted[0, 2] += 0.5
    with pytest.raises(InputError, match="share fx, fy, cx, cy"):
        StereoRig(L, with_P(R, shifted))
    positive = R.P.copy()
    positive[0, 3] *= -1
    with pytest.raises(InputError, match="Tx < 0"):
        StereoRig(L, with_P(R, positive))
    vertical = R.P.copy()
    vertical[1, 3] = 5.0
    with pytest.raises(InputError, match=r"\(Tx, Ty, Tz\) = \(-fx \* baseline, 0, 0\)"):
        StereoRig(L, with_P(R, vertical))
    with pytest.raises(InputError, match="left P to have a zero last column"):
        StereoRig(R, R)
    with pytest.raises(InputError, match="same image size, got 640x480 and 320x480"):
        StereoRig(L, with_P(R, R.P, width=320))
    with pytest.raises(InputError, match="right camera of a StereoRig to be a CameraInfo"):
        StereoRig(L, "right.yaml")  # type: ignore[arg-type]


def test_from_calibration_rejects_bad_rigs():
    left2right = verged_left2right()
    with pytest.raises(InputError, match="non-zero translation"):
        StereoRig.from_calibration(K1, D_PLUMB, K2, D_PLUMB, np.eye(4), W, H)
    vertical = np.eye(4)
    vertical[:3, 3] = [0.0, -BASELINE, 0.0]
    with pytest.raises(InputError, match="horizontal stereo rig"):
        StereoRig.from_calibration(K1, D_PLUMB, K2, D_PLUMB, vertical, W, H)
    with pytest.raises(InputError, match="alpha to be -1 or in"):
        StereoRig.from_calibration(K1, D_PLUMB, K2, D_PLUMB, left2right, W, H, alpha=2.0)
    swapped = invert_transforms(left2right[None])[0]  # the "right" camera is on the left
    with pytest.raises(InputError, match="Tx < 0"):
        StereoRig.from_calibration(K1, D_PLUMB, K2, D_PLUMB, swapped, W, H)
    scaled = left2right.copy()
    scaled[:3, :3] *= 2
    with pytest.raises(InputError, match="left2right to be rigid"):
        StereoRig.from_calibration(K1, D_PLUMB, K2, D_PLUMB, scaled, W, H)


def test_rational_rig_rectifies_to_common_rows():
    left2right = verged_left2right(3.0)
    rig = StereoRig.from_calibration(
        K1, D_RATIONAL, K2, D_RATIONAL, left2right, W, H, distortion_model="rational_polynomial"
    )
    assert rig.left.D.shape == (8,)
    rng = np.random.default_rng(9)
    points = points_in_front(rng)
    left = rig.left.rectify_pixels(rig.left.project(points))
    right = rig.right.rectify_pixels(rig.right.project(to_right(left2right, points)))
    assert np.abs(left[:, 1] - right[:, 1]).max() < 1e-3


# ----------------------------------------------------------------------------- ROS YAML

ROS_YAML = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo/left
camera_matrix:
  rows: 3
  cols: 3
  data: [ 438.783367, 0.000000, 305.593336, 0.000000, 437.302876, 243.738352, 0.000000,
    0.000000, 1.000000]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.361976, 0.110510, 0.001014, 0.000505, 0.000000]
rectification_matrix:
  rows: 3
  cols: 3
  data: [0.999978, 0.002789, -0.006046, -0.002816, 0.999986, -0.004401,
         0.006034, 0.004418, 0.999972]
projection_matrix:
  rows: 3
  cols: 4
  data: [393.653800, 0.000000, 322.797939, 0.000000, 0.000000, 393.653800, 241.090902,
         0.000000, 0.000000, 0.000000, 1.000000, 0.000000]
"""


def test_reads_a_ros_calibration_file(tmp_path):
    path = tmp_path / "left.yaml"
    path.write_text(ROS_YAML)
    cam = read_camera_info(path)
    assert (cam.width, cam.height, cam.name) == (640, 480, "narrow_stereo/left")
    assert cam.K[0, 0] == 438.783367
    assert cam.K[1, 2] == 243.738352
    np.testing.assert_array_equal(cam.D, [-0.361976, 0.110510, 0.001014, 0.000505, 0.0])
    assert cam.R[1, 2] == -0.004401
    assert cam.P[0, 2] == 322.797939
    assert not cam.is_rectified


def awkward_camera() -> CameraInfo:
    rng = np.random.default_rng(10)
    K = np.array([[1 / 3 * 1e3, 0, 320 + 1e-7], [0, np.pi * 100, 240.5], [0, 0, 1]])
    D = np.concatenate([rng.normal(0, 0.1, 5) * [1, 1, 1e-5, 1e-20, 1], [1e20 * 0, 5e-324, 3.0]])
    R = matrix_from_rotvec(rng.normal(0, 0.05, 3))
    P = np.array(
        [
            [401.23456789012345, 0, 321.1, -36.1111111111111],
            [0, 401.23456789012345, 239.9, 0],
            [0, 0, 1, 0],
        ]
    )
    return CameraInfo(W, H, K, D, "rational_polynomial", R, P, "left: cam #1 'x'")


def test_yaml_round_trip_is_exact(tmp_path):
    cam = awkward_camera()
    path = write_camera_info(tmp_path / "cam.yaml", cam)
    assert path == tmp_path / "cam.yaml"
    back = read_camera_info(path)
    for key in ("K", "D", "R", "P"):
        np.testing.assert_array_equal(getattr(back, key), getattr(cam, key))
    assert (back.width, back.height, back.name) == (cam.width, cam.height, cam.name)
    assert back.distortion_model is DistortionModel.RATIONAL_POLYNOMIAL
    assert [p.name for p in tmp_path.iterdir()] == ["cam.yaml"]  # atomic: no temporary left


def test_yaml_layout_is_that_of_camera_calibration_parsers(tmp_path):
    cam = CameraInfo(W, H, K1, D_PLUMB, name="narrow_stereo")
    text = write_camera_info(tmp_path / "c.yaml", cam).read_text()
    lines = text.splitlines()
    top = [line.split(":")[0] for line in lines if not line.startswith(" ")]
    assert top == [
        "image_width",
        "image_height",
        "camera_name",
        "camera_matrix",
        "distortion_model",
        "distortion_coefficients",
        "rectification_matrix",
        "projection_matrix",
    ]
    assert "camera_name: narrow_stereo" in lines
    assert "distortion_model: plumb_bob" in lines
    i = lines.index("projection_matrix:")
    assert lines[i + 1 : i + 3] == ["  rows: 3", "  cols: 4"]
    assert lines[i + 3].startswith("  data: [520.3, 0.0, 321.7, 0.0,")
    data = yaml.safe_load(text)
    assert data["distortion_coefficients"] == {"rows": 1, "cols": 5, "data": D_PLUMB.tolist()}
    assert data == camera_info_to_dict(cam)


def test_dict_round_trip_and_message_style_keys():
    cam = awkward_camera()
    d = camera_info_to_dict(cam)
    back = camera_info_from_dict(d)
    np.testing.assert_array_equal(back.P, cam.P)
    ros1 = {
        "width": np.uint32(W),
        "height": H,
        "distortion_model": "rational_polynomial",
        "D": cam.D,
        "K": cam.K.ravel(),
        "R": cam.R.ravel().tolist(),
        "P": cam.P.ravel(),
        "camera_name": cam.name,
    }
    ros2 = {key.lower() if len(key) == 1 else key: value for key, value in ros1.items()}
    for message in (ros1, ros2):
        info = camera_info_from_dict(message, source="/stereo/left/camera_info")
        for key in ("K", "D", "R", "P"):
            np.testing.assert_array_equal(getattr(info, key), getattr(cam, key))
        assert info.name == cam.name


def test_message_style_zero_R_and_P_mean_not_set_and_empty_D_means_none():
    info = camera_info_from_dict(
        {
            "height": H,
            "width": W,
            "distortion_model": b"plumb_bob",
            "d": np.zeros(0),
            "k": K1.ravel(),
            "r": np.zeros(9),
            "p": np.zeros(12),
        }
    )
    np.testing.assert_array_equal(info.R, np.eye(3))
    np.testing.assert_array_equal(info.P[:, :3], K1)
    assert info.is_rectified
    assert info.name == "camera"


def test_message_style_errors_name_the_source_and_field():
    message = {"width": W, "height": H, "distortion_model": "", "K": K1.ravel(), "D": [],
               "R": np.eye(3).ravel(), "P": np.zeros(12)}  # fmt: skip
    with pytest.raises(FileFormatError, match="Unknown distortion_model '' in /cam/info; valid"):
        camera_info_from_dict(message, source="/cam/info")
    with pytest.raises(FileFormatError, match="Missing key P in /cam/info"):
        camera_info_from_dict({k: v for k, v in message.items() if k != "P"}, "/cam/info")
    with pytest.raises(FileFormatError, match=r"K in /cam/info to be \[\[fx"):
        camera_info_from_dict(
            {**message, "K": np.zeros(9), "distortion_model": "plumb_bob"}, "/cam/info"
        )
    with pytest.raises(FileFormatError, match="Expected a mapping"):
        camera_info_from_dict([1, 2])  # type: ignore[arg-type]


def good_yaml() -> dict:
    return yaml.safe_load(ROS_YAML)


def mutate(path, change):
    data = good_yaml()
    change(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d.pop("camera_matrix"), "camera_info YAML mapping with keys"),
        (lambda d: d.pop("projection_matrix"), "Missing key projection_matrix in .*c.yaml"),
        (lambda d: d.pop("distortion_model"), "Missing key distortion_model"),
        (lambda d: d["camera_matrix"]["data"].pop(), r"camera_matrix.data in .* rows \* cols = 9"),
        (lambda d: d["distortion_coefficients"].update(cols=4), "distortion_coefficients.data"),
        (lambda d: d["rectification_matrix"].update(rows=4), "rows: 3, cols: 3, got 4, 3"),
        (lambda d: d["projection_matrix"].pop("cols"), "mapping with keys rows, cols, data"),
        (lambda d: d["camera_matrix"]["data"].__setitem__(0, float("nan")), "finite numbers"),
        (lambda d: d["camera_matrix"]["data"].__setitem__(0, float("inf")), "finite numbers"),
        (lambda d: d["camera_matrix"]["data"].__setitem__(1, "x"), r"numbers, got 'x'"),
        (lambda d: d["camera_matrix"]["data"].__setitem__(3, 1.0), "camera_matrix in .* no skew"),
        (lambda d: d["camera_matrix"]["data"].__setitem__(0, -438.0), "fx, fy > 0"),
        (lambda d: d.update(image_width=0), "image_width in .* positive integer"),
        (lambda d: d.update(image_height=-480), "image_height in .* positive integer"),
        (lambda d: d.update(image_height=True), "image_height in .* positive integer"),
        (lambda d: d.update(distortion_model="equidistant"), "'plumb_bob', 'rational_polynomial'"),
        (lambda d: d["distortion_coefficients"].update(cols=6, data=[0.0] * 6), "at most 5"),
        (lambda d: d["rectification_matrix"].update(data=[2.0] * 9), "rotation matrix"),
        (lambda d: d["projection_matrix"]["data"].__setitem__(0, 0.0), "left 3x3 block of proj"),
    ],
)
def test_bad_yaml_files_raise_file_format_error(tmp_path, change, match):
    path = mutate(tmp_path / "c.yaml", change)
    with pytest.raises(FileFormatError, match=match) as info:
        read_camera_info(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("image_width: [1, 2\n", "Cannot parse .* as YAML"),
        ("- 1\n- 2\n", "mapping with keys image_width"),
        ("", "mapping with keys image_width.*got NoneType"),
        ("!!python/object/apply:os.system ['echo hacked']\n", "Cannot parse .* as YAML"),
    ],
)
def test_unreadable_yaml_files(tmp_path, text, match):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(FileFormatError, match=match):
        read_camera_info(path)


def test_missing_yaml_file(tmp_path):
    with pytest.raises(FileFormatError, match=r"Cannot read .*nope\.yaml: no such file"):
        read_camera_info(tmp_path / "nope.yaml")


def test_yaml_exponents_without_a_dot_are_read_as_numbers(tmp_path):
    """yaml-cpp may write 1e-05; YAML 1.1 (PyYAML) would read it as a string."""
    path = tmp_path / "c.yaml"
    path.write_text(ROS_YAML.replace("0.000505", "5.05e-4").replace("0.001014", "1e-03"))
    np.testing.assert_array_equal(read_camera_info(path).D[2:4], [1e-3, 5.05e-4])


# ----------------------------------------------------------------------------- OpenCV files


def write_opencv(path, rig: StereoRig | None, mats: dict, *, rectified: bool, size="wh"):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if size == "wh":
        fs.write("image_width", W)
        fs.write("image_height", H)
    elif size == "seq":
        fs.startWriteStruct("imageSize", cv2.FileNode_SEQ)
        fs.write("", W)
        fs.write("", H)
        fs.endWriteStruct()
    elif size == "mat":
        fs.write("image_size", np.array([[W, H]], np.int32))
    for key, value in mats.items():
        fs.write(key, np.asarray(value, dtype=np.float64))
    if rectified and rig is not None:
        for key, value in (("R1", rig.left.R), ("R2", rig.right.R)):
            fs.write(key, np.asarray(value))
        fs.write("P1", np.asarray(rig.left.P))
        fs.write("P2", np.asarray(rig.right.P))
    fs.release()
    return path


def calibration_mats(left2right: np.ndarray, D1=D_PLUMB, D2=D_PLUMB, unit: float = 1.0) -> dict:
    return {
        "M1": K1,
        "D1": np.asarray(D1).reshape(1, -1),
        "M2": K2,
        "D2": np.asarray(D2).reshape(1, -1),
        "R": left2right[:3, :3],
        "T": left2right[:3, 3].reshape(3, 1) / unit,
    }


@pytest.mark.parametrize(("suffix", "size"), [(".yml", "wh"), (".xml", "seq"), (".yaml", "mat")])
def test_reads_opencv_stereo_files(tmp_path, suffix, size):
    left2right = verged_left2right()
    expected = StereoRig.from_calibration(K1, D_PLUMB, K2, D_PLUMB, left2right, W, H)
    path = write_opencv(
        tmp_path / f"stereo{suffix}", None, calibration_mats(left2right), rectified=False, size=size
    )
    rig = read_opencv_stereo(path)
    assert rig.size == (W, H)
    for side in ("left", "right"):
        for key in ("K", "D", "R", "P"):
            np.testing.assert_allclose(
                getattr(getattr(rig, side), key), getattr(getattr(expected, side), key), atol=1e-12
            )
    np.testing.assert_allclose(rig.left2right, left2right, atol=1e-12)


def test_opencv_file_rectification_is_used_when_present(tmp_path):
    left2right = verged_left2right()
    # A different alpha than the default, so that reading must take R1..P2 from the file.
    stored = StereoRig.from_calibration(K1, D_PLUMB, K2, D_PLUMB, left2right, W, H, alpha=0.5)
    path = write_opencv(tmp_path / "s.yml", stored, calibration_mats(left2right), rectified=True)
    rig = read_opencv_stereo(path)
    np.testing.assert_array_equal(rig.left.P, stored.left.P)
    np.testing.assert_array_equal(rig.right.R, stored.right.R)
    assert rig.baseline == stored.baseline


def test_opencv_files_in_millimetres_and_rational_distortion(tmp_path):
    left2right = verged_left2right()
    mats = calibration_mats(left2right, D1=D_RATIONAL, D2=D_PLUMB[:4], unit=1e-3)
    path = write_opencv(tmp_path / "mm.yml", None, mats, rectified=False)
    rig = read_opencv_stereo(path, translation_unit=1e-3)
    assert rig.baseline == pytest.approx(
        np.linalg.norm(left2right[:3, 3]), rel=1e-12
    )  # |T| is the baseline
    assert rig.left.distortion_model is DistortionModel.RATIONAL_POLYNOMIAL
    np.testing.assert_array_equal(rig.right.D, [*D_PLUMB[:4], 0, 0, 0, 0])
    assert read_opencv_stereo(path).baseline == pytest.approx(1e3 * rig.baseline)


@pytest.mark.parametrize(
    ("edit", "size", "match"),
    [
        (lambda m: m.pop("T"), "wh", "Missing key T in .*s.yml; an OpenCV stereo file needs"),
        (lambda m: None, "none", "valid keys are image_width and image_height, or one of"),
        (lambda m: m.update(D1=np.zeros((1, 14))), "wh", "D1 in .* up to 5 .* or 8"),
        (lambda m: m.update(M2=np.eye(3) * [[1], [1], [-1]]), "wh", "M2 in .*s.yml to be"),
        (lambda m: m.update(R=2 * np.eye(3)), "wh", "Expected R in .* rotation matrix"),
        (lambda m: m.update(T=np.zeros((4, 1))), "wh", "T in .* to hold 3 numbers"),
        (lambda m: m.update(R1=np.eye(3)), "wh", "R1, R2, P1, P2 all or none .* got no R2"),
        (
            lambda m: m.update(T=np.zeros((3, 1))),
            "wh",
            "Invalid stereo calibration in .*: expected",
        ),
    ],
)
def test_bad_opencv_stereo_files(tmp_path, edit, size, match):
    mats = calibration_mats(verged_left2right())
    edit(mats)
    path = write_opencv(tmp_path / "s.yml", None, mats, rectified=False, size=size)
    with pytest.raises(FileFormatError, match=match):
        read_opencv_stereo(path)


def test_unreadable_opencv_files(tmp_path):
    with pytest.raises(FileFormatError, match="no such file"):
        read_opencv_stereo(tmp_path / "missing.yml")
    garbage = tmp_path / "g.yml"
    garbage.write_bytes(b"\x00\x01 not: [a file")
    with pytest.raises(FileFormatError, match=r"Cannot parse .*g\.yml as an OpenCV FileStorage"):
        read_opencv_stereo(garbage)
    with pytest.raises(InputError, match="translation_unit"):
        read_opencv_stereo(garbage, translation_unit=0.0)
