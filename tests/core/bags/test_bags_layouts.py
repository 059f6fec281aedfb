"""Bags in the layouts older rosbag2 releases write (no message definitions), typestores.

ROS 2 bags recorded before Iron store no message definitions: Humble's sqlite3 plugin
writes a ``.db3`` of schema version 3 (tables ``schema``, ``metadata``, ``topics`` without
``type_description_hash``, ``messages``; no ``message_definitions``) and a metadata.yaml of
version 5; Foxy's writes no ``schema`` table and a metadata.yaml of version 4. rosbags'
writer only writes versions 8 and 9 (``Writer(path, version=5)`` raises "Unsupported
rosbag2 writer version 5"), so :func:`_write_legacy` writes these layouts with sqlite3,
with the statements of rosbag2's ``SqliteStorage::initialize()`` of each release, and copies
the serialised messages of a recording written with definitions into them.
"""

from __future__ import annotations

import contextlib
import io as stdio
import json
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from repo_paths import SAMPLE_DATA, TEST_DATA
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from edgeparts import io
from edgeparts.bags import (
    GRASP_OUTCOME_TYPE,
    TYPESTORES,
    RecordingConfig,
    RecordingWriter,
    Storage,
    Trial,
    make_typestore,
    open_recording,
    parse_typestore,
)
from edgeparts.camera import CameraInfo
from edgeparts.errors import FileFormatError, InputError
from edgeparts.pipelines.cli import main
from edgeparts.pipelines.ingest import ingest

MS = 1_000_000
DATA = TEST_DATA
SAMPLE = SAMPLE_DATA

# ----------------------------------------------------------------------------- layouts

# rosbag2's QoS profile of a topic, as the metadata.yaml and topics table of Foxy and
# Humble hold it: YAML text in a string (infinite durations differ between the two).
_QOS = (
    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n"
    "  deadline:\n    sec: {sec}\n    nsec: {nsec}\n"
    "  lifespan:\n    sec: {sec}\n    nsec: {nsec}\n  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: {sec}\n    nsec: {nsec}\n"
    "  avoid_ros_namespace_conventions: false"
)
_TOPICS_V2 = (
    "CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,"
    "serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL);"
)
_MESSAGES = (
    "CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT NULL,"
    "timestamp INTEGER NOT NULL, data BLOB NOT NULL);"
    "CREATE INDEX timestamp_idx ON messages (timestamp ASC);"
)
LAYOUTS = {
    # rosbag2 0.15.4+ (Humble): db schema 3, metadata.yaml version 5.
    "humble": {
        "schema": 3,
        "metadata_version": 5,
        "ddl": "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY,ros_distro TEXT NOT NULL);"
        "CREATE TABLE metadata(id INTEGER PRIMARY KEY,metadata_version INTEGER NOT NULL,"
        "metadata TEXT NOT NULL);" + _TOPICS_V2 + _MESSAGES,
        "qos": {"sec": 9223372036, "nsec": 854775807},
    },
    # rosbag2 0.3 (Foxy): db schema 2 (no schema table), metadata.yaml version 4.
    "foxy": {
        "schema": 2,
        "metadata_version": 4,
        "ddl": _TOPICS_V2 + _MESSAGES,
        "qos": {"sec": 2147483647, "nsec": 4294967295},
    },
}


def _metadata_yaml(distro: str, db_name: str, topics: list[tuple[str, str, str, int]],
                   start: int, duration: int, count: int) -> str:  # fmt: skip
    """metadata.yaml as ``distro``'s rosbag2 writes it (its keys in its order)."""
    layout = LAYOUTS[distro]
    lines = [
        "rosbag2_bagfile_information:",
        f"  version: {layout['metadata_version']}",
        "  storage_identifier: sqlite3",
    ]
    if distro == "foxy":
        lines += ["  relative_file_paths:", f"    - {db_name}"]
    lines += [
        "  duration:",
        f"    nanoseconds: {duration}",
        "  starting_time:",
        f"    nanoseconds_since_epoch: {start}",
        f"  message_count: {count}",
        "  topics_with_message_count:",
    ]
    for name, msgtype, qos, n in topics:
        lines += [
            "    - topic_metadata:",
            f"        name: {name}",
            f"        type: {msgtype}",
            "        serialization_format: cdr",
            f"        offered_qos_profiles: {json.dumps(qos)}",
            f"      message_count: {n}",
        ]
    lines += ['  compression_format: ""', '  compression_mode: ""']
    if distro == "humble":
        lines += ["  relative_file_paths:", f"    - {db_name}", "  files:"]
        lines += [
            f"    - path: {db_name}",
            "      starting_time:",
            f"        nanoseconds_since_epoch: {start}",
            "      duration:",
            f"        nanoseconds: {duration}",
            f"      message_count: {count}",
        ]
    return "\n".join(lines) + "\n"


