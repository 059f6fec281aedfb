"""edgeparts.calibration.board_render: exact rendered boards and poses that keep them in view."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.ndimage import map_coordinates, spline_filter
from scipy.optimize import least_squares

from edgeparts.calibration import Checkerboard, random_board_poses, render_board
from edgeparts.camera import CameraInfo
from edgeparts.errors import InputError

K = np.array([[600.0, 0.0, 322.0], [0.0, 601.0, 238.0], [0.0, 0.0, 1.0]])
D = np.array([-0.1, 0.05, 0.001, -0.0005, 0.0])
LEFT = CameraInfo(640, 480, K, D)
RIGHT = CameraInfo(640, 480, K * [[1, 1, 0.99], [1, 1, 1.01], [1, 1, 1]], D * 0.9)
LEFT2RIGHT = np.eye(4)
LEFT2RIGHT[0, 3] = -0.09
BOARD = Checkerboard(9, 6, 0.03)


def pose(rvec, t):
    out = np.eye(4)
    out[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    out[:3, 3] = t
    return out


def project(board, board2cam, camera):
    rvec, _ = cv2.Rodrigues(board2cam[:3, :3])
    uv, _ = cv2.projectPoints(board.object_points, rvec, board2cam[:3, 3], camera.K, camera.D)
    return uv.reshape(-1, 2)


def symmetry_centre(image, start, radius=6.0):
    """Slow reference: the centre of point symmetry of the smoothed image near ``start``
    (cubic-spline samples, scipy least squares); a checkerboard corner is point-symmetric."""
    f = spline_filter(cv2.GaussianBlur(image.astype(np.float64), (0, 0), 1.0), order=3)
    g = np.mgrid[-radius : radius + 0.01 : 0.5, -radius : radius + 0.01 : 0.5].reshape(2, -1).T
    g = g[(np.hypot(*g.T) <= radius) & (np.hypot(*g.T) >= 1.0)]

    def residuals(c):
        a = map_coordinates(f, [c[1] + g[:, 1], c[0] + g[:, 0]], order=3, prefilter=False)
        b = map_coordinates(f, [c[1] - g[:, 1], c[0] - g[:, 0]], order=3, prefilter=False)
        return a - b

    bounds = (start - 1.5, start + 1.5)
    return least_squares(residuals, start, bounds=bounds, diff_step=1e-5, xtol=1e-10).x


def test_shapes_and_dtype():
    p = pose([0.1, -0.2, 0.05], [-0.12, -0.07, 0.5])
    single = render_board(LEFT, BOARD, p)
    assert single.shape == (480, 640)
    assert single.dtype == np.uint8
    batch = render_board(LEFT, BOARD, np.stack([p, p]))
    assert batch.shape == (2, 480, 640)
    np.testing.assert_array_equal(batch[0], single)


@pytest.mark.parametrize(
    ("camera", "board2cam"),
    [
        (LEFT, pose([0.2, -0.3, 0.1], [-0.1234, -0.0756, 0.5])),
        (RIGHT, pose([-0.4, 0.3, 2.5], [0.11, 0.05, 0.45])),
        (CameraInfo(640, 480, K), pose([0.5, 0.1, -0.3], [-0.1, -0.06, 0.55])),
    ],
)
def test_rendered_corners_sit_on_projected_corners(camera, board2cam):
    image = render_board(camera, BOARD, board2cam)
    truth = project(BOARD, board2cam, camera)
    found = np.array([symmetry_centre(image, c) for c in truth[::4]])
    err = np.linalg.norm(found - truth[::4], axis=1)
    assert err.max() < 0.02
    assert err.mean() < 0.01


def test_supersampling_changes_no_geometry():
    # Each sample is the coverage of its cell (not a 0/1 point sample), so even one sample a
    # pixel is anti-aliased and more samples only refine the pixel integral.
    p = pose([0.2, -0.3, 0.1], [-0.12, -0.07, 0.5])
    levels = (225.0, 225.0, 25.0)  # white background: grey pixels are edge pixels
    a = render_board(LEFT, BOARD, p, supersample=1, levels=levels).astype(float)
    b = render_board(LEFT, BOARD, p, supersample=4, levels=levels).astype(float)
    assert np.abs(a - b).mean() < 0.5
    assert np.abs(a - b).max() < 30
    edges = (b > 30) & (b < 220)
    assert 0.01 < edges.mean() < 0.2


def test_levels_background_and_border():
    p = pose([0.0, 0.0, 0.0], [-0.12, -0.075, 0.5])  # fronto-parallel, no distortion
    camera = CameraInfo(640, 480, np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]))
    image = render_board(camera, BOARD, p, levels=(100.0, 200.0, 20.0), border=0.01)
    assert image[5, 5] == 100  # background
    # Inner square (0, 0) is black, (1, 0) white: centres at board (0.015, 0.015), (0.045, ...)
    u0 = 320 + 600 * (-0.12 + 0.015) / 0.5
    v0 = 240 + 600 * (-0.075 + 0.015) / 0.5
    assert image[round(v0), round(u0)] == 20
    assert image[round(v0), round(u0 + 36)] == 200
    # The white border, 5 mm outside the outer squares.
    u_border = 320 + 600 * (-0.12 - 0.03 - 0.005) / 0.5
    assert image[240, round(u_border)] == 200


def test_noise_needs_an_rng_and_is_reproducible():
    p = pose([0.0, 0.0, 0.0], [-0.12, -0.075, 0.5])
    with pytest.raises(InputError, match="rng"):
        render_board(LEFT, BOARD, p, noise=2.0)
    a = render_board(LEFT, BOARD, p, noise=2.0, rng=np.random.default_rng(3))
    b = render_board(LEFT, BOARD, p, noise=2.0, rng=np.random.default_rng(3))
    clean = render_board(LEFT, BOARD, p)
    np.testing.assert_array_equal(a, b)
    assert 1.0 < np.std(a.astype(float) - clean) < 3.0


def test_render_rejects_bad_inputs():
    p = pose([0.0, 0.0, 0.0], [-0.12, -0.075, 0.5])
    bad = p.copy()
    bad[:3, :3] *= 2
    with pytest.raises(InputError, match="board2cam"):
        render_board(LEFT, BOARD, bad)
    with pytest.raises(InputError, match="supersample"):
        render_board(LEFT, BOARD, p, supersample=0)


def test_random_poses_keep_the_board_in_both_views():
    rng = np.random.default_rng(5)
    refs = np.stack([np.eye(4), LEFT2RIGHT])
    poses = random_board_poses(25, rng, BOARD, [LEFT, RIGHT], refs, tilt=(0.1, 0.7))
    assert poses.shape == (25, 4, 4)
    outline = BOARD.extent(0.5 * BOARD.square)
    tilts = []
    for p in poses:
        for camera, ref in ((LEFT, np.eye(4)), (RIGHT, LEFT2RIGHT)):
            q = ref @ p
            rvec, _ = cv2.Rodrigues(q[:3, :3])
            uv, _ = cv2.projectPoints(outline, rvec, q[:3, 3], camera.K, camera.D)
            uv = uv.reshape(-1, 2)
            assert (uv >= 0).all()
            assert (uv[:, 0] < 640).all()
            assert (uv[:, 1] < 480).all()
            assert q[2, 3] > 0
            assert q[:3, 2] @ q[:3, 3] > 0  # printed side faces the camera
        centre = p[:3, :3] @ outline.mean(axis=0) + p[:3, 3]
        tilts.append(np.arccos(abs(p[:3, 2] @ centre) / np.linalg.norm(centre)))
        assert 0.35 - 1e-9 <= np.linalg.norm(centre) <= 0.6 + 1e-9
    assert min(tilts) >= 0.1 - 1e-6
    assert max(tilts) <= 0.7 + 1e-6
    again = random_board_poses(
        25, np.random.default_rng(5), BOARD, [LEFT, RIGHT], refs, tilt=(0.1, 0.7)
    )
    np.testing.assert_array_equal(poses, again)


def test_random_poses_fail_clearly_when_impossible():
    with pytest.raises(InputError, match="Expected to place 3 boards"):
        random_board_poses(
            3, np.random.default_rng(0), BOARD, [LEFT], distance=(0.05, 0.06), max_tries=50
        )
    with pytest.raises(InputError, match="tilt"):
        random_board_poses(3, np.random.default_rng(0), BOARD, [LEFT], tilt=(0.5, 0.2))
    with pytest.raises(InputError, match="one ref2cam"):
        random_board_poses(3, np.random.default_rng(0), BOARD, [LEFT, RIGHT], np.eye(4)[None])
