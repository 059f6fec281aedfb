"""Rendered checkerboard images with exact geometry, for tests and benchmarks.

:func:`render_board` ray-traces each output pixel: every one of ``supersample**2`` sub-pixel
samples is undistorted to its viewing ray (Newton's method on OpenCV's plumb_bob or
rational_polynomial model, converged to ~1e-13 in normalised coordinates) and intersected
with the board plane. A sample stands for a cell of 1/supersample pixels and takes the
cell's coverage by the squares, from the signed distances (in pixels, through the analytic
Jacobian of the pixel -> board map) to the nearest grid lines and outlines; the pixel is the
mean of its samples (a box filter). Nothing is quantised, so the geometry is the one of
``cv2.projectPoints``: the anti-aliased corners keep their point symmetry and a symmetry fit
finds them within 0.02 px of the projected corners (mean < 0.01 px, see the tests), with the
default 2 x 2 samples as with more.

The printed board is :class:`~edgeparts.calibration.boards.Checkerboard`'s: black inner
square at corner 0, one row of outer squares around the inner corners, then a white border.

:func:`random_board_poses` draws board2cam poses that keep the whole board (with its
border) inside every camera of a rig, for stereo and hand-eye experiments.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numba
import numpy as np

from edgeparts.camera import CameraInfo
from edgeparts.errors import InputError
from edgeparts.geometry import (
    check_count,
    check_rng,
    check_scalar,
    check_transforms,
    matrix_from_rotvec,
)

from .boards import Checkerboard, project_points

__all__ = ["random_board_poses", "render_board"]


@numba.njit(cache=True, nogil=True)
def _undistort(
    xd: float, yd: float, x: float, y: float, D: np.ndarray
) -> tuple[float, float, float, float, float, float, bool]:
    """Invert OpenCV's distortion (k1 k2 p1 p2 k3 k4 k5 k6) by Newton's method from (x, y).

    Returns the undistorted point and the inverse Jacobian d(x, y)/d(xd, yd) (row-major).
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = D[0], D[1], D[2], D[3], D[4], D[5], D[6], D[7]
    for _ in range(30):
        r2 = x * x + y * y
        a = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        b = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        da = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        db = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
        g = a / b
        dg = (da * b - a * db) / (b * b)
        fx = x * g + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) - xd
        fy = y * g + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y - yd
        jxx = g + 2.0 * x * x * dg + 2.0 * p1 * y + 6.0 * p2 * x
        jxy = 2.0 * x * y * dg + 2.0 * p1 * x + 2.0 * p2 * y
        jyy = g + 2.0 * y * y * dg + 6.0 * p1 * y + 2.0 * p2 * x
        det = jxx * jyy - jxy * jxy
        if det <= 0.0 or not math.isfinite(det):
            break
        dx = (jyy * fx - jxy * fy) / det
        dy = (jxx * fy - jxy * fx) / det
        x -= dx
        y -= dy
        if abs(dx) < 1e-13 and abs(dy) < 1e-13:
            ok = abs(fx) < 1e-9 and abs(fy) < 1e-9
            return x, y, jyy / det, -jxy / det, -jxy / det, jxx / det, ok
    return x, y, 0.0, 0.0, 0.0, 0.0, False


@numba.njit(cache=True, nogil=True, inline="always")
def _ramp(distance: float, width: float) -> float:
    """Coverage in [0, 1] of a cell of ``width`` by a half-plane ``distance`` from its centre."""
    return min(1.0, max(0.0, 0.5 + distance / width))


