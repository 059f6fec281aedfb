"""Calibration workflows: board images in, a folder of calibration files out.

- :func:`calibrate_stereo_folder`: left and right image files (paired by sorted name);
- :func:`calibrate_stereo_bag`: the stereo pairs of a recording (at most ``max_pairs``,
  spread evenly over it);

both find the board in each pair, drop pairs that are not epipolar-consistent, calibrate
the rig (:func:`~edgeparts.calibration.stereo.calibrate_stereo`) and write
:data:`STEREO_FILES`: ``left.yaml`` and ``right.yaml`` (ROS camera_info with the
rectification R and P), ``report.json``, ``rectified_preview.png``,
``reprojection_errors.png`` and ``coverage.png``.

- :func:`calibrate_hand_eye_folder`: board images, the robot's poses (CSV) and the camera's
  camera_info; writes :data:`HAND_EYE_FILES` (``hand_eye.json``).

Outputs are written only when everything succeeded, as a whole: into a fresh sibling folder
that is then moved into place. Existing outputs in the folder are replaced only with
``force=True``.
"""

from __future__ import annotations

import functools
import glob
import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts.camera import StereoRig, read_camera_info, write_camera_info
from edgeparts.errors import EdgepartsError, InputError
from edgeparts.io.images import encode_png, read_image

from .boards import Checkerboard, Detector, detect_corners
from .handeye import (
    HandEyeCalibration,
    HandEyeMethod,
    HandEyeSetup,
    board_poses,
    calibrate_hand_eye,
    hand_eye_report,
    read_robot_poses,
)
from .plots import corner_coverage, coverage_figure, reprojection_figure
from .stereo import (
    StereoCalibration,
    calibrate_stereo,
    detect_pair,
    match_pair_orders,
    rectified_preview,
    stereo_report,
)

__all__ = [
    "HAND_EYE_FILES",
    "STEREO_FILES",
    "HandEyeResult",
    "StereoResult",
    "calibrate_hand_eye_folder",
    "calibrate_stereo_bag",
    "calibrate_stereo_folder",
    "symmetric_board_warning",
]

#: What the stereo workflows write into their output folder.
STEREO_FILES = (
    "left.yaml",
    "right.yaml",
    "report.json",
    "rectified_preview.png",
    "reprojection_errors.png",
    "coverage.png",
)
#: What :func:`calibrate_hand_eye_folder` writes into its output folder.
HAND_EYE_FILES = ("hand_eye.json",)

#: ``progress(description, total) -> tick``: a bar per loop, ticked once per pair or image.
Progress = Callable[[str, int], Callable[[], None]] | None

_EPIPOLAR_PX = 2.0  # a pair whose corners are farther from their epipolar lines is dropped


@dataclass(frozen=True, eq=False)
class StereoResult:
    """What a stereo workflow computed and wrote.

    Attributes
    ----------
    calibration : StereoCalibration
        Every stage, the pairs used and the final rig.
    report : dict
        The contents of ``report.json``.
    files : tuple of Path
        The files written, in the order of :data:`STEREO_FILES`.
    """

    calibration: StereoCalibration
    report: dict[str, Any]
    files: tuple[Path, ...]

    @property
    def rig(self) -> StereoRig:
        """The calibrated rig (what ``left.yaml`` and ``right.yaml`` hold)."""
        return self.calibration.rig

    @property
    def pairs_total(self) -> int:
        """Pairs examined (used and rejected)."""
        return int(self.report["pairs_total"])


@dataclass(frozen=True, eq=False)
class HandEyeResult:
    """What :func:`calibrate_hand_eye_folder` computed and wrote.

    Attributes
    ----------
    calibration : HandEyeCalibration
    report : dict
        The contents of ``hand_eye.json``.
    files : tuple of Path
    images_total : int
        Images examined (with and without a board or a robot pose).
    """

    calibration: HandEyeCalibration
    report: dict[str, Any]
    files: tuple[Path, ...]
    images_total: int

    @property
    def images_used(self) -> int:
        """Views the transform was estimated from."""
        return int(self.report["images_used"])