def _write_legacy(src: Path, dst: Path, distro: str = "humble") -> Path:
    """Rewrite the ROS 2 recording ``src`` as ``distro``'s rosbag2 writes a bag folder:
    ``dst/metadata.yaml`` and ``dst/<name>_0.db3`` without message definitions. The
    serialised messages are copied byte for byte. Returns the .db3 path."""
    layout = LAYOUTS[distro]
    with AnyReader([src]) as reader:
        conns = list(reader.connections)
        rows = [(c.id, t, bytes(raw)) for c, t, raw in reader.messages()]
    dst.mkdir()
    db = dst / f"{dst.name}_0.db3"
    ids = {c.id: k for k, c in enumerate(conns, start=1)}
    counts = {c.id: sum(1 for r in rows if r[0] == c.id) for c in conns}
    durability = {"/tf_static": 1}
    qos = {c.id: _QOS.format(durability=durability.get(c.topic, 2), **layout["qos"]) for c in conns}
    stamps = [t for _, t, _ in rows]
    start, duration = min(stamps), max(stamps) - min(stamps)
    topics = [(c.topic, c.msgtype, qos[c.id], counts[c.id]) for c in conns]
    text = _metadata_yaml(distro, db.name, topics, start, duration, len(rows))
    con = sqlite3.connect(db)
    try:
        con.executescript(layout["ddl"])
        if layout["schema"] >= 3:
            con.execute("INSERT INTO schema (schema_version, ros_distro) VALUES (?, ?)",
                        (layout["schema"], distro))  # fmt: skip
        con.executemany(
            "INSERT INTO topics (id, name, type, serialization_format, offered_qos_profiles) "
            "VALUES (?, ?, ?, ?, ?)",
            [(ids[c.id], c.topic, c.msgtype, "cdr", qos[c.id]) for c in conns],
        )
        con.executemany(
            "INSERT INTO messages (timestamp, topic_id, data) VALUES (?, ?, ?)",
            [(t, ids[cid], raw) for cid, t, raw in rows],
        )
        if layout["schema"] >= 3:  # rosbag2 stores its metadata when it closes the bag
            con.execute("INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)",
                        (layout["metadata_version"], text))  # fmt: skip
        con.commit()
    finally:
        con.close()
    (dst / "metadata.yaml").write_text(text, encoding="utf-8")
    return db


# ----------------------------------------------------------------------------- a recording


def _cameras() -> tuple[CameraInfo, CameraInfo]:
    K = np.array([[40.0, 0, 16], [0, 40, 12], [0, 0, 1]])
    left = CameraInfo(32, 24, K, [0.01, -0.02, 0, 0, 0], P=np.hstack([K, np.zeros((3, 1))]))
    right = CameraInfo(32, 24, K, [0.02, 0, 0, 0, 0], P=np.hstack([K, [[-3.6], [0], [0]]]))
    return left, right


TRIALS = (
    Trial(1, "box", True, 0.25, "", 1550 * MS, 1750 * MS, 1770 * MS),
    Trial(2, "box", False, math.nan, "", 1800 * MS, 1950 * MS, 1970 * MS),
)


def _write_recording(path: Path, outcome_format: str = "msg") -> dict:
    """A small recording in the contract: 10 stereo pairs, tf, joints, two trials."""
    rng = np.random.default_rng(4)
    stamps = 1000 * MS + np.arange(10) * 100 * MS
    images = [rng.integers(0, 256, (2, 24, 32), dtype=np.uint8) for _ in stamps]
    cam2base = np.tile(np.eye(4), (stamps.size, 1, 1))
    cam2base[:, :3, 3] = rng.normal(size=(stamps.size, 3))
    left, right = _cameras()
    with RecordingWriter(path, outcome_format=outcome_format) as w:
        w.write_tf(int(stamps[0]), "cam", "cam_right", np.eye(4), static=True)
        w.write_tf(stamps, "base_link", "cam", cam2base)
        w.write_tf(stamps, "base_link", "gripper", cam2base)
        for k, s in enumerate(stamps):
            w.write_camera_info(int(s), "left", left, "cam")
            w.write_camera_info(int(s), "right", right, "cam_right")
            w.write_image(int(s), "left", images[k][0], "cam")
            w.write_image(int(s), "right", images[k][1], "cam_right")
            w.write_joint_states(int(s), ["j1", "finger"], [0.1 * k, 0.0])
        for trial in TRIALS:
            w.write_outcome(trial)
    return {"stamps": stamps, "images": images, "cam2base": cam2base}


