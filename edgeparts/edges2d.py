"""Short edge segments in one image, located to a few hundredths of a pixel.

:func:`detect_segments` is the 2D half of the stereo edge pipeline of :mod:`edgeparts.edges`
(the "short edge segments" of the paper's Sec. V-B, ref. [30]):

1. grey conversion and a Gaussian smoothing (on int16 in 1/64 grey levels: no rounding);
2. Sobel gradients (3 x 3, in 1/128 grey levels per pixel) and Canny hysteresis on them;
3. sub-pixel localisation of every Canny pixel: a least-squares parabola through the *log*
   of the gradient magnitude at five samples along the row or the column closest to the
   gradient direction (a Gaussian fit: exact for a Gaussian-blurred step, where the plain
   three-point parabola has a pixel-locking bias of up to 0.1 px), so each point is where
   the edge crosses that row or column;
4. chaining of the Canny pixels into 8-connected curves (compiled), split at corners (where
   the gradient turns by more than ``max_turn``) and cut into pieces of about
   ``segment_points`` points; a total-least-squares line through each piece's sub-pixel
   points, replaced by a parabola where that fits significantly better (curved edges), and
   rejection of pieces that are not smooth (RMS residual) or whose gradients disagree with
   the line's normal or with each other's sign;
5. per segment: polarity, contrast and the mean colour a few pixels either side.

Pixels are (x right, y down) with the centre of the top-left pixel at (0, 0). A validity
mask (for example the valid area of a rectified image, whose border Canny would fire on)
is eroded by ``mask_erosion`` pixels before use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numba
import numpy as np

from edgeparts.errors import InputError

__all__ = ["EdgeSegments2D", "EdgeSettings", "detect_segments", "side_points"]

# Gradients are int16 in 1/128 grey levels per pixel (|g| <= 127.5 grey/px fits).
_GRADIENT_SCALE = 128.0
# Pixels: the localisation noise assumed at least, in the curvature test.
_NOISE_FLOOR = 0.01


def _readonly(a: np.ndarray, dtype: type | np.dtype) -> np.ndarray:
    out = np.array(a, dtype=dtype, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class EdgeSettings:
    """Parameters of :func:`detect_segments` (pixels and grey levels of 0-255 images).

    Parameters
    ----------
    smoothing : float, default 1.0
        Standard deviation (px) of the Gaussian applied to the grey image before the
        gradients; 0 for none. About 1 px makes the gradient profile Gaussian enough for an
        unbiased sub-pixel fit (0.01 px typical on a sharp step, 0.03 px at worst).
    low_threshold, high_threshold : float, default 3.0, 8.0
        Canny hysteresis thresholds on the gradient magnitude, grey levels per pixel.
    segment_points : int, default 7
        Edge points per segment; a chain of ``L`` points is cut into ``round(L / 7)`` pieces
        of equal size (one point per row or column crossed: 7 points span 7-10 px).
    min_points : int, default 5
        Shorter chains or pieces are dropped.
    max_residual : float, default 0.1
        Largest RMS distance (px) of a piece's points from its fitted line.
    max_gradient_angle : float, default 0.35
        Largest angle (radians, ~20 deg) between the line's normal and the mean gradient.
    max_turn : float, default 0.5
        Chains are split where the gradient turns by more than this (radians, ~29 deg)
        between the points two before and two after (corners, junctions); those points
        are dropped. A circle of radius 8 px turns by that much over 4 px.
    curvature_test : float, default 10.0
        F statistic (1 degree of freedom) above which a piece's points are fitted with a
        parabola instead of a line (curved edges: the position and tangent at the centre
        are then those of the curve, not of its chord); the noise is floored at 0.01 px.
    side_offset : float, default 2.5
        Distance (px) from the line at which the side colours are sampled (bilinear, at the
        segment centre and +-``side_offset`` along it).
    mask_erosion : int, default 3
        Pixels removed from the edge of a validity mask before use.
    border : int, default 3
        Pixels at the image border where no edge is reported (the 5-sample fit needs 2).
    """

    smoothing: float = 1.0
    low_threshold: float = 3.0
    high_threshold: float = 8.0
    segment_points: int = 7
    min_points: int = 5
    max_residual: float = 0.1
    max_gradient_angle: float = 0.35
    max_turn: float = 0.5
    curvature_test: float = 10.0
    side_offset: float = 2.5
    mask_erosion: int = 3
    border: int = 3

    def __post_init__(self) -> None:
        for name in (
            "low_threshold",
            "high_threshold",
            "max_residual",
            "side_offset",
            "curvature_test",
        ):
            _positive(name, getattr(self, name))
        _positive("smoothing", self.smoothing, allow_zero=True)
        for name in ("max_gradient_angle", "max_turn"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 < value < math.pi / 2):
                msg = f"Expected {name} in (0, pi/2) radians, got {value!r}."
                raise InputError(msg)
        if self.high_threshold < self.low_threshold:
            msg = (
                f"Expected high_threshold >= low_threshold, got {self.high_threshold!r} < "
                f"{self.low_threshold!r}."
            )
            raise InputError(msg)
        for name, lowest in (("segment_points", 3), ("min_points", 3), ("border", 3)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < lowest:
                msg = f"Expected {name} to be an integer >= {lowest}, got {value!r}."
                raise InputError(msg)
        erosion = self.mask_erosion
        if isinstance(erosion, bool) or not isinstance(erosion, int) or erosion < 0:
            msg = f"Expected mask_erosion to be an integer >= 0, got {erosion!r}."
            raise InputError(msg)
        if self.min_points > self.segment_points:
            msg = (
                f"Expected min_points <= segment_points, got {self.min_points} > "
                f"{self.segment_points}."
            )
            raise InputError(msg)


def _positive(name: str, value: object, *, allow_zero: bool = False) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):  # type: ignore[operator]
        valid = ">= 0" if allow_zero else "> 0"
        msg = f"Expected {name} to be a finite number {valid}, got {value!r}."
        raise InputError(msg)


@dataclass(frozen=True, eq=False)
class EdgeSegments2D:
    """Straight edge segments of one image (read-only arrays, one row per segment).

    Attributes
    ----------
    positions : ndarray of shape (n, 2), pixels
        Segment centres (the mean of the sub-pixel points, on the fitted line).
    directions : ndarray of shape (n, 2)
        Unit directions, canonical: pointing down the image (``dy > 0``, or ``dx > 0`` when
        ``dy == 0``).
    polarity : ndarray of shape (n,), int8
        +1 if the intensity increases towards the normal ``(dy, -dx)`` of the direction
        (the image's right for a downward segment), else -1.
    contrast : ndarray of shape (n,)
        Mean gradient magnitude at the segment's points, grey levels per pixel.
    colours : ndarray of shape (n, 2, 3)
        Mean colour (the image's channels and units; grey images repeat the value) at
        ``side_offset`` px on the side of the normal ``(dy, -dx)`` (``[:, 0]``) and on the
        opposite side (``[:, 1]``).
    length : ndarray of shape (n,), pixels
        Extent of the points along the line.
    residual : ndarray of shape (n,), pixels
        RMS distance of the points from the fitted line or parabola.
    curvature : ndarray of shape (n,), 1 / pixels
        Signed curvature along the normal ``(dy, -dx)``: near the centre the segment is
        ``position + t d + curvature t^2 / 2 (dy, -dx)``. Zero unless a parabola fits the
        points significantly better than a line (``curvature_test``); ``positions`` and
        ``directions`` are then the parabola's point and tangent at the centre.
    counts : ndarray of shape (n,), int
        Points in the segment.
    chain : ndarray of shape (n,), int
        The corner-free run of chained edge points the segment was cut from: consecutive
        rows with the same ``chain`` are neighbours along one curve.
    image_size : (int, int)
        (width, height) of the image.
    """

    positions: np.ndarray
    directions: np.ndarray
    polarity: np.ndarray
    contrast: np.ndarray
    colours: np.ndarray
    length: np.ndarray
    residual: np.ndarray
    curvature: np.ndarray
    counts: np.ndarray
    chain: np.ndarray
    image_size: tuple[int, int] = field(default=(0, 0))

    def __post_init__(self) -> None:
        n = len(self.positions)
        floats = (
            "positions",
            "directions",
            "contrast",
            "colours",
            "length",
            "residual",
            "curvature",
        )
        for name in floats:
            object.__setattr__(self, name, _readonly(getattr(self, name), np.float64))
        object.__setattr__(self, "polarity", _readonly(self.polarity, np.int8))
        object.__setattr__(self, "counts", _readonly(self.counts, np.int64))
        object.__setattr__(self, "chain", _readonly(self.chain, np.int64))
        shapes = {
            "positions": (n, 2),
            "directions": (n, 2),
            "polarity": (n,),
            "contrast": (n,),
            "colours": (n, 2, 3),
            "length": (n,),
            "residual": (n,),
            "curvature": (n,),
            "counts": (n,),
            "chain": (n,),
        }
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                msg = f"Expected {name} with shape {shape}, got {getattr(self, name).shape}."
                raise InputError(msg)

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def normals(self) -> np.ndarray:
        """ndarray of shape (n, 2): the normals ``(dy, -dx)`` that ``polarity`` refers to."""
        return np.stack([self.directions[:, 1], -self.directions[:, 0]], axis=1)

    def endpoints(self) -> np.ndarray:
        """ndarray of shape (n, 2, 2), pixels: the two ends ``centre -+ length/2 * d``."""
        half = 0.5 * self.length[:, None] * self.directions
        return np.stack([self.positions - half, self.positions + half], axis=1)


def _grey(image: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(grey uint8 image, the image as contiguous uint8) of a uint8/uint16 image."""
    array = np.asarray(image)
    if array.dtype not in (np.uint8, np.uint16):
        msg = f"Expected {name} of dtype uint8 or uint16, got {array.dtype}."
        raise InputError(msg)
    if not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] in (1, 3))):
        msg = f"Expected {name} with shape (h, w) or (h, w, 1|3), got {array.shape}."
        raise InputError(msg)
    if min(array.shape[:2]) < 16:
        size = f"{array.shape[1]} x {array.shape[0]}"
        msg = f"Expected {name} of at least 16 x 16 pixels, got {size}."
        raise InputError(msg)
    if array.dtype == np.uint16:
        array = cv2.convertScaleAbs(array, alpha=255.0 / 65535.0)
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    array = np.ascontiguousarray(array)
    if array.ndim == 2:
        return array, array
    return cv2.cvtColor(array, cv2.COLOR_BGR2GRAY), array


