"""edgeparts.calibration.stereo, refine and the stereo workflows, and ``edgeparts calibrate
stereo``, on rendered checkerboards with known intrinsics and baseline (640 x 480, fx 600,
baseline 90 mm)."""

from __future__ import annotations

import argparse
import json

import cv2
import numpy as np
import pytest
from repo_paths import TEST_DATA

from edgeparts.bags import RecordingWriter
from edgeparts.calibration import (
    Checkerboard,
    calibrate_stereo,
    detect_corners,
    detect_pair,
    match_pair_orders,
    random_board_poses,
    refine_stereo_rig,
    render_board,
)
from edgeparts.calibration.plots import corner_coverage, coverage_figure, reprojection_figure
from edgeparts.calibration.stereo import rectified_preview, reprojection_errors
from edgeparts.calibration.workflow import (
    STEREO_FILES,
    calibrate_stereo_bag,
    calibrate_stereo_folder,
)
from edgeparts.camera import CameraInfo, StereoRig, read_camera_info
from edgeparts.errors import InputError
from edgeparts.pipelines.commands import calibrate as command

KL = np.array([[600.0, 0.0, 322.0], [0.0, 601.0, 238.0], [0.0, 0.0, 1.0]])
DL = np.array([-0.1, 0.05, 0.001, -0.0005, 0.0])
KR = np.array([[598.0, 0.0, 318.0], [0.0, 599.0, 242.0], [0.0, 0.0, 1.0]])
DR = np.array([-0.09, 0.04, -0.0008, 0.0004, 0.0])
LEFT, RIGHT = CameraInfo(640, 480, KL, DL), CameraInfo(640, 480, KR, DR)
LEFT2RIGHT = np.eye(4)
LEFT2RIGHT[:3, :3] = cv2.Rodrigues(np.array([0.002, -0.01, 0.003]))[0]
LEFT2RIGHT[:3, 3] = [-0.09, 0.0005, 0.001]
BASELINE = float(np.linalg.norm(LEFT2RIGHT[:3, 3]))
BOARD = Checkerboard(9, 6, 0.03)
N_PAIRS = 12


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    rng = np.random.default_rng(0)
    poses = random_board_poses(N_PAIRS, rng, BOARD, [LEFT, RIGHT], [np.eye(4), LEFT2RIGHT])
    left = render_board(LEFT, BOARD, poses)
    right = render_board(RIGHT, BOARD, LEFT2RIGHT @ poses)
    folder = tmp_path_factory.mktemp("pairs")
    for k in range(N_PAIRS):
        cv2.imwrite(str(folder / f"left_{k:02d}.png"), left[k])
        cv2.imwrite(str(folder / f"right_{k:02d}.png"), right[k])
    L = np.stack([detect_corners(im, BOARD) for im in left])
    R = np.stack([detect_corners(im, BOARD) for im in right])
    return {"poses": poses, "left": left, "right": right, "folder": folder, "L": L, "R": R}


@pytest.fixture(scope="module")
def calibration(dataset):
    return calibrate_stereo(BOARD, dataset["L"], dataset["R"], (640, 480))


def test_recovers_intrinsics_and_baseline(calibration):
    final = calibration.final
    for K_est, K_true in ((final.left_K, KL), (final.right_K, KR)):
        assert abs(K_est[0, 0] / K_true[0, 0] - 1) < 1e-3
        assert abs(K_est[1, 1] / K_true[1, 1] - 1) < 1e-3
        assert abs(K_est[0, 2] - K_true[0, 2]) < 0.5
        assert abs(K_est[1, 2] - K_true[1, 2]) < 0.5
    np.testing.assert_allclose(final.left_D[:2], DL[:2], atol=5e-3)
    assert abs(calibration.baseline - BASELINE) < 5e-5  # 0.05 mm
    assert abs(final.baseline - BASELINE) < 5e-5
    R_err = cv2.Rodrigues(final.left2right[:3, :3] @ LEFT2RIGHT[:3, :3].T)[0]
    assert np.linalg.norm(R_err) < 5e-4  # radians; about y it trades off with the right cx
    assert calibration.rms_stereo < 0.15
    assert calibration.rms_left < 0.15
    assert calibration.rms_right < 0.15
    assert len(calibration.pairs) == N_PAIRS
    assert calibration.rejected == []


