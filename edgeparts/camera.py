"""Pinhole cameras with lens distortion, rectified stereo rigs and their calibration files.

A :class:`CameraInfo` holds what a ROS ``sensor_msgs/CameraInfo`` holds (image size, K, D,
R, P, distortion model) with the same meaning: K and D describe the raw (distorted) image,
R rotates the camera's optical frame into its rectified frame and P projects points of the
rectified frame into the rectified image. A :class:`StereoRig` is a left/right pair of them
in the ROS stereo convention: both P share fx, fy, cx and cy, the left P has no translation
and the right P has ``P[0, 3] = Tx = -fx * baseline``. See ``docs/camera.md``.

Frames: the optical frame of a camera is x right, y down, z forward (REP 103). The rectified
frame of a camera is its optical frame rotated by R; the two rectified frames of a rig are
parallel and offset by the baseline along x, so a point projects onto the same row of both
rectified images.

Distortion models (:class:`DistortionModel`) follow OpenCV's coefficient order
``k1 k2 p1 p2 k3 [k4 k5 k6]``: ``plumb_bob`` takes 5 coefficients, ``rational_polynomial``
8. A shorter D is zero-padded (a missing higher-order term is a zero term; ROS drivers of
undistorted cameras publish an empty D); a longer D is an error.

Files: :func:`read_camera_info` / :func:`write_camera_info` speak the YAML of ROS
``camera_calibration_parsers``; :func:`camera_info_from_dict` also takes ROS message-style
keys (ROS 1 ``K D R P``, ROS 2 ``k d r p``); :func:`read_opencv_stereo` reads the
``cv2.FileStorage`` (YAML or XML) files of OpenCV's stereo calibration samples.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from edgeparts.errors import Choice, FileFormatError, InputError
from edgeparts.geometry import check_scalar, check_transforms
from edgeparts.io.files import write_text_atomic

__all__ = [
    "CameraInfo",
    "DistortionModel",
    "RectifiedPair",
    "StereoRig",
    "camera_info_from_dict",
    "camera_info_to_dict",
    "read_camera_info",
    "read_opencv_stereo",
    "write_camera_info",
]

# Tolerances: calibration files often hold 6 significant digits.
_ROTATION_ATOL = 1e-5  # max |R^T R - I| for R read from a file
_EXACT = 1e-9  # "is zero" / "is identity" for is_rectified
_SHARED_PX = 1e-3  # pixels: left and right P must agree on fx, fy, cx, cy


class DistortionModel(Choice):
    """The lens distortion models of ROS ``sensor_msgs/CameraInfo`` that edgeparts supports."""

    PLUMB_BOB = "plumb_bob"
    RATIONAL_POLYNOMIAL = "rational_polynomial"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("distortion model", "models")

    @property
    def n_coefficients(self) -> int:
        """Number of coefficients of D: 5 (plumb_bob) or 8 (rational_polynomial)."""
        return 5 if self is DistortionModel.PLUMB_BOB else 8


# ----------------------------------------------------------------------------- validation


def _fmt(arr: np.ndarray) -> str:
    return np.array2string(np.asarray(arr), precision=6, separator=", ", max_line_width=10_000)


def _matrix(
    value: object, shape: tuple[int, ...], name: str, where: str, error: type[InputError]
) -> np.ndarray:
    """Coerce to a finite float64 array of ``shape`` (any array whose size matches)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        arr = np.asarray(None)
    if arr.dtype.kind not in "iuf" or (arr.ndim == 0 and arr.dtype.kind == "O"):
        msg = f"Expected {name}{where} to be numbers, got {type(value).__name__} {value!r:.60}."
        raise error(msg)
    size = math.prod(shape)
    if arr.size != size:
        dims = "x".join(str(d) for d in shape)
        msg = f"Expected {name}{where} to hold {size} numbers ({dims}), got {arr.size}."
        raise error(msg)
    arr = arr.astype(np.float64).reshape(shape)
    if not np.isfinite(arr).all():
        msg = f"Expected {name}{where} to be finite numbers, got {_fmt(arr.ravel())}."
        raise error(msg)
    return arr


def _size(value: object, name: str, where: str, error: type[InputError]) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) <= 0:
        msg = f"Expected {name}{where} to be a positive integer (pixels), got {value!r}."
        raise error(msg)
    return int(value)


def _intrinsics(M: np.ndarray, name: str, where: str, error: type[InputError]) -> None:
    """Check that the (3, 3) block is [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], fx, fy > 0."""
    ok = (
        M[0, 0] > 0
        and M[1, 1] > 0
        and M[0, 1] == 0
        and M[1, 0] == 0
        and M[2, 0] == 0
        and M[2, 1] == 0
        and abs(M[2, 2] - 1.0) <= _EXACT
    )
    if not ok:
        msg = (
            f"Expected {name}{where} to be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 "
            f"(upper-triangular, no skew), got {_fmt(M)}."
        )
        raise error(msg)


def _rotation(value: object, name: str, where: str, error: type[InputError]) -> np.ndarray:
    R = _matrix(value, (3, 3), name, where, error)
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > _ROTATION_ATOL or np.linalg.det(R) < 0:
        msg = (
            f"Expected {name}{where} to be a rotation matrix (orthonormal within "
            f"{_ROTATION_ATOL:g}, determinant +1), got {_fmt(R)}."
        )
        raise error(msg)
    return R


_FIELDS = ("width", "height", "K", "D", "distortion_model", "R", "P")
_Fields = tuple[object, object, object, object, object, object, object]