def _gradients(grey: np.ndarray, smoothing: float) -> tuple[np.ndarray, np.ndarray]:
    """Sobel 3 x 3 gradients of the grey image after a Gaussian blur, int16 in 1/128 grey
    levels per pixel (the blur runs on int16 in 1/64 grey levels: no rounding to 8 bits)."""
    fine: np.ndarray = grey.astype(np.int16) * np.int16(64)
    if smoothing > 0:
        radius = max(1, math.ceil(3.0 * smoothing))
        fine = cv2.GaussianBlur(
            fine, (2 * radius + 1, 2 * radius + 1), smoothing, borderType=cv2.BORDER_REPLICATE
        )
    # Sobel 3 x 3 is 8 x the derivative: 64 * 8 * scale = 128
    scale = _GRADIENT_SCALE / (64.0 * 8.0)
    gx = cv2.Sobel(fine, cv2.CV_16S, 1, 0, ksize=3, scale=scale, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(fine, cv2.CV_16S, 0, 1, ksize=3, scale=scale, borderType=cv2.BORDER_REPLICATE)
    return gx, gy


def _valid_mask(mask: object, shape: tuple[int, int], settings: EdgeSettings) -> np.ndarray:
    """uint8 (h, w) map of where edges may be: the eroded mask minus the border."""
    h, w = shape
    valid = np.zeros((h, w), np.uint8)
    b = settings.border
    valid[b : h - b, b : w - b] = 1
    if mask is None:
        return valid
    m = np.asarray(mask)
    if m.shape != (h, w):
        msg = f"Expected mask with shape {(h, w)} (the image's), got {m.shape}."
        raise InputError(msg)
    ok: np.ndarray = np.asarray(m != 0, dtype=np.uint8)
    if settings.mask_erosion > 0:
        k = 2 * settings.mask_erosion + 1
        # outside the image counts as valid, so only the mask's own border is eroded
        ok = cv2.erode(ok, np.ones((k, k), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    return np.asarray(valid & ok, dtype=np.uint8)


@numba.njit(cache=True, nogil=True)
def _trace(edges, candidates, gx, gy, segment_points, min_points, cos_turn):  # pragma: no cover
    """Chain the nonzero pixels of ``edges`` and locate each to sub-pixel accuracy.

    ``edges`` is (h, w) uint8 with a zero border of at least 3 px, ``candidates`` the flat
    indices of its nonzero pixels in raster order, ``gx, gy`` (h, w) int16 gradients. Chains
    start at end points (one 8-neighbour), then at any pixel left (closed curves); each step
    prefers 4-neighbours to diagonal ones, and the corner pixel of a staircase (a
    4-neighbour with an unvisited diagonal neighbour next to it) is skipped, so a chain has
    one point per row or column it crosses. A chain stops where no unvisited neighbour is
    left (the branches of a junction become chains of their own). Chains of at least
    ``min_points`` are cut into ``round(L / segment_points)`` pieces of equal size.

    Returns (px, py, qx, qy, piece, runs): sub-pixel points, their gradients and the piece
    of each point (-1: short chain or failed fit), in chain order, and the run (corner-free
    part of a chain) of each piece.
    """
    h, w = edges.shape
    dys = (0, 1, 0, -1, 1, 1, -1, -1)
    dxs = (1, 0, -1, 0, 1, -1, 1, -1)
    n = candidates.shape[0]
    ys = np.empty(n, np.int32)
    xs = np.empty(n, np.int32)
    piece = np.full(n, -1, np.int32)
    runs = np.empty(n + 1, np.int64)
    n_runs = 0
    visited = np.zeros((h, w), np.uint8)
    count = 0
    n_pieces = 0
    for sweep in range(2):
        for c in range(n):
            y0 = candidates[c] // w
            x0 = candidates[c] % w
            if visited[y0, x0]:
                continue
            if sweep == 0:
                k = 0
                for j in range(8):
                    if edges[y0 + dys[j], x0 + dxs[j]]:
                        k += 1
                if k != 1:
                    continue
            start = count
            y = y0
            x = x0
            while True:
                visited[y, x] = 1
                ys[count] = y
                xs[count] = x
                count += 1
                found = False
                for j in range(8):
                    yy = y + dys[j]
                    xx = x + dxs[j]
                    if edges[yy, xx] and not visited[yy, xx]:
                        found = True
                        if j < 4:
                            for s in (-1, 1):
                                cy = yy + s * dxs[j]
                                cx = xx + s * dys[j]
                                if edges[cy, cx] and not visited[cy, cx]:
                                    visited[yy, xx] = 1
                                    yy = cy
                                    xx = cx
                                    break
                        y = yy
                        x = xx
                        break
                if not found:
                    break
            # split at corners: where the gradient turns by more than max_turn between the
            # points two before and two after; those points are dropped
            run = start
            for i in range(start, count + 1):
                corner = False
                if i < count:
                    a = max(i - 2, start)
                    b = min(i + 2, count - 1)
                    ga_x = float(gx[ys[a], xs[a]])
                    ga_y = float(gy[ys[a], xs[a]])
                    gb_x = float(gx[ys[b], xs[b]])
                    gb_y = float(gy[ys[b], xs[b]])
                    dot = ga_x * gb_x + ga_y * gb_y
                    norm = np.sqrt((ga_x * ga_x + ga_y * ga_y) * (gb_x * gb_x + gb_y * gb_y))
                    corner = dot < cos_turn * norm
                if i < count and not corner:
                    continue
                length = i - run
                if length >= min_points:
                    pieces = max(1, int(length / segment_points + 0.5))
                    for k in range(length):
                        piece[run + k] = n_pieces + (k * pieces) // length
                    for k in range(pieces):
                        runs[n_pieces + k] = n_runs
                    n_pieces += pieces
                    n_runs += 1
                run = i + 1
    px = np.empty(count)
    py = np.empty(count)
    qx = np.empty(count)
    qy = np.empty(count)
    logs = np.empty(5)
    for i in range(count):
        if piece[i] < 0:
            px[i] = py[i] = qx[i] = qy[i] = 0.0
            continue
        y = ys[i]
        x = xs[i]
        gxi = float(gx[y, x])
        gyi = float(gy[y, x])
        qx[i] = gxi
        qy[i] = gyi
        sx = 1 if abs(gxi) >= abs(gyi) else 0
        sy = 1 - sx
        for k in range(5):
            a = float(gx[y + (k - 2) * sy, x + (k - 2) * sx])
            b = float(gy[y + (k - 2) * sy, x + (k - 2) * sx])
            logs[k] = 0.5 * np.log(max(a * a + b * b, 1e-12))
        # least-squares quadratic c2 k^2 + c1 k + c0 through the five log magnitudes
        c1 = (2.0 * (logs[4] - logs[0]) + (logs[3] - logs[1])) / 10.0
        c2 = (2.0 * (logs[0] + logs[4]) - (logs[1] + logs[3]) - 2.0 * logs[2]) / 14.0
        delta = 0.0
        if c2 < 0.0:
            delta = -c1 / (2.0 * c2)
        if c2 >= 0.0 or abs(delta) > 0.75:
            piece[i] = -1
            delta = 0.0
        px[i] = x + delta * sx
        py[i] = y + delta * sy
    return px, py, qx, qy, piece[:count], runs[:n_pieces]


@numba.njit(cache=True, nogil=True)
def _fit_pieces(px, py, qx, qy, piece, m):  # pragma: no cover
    """Total-least-squares line and parabola of each piece.

    Returns (m, 14) rows of (count, cx, cy, ux, uy, rms residual of the line, length,
    sum g.n, sum |g.n|, sum |g|, a0, a1, a2, residual sum of squares of the parabola): the
    line through the mean (cx, cy) with the canonical direction u (down the image), its
    normal ``n = (uy, -ux)``, and the least-squares parabola ``s = a0 + a1 t + a2 t^2`` of
    the points' offsets s along n against their positions t along u.
    """
    out = np.zeros((m, 14))
    for i in range(px.shape[0]):
        k = piece[i]
        if k >= 0:
            out[k, 0] += 1.0
            out[k, 1] += px[i]
            out[k, 2] += py[i]
    for k in range(m):
        if out[k, 0] > 0:
            out[k, 1] /= out[k, 0]
            out[k, 2] /= out[k, 0]
    mom = np.zeros((m, 3))
    for i in range(px.shape[0]):
        k = piece[i]
        if k >= 0:
            ex = px[i] - out[k, 1]
            ey = py[i] - out[k, 2]
            mom[k, 0] += ex * ex
            mom[k, 1] += ey * ey
            mom[k, 2] += ex * ey
    t_min = np.full(m, np.inf)
    t_max = np.full(m, -np.inf)
    for k in range(m):
        c = out[k, 0]
        if c < 2:
            continue
        sxx = mom[k, 0] / c
        syy = mom[k, 1] / c
        sxy = mom[k, 2] / c
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
        ux = np.cos(theta)
        uy = np.sin(theta)
        if uy < 0 or (uy == 0 and ux < 0):
            ux = -ux
            uy = -uy
        half = 0.5 * (sxx - syy)
        lam = 0.5 * (sxx + syy) - np.sqrt(half * half + sxy * sxy)
        out[k, 3] = ux
        out[k, 4] = uy
        out[k, 5] = np.sqrt(max(lam, 0.0))
    sums = np.zeros((m, 6))  # t^2, t^3, t^4, s t, s t^2, s^2
    for i in range(px.shape[0]):
        k = piece[i]
        if k < 0 or out[k, 0] < 2:
            continue
        ux = out[k, 3]
        uy = out[k, 4]
        ex = px[i] - out[k, 1]
        ey = py[i] - out[k, 2]
        t = ex * ux + ey * uy
        sn = ex * uy - ey * ux
        t_min[k] = min(t_min[k], t)
        t_max[k] = max(t_max[k], t)
        gn = qx[i] * uy - qy[i] * ux
        out[k, 7] += gn
        out[k, 8] += abs(gn)
        out[k, 9] += np.sqrt(qx[i] * qx[i] + qy[i] * qy[i])
        t2 = t * t
        sums[k, 0] += t2
        sums[k, 1] += t2 * t
        sums[k, 2] += t2 * t2
        sums[k, 3] += sn * t
        sums[k, 4] += sn * t2
        sums[k, 5] += sn * sn
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for k in range(m):
        c = out[k, 0]
        if c < 2:
            continue
        out[k, 6] = t_max[k] - t_min[k]
        out[k, 13] = sums[k, 5]  # the line's, unless the parabola is determined
        if c < 4:
            continue
        # normal equations of [1, t, t^2] (sum t = sum s = 0 about the mean)
        A[0, 0] = c
        A[0, 1] = 0.0
        A[0, 2] = sums[k, 0]
        A[1, 0] = 0.0
        A[1, 1] = sums[k, 0]
        A[1, 2] = sums[k, 1]
        A[2, 0] = sums[k, 0]
        A[2, 1] = sums[k, 1]
        A[2, 2] = sums[k, 2]
        b[0] = 0.0
        b[1] = sums[k, 3]
        b[2] = sums[k, 4]
        det = np.linalg.det(A)
        if abs(det) <= 1e-12 * max(1.0, sums[k, 2]) ** 3:
            continue
        a = np.linalg.solve(A, b)
        out[k, 10] = a[0]
        out[k, 11] = a[1]
        out[k, 12] = a[2]
        out[k, 13] = max(sums[k, 5] - (a[1] * b[1] + a[2] * b[2]), 0.0)
    return out


def side_points(centres: np.ndarray, directions: np.ndarray, offset: float) -> np.ndarray:
    """Where the side colours of segments are sampled.

    Parameters
    ----------
    centres, directions : ndarray of shape (n, 2)
        Segment centres (pixels) and unit directions.
    offset : float
        Pixels from the line, and between the samples along it.

    Returns
    -------
    ndarray of shape (n, 2, 3, 2), pixels
        For each segment, side (``+(dy, -dx)`` first) and sample (at ``-offset, 0,
        +offset`` along the segment), the point.
    """
    normals = np.stack([directions[:, 1], -directions[:, 0]], axis=1)
    along = np.array([-offset, 0.0, offset])
    base = centres[:, None, :] + along[None, :, None] * directions[:, None, :]  # (n, 3, 2)
    return np.stack(
        [base + offset * normals[:, None, :], base - offset * normals[:, None, :]], axis=1
    )


def _sample(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Bilinear samples of an image at (..., 2) points -> (..., 3) float64."""
    shape = points.shape[:-1]
    flat = points.reshape(1, -1, 2).astype(np.float32)
    out = cv2.remap(
        image, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    out = out.reshape((*shape, -1)).astype(np.float64)
    if out.shape[-1] == 1:
        out = np.repeat(out, 3, axis=-1)
    return out


def _empty(width: int, height: int) -> EdgeSegments2D:
    z = np.zeros(0)
    return EdgeSegments2D(
        np.zeros((0, 2)),
        np.zeros((0, 2)),
        np.zeros(0, np.int8),
        z,
        np.zeros((0, 2, 3)),
        z,
        z,
        z,
        np.zeros(0, np.int64),
        np.zeros(0, np.int64),
        (width, height),
    )


def detect_segments(
    image: np.ndarray,
    *,
    mask: np.ndarray | None = None,
    settings: EdgeSettings | None = None,
) -> EdgeSegments2D:
    """Detect short straight edge segments with sub-pixel positions in one image.

    Parameters
    ----------
    image : ndarray of shape (h, w) or (h, w, 3), uint8 or uint16
        Grey or colour image (BGR, as ``cv2.imread`` gives; only the grey weights depend on
        the order); uint16 is scaled to 0-255 first.
    mask : ndarray of shape (h, w), optional
        Nonzero where the image is valid; eroded by ``settings.mask_erosion`` px.
    settings : EdgeSettings, optional
        Defaults to ``EdgeSettings()``.

    Returns
    -------
    EdgeSegments2D
        The segments, in chain order.

    Raises
    ------
    InputError
        A wrong dtype or shape, or a mask of another size.
    """
    settings = EdgeSettings() if settings is None else settings
    if not isinstance(settings, EdgeSettings):
        msg = f"Expected settings to be an EdgeSettings, got {type(settings).__name__}."
        raise InputError(msg)
    grey, colour = _grey(image, "image")
    h, w = grey.shape
    valid = _valid_mask(mask, (h, w), settings)
    gx, gy = _gradients(grey, float(settings.smoothing))
    edges = cv2.Canny(
        gx,
        gy,
        settings.low_threshold * _GRADIENT_SCALE,
        settings.high_threshold * _GRADIENT_SCALE,
        L2gradient=True,
    )
    edges = np.asarray(edges & valid, dtype=np.uint8)
    found = cv2.findNonZero(edges)  # raster order, None if empty
    if found is None:
        return _empty(w, h)
    found = found.reshape(-1, 2)
    candidates = found[:, 1].astype(np.int64) * w + found[:, 0]
    px, py, qx, qy, piece, runs = _trace(
        edges,
        candidates,
        gx,
        gy,
        settings.segment_points,
        settings.min_points,
        math.cos(settings.max_turn),
    )
    fit = _fit_pieces(px, py, qx, qy, piece, len(runs))
    cnt = fit[:, 0]
    gsum, gabs, msum = fit[:, 7], fit[:, 8], fit[:, 9]
    # a parabola replaces the line where it fits significantly better (F-test, 1 dof)
    rss_line = cnt * fit[:, 5] ** 2
    rss_quad = fit[:, 13]
    dof = np.maximum(cnt - 3.0, 1.0)
    floor = dof * _NOISE_FLOOR**2
    f_stat = (rss_line - rss_quad) / (np.maximum(rss_quad, floor) / dof)
    curved = (cnt >= 5) & (f_stat > settings.curvature_test)
    residual = np.where(curved, np.sqrt(rss_quad / np.maximum(cnt, 1.0)), fit[:, 5])
    cos_limit = math.cos(settings.max_gradient_angle)
    good = (
        (cnt >= settings.min_points)
        & (residual <= settings.max_residual)
        & (np.abs(gsum) >= cos_limit * msum)  # gradients normal to the line
        & (np.abs(gsum) >= 0.95 * gabs)  # and of one sign
    )
    if not good.any():
        return _empty(w, h)
    fit, curved, residual = fit[good], curved[good], residual[good]
    u = fit[:, 3:5]
    n_line = np.stack([u[:, 1], -u[:, 0]], axis=1)
    a0, a1, a2 = (np.where(curved, fit[:, k], 0.0) for k in (10, 11, 12))
    centres = fit[:, 1:3] + a0[:, None] * n_line
    tangent = u + a1[:, None] * n_line
    norm = np.linalg.norm(tangent, axis=1)
    directions = tangent / norm[:, None]
    curvature = 2.0 * a2 / norm**3  # along n_line
    flip = (directions[:, 1] < 0) | ((directions[:, 1] == 0) & (directions[:, 0] < 0))
    directions[flip] *= -1.0
    curvature[flip] *= -1.0  # the normal flips with the direction
    fit[:, 7] *= np.where(flip, -1.0, 1.0)
    polarity = np.where(fit[:, 7] >= 0, 1, -1).astype(np.int8)
    contrast = fit[:, 9] / fit[:, 0] / _GRADIENT_SCALE
    colours = _sample(colour, side_points(centres, directions, settings.side_offset)).mean(axis=2)
    return EdgeSegments2D(
        centres,
        directions,
        polarity,
        contrast,
        colours,
        fit[:, 6],
        residual,
        curvature,
        fit[:, 0].astype(np.int64),
        runs[good],
        (w, h),
    )