# ------------------------------------------------------------------------------ inputs


def _image_files(images: str | Sequence[str | os.PathLike[str]], name: str) -> list[str]:
    """A glob pattern's files, sorted by name, or the given files; InputError if none."""
    if isinstance(images, str | os.PathLike):
        pattern = os.fspath(images)
        paths = sorted(glob.glob(os.path.expanduser(pattern)))
        paths = [p for p in paths if os.path.isfile(p)]
        if not paths:
            msg = f"No image files match {name} {pattern!r}."
            raise InputError(msg)
        return paths
    paths = [os.fspath(p) for p in images]
    if not paths:
        msg = f"Expected {name} to name at least one image file, got none."
        raise InputError(msg)
    return paths


def _recorded(images: str | Sequence[str | os.PathLike[str]]) -> str | list[str]:
    """``images`` as report.json records it: the pattern as given, or the list of files."""
    if isinstance(images, str | os.PathLike):
        return os.fspath(images)
    return [os.fspath(p) for p in images]


def _read_pair(left: str, right: str) -> tuple[np.ndarray, np.ndarray]:
    return read_image(left, "left image"), read_image(right, "right image")


def _given(images: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return images


def _check_count(value: object, name: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        msg = f"Expected {name} to be an int >= {low}, got {value!r}."
        raise InputError(msg)
    return int(value)


def _check_settings(min_pairs: int, max_pair_rms: float, alpha: float) -> None:
    _check_count(min_pairs, "min_pairs", 3)
    if not (np.isfinite(max_pair_rms) and max_pair_rms > 0):
        msg = f"Expected max_pair_rms to be a finite number > 0 (pixels), got {max_pair_rms}."
        raise InputError(msg)
    if not (alpha == -1.0 or 0.0 <= alpha <= 1.0):
        msg = f"Expected alpha to be -1 (OpenCV's default scaling) or in 0..1, got {alpha:g}."
        raise InputError(msg)


# ------------------------------------------------------------------------------ outputs


def _check_output(output: Path, names: Sequence[str], force: bool) -> Path:
    """The overwrite policy: a new folder, or one without these outputs, or ``force``."""
    if output.exists() and not output.is_dir():
        msg = f"Output {output} is a file; give a folder."
        raise InputError(msg)
    if not output.exists():
        if not output.parent.is_dir():
            msg = f"Cannot write {output}: folder {output.parent} does not exist."
            raise InputError(msg)
        return output
    found = [name for name in names if (output / name).exists()]
    if found and not force:
        more = f" and {len(found) - 1} more" if len(found) > 1 else ""
        msg = (
            f"Refusing to overwrite the outputs in {output}: it holds {found[0]}{more}; "
            "pass force=True to replace them, or give another folder."
        )
        raise InputError(msg)
    return output


def _write_outputs(out: Path, writers: Mapping[str, Callable[[Path], object]]) -> tuple[Path, ...]:
    """Write every file into a fresh sibling folder, then move it into place as a whole."""
    temporary = out.parent / f".{out.name}.{uuid.uuid4().hex[:12]}.tmp"
    try:
        temporary.mkdir()
        for name, write in writers.items():
            write(temporary / name)
        if not out.exists():
            os.rename(temporary, out)
        else:
            for name in writers:
                os.replace(temporary / name, out / name)
            temporary.rmdir()
    except OSError as err:  # a runtime failure, not the caller's input
        msg = f"Cannot write {out}: {err.strerror or err}."
        raise EdgepartsError(msg) from err
    finally:
        if temporary.exists():
            shutil.rmtree(temporary, ignore_errors=True)
    return tuple(out / name for name in writers)


def _bytes_writer(data: bytes) -> Callable[[Path], object]:
    return lambda path: path.write_bytes(data)


def _json_writer(obj: Any) -> Callable[[Path], object]:
    return _bytes_writer((json.dumps(obj, indent=2) + "\n").encode("utf-8"))


def _ticker(progress: Progress, description: str, total: int) -> Callable[[], None]:
    if progress is None or total <= 0:
        return lambda: None
    return progress(description, total)


# ------------------------------------------------------------------------------ stereo

_Pair = tuple[str, str, Callable[[], tuple[np.ndarray, np.ndarray]]]


def calibrate_stereo_folder(
    left: str | Sequence[str | os.PathLike[str]],
    right: str | Sequence[str | os.PathLike[str]],
    board: Checkerboard,
    output: str | os.PathLike[str],
    *,
    detector: Detector | str = Detector.AUTO,
    min_pairs: int = 10,
    k3: bool = False,
    refine: bool = True,
    max_pair_rms: float = 1.0,
    alpha: float = -1.0,
    force: bool = False,
    progress: Progress = None,
) -> StereoResult:
    """Calibrate a stereo pair from image files and write :data:`STEREO_FILES`.

    Parameters
    ----------
    left, right : str or sequence of path
        A glob pattern (``"calib/left*.png"``, sorted by file name) or the files, in pair
        order; as many right as left images.
    board : Checkerboard
        Inner corners and square size (metres).
    output : path
        Folder for the outputs (created; its parent must exist).
    detector : Detector or str
        Corner detector (default auto: classic, then sb).
    min_pairs : int
        Pairs with the board found in both images, epipolar-consistent, needed; >= 3.
    k3 : bool
        Also estimate the k3 distortion coefficient (default k3 = 0, as ROS does).
    refine : bool
        Refine the rig by pycolmap bundle adjustment (kept only if not worse).
    max_pair_rms : float, pixels
        Pairs whose reprojection RMS exceeds this are dropped; > 0.
    alpha : float
        ``cv2.stereoRectify``'s free scaling: -1 (its default) or 0..1.
    force : bool
        Replace outputs already in ``output``; without it they are an error, raised before
        any work.
    progress : callable, optional
        ``progress(description, total) -> tick``, ticked once per pair.

    Returns
    -------
    StereoResult

    Raises
    ------
    InputError
        Bad settings, no matching images, as many left as right images missing, images of
        different sizes, too few usable pairs (each message names the input), or existing
        outputs without ``force``. Nothing is written then.
    FileFormatError
        An image file that cannot be decoded.
    """
    _check_settings(min_pairs, max_pair_rms, alpha)
    out = _check_output(Path(output), STEREO_FILES, force)
    lefts, rights = _image_files(left, "left"), _image_files(right, "right")
    if len(lefts) != len(rights):
        msg = (
            f"Expected as many right as left images (pairs are formed by sorted file name), "
            f"got {len(lefts)} left and {len(rights)} right."
        )
        raise InputError(msg)
    pairs = [
        (lp, rp, functools.partial(_read_pair, lp, rp))
        for lp, rp in zip(lefts, rights, strict=True)
    ]
    parameters: dict[str, Any] = {"left": _recorded(left), "right": _recorded(right), "bag": None}
    parameters |= {"config": None, "max_pairs": None}
    return _calibrate_pairs(
        iter(pairs), len(pairs), board, out, parameters, detector=detector,
        min_pairs=min_pairs, k3=k3, refine=refine, max_pair_rms=max_pair_rms, alpha=alpha,
        progress=progress,
    )  # fmt: skip


def calibrate_stereo_bag(
    bag: str | os.PathLike[str],
    board: Checkerboard,
    output: str | os.PathLike[str],
    *,
    config: str | os.PathLike[str] | None = None,
    max_pairs: int = 100,
    detector: Detector | str = Detector.AUTO,
    min_pairs: int = 10,
    k3: bool = False,
    refine: bool = True,
    max_pair_rms: float = 1.0,
    alpha: float = -1.0,
    force: bool = False,
    progress: Progress = None,
) -> StereoResult:
    """Calibrate a stereo pair from a recording's stereo pairs and write :data:`STEREO_FILES`.

    Parameters
    ----------
    bag : path
        A recording (.bag, .mcap, .db3 or a ROS 2 bag folder) with the stereo image topics
        of the recording contract (docs/recording.md).
    config : path, optional
        A TOML file of topic names (:class:`edgeparts.bags.RecordingConfig`).
    max_pairs : int
        At most this many pairs, spread evenly over the recording's pair stamps, are
        examined; >= 3.
    board, output, detector, min_pairs, k3, refine, max_pair_rms, alpha, force, progress
        As for :func:`calibrate_stereo_folder`. Pairs are named ``BAG@STAMP_NS:left`` and
        ``BAG@STAMP_NS:right`` in the report.

    Returns
    -------
    StereoResult

    Raises
    ------
    InputError
        As :func:`calibrate_stereo_folder`; also a recording without stereo pairs.
    """
    from edgeparts.bags import RecordingConfig, open_recording

    _check_settings(min_pairs, max_pair_rms, alpha)
    _check_count(max_pairs, "max_pairs", 3)
    out = _check_output(Path(output), STEREO_FILES, force)
    bag = Path(bag)
    if not bag.exists():
        msg = f"Recording {bag}: no such file or folder."
        raise InputError(msg)
    parameters: dict[str, Any] = {"left": None, "right": None, "bag": str(bag)}
    parameters |= {"config": None if config is None else str(config), "max_pairs": max_pairs}
    recording_config = RecordingConfig.from_toml(config) if config is not None else None
    with open_recording(bag, recording_config) as recording:
        stamps = recording.pair_stamps()
        if stamps.size == 0:
            n_left, n_right = recording.unpaired_counts
            msg = (
                f"Expected stereo pairs in {bag}, found none ({n_left} left and {n_right} "
                "right images without a partner)."
            )
            raise InputError(msg)
        if stamps.size > max_pairs:
            pick = np.unique(np.linspace(0, stamps.size - 1, max_pairs).round().astype(int))
            stamps = stamps[pick]

        def pairs() -> Iterator[_Pair]:
            for pair in recording.stereo_pairs(stamps):
                name = f"{bag}@{pair.stamp_ns}"
                images = (np.asarray(pair.left), np.asarray(pair.right))
                yield f"{name}:left", f"{name}:right", functools.partial(_given, images)

        return _calibrate_pairs(
            pairs(), int(stamps.size), board, out, parameters, detector=detector,
            min_pairs=min_pairs, k3=k3, refine=refine, max_pair_rms=max_pair_rms, alpha=alpha,
            progress=progress,
        )  # fmt: skip


def _calibrate_pairs(
    pairs: Iterator[_Pair],
    total: int,
    board: Checkerboard,
    out: Path,
    sources: dict[str, Any],
    *,
    detector: Detector | str,
    min_pairs: int,
    k3: bool,
    refine: bool,
    max_pair_rms: float,
    alpha: float,
    progress: Progress,
) -> StereoResult:
    """Detect, check, calibrate, report and write: the workflow behind both sources."""
    detector = Detector.parse(detector)
    lefts: list[str] = []
    rights: list[str] = []
    loaders: list[Callable[[], tuple[np.ndarray, np.ndarray]]] = []
    size: tuple[int, int] | None = None
    found: list[tuple[int, np.ndarray, np.ndarray]] = []
    rejected: list[dict[str, str]] = []
    tick = _ticker(progress, "stereo pairs", total)
    for k, (lp, rp, load) in enumerate(pairs):
        lefts.append(lp)
        rights.append(rp)
        loaders.append(load)
        left, right = load()
        sizes = {(im.shape[1], im.shape[0]) for im in (left, right)}
        if size is not None:
            sizes.add(size)
        if len(sizes) != 1:
            got = (
                f"{left.shape[1]}x{left.shape[0]} ({lp}) and "
                f"{right.shape[1]}x{right.shape[0]} ({rp})"
            )
            msg = f"Expected every left and right image to have one size, got {got}" + (
                f" after {size[0]}x{size[1]}." if size is not None else "."
            )
            raise InputError(msg)
        size = sizes.pop()
        cl, cr = detect_pair(left, right, board, detector=detector)
        if cl is None or cr is None:
            where = (
                "both images"
                if cl is None and cr is None
                else ("left" if cl is None else "right") + " image"
            )
            rejected.append({"left": lp, "right": rp, "reason": f"board not found in the {where}"})
        else:
            found.append((k, cl, cr))
        tick()
    if len(found) < min_pairs:
        msg = (
            f"Expected the {board.cols}x{board.rows} board in both images of at least "
            f"{min_pairs} pairs (min_pairs), found it in {len(found)} of {len(lefts)}."
        )
        raise InputError(msg)
    if size is None:  # pragma: no cover - min_pairs >= 3 pairs were read
        msg = "Expected at least one stereo pair, got none."
        raise InputError(msg)
    L = np.stack([f[1] for f in found])
    R, flipped, errors = match_pair_orders(L, np.stack([f[2] for f in found]))
    consistent = ~(errors > _EPIPOLAR_PX)
    for i in np.flatnonzero(~consistent):
        k = found[i][0]
        reason = f"left and right corners are not epipolar-consistent ({errors[i]:.2f} px)"
        rejected.append({"left": lefts[k], "right": rights[k], "reason": reason})
    index = [f[0] for f, ok in zip(found, consistent, strict=True) if ok]
    if len(index) < min_pairs:
        msg = (
            f"Expected at least {min_pairs} epipolar-consistent pairs (min_pairs), got "
            f"{len(index)} of {len(lefts)}."
        )
        raise InputError(msg)
    calibration = calibrate_stereo(
        board, L[consistent], R[consistent], size, fix_k3=not k3, refine=refine,
        max_pair_rms=max_pair_rms, min_pairs=min_pairs, alpha=alpha,
    )  # fmt: skip
    parameters = {
        **sources, "board": f"{board.cols}x{board.rows}", "square_m": board.square,
        "min_pairs": min_pairs, "detector": detector.value, "k3": k3, "refine": refine,
        "max_pair_rms_px": max_pair_rms, "alpha": alpha,
    }  # fmt: skip
    report = stereo_report(
        calibration, board, left_names=[lefts[k] for k in index],
        right_names=[rights[k] for k in index], rejected=rejected,
        reversed_right=list(flipped[consistent]), parameters=parameters,
    )  # fmt: skip
    used = np.asarray(calibration.pairs)
    corners_left, corners_right = L[consistent][used], R[consistent][used]
    report["coverage"] = {
        "cells": [8, 6],
        "left": corner_coverage(corners_left, size),
        "right": corner_coverage(corners_right, size),
    }
    per_image = report["per_image"]
    errors_png = reprojection_figure(
        [p["rms_left_px"] for p in per_image], [p["rms_right_px"] for p in per_image],
        labels=[str(i) for i in range(len(per_image))],
        overall=(report["rms_left_px"], report["rms_right_px"]), threshold=max_pair_rms,
    )  # fmt: skip
    coverage_png = coverage_figure(corners_left, corners_right, size)
    first = index[int(calibration.pairs[0])]
    png = encode_png(rectified_preview(calibration.rig, *loaders[first]()), "rectified preview")
    rig = calibration.rig
    files = _write_outputs(
        out,
        {
            "left.yaml": lambda p: write_camera_info(p, rig.left),
            "right.yaml": lambda p: write_camera_info(p, rig.right),
            "report.json": _json_writer(report),
            "rectified_preview.png": _bytes_writer(png),
            "reprojection_errors.png": _bytes_writer(errors_png),
            "coverage.png": _bytes_writer(coverage_png),
        },
    )
    return StereoResult(calibration, report, files)


# ------------------------------------------------------------------------------ hand-eye


def symmetric_board_warning(board: Checkerboard) -> str | None:
    """The warning for a board that looks the same turned by 180 degrees, or None."""
    if not board.symmetric:
        return None
    return (
        f"a {board.cols}x{board.rows} board looks the same turned by 180 degrees (cols + rows "
        "is even): its frame may flip between views; prefer a board with cols + rows odd"
    )


def calibrate_hand_eye_folder(
    poses: str | os.PathLike[str],
    images: str | Sequence[str | os.PathLike[str]],
    camera_info: str | os.PathLike[str],
    board: Checkerboard,
    output: str | os.PathLike[str],
    *,
    setup: HandEyeSetup | str = HandEyeSetup.EYE_IN_HAND,
    method: HandEyeMethod | str = HandEyeMethod.TSAI,
    detector: Detector | str = Detector.AUTO,
    min_poses: int = 5,
    force: bool = False,
    progress: Progress = None,
) -> HandEyeResult:
    """Calibrate a hand-eye transform from board images and robot poses; write hand_eye.json.

    Parameters
    ----------
    poses : path
        CSV file with a header: ``image`` (image file name) or ``stamp_ns`` (int
        nanoseconds; images are then named ``<stamp_ns>.png``), then x y z (metres) and qw
        qx qy qz of gripper2base (:func:`~edgeparts.calibration.handeye.read_robot_poses`).
    images : str or sequence of path
        A glob pattern of the board images, or the files.
    camera_info : path
        The camera's ROS camera_info YAML (board poses come from solvePnP with it).
    board : Checkerboard
    output : path
        Folder for ``hand_eye.json`` (created; its parent must exist).
    setup : HandEyeSetup or str
        ``eye-in-hand`` (camera on the gripper: cam2gripper) or ``eye-to-hand`` (fixed
        camera, board on the gripper: cam2base).
    method : HandEyeMethod or str
        The ``cv2.calibrateHandEye`` solver.
    detector : Detector or str
    min_poses : int
        Images with a robot pose and the board found needed; >= 3.
    force : bool
        Replace an existing ``hand_eye.json`` in ``output``.
    progress : callable, optional
        ``progress(description, total) -> tick``, ticked once per image.

    Returns
    -------
    HandEyeResult
        ``report["warnings"]`` holds :func:`symmetric_board_warning` for a symmetric board.

    Raises
    ------
    InputError
        Bad settings, no matching images, an image whose size differs from camera_info's,
        too few usable views, or an existing output without ``force``.
    FileFormatError
        An unreadable poses CSV, camera_info file or image.
    """
    setup, method, detector = (
        HandEyeSetup.parse(setup),
        HandEyeMethod.parse(method),
        Detector.parse(detector),
    )
    _check_count(min_poses, "min_poses", 3)
    out = _check_output(Path(output), HAND_EYE_FILES, force)
    files = _image_files(images, "images")
    warning = symmetric_board_warning(board)
    camera = read_camera_info(camera_info)
    robot = read_robot_poses(poses)
    rejected: list[dict[str, str]] = []
    views: list[tuple[int, str, np.ndarray]] = []
    tick = _ticker(progress, "hand-eye images", len(files))
    for path in files:
        row = robot.index(path)
        if row is None:
            rejected.append({"image": path, "reason": f"no robot pose for it in {poses}"})
            tick()
            continue
        image = camera.check_image(read_image(path), name=f"image {path}")
        corners = detect_corners(image, board, detector=detector)
        if corners is None:
            rejected.append({"image": path, "reason": "board not found"})
        else:
            views.append((row, path, corners))
        tick()
    if len(views) < min_poses:
        msg = (
            f"Expected the board in at least {min_poses} images with a robot pose "
            f"(min_poses), found {len(views)} of {len(files)}."
        )
        raise InputError(msg)
    views.sort(key=lambda v: v[0])  # the robot's order (rows of the poses file)
    board2cam, pnp_rms = board_poses(np.stack([v[2] for v in views]), board, camera)
    gripper2base = robot.gripper2base[[v[0] for v in views]]
    result = calibrate_hand_eye(gripper2base, board2cam, setup=setup, method=method)
    parameters = {
        "poses": os.fspath(poses), "images": _recorded(images),
        "camera_info": os.fspath(camera_info), "board": f"{board.cols}x{board.rows}",
        "square_m": board.square, "setup": setup.value, "method": method.value,
        "detector": detector.value, "min_poses": min_poses,
    }  # fmt: skip
    report = hand_eye_report(
        result, [v[1] for v in views], pnp_rms=list(pnp_rms), rejected=rejected, board=board,
        parameters=parameters,
    )  # fmt: skip
    report["warnings"] = [] if warning is None else [warning]
    written = _write_outputs(out, {"hand_eye.json": _json_writer(report)})
    return HandEyeResult(result, report, written, len(files))