def test_refinement_is_never_worse(calibration):
    assert set(calibration.stages) == {"opencv_fixed", "opencv_joint", "pycolmap"}
    before = calibration.before_refinement
    after = calibration.stages["pycolmap"]
    assert calibration.refinement is not None
    assert calibration.refinement.converged
    assert calibration.final.rms_stereo <= before.rms_stereo
    assert calibration.refinement_kept == (after.rms_stereo <= before.rms_stereo)
    assert before.rms_stereo <= calibration.stages["opencv_fixed"].rms_stereo


def test_pycolmap_refinement_recovers_from_a_perturbed_start(dataset):
    # Start far from the optimum: intrinsics off by 1 %, baseline by 2 mm, poses moved.
    L, R = dataset["L"], dataset["R"]
    start_l2r = LEFT2RIGHT.copy()
    start_l2r[0, 3] -= 0.002
    poses = dataset["poses"].copy()
    poses[:, :3, 3] += 0.003
    D0 = np.zeros(5)
    args = (BOARD, L, R, KL * [[1.01], [1.01], [1]], D0, KR * [[0.99], [0.99], [1]], D0)
    start = reprojection_errors(*args, start_l2r, poses)
    result = refine_stereo_rig(*args, start_l2r, poses, (640, 480))
    el, er = reprojection_errors(
        BOARD, L, R, result.left_K, result.left_D, result.right_K, result.right_D,
        result.left2right, result.board2left,
    )  # fmt: skip
    assert np.sqrt((np.concatenate([el, er]) ** 2).mean()) < 0.05
    assert np.sqrt((np.concatenate(start) ** 2).mean()) > 5.0
    assert result.converged
    assert result.final_cost < result.initial_cost
    assert abs(np.linalg.norm(result.left2right[:3, 3]) - BASELINE) < 5e-5
    np.testing.assert_allclose(result.left_D[:2], DL[:2], atol=5e-3)


def test_refinement_with_k3_holds_the_distortion(dataset):
    D = DL.copy()
    D[4] = 0.01
    result = refine_stereo_rig(
        BOARD, dataset["L"], dataset["R"], KL, D, KR, DR, LEFT2RIGHT, dataset["poses"],
        (640, 480), fix_k3=False,
    )  # fmt: skip
    np.testing.assert_array_equal(result.left_D, D)
    assert not result.distortion_refined
    with pytest.raises(InputError, match="k3 = 0"):
        refine_stereo_rig(
            BOARD, dataset["L"], dataset["R"], KL, D, KR, DR, LEFT2RIGHT, dataset["poses"],
            (640, 480),
        )  # fmt: skip


def test_reversed_right_order_is_fixed_by_the_epipolar_check(dataset):
    L, R = dataset["L"], dataset["R"].copy()
    R[3] = R[3][::-1]
    R[7] = R[7][::-1]
    fixed, flipped, errors = match_pair_orders(L, R)
    np.testing.assert_array_equal(np.flatnonzero(flipped), [3, 7])
    np.testing.assert_allclose(fixed, dataset["R"])
    assert errors.max() < 0.1
    calibration = calibrate_stereo(BOARD, L, fixed, (640, 480))
    assert abs(calibration.baseline - BASELINE) < 5e-5


def test_the_rectified_rig_puts_matching_corners_on_one_row(calibration, dataset):
    rig = calibration.rig
    pair = rig.rectify(dataset["left"][0], dataset["right"][0])
    left, right = detect_pair(pair.left, pair.right, BOARD)
    assert left is not None
    assert right is not None
    assert np.abs(left[:, 1] - right[:, 1]).max() < 0.05
    assert (left[:, 0] > right[:, 0]).all()  # positive disparity
    preview = rectified_preview(rig, dataset["left"][0], dataset["right"][0])
    assert preview.shape == (480, 1280, 3)
    assert preview.dtype == np.uint8


