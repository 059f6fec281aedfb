"""Tests of edgeparts.bags: writer -> reader round trips in all storages, pairing, trials,
summaries, ROS 1 bags written the way ``rosbag record`` writes them, and bad input."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from repo_paths import ROOT
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation

from edgeparts.bags import (
    GRASP_OUTCOME_MSG_ROS1,
    GRASP_OUTCOME_TYPE,
    RecordingConfig,
    RecordingWriter,
    Storage,
    Trial,
    make_typestore,
    open_recording,
)
from edgeparts.bags.pairing import _MAX_PENDING, _PairWindow
from edgeparts.bags.values import pair_by_stamp
from edgeparts.camera import CameraInfo, StereoRig
from edgeparts.errors import FileFormatError, InputError

MS = 1_000_000
SUFFIXES = {"ros1": ".bag", "mcap": ".mcap", "db3": ".db3"}
W, H = 32, 24


def _cameras() -> tuple[CameraInfo, CameraInfo]:
    K = np.array([[40.0, 0, 16], [0, 40, 12], [0, 0, 1]])
    left = CameraInfo(W, H, K, [0.01, -0.02, 0, 0, 0], P=np.hstack([K, np.zeros((3, 1))]))
    right = CameraInfo(W, H, K, [0.02, 0, 0, 0, 0], P=np.hstack([K, [[-40 * 0.09], [0], [0]]]))
    return left, right


def _image(kind: str, rng: np.random.Generator) -> np.ndarray:
    if kind == "mono8":
        return rng.integers(0, 256, (H, W), dtype=np.uint8)
    if kind == "mono16":
        return rng.integers(0, 65536, (H, W), dtype=np.uint16)
    if kind == "jpeg":  # smooth, so that JPEG stays close
        x, y = np.meshgrid(np.arange(W), np.arange(H))
        return np.stack([x * 6, y * 8, 100 + 0 * x], -1).astype(np.uint8)
    return rng.integers(0, 256, (H, W, 3), dtype=np.uint8)


def _transforms(rng: np.random.Generator, n: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=int(rng.integers(1 << 30))).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return T


def _trials() -> list[Trial]:
    return [
        Trial(7, "pan", True, 0.08, "", 500 * MS, 700 * MS, 710 * MS),
        Trial(3, "mug", False, math.nan, "hand", 300 * MS, 400 * MS, 420 * MS),
    ]


def _write_sample(
    path: Path,
    *,
    kind: str = "bgr8",
    outcome_format: str = "msg",
    right_offset_ns: int = 0,
    n_frames: int = 8,
    seed: int = 0,
    **writer_kwargs,
) -> dict:
    """A recording: frames every 100 ms from 0 (stamp = k * 100 ms + 1 s), tf, joints,
    trials. Returns what was written."""
    rng = np.random.default_rng(seed)
    left_cam, right_cam = _cameras()
    image_format = {"png": "png", "jpeg": "jpeg"}.get(kind, "raw")
    stamps = 1000 * MS + np.arange(n_frames) * 100 * MS
    images = [(_image(kind, rng), _image(kind, rng)) for _ in stamps]
    cam2base = _transforms(rng, n_frames)
    gripper2cam = _transforms(rng, 1)[0]
    joints = rng.normal(size=(n_frames, 3))
    trials = [
        Trial(t.trial_id, t.object_id, t.success, t.quality, t.gripper_frame,
              t.start_ns + 1000 * MS, t.close_ns + 1000 * MS, t.stamp_ns + 1000 * MS)
        for t in _trials()
    ]  # fmt: skip
    with RecordingWriter(
        path, image_format=image_format, outcome_format=outcome_format, **writer_kwargs
    ) as w:
        w.write_tf(int(stamps[0]), "cam", "hand", gripper2cam, static=True)
        w.write_tf(stamps, "base_link", "cam", cam2base)
        for k, s in enumerate(stamps):
            s = int(s)
            w.write_camera_info(s, "left", left_cam, "cam")
            w.write_camera_info(s + right_offset_ns, "right", right_cam, "cam_right")
            w.write_image(s, "left", images[k][0], "cam")
            w.write_image(s + right_offset_ns, "right", images[k][1], "cam_right")
            w.write_joint_states(s, ["j1", "j2", "finger"], joints[k])
        for t in trials:
            w.write_outcome(t)
    return {
        "stamps": stamps,
        "images": images,
        "cam2base": cam2base,
        "gripper2cam": gripper2cam,
        "joints": joints,
        "trials": trials,
    }


# ----------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("storage", list(SUFFIXES))
@pytest.mark.parametrize("kind", ["mono8", "bgr8", "mono16", "png", "jpeg"])
def test_round_trip(tmp_path, storage, kind):
    outcome_format = "json" if kind in ("mono16", "png") else "msg"
    path = tmp_path / f"rec{SUFFIXES[storage]}"
    truth = _write_sample(path, kind=kind, outcome_format=outcome_format)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporaries left
    with open_recording(path) as rec:
        assert rec.storage is Storage.infer(path)
        np.testing.assert_array_equal(rec.pair_stamps(), truth["stamps"])
        pairs = list(rec.stereo_pairs())
        assert [p.stamp_ns for p in pairs] == truth["stamps"].tolist()
        for pair, (left, right) in zip(pairs, truth["images"], strict=True):
            assert pair.frame_id == "cam"
            assert pair.left.dtype == left.dtype
            assert pair.left.shape == left.shape
            if kind == "jpeg":
                assert np.abs(pair.left.astype(int) - left).mean() < 3.0
                assert np.abs(pair.right.astype(int) - right).mean() < 3.0
            else:
                np.testing.assert_array_equal(pair.left, left)
                np.testing.assert_array_equal(pair.right, right)
        # camera_info: what went in comes out.
        for got, want in zip(rec.cameras(), _cameras(), strict=True):
            assert (got.width, got.height) == (want.width, want.height)
            for key in "KDRP":
                np.testing.assert_array_equal(getattr(got, key), getattr(want, key))
        assert rec.camera_frame() == "cam"
        assert isinstance(rec.rig(), StereoRig)
        assert rec.rig().baseline == pytest.approx(0.09)
        # tf: dynamic + static, composed.
        buf = rec.tf_buffer()
        for k, s in enumerate(truth["stamps"]):
            expected = truth["cam2base"][k] @ truth["gripper2cam"]
            np.testing.assert_allclose(buf.lookup("base_link", "hand", int(s)), expected, atol=1e-9)
        # joint states.
        js = rec.joint_states()
        assert js.names == ("j1", "j2", "finger")
        np.testing.assert_array_equal(js.stamps_ns, truth["stamps"])
        np.testing.assert_array_equal(js.positions, truth["joints"])
        np.testing.assert_array_equal(js.position("finger"), truth["joints"][:, 2])
        # trials: sorted by close time; empty gripper frame -> the configured one.
        trials = rec.trials()
        assert [t.trial_id for t in trials] == [3, 7]
        mug, pan = trials
        assert pan.gripper_frame == "gripper"
        assert mug.gripper_frame == "hand"
        assert math.isnan(mug.quality)
        assert pan == dataclasses.replace(truth["trials"][0], gripper_frame="gripper")
        assert (mug.start_ns, mug.close_ns, mug.stamp_ns) == (1300 * MS, 1400 * MS, 1420 * MS)


@pytest.mark.parametrize(
    ("suffix", "compression"), [(".bag", "bz2"), (".bag", "lz4"), (".mcap", "zstd")]
)
def test_compressed_storages_round_trip(tmp_path, suffix, compression):
    path = tmp_path / f"c{suffix}"
    truth = _write_sample(path, n_frames=3, compression=compression)
    with open_recording(path) as rec:
        pair = next(rec.stereo_pairs())
        np.testing.assert_array_equal(pair.left, truth["images"][0][0])


def test_ros2_bag_directory(tmp_path):
    path = tmp_path / "bagdir"
    _write_sample(path, storage="ros2-mcap", n_frames=2)
    assert (path / "metadata.yaml").is_file()
    assert Storage.infer(path) is Storage.MCAP
    with open_recording(path) as rec:
        assert rec.pair_stamps().size == 2


def test_compressed_topic_names(tmp_path):
    path = tmp_path / "png.mcap"
    _write_sample(path, kind="png", n_frames=2)
    with open_recording(path) as rec:
        names = [t.name for t in rec.topics()]
        assert "/stereo/left/image_raw/compressed" in names
        assert "/stereo/left/image_raw" not in names
        assert rec.image_topic("left") == "/stereo/left/image_raw/compressed"


def test_summary_counts_and_span(tmp_path):
    path = tmp_path / "s.bag"
    _write_sample(path)
    with open_recording(path) as rec:
        s = rec.summary()
        assert rec.start_ns == 1000 * MS
        assert rec.end_ns == 1710 * MS  # the last outcome
        counts = {t.name: t.count for t in s.topics}
        assert counts["/stereo/left/image_raw"] == 8
        assert counts["/stereo/right/camera_info"] == 8
        assert counts["/tf"] == 8
        assert counts["/tf_static"] == 1
        assert counts["/grasp_outcome"] == 2
        tf = next(t for t in s.topics if t.name == "/tf")
        assert (tf.first_ns, tf.last_ns) == (1000 * MS, 1700 * MS)
        assert s.n_pairs == 8
        assert s.n_survey_pairs == 3  # 1.0, 1.1, 1.2 s < first start 1.3 s
        np.testing.assert_array_equal(rec.survey_stamps(), [1000 * MS, 1100 * MS, 1200 * MS])
        mug, pan = rec.trials()
        assert rec.trial_view(mug) == 1300 * MS
        assert rec.trial_view(pan) == 1600 * MS
        assert len(s.trials) == 2
        assert s.frames == ("base_link", "cam", "hand")
        assert s.missing == ["gripper frame 'gripper' is not in /tf"]
        text = s.format()
        assert "/stereo/left/image_raw" in text
        assert "stereo pairs: 8 (3 survey)" in text
        assert "trials: 2 (1 successful)" in text
        assert "0.710 s" in text
        assert "gripper frame 'gripper' is not in /tf" in text


@pytest.mark.parametrize(("offset_ms", "paired"), [(1, True), (20, False)])
def test_pairing_by_header_stamp(tmp_path, offset_ms, paired):
    path = tmp_path / "p.mcap"
    truth = _write_sample(path, right_offset_ns=offset_ms * MS, n_frames=4)
    with open_recording(path) as rec:
        stamps = rec.pair_stamps()
        if paired:
            np.testing.assert_array_equal(stamps, truth["stamps"])
            assert rec.unpaired_counts == (0, 0)
            pair = next(rec.stereo_pairs())
            assert pair.right_stamp_ns - pair.stamp_ns == offset_ms * MS
        else:
            assert stamps.size == 0
            assert rec.unpaired_counts == (4, 4)
            s = rec.summary()
            assert (s.n_pairs, s.n_unpaired_left, s.n_unpaired_right) == (0, 4, 4)
            assert any("no stereo pairs" in m for m in s.missing)
            assert list(rec.stereo_pairs()) == []


def test_tolerance_from_config_changes_pairing(tmp_path):
    path = tmp_path / "p.bag"
    _write_sample(path, right_offset_ns=20 * MS, n_frames=3)
    config = RecordingConfig(stereo_tolerance_ns=25 * MS)
    with open_recording(path, config) as rec:
        assert rec.pair_stamps().size == 3


def test_stereo_pairs_subset_and_progress(tmp_path):
    path = tmp_path / "sub.db3"
    truth = _write_sample(path)
    calls = []
    with open_recording(path) as rec:
        want = truth["stamps"][[5, 2]]
        pairs = list(
            rec.stereo_pairs(want, progress=lambda done, total: calls.append((done, total)))
        )
        assert [p.stamp_ns for p in pairs] == sorted(want.tolist())
        np.testing.assert_array_equal(pairs[0].left, truth["images"][2][0])
        assert calls == [(1, 2), (2, 2)]
        with pytest.raises(InputError, match="No stereo pair at 5 ns"):
            list(rec.stereo_pairs([5]))
        assert not pairs[0].left.flags.writeable


def test_several_ros1_bags_read_as_one(tmp_path):
    a, b = tmp_path / "a.bag", tmp_path / "b.bag"
    _write_sample(a, n_frames=2)
    rng = np.random.default_rng(5)
    with RecordingWriter(b) as w:
        for s in (5000 * MS, 5100 * MS):
            w.write_image(s, "left", _image("bgr8", rng), "cam")
            w.write_image(s, "right", _image("bgr8", rng), "cam_right")
    with open_recording([a, b]) as rec:
        np.testing.assert_array_equal(
            rec.pair_stamps(), [1000 * MS, 1100 * MS, 5000 * MS, 5100 * MS]
        )


# ----------------------------------------------------------------------------- ROS 1 as recorded


def test_ros1_bag_written_like_rosbag_record(tmp_path):
    """A ROS 1 bag written with rosbags directly: the noetic store + registered TFMessage and
    GraspOutcome, Header.seq set, D/K/R/P spelling; read back without registration."""
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
    store.register(get_types_from_msg(GRASP_OUTCOME_MSG_ROS1, GRASP_OUTCOME_TYPE))  # fmt: skip
    T = store.types
    path = tmp_path / "recorded.bag"
    left, right = _cameras()

    def header(seq, ns, frame):
        time = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        return T["std_msgs/msg/Header"](seq=seq, stamp=time, frame_id=frame)

    roi = T["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    img = np.arange(H * W, dtype=np.uint8).reshape(H, W)
    with Writer1(path) as writer:
        conns = {
            name: writer.add_connection(topic, typ, typestore=store)
            for name, topic, typ in [
                ("li", "/stereo/left/image_raw", "sensor_msgs/msg/Image"),
                ("ri", "/stereo/right/image_raw", "sensor_msgs/msg/Image"),
                ("lc", "/stereo/left/camera_info", "sensor_msgs/msg/CameraInfo"),
                ("rc", "/stereo/right/camera_info", "sensor_msgs/msg/CameraInfo"),
                ("tf", "/tf", "tf2_msgs/msg/TFMessage"),
                ("out", "/grasp_outcome", GRASP_OUTCOME_TYPE),
            ]
        }
        for seq, ns in enumerate([2 * 10**9, 2 * 10**9 + 100 * MS]):
            for side, cam, frame in (("l", left, "/cam"), ("r", right, "/cam_r")):
                info = T["sensor_msgs/msg/CameraInfo"](
                    header=header(seq, ns, frame), height=H, width=W,
                    distortion_model="plumb_bob", D=cam.D, K=cam.K.ravel(), R=cam.R.ravel(),
                    P=cam.P.ravel(), binning_x=0, binning_y=0, roi=roi,
                )  # fmt: skip
                writer.write(
                    conns[side + "c"], ns, store.serialize_ros1(info, "sensor_msgs/msg/CameraInfo")
                )
                image = T["sensor_msgs/msg/Image"](
                    header=header(seq, ns, frame), height=H, width=W, encoding="mono8",
                    is_bigendian=0, step=W, data=img.ravel(),
                )  # fmt: skip
                writer.write(
                    conns[side + "i"], ns, store.serialize_ros1(image, "sensor_msgs/msg/Image")
                )
            ts = T["geometry_msgs/msg/TransformStamped"](
                header=header(seq, ns, "/base_link"),
                child_frame_id="/cam",
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=1.0, y=2.0, z=3.0),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=1.0, w=0.0),
                ),
            )
            tfm = T["tf2_msgs/msg/TFMessage"](transforms=[ts])
            writer.write(conns["tf"], ns, store.serialize_ros1(tfm, "tf2_msgs/msg/TFMessage"))
        out = T[GRASP_OUTCOME_TYPE](
            header=header(0, 3 * 10**9, ""), trial_id=1, object_id="pan", success=True,
            quality=0.2, gripper_frame="/tool0",
            start_time=T["builtin_interfaces/msg/Time"](sec=2, nanosec=50_000_000),
            close_time=T["builtin_interfaces/msg/Time"](sec=2, nanosec=150_000_000),
        )  # fmt: skip
        writer.write(conns["out"], 3 * 10**9, store.serialize_ros1(out, GRASP_OUTCOME_TYPE))
    with open_recording(path) as rec:
        assert rec.storage is Storage.ROS1
        np.testing.assert_array_equal(rec.pair_stamps(), [2 * 10**9, 2 * 10**9 + 100 * MS])
        pair = next(rec.stereo_pairs())
        np.testing.assert_array_equal(pair.left, img)
        assert pair.frame_id == "cam"  # leading slash of ROS 1 frames dropped
        assert rec.camera_frame() == "cam"
        np.testing.assert_array_equal(rec.cameras()[1].P, right.P)
        (trial,) = rec.trials()
        assert (trial.trial_id, trial.gripper_frame, trial.quality) == (1, "tool0", 0.2)
        assert (trial.start_ns, trial.close_ns) == (2_050_000_000, 2_150_000_000)
        cam2base = rec.tf_buffer().lookup("base_link", "cam", 2 * 10**9)
        np.testing.assert_allclose(cam2base[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-12)
        np.testing.assert_allclose(cam2base[:3, 3], [1, 2, 3])
    # The reader's own typestore came from the bag (seq present, ROS 1 spelling).
    with AnyReader([path]) as reader:
        conn = next(c for c in reader.connections if c.topic == "/stereo/left/camera_info")
        msgs = [reader.deserialize(raw, conn.msgtype) for _, _, raw in reader.messages([conn])]
        assert [m.header.seq for m in msgs] == [0, 1]
        assert hasattr(msgs[0], "K")
    # Our writer's ROS 1 headers count seq per topic too.
    ours = tmp_path / "ours.bag"
    _write_sample(ours, n_frames=3)
    with AnyReader([ours]) as reader:
        conn = next(c for c in reader.connections if c.topic == "/stereo/left/image_raw")
        seqs = [
            reader.deserialize(raw, conn.msgtype).header.seq
            for _, _, raw in reader.messages([conn])
        ]
        assert seqs == [0, 1, 2]  # fmt: skip


def test_typestores():
    ros1, ros2 = make_typestore(Storage.ROS1), make_typestore("ros2-mcap")
    # The registered TFMessage has the official ROS 1 md5.
    assert ros1.generate_msgdef("tf2_msgs/msg/TFMessage")[1] == "94810edda583a504dfda3829e70d7eec"
    assert GRASP_OUTCOME_TYPE in ros1.types
    assert GRASP_OUTCOME_TYPE in ros2.types
    assert "seq" in ros1.types["std_msgs/msg/Header"].__dataclass_fields__
    assert "seq" not in ros2.types["std_msgs/msg/Header"].__dataclass_fields__
    with pytest.raises(InputError, match="Unknown storage 'ros3'"):
        make_typestore("ros3")


# ----------------------------------------------------------------------------- trials


def _write_strings(path: Path, texts: list[str]) -> None:
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/grasp_outcome", "std_msgs/msg/String", typestore=store)
        for k, text in enumerate(texts):
            msg = store.types["std_msgs/msg/String"](data=text)
            writer.write(conn, (k + 1) * MS, store.serialize_cdr(msg, "std_msgs/msg/String"))


def _outcome(trial_id: int, start: int, close: int) -> str:
    return (
        f'{{"trial_id": {trial_id}, "object_id": "pan", "success": true, "quality": 0.08, '
        f'"gripper_frame": "gripper", "start_time_ns": {start}, "close_time_ns": {close}}}'
    )


@pytest.mark.parametrize(
    ("texts", "match"),
    [
        ([_outcome(3, 10, 20), _outcome(3, 30, 40)], "Duplicated trial id 3"),
        ([_outcome(4, 50, 20)], "close_ns >= start_ns for trial 4"),
        (["{not json"], r"Expected JSON in the grasp outcome on /grasp_outcome at bag time"),
        (['{"trial_id": 1}'], "Missing key 'object_id'"),
    ],
)
def test_bad_outcomes(tmp_path, texts, match):
    path = tmp_path / "bad"
    _write_strings(path, texts)
    with open_recording(path) as rec:
        with pytest.raises(InputError, match=match):
            rec.trials()
        assert any("unreadable grasp outcomes" in m for m in rec.summary().missing)


def test_json_outcome_without_stamp_uses_bag_time(tmp_path):
    path = tmp_path / "j"
    _write_strings(path, [_outcome(3, 10, 20)])
    with open_recording(path) as rec:
        (trial,) = rec.trials()
        assert (trial.stamp_ns, trial.quality, trial.success) == (1 * MS, 0.08, True)


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("storage", list(SUFFIXES))
def test_truncated_bag_is_a_file_format_error_naming_the_path(tmp_path, storage):
    path = tmp_path / f"cut{SUFFIXES[storage]}"
    _write_sample(path, n_frames=4)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])

    def read_everything() -> None:
        with open_recording(path) as rec:
            rec.pair_stamps()
            list(rec.stereo_pairs())

    with pytest.raises(FileFormatError, match=f"Cannot read the recording {re.escape(str(path))}"):
        read_everything()


def test_garbage_file_is_a_file_format_error(tmp_path):
    path = tmp_path / "junk.bag"
    path.write_bytes(b"not a bag at all" * 10)
    with pytest.raises(FileFormatError, match=r"junk\.bag"):
        open_recording(path)


def test_missing_paths_and_mixed_storages(tmp_path):
    with pytest.raises(InputError, match=r"No recording at .*nothing\.bag"):
        open_recording(tmp_path / "nothing.bag")
    with pytest.raises(InputError, match="at least one recording path"):
        open_recording([])
    a, b = tmp_path / "a.bag", tmp_path / "b.mcap"
    for p in (a, b):
        with RecordingWriter(p) as w:
            w.write_joint_states(0, ["j"], [0.0])
    with pytest.raises(InputError, match="Expected recordings of one storage"):
        open_recording([a, b])
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(FileFormatError, match=r"from its suffix '\.txt'"):
        open_recording(tmp_path / "x.txt")


def test_missing_camera_info_topic_names_it(tmp_path):
    path = tmp_path / "nocam.mcap"
    rng = np.random.default_rng(0)
    with RecordingWriter(path) as w:
        w.write_image(10, "left", _image("mono8", rng), "cam")
        w.write_image(10, "right", _image("mono8", rng), "cam")
    with open_recording(path) as rec:
        expected = (
            r"No camera_info topic /stereo/left/camera_info .* the topics are "
            r"/stereo/left/image_raw, /stereo/right/image_raw"
        )
        with pytest.raises(InputError, match=expected):
            rec.cameras()
        assert rec.pair_stamps().tolist() == [10]
        missing = rec.summary().missing
        assert "no /stereo/left/camera_info topic (left camera_info)" in missing
        assert "no /tf or /tf_static topic" in missing


def test_unknown_encoding_in_a_bag(tmp_path):
    path = tmp_path / "bayer.mcap"
    store = make_typestore("ros2")
    T = store.types
    with Writer2(path.with_suffix(""), version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic in ("/stereo/left/image_raw", "/stereo/right/image_raw"):
            conn = writer.add_connection(topic, "sensor_msgs/msg/Image", typestore=store)
            header = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="cam"
            )
            img = T["sensor_msgs/msg/Image"](
                header=header, height=2, width=2, encoding="bayer_rggb8", is_bigendian=0,
                step=2, data=np.zeros(4, np.uint8),
            )  # fmt: skip
            writer.write(conn, 10**9, store.serialize_cdr(img, "sensor_msgs/msg/Image"))
    with open_recording(path.with_suffix("")) as rec:
        assert rec.pair_stamps().tolist() == [10**9]
        expected = r"Unsupported encoding 'bayer_rggb8' of /stereo/left/image_raw at 1000000000 ns"
        with pytest.raises(InputError, match=expected):
            list(rec.stereo_pairs())


@pytest.mark.parametrize("storage", list(SUFFIXES))
def test_empty_recording(tmp_path, storage):
    path = tmp_path / f"empty{SUFFIXES[storage]}"
    with RecordingWriter(path):
        pass
    with open_recording(path) as rec:
        assert (rec.start_ns, rec.end_ns) == (0, 0)
        assert rec.topics() == []
        assert rec.trials() == []
        assert len(rec.joint_states()) == 0
        assert rec.tf_buffer().frames == ()
        with pytest.raises(InputError, match="No left image topic /stereo/left/image_raw"):
            rec.pair_stamps()
        s = rec.summary()
        assert s.n_pairs == 0
        assert "no /grasp_outcome topic (grasp outcome)" in s.missing
        assert "nothing missing" not in s.format()


@pytest.mark.parametrize("storage", list(SUFFIXES))
def test_writer_raising_leaves_nothing(tmp_path, storage):
    path = tmp_path / f"w{SUFFIXES[storage]}"

    def fail() -> None:
        with RecordingWriter(path) as w:
            w.write_joint_states(0, ["j"], [1.0])
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        fail()
    assert list(tmp_path.iterdir()) == []
    # A writer error inside the block too.
    with (
        pytest.raises(InputError, match="Expected side 'left' or 'right'"),
        RecordingWriter(path) as w,
    ):
        w.write_image(0, "middle", np.zeros((2, 2), np.uint8), "cam")
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_to_overwrite(tmp_path):
    path = tmp_path / "o.bag"
    _write_sample(path, n_frames=1)
    before = path.read_bytes()
    with pytest.raises(InputError, match=r"Refusing to overwrite the existing .*o\.bag"):
        RecordingWriter(path)
    assert path.read_bytes() == before
    _write_sample(path, n_frames=2, overwrite=True)
    with open_recording(path) as rec:
        assert rec.pair_stamps().size == 2
    directory = tmp_path / "d"
    _write_sample(directory, n_frames=1, storage="ros2-sqlite3")
    _write_sample(directory, n_frames=3, storage="ros2-sqlite3", overwrite=True)
    with open_recording(directory) as rec:
        assert rec.storage is Storage.SQLITE3
        assert rec.pair_stamps().size == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "o.bag"]


def test_writer_argument_errors(tmp_path):
    with pytest.raises(InputError, match="contradicts the suffix"):
        RecordingWriter(tmp_path / "a.bag", storage="ros2-mcap")
    with pytest.raises(InputError, match="Cannot infer the storage"):
        RecordingWriter(tmp_path / "a")
    with pytest.raises(InputError, match="Unknown image_format 'tiff'"):
        RecordingWriter(tmp_path / "a.bag", image_format="tiff")
    with pytest.raises(InputError, match="Unsupported compression 'zstd' for ros1-bag"):
        RecordingWriter(tmp_path / "a.bag", compression="zstd")
    with pytest.raises(InputError, match="not open"):
        RecordingWriter(tmp_path / "a.bag").write_joint_states(0, ["j"], [0])
    with RecordingWriter(tmp_path / "b.mcap", image_format="jpeg") as w:
        with pytest.raises(InputError, match="8-bit"):
            w.write_image(0, "left", np.zeros((4, 4), np.uint16), "cam")
        with pytest.raises(InputError, match=r"\(h, w, 3\) BGR uint8"):
            w.write_image(0, "left", np.zeros((4, 4), np.float32), "cam")
        with pytest.raises(InputError, match="rigid"):
            w.write_tf(0, "a", "b", np.diag([2.0, 1.0, 1.0, 1.0]))
        with pytest.raises(InputError, match="Expected 2 integer stamps"):
            w.write_tf([0], "a", "b", np.tile(np.eye(4), (2, 1, 1)))


# ----------------------------------------------------------------------------- config


def test_config_toml_round_trip(tmp_path):
    config = RecordingConfig(
        left_image_topic="/cam/left/image_raw/compressed",
        base_frame="world",
        gripper_frame="tool0",
        stereo_tolerance_ns=2 * MS,
    )
    path = tmp_path / "rec.toml"
    path.write_text(config.to_toml())
    assert RecordingConfig.from_toml(path) == config
    partial = tmp_path / "partial.toml"
    partial.write_text('[frames]\nobject = "mug"\n[pairing]\ntracker_tolerance_ns = 1000\n')
    got = RecordingConfig.from_toml(partial)
    assert (got.object_frame, got.tracker_tolerance_ns) == ("mug", 1000)
    assert got.left_image_topic == RecordingConfig().left_image_topic


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            '[topics]\nleft = "/x"\n',
            "Unknown key 'left' in \\[topics\\] .* valid keys are left_image",
        ),
        ('[frame]\nbase = "w"\n', "Unknown table or key 'frame' .* valid tables are \\[topics\\]"),
        ("[pairing]\nstereo_tolerance_ns = -1\n", "stereo_tolerance_ns >= 0"),
        ('[frames]\nbase = ""\n', "base_frame to be a non-empty string"),
    ],
)
def test_config_toml_errors(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        RecordingConfig.from_toml(path)


def test_config_toml_syntax_and_missing_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[topics\n")
    with pytest.raises(FileFormatError, match="Expected TOML in recording config"):
        RecordingConfig.from_toml(path)
    with pytest.raises(InputError, match="Cannot read recording config"):
        RecordingConfig.from_toml(tmp_path / "none.toml")


def test_docs_example_runs(tmp_path, monkeypatch, capsys):
    doc = ROOT / "docs" / "recording.md"
    (block,) = re.findall(r"```python\n(.*?)```", doc.read_text(encoding="utf-8"), flags=re.S)
    monkeypatch.chdir(tmp_path)
    exec(compile(block, str(doc), "exec"), {})
    assert capsys.readouterr().out.strip() == "3 1300000000 gripper"


# ----------------------------------------------------------------------------- single pass


def _write_frames(path: Path, storage: str, frames: list[tuple[str, int, int, np.ndarray]]) -> Path:
    """Image messages (side, header stamp, bag time, mono8 image) written with rosbags
    directly, so that bag time (arrival order) and header stamps differ. Returns the path
    to open."""
    ros1 = storage == "ros1"
    store = make_typestore("ros1" if ros1 else "ros2")
    T = store.types
    if ros1:
        target, writer = path, Writer1(path)
    else:
        target = path.with_suffix("")
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(target, version=9, storage_plugin=plugin)
    with writer:
        conns = {
            side: writer.add_connection(
                f"/stereo/{side}/image_raw", "sensor_msgs/msg/Image", typestore=store
            )
            for side in ("left", "right")
        }
        for side, stamp, bag_ns, img in sorted(frames, key=lambda f: f[2]):
            time = T["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
            extra = {"seq": 0} if ros1 else {}
            header = T["std_msgs/msg/Header"](stamp=time, frame_id=f"cam_{side}", **extra)
            msg = T["sensor_msgs/msg/Image"](
                header=header, height=img.shape[0], width=img.shape[1], encoding="mono8",
                is_bigendian=0, step=img.shape[1], data=img.ravel(),
            )  # fmt: skip
            data = store.serialize_ros1 if ros1 else store.serialize_cdr
            writer.write(conns[side], bag_ns, data(msg, "sensor_msgs/msg/Image"))
    return target


def _awkward_frames(rng: np.random.Generator) -> list[tuple[str, int, int, np.ndarray]]:
    """30 frames a side at 10 Hz: right stamps offset by -4..4 ms, frames missing on both
    sides, a repeated right stamp, a left with two rights within tolerance, an offset
    beyond it; the right topic arrives ~3 frames late (bag time = stamp + latency)."""
    frames = []
    for k in range(30):
        stamp = 10**9 + k * 100 * MS
        img = rng.integers(0, 256, (4, 5), dtype=np.uint8)
        if k not in (4, 17):
            frames.append(("left", stamp, stamp + 5 * MS, img))
        offsets = {9: [-3 * MS, 2 * MS], 12: [8 * MS], 21: [1 * MS, 1 * MS]}.get(
            k, [int(rng.integers(-4, 5)) * MS]
        )
        if k in (6, 25):
            offsets = []
        for off in offsets:
            img_r = rng.integers(0, 256, (4, 5), dtype=np.uint8)
            frames.append(("right", stamp + off, stamp + off + 320 * MS, img_r))
    return frames


@pytest.mark.parametrize("storage", list(SUFFIXES))
def test_single_pass_pairs_equal_the_pairing_pass(tmp_path, storage):
    frames = _awkward_frames(np.random.default_rng(11))
    target = _write_frames(tmp_path / f"a{SUFFIXES[storage]}", storage, frames)
    images = {}
    for side, stamp, _, img in frames:
        images.setdefault((side, stamp), img)  # a repeated stamp: the first one counts
    with open_recording(target) as two_pass:
        stamps = two_pass.pair_stamps()
        counts = two_pass.unpaired_counts
        expected = [(p.stamp_ns, p.right_stamp_ns) for p in two_pass.stereo_pairs(stamps)]
    assert 20 < len(expected) < 30
    assert counts[0] >= 2
    assert counts[1] >= 3
    calls = []
    with open_recording(target) as rec:
        pairs = list(rec.stereo_pairs(progress=lambda done, total: calls.append((done, total))))
        assert [(p.stamp_ns, p.right_stamp_ns) for p in pairs] == expected
        for p in pairs:
            np.testing.assert_array_equal(p.left, images["left", p.stamp_ns])
            np.testing.assert_array_equal(p.right, images["right", p.right_stamp_ns])
            assert (p.frame_id, p.left.flags.writeable) == ("cam_left", False)
        # The pass leaves the pairing behind: the same as a pairing pass, without one.
        assert "pairing" in rec._cache
        np.testing.assert_array_equal(rec.pair_stamps(), stamps)
        assert rec.unpaired_counts == counts
    assert [c[0] for c in calls[: len(pairs)]] == list(range(1, len(pairs) + 1))
    assert all(done <= total for done, total in calls)
    assert calls[-1] == (len(pairs), len(pairs))  # the total, known at the end


def test_single_pass_select_and_the_sample_recording(tmp_path):
    path = tmp_path / "s.mcap"
    truth = _write_sample(path, n_frames=8, right_offset_ns=2 * MS)
    wanted = set(truth["stamps"][[1, 4, 6]].tolist())
    calls = []
    with open_recording(path) as rec:
        pairs = list(
            rec.stereo_pairs(
                select=lambda s: s in wanted, progress=lambda d, t: calls.append((d, t))
            )
        )
        assert [p.stamp_ns for p in pairs] == sorted(wanted)
        np.testing.assert_array_equal(pairs[1].left, truth["images"][4][0])
        np.testing.assert_array_equal(pairs[1].right, truth["images"][4][1])
        np.testing.assert_array_equal(rec.pair_stamps(), truth["stamps"])
        # With stamps (the pairing known), select filters them further.
        again = list(rec.stereo_pairs(truth["stamps"][:3], select=lambda s: s in wanted))
        assert [p.stamp_ns for p in again] == [int(truth["stamps"][1])]
    assert calls[-1] == (3, 3)


def test_pair_stamps_reads_both_image_topics_in_one_pass(tmp_path, monkeypatch):
    path = tmp_path / "one.bag"
    truth = _write_sample(path, n_frames=5)
    passes = []
    with open_recording(path) as rec:
        original = rec._messages

        def counting(conns, *args):
            passes.append(sorted(c.topic for c in conns))
            return original(conns, *args)

        monkeypatch.setattr(rec, "_messages", counting)
        np.testing.assert_array_equal(rec.pair_stamps(), truth["stamps"])
        assert rec.unpaired_counts == (0, 0)
        list(rec.stereo_pairs(truth["stamps"][:2]))
    images = ["/stereo/left/image_raw", "/stereo/right/image_raw"]
    assert passes == [images, images]  # one pairing pass, one decode pass


def _run_window(events, tol):
    window = _PairWindow(tol)
    got = []
    for stamp, side in events:
        got += [(left, right) for left, _, right, _ in window.add(side, stamp, (side, stamp))]
    got += [(left, right) for left, _, right, _ in window.flush()]
    return window, got


def test_pair_window_equals_pair_by_stamp_on_ordered_streams():
    """Random stamps (jitter, gaps, repeats, ties), each side in stamp order, the right side
    arriving with a random lag: the online pairing is pair_by_stamp's, frame for frame."""
    rng = np.random.default_rng(12)
    for _ in range(600):
        tol = int(rng.choice([3, 5, 20]))
        n = int(rng.integers(0, 30))
        base = np.cumsum(rng.integers(1, 40, n))
        left = base + rng.integers(-8, 9, n)
        right = base + rng.integers(-8, 9, n)
        left, right = left[rng.random(n) > 0.15], right[rng.random(n) > 0.15]
        if left.size and rng.random() < 0.3:
            left = np.append(left, rng.choice(left))
        left, right = np.sort(left), np.sort(right)
        lag = int(rng.integers(-60, 60))
        events = [(int(s), 0) for s in left] + [(int(s), 1) for s in right]
        events.sort(key=lambda e: (e[0] + lag * e[1], rng.random()))
        window, got = _run_window(events, tol)
        ul, ur = np.unique(left), np.unique(right)
        i, j = pair_by_stamp(ul, ur, tol)
        assert got == list(zip(ul[i].tolist(), ur[j].tolist(), strict=True))
        assert tuple(window.unpaired) == (left.size - i.size, right.size - j.size)
        assert window.exact