@pytest.fixture(scope="module")
def original(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("orig") / "rec.db3"
    _write_recording(path)
    return path


@pytest.fixture(scope="module")
def humble(tmp_path_factory, original) -> Path:
    """The recording as Humble's ``ros2 bag record -s sqlite3`` writes it (a folder)."""
    dst = tmp_path_factory.mktemp("humble") / "run"
    _write_legacy(original, dst, "humble")
    return dst


def _key(trial: Trial) -> tuple:
    """A trial's fields, NaN quality as None (NaN != NaN)."""
    quality = None if math.isnan(trial.quality) else trial.quality
    return (trial.trial_id, trial.object_id, trial.success, quality, trial.gripper_frame,
            trial.start_ns, trial.close_ns, trial.stamp_ns)  # fmt: skip


def _tables(db: Path) -> dict[str, list[str]]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        names = [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")]
        return {n: [r[1] for r in con.execute(f"PRAGMA table_info({n})")] for n in names}
    finally:
        con.close()


# ----------------------------------------------------------------------------- the layouts


def test_humble_layout_is_what_humble_writes(humble):
    (db,) = humble.glob("*.db3")
    tables = _tables(db)
    assert tables == {
        "schema": ["schema_version", "ros_distro"],
        "metadata": ["id", "metadata_version", "metadata"],
        "topics": ["id", "name", "type", "serialization_format", "offered_qos_profiles"],
        "messages": ["id", "topic_id", "timestamp", "data"],
    }
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        assert con.execute("SELECT schema_version, ros_distro FROM schema").fetchall() == [
            (3, "humble")
        ]
        ((version, text),) = con.execute("SELECT metadata_version, metadata FROM metadata")
    finally:
        con.close()
    meta = (humble / "metadata.yaml").read_text()
    assert version == 5
    assert text == meta
    assert "  version: 5\n" in meta
    assert "\n  files:\n" in meta
    assert "type_description_hash" not in meta
    assert "message_definitions" not in meta
    # What failed before: rosbags alone cannot read it without a typestore.
    for path in (humble, db):
        with pytest.raises(AnyReaderError, match="no type definitions"), AnyReader([path]):
            pass


def test_foxy_layout_is_what_foxy_writes(original, tmp_path):
    db = _write_legacy(original, tmp_path / "foxy", "foxy")
    assert _tables(db) == {
        "topics": ["id", "name", "type", "serialization_format", "offered_qos_profiles"],
        "messages": ["id", "topic_id", "timestamp", "data"],
    }
    meta = (tmp_path / "foxy" / "metadata.yaml").read_text()
    assert "  version: 4\n" in meta
    assert "\n  files:\n" not in meta


# ----------------------------------------------------------------------------- reading


def _assert_same_recording(path: Path, original: Path, **kwargs) -> None:
    with open_recording(original) as want, open_recording(path, **kwargs) as got:
        assert got.storage is Storage.SQLITE3
        assert got.topic_types() == want.topic_types()
        assert got.topics() == want.topics()
        np.testing.assert_array_equal(got.pair_stamps(), want.pair_stamps())
        for a, b in zip(got.stereo_pairs(), want.stereo_pairs(), strict=True):
            assert (a.stamp_ns, a.frame_id) == (b.stamp_ns, b.frame_id)
            np.testing.assert_array_equal(a.left, b.left)
            np.testing.assert_array_equal(a.right, b.right)
        for a, b in zip(got.cameras(), want.cameras(), strict=True):
            for key in "KDRP":
                np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        assert got.camera_frame() == want.camera_frame() == "cam"
        stamps = want.pair_stamps()
        np.testing.assert_array_equal(
            got.tf_buffer().lookup_many("base_link", "cam_right", stamps),
            want.tf_buffer().lookup_many("base_link", "cam_right", stamps),
        )
        assert got.joint_states().names == want.joint_states().names
        np.testing.assert_array_equal(got.joint_states().positions, want.joint_states().positions)
        assert [t.trial_id for t in got.trials()] == [1, 2]
        assert [_key(t) for t in got.trials()] == [_key(t) for t in want.trials()]
        assert got.summary().missing == [] == want.summary().missing
        assert want.types_from_typestore == ()
        assert got.types_from_typestore == tuple(sorted(set(got.topic_types().values())))
        assert GRASP_OUTCOME_TYPE in got.types_from_typestore


@pytest.mark.parametrize("bare", [False, True], ids=["folder", "bare-db3"])
def test_humble_bag_reads_as_the_original(humble, original, bare):
    path = next(humble.glob("*.db3")) if bare else humble
    _assert_same_recording(path, original)
    with open_recording(path) as rec:
        assert rec.typestore == "ros2_humble"


def test_foxy_bag_reads_with_the_default_and_its_own_typestore(original, tmp_path):
    path = tmp_path / "foxy"
    _write_legacy(original, path, "foxy")
    _assert_same_recording(path, original)
    _assert_same_recording(path, original, typestore="ros2_foxy")
    config = RecordingConfig(typestore="ros2_galactic")
    with open_recording(path, config) as rec:
        assert rec.typestore == "ros2_galactic"
    with open_recording(path, config, typestore="ROS2_Foxy") as rec:  # the argument wins
        assert rec.typestore == "ros2_foxy"


def test_json_outcomes_in_a_humble_bag(tmp_path):
    src = tmp_path / "json.mcap"
    _write_recording(src, outcome_format="json")
    _write_legacy(src, tmp_path / "run")
    with open_recording(tmp_path / "run") as rec:
        assert [(t.trial_id, t.success) for t in rec.trials()] == [(1, True), (2, False)]
        assert GRASP_OUTCOME_TYPE not in rec.types_from_typestore


@pytest.mark.parametrize("how", ["no definition", "empty definition"])
def test_bag_with_definitions_for_other_types_but_not_ours(original, tmp_path, how):
    """An Iron+ .db3 whose GraspOutcome has no (or an empty) definition: ours is used."""
    path = tmp_path / "partial.db3"
    path.write_bytes(original.read_bytes())
    con = sqlite3.connect(path)
    with con:
        if how == "no definition":
            con.execute("DELETE FROM message_definitions WHERE topic_type = ?",
                        (GRASP_OUTCOME_TYPE,))  # fmt: skip
        else:
            con.execute(
                "UPDATE message_definitions SET encoded_message_definition = '', "
                "type_description_hash = '' WHERE topic_type = ?",
                (GRASP_OUTCOME_TYPE,),
            )
            con.execute(
                "UPDATE topics SET type_description_hash = '' WHERE type = ?",
                (GRASP_OUTCOME_TYPE,),
            )
    con.close()
    with open_recording(path) as rec:
        assert rec.types_from_typestore == (GRASP_OUTCOME_TYPE,)
        trials = [_key(t) for t in rec.trials()]
    with open_recording(original) as rec:
        assert trials == [_key(t) for t in rec.trials()]


def test_override_decides_which_types_are_known(humble, tmp_path):
    """A Humble-layout bag with a topic of a type Humble lacks and Jazzy has: only the
    ros2_jazzy typestore reads it; the default names the type and the way out."""
    src = tmp_path / "extra.mcap"
    _write_recording(src)
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    kind = "geometry_msgs/msg/VelocityStamped"
    assert kind in jazzy.fielddefs
    assert kind not in make_typestore("ros2").fielddefs
    both = tmp_path / "both.mcap"
    with (
        AnyReader([src]) as reader,
        Writer2(both, version=9, storage_plugin=StoragePlugin.MCAP) as w,
    ):
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=reader.typestore)
                 for c in reader.connections}  # fmt: skip
        for c, t, raw in reader.messages():
            w.write(conns[c.id], t, raw)
        vel = w.add_connection("/velocity", kind, typestore=jazzy)
        Header, Time, Twist = (
            jazzy.types[f"{p}/msg/{n}"]
            for p, n in (
                ("std_msgs", "Header"),
                ("builtin_interfaces", "Time"),
                ("geometry_msgs", "Twist"),
            )
        )
        Vector3 = jazzy.types["geometry_msgs/msg/Vector3"]
        msg = jazzy.types[kind](Header(Time(1, 0), "cam"), "cam", "base_link",
                                Twist(Vector3(0.1, 0, 0), Vector3(0, 0, 0.2)))  # fmt: skip
        w.write(vel, 1000 * MS, jazzy.serialize_cdr(msg, kind))
    _write_legacy(both, tmp_path / "run")
    config = RecordingConfig(tf_static_topic="/velocity")  # read by the tf reader
    with open_recording(tmp_path / "run", config) as rec:
        assert kind not in rec.types_from_typestore
        with pytest.raises(FileFormatError, match=f"{kind} .* typestore ros2_humble .*--typestore"):
            rec.tf_buffer()
    with open_recording(tmp_path / "run", config, typestore="ros2_jazzy") as rec:
        assert kind in rec.types_from_typestore
        assert rec.tf_buffer().has_frame("cam")  # /tf still read; /velocity has no transforms


