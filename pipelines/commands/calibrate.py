"""Calibrate a stereo pair (stereo) or a hand-eye transform (hand-eye) from checkerboard images.

Each action has its own help (`edgeparts calibrate stereo --help`). Outputs are written only
when everything succeeded; an output folder already holding them needs --force.

Examples:
  edgeparts calibrate stereo --left 'calib/left*.png' --right 'calib/right*.png' \\
      --board 9x6 --square 0.03 -o calib_out/
  edgeparts calibrate hand-eye --poses poses.csv --images 'he/*.png' \\
      --camera-info calib_out/left.yaml --board 9x6 --square 0.03 -o he_out/ --method park
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import glob
import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgeparts.camera import read_camera_info, write_camera_info
from edgeparts.errors import EdgepartsError, FileFormatError, InputError
from edgeparts.pipelines.commands.common import (
    Console,
    HelpFormatter,
    add_common,
    check_float,
    check_input_file,
    check_int,
    check_output_folder,
)

NAME = "calibrate"
HELP = "calibrate a stereo pair or a hand-eye transform from checkerboard images"

STEREO_DOC = """Calibrate a stereo pair from checkerboard images.

Takes the pairs from --left and --right image globs (paired by sorted file name; the two
globs must match as many files) or from a recording (--bag: the stereo image topics of the
recording contract, or of --config TOML; at most --max-pairs pairs spread evenly over the
recording are examined), finds the board (--board COLSxROWS counts INNER corners, as ROS
camera_calibration does; --square in metres) in both images of each pair, calibrates each
camera and the pair with OpenCV, refines the rig by pycolmap bundle adjustment (kept only
if not worse) and writes OUT/left.yaml and OUT/right.yaml (ROS camera_info, with the
rectification R and P), OUT/report.json, OUT/rectified_preview.png, and two plots:
OUT/reprojection_errors.png (each used pair's RMS) and OUT/coverage.png (every used corner
over each image, with the share of an 8 x 6 grid of cells they reach). Outputs are written
only when everything succeeded; a folder already holding them needs --force.

Examples:
  edgeparts calibrate stereo --left 'calib/left*.png' --right 'calib/right*.png' \\
      --board 9x6 --square 0.03 -o calib_out/
  edgeparts calibrate stereo --bag calib.bag --board 9x6 --square 0.03 -o calib_out/
"""

HAND_EYE_DOC = """Calibrate a hand-eye transform from checkerboard images and robot poses.

--poses is a CSV file with a header: a column `image` (image file name) or `stamp_ns` (int
nanoseconds; image files are then named <stamp_ns>.png), then x y z (metres) and qw qx qy
qz of gripper2base, the gripper pose in the robot's base frame. Board poses come from
solvePnP with --camera-info; writes OUT/hand_eye.json with cam2gripper (--eye-in-hand,
default) or cam2base (--eye-to-hand). It is written only when everything succeeded; a
folder already holding it needs --force.

Example:
  edgeparts calibrate hand-eye --poses poses.csv --images 'he/*.png' \\
      --camera-info calib_out/left.yaml --board 9x6 --square 0.03 -o he_out/ --method park