def test_swapped_cameras_and_too_few_pairs_are_errors(dataset):
    with pytest.raises(InputError, match="swap the left and right"):
        calibrate_stereo(BOARD, dataset["R"], dataset["L"], (640, 480))
    with pytest.raises(InputError, match="at least 3 pairs"):
        calibrate_stereo(BOARD, dataset["L"][:2], dataset["R"][:2], (640, 480))
    with pytest.raises(InputError, match="shape"):
        calibrate_stereo(BOARD, dataset["L"], dataset["R"][:, :10], (640, 480))


def test_outlier_pairs_are_dropped(dataset):
    R = dataset["R"].copy()
    R[5] += np.random.default_rng(1).normal(0, 3.0, R[5].shape)
    calibration = calibrate_stereo(BOARD, dataset["L"], R, (640, 480), max_pair_rms=1.0)
    assert [k for k, _ in calibration.rejected] == [5]
    assert "reprojection RMS" in calibration.rejected[0][1]
    assert 5 not in calibration.pairs
    assert abs(calibration.baseline - BASELINE) < 5e-5


# ----------------------------------------------------------------------------- the workflow


def test_folder_workflow_recovers_the_rig_and_writes_every_file(dataset, tmp_path):
    folder, out = dataset["folder"], tmp_path / "calib"
    result = calibrate_stereo_folder(
        str(folder / "left*.png"), str(folder / "right*.png"), BOARD, out, refine=False
    )
    assert result.files == tuple(out / name for name in STEREO_FILES)
    assert sorted(p.name for p in out.iterdir()) == sorted(STEREO_FILES)
    assert result.report == json.loads((out / "report.json").read_text())
    assert result.pairs_total == result.report["pairs_used"] == N_PAIRS
    assert result.calibration.pairs.shape == (N_PAIRS,)
    assert abs(result.rig.baseline - BASELINE) < 5e-5
    np.testing.assert_allclose(result.rig.left.K, KL, rtol=1e-3, atol=0.5)
    np.testing.assert_allclose(read_camera_info(out / "left.yaml").K, result.rig.left.K)
    assert result.report["parameters"]["left"] == str(folder / "left*.png")
    assert result.report["parameters"]["refine"] is False
    # The same pairs given as files: the same calibration; an existing output needs force.
    lefts = sorted(folder.glob("left*.png"))
    rights = sorted(folder.glob("right*.png"))
    with pytest.raises(InputError, match=r"Refusing to overwrite the outputs in .*force=True"):
        calibrate_stereo_folder(lefts, rights, BOARD, out, refine=False)
    again = calibrate_stereo_folder(lefts, rights, BOARD, out, refine=False, force=True)
    assert again.report["parameters"]["left"] == [str(p) for p in lefts]
    assert again.report["rms_stereo_px"] == result.report["rms_stereo_px"]
    assert again.report["baseline_m"] == result.report["baseline_m"]


def test_folder_workflow_ticks_progress_once_per_pair(dataset, tmp_path):
    ticks = []

    def progress(description, total):
        ticks.append((description, total))
        return lambda: ticks.append("tick")

    folder = dataset["folder"]
    lefts, rights = sorted(folder.glob("left*.png"))[:4], sorted(folder.glob("right*.png"))[:4]
    calibrate_stereo_folder(
        lefts, rights, BOARD, tmp_path / "c", min_pairs=3, refine=False, progress=progress
    )
    assert ticks == [("stereo pairs", 4), *["tick"] * 4]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"right": 2}, r"as many right as left images .* got 3 left and 2 right"),
        ({"min_pairs": 2}, r"min_pairs to be an int >= 3, got 2"),
        ({"min_pairs": 4}, r"9x6 board in both images of at least 4 pairs \(min_pairs\), "
                           r"found it in 3 of 3"),
        ({"alpha": -0.5}, r"alpha to be -1 .* or in 0..1, got -0.5"),
        ({"max_pair_rms": 0.0}, r"max_pair_rms to be a finite number > 0"),
        ({"left": "nothing*.png"}, r"No image files match left '.*nothing\*.png'"),
        ({"left": []}, r"Expected left to name at least one image file"),
    ],
)  # fmt: skip
def test_folder_workflow_errors_name_the_input_in_one_line_and_write_nothing(
    dataset, tmp_path, change, match
):
    folder = dataset["folder"]
    options = {"min_pairs": 3, "refine": False}
    options |= {k: v for k, v in change.items() if k in ("min_pairs", "alpha", "max_pair_rms")}
    left = change.get("left", sorted(folder.glob("left*.png"))[:3])
    if isinstance(left, str):
        left = str(folder / left)
    right = sorted(folder.glob("right*.png"))[: change.get("right", 3)]
    out = tmp_path / "never"
    with pytest.raises(InputError, match=match) as info:
        calibrate_stereo_folder(left, right, BOARD, out, **options)
    assert "\n" not in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nor a temporary folder


