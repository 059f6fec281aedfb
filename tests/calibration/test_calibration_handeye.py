"""edgeparts.calibration.handeye, its workflow and ``edgeparts calibrate hand-eye`` with a
known X."""

from __future__ import annotations

import argparse
import json
import math

import cv2
import numpy as np
import pytest

from edgeparts.calibration import (
    Checkerboard,
    HandEyeMethod,
    board_poses,
    calibrate_hand_eye,
    detect_corners,
    random_board_poses,
    read_robot_poses,
    render_board,
)
from edgeparts.calibration.workflow import calibrate_hand_eye_folder, symmetric_board_warning
from edgeparts.camera import CameraInfo, write_camera_info
from edgeparts.errors import FileFormatError, InputError
from edgeparts.geometry import (
    invert_transforms,
    matrix_from_rotvec,
    pq_from_transform,
    random_quaternions,
    transform_from_pq,
)
from edgeparts.pipelines.commands import calibrate as command

K = np.array([[600.0, 0.0, 322.0], [0.0, 601.0, 238.0], [0.0, 0.0, 1.0]])
D = np.array([-0.1, 0.05, 0.001, -0.0005, 0.0])
CAMERA = CameraInfo(640, 480, K, D, name="wrist")
BOARD = Checkerboard(9, 6, 0.03)
N_VIEWS = 10


def errors(T_est, T_true):
    E = invert_transforms(T_true) @ T_est
    angle = np.linalg.norm(cv2.Rodrigues(E[:3, :3])[0])
    return float(np.linalg.norm(E[:3, 3])), math.degrees(float(angle))


@pytest.fixture(scope="module")
def scene():
    """Eye-in-hand: known cam2gripper X, a board fixed in the base, views that see it."""
    rng = np.random.default_rng(7)
    X = transform_from_pq(np.array([0.03, -0.05, 0.08]), random_quaternions(1, rng)[0])
    board2base = transform_from_pq(np.array([0.6, 0.1, 0.0]), random_quaternions(1, rng)[0])
    C = random_board_poses(N_VIEWS, rng, BOARD, [CAMERA], tilt=(0.2, 0.6))
    G = board2base @ invert_transforms(C) @ invert_transforms(X)
    images = render_board(CAMERA, BOARD, C)
    corners = np.stack([detect_corners(im, BOARD) for im in images])
    return {"X": X, "board2base": board2base, "C": C, "G": G, "images": images, "corners": corners}


@pytest.mark.parametrize("method", list(HandEyeMethod))
def test_exact_poses_give_x_exactly(scene, method):
    result = calibrate_hand_eye(scene["G"], scene["C"], method=method)
    t_err, r_err = errors(result.transform, scene["X"])
    assert t_err < 1e-6
    assert r_err < 1e-5
    assert result.transform_name == "cam2gripper"
    assert result.fixed_frame == "base"
    assert result.motion_residuals.shape == (N_VIEWS - 1, 2)
    assert result.motion_residuals.max() < 1e-6
    np.testing.assert_allclose(result.board2fixed, scene["board2base"], atol=1e-6)


@pytest.mark.parametrize("method", ["tsai", "park", "horaud", "daniilidis"])
def test_rendered_boards_recover_x(scene, method):
    board2cam, rms = board_poses(scene["corners"], BOARD, CAMERA)
    assert board2cam.shape == (N_VIEWS, 4, 4)
    assert rms.max() < 0.05
    np.testing.assert_allclose(board2cam[:, :3, 3], scene["C"][:, :3, 3], atol=1e-4)
    result = calibrate_hand_eye(scene["G"], board2cam, method=method)
    t_err, r_err = errors(result.transform, scene["X"])
    assert t_err < 0.5e-3
    assert r_err < 0.05
    # Board-in-base consistency within a fraction of a millimetre.
    assert result.board_residuals[:, 1].max() < 0.5e-3


def test_eye_to_hand(scene):
    rng = np.random.default_rng(11)
    Y = transform_from_pq(np.array([1.0, 0.2, 0.5]), random_quaternions(1, rng)[0])  # cam2base
    Z = transform_from_pq(np.array([0.0, 0.0, 0.1]), random_quaternions(1, rng)[0])  # board2gripper
    G = Y @ scene["C"] @ invert_transforms(Z)
    board2cam, _ = board_poses(scene["corners"], BOARD, CAMERA)
    result = calibrate_hand_eye(G, board2cam, setup="eye-to-hand", method="park")
    t_err, r_err = errors(result.transform, Y)
    assert t_err < 0.5e-3
    assert r_err < 0.05
    assert result.transform_name == "cam2base"
    assert result.fixed_frame == "gripper"
    assert errors(result.board2fixed, Z)[0] < 0.5e-3