"""

#: What each action writes into its output folder.
STEREO_FILES = (
    "left.yaml",
    "right.yaml",
    "report.json",
    "rectified_preview.png",
    "reprojection_errors.png",
    "coverage.png",
)
HAND_EYE_FILES = ("hand_eye.json",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``edgeparts calibrate stereo`` and ``edgeparts calibrate hand-eye``."""
    from edgeparts.calibration import Detector, HandEyeMethod

    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    fmt = HelpFormatter
    st = sub.add_parser(
        "stereo", help="stereo calibration", description=STEREO_DOC, formatter_class=fmt
    )
    st.add_argument("--left", metavar="GLOB", help="left images, e.g. 'd/left*.png'")
    st.add_argument("--right", metavar="GLOB", help="right images (same count)")
    st.add_argument("--bag", type=Path, metavar="BAG",
                    help="or: a recording of stereo pairs (.bag, .mcap, .db3)")  # fmt: skip
    st.add_argument("--config", type=Path, metavar="TOML",
                    help="with --bag: topic names (docs/recording.md)")  # fmt: skip
    st.add_argument("--max-pairs", type=int, default=100, metavar="N",
                    help="with --bag: pairs examined, spread evenly, >= 3")  # fmt: skip
    he = sub.add_parser(
        "hand-eye", help="hand-eye calibration", description=HAND_EYE_DOC, formatter_class=fmt
    )
    he.add_argument(
        "--poses", required=True, type=Path, help="CSV: image|stamp_ns,x,y,z,qw,qx,qy,qz"
    )
    he.add_argument("--images", required=True, metavar="GLOB", help="board images")
    he.add_argument("--camera-info", required=True, type=Path, help="ROS camera_info YAML")
    side = he.add_mutually_exclusive_group()
    side.add_argument("--eye-in-hand", dest="setup", action="store_const", const="eye-in-hand",
                      help="camera on the gripper: estimate cam2gripper (default)")  # fmt: skip
    side.add_argument("--eye-to-hand", dest="setup", action="store_const", const="eye-to-hand",
                      help="fixed camera, board on the gripper: estimate cam2base")  # fmt: skip
    he.set_defaults(setup="eye-in-hand")
    he.add_argument("--method", choices=[m.value for m in HandEyeMethod], default="tsai",
                    help="cv2.calibrateHandEye solver")  # fmt: skip
    he.add_argument("--min-poses", type=int, default=5, help="views needed, >= 3")
    for p in (st, he):
        p.add_argument(
            "--board", required=True, metavar="COLSxROWS", help="inner corners, e.g. 9x6"
        )
        p.add_argument("--square", required=True, type=float, metavar="METRES", help="square size")
        p.add_argument(
            "-o", "--output", required=True, type=Path, metavar="OUT", help="output folder"
        )
        p.add_argument("--detector", choices=[d.value for d in Detector], default="auto",
                       help="corner detector (default auto: classic, then sb)")  # fmt: skip
        add_common(p)
    st.add_argument("--min-pairs", type=int, default=10, help="pairs needed, >= 3")
    st.add_argument("--k3", action="store_true", help="also estimate k3 (default k3 = 0, as ROS)")
    st.add_argument("--no-refine", action="store_true", help="skip the pycolmap refinement")
    st.add_argument("--max-pair-rms", type=float, default=1.0, metavar="PX",
                    help="drop pairs above this reprojection RMS, > 0")  # fmt: skip
    st.add_argument("--alpha", type=float, default=-1.0,
                    help="stereoRectify free scaling: -1 (default), or 0..1")  # fmt: skip


def _glob(pattern: str, option: str) -> list[str]:
    paths = sorted(glob.glob(os.path.expanduser(pattern)))
    paths = [p for p in paths if os.path.isfile(p)]
    if not paths:
        msg = f"No image files match {option} {pattern!r}."
        raise InputError(msg)
    return paths


def _read_image(path: str) -> np.ndarray:
    image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if image is None:
        msg = f"Cannot read image {path}: not a file OpenCV can decode."
        raise FileFormatError(msg)
    return image


def _write_outputs(out: Path, writers: dict[str, Callable[[Path], object]]) -> list[Path]:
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
    except OSError as err:  # a runtime failure (exit code 1), not the user's input
        msg = f"Cannot write {out}: {err.strerror or err}."
        raise EdgepartsError(msg) from err
    finally:
        if temporary.exists():
            shutil.rmtree(temporary, ignore_errors=True)
    return [out / name for name in writers]


def _bytes_writer(data: bytes) -> Callable[[Path], object]:
    return lambda path: path.write_bytes(data)


def _json_writer(obj: Any) -> Callable[[Path], object]:
    return _bytes_writer((json.dumps(obj, indent=2) + "\n").encode("utf-8"))


@contextlib.contextmanager
def _progress(console: Console, total: int, desc: str) -> Iterator[Callable[[], None]]:
    bar = console.progress(total, desc, "image")
    try:
        yield lambda: bar.update(1)
    finally:
        bar.close()


def _board(args: argparse.Namespace):
    from edgeparts.calibration import Checkerboard
    from edgeparts.calibration.boards import check_square

    square = check_square(args.square, "--square")  # > 0.5 m: names the unit slip
    return Checkerboard.parse(args.board, square)


