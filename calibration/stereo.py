"""Stereo calibration from checkerboard pairs: OpenCV, then a pycolmap rig bundle adjustment.

:func:`calibrate_stereo` takes the corners of every pair (canonical order, see
:mod:`~edgeparts.calibration.boards`) and estimates, in stages:

1. ``mono``: each camera alone with ``cv2.calibrateCamera``;
2. ``opencv_fixed``: the left-to-right pose with ``cv2.stereoCalibrateExtended`` and both
   intrinsics fixed (``CALIB_FIX_INTRINSIC``);
3. ``opencv_joint``: everything jointly (``CALIB_USE_INTRINSIC_GUESS`` and
   ``CALIB_USE_EXTRINSIC_GUESS``), kept only where it lowers the stereo RMS;
4. ``pycolmap``: the rig bundle adjustment of :func:`~edgeparts.calibration.bundle_adjustment.
   refine_stereo_rig` from the best OpenCV stage, kept only if it is not worse.

Every stage is scored the same way: board poses ``board2left`` per pair, right poses
``left2right @ board2left``, and the RMS (over corners) of the Euclidean reprojection errors
of the left images, the right images and both together (``rms_stereo``). Pairs whose
reprojection RMS exceeds ``max_pair_rms`` after the first pass are dropped and the
calibration is run again without them.

Distortion is OpenCV's plumb_bob (k1 k2 p1 p2 k3); like ROS ``camera_calibration`` the
default estimates k1, k2, p1, p2 and keeps k3 = 0 (``fix_k3``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from edgeparts.camera import StereoRig
from edgeparts.errors import InputError

from .boards import Checkerboard, Detector, detect_corners, project_points, to_gray
from .bundle_adjustment import RigRefinement, refine_stereo_rig

__all__ = [
    "MAX_BASELINE",
    "StageResult",
    "StereoCalibration",
    "calibrate_stereo",
    "detect_pair",
    "match_pair_orders",
    "rectified_preview",
    "reprojection_errors",
    "stereo_report",
]

# A calibrated baseline longer than this (metres) is refused: stereo heads are a few cm to a
# metre wide, and a longer one is the board's square size given in the wrong unit (every
# length of a calibration scales with it).
MAX_BASELINE = 2.0

_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 300, 1e-12)


@dataclass(frozen=True, eq=False)
class StageResult:
    """The parameters of one calibration stage and their reprojection errors.

    Attributes
    ----------
    name : str
        ``opencv_fixed``, ``opencv_joint`` or ``pycolmap``.
    left_K, right_K : ndarray of shape (3, 3), pixels
    left_D, right_D : ndarray of shape (5,)
    left2right : ndarray of shape (4, 4), metres
    board2left : ndarray of shape (n, 4, 4), metres
    per_pair : ndarray of shape (n, 2), pixels
        Reprojection RMS of the left and the right image of each pair.
    rms_left, rms_right, rms_stereo : float, pixels
    """

    name: str
    left_K: np.ndarray  # noqa: N815 - K and D as in OpenCV and ROS
    left_D: np.ndarray  # noqa: N815 - K and D as in OpenCV and ROS
    right_K: np.ndarray  # noqa: N815 - K and D as in OpenCV and ROS
    right_D: np.ndarray  # noqa: N815 - K and D as in OpenCV and ROS
    left2right: np.ndarray
    board2left: np.ndarray
    per_pair: np.ndarray
    rms_left: float
    rms_right: float
    rms_stereo: float

    @property
    def baseline(self) -> float:
        """Distance between the camera centres, metres."""
        return float(np.linalg.norm(self.left2right[:3, 3]))

    def summary(self) -> dict[str, Any]:
        """JSON-able: RMS values, baseline and both cameras' intrinsics."""
        return {
            "rms_left_px": self.rms_left,
            "rms_right_px": self.rms_right,
            "rms_stereo_px": self.rms_stereo,
            "baseline_m": self.baseline,
            "left": _intrinsics_dict(self.left_K, self.left_D),
            "right": _intrinsics_dict(self.right_K, self.right_D),
            "left2right": self.left2right.tolist(),
        }