def test_folder_workflow_refuses_a_file_as_output_and_a_missing_parent(dataset, tmp_path):
    folder = dataset["folder"]
    (tmp_path / "file").write_text("x")
    for out, match in (
        (tmp_path / "file", r"Output .*file is a file; give a folder"),
        (tmp_path / "no" / "out", r"folder .*no does not exist"),
    ):
        with pytest.raises(InputError, match=match):
            calibrate_stereo_folder(str(folder / "left*"), str(folder / "right*"), BOARD, out)


def test_bag_workflow_errors_name_the_recording(dataset, tmp_path):
    with pytest.raises(InputError, match=r"Recording .*missing.bag: no such file"):
        calibrate_stereo_bag(tmp_path / "missing.bag", BOARD, tmp_path / "out")
    lonely = tmp_path / "lonely.bag"
    with RecordingWriter(lonely) as writer:
        writer.write_image(1, "left", dataset["left"][0], "stereo_left")
        writer.write_image(9_000_000_000, "right", dataset["right"][0], "stereo_left")
    with pytest.raises(InputError, match=r"stereo pairs in .*lonely.bag, found none \(1 left"):
        calibrate_stereo_bag(lonely, BOARD, tmp_path / "out")
    with pytest.raises(InputError, match=r"max_pairs to be an int >= 3, got 2"):
        calibrate_stereo_bag(lonely, BOARD, tmp_path / "out", max_pairs=2)
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- the command


def parse(argv):
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return parser.parse_args(argv)


def stereo_argv(folder, out, *extra, left="left*.png", right="right*.png"):
    return [
        "stereo", "--left", str(folder / left), "--right", str(folder / right),
        "--board", "9x6", "--square", "0.03", "-o", str(out), *extra,
    ]  # fmt: skip


def test_command_writes_camera_info_report_and_preview(dataset, tmp_path, capsys):
    out = tmp_path / "calib"
    assert command.run(parse(stereo_argv(dataset["folder"], out))) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "coverage.png", "left.yaml", "rectified_preview.png", "report.json",
        "reprojection_errors.png", "right.yaml",
    ]  # fmt: skip
    report = json.loads((out / "report.json").read_text())
    left, right = read_camera_info(out / "left.yaml"), read_camera_info(out / "right.yaml")
    rig = StereoRig(left, right)
    assert rig.baseline == pytest.approx(report["baseline_m"], abs=1e-12)
    assert abs(report["baseline_m"] - BASELINE) < 5e-5
    assert right.P[0, 3] == pytest.approx(-right.P[0, 0] * report["baseline_m"])
    assert left.name == "left"
    assert right.name == "right"
    np.testing.assert_allclose(left.K, KL, rtol=1e-3, atol=0.5)
    for key in ("rms_left_px", "rms_right_px", "rms_stereo_px"):
        assert 0 < report[key] < 0.15
    assert report["pairs_used"] == N_PAIRS
    assert report["pairs_rejected"] == []
    assert len(report["per_image"]) == N_PAIRS
    assert set(report["per_image"][0]) == {"left", "right", "rms_left_px", "rms_right_px"}
    assert report["per_image"][0]["left"].endswith("left_00.png")
    refinement = report["refinement"]
    assert refinement["after"]["rms_stereo_px"] <= refinement["before"]["rms_stereo_px"] + 1e-12
    assert report["board"] == {"cols": 9, "rows": 6, "square_m": 0.03, "inner_corners": "9x6"}
    assert report["parameters"]["min_pairs"] == 10
    assert cv2.imread(str(out / "rectified_preview.png")).shape == (480, 1280, 3)
    for plot in ("coverage.png", "reprojection_errors.png"):
        assert cv2.imread(str(out / plot)).shape[2] == 3
    coverage = report["coverage"]
    assert coverage["cells"] == [8, 6]
    assert coverage["left"] == pytest.approx(corner_coverage(dataset["L"], (640, 480)))
    assert 0.3 < coverage["left"] <= 1.0
    assert "baseline" in capsys.readouterr().out


