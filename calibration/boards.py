"""Checkerboards: the board model, corner detection and one canonical corner order.

A :class:`Checkerboard` of ``cols x rows`` *inner* corners (the convention of ROS
``camera_calibration``: a board of 10 x 7 squares has 9 x 6 inner corners) defines the board
frame: origin at the first inner corner, x along a row of corners, y along a column, z = x cross
y (into the board when the camera sees its printed side, so board2cam has a positive z
axis component away from the camera). Corner ``k = j * cols + i`` sits at ``(i * square,
j * square, 0)``. The inner square between corners 0, 1, cols and cols + 1 is black.

OpenCV's detectors return the grid in either direction (and, in principle, mirrored).
:func:`canonical_corner_order` maps every detection onto the board frame above:

1. mirror: a board seen from its printed side appears with x cross y pointing away from the
   camera; a detection whose image handedness says otherwise has its rows reversed;
2. 180 degree turn: when ``cols + rows`` is odd the two ends of the board differ in colour
   (the inner square at corner 0 is black, the one at the last corner is white), so the
   order follows from the image itself and is the same in every image of every camera;
   when ``cols + rows`` is even the board looks the same turned by 180 degrees and the order
   falls back to image position (corner 0 is the one nearer the image's top-left corner);
   stereo pairs are then checked against each other by epipolar consistency
   (:func:`edgeparts.calibration.stereo.match_pair_orders`).

Square grids (``cols == rows``) have four orders that look alike and are rejected.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from edgeparts.errors import Choice, InputError
from edgeparts.geometry import check_scalar

__all__ = [
    "MAX_SQUARE",
    "Checkerboard",
    "Detector",
    "canonical_corner_order",
    "check_square",
    "detect_corners",
    "refine_corners",
    "to_gray",
]

# A checkerboard square larger than this (metres) is refused as a unit slip: printed and
# rigid boards have squares of a few millimetres to ~10 cm; 25 typed for 25 mm would make a
# board 225 m wide and every length of the calibration 1000 times too large.
MAX_SQUARE = 0.5


def check_square(square: object, name: str = "board square size") -> float:
    """Return ``square`` (metres) as a float if it is finite, > 0 and at most
    :data:`MAX_SQUARE`.

    Parameters
    ----------
    square : float, metres
    name : str
        Names the input in errors (e.g. the flag ``"--square"``).

    Raises
    ------
    InputError
        For a value that is not > 0, or one above 0.5 m, naming the likely unit slip
        ("--square 25: expected metres (at most 0.5); did you mean 0.025 (millimetres
        typed)?").
    """
    value = check_scalar(name, square, "metres")
    if value > MAX_SQUARE:
        guesses = [f"{value / 1000:g} (millimetres typed)"]
        if value / 100 <= MAX_SQUARE and value < 10:
            guesses.append(f"{value / 100:g} (centimetres typed)")
        msg = (
            f"{name} {value:g}: expected metres (at most {MAX_SQUARE:g} m); did you mean "
            f"{' or '.join(guesses)}?"
        )
        raise InputError(msg)
    return value


class Detector(Choice):
    """Corner detector: ``classic`` is ``cv2.findChessboardCorners``, ``sb`` is
    ``cv2.findChessboardCornersSB``, ``auto`` tries classic first and sb if it fails."""

    AUTO = "auto"
    CLASSIC = "classic"
    SB = "sb"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("corner detector", "detectors")


_SPEC = re.compile(r"\s*(\d+)\s*[xX]\s*(\d+)\s*\Z")


@dataclass(frozen=True)
class Checkerboard:
    """A planar checkerboard with ``cols x rows`` inner corners spaced ``square`` metres.

    Parameters
    ----------
    cols, rows : int
        Inner corners along a row (board x) and along a column (board y); each >= 3 and
        different from each other (a square grid has no unique orientation).
    square : float, metres
        Side of one square, > 0 and at most 0.5 (:func:`check_square`: a larger one is
        millimetres typed as metres).
    """

    cols: int
    rows: int
    square: float

    def __post_init__(self) -> None:
        for name in ("cols", "rows"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 3:
                msg = f"Expected board {name} to be an integer >= 3 (inner corners), got {value!r}."
                raise InputError(msg)
        if self.cols == self.rows:
            msg = (
                f"Expected a board with different numbers of inner corners along its sides, got "
                f"{self.cols}x{self.rows}: a square grid has no unique orientation."
            )
            raise InputError(msg)
        object.__setattr__(self, "cols", int(self.cols))
        object.__setattr__(self, "rows", int(self.rows))
        object.__setattr__(self, "square", check_square(self.square))

    @classmethod
    def parse(cls, spec: str, square: float) -> Checkerboard:
        """Build a board from ``"COLSxROWS"`` (inner corners) and the square size in metres."""
        match = _SPEC.match(str(spec))
        if match is None:
            msg = f"Expected --board as COLSxROWS inner corners such as 9x6, got {spec!r}."
            raise InputError(msg)
        return cls(int(match.group(1)), int(match.group(2)), square)

    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(cols, rows)``, the ``patternSize`` of OpenCV's detectors."""
        return (self.cols, self.rows)

    @property
    def n_corners(self) -> int:
        """Number of inner corners, ``cols * rows``."""
        return self.cols * self.rows

    @property
    def symmetric(self) -> bool:
        """True when the board looks the same turned by 180 degrees (``cols + rows`` even)."""
        return (self.cols + self.rows) % 2 == 0

    @cached_property
    def object_points(self) -> np.ndarray:
        """ndarray of shape (cols * rows, 3), metres: the inner corners in the board frame."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        points = np.zeros((self.n_corners, 3))
        points[:, 0] = i.ravel() * self.square
        points[:, 1] = j.ravel() * self.square
        points.flags.writeable = False
        return points

    def extent(self, border: float = 0.0) -> np.ndarray:
        """The outline of the printed board in the board frame.

        Parameters
        ----------
        border : float, metres
            White margin beyond the outer squares.

        Returns
        -------
        ndarray of shape (4, 3), metres
            Corners of the board's outline (the outer squares reach one square beyond the
            inner corners), counter-clockwise from (-square - border, -square - border).
        """
        lo = -self.square - border
        hx = self.cols * self.square + border
        hy = self.rows * self.square + border
        return np.array([[lo, lo, 0.0], [hx, lo, 0.0], [hx, hy, 0.0], [lo, hy, 0.0]])

    def to_dict(self) -> dict[str, object]:
        """JSON-able description: inner corners, square size in metres."""
        return {
            "cols": self.cols,
            "rows": self.rows,
            "square_m": self.square,
            "inner_corners": f"{self.cols}x{self.rows}",
        }


def to_gray(image: np.ndarray, name: str = "image") -> np.ndarray:
    """A uint8 grey image from a (h, w), (h, w, 1), (h, w, 3) BGR or (h, w, 4) BGRA image."""
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim == 3 and arr.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if arr.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        arr = cv2.cvtColor(arr, code)
    if arr.ndim != 2 or arr.size == 0:
        msg = f"Expected {name} to be a (h, w) or (h, w, 3) image, got shape {arr.shape}."
        raise InputError(msg)
    if arr.dtype != np.uint8:
        if arr.dtype == np.uint16:
            arr = (arr >> 8).astype(np.uint8)
        else:
            msg = f"Expected {name} to be a uint8 or uint16 image, got dtype {arr.dtype}."
            raise InputError(msg)
    return np.ascontiguousarray(arr)


def _square_brightness(gray: np.ndarray, quad: np.ndarray) -> float:
    """Mean grey level inside the quadrilateral (4, 2) shrunk to half its size."""
    centre = quad.mean(axis=0)
    inner = centre + 0.5 * (quad - centre)
    mask = np.zeros(gray.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.round(inner * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    if not mask.any():
        x, y = np.clip(np.round(centre).astype(int), 0, [gray.shape[1] - 1, gray.shape[0] - 1])
        return float(gray[y, x])
    return float(gray[mask.astype(bool)].mean())


def canonical_corner_order(
    corners: np.ndarray, board: Checkerboard, image: np.ndarray | None = None
) -> tuple[np.ndarray, list[str]]:
    """Reorder detected corners onto the board frame (see the module docstring).

    Parameters
    ----------
    corners : array_like of shape (cols * rows, 2), pixels
        A detection in any of OpenCV's orders (row-major with ``cols`` corners a row).
    board : Checkerboard
    image : ndarray of shape (h, w) or (h, w, 3), optional
        The image, to tell the two ends of an asymmetric board apart by colour. Without it
        the image-position rule of symmetric boards is used.

    Returns
    -------
    corners : ndarray of shape (cols * rows, 2), pixels
    changes : list of str
        What was changed ("mirrored", "reversed"), empty if nothing.
    """
    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] != board.n_corners:
        got = pts.shape[0]
        msg = (
            f"Expected {board.n_corners} corners for a {board.cols}x{board.rows} board, got {got}."
        )
        raise InputError(msg)
    grid = pts.reshape(board.rows, board.cols, 2)
    changes: list[str] = []
    # 1. Handedness: x (along a row) cross y (down a column) must be positive in image
    # coordinates (x right, y down) for a board seen from its printed side.
    ex = grid[:, -1].mean(axis=0) - grid[:, 0].mean(axis=0)
    ey = grid[-1].mean(axis=0) - grid[0].mean(axis=0)
    if ex[0] * ey[1] - ex[1] * ey[0] < 0:
        grid = grid[:, ::-1]
        changes.append("mirrored")
    # 2. The 180 degree ambiguity.
    if not board.symmetric and image is not None:
        gray = to_gray(image)
        first = np.array([grid[0, 0], grid[0, 1], grid[1, 1], grid[1, 0]])
        last = np.array([grid[-2, -2], grid[-2, -1], grid[-1, -1], grid[-1, -2]])
        reverse = _square_brightness(gray, first) > _square_brightness(gray, last)
    else:
        reverse = grid[0, 0].sum() > grid[-1, -1].sum()
    if reverse:
        grid = grid[::-1, ::-1]
        changes.append("reversed")
    return np.ascontiguousarray(grid.reshape(-1, 2)), changes


def _symmetric_refine(
    image: np.ndarray, corners: np.ndarray, radius: float, iterations: int = 20
) -> np.ndarray:
    """Gauss-Newton on sum_d w(d) (I(c + d) - I(c - d))^2 for each corner c.

    A checkerboard corner is point-symmetric (the diagonally opposite squares have the same
    colour) under any locally affine view and any symmetric blur, so the centre of symmetry
    is the corner, with no bias from the corner's skew. Samples are bilinear on a 0.5 px
    grid of the disc 1 <= |d| <= radius, weighted by a Gaussian of |d| (sigma radius / 2).
    """
    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
    gy = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=1, scale=0.5)
    r = math.ceil(radius)
    grid = np.mgrid[-r : r + 0.01 : 0.5, -r : r + 0.01 : 0.5].reshape(2, -1).T
    norm = np.hypot(grid[:, 0], grid[:, 1])
    half = (grid[:, 1] > 0) | ((grid[:, 1] == 0) & (grid[:, 0] > 0))  # d and -d once
    d = grid[(norm >= 1.0) & (norm <= radius) & half]
    w = np.exp(-0.5 * (np.hypot(d[:, 0], d[:, 1]) / (0.5 * radius)) ** 2)

    def sample(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
        mapped = cv2.remap(
            img, pts[..., 0], pts[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        return mapped.astype(np.float64)

    c = corners.astype(np.float64).copy()
    start = c.copy()
    for _ in range(iterations):
        p = (c[:, None, :] + d[None]).astype(np.float32)
        q = (c[:, None, :] - d[None]).astype(np.float32)
        res = sample(image, p) - sample(image, q)
        jx = sample(gx, p) - sample(gx, q)
        jy = sample(gy, p) - sample(gy, q)
        a, b, e = (w * jx * jx).sum(1), (w * jx * jy).sum(1), (w * jy * jy).sum(1)
        rx, ry = (w * jx * res).sum(1), (w * jy * res).sum(1)
        det = a * e - b * b
        det = np.where(np.abs(det) > 1e-12 * np.maximum(a * e, 1e-300), det, np.inf)
        step = np.clip(
            np.column_stack([(e * rx - b * ry) / det, (a * ry - b * rx) / det]), -0.5, 0.5
        )
        c -= step
        if np.abs(step).max() < 1e-5:
            break
    # A corner that wandered off (a degenerate neighbourhood) keeps its cornerSubPix position.
    moved = np.linalg.norm(c - start, axis=1) > 1.0
    c[moved] = start[moved]
    return c


def refine_corners(
    gray: np.ndarray,
    corners: np.ndarray,
    board: Checkerboard,
    *,
    blur: float = 1.5,
    symmetric: bool = True,
) -> np.ndarray:
    """Sub-pixel corners: ``cv2.cornerSubPix`` on a smoothed image, then a symmetry fit.

    ``cornerSubPix`` on a Gaussian-smoothed float image removes most of its bias on sharp,
    aliased edges; the point-symmetry fit (Gauss-Newton on the difference between the image
    at c + d and c - d) then removes the bias that skewed corners still leave. On rendered
    boards (640 x 480, squares of ~35 px): raw cornerSubPix 0.05 px RMS, smoothed 0.013 px,
    with the symmetry fit 0.006 px. Windows adapt to the corner spacing in the image (0.3 of
    the smallest spacing, 2 to 9 px for cornerSubPix, 2 to 8 px for the fit).

    Parameters
    ----------
    gray : ndarray of shape (h, w), uint8
    corners : ndarray of shape (cols * rows, 2), pixels
    board : Checkerboard
    blur : float, pixels
        Standard deviation of the Gaussian; 0 refines on the raw image.
    symmetric : bool
        Run the symmetry fit after ``cornerSubPix``.

    Returns
    -------
    ndarray of shape (cols * rows, 2), pixels
    """
    grid = np.asarray(corners, dtype=np.float64).reshape(board.rows, board.cols, 2)
    spacing = min(
        float(np.linalg.norm(np.diff(grid, axis=1), axis=2).min()),
        float(np.linalg.norm(np.diff(grid, axis=0), axis=2).min()),
    )
    window = int(np.clip(0.3 * spacing, 2, 9))
    image = np.asarray(gray, dtype=np.float32)
    if blur > 0:
        image = np.asarray(cv2.GaussianBlur(image, (0, 0), min(blur, window / 3.0)), np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-6)
    subpix = cv2.cornerSubPix(
        image, grid.reshape(-1, 1, 2).astype(np.float32), (window, window), (-1, -1), criteria
    )
    refined = np.asarray(subpix, dtype=np.float64).reshape(-1, 2)
    if symmetric:
        refined = _symmetric_refine(image, refined, float(np.clip(0.3 * spacing, 2.0, 8.0)))
    return refined


def detect_corners(
    image: np.ndarray,
    board: Checkerboard,
    *,
    detector: Detector | str = Detector.AUTO,
    blur: float = 1.5,
) -> np.ndarray | None:
    """Find the board's inner corners in one image, sub-pixel, in the canonical order.

    Parameters
    ----------
    image : ndarray of shape (h, w) or (h, w, 3), uint8 (or uint16)
    board : Checkerboard
    detector : Detector or str
        ``"classic"``: ``cv2.findChessboardCorners``; ``"sb"``: ``cv2.findChessboardCornersSB``;
        ``"auto"`` (default): classic, then sb where classic finds nothing.
    blur : float, pixels
        Smoothing before the sub-pixel step (:func:`refine_corners`).

    Returns
    -------
    ndarray of shape (cols * rows, 2), pixels, or None
        The corners, or None if the whole board was not found.
    """
    gray = to_gray(image)
    kind = Detector.parse(detector)
    corners = None
    if kind in (Detector.AUTO, Detector.CLASSIC):
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, board.pattern_size, flags=flags)
        if not found:
            corners = None
    if corners is None and kind in (Detector.AUTO, Detector.SB):
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        found, corners = cv2.findChessboardCornersSB(gray, board.pattern_size, flags=flags)
        if not found:
            corners = None
    if corners is None or len(corners) != board.n_corners:
        return None
    ordered, _ = canonical_corner_order(corners.reshape(-1, 2), board, gray)
    return refine_corners(gray, ordered, board, blur=blur)


def project_points(
    points: np.ndarray, K: np.ndarray, D: np.ndarray, a2cam: np.ndarray
) -> np.ndarray:
    """Pixels (n, 2) of (n, 3) ``points`` in frame a, seen by a camera (K, plumb_bob D) at
    ``a2cam`` (4, 4), metres: ``cv2.projectPoints`` with the pose as a matrix."""
    rvec, _ = cv2.Rodrigues(a2cam[:3, :3])
    uv, _ = cv2.projectPoints(points, rvec, a2cam[:3, 3], K, D)
    return uv.reshape(-1, 2)
