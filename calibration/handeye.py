"""Hand-eye calibration: where a camera sits on a robot, from robot poses and board views.

Two setups (:class:`HandEyeSetup`):

- ``eye-in-hand``: the camera rides on the gripper, the board stands still in the robot's
  base frame. Estimated: ``cam2gripper`` = X with ``gripper2base_i @ X @ board2cam_i
  = board2base`` for every view i.
- ``eye-to-hand``: the camera stands still, the board is held by the gripper. Estimated:
  ``cam2base`` = Y with ``base2gripper_i @ Y @ board2cam_i = board2gripper`` for
  every view; ``cv2.calibrateHandEye`` solves it when given the inverted robot poses.

``board2cam_i`` comes from ``cv2.solvePnP`` (IPPE, then Levenberg-Marquardt) on the
detected corners; the board frame must be the same physical frame in every view, which the
canonical corner order guarantees for boards whose ``cols + rows`` is odd (see
:mod:`~edgeparts.calibration.boards`).

Residuals: for consecutive views i, j = i + 1 the motions ``A = inv(G_j) G_i`` (robot) and
``B = C_j inv(C_i)`` (camera) must satisfy ``A X = X B``; the report gives the rotation
angle and the translation norm of ``inv(X B) A X`` per motion, and how far each view's board
pose in the fixed frame (base or gripper) is from their mean.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgeparts.camera import CameraInfo
from edgeparts.errors import Choice, FileFormatError, InputError
from edgeparts.geometry import (
    check_transforms,
    invert_transforms,
    pq_from_transform,
    rotvec_from_matrix,
    transform_from_pq,
)

from .boards import Checkerboard

__all__ = [
    "HandEyeCalibration",
    "HandEyeMethod",
    "HandEyeSetup",
    "RobotPoses",
    "board_poses",
    "calibrate_hand_eye",
    "hand_eye_report",
    "read_robot_poses",
]


class HandEyeSetup(Choice):
    """Where the camera is: on the gripper (eye-in-hand) or fixed (eye-to-hand)."""

    EYE_IN_HAND = "eye-in-hand"
    EYE_TO_HAND = "eye-to-hand"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("hand-eye setup", "setups")


class HandEyeMethod(Choice):
    """The solvers of ``cv2.calibrateHandEye``."""

    TSAI = "tsai"
    PARK = "park"
    HORAUD = "horaud"
    ANDREFF = "andreff"
    DANIILIDIS = "daniilidis"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("hand-eye method", "methods")

    @property
    def flag(self) -> int:
        """The ``cv2.CALIB_HAND_EYE_*`` constant."""
        return int(getattr(cv2, f"CALIB_HAND_EYE_{self.name}"))


_POSE_COLUMNS = ("x", "y", "z", "qw", "qx", "qy", "qz")


@dataclass(frozen=True, eq=False)
class RobotPoses:
    """Gripper poses read from a CSV file (:func:`read_robot_poses`).

    Attributes
    ----------
    keys : tuple of str
        The image file name (``key_kind == "image"``) or the stamp in nanoseconds
        (``"stamp_ns"``, as a decimal string) of each row.
    key_kind : str
        ``"image"`` or ``"stamp_ns"``.
    gripper2base : ndarray of shape (n, 4, 4), metres
    """

    keys: tuple[str, ...]
    key_kind: str
    gripper2base: np.ndarray

    def index(self, image: str | os.PathLike[str]) -> int | None:
        """Row of the pose that belongs to an image file, or None.

        ``image`` rows match the file name (without folders); ``stamp_ns`` rows match an
        image whose file stem is that integer (``1700000000123456789.png``).
        """
        path = Path(os.fspath(image))
        if self.key_kind == "image":
            key = path.name
        else:
            try:
                key = str(int(path.stem))
            except ValueError:
                return None
        lookup = {k: i for i, k in enumerate(self.keys)}
        return lookup.get(key)


def read_robot_poses(path: str | os.PathLike[str]) -> RobotPoses:
    """Read gripper2base poses from a CSV file with a header row.

    Columns: ``image`` (an image file name) or ``stamp_ns`` (int64 nanoseconds, matched to
    image files named by their stamp), then ``x y z`` (metres) and ``qw qx qy qz`` (a unit
    quaternion) of the gripper in the robot's base frame. Other columns are ignored; lines
    starting with ``#`` are comments.

    Returns
    -------
    RobotPoses

    Raises
    ------
    FileFormatError
        A missing or unreadable file, missing columns, a non-number, a quaternion whose
        norm is not within 1e-3 of 1, or a key given twice.
    """
    where = os.fspath(path)
    try:
        with open(where, encoding="utf-8", newline="") as fh:
            lines = [line for line in fh if line.strip() and not line.lstrip().startswith("#")]
    except OSError as err:
        msg = f"Cannot read robot poses {where}: {err.strerror or err}."
        raise FileFormatError(msg) from err
    reader = csv.DictReader(lines, skipinitialspace=True)
    header = [h.strip() for h in (reader.fieldnames or [])]
    reader.fieldnames = header
    kinds = [k for k in ("image", "stamp_ns") if k in header]
    missing = [c for c in _POSE_COLUMNS if c not in header]
    if len(kinds) != 1 or missing:
        msg = (
            f"Expected {where} to have a header with one of image or stamp_ns and the columns "
            f"{' '.join(_POSE_COLUMNS)}, got {', '.join(header) or 'no header'}."
        )
        raise FileFormatError(msg)
    kind = kinds[0]
    keys: list[str] = []
    values: list[list[float]] = []
    for row_no, row in enumerate(reader, start=2):
        raw = (row.get(kind) or "").strip()
        try:
            key = str(int(raw)) if kind == "stamp_ns" else Path(raw).name
            numbers = [float(row[c]) for c in _POSE_COLUMNS]  # type: ignore[arg-type]
        except (TypeError, ValueError):
            msg = f"Expected numbers in {where} data row {row_no - 1}, got {dict(row)!r}."
            raise FileFormatError(msg) from None
        if not key or not all(math.isfinite(v) for v in numbers):
            msg = (
                f"Expected a key and finite numbers in {where} data row {row_no - 1}, got "
                f"{dict(row)!r}."
            )
            raise FileFormatError(msg)
        norm = math.sqrt(sum(v * v for v in numbers[3:]))
        if abs(norm - 1.0) > 1e-3:
            msg = (
                f"Expected a unit quaternion qw qx qy qz in {where} data row {row_no - 1}, "
                f"got norm {norm:.6g}."
            )
            raise FileFormatError(msg)
        if key in keys:
            msg = f"Expected each {kind} once in {where}, got {key!r} twice."
            raise FileFormatError(msg)
        keys.append(key)
        values.append(numbers)
    if not keys:
        msg = f"Expected at least one pose in {where}, got none."
        raise FileFormatError(msg)
    arr = np.asarray(values)
    q = arr[:, 3:] / np.linalg.norm(arr[:, 3:], axis=1, keepdims=True)
    return RobotPoses(tuple(keys), kind, transform_from_pq(arr[:, :3], q))


def board_poses(corners, board: Checkerboard, camera: CameraInfo) -> tuple[np.ndarray, np.ndarray]:
    """Board poses in the camera from detected corners (``cv2.solvePnP``).

    Parameters
    ----------
    corners : array_like of shape (n, cols * rows, 2), pixels
        Canonically ordered corners in raw (distorted) images.
    board : Checkerboard
    camera : edgeparts.camera.CameraInfo
        The raw camera (K and D).

    Returns
    -------
    board2cam : ndarray of shape (n, 4, 4), metres
    rms : ndarray of shape (n,), pixels
        Reprojection RMS of each pose.
    """
    C = np.asarray(corners, dtype=np.float64)
    if C.ndim != 3 or C.shape[1:] != (board.n_corners, 2):
        msg = f"Expected corners of shape (n, {board.n_corners}, 2), got {C.shape}."
        raise InputError(msg)
    obj = board.object_points
    K, D = np.asarray(camera.K), np.asarray(camera.D)
    poses = np.empty((len(C), 4, 4))
    rms = np.empty(len(C))
    for k, uv in enumerate(C):
        ok, rvec, tvec = cv2.solvePnP(obj, uv, K, D, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            msg = f"Expected a board pose from solvePnP for view {k}, got none."
            raise InputError(msg)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        rvec, tvec = cv2.solvePnPRefineLM(obj, uv, K, D, rvec, tvec, criteria)
        poses[k] = np.eye(4)
        poses[k, :3, :3] = cv2.Rodrigues(rvec)[0]
        poses[k, :3, 3] = tvec.ravel()
        proj, _ = cv2.projectPoints(obj, rvec, tvec, K, D)
        rms[k] = float(np.sqrt(((proj.reshape(-1, 2) - uv) ** 2).sum(axis=1).mean()))
    return poses, rms


@dataclass(frozen=True, eq=False)
class HandEyeCalibration:
    """Result of :func:`calibrate_hand_eye`.

    Attributes
    ----------
    setup : HandEyeSetup
    method : HandEyeMethod
    transform : ndarray of shape (4, 4), metres
        ``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand).
    motion_residuals : ndarray of shape (n - 1, 2)
        Per consecutive pair of views: rotation (radians) and translation (metres) of
        ``inv(X B) A X``.
    board2fixed : ndarray of shape (4, 4), metres
        Mean board pose in the fixed frame: ``board2base`` (eye-in-hand) or
        ``board2gripper`` (eye-to-hand).
    board_residuals : ndarray of shape (n, 2)
        Per view: rotation (radians) and translation (metres) of its board pose in the fixed
        frame relative to the mean.
    """

    setup: HandEyeSetup
    method: HandEyeMethod
    transform: np.ndarray
    motion_residuals: np.ndarray
    board2fixed: np.ndarray
    board_residuals: np.ndarray

    @property
    def transform_name(self) -> str:
        """``cam2gripper`` or ``cam2base``."""
        return "cam2gripper" if self.setup is HandEyeSetup.EYE_IN_HAND else "cam2base"

    @property
    def fixed_frame(self) -> str:
        """The frame the board stays still in: ``base`` or ``gripper``."""
        return "base" if self.setup is HandEyeSetup.EYE_IN_HAND else "gripper"


def _angle_norm(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rot = np.linalg.norm(rotvec_from_matrix(T[..., :3, :3]), axis=-1)
    return rot, np.linalg.norm(T[..., :3, 3], axis=-1)


def _mean_transform(T: np.ndarray) -> np.ndarray:
    """Chordal mean rotation (SVD projection of the summed matrices) and mean translation."""
    U, _, Vt = np.linalg.svd(T[:, :3, :3].sum(axis=0))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = T[:, :3, 3].mean(axis=0)
    return out


def _check_motions(moving2fixed: np.ndarray) -> None:
    """Raise unless the motions rotate by > 1 degree about at least two different axes."""
    rel = invert_transforms(moving2fixed[1:]) @ moving2fixed[:-1]
    rv = rotvec_from_matrix(rel[:, :3, :3])
    angles = np.linalg.norm(rv, axis=1)
    axes = rv[angles > math.radians(1.0)]
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True) if len(axes) else axes
    spread = 0.0
    if len(axes) >= 2:
        spread = float(np.linalg.norm(np.cross(axes[:, None], axes[None]), axis=2).max())
    if spread < math.sin(math.radians(5.0)):
        msg = (
            "Expected robot motions that rotate by more than 1 degree about at least two axes "
            "5 degrees or more apart (hand-eye calibration is degenerate otherwise), got "
            f"{len(axes)} such motions with a largest axis spread of "
            f"{math.degrees(math.asin(min(spread, 1.0))):.2f} degrees."
        )
        raise InputError(msg)


def calibrate_hand_eye(
    gripper2base,
    board2cam,
    *,
    setup: HandEyeSetup | str = HandEyeSetup.EYE_IN_HAND,
    method: HandEyeMethod | str = HandEyeMethod.TSAI,
) -> HandEyeCalibration:
    """Solve AX = XB with ``cv2.calibrateHandEye`` and measure the residuals.

    Parameters
    ----------
    gripper2base : array_like of shape (n, 4, 4), metres
        Robot poses, one per view (n >= 3), in the order the robot moved.
    board2cam : array_like of shape (n, 4, 4), metres
        Board poses in the camera for the same views.
    setup : HandEyeSetup or str
        ``eye-in-hand`` (default) or ``eye-to-hand``.
    method : HandEyeMethod or str
        ``tsai`` (default), ``park``, ``horaud``, ``andreff`` or ``daniilidis``.

    Returns
    -------
    HandEyeCalibration

    Raises
    ------
    InputError
        Mismatched or too few poses, or motions that cannot determine the transform.
    """
    kind = HandEyeSetup.parse(setup)
    solver = HandEyeMethod.parse(method)
    G = check_transforms(gripper2base, "gripper2base", atol=1e-5)
    C = check_transforms(board2cam, "board2cam", atol=1e-5)
    if len(G) != len(C) or len(G) < 3:
        msg = f"Expected at least 3 robot poses and as many board poses, got {len(G)} and {len(C)}."
        raise InputError(msg)
    moving = G if kind is HandEyeSetup.EYE_IN_HAND else invert_transforms(G)
    _check_motions(moving)
    R, t = cv2.calibrateHandEye(
        list(moving[:, :3, :3]),
        list(moving[:, :3, 3].reshape(-1, 3, 1)),
        list(C[:, :3, :3]),
        list(C[:, :3, 3].reshape(-1, 3, 1)),
        method=solver.flag,
    )
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = np.ravel(t)
    if not np.isfinite(X).all():
        msg = (
            f"Expected a finite solution from the {solver.value} hand-eye method, got NaN; "
            "try park or horaud."
        )
        raise InputError(msg)
    # Re-orthonormalise (the solvers return a rotation only to ~1e-9).
    U, _, Vt = np.linalg.svd(X[:3, :3])
    X[:3, :3] = U @ Vt
    A = invert_transforms(moving[1:]) @ moving[:-1]
    B = C[1:] @ invert_transforms(C[:-1])
    E = invert_transforms(X @ B) @ (A @ X)
    motion = np.column_stack(_angle_norm(E))
    boards = moving @ X @ C
    mean = _mean_transform(boards)
    board = np.column_stack(_angle_norm(invert_transforms(mean) @ boards))
    return HandEyeCalibration(kind, solver, X, motion, mean, board)


def _stats(values: np.ndarray, scale: float) -> dict[str, float]:
    v = np.asarray(values) * scale
    return {
        "rms": float(np.sqrt((v**2).mean())) if v.size else 0.0,
        "max": float(v.max()) if v.size else 0.0,
    }


def hand_eye_report(
    result: HandEyeCalibration,
    names: Sequence[str],
    *,
    pnp_rms: Sequence[float] | None = None,
    rejected: Sequence[Mapping[str, Any]] = (),
    board: Checkerboard | None = None,
    parameters: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON-able report (``hand_eye.json``; keys in ``docs/calibration.md``).

    Parameters
    ----------
    result : HandEyeCalibration
    names : sequence of str
        One name per view (image file names), in the order given to
        :func:`calibrate_hand_eye`.
    pnp_rms : sequence of float, pixels, optional
        Reprojection RMS of each view's board pose.
    rejected : sequence of dict
        Views left out, each ``{"image", "reason"}``.
    board : Checkerboard, optional
    parameters : dict, optional
    """
    p, q = pq_from_transform(result.transform)
    bp, bq = pq_from_transform(result.board2fixed)
    motions = [
        {
            "from": names[i],
            "to": names[i + 1],
            "rotation_deg": math.degrees(float(result.motion_residuals[i, 0])),
            "translation_mm": 1e3 * float(result.motion_residuals[i, 1]),
        }
        for i in range(len(result.motion_residuals))
    ]
    views = [
        {
            "image": names[i],
            "rotation_deg": math.degrees(float(result.board_residuals[i, 0])),
            "translation_mm": 1e3 * float(result.board_residuals[i, 1]),
            **({"pnp_rms_px": float(pnp_rms[i])} if pnp_rms is not None else {}),
        }
        for i in range(len(result.board_residuals))
    ]
    return {
        "schema": "edgeparts.hand_eye_calibration",
        "version": 2,
        "setup": result.setup.value,
        "method": result.method.value,
        "transform": {
            "name": result.transform_name,
            "matrix": result.transform.tolist(),
            "translation_m": p.tolist(),
            "quaternion_wxyz": q.tolist(),
        },
        "residuals": {
            "ax_xb": {
                "pairs": motions,
                "rotation_deg": _stats(np.degrees(result.motion_residuals[:, 0]), 1.0),
                "translation_mm": _stats(result.motion_residuals[:, 1], 1e3),
            },
            "board_consistency": {
                "frame": result.fixed_frame,
                f"board2{result.fixed_frame}": {
                    "matrix": result.board2fixed.tolist(),
                    "translation_m": bp.tolist(),
                    "quaternion_wxyz": bq.tolist(),
                },
                "views": views,
                "rotation_deg": _stats(np.degrees(result.board_residuals[:, 0]), 1.0),
                "translation_mm": _stats(result.board_residuals[:, 1], 1e3),
            },
        },
        "images_used": len(names),
        "images_rejected": [dict(r) for r in rejected],
        **({"board": board.to_dict()} if board is not None else {}),
        "parameters": dict(parameters or {}),
    }