def _intrinsics_dict(K: np.ndarray, D: np.ndarray) -> dict[str, Any]:
    return {
        "fx": float(K[0, 0]),
        "fy": float(K[1, 1]),
        "cx": float(K[0, 2]),
        "cy": float(K[1, 2]),
        "D": [float(d) for d in D],
    }


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """Result of :func:`calibrate_stereo`.

    Attributes
    ----------
    rig : edgeparts.camera.StereoRig
        The final calibration, rectified (R and P filled, right ``Tx = -fx * baseline``).
    final : StageResult
        The stage the rig was built from.
    stages : dict of str to StageResult
        Every stage that ran (``opencv_fixed``, ``opencv_joint``, ``pycolmap``).
    before_refinement : StageResult
        The best OpenCV stage (what ``pycolmap`` started from).
    refinement : RigRefinement or None
        The pycolmap result (None with ``refine=False``).
    refinement_kept : bool
    pairs : ndarray of shape (n,), int
        Indices (into the input) of the pairs used.
    rejected : list of (int, str)
        Input pairs dropped as reprojection outliers, with the reason.
    mono_rms : (float, float), pixels
        RMS of ``cv2.calibrateCamera`` for each camera alone.
    fix_k3 : bool
    """

    rig: StereoRig
    final: StageResult
    stages: dict[str, StageResult]
    before_refinement: StageResult
    refinement: RigRefinement | None
    refinement_kept: bool
    pairs: np.ndarray
    rejected: list[tuple[int, str]] = field(default_factory=list)
    mono_rms: tuple[float, float] = (float("nan"), float("nan"))
    fix_k3: bool = True

    @property
    def rms_left(self) -> float:
        """Reprojection RMS of the left images, pixels."""
        return self.final.rms_left

    @property
    def rms_right(self) -> float:
        """Reprojection RMS of the right images, pixels."""
        return self.final.rms_right

    @property
    def rms_stereo(self) -> float:
        """Reprojection RMS of all images, pixels."""
        return self.final.rms_stereo

    @property
    def baseline(self) -> float:
        """The rectified rig's baseline, metres."""
        return self.rig.baseline


