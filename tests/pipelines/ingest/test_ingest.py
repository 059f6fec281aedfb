"""edgeparts ingest: simulated recordings with ground truth -> object models."""

from __future__ import annotations

import contextlib
import io as stdio
import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from scipy.spatial import cKDTree

from edgeparts import io
from edgeparts.bags import make_typestore
from edgeparts.errors import FileFormatError, InputError
from edgeparts.pipelines.cli import main
from edgeparts.pipelines.ingest import IngestSettings, ingest
from edgeparts.pipelines.ingest.poses import mean_pose, robust_mean_pose
from edgeparts.pipelines.refine import grasp_errors
from edgeparts.sim.recorder import ExplorationSettings, read_truth, record_exploration, truth_path

SETTINGS = ExplorationSettings(n_survey=6, n_trials=8, image_format="png")


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "mug.mcap"
    record_exploration(path, "mug", np.random.default_rng(3), settings=SETTINGS)
    return path


@pytest.fixture(scope="module")
def result(recording):
    return ingest(recording, rng=np.random.default_rng(0))


def _errors(result, truth):
    rows = {int(t): k for k, t in enumerate(truth.trial_ids)}
    gt = truth.gripper2object[[rows[result.trials[i].trial_id] for i in result.trial_rows]]
    return grasp_errors(result.refined.gripper2object, gt), grasp_errors(result.naive, gt)


def test_model_holds_the_fused_edges_and_the_successful_grasps(result, recording):
    model = result.model
    truth = read_truth(truth_path(recording))
    assert model.name == "mug"
    assert model.visual.symmetry == "axial"
    assert model.n_points == result.report.primitives >= 100
    used = [result.trials[i] for i in result.trial_rows[result.used]]
    assert model.n_grasps == sum(t.success for t in used) == result.report.grasps_used
    assert model.n_failed_grasps == sum(not t.success for t in used)
    assert result.report.trials == len(truth.trial_ids) == len(model.metadata["trials"])
    assert result.report.views_used + sum(result.report.rejected_views.values()) == 6


def test_edge_model_lies_on_the_true_edges(result, recording):
    """v_o is in the object (mesh) frame: its primitives lie near the scene's true edges."""
    truth = read_truth(truth_path(recording))
    distance, _ = cKDTree(truth.edge_points).query(result.model.visual.positions_)
    # Stereo on 640x480 renders at 0.35-0.7 m: sub-mm triangulation, a few mm of frame error
    # from the tracker's survey average; silhouettes sit up to a few mm off true edges.
    assert np.median(distance) < 0.004
    assert np.mean(distance < 0.01) > 0.8


def test_refined_grasps_beat_the_naive_composition(result, recording):
    truth = read_truth(truth_path(recording))
    (et, er), (nt, _) = _errors(result, truth)
    assert np.nanmedian(et) < 0.6 * np.nanmedian(nt)
    assert np.nanmedian(er) < math.radians(5.0)
    # The camera-mount correction the graph found is the simulated one, to ~3 mm / 0.5 deg.
    _rot, trans = result.report.extrinsic_correction
    e = truth.extrinsic_error
    assert abs(trans - np.linalg.norm(e[:3, 3])) < 0.004