def _validated(
    width: object,
    height: object,
    K: object,
    D: object,
    model: object,
    R: object,
    P: object,
    *,
    keys: tuple[str, str, str, str, str, str, str] = _FIELDS,
    where: str = "",
    error: type[InputError] = InputError,
) -> tuple[int, int, np.ndarray, np.ndarray, DistortionModel, np.ndarray, np.ndarray]:
    """Validate the fields of a camera; messages name ``keys`` and end with ``where``."""
    kw, kh, kK, kD, kM, kR, kP = keys
    w = _size(width, kw, where, error)
    h = _size(height, kh, where, error)
    try:
        m = DistortionModel.parse(model)
    except InputError:
        valid = ", ".join(repr(x.value) for x in DistortionModel)
        msg = f"Unknown {kM} {model!r}{where}; valid models are {valid}."
        raise error(msg) from None
    Km = _matrix(K, (3, 3), kK, where, error)
    _intrinsics(Km, kK, where, error)
    d = np.asarray(D if D is not None else [], dtype=object).ravel()
    if d.size > m.n_coefficients:
        msg = (
            f"Expected {kD}{where} to have at most {m.n_coefficients} coefficients for "
            f"{m.value}, got {d.size}."
        )
        raise error(msg)
    Dv = np.zeros(m.n_coefficients)
    if d.size:
        Dv[: d.size] = _matrix(list(d), (d.size,), kD, where, error)
    Rm = np.eye(3) if R is None else _rotation(R, kR, where, error)
    if P is None:
        Pm = np.hstack([Km, np.zeros((3, 1))])
    else:
        Pm = _matrix(P, (3, 4), kP, where, error)
        _intrinsics(Pm[:, :3], f"the left 3x3 block of {kP}", where, error)
    return w, h, Km, Dv, m, Rm, Pm


def _frozen(arr: np.ndarray) -> np.ndarray:
    out = np.array(arr, dtype=np.float64, copy=True)
    out.flags.writeable = False
    return out


def _read_only_view(arr: np.ndarray) -> np.ndarray:
    view = arr.view()
    view.flags.writeable = False
    return view


def _check_pixels(pixels: object, name: str) -> np.ndarray:
    arr = np.asarray(pixels, dtype=np.float64) if _numeric(pixels) else None
    if arr is None or arr.ndim != 2 or arr.shape[1] != 2:
        shape = getattr(np.asarray(pixels, dtype=object), "shape", None)
        msg = f"Expected {name} with shape (n, 2), got {shape}."
        raise InputError(msg)
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        msg = f"Expected {name} to be finite, got NaN or infinity at row {int(np.argmax(bad))}."
        raise InputError(msg)
    return arr


def _numeric(x: object) -> bool:
    try:
        return np.asarray(x).dtype.kind in "biuf"
    except (TypeError, ValueError):
        return False


# ----------------------------------------------------------------------------- CameraInfo


