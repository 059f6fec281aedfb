"""edgeparts.calibration.boards: the board model, detection and the canonical corner order."""

from __future__ import annotations

import numpy as np
import pytest

from edgeparts.calibration import Checkerboard, canonical_corner_order, detect_corners
from edgeparts.calibration.board_render import render_board
from edgeparts.calibration.boards import Detector, refine_corners, to_gray
from edgeparts.camera import CameraInfo
from edgeparts.errors import InputError

K = np.array([[600.0, 0.0, 322.0], [0.0, 601.0, 238.0], [0.0, 0.0, 1.0]])
D = np.array([-0.1, 0.05, 0.001, -0.0005, 0.0])
CAMERA = CameraInfo(640, 480, K, D)
BOARD = Checkerboard(9, 6, 0.03)


def pose(rvec, t):
    import cv2

    out = np.eye(4)
    out[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    out[:3, 3] = t
    return out


def project(board, board2cam, camera=CAMERA):
    import cv2

    rvec, _ = cv2.Rodrigues(board2cam[:3, :3])
    uv, _ = cv2.projectPoints(board.object_points, rvec, board2cam[:3, 3], camera.K, camera.D)
    return uv.reshape(-1, 2)


def test_board_geometry_and_parse():
    board = Checkerboard.parse(" 9x6 ", 0.025)
    assert (board.cols, board.rows, board.square) == (9, 6, 0.025)
    pts = board.object_points
    assert pts.shape == (54, 3)
    assert not pts.flags.writeable
    np.testing.assert_allclose(pts[1], [0.025, 0.0, 0.0])
    np.testing.assert_allclose(pts[9], [0.0, 0.025, 0.0])
    np.testing.assert_allclose(pts[-1], [8 * 0.025, 5 * 0.025, 0.0])
    assert not board.symmetric
    assert Checkerboard(8, 6, 0.03).symmetric
    assert board.extent(0.01)[0, 0] == pytest.approx(-0.035)
    assert board.to_dict()["inner_corners"] == "9x6"


@pytest.mark.parametrize(
    ("spec", "square", "match"),
    [
        ("9by6", 0.03, "COLSxROWS"),
        ("9x", 0.03, "COLSxROWS"),
        ("9x6", 0.0, "square size"),
        ("9x6", -0.03, "square size"),
        ("2x6", 0.03, "cols to be an integer >= 3"),
        ("7x7", 0.03, "square grid"),
    ],
)
def test_board_rejects_bad_specs(spec, square, match):
    with pytest.raises(InputError, match=match):
        Checkerboard.parse(spec, square)


def test_to_gray_accepts_colour_and_16_bit():
    img = np.full((4, 5, 3), 200, np.uint8)
    assert to_gray(img).shape == (4, 5)
    assert to_gray(np.full((4, 5), 51400, np.uint16)).max() == 200
    with pytest.raises(InputError, match="uint8 or uint16"):
        to_gray(np.zeros((4, 5), np.float32))
    with pytest.raises(InputError, match=r"\(h, w\)"):
        to_gray(np.zeros((4, 5, 2), np.uint8))


@pytest.fixture(scope="module")
def views():
    poses = [
        pose([0.2, -0.3, 0.1], [-0.12, -0.07, 0.5]),
        pose([-0.3, 0.2, 2.9], [0.12, 0.08, 0.5]),  # upside down: OpenCV starts elsewhere
        pose([0.1, 0.4, -1.4], [-0.08, 0.12, 0.55]),
    ]
    return [(p, render_board(CAMERA, BOARD, p)) for p in poses]


@pytest.mark.parametrize("detector", list(Detector))
def test_detection_is_subpixel_and_in_the_board_frame(views, detector):
    for board2cam, image in views:
        corners = detect_corners(image, BOARD, detector=detector)
        assert corners is not None
        assert corners.shape == (54, 2)
        err = np.linalg.norm(corners - project(BOARD, board2cam), axis=1)
        # Same order as the board frame whatever the view (else errors of tens of pixels).
        assert err.max() < 0.05
        assert np.sqrt((err**2).mean()) < 0.02


def test_detection_returns_none_without_a_board(views):
    assert detect_corners(np.full((480, 640), 128, np.uint8), BOARD) is None
    # A 9x6 board is not an 8x5 board: the whole grid must be found.
    assert detect_corners(views[0][1], Checkerboard(10, 6, 0.03)) is None


def test_canonical_order_undoes_reversal_and_mirroring(views):
    board2cam, image = views[0]
    truth = project(BOARD, board2cam)
    grid = truth.reshape(6, 9, 2)
    variants = {
        "reversed": truth[::-1],
        "mirrored": grid[:, ::-1].reshape(-1, 2),
        "flipped rows": grid[::-1].reshape(-1, 2),
    }
    same, changes = canonical_corner_order(truth, BOARD, image)
    np.testing.assert_array_equal(same, truth)
    assert changes == []
    for name, corners in variants.items():
        fixed, changes = canonical_corner_order(corners, BOARD, image)
        np.testing.assert_allclose(fixed, truth, err_msg=name)
        assert changes, name


def test_symmetric_board_falls_back_to_image_position():
    board = Checkerboard(8, 6, 0.03)
    truth = project(board, pose([0.1, 0.1, 0.0], [-0.1, -0.07, 0.5]))
    fixed, changes = canonical_corner_order(truth[::-1], board, None)
    np.testing.assert_allclose(fixed, truth)  # corner 0 nearest the image's top-left
    assert changes == ["reversed"]
    with pytest.raises(InputError, match="Expected 48 corners"):
        canonical_corner_order(truth[:10], board)


def test_refine_corners_converges_from_a_nearby_start(views):
    board2cam, image = views[0]
    truth = project(BOARD, board2cam)
    rng = np.random.default_rng(0)
    start = truth + rng.uniform(-0.7, 0.7, truth.shape)
    refined = refine_corners(image, start, BOARD)
    assert np.linalg.norm(refined - truth, axis=1).max() < 0.05
    plain = refine_corners(image, start, BOARD, symmetric=False)
    assert np.linalg.norm(plain - truth, axis=1).max() < 0.1


def test_raw_opencv_orders_need_the_fix(views):
    import cv2

    changed = 0
    for board2cam, image in views:
        found, raw = cv2.findChessboardCornersSB(image, BOARD.pattern_size)
        assert found
        fixed, changes = canonical_corner_order(raw.reshape(-1, 2), BOARD, image)
        changed += bool(changes)
        assert np.linalg.norm(fixed - project(BOARD, board2cam), axis=1).max() < 0.5
    assert changed >= 1  # sb returns these views reversed