def test_pair_window_on_disordered_and_stalled_streams():
    rng = np.random.default_rng(13)
    for _ in range(400):
        tol = int(rng.choice([3, 5, 20]))
        n = int(rng.integers(0, 40))
        events = [(int(s), int(rng.integers(0, 2))) for s in rng.integers(0, 400, n)]
        events.sort(key=lambda e: e[0] + rng.normal(0, 30))
        window, got = _run_window(events, tol)
        # Every frame paired once or counted unpaired; pairs within tol, in stamp order.
        assert 2 * len(got) + sum(window.unpaired) == n
        assert all(abs(a - b) <= tol for a, b in got)
        assert [a for a, _ in got] == sorted({a for a, _ in got})
        assert window.pending == ({}, {})
    # A right topic that stops: the lefts are not all held, they are decided as unpaired.
    window = _PairWindow(5)
    held = []
    for k in range(200):
        window.add(0, 10 + 100 * k, None)
        held.append(len(window.pending[0]))
    assert max(held) <= _MAX_PENDING
    window.flush()
    assert window.unpaired == [200, 0]
    assert not window.exact
    # A right topic known to be over (its message count reached): nothing waits for it.
    window = _PairWindow(5)
    got, held = [], []
    for k in range(10):
        got += window.add(1, 11 + 100 * k, None)
    got += window.end(1)
    for k in range(100):
        got += window.add(0, 10 + 100 * k, None)
        held.append(len(window.pending[0]))
    got += window.flush()
    assert [(a, c) for a, _, c, _ in got] == [(10 + 100 * k, 11 + 100 * k) for k in range(10)]
    assert max(held[20:]) <= 1
    assert window.unpaired == [90, 0]
    assert window.exact