@dataclass(frozen=True, eq=False)
class CameraInfo:
    """One calibrated camera, with the semantics of ROS ``sensor_msgs/CameraInfo``.

    Parameters
    ----------
    width, height : int
        Image size, pixels.
    K : array_like of shape (3, 3)
        Intrinsics of the raw image, ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
    D : array_like of shape (m,)
        Distortion coefficients ``k1 k2 p1 p2 k3 [k4 k5 k6]``; zero-padded to 5
        (plumb_bob) or 8 (rational_polynomial). Default: no distortion.
    distortion_model : DistortionModel or str
    R : array_like of shape (3, 3), optional
        Rotation from the optical frame to the rectified frame. Default identity.
    P : array_like of shape (3, 4), optional
        Projection of the rectified frame into the rectified image, pixels (its last
        column holds ``Tx = -fx * baseline`` for the right camera of a stereo pair).
        Default ``[K | 0]``.
    name : str

    All arrays are stored as read-only float64 copies.
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray = None  # type: ignore[assignment]
    distortion_model: DistortionModel = DistortionModel.PLUMB_BOB
    R: np.ndarray = None  # type: ignore[assignment]
    P: np.ndarray = None  # type: ignore[assignment]
    name: str = "camera"

    def __post_init__(self) -> None:
        w, h, K, D, model, R, P = _validated(
            self.width, self.height, self.K, self.D, self.distortion_model, self.R, self.P
        )
        if not isinstance(self.name, str):
            msg = f"Expected the camera name to be a string, got {type(self.name).__name__}."
            raise InputError(msg)
        for key, value in (
            ("width", w),
            ("height", h),
            ("K", _frozen(K)),
            ("D", _frozen(D)),
            ("distortion_model", model),
            ("R", _frozen(R)),
            ("P", _frozen(P)),
        ):
            object.__setattr__(self, key, value)

    def __repr__(self) -> str:
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        return (
            f"CameraInfo(name={self.name!r}, {self.width}x{self.height}, fx={fx:.6g}, "
            f"fy={fy:.6g}, cx={cx:.6g}, cy={cy:.6g}, {self.distortion_model.value}, "
            f"rectified={self.is_rectified})"
        )

    @property
    def is_rectified(self) -> bool:
        """True if the raw image already is the rectified image: D all zero, R identity and
        the left 3x3 block of P equal to K (what ROS publishes for rectified streams)."""
        return bool(
            np.all(np.abs(self.D) <= _EXACT)
            and np.all(np.abs(self.R - np.eye(3)) <= _EXACT)
            and np.allclose(self.P[:, :3], self.K, rtol=_EXACT, atol=_EXACT)
        )

    def _distort(self, xy: np.ndarray) -> np.ndarray:
        """Normalised undistorted (n, 2) -> normalised distorted (n, 2) (OpenCV's model)."""
        k1, k2, p1, p2, k3, k4, k5, k6 = np.pad(self.D, (0, 8 - self.D.size))
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def _distort_jacobian(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2, 2) Jacobian of :meth:`_distort`."""
        k1, k2, p1, p2, k3, k4, k5, k6 = np.pad(self.D, (0, 8 - self.D.size))
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
        dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
        radial = num / den
        drad = (dnum * den - num * dden) / (den * den)  # d radial / d r2
        J = np.empty((xy.shape[0], 2, 2))
        J[:, 0, 0] = radial + x * drad * 2 * x + 2 * p1 * y + p2 * 6 * x
        J[:, 0, 1] = x * drad * 2 * y + 2 * p1 * x + p2 * 2 * y
        J[:, 1, 0] = y * drad * 2 * x + p1 * 2 * x + 2 * p2 * y
        J[:, 1, 1] = radial + y * drad * 2 * y + p1 * 6 * y + 2 * p2 * x
        return J

    def project(self, points) -> np.ndarray:
        """Project points of the camera's optical frame into the raw (distorted) image.

        Parameters
        ----------
        points : array_like of shape (n, 3), metres
            In this camera's optical frame (x right, y down, z forward).

        Returns
        -------
        ndarray of shape (n, 2), pixels
            As ``cv2.projectPoints`` with K and D. Rows with z <= 0 (behind the camera)
            are NaN.
        """
        pts = np.asarray(points, dtype=np.float64) if _numeric(points) else None
        if pts is None or pts.ndim != 2 or pts.shape[1] != 3:
            shape = None if pts is None else pts.shape
            msg = f"Expected points with shape (n, 3), got {shape}."
            raise InputError(msg)
        if not np.isfinite(pts).all():
            row = int(np.argmax(~np.isfinite(pts).all(axis=1)))
            msg = f"Expected points to be finite, got NaN or infinity at row {row}."
            raise InputError(msg)
        front = pts[:, 2] > 0
        z = np.where(front, pts[:, 2], 1.0)
        xd = self._distort(pts[:, :2] / z[:, None])
        K = self.K
        uv = np.stack([K[0, 0] * xd[:, 0] + K[0, 2], K[1, 1] * xd[:, 1] + K[1, 2]], axis=1)
        uv[~front] = np.nan
        return uv

    def undistort_pixels(self, pixels) -> np.ndarray:
        """Map raw (distorted) pixels to normalised image coordinates of the optical frame.

        Parameters
        ----------
        pixels : array_like of shape (n, 2), pixels
            Raw image coordinates (u right, v down).

        Returns
        -------
        ndarray of shape (n, 2)
            ``(x / z, y / z)`` of the rays in the optical frame: the inverse of
            :meth:`project`. Starts from ``cv2.undistortPoints`` (iterated to convergence)
            and polishes with Newton steps to ~1e-12.
        """
        uv = _check_pixels(pixels, "pixels")
        if uv.shape[0] == 0:
            return np.zeros((0, 2))
        K = self.K
        target = np.stack([(uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1]], 1)
        if not np.any(self.D):
            return target
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, self.D, criteria=criteria)
        xy = xy.reshape(-1, 2).astype(np.float64)
        residual = self._distort(xy) - target
        for _ in range(4):  # Newton steps, each kept only where it reduces the residual
            J = self._distort_jacobian(xy)
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            safe = np.where(np.abs(det) > 1e-12, det, np.inf)
            step = np.stack(
                [
                    (J[:, 1, 1] * residual[:, 0] - J[:, 0, 1] * residual[:, 1]) / safe,
                    (J[:, 0, 0] * residual[:, 1] - J[:, 1, 0] * residual[:, 0]) / safe,
                ],
                axis=1,
            )
            trial = xy - step
            trial_residual = self._distort(trial) - target
            better = (trial_residual**2).sum(1) < (residual**2).sum(1)
            xy[better] = trial[better]
            residual[better] = trial_residual[better]
        return xy

    def rectify_pixels(self, pixels) -> np.ndarray:
        """Map raw (distorted) pixels to pixels of the rectified image (through D, R, P).

        Parameters
        ----------
        pixels : array_like of shape (n, 2), pixels

        Returns
        -------
        ndarray of shape (n, 2), pixels
            As ``cv2.undistortPoints(pixels, K, D, R=R, P=P)``; the rectified image is the
            one :meth:`StereoRig.rectify` produces. Rays that R turns to z <= 0 are NaN.
        """
        xy = self.undistort_pixels(pixels)
        rays = np.hstack([xy, np.ones((xy.shape[0], 1))]) @ self.R.T
        front = rays[:, 2] > 0
        z = np.where(front, rays[:, 2], 1.0)
        P = self.P
        out = np.stack(
            [P[0, 0] * rays[:, 0] / z + P[0, 2], P[1, 1] * rays[:, 1] / z + P[1, 2]], axis=1
        )
        out[~front] = np.nan
        return out

    def check_image(self, image, name: str = "image") -> np.ndarray:
        """Return ``image`` as an array if it is (height, width) or (height, width, c).

        Parameters
        ----------
        image : array_like of shape (height, width) or (height, width, c)
        name : str
            Used in the message, e.g. ``"left image"``.

        Raises
        ------
        InputError
            "Expected the left image to be 640x480 as in its camera_info, got 320x240."
        """
        arr = np.asarray(image)
        if arr.ndim not in (2, 3) or arr.dtype.kind not in "buif":
            msg = (
                f"Expected the {name} to be an array of shape (height, width) or "
                f"(height, width, channels), got shape {arr.shape} and dtype {arr.dtype}."
            )
            raise InputError(msg)
        if arr.shape[:2] != (self.height, self.width):
            msg = (
                f"Expected the {name} to be {self.width}x{self.height} as in its camera_info, "
                f"got {arr.shape[1]}x{arr.shape[0]}."
            )
            raise InputError(msg)
        return arr

    def rectified(self) -> CameraInfo:
        """The camera of the rectified image: ``K = P[:, :3]``, no distortion, R identity,
        the same P (for images that were rectified already, e.g. ``image_rect`` topics)."""
        D = np.zeros(self.distortion_model.n_coefficients)
        return CameraInfo(
            self.width,
            self.height,
            self.P[:, :3],
            D,
            self.distortion_model,
            np.eye(3),
            self.P,
            self.name,
        )


# ----------------------------------------------------------------------------- stereo


@dataclass(frozen=True, eq=False)
class RectifiedPair:
    """A rectified stereo image pair and the masks of pixels that saw the raw images.

    Attributes
    ----------
    left, right : ndarray of shape (height, width) or (height, width, c)
        Rectified images, same dtype and channels as the raw ones (read-only).
    valid_left, valid_right : ndarray of shape (height, width), bool
        True where the rectified pixel maps inside its raw image; edges on the False border
        are artefacts of the rectification.
    """

    left: np.ndarray
    right: np.ndarray
    valid_left: np.ndarray
    valid_right: np.ndarray

    def __post_init__(self) -> None:
        for key in ("left", "right", "valid_left", "valid_right"):
            arr = np.asarray(getattr(self, key))
            if arr.flags.writeable:
                arr = _read_only_view(arr)
            object.__setattr__(self, key, arr)


@dataclass(frozen=True, eq=False)
class StereoRig:
    """A rectified stereo pair in the ROS convention.

    Parameters
    ----------
    left, right : CameraInfo
        Same image size; both P share fx, fy, cx and cy (within 1e-3 px); the left P has
        no translation column and the right P has ``Tx = P[0, 3] < 0`` and ``Ty = Tz = 0``
        (a horizontal rig, right camera on the right). Build one with
        :meth:`from_calibration`, from two camera_info files, or :func:`read_opencv_stereo`.

    Notes
    -----
    Rectification maps are computed on the first :meth:`rectify` and kept with the rig.
    """

    left: CameraInfo
    right: CameraInfo

    def __post_init__(self) -> None:
        for side in ("left", "right"):
            if not isinstance(getattr(self, side), CameraInfo):
                got = type(getattr(self, side)).__name__
                msg = f"Expected the {side} camera of a StereoRig to be a CameraInfo, got {got}."
                raise InputError(msg)
        L, Rt = self.left, self.right
        if (L.width, L.height) != (Rt.width, Rt.height):
            msg = (
                f"Expected the left and right cameras of a stereo rig to have the same image "
                f"size, got {L.width}x{L.height} and {Rt.width}x{Rt.height}."
            )
            raise InputError(msg)
        pl, pr = L.P, Rt.P
        shared = np.array([[0, 0], [1, 1], [0, 2], [1, 2]])
        diff = np.abs(pl[shared[:, 0], shared[:, 1]] - pr[shared[:, 0], shared[:, 1]])
        if diff.max() > _SHARED_PX:
            msg = (
                f"Expected the left and right P of a rectified stereo rig to share fx, fy, cx, "
                f"cy (within {_SHARED_PX:g} px), got {_fmt(pl[shared[:, 0], shared[:, 1]])} and "
                f"{_fmt(pr[shared[:, 0], shared[:, 1]])}."
            )
            raise InputError(msg)
        if np.any(np.abs(pl[:, 3]) > _EXACT * max(1.0, pl[0, 0])):
            msg = f"Expected the left P to have a zero last column, got {_fmt(pl[:, 3])}."
            raise InputError(msg)
        tx, ty, tz = pr[:, 3]
        if not (tx < 0 and abs(ty) <= 1e-6 * abs(tx) and abs(tz) <= 1e-6 * abs(tx)):
            msg = (
                f"Expected the right P to hold (Tx, Ty, Tz) = (-fx * baseline, 0, 0) with "
                f"Tx < 0 (a horizontal rig, right camera on the right), got "
                f"({tx:.6g}, {ty:.6g}, {tz:.6g})."
            )
            raise InputError(msg)

    def __repr__(self) -> str:
        return (
            f"StereoRig({self.left.name!r}, {self.right.name!r}, {self.left.width}x"
            f"{self.left.height}, baseline={self.baseline:.6g} m, fx={self.fx:.6g})"
        )

    @classmethod
    def from_calibration(
        cls,
        left_K,
        left_D,
        right_K,
        right_D,
        left2right,
        width: int,
        height: int,
        *,
        distortion_model: DistortionModel | str = DistortionModel.PLUMB_BOB,
        alpha: float = -1.0,
        names: tuple[str, str] = ("left", "right"),
    ) -> StereoRig:
        """Rectify a calibrated stereo pair with ``cv2.stereoRectify``.

        Parameters
        ----------
        left_K, right_K : array_like of shape (3, 3), pixels
        left_D, right_D : array_like of shape (m,)
            Distortion coefficients of ``distortion_model`` (zero-padded).
        left2right : array_like of shape (4, 4), metres
            Maps points of the left optical frame to the right optical frame (OpenCV's
            ``R``, ``T`` of ``stereoCalibrate``).
        width, height : int
            Image size, pixels.
        distortion_model : DistortionModel or str
        alpha : float
            ``stereoRectify``'s free scaling: -1 (default) lets OpenCV choose, 0 keeps only
            valid pixels (zooms strongly with verged cameras), 1 keeps all raw pixels.
        names : (str, str)

        Returns
        -------
        StereoRig
            With R and P filled; ``CALIB_ZERO_DISPARITY`` makes both share cx, and the right
            ``P[0, 3] = -fx * baseline``.
        """
        model = DistortionModel.parse(distortion_model)
        left = CameraInfo(width, height, left_K, left_D, model, name=names[0])
        right = CameraInfo(width, height, right_K, right_D, model, name=names[1])
        a2b = check_transforms(
            np.asarray(left2right, dtype=np.float64)[None], "left2right", atol=_ROTATION_ATOL
        )[0]
        if not (math.isfinite(alpha) and (alpha == -1.0 or 0.0 <= alpha <= 1.0)):
            msg = f"Expected alpha to be -1 or in [0, 1], got {alpha!r}."
            raise InputError(msg)
        if np.linalg.norm(a2b[:3, 3]) == 0:
            msg = "Expected left2right to have a non-zero translation (the baseline), got 0."
            raise InputError(msg)
        R1, R2, P1, P2, *_ = cv2.stereoRectify(
            left.K,
            left.D,
            right.K,
            right.D,
            (left.width, left.height),
            a2b[:3, :3].copy(),
            a2b[:3, 3].reshape(3, 1).copy(),
            flags=cv2.CALIB_ZERO_DISPARITY,
            alpha=float(alpha),
        )
        if abs(P2[1, 3]) > abs(P2[0, 3]):
            msg = (
                "Expected a horizontal stereo rig, got cameras displaced mostly vertically "
                f"(left2right translation {_fmt(a2b[:3, 3])} m); swap the image axes first."
            )
            raise InputError(msg)
        P2 = P2.copy()
        P2[1, 3] = 0.0  # exact zeros, as ROS expects
        P2[2, 3] = 0.0
        return cls(
            CameraInfo(width, height, left.K, left.D, left.distortion_model, R1, P1, names[0]),
            CameraInfo(width, height, right.K, right.D, right.distortion_model, R2, P2, names[1]),
        )

    @property
    def baseline(self) -> float:
        """Distance between the two rectified camera centres, metres (``-Tx / fx``)."""
        return float(-self.right.P[0, 3] / self.right.P[0, 0])

    @property
    def fx(self) -> float:
        """Focal length of the rectified images along x, pixels."""
        return float(self.left.P[0, 0])

    @property
    def fy(self) -> float:
        """Focal length of the rectified images along y, pixels."""
        return float(self.left.P[1, 1])

    @property
    def cx(self) -> float:
        """Principal point of the rectified images along x, pixels."""
        return float(self.left.P[0, 2])

    @property
    def cy(self) -> float:
        """Principal point of the rectified images along y, pixels."""
        return float(self.left.P[1, 2])

    @property
    def size(self) -> tuple[int, int]:
        """Image size (width, height), pixels."""
        return (self.left.width, self.left.height)

    @property
    def rect2left(self) -> np.ndarray:
        """ndarray of shape (4, 4): rectified-left frame -> left optical frame (``left.R.T``)."""
        out = np.eye(4)
        out[:3, :3] = self.left.R.T
        return out

    @property
    def left2right(self) -> np.ndarray:
        """ndarray of shape (4, 4), metres: left optical frame -> right optical frame (raw
        frames), ``R_r^T (R_l x + t)`` with ``t = P_r[:, :3]^-1 P_r[:, 3] = (-baseline, 0, 0)``."""
        t = np.linalg.solve(self.right.P[:, :3], self.right.P[:, 3])
        out = np.eye(4)
        out[:3, :3] = self.right.R.T @ self.left.R
        out[:3, 3] = self.right.R.T @ t
        return out

    @functools.cached_property
    def _maps(self) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray] | None, ...]:
        """(map_x, map_y, valid) per camera, None for a camera that needs no remapping."""
        out: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = []
        for cam in (self.left, self.right):
            if cam.is_rectified:
                out.append(None)
                continue
            mx, my = cv2.initUndistortRectifyMap(
                cam.K, cam.D, cam.R, cam.P[:, :3], (cam.width, cam.height), cv2.CV_32FC1
            )
            valid = (mx >= 0) & (mx <= cam.width - 1) & (my >= 0) & (my <= cam.height - 1)
            for arr in (mx, my, valid):
                arr.flags.writeable = False
            out.append((mx, my, valid))
        return tuple(out)

    def rectify(self, left_image, right_image) -> RectifiedPair:
        """Rectify a raw image pair (undistort with K, D, rotate with R, project with P).

        Parameters
        ----------
        left_image, right_image : array_like of shape (height, width) or (height, width, c)
            Raw images of any dtype ``cv2.remap`` takes (uint8, uint16, int16, float32,
            float64).

        Returns
        -------
        RectifiedPair
            Bilinear ``cv2.remap`` (black outside the raw image) and the valid masks. A
            camera whose images are already rectified (:attr:`CameraInfo.is_rectified`)
            gets its image back unchanged (a read-only view) and an all-True mask.

        Raises
        ------
        InputError
            If an image does not have the size of its camera_info.
        """
        images = (
            self.left.check_image(left_image, "left image"),
            self.right.check_image(right_image, "right image"),
        )
        results = []
        for image, maps in zip(images, self._maps, strict=True):
            if maps is None:
                results.append((image, np.ones(image.shape[:2], dtype=bool)))
                continue
            mx, my, valid = maps
            src = image.view(np.uint8) if image.dtype == np.bool_ else image
            try:
                out = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            except cv2.error as err:
                msg = (
                    f"Cannot rectify an image of dtype {image.dtype} and shape {image.shape}; "
                    "valid are uint8, uint16, int16, float32 or float64 with up to 4 channels."
                )
                raise InputError(msg) from err
            if out.ndim < image.ndim:
                out = out[..., None]
            results.append((out.astype(image.dtype, copy=False), valid))
        (left, valid_left), (right, valid_right) = results
        return RectifiedPair(left, right, valid_left, valid_right)

    def triangulate(self, left_pixels, disparity) -> np.ndarray:
        """Points of the rectified-left frame from rectified left pixels and disparities.

        Parameters
        ----------
        left_pixels : array_like of shape (n, 2), pixels
            (u, v) in the rectified left image.
        disparity : array_like of shape (n,), pixels
            ``u_left - u_right`` on the same row, > 0.

        Returns
        -------
        ndarray of shape (n, 3), metres
            In the rectified-left frame: ``Z = fx B / d``, ``X = (u - cx) B / d``,
            ``Y = (v - cy) B / d * fx / fy``. Map to the left optical frame with
            :attr:`rect2left`.
        """
        uv = _check_pixels(left_pixels, "left_pixels")
        d = np.asarray(disparity, dtype=np.float64) if _numeric(disparity) else None
        if d is None or d.shape != (uv.shape[0],):
            shape = None if d is None else d.shape
            msg = f"Expected disparity with shape ({uv.shape[0]},) like left_pixels, got {shape}."
            raise InputError(msg)
        bad = ~(np.isfinite(d) & (d > 0))
        if bad.any():
            row = int(np.argmax(bad))
            msg = f"Expected disparity > 0 (pixels), got {float(d[row])!r} at row {row}."
            raise InputError(msg)
        scale = self.baseline / d
        return np.stack(
            [
                (uv[:, 0] - self.cx) * scale,
                (uv[:, 1] - self.cy) * scale * (self.fx / self.fy),
                self.fx * scale,
            ],
            axis=1,
        )

    def rectified(self) -> StereoRig:
        """The rig of the rectified images (:meth:`CameraInfo.rectified` of both cameras):
        its :meth:`rectify` returns images unchanged, with the same P, baseline and frames."""
        return StereoRig(self.left.rectified(), self.right.rectified())


# ----------------------------------------------------------------------------- ROS YAML

# In the order of the CameraInfo fields (width, height, K, D, model, R, P).
_YAML_KEYS = (
    "image_width",
    "image_height",
    "camera_matrix",
    "distortion_coefficients",
    "distortion_model",
    "rectification_matrix",
    "projection_matrix",
)


def _yaml_matrix(
    d: Mapping[str, Any], key: str, rows: int, cols: int | None, where: str
) -> np.ndarray:
    """Read ``{rows, cols, data}`` at ``key``; ``cols=None`` accepts any column count."""
    node = d[key]
    if not isinstance(node, Mapping) or not {"rows", "cols", "data"} <= set(node):
        msg = f"Expected {key}{where} to be a mapping with keys rows, cols, data, got {node!r:.80}."
        raise FileFormatError(msg)
    r, c, data = node["rows"], node["cols"], node["data"]
    want_cols = c if cols is None else cols
    if r != rows or c != want_cols or isinstance(r, bool) or isinstance(c, bool):
        msg = f"Expected {key}{where} to have rows: {rows}, cols: {want_cols}, got {r!r}, {c!r}."
        raise FileFormatError(msg)
    if not isinstance(data, list):
        msg = f"Expected {key}.data{where} to be a list of numbers, got {data!r:.80}."
        raise FileFormatError(msg)
    if len(data) != rows * c:
        msg = (
            f"Expected {key}.data{where} to hold rows * cols = {rows * c} numbers, got {len(data)}."
        )
        raise FileFormatError(msg)
    values = []
    for item in data:
        value = item
        if isinstance(item, str):  # "1e-05": YAML 1.1 reads exponents without a dot as text
            try:
                value = float(item)
            except ValueError:
                value = item
        if isinstance(value, bool) or not isinstance(value, int | float):
            msg = f"Expected {key}.data{where} to be numbers, got {item!r}."
            raise FileFormatError(msg)
        values.append(float(value))
    arr = np.array(values, dtype=np.float64)
    if not np.isfinite(arr).all():
        msg = f"Expected {key}.data{where} to be finite numbers, got {_fmt(arr)}."
        raise FileFormatError(msg)
    return arr.reshape(rows, c) if rows > 1 else arr


def _message_array(d: Mapping[str, Any], key: str) -> np.ndarray:
    value = d[key]
    if isinstance(value, str | bytes) or not _numeric(value):
        return np.asarray(value, dtype=object)
    return np.asarray(value, dtype=np.float64)


def camera_info_from_dict(d: Mapping[str, Any], source: str = "camera_info") -> CameraInfo:
    """Build a :class:`CameraInfo` from a parsed camera_info mapping.

    Parameters
    ----------
    d : mapping
        Either the layout of ROS ``camera_calibration_parsers`` YAML (``image_width``,
        ``image_height``, ``camera_name``, ``camera_matrix: {rows, cols, data}``,
        ``distortion_model``, ``distortion_coefficients``, ``rectification_matrix``,
        ``projection_matrix``) or ROS message fields (``width``, ``height``,
        ``distortion_model`` and ``K D R P`` in ROS 1 or ``k d r p`` in ROS 2, flat
        sequences; ``camera_name`` or ``name`` optional). In message style an all-zero R or P
        means "not set" (identity, ``[K | 0]``), as some drivers publish.
    source : str
        Names the input in error messages (a file name).

    Raises
    ------
    FileFormatError
        Naming ``source`` and the key: missing keys, wrong sizes, non-finite numbers,
        non-positive image sizes, a K that is not ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``
        with fx, fy > 0, or an unknown distortion model.
    """
    where = f" in {source}"
    if not isinstance(d, Mapping):
        msg = f"Expected a mapping of camera_info keys{where}, got {type(d).__name__}."
        raise FileFormatError(msg)
    name = d.get("camera_name", d.get("name", "camera"))
    if name is None:
        name = "camera"
    if not isinstance(name, str):
        name = str(name)
    if "camera_matrix" in d:
        missing = [k for k in _YAML_KEYS if k not in d]
        if missing:
            need = ", ".join(_YAML_KEYS)
            msg = f"Missing key {missing[0]}{where}; a camera_info YAML needs {need}."
            raise FileFormatError(msg)
        K = _yaml_matrix(d, "camera_matrix", 3, 3, where)
        D = _yaml_matrix(d, "distortion_coefficients", 1, None, where)
        R = _yaml_matrix(d, "rectification_matrix", 3, 3, where)
        P = _yaml_matrix(d, "projection_matrix", 3, 4, where)
        keys = _YAML_KEYS
        args: _Fields = (d["image_width"], d["image_height"], K, D, d["distortion_model"], R, P)
    else:
        ros1 = "K" in d
        spell = (lambda k: k) if ros1 else str.lower
        fields = ["width", "height", "distortion_model", *(spell(k) for k in "KDRP")]
        missing = [k for k in fields if k not in d]
        if missing:
            msg = (
                f"Missing key {missing[0]}{where}; valid are camera_calibration_parsers YAML keys "
                f"({', '.join(_YAML_KEYS)}) or CameraInfo message fields (width, height, "
                "distortion_model, K D R P or k d r p)."
            )
            raise FileFormatError(msg)
        K = _matrix(_message_array(d, spell("K")), (3, 3), spell("K"), where, FileFormatError)
        D = _message_array(d, spell("D"))
        Rv: np.ndarray | None = _message_array(d, spell("R"))
        Pv: np.ndarray | None = _message_array(d, spell("P"))
        # Some drivers leave R and P all zero: that means "not set", never a valid value.
        if Rv is not None and Rv.dtype.kind == "f" and Rv.size == 9 and not Rv.any():
            Rv = None
        if Pv is not None and Pv.dtype.kind == "f" and Pv.size == 12 and not Pv.any():
            Pv = None
        model = d["distortion_model"]
        if isinstance(model, bytes):
            model = model.decode("utf-8", "replace")
        k, dd, r, p = (spell(x) for x in "KDRP")
        keys = ("width", "height", k, dd, "distortion_model", r, p)
        args = (d["width"], d["height"], K, D, model, Rv, Pv)
    w, h, K, D, model, R, P = _validated(*args, keys=keys, where=where, error=FileFormatError)
    return CameraInfo(w, h, K, D, model, R, P, name)


def camera_info_to_dict(info: CameraInfo) -> dict[str, Any]:
    """The camera_calibration_parsers YAML mapping of ``info`` (plain Python types).

    Parameters
    ----------
    info : CameraInfo

    Returns
    -------
    dict
        Keys in the order ROS writes them; floats are Python floats (exact).
    """
    if not isinstance(info, CameraInfo):
        msg = f"Expected a CameraInfo, got {type(info).__name__}."
        raise InputError(msg)

    def node(arr: np.ndarray, rows: int) -> dict[str, Any]:
        flat = [float(x) for x in np.asarray(arr).ravel()]
        return {"rows": rows, "cols": len(flat) // rows, "data": flat}

    return {
        "image_width": info.width,
        "image_height": info.height,
        "camera_name": info.name,
        "camera_matrix": node(info.K, 3),
        "distortion_model": info.distortion_model.value,
        "distortion_coefficients": node(info.D, 1),
        "rectification_matrix": node(info.R, 3),
        "projection_matrix": node(info.P, 3),
    }


def _read_text(path: str | os.PathLike[str]) -> str:
    try:
        return Path(os.fspath(path)).read_text(encoding="utf-8")
    except FileNotFoundError as err:
        msg = f"Cannot read {os.fspath(path)}: no such file."
        raise FileFormatError(msg) from err
    except (OSError, UnicodeDecodeError) as err:
        msg = f"Cannot read {os.fspath(path)}: {getattr(err, 'strerror', None) or err}."
        raise FileFormatError(msg) from err


def read_camera_info(path: str | os.PathLike[str]) -> CameraInfo:
    """Read a ROS ``camera_calibration_parsers`` YAML file (``yaml.safe_load``).

    Parameters
    ----------
    path : str or PathLike

    Returns
    -------
    CameraInfo

    Raises
    ------
    FileFormatError
        If the file is missing, not YAML or not a valid camera_info (the message names the
        file and the key; see :func:`camera_info_from_dict`).
    """
    text = _read_text(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        msg = f"Cannot parse {os.fspath(path)} as YAML: {first}."
        raise FileFormatError(msg) from err
    if not isinstance(data, Mapping) or "camera_matrix" not in data:
        msg = (
            f"Expected {os.fspath(path)} to be a camera_info YAML mapping with keys "
            f"{', '.join(_YAML_KEYS)}, got {type(data).__name__}"
            + (f" with keys {', '.join(map(str, data))}." if isinstance(data, Mapping) else ".")
        )
        raise FileFormatError(msg)
    return camera_info_from_dict(data, source=os.fspath(path))


def write_camera_info(path: str | os.PathLike[str], info: CameraInfo) -> Path:
    """Write ``info`` as ROS ``camera_calibration_parsers`` YAML, atomically.

    Floats are written at full (repr) precision, so :func:`read_camera_info` gives back
    identical arrays; ROS (yaml-cpp) and PyYAML read the file.

    Parameters
    ----------
    path : str or PathLike
    info : CameraInfo

    Returns
    -------
    Path
    """
    text = yaml.safe_dump(
        camera_info_to_dict(info), sort_keys=False, default_flow_style=None, width=1 << 16
    )
    return write_text_atomic(path, text)


# ----------------------------------------------------------------------------- OpenCV files

_SIZE_KEYS = ("image_width", "image_height", "imageSize", "image_size", "size")


def _fs_mat(fs: Any, key: str, where: str) -> np.ndarray | None:
    """The numbers at ``key`` of a FileStorage (a matrix, a sequence or a scalar), or None."""
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        return None
    if node.isInt() or node.isReal():
        return np.array([node.real()])
    mat = None
    if node.isSeq():
        items = [node.at(i) for i in range(node.size())]
        if all(item.isInt() or item.isReal() for item in items):
            mat = np.array([item.real() for item in items], dtype=np.float64)
    elif node.isMap():
        try:
            mat = node.mat()
        except cv2.error:
            mat = None
    if mat is None:
        msg = f"Expected {key}{where} to be a matrix or a sequence of numbers."
        raise FileFormatError(msg)
    return np.asarray(mat, dtype=np.float64)


def _fs_size(fs: Any, where: str) -> tuple[int, int]:
    def as_int(value: float, key: str) -> int:
        if not (math.isfinite(value) and value > 0 and value == int(value)):
            msg = f"Expected {key}{where} to be a positive integer (pixels), got {value!r}."
            raise FileFormatError(msg)
        return int(value)

    w, h = _fs_mat(fs, "image_width", where), _fs_mat(fs, "image_height", where)
    if w is not None and h is not None and w.size == 1 and h.size == 1:
        return as_int(float(w[0]), "image_width"), as_int(float(h[0]), "image_height")
    for key in ("imageSize", "image_size", "size"):
        size = _fs_mat(fs, key, where)
        if size is None:
            continue
        if size.size != 2:
            msg = f"Expected {key}{where} to hold (width, height), got {size.size} numbers."
            raise FileFormatError(msg)
        flat = size.ravel()
        return as_int(float(flat[0]), key), as_int(float(flat[1]), key)
    msg = (
        f"Missing the image size{where}; valid keys are image_width and image_height, "
        "or one of imageSize, image_size, size holding [width, height]."
    )
    raise FileFormatError(msg)


def read_opencv_stereo(
    path: str | os.PathLike[str], *, translation_unit: float = 1.0, alpha: float = -1.0
) -> StereoRig:
    """Read an OpenCV stereo calibration (``cv2.FileStorage``, YAML or XML).

    Parameters
    ----------
    path : str or PathLike
        With M1, D1, M2, D2 (intrinsics and distortion of left and right), R, T
        (left -> right, as ``stereoCalibrate`` returns them), optionally R1, R2, P1, P2
        (``stereoRectify``), and the image size as image_width / image_height or as
        imageSize, image_size or size = [width, height]. D with 8 coefficients means
        rational_polynomial, up to 5 plumb_bob.
    translation_unit : float
        Metres per unit of T (and of P2's Tx): 1e-3 for a file in millimetres (OpenCV
        calibrations carry the unit of the board's square size).
    alpha : float
        Passed to :meth:`StereoRig.from_calibration` when R1..P2 are absent.

    Returns
    -------
    StereoRig
        From R1, R2, P1, P2 if present, else rectified with ``cv2.stereoRectify``.

    Raises
    ------
    FileFormatError
        Naming the file and the key.
    """
    where = f" in {os.fspath(path)}"
    unit = check_scalar("translation_unit", translation_unit, "metres per unit")
    if not Path(os.fspath(path)).is_file():
        msg = f"Cannot read {os.fspath(path)}: no such file."
        raise FileFormatError(msg)
    try:
        fs = cv2.FileStorage(os.fspath(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as err:  # SystemError: cv2's binding of a parse error
        msg = f"Cannot parse {os.fspath(path)} as an OpenCV FileStorage (YAML or XML) file."
        raise FileFormatError(msg) from err
    try:
        if not fs.isOpened():
            msg = f"Cannot parse {os.fspath(path)} as an OpenCV FileStorage (YAML or XML) file."
            raise FileFormatError(msg)
        read = {k: _fs_mat(fs, k, where) for k in ("M1", "D1", "M2", "D2", "R", "T")}
        missing = [k for k, v in read.items() if v is None]
        if missing:
            need = "M1, D1, M2, D2, R, T"
            msg = f"Missing key {missing[0]}{where}; an OpenCV stereo file needs {need}."
            raise FileFormatError(msg)
        mats = {k: v for k, v in read.items() if v is not None}
        rect = {k: _fs_mat(fs, k, where) for k in ("R1", "R2", "P1", "P2")}
        width, height = _fs_size(fs, where)
    finally:
        fs.release()
    present = [k for k, v in rect.items() if v is not None]
    if present and len(present) != 4:
        absent = [k for k, v in rect.items() if v is None]
        msg = f"Expected R1, R2, P1, P2 all or none{where}, got no {', '.join(absent)}."
        raise FileFormatError(msg)
    cameras = []
    for side, (kK, kD, kR, kP) in enumerate((("M1", "D1", "R1", "P1"), ("M2", "D2", "R2", "P2"))):
        n = mats[kD].size
        if n not in (0, 1, 2, 3, 4, 5, 8):
            msg = (
                f"Expected {kD}{where} to hold up to 5 (plumb_bob) or 8 (rational_polynomial) "
                f"coefficients, got {n}."
            )
            raise FileFormatError(msg)
        model = DistortionModel.RATIONAL_POLYNOMIAL if n == 8 else DistortionModel.PLUMB_BOB
        P = rect[kP]
        if side == 1 and P is not None:
            P = _matrix(P, (3, 4), kP, where, FileFormatError).copy()
            P[:, 3] *= unit
        keys = ("image_width", "image_height", kK, kD, "distortion model", kR, kP)
        fields = _validated(
            width,
            height,
            mats[kK],
            mats[kD],
            model,
            rect[kR],
            P,
            keys=keys,
            where=where,
            error=FileFormatError,
        )
        cameras.append(CameraInfo(*fields, name=("left", "right")[side]))
    left, right = cameras
    rot = mats["R"]
    if rot.size == 3:
        rot = cv2.Rodrigues(rot.reshape(3, 1))[0]
    left2right = np.eye(4)
    left2right[:3, :3] = _rotation(rot, "R", where, FileFormatError)
    left2right[:3, 3] = _matrix(mats["T"], (3,), "T", where, FileFormatError) * unit
    try:
        if present:
            return StereoRig(left, right)
        # stereoRectify reads D1 and D2 under one model: the richer one (zero-padding).
        model = max(left.distortion_model, right.distortion_model, key=lambda m: m.n_coefficients)
        return StereoRig.from_calibration(
            left.K,
            left.D,
            right.K,
            right.D,
            left2right,
            width,
            height,
            distortion_model=model,
            alpha=alpha,
        )
    except FileFormatError:
        raise
    except InputError as err:
        hint = " (remove R1, R2, P1, P2 to recompute them)" if present else ""
        text = str(err).rstrip(".")
        msg = f"Invalid stereo calibration{where}{hint}: {text[0].lower()}{text[1:]}."
        raise FileFormatError(msg) from err