def test_noise_degrades_gracefully(scene):
    rng = np.random.default_rng(3)
    previous = (0.0, 0.0)
    for sigma_t, sigma_r in ((0.2e-3, 0.02), (1e-3, 0.1), (3e-3, 0.3)):  # metres, degrees
        noise = transform_from_pq(
            rng.normal(0, sigma_t, (N_VIEWS, 3)),
            np.stack([pq_from_transform(_rot(rng.normal(0, math.radians(sigma_r), 3)))[1]
                      for _ in range(N_VIEWS)]),
        )  # fmt: skip
        result = calibrate_hand_eye(scene["G"] @ noise, scene["C"], method="park")
        t_err, r_err = errors(result.transform, scene["X"])
        # Bounded by a few times the noise, and the residuals show the noise.
        assert t_err < 10 * sigma_t
        assert r_err < 5 * sigma_r
        rms_t = float(np.sqrt((result.motion_residuals[:, 1] ** 2).mean()))
        assert sigma_t < rms_t < 10 * sigma_t
        assert rms_t > previous[0]
        previous = (rms_t, r_err)


def _rot(rotvec):
    T = np.eye(4)
    T[:3, :3] = matrix_from_rotvec(rotvec)
    return T


def test_degenerate_motions_and_bad_shapes_are_errors(scene):
    G = scene["G"].copy()
    G[:, :3, :3] = G[0, :3, :3]  # pure translations
    with pytest.raises(InputError, match="degenerate"):
        calibrate_hand_eye(G, scene["C"])
    with pytest.raises(InputError, match="at least 3 robot poses"):
        calibrate_hand_eye(scene["G"][:5], scene["C"][:4])
    with pytest.raises(InputError, match="hand-eye method"):
        calibrate_hand_eye(scene["G"], scene["C"], method="magic")
    with pytest.raises(InputError, match="hand-eye setup"):
        calibrate_hand_eye(scene["G"], scene["C"], setup="eye-on-head")


# ----------------------------------------------------------------------------- CSV poses


def write_poses(path, keys, G, key="image"):
    p, q = pq_from_transform(G)
    lines = [f"# robot poses\n{key},x,y,z,qw,qx,qy,qz"]
    lines += [
        ",".join([str(k), *(f"{v:.17g}" for v in (*pi, *qi))])
        for k, pi, qi in zip(keys, p, q, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_read_robot_poses_by_image_and_by_stamp(tmp_path, scene):
    by_name = read_robot_poses(
        write_poses(tmp_path / "a.csv", ["v0.png", "dir/v1.png"], scene["G"][:2])
    )
    assert by_name.key_kind == "image"
    assert by_name.keys == ("v0.png", "v1.png")
    np.testing.assert_allclose(by_name.gripper2base, scene["G"][:2], atol=1e-12)
    assert by_name.index(tmp_path / "x" / "v1.png") == 1
    assert by_name.index("v2.png") is None
    stamps = [1_700_000_000_000_000_001, 1_700_000_000_100_000_000]
    by_stamp = read_robot_poses(write_poses(tmp_path / "b.csv", stamps, scene["G"][:2], "stamp_ns"))
    assert by_stamp.index(f"/d/{stamps[1]}.png") == 1
    assert by_stamp.index("/d/other.png") is None


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("image,x,y,z,qw,qx,qy\na.png,0,0,0,1,0,0\n", "header"),
        ("image,x,y,z,qw,qx,qy,qz\na.png,0,0,zero,1,0,0,0\n", "Expected numbers"),
        ("image,x,y,z,qw,qx,qy,qz\na.png,0,0,0,2,0,0,0\n", "unit quaternion"),
        ("image,x,y,z,qw,qx,qy,qz\na.png,0,0,0,1,0,0,0\na.png,0,0,1,1,0,0,0\n", "twice"),
        ("image,x,y,z,qw,qx,qy,qz\n", "at least one pose"),
    ],
)
def test_read_robot_poses_rejects_bad_files(tmp_path, text, match):
    path = tmp_path / "p.csv"
    path.write_text(text)
    with pytest.raises(FileFormatError, match=match):
        read_robot_poses(path)
    with pytest.raises(FileFormatError, match="Cannot read robot poses"):
        read_robot_poses(tmp_path / "missing.csv")


# ----------------------------------------------------------------------------- the workflow