def test_single_pass_recovers_two_frames_swapped_on_one_topic(tmp_path):
    rng = np.random.default_rng(14)
    frames = []
    for k in range(12):
        stamp = 10**9 + k * 100 * MS
        bag = {5: stamp + 150 * MS, 6: stamp - 50 * MS}.get(k, stamp)  # left 6 before 5
        frames.append(("left", stamp, bag, rng.integers(0, 256, (4, 5), dtype=np.uint8)))
        frames.append(("right", stamp + MS, stamp + MS, rng.integers(0, 256, (4, 5), np.uint8)))
    target = _write_frames(tmp_path / "swap.mcap", "mcap", frames)
    with open_recording(target) as rec:
        pairs = [(p.stamp_ns, p.right_stamp_ns) for p in rec.stereo_pairs()]
        assert "pairing" not in rec._cache  # out of order: not trusted as the pairing
        stamps, rights = rec.pair_stamps().tolist(), rec._pairing().right.tolist()
        assert pairs == list(zip(stamps, rights, strict=True))
    assert len(pairs) == 12


def test_check_recording_and_is_recording_tell_recordings_from_other_paths(tmp_path):
    from edgeparts.bags import check_recording, is_recording

    bag = tmp_path / "one.bag"
    with RecordingWriter(bag) as writer:
        writer.write_image(1, "left", np.zeros((4, 6), np.uint8), "stereo_left")
    assert check_recording(bag) == bag
    assert check_recording(str(bag), "BAG", read=False) == bag
    folder = tmp_path / "ros2"
    folder.mkdir()
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert check_recording(folder, read=False) == folder
    assert [is_recording(p) for p in (bag, folder, tmp_path / "x.MCAP", tmp_path / "x.npz")] == [
        True,
        True,
        True,
        False,
    ]
    (tmp_path / "broken.db3").write_bytes(b"not sqlite")
    for path, error, match in (
        (tmp_path, InputError, r"--pan .* is a folder but not a ROS 2 bag \(no metadata\.yaml\)"),
        (tmp_path / "m.npz", InputError, r"--pan .*m\.npz is not a recording: give a ROS 1"),
        (tmp_path / "gone.mcap", InputError, r"--pan .*gone\.mcap: no such file"),
        (tmp_path / "broken.db3", FileFormatError, r"broken\.db3"),
    ):
        with pytest.raises(error, match=match) as info:
            check_recording(path, "--pan")
        assert "\n" not in str(info.value)