def write_calibration_bag(path, dataset, image_format="raw", extra_left=0):
    """The rendered pairs on the contract's stereo topics, 100 ms apart."""
    with RecordingWriter(path, image_format=image_format) as writer:
        for k in range(N_PAIRS):
            stamp = 1_000_000_000 + 100_000_000 * k
            writer.write_image(stamp, "left", dataset["left"][k], "stereo_left")
            writer.write_image(stamp + 1000, "right", dataset["right"][k], "stereo_left")
        for k in range(extra_left):  # left frames without a right partner
            writer.write_image(5_000_000_000 + k, "left", dataset["left"][0], "stereo_left")
    return path


@pytest.mark.parametrize(("name", "image_format"), [("calib.bag", "raw"), ("calib.mcap", "png")])
def test_command_from_a_bag_matches_the_same_images_from_files(
    dataset, tmp_path, name, image_format
):
    files = tmp_path / "files"
    assert command.run(parse(stereo_argv(dataset["folder"], files))) == 0
    bag = write_calibration_bag(tmp_path / name, dataset, image_format)
    out = tmp_path / "from_bag"
    argv = ["stereo", "--bag", str(bag), "--board", "9x6", "--square", "0.03", "-o", str(out)]
    assert command.run(parse(argv)) == 0
    want = json.loads((files / "report.json").read_text())
    got = json.loads((out / "report.json").read_text())
    assert got["pairs_used"] == want["pairs_used"] == N_PAIRS
    # Lossless images in, the same corners and the same calibration out.
    assert got["baseline_m"] == pytest.approx(want["baseline_m"], rel=1e-9)
    assert got["rms_stereo_px"] == pytest.approx(want["rms_stereo_px"], rel=1e-9)
    assert got["per_image"][3]["left"] == f"{bag}@{1_000_000_000 + 300_000_000}:left"
    assert got["parameters"]["bag"] == str(bag)
    np.testing.assert_allclose(read_camera_info(out / "left.yaml").K, KL, rtol=1e-3, atol=0.5)


def test_command_from_a_bag_spreads_max_pairs_over_the_recording(dataset, tmp_path):
    bag = write_calibration_bag(tmp_path / "calib.bag", dataset, extra_left=2)
    out = tmp_path / "out"
    argv = [
        "stereo", "--bag", str(bag), "--board", "9x6", "--square", "0.03", "-o", str(out),
        "--max-pairs", "4", "--min-pairs", "3",
    ]  # fmt: skip
    assert command.run(parse(argv)) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["pairs_total"] == 4
    # Pairs 0, 4, 7 and 11 of 12 (evenly spread, rounded); unpaired frames are not pairs.
    stamps = sorted(int(p["left"].split("@")[1].split(":")[0]) for p in report["per_image"])
    assert stamps == [1_000_000_000 + 100_000_000 * k for k in (0, 4, 7, 11)]


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (("--left", "x*.png"), r"either --bag or --left/--right images, got both"),
        (("--max-pairs", "2"), r"--max-pairs >= 3"),
    ],
)
def test_command_bag_argument_errors(dataset, tmp_path, extra, match):
    bag = write_calibration_bag(tmp_path / "calib.bag", dataset)
    out = tmp_path / "never"
    argv = ["stereo", "--bag", str(bag), "--board", "9x6", "--square", "0.03", "-o", str(out)]
    with pytest.raises(InputError, match=match) as info:
        command.run(parse([*argv, *extra]))
    assert "\n" not in str(info.value)
    assert not out.exists()