def test_folder_workflow_recovers_x_and_writes_hand_eye_json(recording, scene):
    out = recording / "out"
    result = calibrate_hand_eye_folder(
        recording / "poses.csv", str(recording / "he" / "*.png"), recording / "cam.yaml",
        BOARD, out, method="park",
    )  # fmt: skip
    assert result.files == (out / "hand_eye.json",)
    assert result.report == json.loads((out / "hand_eye.json").read_text())
    assert (result.images_total, result.images_used) == (N_VIEWS + 1, N_VIEWS)
    assert result.calibration.transform.shape == (4, 4)
    t_err, r_err = errors(result.calibration.transform, scene["X"])
    assert t_err < 0.5e-3
    assert r_err < 0.05
    assert result.report["parameters"]["method"] == "park"
    assert result.report["warnings"] == []
    with pytest.raises(InputError, match=r"Refusing to overwrite .*hand_eye.json.*force=True"):
        calibrate_hand_eye_folder(
            recording / "poses.csv", str(recording / "he" / "*.png"), recording / "cam.yaml",
            BOARD, out,
        )  # fmt: skip


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"min_poses": 11}, r"at least 11 images with a robot pose \(min_poses\), found 10 of 11"),
        ({"min_poses": 2}, r"min_poses to be an int >= 3, got 2"),
        ({"images": "none*.png"}, r"No image files match images"),
        ({"method": "nope"}, r"Unknown .*'nope'"),
    ],
)  # fmt: skip
def test_folder_workflow_errors_name_the_input_and_write_nothing(recording, change, match):
    images = str(recording / "he" / change.pop("images", "*.png"))
    out = recording / "out"
    with pytest.raises(InputError, match=match) as info:
        calibrate_hand_eye_folder(
            recording / "poses.csv", images, recording / "cam.yaml", BOARD, out, **change
        )
    assert "\n" not in str(info.value)
    assert not out.exists()


def test_symmetric_boards_are_warned_about():
    assert symmetric_board_warning(BOARD) is None  # 9 + 6 is odd
    warning = symmetric_board_warning(Checkerboard(8, 6, 0.03))
    assert warning is not None
    assert "8x6 board looks the same turned by 180 degrees" in warning


# ----------------------------------------------------------------------------- the command


def parse(argv):
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return parser.parse_args(argv)


@pytest.fixture
def recording(tmp_path, scene):
    folder = tmp_path / "he"
    folder.mkdir()
    names = [f"view_{k:02d}.png" for k in range(N_VIEWS)]
    for name, image in zip(names, scene["images"], strict=True):
        cv2.imwrite(str(folder / name), image)
    cv2.imwrite(str(folder / "unposed.png"), scene["images"][0])
    write_poses(tmp_path / "poses.csv", names, scene["G"])
    write_camera_info(tmp_path / "cam.yaml", CAMERA)
    return tmp_path


def he_argv(root, out, *extra):
    return [
        "hand-eye", "--poses", str(root / "poses.csv"), "--images", str(root / "he" / "*.png"),
        "--camera-info", str(root / "cam.yaml"), "--board", "9x6", "--square", "0.03",
        "-o", str(out), *extra,
    ]  # fmt: skip


def test_command_writes_hand_eye_json(recording, scene, capsys):
    out = recording / "out"
    assert command.run(parse(he_argv(recording, out, "--method", "park"))) == 0
    report = json.loads((out / "hand_eye.json").read_text())
    T = np.asarray(report["transform"]["matrix"])
    t_err, r_err = errors(T, scene["X"])
    assert t_err < 0.5e-3
    assert r_err < 0.05
    assert report["transform"]["name"] == "cam2gripper"
    assert (report["schema"], report["version"]) == ("edgeparts.hand_eye_calibration", 2)
    assert report["setup"] == "eye-in-hand"
    np.testing.assert_allclose(
        transform_from_pq(
            report["transform"]["translation_m"], report["transform"]["quaternion_wxyz"]
        ),
        T, atol=1e-12,
    )  # fmt: skip
    residuals = report["residuals"]
    assert len(residuals["ax_xb"]["pairs"]) == N_VIEWS - 1
    assert residuals["ax_xb"]["translation_mm"]["rms"] < 0.5
    assert residuals["board_consistency"]["frame"] == "base"
    assert residuals["board_consistency"]["translation_mm"]["max"] < 0.5
    assert report["images_used"] == N_VIEWS
    assert report["warnings"] == []  # 9 + 6 is odd: the board frame is unambiguous
    (rejected,) = report["images_rejected"]
    assert rejected["image"].endswith("unposed.png")
    assert "no robot pose" in rejected["reason"]
    assert "cam2gripper" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "edit", "match"),
    [
        (("--min-poses", "11"), None, r"at least 11 images .*\(min_poses\), found 10 of 11"),
        ((), "no_images", r"No image files match --images"),
        ((), "wrong_size", r"320x240 as in its camera_info, got 640x480"),
        ((), "bad_csv", r"header"),
        (("--square", "-1"), None, r"--square"),
        (("--min-poses", "2"), None, r"--min-poses >= 3"),
    ],
)
def test_command_bad_inputs_write_nothing(recording, extra, edit, match):
    if edit == "no_images":
        for p in (recording / "he").iterdir():
            p.unlink()
    elif edit == "wrong_size":
        write_camera_info(recording / "cam.yaml", CameraInfo(320, 240, K * [[0.5], [0.5], [1]], D))
    elif edit == "bad_csv":
        (recording / "poses.csv").write_text("name,x\n")
    out = recording / "out"
    argv = he_argv(recording, out)
    if "--square" in extra:
        argv[argv.index("--square") + 1] = extra[1]
        extra = ()
    with pytest.raises(InputError, match=match):
        command.run(parse([*argv, *extra]))
    assert not out.exists()