def test_same_seed_same_model(recording, result):
    again = ingest(recording, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(again.model.visual.positions_, result.model.visual.positions_)
    np.testing.assert_array_equal(again.refined.gripper2object, result.refined.gripper2object)


def test_cli_ingest_then_info(recording, tmp_path):
    out = tmp_path / "mug.npz"
    buf = stdio.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(stdio.StringIO()):
        assert main(["ingest", str(recording), "-o", str(out), "--quiet"]) == 0
        assert main(["info", str(recording)]) == 0
        assert main(["info", str(out)]) == 0
    text = buf.getvalue()
    assert "edge primitives in v_o" in text
    assert "ready for ingestion: nothing missing" in text
    assert io.load_model(out).n_points > 0


def _copy(src: Path, dst: Path, *, drop_topic: str | None = None, drop_child: str | None = None):
    """Rewrite a ROS 2 recording without one topic or without one tf child frame, as a
    ROS 2 bag folder ``dst`` (what ``ros2 bag record`` writes)."""
    store = make_typestore("ros2")
    with (
        AnyReader([src]) as reader,
        Writer2(dst, version=9, storage_plugin=StoragePlugin.MCAP) as writer,
    ):
        conns = {}
        for c in reader.connections:
            if c.topic != drop_topic:
                conns[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=store)
        for c, stamp, raw in reader.messages():
            if c.id not in conns:
                continue
            if drop_child and c.msgtype == "tf2_msgs/msg/TFMessage":
                msg = reader.deserialize(raw, c.msgtype)
                msg.transforms = [t for t in msg.transforms if t.child_frame_id != drop_child]
                raw = store.serialize_cdr(msg, c.msgtype)
            writer.write(conns[c.id], stamp, raw)


def test_missing_camera_info_is_a_clear_error_and_writes_nothing(recording, tmp_path):
    bad = tmp_path / "no_info"
    _copy(recording, bad, drop_topic="/stereo/right/camera_info")
    with pytest.raises(InputError, match="camera_info"):
        ingest(bad, rng=np.random.default_rng(0))
    out = tmp_path / "model.npz"
    err = stdio.StringIO()
    with contextlib.redirect_stdout(stdio.StringIO()), contextlib.redirect_stderr(err):
        assert main(["ingest", str(bad), "-o", str(out), "--quiet"]) == 2
    assert "camera_info" in err.getvalue()
    assert not out.exists()


def test_a_gripper_frame_that_never_appears_is_an_error_listing_the_frames(recording, tmp_path):
    bad = tmp_path / "no_gripper"
    _copy(recording, bad, drop_child="gripper")
    with pytest.raises(
        InputError, match=r"gripper frame of trial 0 'gripper' .*never appears"
    ) as info:
        ingest(bad, rng=np.random.default_rng(0))
    message = str(info.value)
    assert "\n" not in message
    assert "base_link" in message  # the frames that do appear are listed


def test_recording_without_outcomes_is_an_error(recording, tmp_path):
    bad = tmp_path / "no_outcomes"
    _copy(recording, bad, drop_topic="/grasp_outcome")
    with pytest.raises(InputError, match="no grasp outcomes"):
        ingest(bad, rng=np.random.default_rng(0))


def test_truncated_recording_is_a_file_format_error(recording, tmp_path):
    bad = tmp_path / "cut.mcap"
    data = recording.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(FileFormatError, match=r"cut\.mcap"):
        ingest(bad, rng=np.random.default_rng(0))


def test_tracker_only_rejects_trials_without_a_tracker_pose(tmp_path):
    path = tmp_path / "blind.mcap"
    settings = ExplorationSettings(n_survey=3, n_trials=2, tracker_dropout=1.0)
    record_exploration(path, "mug", np.random.default_rng(5), settings=settings)
    res = ingest(path, rng=np.random.default_rng(0), settings=IngestSettings(object_pose="tf"))
    assert res.report.rejected_trials["no tracker pose of 'object' during the trial"] == 2
    # The survey was tracked: v_o is still in the tracker's (the mesh's) frame.
    assert res.report.object_frame.startswith("tracker")
    truth = read_truth(truth_path(path))
    distance, _ = cKDTree(truth.edge_points).query(res.model.visual.positions_)
    assert np.median(distance) < 0.005
    assert res.model.grasps is None
    assert res.refined is None


def test_bad_settings():
    with pytest.raises(InputError, match="object pose source"):
        IngestSettings(object_pose="guess")
    with pytest.raises(InputError, match="grasp_bandwidth"):
        IngestSettings(grasp_bandwidth=(0.005,))
    with pytest.raises(InputError, match="crop_radius"):
        IngestSettings(crop_radius=-1.0)


def test_robust_mean_pose_ignores_outliers():
    rng = np.random.default_rng(0)
    from edgeparts import geometry

    truth = geometry.transform_from_pq(
        np.array([[0.1, 0.2, 0.3]]), geometry.random_quaternions(1, rng)
    )[0]
    small = geometry.transform_from_pq(
        rng.normal(0, 0.002, (9, 3)),
        geometry.quaternion_from_rotvec(rng.normal(0, 0.01, (9, 3))),
    )
    far = geometry.transform_from_pq(
        rng.normal(0, 0.1, (3, 3)), geometry.quaternion_from_rotvec(rng.normal(0, 0.5, (3, 3)))
    )
    poses = truth @ np.concatenate([small, far])
    pose, inliers = robust_mean_pose(poses)
    assert inliers.tolist() == [True] * 9 + [False] * 3
    np.testing.assert_allclose(pose, mean_pose(poses[:9]))
    assert np.linalg.norm(pose[:3, 3] - truth[:3, 3]) < 0.003
    # Invariance: moving every measurement moves the mean.
    move = geometry.transform_from_pq(np.array([[1.0, -2.0, 0.5]]), np.array([[0, 0, 0, 1.0]]))[0]
    np.testing.assert_allclose(robust_mean_pose(move @ poses)[0], move @ pose, atol=1e-12)
    with pytest.raises(InputError, match="at least one"):
        mean_pose(np.zeros((0, 4, 4)))