def test_command_without_images_or_bag_and_bag_without_pairs_are_errors(dataset, tmp_path):
    out = tmp_path / "never"
    argv = ["stereo", "--board", "9x6", "--square", "0.03", "-o", str(out)]
    with pytest.raises(InputError, match=r"--left and --right image globs, or --bag"):
        command.run(parse(argv))
    with pytest.raises(InputError, match=r"--config only with --bag"):
        command.run(parse([*stereo_argv(dataset["folder"], out), "--config", "x.toml"]))
    lonely = tmp_path / "lonely.bag"
    with RecordingWriter(lonely) as writer:
        writer.write_image(1, "left", dataset["left"][0], "stereo_left")
        writer.write_image(9_000_000_000, "right", dataset["right"][0], "stereo_left")
    match = r"stereo pairs in .*lonely.bag, found none \(1 left and 1 right"
    with pytest.raises(InputError, match=match):
        command.run(parse([*argv, "--bag", str(lonely)]))
    assert not out.exists()


def test_corner_coverage_counts_the_cells_corners_reach():
    # One corner at the centre of each of the 8 x 6 cells of a 640 x 480 image: all covered.
    xs, ys = np.meshgrid(40 + 80 * np.arange(8), 40 + 80 * np.arange(6))
    grid = np.stack([xs.ravel(), ys.ravel()], axis=-1)[None].astype(float)
    assert corner_coverage(grid, (640, 480)) == 1.0
    left_half = grid[:, grid[0, :, 0] < 320]
    assert corner_coverage(left_half, (640, 480)) == 0.5
    # Invariant to how corners are split into views and to corners outside the image.
    views = left_half.reshape(4, -1, 2)
    outside = np.concatenate([views, np.full((4, 1, 2), -5.0)], axis=1)
    assert corner_coverage(outside, (640, 480)) == 0.5
    assert corner_coverage(grid, (640, 480), cells=(1, 1)) == 1.0
    # The image's right and bottom edges belong to the last cells.
    assert corner_coverage(np.array([[[639.9, 479.9]]]), (640, 480), cells=(2, 2)) == 0.25


@pytest.mark.parametrize(
    ("corners", "size", "match"),
    [
        (np.zeros((3, 2)), (640, 480), r"shape \(n_views, n_corners, 2\)"),
        (np.zeros((0, 5, 2)), (640, 480), r"n_views >= 1"),
        (np.full((1, 2, 2), np.nan), (640, 480), r"finite corners"),
        (np.zeros((1, 2, 2)), (0, 480), r"image_size"),
    ],
)
def test_corner_coverage_errors(corners, size, match):
    with pytest.raises(InputError, match=match):
        corner_coverage(corners, size)


def test_figures_are_pngs_and_check_their_inputs(dataset):
    png = reprojection_figure(
        [0.1, 0.2, 0.15], [0.12, 0.18, 0.2], overall=(0.15, 0.17), threshold=1
    )
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert image.ndim == 3
    assert image.shape[1] >= 600
    png = coverage_figure(dataset["L"], dataset["R"], (640, 480))
    assert cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).shape == (420, 1000, 3)
    with pytest.raises(InputError, match=r"as many right as left"):
        reprojection_figure([0.1, 0.2], [0.1])
    with pytest.raises(InputError, match=r"2 labels"):
        reprojection_figure([0.1, 0.2], [0.1, 0.2], labels=["a"])
    with pytest.raises(InputError, match=r"finite corners_right"):
        coverage_figure(dataset["L"], np.full_like(dataset["R"], np.nan), (640, 480))


def test_command_records_rejected_pairs(dataset, tmp_path):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for k in range(N_PAIRS):
        for side in ("left", "right"):
            image = dataset[side][k]
            if k == 4 and side == "right":
                image = np.full_like(image, 120)  # no board
            cv2.imwrite(str(folder / f"{side}_{k:02d}.png"), image)
    out = tmp_path / "out"
    # classic only: sb's exhaustive search on the blank image would take seconds.
    assert command.run(parse(stereo_argv(folder, out, "--detector", "classic"))) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["pairs_used"] == N_PAIRS - 1
    assert report["pairs_total"] == N_PAIRS
    (rejected,) = report["pairs_rejected"]
    assert rejected["right"].endswith("right_04.png")
    assert rejected["reason"] == "board not found in the right image"