@numba.njit(cache=True, nogil=True, parallel=True)
def _render(
    width: int,
    height: int,
    K: np.ndarray,
    D: np.ndarray,
    board2cam: np.ndarray,
    cols: int,
    rows: int,
    square: float,
    border: float,
    supersample: int,
    levels: np.ndarray,
) -> np.ndarray:
    """Mean sample value per pixel; levels = (background, white, black).

    Each sample stands for a cell of 1/supersample pixels; its value is the cell's coverage by
    the squares, estimated from the signed distances (in pixels, through the analytic
    Jacobian of the pixel -> board map) to the nearest grid lines, so nothing is quantised.
    """
    out = np.empty((height, width))
    fx, fy, cx, cy, skew = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    R = board2cam[:3, :3]
    t = board2cam[:3, 3]
    nx, ny, nz = R[0, 2], R[1, 2], R[2, 2]
    nt = nx * t[0] + ny * t[1] + nz * t[2]
    cell = 1.0 / supersample
    inv = cell * cell
    bg, white, black = levels[0], levels[1], levels[2]
    for r in numba.prange(height):
        x, y = 0.0, 0.0
        started = False
        for c in range(width):
            acc = 0.0
            for sr in range(supersample):
                v = r + (sr + 0.5) * cell - 0.5
                yd = (v - cy) / fy
                for sc in range(supersample):
                    u = c + (sc + 0.5) * cell - 0.5
                    xd = (u - cx - skew * yd) / fx
                    if not started:
                        x, y = xd, yd
                    x, y, a00, a01, a10, a11, ok = _undistort(xd, yd, x, y, D)
                    started = ok
                    value = bg
                    denom = nx * x + ny * y + nz
                    if ok and denom != 0.0 and nt / denom > 0.0:
                        lam = nt / denom
                        px = lam * x - t[0]
                        py = lam * y - t[1]
                        pz = lam - t[2]
                        bu = R[0, 0] * px + R[1, 0] * py + R[2, 0] * pz
                        bv = R[0, 1] * px + R[1, 1] * py + R[2, 1] * pz
                        # d(board)/d(x, y) = lam R^T (e - d n_e / (n.d)), d = (x, y, 1).
                        ex0 = 1.0 - x * nx / denom
                        ex1 = -y * nx / denom
                        ex2 = -nx / denom
                        ey0 = -x * ny / denom
                        ey1 = 1.0 - y * ny / denom
                        ey2 = -ny / denom
                        ux = lam * (R[0, 0] * ex0 + R[1, 0] * ex1 + R[2, 0] * ex2)
                        uy = lam * (R[0, 0] * ey0 + R[1, 0] * ey1 + R[2, 0] * ey2)
                        vx = lam * (R[0, 1] * ex0 + R[1, 1] * ex1 + R[2, 1] * ex2)
                        vy = lam * (R[0, 1] * ey0 + R[1, 1] * ey1 + R[2, 1] * ey2)
                        # d(x, y)/d(pixel) = A diag(1/fx, 1/fy) (skew folded into column 2).
                        gxu = a00 / fx
                        gxv = a01 / fy - a00 * skew / (fx * fy)
                        gyu = a10 / fx
                        gyv = a11 / fy - a10 * skew / (fx * fy)
                        gu = math.hypot(ux * gxu + uy * gyu, ux * gxv + uy * gyv)
                        gv = math.hypot(vx * gxu + vy * gyu, vx * gxv + vy * gyv)
                        # Signed distances in pixels to the board's outline and the checker area.
                        d_board = min(
                            (bu + square + border) / gu,
                            (cols * square + border - bu) / gu,
                            (bv + square + border) / gv,
                            (rows * square + border - bv) / gv,
                        )
                        d_area = min(
                            (bu + square) / gu,
                            (cols * square - bu) / gu,
                            (bv + square) / gv,
                            (rows * square - bv) / gv,
                        )
                        # Nearest interior grid line: the outer squares' colour reaches
                        # across the checker area's outline, where the area ramp blends it.
                        ku = min(max(round(bu / square), 0), cols - 1)
                        kv = min(max(round(bv / square), 0), rows - 1)
                        su = (bu - ku * square) / gu
                        sv = (bv - kv * square) / gv
                        if ku % 2 != 0:
                            su = -su
                        if kv % 2 != 0:
                            sv = -sv
                        # +-1 ramps; their product is +1 on black squares, -1 on white ones.
                        s = (2.0 * _ramp(su, cell) - 1.0) * (2.0 * _ramp(sv, cell) - 1.0)
                        checker = white + (black - white) * 0.5 * (1.0 + s)
                        area = _ramp(d_area, cell)
                        value = bg + _ramp(d_board, cell) * (white - bg) + area * (checker - white)
                    acc += value
            out[r, c] = acc * inv
    return out


