"""``edgeparts export`` of transferred grasps (and pose densities): CSV, JSON, PoseArray bags.

The grasps file is written by ``edgeparts.io.save_grasps`` (what ``edgeparts transfer`` calls); CSV
and JSON are read back with the standard library, bags with rosbags' AnyReader, and quaternions
checked against scipy's (x, y, z, w) convention on known rotations.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation

from edgeparts import io
from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import FileFormatError, InputError
from edgeparts.io import save_grasps
from edgeparts.io.pose_export import PoseFormat, PoseList, export_poses, relative_weights
from edgeparts.models import Part, PartDictionary, RankedPart
from edgeparts.parts import TransferredGrasps
from edgeparts.pipelines.cli import main

N = 7
STAMP = 1_700_000_000_123_456_789


def _part(source: str, rng: np.random.Generator) -> Part:
    points = rng.uniform(-0.01, 0.01, size=(20, 3))
    normals = rng.normal(size=(20, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    q = Rotation.random(5, random_state=1).as_quat(scalar_first=True)
    return Part(
        source,
        np.zeros(3),
        0.05,
        OrientedPointDensity(0.005, 0.3).fit(points, normals),
        PoseDensity(0.005, 0.2).fit(rng.uniform(-0.01, 0.01, size=(5, 3)), q),
    )


@pytest.fixture(scope="module")
def truth() -> dict[str, np.ndarray]:
    """Grasp 0: 90 deg about z at (0.1, 0.2, 0.3) m; grasp 1: 180 deg about x; then random."""
    rng = np.random.default_rng(7)
    rotations = Rotation.concatenate(
        [
            Rotation.from_rotvec([0.0, 0.0, math.pi / 2]),
            Rotation.from_rotvec([math.pi, 0.0, 0.0]),
            Rotation.random(N - 2, random_state=3),
        ]
    )
    positions = rng.normal(scale=0.05, size=(N, 3))
    positions[0] = [0.1, 0.2, 0.3]
    return {
        "positions": positions,
        "wxyz": rotations.as_quat(scalar_first=True),
        "xyzw": rotations.as_quat(),  # scipy's default order is ROS's (x, y, z, w)
        "matrices": rotations.as_matrix(),
        "log_density": rng.normal(loc=3.0, size=N),
        "part": np.array([0, 1, 1, 0, 1, 0, 0]),
    }


@pytest.fixture(scope="module")
def grasps_file(truth, tmp_path_factory) -> Path:
    rng = np.random.default_rng(0)
    dictionary = PartDictionary(
        [
            RankedPart(_part("mug", rng), 0.8, 0.01, {"pan": (0.8, 0.01)}, index=4),
            RankedPart(_part("pan", rng), 0.5, 0.02, {"mug": (0.5, 0.02)}, index=9),
        ],
        c=5.0,
    )
    grasps = TransferredGrasps(
        positions=truth["positions"],
        quaternions=truth["wxyz"],
        log_density=truth["log_density"],
        part=truth["part"],
        density=PoseDensity(0.005, 0.2).fit(truth["positions"], truth["wxyz"]),
        part_weights=np.array([0.6, 0.4]),
    )
    path = tmp_path_factory.mktemp("grasps") / "grasps.npz"
    return save_grasps(path, grasps, dictionary, frame="mug_link", seed=3)


def _expected_weights(truth) -> np.ndarray:
    density = np.exp(truth["log_density"])
    return density / density.sum()


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _one_line_error(capsys, argv: list[str], match: str) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.startswith("edgeparts export: error:")
    assert "\n" not in err
    assert match in err, err
    return err


# --- CSV and JSON ------------------------------------------------------------------------


def test_csv_rows_match_the_grasps_file(grasps_file, truth, tmp_path, capsys):
    out = tmp_path / "grasps.csv"
    assert main(["export", str(grasps_file), "-o", str(out)]) == 0
    assert "7 grasps in frame 'mug_link', csv" in capsys.readouterr().out
    with out.open(newline="") as fh:
        reader = csv.DictReader(fh)
        assert reader.fieldnames == [
            "x", "y", "z", "qx", "qy", "qz", "qw", "frame_id", "weight", "part", "part_source"
        ]  # fmt: skip
        rows = list(reader)
    assert len(rows) == N
    table = np.array([[float(r[k]) for k in ("x", "y", "z", "qx", "qy", "qz", "qw")] for r in rows])
    # 17 significant digits: the floats read back exactly.
    np.testing.assert_array_equal(table[:, :3], truth["positions"])
    np.testing.assert_allclose(table[:, 3:], truth["xyzw"], rtol=0, atol=1e-15)
    np.testing.assert_allclose([float(r["weight"]) for r in rows], _expected_weights(truth))
    assert math.fsum(float(r["weight"]) for r in rows) == pytest.approx(1.0, abs=1e-12)
    assert [int(r["part"]) for r in rows] == truth["part"].tolist()
    assert [r["part_source"] for r in rows] == [["mug", "pan"][k] for k in truth["part"]]
    assert {r["frame_id"] for r in rows} == {"mug_link"}
    assert _listing(tmp_path) == ["grasps.csv"]  # no temporary left


def test_csv_quaternions_are_ros_order_on_known_rotations(grasps_file, truth, tmp_path):
    out = tmp_path / "g.csv"
    assert main(["export", str(grasps_file), "-o", str(out)]) == 0
    with out.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    first = [float(rows[0][k]) for k in ("qx", "qy", "qz", "qw")]
    s = math.sqrt(0.5)
    np.testing.assert_allclose(first, [0.0, 0.0, s, s], atol=1e-15)  # 90 deg about z
    second = [float(rows[1][k]) for k in ("qx", "qy", "qz", "qw")]
    np.testing.assert_allclose(np.abs(second), [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    for i, row in enumerate(rows):  # scipy reads (x, y, z, w) back to the same rotation
        xyzw = [float(row[k]) for k in ("qx", "qy", "qz", "qw")]
        matrix = Rotation.from_quat(xyzw).as_matrix()
        np.testing.assert_allclose(matrix, truth["matrices"][i], atol=1e-12)
    # the gripper's x axis of grasp 0 points along the object's y axis
    xyzw = [float(rows[0][k]) for k in ("qx", "qy", "qz", "qw")]
    np.testing.assert_allclose(Rotation.from_quat(xyzw).apply([1.0, 0, 0]), [0, 1, 0], atol=1e-12)


def test_json_poses_match_the_grasps_file(grasps_file, truth, tmp_path):
    out = tmp_path / "grasps.json"
    assert main(["export", str(grasps_file), "-o", str(out)]) == 0
    document = json.loads(out.read_text(encoding="utf-8"))
    assert document["schema"] == "edgeparts.poses"
    assert document["version"] == 1
    assert document["quaternion_order"] == "xyzw"
    assert document["units"] == {"position": "m"}
    assert document["frame_id"] == "mug_link"
    assert document["n_poses"] == N
    assert document["metadata"]["source"] == str(grasps_file)
    poses = document["poses"]
    assert list(poses[0]) == [
        "x", "y", "z", "qx", "qy", "qz", "qw", "frame_id", "weight", "part", "part_source"
    ]  # fmt: skip
    np.testing.assert_array_equal([[p[k] for k in "xyz"] for p in poses], truth["positions"])
    xyzw = [[p[k] for k in ("qx", "qy", "qz", "qw")] for p in poses]
    np.testing.assert_allclose(xyzw, truth["xyzw"], rtol=0, atol=1e-15)
    np.testing.assert_allclose([p["weight"] for p in poses], _expected_weights(truth))
    assert [p["part"] for p in poses] == truth["part"].tolist()
    assert [p["part_source"] for p in poses] == [["mug", "pan"][k] for k in truth["part"]]


def test_frame_id_overrides_the_stored_frame(grasps_file, tmp_path, capsys):
    out = tmp_path / "g.json"
    argv = ["export", str(grasps_file), "-o", str(out), "--frame-id", "/mug_1"]
    assert main(argv) == 0
    assert "overrides 'mug_link'" in capsys.readouterr().err
    document = json.loads(out.read_text())
    assert document["frame_id"] == "mug_1"  # tf2 frame ids have no leading slash
    assert {p["frame_id"] for p in document["poses"]} == {"mug_1"}


def test_a_pose_density_exports_its_kernels_with_their_weights(truth, tmp_path):
    weights = np.arange(1.0, N + 1)
    density = PoseDensity(0.01, 0.2).fit(truth["positions"], truth["wxyz"], weights)
    path = io.save_density(tmp_path / "mug_grasps.npz", density)
    out = tmp_path / "kernels.csv"
    assert main(["export", str(path), "--format", "csv", "-o", str(out)]) == 0
    with out.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["x", "y", "z", "qx", "qy", "qz", "qw", "frame_id", "weight"]
    assert {r["frame_id"] for r in rows} == {"object"}  # the project's object frame
    np.testing.assert_allclose([float(r["weight"]) for r in rows], weights / weights.sum())
    xyzw = np.array([[float(r[k]) for k in ("qx", "qy", "qz", "qw")] for r in rows])
    np.testing.assert_allclose(xyzw, truth["xyzw"], atol=1e-15)


def test_existing_density_exports_still_work(tmp_path):
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(30, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    surface = OrientedPointDensity(0.01, 0.3).fit(rng.normal(size=(30, 3)), normals)
    path = io.save_density(tmp_path / "surface.npz", surface)
    assert main(["export", str(path), "--to", "ply", "-o", str(tmp_path / "a.ply")]) == 0
    assert main(["export", str(path), "-o", str(tmp_path / "b.ply")]) == 0  # by suffix
    for name in ("a.ply", "b.ply"):
        got = io.read_ply(tmp_path / name)
        np.testing.assert_array_equal(got["x"], surface.positions_[:, 0])
    argv = ["export", str(path), "--to", "nuklei-xml", "--length-unit", "mm"]
    assert main([*argv, "-o", str(tmp_path / "s.xml")]) == 0
    back = io.import_nuklei_xml(tmp_path / "s.xml", length_unit="mm")
    np.testing.assert_allclose(back.positions_, surface.positions_, atol=1e-9)


# --- PoseArray bags ----------------------------------------------------------------------


def _read_pose_array(path: Path) -> tuple[str, str, int, object]:
    with AnyReader([path]) as reader:
        assert len(reader.connections) == 1
        conn = reader.connections[0]
        messages = [
            (timestamp, reader.deserialize(raw, c.msgtype))
            for c, timestamp, raw in reader.messages(connections=[conn])
        ]
    assert len(messages) == 1
    timestamp, msg = messages[0]
    return conn.topic, conn.msgtype, timestamp, msg


@pytest.mark.parametrize(
    ("name", "extra", "storage"),
    [
        ("grasps.bag", [], "ros1"),
        ("grasps.db3", [], "sqlite3"),
        ("grasps.mcap", [], "mcap"),
        ("grasps_bag", ["--format", "ros2-sqlite3"], "sqlite3"),
        ("grasps_mcap", ["--format", "ros2-mcap"], "mcap"),
    ],
)
def test_pose_array_bags_read_back_with_anyreader(
    grasps_file, truth, tmp_path, name, extra, storage
):
    out = tmp_path / name
    argv = ["export", str(grasps_file), "-o", str(out), *extra]
    assert main([*argv, "--topic", "/mug/grasps", "--stamp", str(STAMP)]) == 0
    if not out.suffix:  # a ROS 2 bag folder, as ros2 bag play wants it
        assert (out / "metadata.yaml").is_file()
        assert f"storage_identifier: {storage}" in (out / "metadata.yaml").read_text()
    topic, msgtype, timestamp, msg = _read_pose_array(out)
    assert topic == "/mug/grasps"
    assert msgtype == "geometry_msgs/msg/PoseArray"
    assert timestamp == STAMP
    assert msg.header.frame_id == "mug_link"
    assert msg.header.stamp.sec == STAMP // 10**9
    assert msg.header.stamp.nanosec == STAMP % 10**9
    positions = [[p.position.x, p.position.y, p.position.z] for p in msg.poses]
    xyzw = [[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w] for p in msg.poses]
    np.testing.assert_array_equal(positions, truth["positions"])
    np.testing.assert_allclose(xyzw, truth["xyzw"], rtol=0, atol=1e-15)
    assert _listing(tmp_path) == [name]


def test_bag_defaults_topic_and_stamp_zero_and_rerun_replaces(grasps_file, tmp_path):
    out = tmp_path / "bagdir"
    argv = ["export", str(grasps_file), "-o", str(out), "--format", "ros2-mcap"]
    assert main(argv) == 0
    assert main([*argv, "--force"]) == 0  # an existing ROS 2 bag folder is replaced
    topic, _, timestamp, msg = _read_pose_array(out)
    assert topic == "/edgeparts/grasps"
    assert timestamp == 0
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 0)
    assert len(msg.poses) == N
    assert _listing(tmp_path) == ["bagdir"]


# --- errors ------------------------------------------------------------------------------


def test_not_a_grasps_file(tmp_path, capsys):
    text = tmp_path / "notes.npz"
    text.write_text("hello")
    _one_line_error(capsys, ["export", str(text), "-o", str(tmp_path / "g.csv")], "notes.npz")
    missing = tmp_path / "missing.npz"
    _one_line_error(capsys, ["export", str(missing), "-o", str(tmp_path / "g.csv")], "no such")
    other = io.write_npz_atomic(tmp_path / "other.npz", {}, {"schema": "x.y", "version": 1})
    _one_line_error(
        capsys, ["export", str(other), "-o", str(tmp_path / "g.csv")], "holds 'x.y'; export reads"
    )
    assert _listing(tmp_path) == ["notes.npz", "other.npz"]


def test_empty_grasps_are_refused(tmp_path, capsys):
    header = {"schema": "edgeparts.grasps", "version": 1, "frame": "object", "parts": []}
    arrays = {
        "positions": np.zeros((0, 3)),
        "quaternions": np.zeros((0, 4)),
        "log_density": np.zeros(0),
        "part": np.zeros(0, dtype=np.int64),
    }
    path = io.write_npz_atomic(tmp_path / "empty.npz", arrays, header)
    for name in ("g.csv", "g.json", "g.bag"):
        _one_line_error(capsys, ["export", str(path), "-o", str(tmp_path / name)], "no grasps")
    assert _listing(tmp_path) == ["empty.npz"]


def test_unknown_extension_and_wrong_formats(grasps_file, tmp_path, capsys):
    argv = ["export", str(grasps_file), "-o"]
    _one_line_error(capsys, [*argv, str(tmp_path / "g.yaml")], "Cannot tell the format")
    _one_line_error(capsys, [*argv, str(tmp_path / "bagdir")], "suffix '(none)'")
    _one_line_error(
        capsys, [*argv, str(tmp_path / "g.xml")], "holds grasps (edgeparts.grasps); export them"
    )
    _one_line_error(
        capsys, [*argv, str(tmp_path / "g.csv"), "--format", "json"], "contradicts the suffix"
    )
    _one_line_error(capsys, [*argv, str(tmp_path / "g"), "--format", "ros1-bag"], "to end in .bag")
    _one_line_error(
        capsys, [*argv, str(tmp_path / "g.bag"), "--topic", "not a topic"], "ROS topic name"
    )
    _one_line_error(capsys, [*argv, str(tmp_path / "g.bag"), "--stamp", "-1"], "stamp")
    _one_line_error(capsys, [*argv, str(tmp_path / "g.csv"), "--frame-id", "a b"], "--frame-id")
    _one_line_error(capsys, [*argv, str(tmp_path / "no" / "g.csv")], "does not exist")
    assert _listing(tmp_path) == []


def test_oriented_points_are_not_poses(tmp_path, capsys):
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(10, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    path = io.save_density(
        tmp_path / "s.npz", OrientedPointDensity(0.01, 0.3).fit(normals, normals)
    )
    _one_line_error(
        capsys, ["export", str(path), "-o", str(tmp_path / "s.csv")], "holds oriented points"
    )
    assert _listing(tmp_path) == ["s.npz"]


def test_a_folder_that_is_not_a_bag_is_kept(grasps_file, tmp_path, capsys):
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "keep.txt").write_text("mine")
    argv = ["export", str(grasps_file), "-o", str(folder), "--format", "ros2-sqlite3"]
    _one_line_error(capsys, argv, "not a ROS 2 bag")
    assert _listing(folder) == ["keep.txt"]
    assert _listing(tmp_path) == ["results"]  # the temporary bag was removed


# --- the library ------------------------------------------------------------------------


def test_pose_list_validates_and_defaults():
    q = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    poses = PoseList(np.zeros((2, 3)), q, "/world")
    assert poses.frame_id == "world"
    np.testing.assert_array_equal(poses.weights, [0.5, 0.5])
    assert poses.columns() == ["x", "y", "z", "qx", "qy", "qz", "qw", "frame_id", "weight"]
    assert poses.rows()[1][3:7] == [1.0, 0.0, 0.0, 0.0]
    with pytest.raises(InputError, match=r"Expected 3 pose quaternions"):
        PoseList(np.zeros((3, 3)), q, "o")
    with pytest.raises(InputError, match=r"unit quaternions"):
        PoseList(np.zeros((2, 3)), 2 * q, "o")
    with pytest.raises(InputError, match=r"pose weights as 2 finite numbers >= 0"):
        PoseList(np.zeros((2, 3)), q, "o", weights=[1.0, -1.0])
    with pytest.raises(InputError, match=r"part 1 has no source"):
        PoseList(np.zeros((2, 3)), q, "o", parts=[0, 1], part_sources=["mug"])
    with pytest.raises(InputError, match=r"frame id"):
        PoseList(np.zeros((2, 3)), q, "")
    with pytest.raises(InputError, match=r"no poses"):
        export_poses("x.csv", PoseList(np.zeros((0, 3)), np.zeros((0, 4)), "o"))


def test_pose_format_suffixes_and_weights():
    assert PoseFormat.from_suffix("a/b.MCAP") is PoseFormat.ROS2_MCAP
    assert PoseFormat.from_suffix("bag_folder") is None
    assert PoseFormat.parse("ros1-bag").is_bag
    assert not PoseFormat.CSV.is_bag
    with pytest.raises(InputError, match=r"valid formats are 'csv'"):
        PoseFormat.parse("yaml")
    weights = relative_weights([1000.0, 1000.0 + math.log(3.0)])  # no overflow
    np.testing.assert_allclose(weights, [0.25, 0.75])
    assert np.isclose(relative_weights([-5.0]), 1.0).all()


def test_the_file_edgeparts_transfer_writes_exports(tmp_path, capsys):
    """End to end: a dictionary and an object through the real ``edgeparts transfer``."""
    rng = np.random.default_rng(2)
    dictionary = io.save_dictionary(
        tmp_path / "parts.npz",
        PartDictionary(
            [RankedPart(_part("mug", rng), 0.8, 0.01, {"pan": (0.8, 0.01)}, index=0)], c=5.0
        ),
    )
    normals = rng.normal(size=(60, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    cloud = io.export_ply(tmp_path / "cloud.ply", rng.uniform(-0.02, 0.02, (60, 3)), normals)
    grasps = tmp_path / "grasps.npz"
    argv = ["transfer", "--dictionary", str(dictionary), "--object", str(cloud), "-o", str(grasps)]
    assert main([*argv, "--samples", "12", "--seed", "1"]) == 0
    out = tmp_path / "grasps.bag"
    assert main(["export", str(grasps), "-o", str(out)]) == 0
    capsys.readouterr()
    _, arrays = io.read_npz(grasps, "edgeparts.grasps", 1)
    _, _, _, msg = _read_pose_array(out)
    assert msg.header.frame_id == "object"
    positions = [[p.position.x, p.position.y, p.position.z] for p in msg.poses]
    xyzw = [[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w] for p in msg.poses]
    np.testing.assert_array_equal(positions, arrays["positions"])
    np.testing.assert_allclose(xyzw, arrays["quaternions"][:, [1, 2, 3, 0]], rtol=0, atol=1e-15)


def test_a_folder_in_the_way_of_a_csv_is_one_line(grasps_file, tmp_path, capsys):
    (tmp_path / "g.csv").mkdir()
    _one_line_error(capsys, ["export", str(grasps_file), "-o", str(tmp_path / "g.csv")], "g.csv")
    assert _listing(tmp_path) == ["g.csv"]


def test_load_grasps_round_trips_what_save_grasps_wrote(grasps_file, truth):
    header = io.read_header(grasps_file)
    assert (header["schema"], header["version"]) == (io.GRASPS_SCHEMA, io.GRASPS_VERSION)
    poses = io.load_grasps(grasps_file)
    assert poses.frame_id == "mug_link"
    np.testing.assert_allclose(poses.positions, truth["positions"])
    np.testing.assert_allclose(poses.quaternions, truth["wxyz"])
    np.testing.assert_allclose(poses.weights, _expected_weights(truth))
    np.testing.assert_array_equal(poses.parts, truth["part"])
    assert poses.part_sources == ("mug", "pan")
    assert io.load_grasps(grasps_file, "other").frame_id == "other"


def test_load_grasps_refuses_another_file(tmp_path):
    path = io.write_npz_atomic(
        tmp_path / "x.npz", {"a": np.zeros(2)}, {"schema": "edgeparts.other", "version": 1}
    )
    with pytest.raises(FileFormatError, match=r"edgeparts\.grasps"):
        io.load_grasps(path)