@pytest.fixture
def bad_inputs(dataset, tmp_path):
    folder = tmp_path / "bad"
    folder.mkdir()
    for k in range(3):
        cv2.imwrite(str(folder / f"left_{k}.png"), dataset["left"][k])
        cv2.imwrite(str(folder / f"right_{k}.png"), dataset["right"][k])
    (folder / "broken_left.png").write_bytes(b"not a png")
    cv2.imwrite(str(folder / "small_left.png"), dataset["left"][0])
    cv2.imwrite(str(folder / "small_right.png"), cv2.resize(dataset["right"][0], (320, 240)))
    return folder


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ({"extra": ("--min-pairs", "4")}, r"at least 4 pairs \(min_pairs\), found it in 3 of 3"),
        (
            {"board": "8x5", "extra": ("--min-pairs", "3", "--detector", "classic")},
            r"8x5 board in both images .* found it in 0 of 3",
        ),
        ({"square": "0"}, r"--square to be a finite number > 0"),
        ({"square": "-0.03"}, r"--square to be a finite number > 0"),
        ({"board": "9by6"}, r"COLSxROWS"),
        ({"left": "nothing*.png"}, r"No image files match --left"),
        ({"right": "right_[01].png"}, r"as many --right as --left images .* 3 left and 2 right"),
        ({"left": "broken_left.png", "right": "right_0.png"}, r"broken_left\.png: cannot be read"),
        ({"left": "small_left.png", "right": "small_right.png"}, r"one size, got 640x480"),
        ({"extra": ("--min-pairs", "2")}, r"--min-pairs >= 3"),
    ],
)
def test_command_bad_inputs_are_one_line_errors_and_write_nothing(
    bad_inputs, tmp_path, case, match
):
    out = tmp_path / "never"
    argv = stereo_argv(
        bad_inputs, out, *case.get("extra", ("--min-pairs", "3")),
        left=case.get("left", "left_*.png"), right=case.get("right", "right_*.png"),
    )  # fmt: skip
    argv[argv.index("--board") + 1] = case.get("board", "9x6")
    argv[argv.index("--square") + 1] = case.get("square", "0.03")
    with pytest.raises(InputError, match=match) as info:
        command.run(parse(argv))
    assert "\n" not in str(info.value)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad"]  # no temporary folder left


def test_command_three_good_pairs_with_min_pairs_3_succeed(bad_inputs, tmp_path):
    out = tmp_path / "ok"
    argv = stereo_argv(bad_inputs, out, "--min-pairs", "3", left="left_*.png", right="right_*.png")
    assert command.run(parse(argv)) == 0
    assert (out / "report.json").is_file()
    # A second run into the existing folder replaces the files, with --force only.
    with pytest.raises(InputError, match="Refusing to overwrite the outputs"):
        command.run(parse([*argv, "--no-refine"]))
    assert command.run(parse([*argv, "--no-refine", "--force"])) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["refinement"]["ran"] is False
    assert report["final_stage"].startswith("opencv")


def test_main_reports_errors_in_one_line(bad_inputs, tmp_path, capsys, monkeypatch):
    from edgeparts.pipelines import cli

    assert "calibrate" in cli.COMMANDS  # registered in pipelines/cli.py
    argv = ["calibrate", *stereo_argv(bad_inputs, tmp_path / "x")]
    argv[argv.index("--square") + 1] = "0"
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "edgeparts calibrate: error: Expected --square" in err
    assert not (tmp_path / "x").exists()


# ----------------------------------------------------------------------------- real photographs


@pytest.fixture(scope="module")
def opencv_photographs(tmp_path_factory):
    """OpenCV's stereo_calib sample: 13 pairs of 640 x 480 mono photographs of a 9 x 6 board
    by a real stereo camera (tests/data/opencv_samples/stereo_calib, from Debian's opencv-doc;
    tests/data/README.md), calibrated by the command. The data does not give the square
    size: 25 mm is assumed, which scales the baseline and not the reprojection errors."""
    folder = TEST_DATA / "opencv_samples" / "stereo_calib"
    out = tmp_path_factory.mktemp("opencv_photographs") / "calib"
    argv = [
        "stereo", "--left", str(folder / "left*.jpg"), "--right", str(folder / "right*.jpg"),
        "--board", "9x6", "--square", "0.025", "-o", str(out),
    ]  # fmt: skip
    assert command.run(parse(argv)) == 0
    return folder, out, json.loads((out / "report.json").read_text())


