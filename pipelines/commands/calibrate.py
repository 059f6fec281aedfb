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
import glob
import os
from pathlib import Path
from typing import Any

from edgeparts.errors import InputError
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


def _board(args: argparse.Namespace):
    from edgeparts.calibration import Checkerboard
    from edgeparts.calibration.boards import check_square

    square = check_square(args.square, "--square")  # > 0.5 m: names the unit slip
    return Checkerboard.parse(args.board, square)


def check(args: argparse.Namespace) -> None:
    """Validate every argument, input and the output folder before any work."""
    from edgeparts.calibration.workflow import HAND_EYE_FILES, STEREO_FILES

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
        lefts, rights = _glob(args.left, "--left"), _glob(args.right, "--right")
        if len(lefts) != len(rights):
            msg = (
                f"Expected as many --right as --left images (pairs are formed by sorted file "
                f"name), got {len(lefts)} left and {len(rights)} right."
            )
            raise InputError(msg)
    check_output_folder(args.output, force=args.force, outputs=STEREO_FILES)


def _run_stereo(args: argparse.Namespace, console: Console) -> int:
    from edgeparts.calibration import calibrate_stereo_bag, calibrate_stereo_folder

    board = _board(args)
    options: dict[str, Any] = {
        "detector": args.detector, "min_pairs": args.min_pairs, "k3": args.k3,
        "refine": not args.no_refine, "max_pair_rms": args.max_pair_rms, "alpha": args.alpha,
        "force": args.force, "progress": console.progress_factory("image"),
    }  # fmt: skip
    if args.bag is not None:
        result = calibrate_stereo_bag(
            args.bag, board, args.output, config=args.config, max_pairs=args.max_pairs, **options
        )
    else:
        result = calibrate_stereo_folder(args.left, args.right, board, args.output, **options)
    calibration, report, rig = result.calibration, result.report, result.rig
    before, final = calibration.before_refinement, calibration.final
    console.result(
        f"edgeparts calibrate stereo: {report['pairs_used']} of {result.pairs_total} pairs; RMS "
        f"left {final.rms_left:.4f} px, right {final.rms_right:.4f} px, stereo "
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
    for path in result.files:
        console.result(f"wrote {path}")
    console.summary(
        {
            "action": "stereo",
            "pairs_used": report["pairs_used"],
            "pairs_total": result.pairs_total,
            "rms_left_px": final.rms_left,
            "rms_right_px": final.rms_right,
            "rms_stereo_px": final.rms_stereo,
            "baseline_m": rig.baseline,
            "coverage": {"left": report["coverage"]["left"], "right": report["coverage"]["right"]},
            "refinement": refinement,
            "files": list(result.files),
        }
    )
    return 0


def _run_hand_eye(args: argparse.Namespace, console: Console) -> int:
    from edgeparts.calibration import calibrate_hand_eye_folder
    from edgeparts.calibration.workflow import symmetric_board_warning

    board = _board(args)
    warning = symmetric_board_warning(board)
    if warning is not None:
        console.warn(f"edgeparts calibrate hand-eye: warning: {warning}")
    result = calibrate_hand_eye_folder(
        args.poses, args.images, args.camera_info, board, args.output, setup=args.setup,
        method=args.method, detector=args.detector, min_poses=args.min_poses, force=args.force,
        progress=console.progress_factory("image"),
    )  # fmt: skip
    report = result.report
    res = report["residuals"]
    t = result.calibration.transform[:3, 3]
    console.result(
        f"edgeparts calibrate hand-eye: {result.images_used} of {result.images_total} images, "
        f"{args.setup}, {args.method}; {result.calibration.transform_name} translation "
        f"[{t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}] m; AX=XB RMS "
        f"{res['ax_xb']['rotation_deg']['rms']:.3f} deg, "
        f"{res['ax_xb']['translation_mm']['rms']:.3f} mm"
    )
    for out in result.files:
        console.result(f"wrote {out}")
    console.summary(
        {
            "action": "hand-eye",
            "images_used": result.images_used,
            "images_total": result.images_total,
            "setup": args.setup,
            "method": args.method,
            "transform": report["transform"],
            "ax_xb_rms": {
                "rotation_deg": res["ax_xb"]["rotation_deg"]["rms"],
                "translation_mm": res["ax_xb"]["translation_mm"]["rms"],
            },
            "warnings": report["warnings"],
            "files": list(result.files),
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