def test_message_that_does_not_fit_the_typestore_names_it(original, tmp_path):
    db = _write_legacy(original, tmp_path / "run")
    con = sqlite3.connect(db)
    with con:  # a JointState cut after its CDR header
        con.execute("UPDATE messages SET data = X'00010000' WHERE topic_id = "
                    "(SELECT id FROM topics WHERE name = '/joint_states')")  # fmt: skip
    con.close()
    with open_recording(tmp_path / "run") as rec:
        assert rec.pair_stamps().size == 10  # the rest reads
        with pytest.raises(FileFormatError) as err:
            rec.joint_states()
    text = str(err.value)
    assert text.startswith(f"Cannot read the recording {tmp_path / 'run'}: ")
    assert "sensor_msgs/msg/JointState is not defined in the bag and was read as" in text
    assert "ros2_humble defines it; name the recording's distro with typestore=" in text
    assert "\n" not in text


def test_unknown_and_mismatched_typestores_are_one_line_errors(humble):
    valid = ", ".join(TYPESTORES)
    with pytest.raises(
        InputError, match="Unknown typestore 'ros2_rolling'; valid typestores are "
    ) as err:
        open_recording(humble, typestore="ros2_rolling")
    assert f"valid typestores are {valid} (reading {humble})." in str(err.value)
    assert "\n" not in str(err.value)
    assert "ros2_humble" in valid
    assert "ros1_noetic" in valid
    assert "empty" not in valid
    with pytest.raises(
        InputError, match=r"'ros1_noetic' holds ROS 1 .* ROS 2 one; valid .*ros2_foxy"
    ):
        open_recording(humble, typestore="ros1_noetic")
    with pytest.raises(
        InputError, match=r"'ros2_humble' holds ROS 2 .* ROS 1 one; valid for it is ros1_noetic"
    ):
        open_recording(DATA / "noetic_rosbag.bag", typestore="ros2_humble")
    with pytest.raises(InputError, match="Unknown typestore 'humble'"):
        RecordingConfig(typestore="humble")
    assert parse_typestore(" ROS2_Iron ") is Stores.ROS2_IRON