def test_command_on_real_photographs_of_opencv_stereo_calib(opencv_photographs):
    folder, out, report = opencv_photographs
    # measured: 13 of 13 pairs, RMS left 0.179, right 0.175, stereo 0.177 px (pycolmap kept),
    # baseline 3.327 squares, corners in 71 % / 67 % of the cells. The RMS bound allows
    # another corner refiner: ours and OpenCV's sample's corners differ by 0.09 px (median),
    # which would add about that in quadrature.
    assert report["pairs_used"] == 13
    assert report["pairs_rejected"] == []
    for key in ("rms_left_px", "rms_right_px", "rms_stereo_px"):
        assert 0.05 < report[key] < 0.25
    assert report["baseline_m"] / 0.025 == pytest.approx(3.327, rel=0.01)
    assert report["coverage"]["left"] > 0.6
    assert report["coverage"]["right"] > 0.6
    # the written camera_info files rectify the pairs: every board corner lands on the row
    # of its match (measured: max 0.67 px, RMS 0.10 px over the 702 corners), disparity > 0
    rig = StereoRig(read_camera_info(out / "left.yaml"), read_camera_info(out / "right.yaml"))
    board = Checkerboard(9, 6, 0.025)
    pairs = [
        detect_pair(cv2.imread(str(lp)), cv2.imread(str(rp)), board)
        for lp, rp in zip(
            sorted(folder.glob("left*.jpg")), sorted(folder.glob("right*.jpg")), strict=True
        )
    ]
    L = np.stack([p[0] for p in pairs])
    R, _, _ = match_pair_orders(L, np.stack([p[1] for p in pairs]))
    left = np.stack([rig.left.rectify_pixels(c) for c in L])
    right = np.stack([rig.right.rectify_pixels(c) for c in R])
    dy = left[..., 1] - right[..., 1]
    assert np.abs(dy).max() < 1.0
    assert np.sqrt(np.mean(dy**2)) < 0.15
    assert (left[..., 0] > right[..., 0]).all()


def _opencv_stereo_calib_sample(folder):
    """OpenCV 4.6.0's samples/cpp/stereo_calib.cpp, step by step: its corner detection
    (retried at 2x) and cornerSubPix, initCameraMatrix2D, stereoCalibrate with its flags.
    Returns (RMS px as stereoCalibrate returns it, baseline in squares)."""
    subpix = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 0.01)
    points: tuple[list[np.ndarray], list[np.ndarray]] = ([], [])
    for side, found_points in zip(("left", "right"), points, strict=True):
        for path in sorted(folder.glob(f"{side}*.jpg")):
            image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            for scale in (1, 2):
                scaled = cv2.resize(
                    image, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR_EXACT
                )
                found, corners = cv2.findChessboardCorners(
                    scaled,
                    (9, 6),
                    flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE,
                )
                if found:
                    break
            assert found, path
            corners = (corners / scale).astype(np.float32)
            found_points.append(cv2.cornerSubPix(image, corners, (11, 11), (-1, -1), subpix))
    grid = np.zeros((54, 3), np.float32)
    grid[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2)  # in squares, the sample's -s=1
    objects = [grid] * len(points[0])
    K = [cv2.initCameraMatrix2D(objects, p, (640, 480), 0) for p in points]
    flags = (
        cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_USE_INTRINSIC_GUESS
        | cv2.CALIB_SAME_FOCAL_LENGTH | cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_FIX_K3
        | cv2.CALIB_FIX_K4 | cv2.CALIB_FIX_K5
    )  # fmt: skip
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-5)
    out = cv2.stereoCalibrate(
        objects, points[0], points[1], K[0], None, K[1], None, (640, 480),
        flags=flags, criteria=criteria,
    )  # fmt: skip
    return float(out[0]), float(np.linalg.norm(out[6]))


def test_real_photographs_against_opencv_stereo_calib_sample(opencv_photographs):
    folder, _, report = opencv_photographs
    # measured: the sample gets 0.605 px and 3.336 squares on the same 13 pairs; ours is
    # lower with its own corners and model (docs/calibration.md, "Real photographs")
    rms, baseline = _opencv_stereo_calib_sample(folder)
    assert report["rms_stereo_px"] < 0.5 * rms
    assert report["baseline_m"] / 0.025 == pytest.approx(baseline, rel=0.01)