def detect_pair(
    left_image: np.ndarray,
    right_image: np.ndarray,
    board: Checkerboard,
    *,
    detector: Detector | str = Detector.AUTO,
    blur: float = 1.5,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Detect the board in both images of a pair.

    Returns
    -------
    left, right : ndarray of shape (cols * rows, 2), pixels, or None
        Canonically ordered corners, None where the board was not found.
    """
    return (
        detect_corners(left_image, board, detector=detector, blur=blur),
        detect_corners(right_image, board, detector=detector, blur=blur),
    )


def _sampson(F: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Sampson distances (pixels) of correspondences (m, 2) under F (x_r^T F x_l = 0)."""
    xl = np.column_stack([left, np.ones(len(left))])
    xr = np.column_stack([right, np.ones(len(right))])
    Fx = xl @ F.T
    Ftx = xr @ F
    num = np.einsum("ij,ij->i", xr, Fx)
    den = Fx[:, 0] ** 2 + Fx[:, 1] ** 2 + Ftx[:, 0] ** 2 + Ftx[:, 1] ** 2
    return np.abs(num) / np.sqrt(np.maximum(den, 1e-300))


def _fundamental(left: np.ndarray, right: np.ndarray) -> np.ndarray | None:
    F, _ = cv2.findFundamentalMat(
        left.reshape(-1, 2), right.reshape(-1, 2), cv2.FM_LMEDS, 1.0, 0.999
    )
    if F is None or F.shape != (3, 3):
        return None
    return F


def match_pair_orders(
    left_corners, right_corners, *, max_error: float = 2.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Make the right corner order of every pair agree with the left one (epipolar check).

    A fundamental matrix is fitted robustly (LMedS) to the corners of all pairs; a pair whose
    right corners fit it badly (median Sampson distance > ``max_error``) but fit it well
    reversed (the 180 degree turn of the grid) is reversed. The matrix is then refitted.

    Parameters
    ----------
    left_corners, right_corners : array_like of shape (n, m, 2), pixels
    max_error : float, pixels

    Returns
    -------
    right_corners : ndarray of shape (n, m, 2)
        The right corners, reversed where needed.
    reversed : ndarray of shape (n,), bool
    errors : ndarray of shape (n,), pixels
        Median Sampson distance of each pair after the fix (NaN if too few pairs to fit).
    """
    L = np.asarray(left_corners, dtype=np.float64)
    Rc = np.asarray(right_corners, dtype=np.float64).copy()
    n = len(L)
    flipped = np.zeros(n, bool)
    if n < 2:
        return Rc, flipped, np.full(n, np.nan)
    F = _fundamental(L, Rc)
    if F is None:
        return Rc, flipped, np.full(n, np.nan)
    for k in range(n):
        keep = float(np.median(_sampson(F, L[k], Rc[k])))
        turn = float(np.median(_sampson(F, L[k], Rc[k][::-1])))
        if keep > max_error and turn < 0.25 * keep:
            Rc[k] = Rc[k][::-1].copy()
            flipped[k] = True
    if flipped.any():
        F = _fundamental(L, Rc)
    if F is None:
        return Rc, flipped, np.full(n, np.nan)
    errors = np.array([float(np.median(_sampson(F, L[k], Rc[k]))) for k in range(n)])
    return Rc, flipped, errors


def _pose(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))[0]
    out[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return out


def reprojection_errors(
    board: Checkerboard,
    left_corners,
    right_corners,
    left_K,
    left_D,
    right_K,
    right_D,
    left2right,
    board2left,
) -> tuple[np.ndarray, np.ndarray]:
    """Reprojection errors of a stereo calibration on its pairs.

    Parameters
    ----------
    board : Checkerboard
    left_corners, right_corners : array_like of shape (n, m, 2), pixels
    left_K, right_K : array_like of shape (3, 3)
    left_D, right_D : array_like of shape (5,) or (8,)
    left2right : array_like of shape (4, 4), metres
    board2left : array_like of shape (n, 4, 4), metres

    Returns
    -------
    left, right : ndarray of shape (n, m), pixels
        Euclidean distance between each detected corner and its projection.
    """
    L = np.asarray(left_corners, dtype=np.float64)
    Rc = np.asarray(right_corners, dtype=np.float64)
    a2b = np.asarray(left2right, dtype=np.float64)
    KL, DL = np.asarray(left_K, np.float64), np.asarray(left_D, np.float64)
    KR, DR = np.asarray(right_K, np.float64), np.asarray(right_D, np.float64)
    el = np.empty(L.shape[:2])
    er = np.empty(L.shape[:2])
    for k, pose in enumerate(np.asarray(board2left, dtype=np.float64)):
        el[k] = np.linalg.norm(project_points(board.object_points, KL, DL, pose) - L[k], axis=1)
        er[k] = np.linalg.norm(
            project_points(board.object_points, KR, DR, a2b @ pose) - Rc[k], axis=1
        )
    return el, er


def _stage(name, board, L, Rc, KL, DL, KR, DR, left2right, board2left) -> StageResult:
    el, er = reprojection_errors(board, L, Rc, KL, DL, KR, DR, left2right, board2left)
    per_pair = np.column_stack([np.sqrt((el**2).mean(axis=1)), np.sqrt((er**2).mean(axis=1))])
    return StageResult(
        name=name,
        left_K=np.array(KL, dtype=np.float64),
        left_D=np.array(DL, dtype=np.float64).ravel()[:5],
        right_K=np.array(KR, dtype=np.float64),
        right_D=np.array(DR, dtype=np.float64).ravel()[:5],
        left2right=np.array(left2right, dtype=np.float64),
        board2left=np.array(board2left, dtype=np.float64),
        per_pair=per_pair,
        rms_left=float(np.sqrt((el**2).mean())),
        rms_right=float(np.sqrt((er**2).mean())),
        rms_stereo=float(np.sqrt(np.concatenate([el.ravel() ** 2, er.ravel() ** 2]).mean())),
    )


def _opencv_stages(
    board: Checkerboard,
    L: np.ndarray,
    Rc: np.ndarray,
    size: tuple[int, int],
    fix_k3: bool,
    joint: bool,
) -> tuple[list[StageResult], tuple[float, float]]:
    obj = [board.object_points.astype(np.float32)] * len(L)
    imgs_l = [c.reshape(-1, 1, 2).astype(np.float32) for c in L]
    imgs_r = [c.reshape(-1, 1, 2).astype(np.float32) for c in Rc]
    mono_flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    try:
        rms_l, KL, DL, _, _ = cv2.calibrateCamera(
            obj, imgs_l, size, None, None, flags=mono_flags, criteria=_CRITERIA
        )
        rms_r, KR, DR, _, _ = cv2.calibrateCamera(
            obj, imgs_r, size, None, None, flags=mono_flags, criteria=_CRITERIA
        )
        out = cv2.stereoCalibrateExtended(
            obj, imgs_l, imgs_r, KL, DL, KR, DR, size, np.eye(3), np.zeros((3, 1)),
            flags=cv2.CALIB_FIX_INTRINSIC, criteria=_CRITERIA,
        )  # fmt: skip
    except cv2.error as err:
        msg = (
            "Expected board views that OpenCV can calibrate from, got an OpenCV error: "
            f"{err.msg.strip()}"
        )
        raise InputError(msg) from err
    _, KL, DL, KR, DR, R, T, _, _, rvecs, tvecs, _ = out
    l2r = np.eye(4)
    l2r[:3, :3] = R
    l2r[:3, 3] = np.ravel(T)
    poses = np.stack([_pose(r, t) for r, t in zip(rvecs, tvecs, strict=True)])
    stages = [_stage("opencv_fixed", board, L, Rc, KL, DL, KR, DR, l2r, poses)]
    if joint:
        flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_USE_EXTRINSIC_GUESS
        if fix_k3:
            flags |= cv2.CALIB_FIX_K3
        try:
            joint_out = cv2.stereoCalibrateExtended(
                obj, imgs_l, imgs_r, KL.copy(), DL.copy(), KR.copy(), DR.copy(), size,
                R.copy(), T.copy(), flags=flags, criteria=_CRITERIA,
            )  # fmt: skip
        except cv2.error:  # the joint pass is optional: keep the fixed-intrinsics result
            joint_out = None
        if joint_out is not None:
            _, KL2, DL2, KR2, DR2, R2, T2, _, _, rvecs2, tvecs2, _ = joint_out
            l2r2 = np.eye(4)
            l2r2[:3, :3] = R2
            l2r2[:3, 3] = np.ravel(T2)
            poses2 = np.stack([_pose(r, t) for r, t in zip(rvecs2, tvecs2, strict=True)])
            stages.append(_stage("opencv_joint", board, L, Rc, KL2, DL2, KR2, DR2, l2r2, poses2))
    return stages, (float(rms_l), float(rms_r))


def _calibrate_once(board, L, Rc, size, fix_k3, joint, refine):
    stages, mono = _opencv_stages(board, L, Rc, size, fix_k3, joint)
    before = min(stages, key=lambda s: s.rms_stereo)
    refinement = None
    final = before
    all_stages = {s.name: s for s in stages}
    if refine:
        refinement = refine_stereo_rig(
            board, L, Rc, before.left_K, before.left_D, before.right_K, before.right_D,
            before.left2right, before.board2left, size, fix_k3=fix_k3,
        )  # fmt: skip
        after = _stage(
            "pycolmap", board, L, Rc, refinement.left_K, refinement.left_D,
            refinement.right_K, refinement.right_D, refinement.left2right, refinement.board2left,
        )  # fmt: skip
        all_stages["pycolmap"] = after
        if after.rms_stereo <= before.rms_stereo:
            final = after
    return final, all_stages, before, refinement, mono


def calibrate_stereo(
    board: Checkerboard,
    left_corners,
    right_corners,
    image_size: tuple[int, int],
    *,
    fix_k3: bool = True,
    joint: bool = True,
    refine: bool = True,
    max_pair_rms: float | None = 1.0,
    min_pairs: int = 3,
    alpha: float = -1.0,
    names: tuple[str, str] = ("left", "right"),
) -> StereoCalibration:
    """Calibrate a stereo pair from checkerboard corners (see the module docstring).

    Parameters
    ----------
    board : Checkerboard
    left_corners, right_corners : array_like of shape (n, cols * rows, 2), pixels
        Canonically ordered corners of the same n pairs (left and right orders agreeing,
        e.g. after :func:`match_pair_orders`).
    image_size : (int, int)
        (width, height) of every image, pixels.
    fix_k3 : bool
        Keep k3 = 0 (ROS' default of two radial coefficients).
    joint : bool
        Run the joint OpenCV pass after the one with fixed intrinsics.
    refine : bool
        Run the pycolmap rig bundle adjustment.
    max_pair_rms : float or None, pixels
        Drop pairs whose left or right RMS exceeds this after the first pass and calibrate
        again without them; None keeps every pair.
    min_pairs : int
        Fewer pairs than this (before or after dropping outliers) is an error.
    alpha : float
        Free scaling of ``cv2.stereoRectify`` for the rig's P (-1: OpenCV's choice).
    names : (str, str)
        Camera names written to the camera_info files.

    Returns
    -------
    StereoCalibration

    Raises
    ------
    InputError
        Too few pairs, inconsistent shapes, a calibration OpenCV cannot solve, a right
        camera that comes out to the left of the left camera (swapped inputs), or a baseline
        above :data:`MAX_BASELINE` (2 m: the board's square size in the wrong unit).
    """
    L = np.asarray(left_corners, dtype=np.float64)
    Rc = np.asarray(right_corners, dtype=np.float64)
    shape = (len(L), board.n_corners, 2)
    if L.ndim != 3 or L.shape != shape or Rc.shape != shape:
        msg = (
            f"Expected left and right corners of shape (n, {board.n_corners}, 2), got "
            f"{L.shape} and {Rc.shape}."
        )
        raise InputError(msg)
    if len(L) < min_pairs:
        msg = f"Expected at least {min_pairs} pairs with the board in both images, got {len(L)}."
        raise InputError(msg)
    width, height = (int(v) for v in image_size)
    size = (width, height)
    keep = np.arange(len(L))
    rejected: list[tuple[int, str]] = []
    result = _calibrate_once(board, L, Rc, size, fix_k3, joint, refine)
    if max_pair_rms is not None:
        worst = result[0].per_pair.max(axis=1)
        bad = worst > max_pair_rms
        if bad.any():
            for k in np.flatnonzero(bad):
                rejected.append(
                    (int(keep[k]), f"reprojection RMS {worst[k]:.3f} px > {max_pair_rms:g} px")
                )
            keep = keep[~bad]
            if len(keep) < min_pairs:
                msg = (
                    f"Expected at least {min_pairs} pairs with a reprojection RMS <= "
                    f"{max_pair_rms:g} px, got {len(keep)} of {len(L)}."
                )
                raise InputError(msg)
            result = _calibrate_once(board, L[keep], Rc[keep], size, fix_k3, joint, refine)
    final, stages, before, refinement, mono = result
    if final.left2right[0, 3] > 0:
        msg = (
            "Expected the right camera to the right of the left one, got a left2right x "
            f"translation of {final.left2right[0, 3]:+.4f} m (> 0): swap the left and right images."
        )
        raise InputError(msg)
    baseline = float(np.linalg.norm(final.left2right[:3, 3]))
    if baseline > MAX_BASELINE:
        msg = (
            f"Expected a stereo baseline of at most {MAX_BASELINE:g} m, got {baseline:.3g} m: "
            f"every calibrated length scales with the board square size, so {board.square:g} m "
            "is likely in the wrong unit (metres expected; 25 mm is 0.025)."
        )
        raise InputError(msg)
    rig = StereoRig.from_calibration(
        final.left_K, final.left_D, final.right_K, final.right_D, final.left2right,
        width, height, alpha=alpha, names=names,
    )  # fmt: skip
    return StereoCalibration(
        rig=rig,
        final=final,
        stages=stages,
        before_refinement=before,
        refinement=refinement,
        refinement_kept=final is not before,
        pairs=keep,
        rejected=rejected,
        mono_rms=mono,
        fix_k3=fix_k3,
    )


def rectified_preview(
    rig: StereoRig, left_image: np.ndarray, right_image: np.ndarray, *, spacing: int = 32
) -> np.ndarray:
    """The rectified pair side by side with horizontal lines: matching points share a row.

    Parameters
    ----------
    rig : edgeparts.camera.StereoRig
    left_image, right_image : ndarray of shape (h, w) or (h, w, 3), uint8
        Raw images of one pair.
    spacing : int, pixels
        Distance between the lines.

    Returns
    -------
    ndarray of shape (h, 2 w, 3), uint8, BGR
        Pixels outside the raw images are darkened.
    """
    pair = rig.rectify(to_gray(left_image, "left image"), to_gray(right_image, "right image"))
    sides = []
    for image, valid in ((pair.left, pair.valid_left), (pair.right, pair.valid_right)):
        bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        bgr[~valid] //= 3
        sides.append(bgr)
    out = np.hstack(sides)
    for y in range(spacing // 2, out.shape[0], max(int(spacing), 2)):
        cv2.line(out, (0, y), (out.shape[1] - 1, y), (0, 200, 0), 1, cv2.LINE_AA)
    cv2.line(out, (rig.left.width, 0), (rig.left.width, out.shape[0] - 1), (0, 0, 255), 1)
    return out


def stereo_report(
    calibration: StereoCalibration,
    board: Checkerboard,
    *,
    left_names: Sequence[str],
    right_names: Sequence[str],
    rejected: Sequence[Mapping[str, Any]] = (),
    reversed_right: Sequence[bool] | None = None,
    parameters: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON-able report of a stereo calibration (keys in ``docs/calibration.md``).

    Parameters
    ----------
    calibration : StereoCalibration
    board : Checkerboard
    left_names, right_names : sequence of str
        Names of the pairs given to :func:`calibrate_stereo`, in its input order.
    rejected : sequence of dict
        Pairs rejected before calibration, each ``{"left", "right", "reason"}``.
    reversed_right : sequence of bool, optional
        Per input pair: the right corner order was reversed by the epipolar check.
    parameters : dict, optional
        The command's parameters, recorded as given.
    """
    final = calibration.final
    pairs = calibration.pairs
    per_image = [
        {
            "left": left_names[k],
            "right": right_names[k],
            "rms_left_px": float(final.per_pair[i, 0]),
            "rms_right_px": float(final.per_pair[i, 1]),
        }
        for i, k in enumerate(pairs)
    ]
    dropped = [
        {"left": left_names[k], "right": right_names[k], "reason": reason}
        for k, reason in calibration.rejected
    ]
    rig = calibration.rig
    refinement: dict[str, Any] = {
        "method": "pycolmap rig bundle adjustment (board points constant)",
        "ran": calibration.refinement is not None,
        "kept": calibration.refinement_kept,
        "before": calibration.before_refinement.summary(),
        "before_stage": calibration.before_refinement.name,
    }
    if calibration.refinement is not None:
        refinement["after"] = calibration.stages["pycolmap"].summary()
        refinement["converged"] = calibration.refinement.converged
        refinement["iterations"] = calibration.refinement.iterations
        refinement["distortion_refined"] = calibration.refinement.distortion_refined
    flips = []
    if reversed_right is not None:
        flips = [
            {"left": left_names[k], "right": right_names[k]}
            for k in range(len(left_names))
            if reversed_right[k]
        ]
    return {
        "schema": "edgeparts.stereo_calibration",
        "version": 1,
        "rms_left_px": calibration.rms_left,
        "rms_right_px": calibration.rms_right,
        "rms_stereo_px": calibration.rms_stereo,
        "baseline_m": rig.baseline,
        "pairs_used": len(pairs),
        "pairs_total": len(left_names) + len(rejected),
        "final_stage": final.name,
        "image_size": [rig.left.width, rig.left.height],
        "distortion_model": rig.left.distortion_model.value,
        "fix_k3": calibration.fix_k3,
        "mono_rms_px": {"left": calibration.mono_rms[0], "right": calibration.mono_rms[1]},
        "left": _intrinsics_dict(final.left_K, final.left_D),
        "right": _intrinsics_dict(final.right_K, final.right_D),
        "left2right": final.left2right.tolist(),
        "rectified": {"fx": rig.fx, "fy": rig.fy, "cx": rig.cx, "cy": rig.cy},
        "per_image": per_image,
        "refinement": refinement,
        "stages": {name: stage.summary() for name, stage in calibration.stages.items()},
        "pairs_rejected": [dict(r) for r in rejected] + dropped,
        "right_order_reversed": flips,
        "board": board.to_dict(),
        "parameters": dict(parameters or {}),
    }