def _image_pairs(args: argparse.Namespace) -> Iterator[tuple[str, str, Callable[[], Any]]]:
    """(left name, right name, load) per pair, load() -> (left image, right image)."""
    if args.bag is not None:
        if args.left is not None or args.right is not None:
            msg = "Expected either --bag or --left/--right images, got both."
            raise InputError(msg)
        yield from _bag_pairs(args)
        return
    if args.left is None or args.right is None:
        msg = "Expected --left and --right image globs, or --bag with a recording."
        raise InputError(msg)
    if args.config is not None:
        msg = "Expected --config only with --bag (it names the recording's topics)."
        raise InputError(msg)
    lefts, rights = _glob(args.left, "--left"), _glob(args.right, "--right")
    if len(lefts) != len(rights):
        msg = (
            f"Expected as many --right as --left images (pairs are formed by sorted file name), "
            f"got {len(lefts)} left and {len(rights)} right."
        )
        raise InputError(msg)
    for lp, rp in zip(lefts, rights, strict=True):
        yield lp, rp, functools.partial(_read_pair, lp, rp)


def _read_pair(left: str, right: str) -> tuple[np.ndarray, np.ndarray]:
    return _read_image(left), _read_image(right)


def _given(images: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return images


def _bag_pairs(args: argparse.Namespace) -> Iterator[tuple[str, str, Callable[[], Any]]]:
    """The pairs of a recording: at most --max-pairs, evenly spread over its pair stamps."""
    from edgeparts.bags import RecordingConfig, open_recording

    config = RecordingConfig.from_toml(args.config) if args.config else None
    with open_recording(args.bag, config) as recording:
        stamps = recording.pair_stamps()
        if stamps.size == 0:
            left, right = recording.unpaired_counts
            msg = (
                f"Expected stereo pairs in {args.bag}, found none ({left} left and {right} "
                "right images without a partner)."
            )
            raise InputError(msg)
        if stamps.size > args.max_pairs:
            pick = np.unique(np.linspace(0, stamps.size - 1, args.max_pairs).round().astype(int))
            stamps = stamps[pick]
        for pair in recording.stereo_pairs(stamps):
            name = f"{args.bag}@{pair.stamp_ns}"
            images = (np.asarray(pair.left), np.asarray(pair.right))
            yield f"{name}:left", f"{name}:right", functools.partial(_given, images)


def check(args: argparse.Namespace) -> None:
    """Validate every argument, input and the output folder before any work."""
    _board(args)
    if args.action == "hand-eye":
        check_int("--min-poses", args.min_poses, low=3)
        check_input_file(args.poses, "--poses", "CSV file")
        check_input_file(args.camera_info, "--camera-info", "camera_info YAML file")
        _glob(args.images, "--images")
        check_output_folder(args.output, force=args.force, outputs=HAND_EYE_FILES)
        return
    check_int("--min-pairs", args.min_pairs, low=3)
    check_int("--max-pairs", args.max_pairs, low=3)
    check_float("--max-pair-rms", args.max_pair_rms, low=0.0, unit="pixels")
    alpha = check_float("--alpha", args.alpha, low=-1.0, high=1.0, inclusive=True)
    if -1.0 < alpha < 0.0:
        msg = f"Expected --alpha to be -1 (OpenCV's default scaling) or in 0..1, got {alpha:g}."
        raise InputError(msg)
    if args.bag is not None:
        if args.left is not None or args.right is not None:
            msg = "Expected either --bag or --left/--right images, got both."
            raise InputError(msg)
        if not args.bag.exists():
            msg = f"--bag {args.bag}: no such recording."
            raise InputError(msg)
        if args.config is not None:
            check_input_file(args.config, "--config", "TOML file")
    else:
        if args.left is None or args.right is None:
            msg = "Expected --left and --right image globs, or --bag with a recording."
            raise InputError(msg)
        if args.config is not None:
            msg = "Expected --config only with --bag (it names the recording's topics)."
            raise InputError(msg)
        _glob(args.left, "--left")
        _glob(args.right, "--right")
    check_output_folder(args.output, force=args.force, outputs=STEREO_FILES)


def _run_stereo(args: argparse.Namespace, console: Console) -> int:
    from edgeparts.calibration import calibrate_stereo, detect_pair, match_pair_orders
    from edgeparts.calibration.plots import corner_coverage, coverage_figure, reprojection_figure
    from edgeparts.calibration.stereo import rectified_preview, stereo_report

    board = _board(args)
    source = list(_image_pairs(args)) if args.bag is None else None
    total = len(source) if source is not None else args.max_pairs
    lefts: list[str] = []
    rights: list[str] = []
    loaders: list[Callable[[], Any]] = []
    size: tuple[int, int] | None = None
    found: list[tuple[int, np.ndarray, np.ndarray]] = []
    rejected: list[dict[str, str]] = []
    with _progress(console, total, "stereo pairs") as step:
        for k, (lp, rp, load) in enumerate(source if source is not None else _image_pairs(args)):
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
            cl, cr = detect_pair(left, right, board, detector=args.detector)
            if cl is None or cr is None:
                where = (
                    "both images"
                    if cl is None and cr is None
                    else ("left" if cl is None else "right") + " image"
                )
                rejected.append(
                    {"left": lp, "right": rp, "reason": f"board not found in the {where}"}
                )
            else:
                found.append((k, cl, cr))
            step()
    if len(found) < args.min_pairs:
        msg = (
            f"Expected the {board.cols}x{board.rows} board in both images of at least "
            f"--min-pairs {args.min_pairs} pairs, found it in {len(found)} of {len(lefts)}."
        )
        raise InputError(msg)
    if size is None:  # pragma: no cover - --min-pairs >= 3 pairs were read
        msg = "Expected at least one stereo pair, got none."
        raise InputError(msg)
    L = np.stack([f[1] for f in found])
    R, flipped, errors = match_pair_orders(L, np.stack([f[2] for f in found]))
    consistent = ~(errors > 2.0)
    for i in np.flatnonzero(~consistent):
        k = found[i][0]
        reason = f"left and right corners are not epipolar-consistent ({errors[i]:.2f} px)"
        rejected.append({"left": lefts[k], "right": rights[k], "reason": reason})
    index = [f[0] for f, ok in zip(found, consistent, strict=True) if ok]
    if len(index) < args.min_pairs:
        msg = (
            f"Expected at least --min-pairs {args.min_pairs} epipolar-consistent pairs, got "
            f"{len(index)} of {len(lefts)}."
        )
        raise InputError(msg)
    calibration = calibrate_stereo(
        board, L[consistent], R[consistent], size, fix_k3=not args.k3, refine=not args.no_refine,
        max_pair_rms=args.max_pair_rms, min_pairs=args.min_pairs, alpha=args.alpha,
    )  # fmt: skip
    parameters = {
        "left": args.left, "right": args.right, "bag": None if args.bag is None else str(args.bag),
        "config": None if args.config is None else str(args.config),
        "max_pairs": args.max_pairs if args.bag is not None else None, "board": args.board,
        "square_m": args.square, "min_pairs": args.min_pairs, "detector": args.detector,
        "k3": args.k3, "refine": not args.no_refine, "max_pair_rms_px": args.max_pair_rms,
        "alpha": args.alpha,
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
        overall=(report["rms_left_px"], report["rms_right_px"]), threshold=args.max_pair_rms,
    )  # fmt: skip
    coverage_png = coverage_figure(corners_left, corners_right, size)
    first = index[int(calibration.pairs[0])]
    preview = rectified_preview(calibration.rig, *loaders[first]())
    ok, png = cv2.imencode(".png", preview)
    if not ok:  # pragma: no cover - encoding a uint8 BGR image does not fail
        msg = "Cannot encode the rectified preview as PNG."
        raise InputError(msg)
    rig = calibration.rig
    written = _write_outputs(
        args.output,
        {
            "left.yaml": lambda p: write_camera_info(p, rig.left),
            "right.yaml": lambda p: write_camera_info(p, rig.right),
            "report.json": _json_writer(report),
            "rectified_preview.png": _bytes_writer(png.tobytes()),
            "reprojection_errors.png": _bytes_writer(errors_png),
            "coverage.png": _bytes_writer(coverage_png),
        },
    )
    before, final = calibration.before_refinement, calibration.final
    console.result(
        f"edgeparts calibrate stereo: {report['pairs_used']} of {len(lefts)} pairs; RMS left "
        f"{final.rms_left:.4f} px, right {final.rms_right:.4f} px, stereo "
        f"{final.rms_stereo:.4f} px; "
        f"baseline {1e3 * rig.baseline:.3f} mm; corners reach "
        f"{100 * report['coverage']['left']:.0f}% / {100 * report['coverage']['right']:.0f}% "
        "of the left / right image cells"
    )
    refinement = None
    if calibration.refinement is not None:
        kept = "kept" if calibration.refinement_kept else "not kept (worse)"
        after = calibration.stages["pycolmap"].rms_stereo
        refinement = {
            "kept": bool(calibration.refinement_kept),
            "rms_stereo_px_before": before.rms_stereo,
            "rms_stereo_px_after": after,
        }
        console.result(
            f"pycolmap refinement {kept}: stereo RMS {before.rms_stereo:.4f} -> {after:.4f} px"
        )
    for path in written:
        console.result(f"wrote {path}")
    console.summary(
        {
            "action": "stereo",
            "pairs_used": report["pairs_used"],
            "pairs_total": len(lefts),
            "rms_left_px": final.rms_left,
            "rms_right_px": final.rms_right,
            "rms_stereo_px": final.rms_stereo,
            "baseline_m": rig.baseline,
            "coverage": {"left": report["coverage"]["left"], "right": report["coverage"]["right"]},
            "refinement": refinement,
            "files": written,
        }
    )
    return 0


def _run_hand_eye(args: argparse.Namespace, console: Console) -> int:
    from edgeparts.calibration import board_poses, calibrate_hand_eye, detect_corners
    from edgeparts.calibration.handeye import hand_eye_report, read_robot_poses

    board = _board(args)
    warnings = []
    if board.symmetric:
        warnings.append(
            f"a {args.board} board looks the same turned by 180 degrees (cols + rows is even): "
            "its frame may flip between views; prefer a board with cols + rows odd"
        )
        console.warn(f"edgeparts calibrate hand-eye: warning: {warnings[-1]}")
    camera = read_camera_info(args.camera_info)
    poses = read_robot_poses(args.poses)
    images = _glob(args.images, "--images")
    rejected: list[dict[str, str]] = []
    views: list[tuple[int, str, np.ndarray]] = []
    with _progress(console, len(images), "hand-eye images") as step:
        for path in images:
            row = poses.index(path)
            if row is None:
                rejected.append({"image": path, "reason": f"no robot pose for it in {args.poses}"})
                step()
                continue
            image = camera.check_image(_read_image(path), name=f"image {path}")
            corners = detect_corners(image, board, detector=args.detector)
            if corners is None:
                rejected.append({"image": path, "reason": "board not found"})
            else:
                views.append((row, path, corners))
            step()
    if len(views) < args.min_poses:
        msg = (
            f"Expected the board in at least --min-poses {args.min_poses} images with a robot "
            f"pose, found {len(views)} of {len(images)}."
        )
        raise InputError(msg)
    views.sort(key=lambda v: v[0])  # the robot's order (rows of --poses)
    board2cam, pnp_rms = board_poses(np.stack([v[2] for v in views]), board, camera)
    gripper2base = poses.gripper2base[[v[0] for v in views]]
    result = calibrate_hand_eye(gripper2base, board2cam, setup=args.setup, method=args.method)
    parameters = {
        "poses": str(args.poses), "images": args.images, "camera_info": str(args.camera_info),
        "board": args.board, "square_m": args.square, "setup": args.setup,
        "method": args.method, "detector": args.detector, "min_poses": args.min_poses,
    }  # fmt: skip
    report = hand_eye_report(
        result, [v[1] for v in views], pnp_rms=list(pnp_rms), rejected=rejected, board=board,
        parameters=parameters,
    )  # fmt: skip
    report["warnings"] = warnings
    written = _write_outputs(args.output, {"hand_eye.json": _json_writer(report)})
    res = report["residuals"]
    t = result.transform[:3, 3]
    console.result(
        f"edgeparts calibrate hand-eye: {len(views)} of {len(images)} images, {args.setup}, "
        f"{args.method}; {result.transform_name} translation [{t[0]:.4f}, {t[1]:.4f}, "
        f"{t[2]:.4f}] m; AX=XB RMS {res['ax_xb']['rotation_deg']['rms']:.3f} deg, "
        f"{res['ax_xb']['translation_mm']['rms']:.3f} mm"
    )
    for out in written:
        console.result(f"wrote {out}")
    console.summary(
        {
            "action": "hand-eye",
            "images_used": len(views),
            "images_total": len(images),
            "setup": args.setup,
            "method": args.method,
            "transform": report["transform"],
            "ax_xb_rms": {
                "rotation_deg": res["ax_xb"]["rotation_deg"]["rms"],
                "translation_mm": res["ax_xb"]["translation_mm"]["rms"],
            },
            "warnings": warnings,
            "files": written,
        }
    )
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the chosen calibration and write its outputs."""
    check(args)
    console = Console(args)
    if args.action == "stereo":
        return _run_stereo(args, console)
    return _run_hand_eye(args, console)