def test_typestores_carry_the_contract_types():
    for name in TYPESTORES:
        ros1 = name.startswith("ros1")
        store = make_typestore("ros1" if ros1 else "ros2", name)
        assert GRASP_OUTCOME_TYPE in store.types
        assert "tf2_msgs/msg/TFMessage" in store.types
        assert ("seq" in store.types["std_msgs/msg/Header"].__dataclass_fields__) == ros1
    assert make_typestore("ros2") is make_typestore(Storage.MCAP, "ros2_humble")


def test_config_toml_typestore_key(tmp_path):
    config = RecordingConfig(typestore="ros2_foxy", base_frame="world")
    path = tmp_path / "robot.toml"
    path.write_text(config.to_toml())
    assert path.read_text().startswith('typestore = "ros2_foxy"\n')
    assert RecordingConfig.from_toml(path) == config
    path.write_text('typestore = "ros2_rolling"\n[frames]\nbase = "world"\n')
    with pytest.raises(InputError, match=f"Unknown typestore 'ros2_rolling'.* \\(in {path}\\)"):
        RecordingConfig.from_toml(path)
    path.write_text('[frame]\nbase = "w"\n')
    with pytest.raises(InputError, match=r"valid tables are .*top-level key typestore"):
        RecordingConfig.from_toml(path)