def _check_camera(camera: CameraInfo) -> tuple[np.ndarray, np.ndarray, int, int]:
    K = np.asarray(camera.K, dtype=np.float64)
    D = np.zeros(8)
    coeffs = np.asarray(camera.D, dtype=np.float64).ravel()
    if K.shape != (3, 3) or coeffs.size not in (4, 5, 8) or not np.isfinite(coeffs).all():
        msg = (
            f"Expected a camera with K (3, 3) and 4, 5 or 8 distortion coefficients, got K "
            f"{K.shape} and {coeffs.size}."
        )
        raise InputError(msg)
    D[: coeffs.size] = coeffs
    return K, D, int(camera.width), int(camera.height)


def render_board(
    camera: CameraInfo,
    board: Checkerboard,
    board2cam,
    *,
    supersample: int = 2,
    border: float | None = None,
    levels: tuple[float, float, float] = (110.0, 225.0, 25.0),
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Render the board seen by a (distorted) camera, anti-aliased.

    Parameters
    ----------
    camera : edgeparts.camera.CameraInfo
        Raw camera: ``K``, ``D`` (plumb_bob or rational_polynomial), ``width``, ``height``.
    board : Checkerboard
    board2cam : array_like of shape (4, 4) or (n, 4, 4), metres
        Board frame to camera optical frame.
    supersample : int
        Samples per pixel along each axis (``supersample**2`` per pixel).
    border : float, metres, optional
        White margin around the outer squares; default half a square.
    levels : (float, float, float)
        Grey levels of the background, the white squares and the black squares.
    noise : float, grey levels
        Standard deviation of Gaussian noise added to each pixel (needs ``rng``).
    rng : numpy.random.Generator, optional

    Returns
    -------
    ndarray of shape (height, width) or (n, height, width), uint8
    """
    K, D, width, height = _check_camera(camera)
    poses = check_transforms(np.asarray(board2cam, dtype=np.float64).reshape(-1, 4, 4), "board2cam")
    single = np.ndim(board2cam) == 2
    ss = check_count(supersample, "supersample")
    margin = (
        0.5 * board.square if border is None else check_scalar("border", border, allow_zero=True)
    )
    noise = check_scalar("noise", noise, "grey levels", allow_zero=True)
    if noise > 0 and rng is None:
        msg = "Expected an rng (np.random.default_rng(seed)) with noise > 0, got None."
        raise InputError(msg)
    grey = np.asarray(levels, dtype=np.float64)
    images = np.empty((len(poses), height, width), np.uint8)
    for k, pose in enumerate(poses):
        img = _render(
            width, height, K, D, np.ascontiguousarray(pose), board.cols, board.rows,
            board.square, margin, ss, grey,
        )  # fmt: skip
        if noise > 0:
            img = img + check_rng(rng).normal(0.0, noise, img.shape)
        images[k] = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return images[0] if single else images


def random_board_poses(
    n: int,
    rng: np.random.Generator,
    board: Checkerboard,
    cameras: Sequence[CameraInfo],
    ref2cams=None,
    *,
    distance: tuple[float, float] = (0.35, 0.6),
    tilt: tuple[float, float] = (0.1, 0.6),
    roll: float = 0.5,
    border: float | None = None,
    margin: float = 8.0,
    max_tries: int = 10_000,
) -> np.ndarray:
    """Random board poses with the whole board in view of every camera.

    Parameters
    ----------
    n : int
    rng : numpy.random.Generator
    board : Checkerboard
    cameras : sequence of edgeparts.camera.CameraInfo
        The cameras that must see the board (e.g. ``[left, right]`` of a rig).
    ref2cams : array_like of shape (m, 4, 4), metres, optional
        Reference frame to each camera; default identity for the first camera and every
        other (pass ``[np.eye(4), left2right]`` for a stereo rig with the left as reference).
    distance : (float, float), metres
        Range of the distance of the board centre from the reference origin.
    tilt : (float, float), radians
        Range of the angle between the board normal and the reference viewing ray.
    roll : float, radians
        The board turns about its normal by up to this angle either way.
    border : float, metres, optional
        White margin that must stay in view too; default half a square.
    margin : float, pixels
        Keep the board at least this far inside every image.
    max_tries : int

    Returns
    -------
    board2ref : ndarray of shape (n, 4, 4)
        Board frame to the reference frame (the first camera for the default
        ``ref2cams``).
    """
    n = check_count(n, "n")
    rng = check_rng(rng)
    near, far = (check_scalar("distance", d) for d in distance)
    tmin, tmax = (check_scalar("tilt", a, "radians", allow_zero=True) for a in tilt)
    if far < near or tmax < tmin or tmax >= math.pi / 2:
        msg = (
            "Expected distance (near <= far) and tilt (min <= max < pi/2) ranges, got "
            f"{distance} and {tilt}."
        )
        raise InputError(msg)
    infos = [_check_camera(c) for c in cameras]
    if not infos:
        msg = "Expected at least one camera, got none."
        raise InputError(msg)
    extra = 0.5 * board.square if border is None else border
    outline = board.extent(extra)
    # Densify the outline so that distortion cannot bend an edge out of view unseen.
    s = np.linspace(0.0, 1.0, 9)[:, None]
    edges = np.concatenate([outline[i] + s * (outline[(i + 1) % 4] - outline[i]) for i in range(4)])
    centre = outline.mean(axis=0)
    refs = (
        np.repeat(np.eye(4)[None], len(infos), axis=0)
        if ref2cams is None
        else check_transforms(ref2cams, "ref2cams")
    )
    if len(refs) != len(infos):
        msg = f"Expected one ref2cam transform per camera ({len(infos)}), got {len(refs)}."
        raise InputError(msg)
    K0, D0, w0, h0 = infos[0]
    poses: list[np.ndarray] = []
    for _ in range(max_tries):
        # A viewing ray through a random point of the first camera's central image region.
        pixel = np.array([[rng.uniform(0.25, 0.75) * w0, rng.uniform(0.25, 0.75) * h0]])
        xy = cv2.undistortPoints(pixel.reshape(1, 1, 2), K0, D0).reshape(2)
        ray = np.array([xy[0], xy[1], 1.0])
        ray /= np.linalg.norm(ray)
        ref2first = refs[0]
        ray_ref = ref2first[:3, :3].T @ ray
        origin = -ref2first[:3, :3].T @ ref2first[:3, 3]
        position = origin + rng.uniform(near, far) * ray_ref
        # Face the ray, roll about the normal, tilt about a random in-plane axis.
        z = ray_ref
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        R = R @ matrix_from_rotvec(np.array([0.0, 0.0, rng.uniform(-roll, roll)]))
        phi = rng.uniform(0.0, 2.0 * math.pi)
        axis = np.array([math.cos(phi), math.sin(phi), 0.0])
        R = R @ matrix_from_rotvec(axis * rng.uniform(tmin, tmax))
        pose = np.eye(4)
        pose[:3, :3] = R
        pose[:3, 3] = position - R @ centre
        if all(
            _in_view(edges, K, D, w, h, ref2cam @ pose, margin)
            for (K, D, w, h), ref2cam in zip(infos, refs, strict=True)
        ):
            poses.append(pose)
            if len(poses) == n:
                return np.stack(poses)
    msg = (
        f"Expected to place {n} boards in view within {max_tries} tries, placed {len(poses)}; "
        "widen the distance range or lower the tilt."
    )
    raise InputError(msg)


def _in_view(points, K, D, w, h, board2cam, margin) -> bool:
    cam = points @ board2cam[:3, :3].T + board2cam[:3, 3]
    if (cam[:, 2] <= 0.05).any():
        return False
    # The board's printed side must face the camera: its z axis points away from it.
    normal = board2cam[:3, 2]
    if normal @ board2cam[:3, 3] <= 0:
        return False
    uv = project_points(points, K, D, board2cam)
    inside = (uv[:, 0] >= margin) & (uv[:, 0] <= w - 1 - margin)
    inside &= (uv[:, 1] >= margin) & (uv[:, 1] <= h - 1 - margin)
    return bool(inside.all())
