"""Bundle adjustment of a stereo rig on checkerboard views with pycolmap.

The rig is modelled the way COLMAP models multi-camera rigs (pycolmap >= 3.12): one
``Rig`` with the left camera as its reference sensor and the right camera at
``sensor_from_rig = left2right``; one ``Frame`` per stereo pair whose ``rig_from_world`` is
the board pose ``board2left`` (the board frame is COLMAP's world); one ``Image`` per camera
and pair; one 3D point per board corner, seen by every image and held constant (the board is
the known grid, which also fixes the gauge and the scale). The adjustment refines both
cameras' intrinsics (focal lengths, principal points and distortion), the shared
left-to-right pose and every board pose by minimising the squared reprojection errors of
all corners, i.e. exactly the cost of ``cv2.stereoCalibrate`` without its approximations.

pycolmap's ``OPENCV`` camera model (fx, fy, cx, cy, k1, k2, p1, p2) is OpenCV's plumb_bob
with k3 = 0. With k3 estimated (``fix_k3=False``) the cameras use ``FULL_OPENCV`` with
k4 = k5 = k6 = 0 and their distortion is held constant, because pycolmap refines all extra
parameters of a camera or none; focal lengths, principal points and poses are still refined.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pycolmap

from edgeparts.errors import InputError

from .boards import Checkerboard

__all__ = ["RigRefinement", "refine_stereo_rig"]


@dataclass(frozen=True, eq=False)
class RigRefinement:
    """Result of :func:`refine_stereo_rig`.

    Attributes
    ----------
    left_K, right_K : ndarray of shape (3, 3), pixels
    left_D, right_D : ndarray of shape (5,)
        plumb_bob coefficients k1 k2 p1 p2 k3.
    left2right : ndarray of shape (4, 4), metres
    board2left : ndarray of shape (n, 4, 4), metres
    converged : bool
        Ceres reported convergence (not "no convergence" nor failure).
    iterations : int
        Successful plus unsuccessful Ceres steps.
    initial_cost, final_cost : float, pixels**2
        Half the sum of squared reprojection errors before and after.
    distortion_refined : bool
        Whether the distortion coefficients were free (see the module docstring).
    """

    left_K: np.ndarray  # noqa: N815 - K and D as in OpenCV and ROS
    left_D: np.ndarray  # noqa: N815 - K and D as in OpenCV and ROS
    right_K: np.ndarray  # noqa: N815 - K and D as in OpenCV and ROS
    right_D: np.ndarray  # noqa: N815 - K and D as in OpenCV and ROS
    left2right: np.ndarray
    board2left: np.ndarray
    converged: bool
    iterations: int
    initial_cost: float
    final_cost: float
    distortion_refined: bool


def _camera(camera_id: int, K: np.ndarray, D: np.ndarray, size: tuple[int, int], full: bool):
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    k1, k2, p1, p2, k3 = D[:5]
    if full:
        params = [fx, fy, cx, cy, k1, k2, p1, p2, k3, 0.0, 0.0, 0.0]
        model = "FULL_OPENCV"
    else:
        params = [fx, fy, cx, cy, k1, k2, p1, p2]
        model = "OPENCV"
    return pycolmap.Camera(
        camera_id=camera_id, model=model, width=size[0], height=size[1], params=params
    )


def _rigid(a2b: np.ndarray) -> pycolmap.Rigid3d:
    return pycolmap.Rigid3d(pycolmap.Rotation3d(a2b[:3, :3].copy()), a2b[:3, 3].copy())


def _matrix(rigid: pycolmap.Rigid3d | None) -> np.ndarray:
    if rigid is None:  # pragma: no cover - every pose was set before the adjustment
        msg = "Expected pycolmap to keep every pose, got None."
        raise InputError(msg)
    out = np.eye(4)
    out[:3, :] = rigid.matrix()
    return out


def _intrinsics(camera: pycolmap.Camera) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(camera.params, dtype=np.float64)
    K = np.array([[p[0], 0.0, p[2]], [0.0, p[1], p[3]], [0.0, 0.0, 1.0]])
    D = np.zeros(5)
    D[:4] = p[4:8]
    if p.size > 8:
        D[4] = p[8]
    return K, D


def refine_stereo_rig(
    board: Checkerboard,
    left_corners,
    right_corners,
    left_K,
    left_D,
    right_K,
    right_D,
    left2right,
    board2left,
    image_size: tuple[int, int],
    *,
    fix_k3: bool = True,
    max_iterations: int = 200,
) -> RigRefinement:
    """Refine a stereo calibration by rig bundle adjustment (see the module docstring).

    Parameters
    ----------
    board : Checkerboard
    left_corners, right_corners : array_like of shape (n, cols * rows, 2), pixels
        Corners of each pair in the board's canonical order.
    left_K, right_K : array_like of shape (3, 3), pixels
        Initial intrinsics (zero skew).
    left_D, right_D : array_like of shape (5,)
        Initial plumb_bob coefficients; with ``fix_k3`` k3 must be 0.
    left2right : array_like of shape (4, 4), metres
        Initial left optical frame -> right optical frame.
    board2left : array_like of shape (n, 4, 4), metres
        Initial board poses in the left camera.
    image_size : (int, int)
        (width, height), pixels.
    fix_k3 : bool
        Keep k3 = 0 and refine k1 k2 p1 p2; otherwise hold the distortion constant.
    max_iterations : int

    Returns
    -------
    RigRefinement
    """
    L = np.asarray(left_corners, dtype=np.float64)
    Rc = np.asarray(right_corners, dtype=np.float64)
    poses = np.asarray(board2left, dtype=np.float64)
    n, m = board.n_corners, len(poses)
    if L.shape != (m, n, 2) or Rc.shape != (m, n, 2) or poses.shape != (m, 4, 4):
        msg = (
            f"Expected corners of shape ({m}, {n}, 2) for {m} board poses, got left "
            f"{L.shape} and right {Rc.shape}."
        )
        raise InputError(msg)
    DL, DR = (np.zeros(5) for _ in range(2))
    DL[: len(left_D)] = np.asarray(left_D, dtype=np.float64).ravel()[:5]
    DR[: len(right_D)] = np.asarray(right_D, dtype=np.float64).ravel()[:5]
    if fix_k3 and (DL[4] != 0.0 or DR[4] != 0.0):
        msg = f"Expected k3 = 0 with fix_k3, got {DL[4]!r} (left) and {DR[4]!r} (right)."
        raise InputError(msg)
    full = not fix_k3
    rec = pycolmap.Reconstruction()
    cam_l = _camera(1, np.asarray(left_K, dtype=np.float64), DL, image_size, full)
    cam_r = _camera(2, np.asarray(right_K, dtype=np.float64), DR, image_size, full)
    rec.add_camera(cam_l)
    rec.add_camera(cam_r)
    rig = pycolmap.Rig(rig_id=1)
    rig.add_ref_sensor(cam_l.sensor_id)
    rig.add_sensor(cam_r.sensor_id, _rigid(np.asarray(left2right, dtype=np.float64)))
    rec.add_rig(rig)
    point_ids = [rec.add_point3D(xyz, pycolmap.Track()) for xyz in board.object_points]
    for k in range(m):
        frame = pycolmap.Frame(frame_id=k + 1, rig_id=1)
        frame.rig_from_world = _rigid(poses[k])
        images = []
        for cam, corners in ((cam_l, L[k]), (cam_r, Rc[k])):
            points = pycolmap.Point2DList([pycolmap.Point2D(xy) for xy in corners])
            image = pycolmap.Image(
                name=f"{k}_{cam.camera_id}",
                points2D=points,
                camera_id=cam.camera_id,
                image_id=2 * k + cam.camera_id,
            )
            image.frame_id = k + 1
            frame.add_data_id(image.data_id)
            images.append(image)
        rec.add_frame(frame)
        for image in images:
            rec.add_image(image)
            for idx, pid in enumerate(point_ids):
                rec.add_observation(pid, pycolmap.TrackElement(image.image_id, idx))
        rec.register_frame(k + 1)

    options = pycolmap.BundleAdjustmentOptions()
    options.refine_focal_length = True
    options.refine_principal_point = True
    options.refine_extra_params = fix_k3
    options.refine_rig_from_world = True
    options.refine_sensor_from_rig = True
    options.refine_points3D = False
    options.print_summary = False
    solver = options.ceres.solver_options
    solver.max_num_iterations = int(max_iterations)
    solver.function_tolerance = 1e-14
    solver.gradient_tolerance = 1e-14
    solver.parameter_tolerance = 1e-14
    solver.num_threads = 1
    config = pycolmap.BundleAdjustmentConfig()
    for image_id in rec.reg_image_ids():
        config.add_image(image_id)
    for pid in point_ids:
        config.add_constant_point(pid)
    summary = pycolmap.create_default_bundle_adjuster(options, config, rec).solve()
    ceres = summary.ceres_summary  # type: ignore[attr-defined]  # Ceres backend's summary
    converged = summary.termination_type == pycolmap.BundleAdjustmentTerminationType.CONVERGENCE
    left_K_new, left_D_new = _intrinsics(rec.camera(1))
    right_K_new, right_D_new = _intrinsics(rec.camera(2))
    l2r = _matrix(rec.rig(1).sensor_from_rig(cam_r.sensor_id))
    b2l = np.stack([_matrix(rec.frame(k + 1).rig_from_world) for k in range(m)])
    return RigRefinement(
        left_K=left_K_new,
        left_D=left_D_new,
        right_K=right_K_new,
        right_D=right_D_new,
        left2right=l2r,
        board2left=b2l,
        converged=bool(converged),
        iterations=int(ceres.num_successful_steps + ceres.num_unsuccessful_steps),
        initial_cost=float(ceres.initial_cost),
        final_cost=float(ceres.final_cost),
        distortion_refined=fix_k3,
    )