# ----------------------------------------------------------------------------- the CLI


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = stdio.StringIO(), stdio.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def test_cli_info_on_a_humble_bag(humble, tmp_path):
    code, out, err = _run(["info", str(humble)])
    assert (code, err) == (0, "")
    with open_recording(humble) as rec:
        topics = rec.topic_types()
    for topic, msgtype in topics.items():
        assert any(line.split()[:2] == [topic, msgtype] for line in out.splitlines())
    n = len(set(topics.values()))
    assert f"message definitions: none in the bag for {n} of {n} types" in out
    assert "typestore ros2_humble" in out
    assert "ready for ingestion: nothing missing" in out
    code, out, _ = _run(["info", str(next(humble.glob("*.db3"))), "--typestore", "ros2_foxy"])
    assert code == 0
    assert "typestore ros2_foxy" in out
    toml = tmp_path / "robot.toml"
    toml.write_text('typestore = "ros2_galactic"\n')
    code, out, _ = _run(["info", str(humble), "--config", str(toml)])
    assert code == 0
    assert "typestore ros2_galactic" in out


def test_cli_unknown_typestore(humble, tmp_path):
    code, out, err = _run(["info", str(humble), "--typestore", "ros2_rolling"])
    assert (code, out) == (2, "")
    assert err.startswith("edgeparts info: error: Unknown typestore 'ros2_rolling'; valid ")
    assert err.count("\n") == 1
    out_file = tmp_path / "m.npz"
    code, _, err = _run(["ingest", str(humble), "-o", str(out_file), "--typestore", "x", "--quiet"])
    assert code == 2
    assert "Unknown typestore 'x'" in err
    assert err.count("\n") == 1
    assert not out_file.exists()


# ----------------------------------------------------------------------------- ingest


def test_ingest_of_a_humble_bag_equals_the_original(tmp_path):
    """sample_data/mug.db3 as Humble's rosbag2 would have recorded it ingests (through the
    CLI, --typestore) into the very model of the original."""
    humble_mug = tmp_path / "mug_humble"
    _write_legacy(SAMPLE / "mug.db3", humble_mug)
    want = ingest(SAMPLE / "mug.db3", rng=np.random.default_rng(np.random.SeedSequence([0, 6])))
    out = tmp_path / "mug.npz"
    argv = ["ingest", str(humble_mug), "-o", str(out), "--quiet", "--typestore", "ros2_galactic"]
    code, text, err = _run(argv)
    assert code == 0, err
    assert "edge primitives in v_o" in text
    got = io.load_model(out)
    assert got.n_grasps == want.model.n_grasps > 0
    np.testing.assert_array_equal(got.visual.positions_, want.model.visual.positions_)
    np.testing.assert_array_equal(got.grasps.positions_, want.model.grasps.positions_)


# ----------------------------------------------------------------------------- genuine files


def test_bag_written_by_ros1_rosbag():
    """tests/data/noetic_rosbag.bag, written by ROS 1's own rosbag library (see
    tests/data/README.md): info reads it whole, and our GraspOutcome is ROS's."""
    path = DATA / "noetic_rosbag.bag"
    code, out, err = _run(["info", str(path)])
    assert (code, err) == (0, "")
    assert "stereo pairs: 10 (6 survey)" in out
    assert "trials: 2 (1 successful)" in out
    assert "ready for ingestion: nothing missing" in out
    assert "message definitions: from the bag" in out
    with open_recording(path) as rec:
        assert rec.typestore == "ros1_noetic"
        assert rec.types_from_typestore == ()
        pair = next(rec.stereo_pairs())
        assert pair.left.shape == (24, 32)
        assert pair.left.dtype == np.uint8
        left, right = pair.left[12, [6, 17]].tolist(), pair.right[12, [6, 17]].tolist()
        assert (left, right) == ([60, 220], [220, 60])  # 4 px of disparity
        assert rec.rig().baseline == pytest.approx(0.09)
        trials = rec.trials()
        assert [(t.trial_id, t.success, t.gripper_frame) for t in trials] == [
            (1, True, "gripper"), (2, False, "gripper")]  # fmt: skip
        assert trials[0].start_ns == 1550 * MS
        assert math.isnan(trials[1].quality)
        conns = {c.msgtype: c for c in rec._reader.connections}
    # The md5 ROS computed for the contract's GraspOutcome is the one our typestore gives.
    md5 = make_typestore("ros1").generate_msgdef(GRASP_OUTCOME_TYPE)[1]
    assert conns[GRASP_OUTCOME_TYPE].digest == md5
