"""Damaged recordings, frames that are not there and unit slips.

The damaged files are made in tmp_path from the bundled sample recordings (pan.bag: ROS 1,
bz2 chunks; knife.mcap: one uncompressed MCAP chunk; mug.db3: SQLite, JPEG images), by
zeroing, flipping or moving bytes where the format's structure says: inside a chunk, inside
the per-chunk index, at the end (truncation), a message record's length, an image row.
Each must give either one line on stderr naming the file (and, where known, the chunk,
topic or bag time), no traceback and no output; or, when the rest is readable, the damage
counted per topic, reported, and refused above the --max-damaged threshold.
"""

from __future__ import annotations

import math
import shutil
import sqlite3
import struct
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
from repo_paths import SAMPLE_DATA
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Reader as Reader1

from edgeparts.bags import open_recording
from edgeparts.calibration import Checkerboard, calibrate_stereo, random_board_poses
from edgeparts.calibration.boards import project_points
from edgeparts.camera import CameraInfo
from edgeparts.errors import FileFormatError, InputError
from edgeparts.pipelines.cli import main
from edgeparts.pipelines.ingest import IngestSettings

SAMPLE = SAMPLE_DATA
LEFT_JPEG = "/stereo/left/image_raw/compressed"


def _one_error_line(capfd, argv: list[str], *names: str) -> str:
    """Run the CLI, expect exit 2 and exactly one line on stderr that contains ``names``."""
    code = main(argv)
    out, err = capfd.readouterr()
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith(f"edgeparts {argv[0]}: error: ")
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


def _ingest_fails(capfd, path: Path, tmp_path: Path, *names: str, extra=()) -> str:
    out = tmp_path / "model.npz"
    line = _one_error_line(
        capfd, ["ingest", str(path), "-o", str(out), "--quiet", *extra], str(path), *names
    )
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("model")] == []  # no temp
    return line


def _copy(name: str, tmp_path: Path, new: str | None = None) -> Path:
    target = tmp_path / (new or name)
    shutil.copy(SAMPLE / name, target)
    return target


# ----------------------------------------------------------------------------- ROS 1 .bag


def _ros1_layout(path: Path):
    """The middle chunk of a ROS 1 bag: (its byte offset, its data's offset and size, its
    index records, connection id -> topic); an index record is (topic, the offsets of its
    header fields' values, the offset of its entries, their count)."""
    reader = Reader1(path)
    reader.open()
    try:
        info = reader.chunk_infos[len(reader.chunk_infos) // 2]
        chunk = reader.chunks[info.pos]
        topics = {c.id: c.topic for c in reader.connections}
        n_records = len(info.connection_counts)
    finally:
        reader.close()
    data = path.read_bytes()
    records, pos = [], chunk.datapos + chunk.datasize
    for _ in range(n_records):  # IDXDATA: header (op, ver, conn, count), then the entries
        (size,) = struct.unpack_from("<I", data, pos)
        fields, p = {}, pos + 4
        while p < pos + 4 + size:
            (n,) = struct.unpack_from("<I", data, p)
            name = data[p + 4 : p + 4 + n].partition(b"=")[0].decode()
            fields[name] = p + 4 + len(name) + 1
            p += 4 + n
        (conn,) = struct.unpack_from("<I", data, fields["conn"])
        (count,) = struct.unpack_from("<I", data, fields["count"])
        records.append((topics[conn], fields, p + 4, count))
        pos = p + 4 + struct.unpack_from("<I", data, p)[0]
    return info.pos, chunk.datapos, chunk.datasize, records, topics


def test_ros1_chunk_zeroed_in_the_middle_names_the_file_and_the_chunk(tmp_path, capfd):
    path = _copy("pan.bag", tmp_path, "chunk.bag")
    pos, start, size, _, _ = _ros1_layout(path)
    data = bytearray(path.read_bytes())
    data[start + size // 2 : start + size // 2 + 16] = bytes(16)
    path.write_bytes(data)
    chunk = f"the chunk at byte {pos} of {path} does not decompress"
    line = _one_error_line(capfd, ["info", str(path)], str(path), chunk)
    assert "after the message at bag time" in line
    _ingest_fails(capfd, path, tmp_path, chunk)


def test_ros1_index_entry_with_a_wrong_time_is_one_line_not_rosbags_assertion(tmp_path, capfd):
    path = _copy("pan.bag", tmp_path, "index.bag")
    *_, records, _ = _ros1_layout(path)
    topic, _, entries, _ = next(r for r in records if r[0] == "/tf")
    data = bytearray(path.read_bytes())
    (sec,) = struct.unpack_from("<I", data, entries)
    struct.pack_into("<I", data, entries, sec + 1)  # the entry no longer matches its record
    path.write_bytes(data)

    def read_with_rosbags() -> None:
        with AnyReader([path]) as reader:
            for _ in reader.messages([c for c in reader.connections if c.topic == topic]):
                pass

    with pytest.raises(AssertionError):  # what rosbags itself does with it
        read_with_rosbags()
    line = _one_error_line(capfd, ["info", str(path)], str(path), "after the message at bag")
    assert "damaged data (rosbags' AssertionError at rosbags/rosbag1/reader.py:" in line
    _ingest_fails(capfd, path, tmp_path, "AssertionError")


def test_ros1_index_pointing_at_another_topic_is_counted_and_refused(tmp_path, capfd):
    """An index record of /tf relabelled as /tf_static: rosbags would hand /tf messages to
    whoever reads /tf_static (before: 'unusable tf'); they are dropped and counted."""
    path = _copy("pan.bag", tmp_path, "relabelled.bag")
    *_, records, topics = _ros1_layout(path)
    static = next(k for k, t in topics.items() if t == "/tf_static")
    _, fields, _, count = next(r for r in records if r[0] == "/tf")
    data = bytearray(path.read_bytes())
    struct.pack_into("<I", data, fields["conn"], static)
    path.write_bytes(data)
    with open_recording(path) as rec:
        summary = rec.summary()
        assert rec.damaged == {"/tf_static": count}
        assert rec.message_counts()["/tf_static"] == count + 1
        assert "stereo_right_optical" in summary.frames  # the one static message still read
        assert not any("unusable tf" in m for m in summary.missing)
        report = rec.damage_report()
    assert report == [
        f"/tf_static: {count} of {count + 1} messages damaged (its index lists {count + 1}, "
        "1 could be read)"
    ]
    assert main(["info", str(path)]) == 0
    out, err = capfd.readouterr()
    assert f"  - {report[0]}" in out.splitlines()
    assert err == ""
    _ingest_fails(capfd, path, tmp_path, f"{count} of {count + 1} messages on /tf_static")


def test_truncated_ros1_bag(tmp_path, capfd):
    path = tmp_path / "cut.bag"
    data = (SAMPLE / "pan.bag").read_bytes()
    path.write_bytes(data[: len(data) // 2])
    line = _one_error_line(capfd, ["info", str(path)], str(path), "index")
    assert "while opening it" in line
    _ingest_fails(capfd, path, tmp_path, "index")


# ----------------------------------------------------------------------------- MCAP


def _mcap_message_records(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of the message records in the file's one uncompressed chunk."""
    pos, chunk = 8, None
    while pos < len(data) - 8:
        op, (n,) = data[pos], struct.unpack_from("<Q", data, pos + 1)
        if op == 0x06:
            chunk = pos
            break
        pos += 9 + n
    assert chunk is not None
    (size,) = struct.unpack_from("<Q", data, chunk + 41)  # after times, sizes, crc, ''
    assert data[chunk + 37 : chunk + 41] == bytes(4)  # no compression
    start = pos = chunk + 49
    out = []
    while pos < start + size:
        op, (n,) = data[pos], struct.unpack_from("<Q", data, pos + 1)
        if op == 0x05:
            out.append((pos, n))
        pos += 9 + n
    return out


def test_mcap_chunk_that_swallows_the_rest_is_reported_as_damage(tmp_path, capfd):
    """A record length pointing at the chunk's end: rosbags yields nothing after it, without
    an error; the losses are found against the summary's counts."""
    path = _copy("knife.mcap", tmp_path, "swallowed.mcap")
    data = bytearray(path.read_bytes())
    records = _mcap_message_records(bytes(data))
    pos, _ = records[100]
    end = records[-1][0] + 9 + records[-1][1]
    struct.pack_into("<Q", data, pos + 1, end - pos - 9)
    path.write_bytes(data)
    (channel,) = struct.unpack_from("<H", data, pos + 9)
    with AnyReader([path]) as reader:  # the reference: what rosbags yields, and its index
        got = Counter(c.topic for c, _, _ in reader.messages())
        listed = Counter()
        for c in reader.connections:
            listed[c.topic] += c.msgcount
        swallower = next(c.topic for c in reader.connections if c.id == channel)
    lost = Counter({t: listed[t] - got[t] for t in listed if listed[t] > got[t]})
    assert lost["/grasp_outcome"] == 20  # every outcome, silently
    lost[swallower] += 1  # the message that now holds the rest of the chunk does not parse
    with open_recording(path) as rec:
        summary = rec.summary()
        assert rec.damaged == dict(lost)
        with pytest.raises(FileFormatError, match=r"20 of 20 messages on /grasp_outcome"):
            rec.check_damage(0.5)
        rec.check_damage(1.0)
    assert "no readable grasp outcomes on /grasp_outcome: 20 damaged" in summary.missing
    assert main(["info", str(path)]) == 0
    out, _ = capfd.readouterr()
    assert "  - /grasp_outcome: 20 of 20 messages damaged (its index lists 20, 0 could" in out
    line = _ingest_fails(capfd, path, tmp_path, "20 of 20 messages on /grasp_outcome")
    assert "no grasp outcomes" not in line
    assert "--max-damaged FRACTION" in line


def test_truncated_mcap(tmp_path, capfd):
    path = tmp_path / "cut.mcap"
    data = (SAMPLE / "knife.mcap").read_bytes()
    path.write_bytes(data[: 2 * len(data) // 3])
    _one_error_line(capfd, ["info", str(path)], str(path))
    _ingest_fails(capfd, path, tmp_path)


# ----------------------------------------------------------------------------- SQLite .db3


def _image_rows(path: Path, topic: str) -> list[tuple[int, int, bytes]]:
    con = sqlite3.connect(path)
    try:
        rows = con.execute(
            "SELECT m.id, m.timestamp, m.data FROM messages m JOIN topics t ON m.topic_id = t.id "
            "WHERE t.name = ? ORDER BY m.timestamp",
            (topic,),
        ).fetchall()
    finally:
        con.close()
    return [(int(i), int(t), bytes(d)) for i, t, d in rows]


def _update(path: Path, rows: dict[int, bytes]) -> None:
    con = sqlite3.connect(path)
    with con:
        for row, data in rows.items():
            con.execute("UPDATE messages SET data = ? WHERE id = ?", (data, row))
    con.close()


def _flip_in_jpeg(data: bytes, capfd) -> bytes:
    """``data`` with one byte of its JPEG's compressed data flipped such that OpenCV still
    returns an image and libjpeg says, on stderr, "premature end of data segment" (many
    flips go unnoticed by libjpeg: JPEG has no checksum)."""
    start = data.find(b"\xff\xd8\xff")
    capfd.readouterr()
    for k in range(200):
        b = bytearray(data)
        b[start + (len(data) - start) // 2 + 7 * k] ^= 0x55
        img = cv2.imdecode(np.frombuffer(bytes(b[start:]), np.uint8), cv2.IMREAD_UNCHANGED)
        printed = capfd.readouterr().err
        if img is not None and "Corrupt JPEG data: premature end of data segment" in printed:
            return bytes(b)
    raise AssertionError("no flip that libjpeg notices")  # pragma: no cover


def test_db3_overflow_page_with_a_broken_chain_names_where_reading_stopped(tmp_path, capfd):
    """A damaged SQLite page under an image (rosbags raised apsw's CorruptError: a
    traceback before)."""
    path = _copy("mug.db3", tmp_path, "page.db3")
    con = sqlite3.connect(path)
    (page_size,) = con.execute("PRAGMA page_size").fetchone()
    con.close()
    _, _, data = _image_rows(path, LEFT_JPEG)[10]
    raw = bytearray(path.read_bytes())
    page = raw.find(data[len(data) // 2 : len(data) // 2 + 64]) // page_size
    assert page > 0
    raw[page * page_size : page * page_size + 4] = b"\xff" * 4  # the overflow chain's next page
    path.write_bytes(raw)
    line = _one_error_line(capfd, ["info", str(path)], str(path), "malformed")
    assert "(after the message at bag time" in line
    _ingest_fails(capfd, path, tmp_path, "malformed")


def test_db3_image_row_that_is_not_a_message_is_found_without_decoding(tmp_path, capfd):
    path = _copy("mug.db3", tmp_path)
    row, stamp, data = _image_rows(path, LEFT_JPEG)[3]
    _update(path, {row: bytes(range(256)) * (len(data) // 256)})
    with open_recording(path) as rec:
        rec.summary()
        assert rec.damaged == {LEFT_JPEG: 1}
        assert rec.unpaired_counts == (0, 1)  # its right image has no partner now
    assert main(["info", str(path)]) == 0
    out, err = capfd.readouterr()
    assert f"  - {LEFT_JPEG}: 1 of 32 messages damaged (the message at bag time {stamp} ns: " in out
    assert "Cannot parse the sensor_msgs/msg/CompressedImage message" in out
    assert err == ""


def test_db3_damaged_jpeg_payloads_fail_ingest_unless_allowed(tmp_path, capfd):
    """JPEG data that libjpeg decodes to a wrong image (before: a model and exit 0) is
    damage; 4 of 32 images is above the default 5%, --max-damaged 1.0 goes on without them."""
    path = _copy("mug.db3", tmp_path)
    rows = _image_rows(path, LEFT_JPEG)
    chosen = [rows[k] for k in (1, 5, 14, 25)]
    _update(path, {row: _flip_in_jpeg(data, capfd) for row, _, data in chosen})
    assert main(["info", str(path)]) == 0  # the pixels are not decoded by info
    out, err = capfd.readouterr()
    assert "damaged messages: none found" in out
    assert err == ""
    line = _ingest_fails(capfd, path, tmp_path, f"4 of 32 messages on {LEFT_JPEG}")
    assert f"bag time {chosen[0][1]} ns" in line
    assert "libjpeg reports Corrupt JPEG data" in line
    out_model = tmp_path / "allowed.npz"
    argv = ["ingest", str(path), "-o", str(out_model), "--quiet", "--max-damaged", "1.0"]
    assert main(argv) == 0
    out, err = capfd.readouterr()
    assert err == ""  # nothing from libjpeg either
    assert "| damaged messages skipped" in out
    assert f"{LEFT_JPEG} 4 of 32 |" in out
    assert out_model.is_file()


# ----------------------------------------------------------------------------- decoding


def _header(stamp_ns: int = 1_500_000_123):
    from types import SimpleNamespace

    time = SimpleNamespace(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return SimpleNamespace(stamp=time, frame_id="cam")


def _compressed(fmt: str, data: bytes):
    from types import SimpleNamespace

    return SimpleNamespace(header=_header(), format=fmt, data=np.frombuffer(data, np.uint8))


def _image() -> np.ndarray:
    rng = np.random.default_rng(1)
    x = np.linspace(0, 255, 96)
    smooth = (x[None, :, None] + x[:64, None, None] / 2 + rng.normal(0, 8, (64, 96, 3))) % 256
    return smooth.astype(np.uint8)


def test_damaged_png_and_jpeg_are_errors_naming_source_and_stamp_and_print_nothing(capfd):
    from edgeparts.bags import decode_image

    image = _image()
    png = cv2.imencode(".png", image)[1].tobytes()
    jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
    flipped_png = bytearray(png)
    flipped_png[len(png) // 2] ^= 0x01
    flipped_jpeg = _flip_in_jpeg(jpeg, capfd)
    cases = [
        ("png", bytes(flipped_png), r"damaged PNG: its 'IDAT' chunk at byte \d+ fails its CRC"),
        ("png", png[: len(png) - 20], r"truncated PNG"),
        ("jpeg", flipped_jpeg, r"libjpeg reports Corrupt JPEG data: premature end of data"),
        ("jpeg", jpeg[: len(jpeg) // 2], r"truncated JPEG: no end-of-image marker"),
        ("jpeg", b"\x00" * 64, r"no JPEG start-of-image marker"),
    ]
    for fmt, data, match in cases:
        with pytest.raises(FileFormatError, match=match) as err:
            decode_image(_compressed(fmt, data), "sensor_msgs/msg/CompressedImage", source="/cam")
        text = str(err.value)
        assert text.startswith(f"Cannot decode the compressed image ({fmt!r}, {len(data)} bytes)")
        assert "of /cam at 1500000123 ns" in text
        assert "\n" not in text
    assert capfd.readouterr() == ("", "")  # neither libpng nor libjpeg printed anything
    for fmt, data in (("png", png), ("jpeg", jpeg)):  # intact ones decode as OpenCV does
        out = decode_image(_compressed(fmt, data), "sensor_msgs/msg/CompressedImage")
        np.testing.assert_array_equal(out, cv2.imdecode(np.frombuffer(data, np.uint8), -1))


def test_junk_before_the_jpeg_end_marker_is_not_damage(capfd):
    """USB cameras' MJPEG frames often carry bytes before EOI; libjpeg warns and decodes."""
    from edgeparts.bags import decode_image

    jpeg = cv2.imencode(".jpg", _image())[1].tobytes()
    junk = jpeg[:-2] + b"\x00\x00" + jpeg[-2:]
    out = decode_image(_compressed("jpeg", junk), "sensor_msgs/msg/CompressedImage")
    np.testing.assert_array_equal(out, cv2.imdecode(np.frombuffer(jpeg, np.uint8), -1))
    assert capfd.readouterr() == ("", "")


def test_raw_image_whose_length_does_not_match_height_times_step(tmp_path):
    from edgeparts.bags import make_typestore
    from edgeparts.bags.decode import image_checker

    store = make_typestore("ros2")
    T = store.types
    header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](2, 5), "cam")
    kind = "sensor_msgs/msg/Image"

    def raw(height: int) -> bytes:
        msg = T[kind](header, height, 4, "mono8", 0, 4, np.zeros(12, np.uint8))
        return bytes(store.serialize_cdr(msg, kind))

    check = image_checker(store, kind, ros1=False)
    assert check(raw(3), "/cam") == 2_000_000_005
    with pytest.raises(FileFormatError, match=r"Expected 5 rows of step >= 4 .* in /cam, got"):
        check(raw(5), "/cam")


# ----------------------------------------------------------------------------- frames


@pytest.mark.parametrize(
    ("frames", "match"),
    [
        ('gripper = "no_such_frame"', "gripper frame 'no_such_frame' (config [frames] gripper)"),
        ('base = "world"', "base frame 'world' (config [frames] base)"),
    ],
)
def test_configured_frame_that_tf_never_has_is_an_error_listing_the_frames(
    tmp_path, capfd, frames, match
):
    config = tmp_path / "robot.toml"
    config.write_text(f"[frames]\n{frames}\n")
    line = _ingest_fails(
        capfd, SAMPLE / "pan.bag", tmp_path, match, extra=("--config", str(config))
    )
    assert line.endswith(
        "never appears in /tf or /tf_static; the frames there are base_link, gripper, "
        "gripper_marker, head, object, stereo_left_optical, stereo_right_optical."
    )


# ----------------------------------------------------------------------------- unit slips


def test_square_in_millimetres_is_refused_naming_the_slip(tmp_path, capfd):
    with pytest.raises(InputError, match=r"did you mean 0\.025 \(millimetres typed\)\?"):
        Checkerboard(9, 6, 25)
    with pytest.raises(InputError, match=r"0\.003 \(millimetres typed\) or 0\.03 \(centimetres"):
        Checkerboard(9, 6, 3)
    assert Checkerboard(9, 6, 0.5).square == 0.5
    out = tmp_path / "calib"
    left, right = str(tmp_path / "l*.png"), str(tmp_path / "r*.png")
    argv = ["calibrate", "stereo", "--left", left, "--right", right, "--board", "9x6",
            "--square", "25", "-o", str(out)]  # fmt: skip
    line = _one_error_line(capfd, argv, "--square 25: expected metres")
    assert line.endswith("did you mean 0.025 (millimetres typed)?")
    assert not out.exists()


def test_baseline_above_two_metres_is_refused_as_a_square_size_slip():
    """A 250 mm rig calibrated with its 25 mm squares given as 0.25 (10x): a 2.5 m baseline."""
    K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    D = np.zeros(5)
    camera = CameraInfo(640, 480, K, D)
    left2right = np.eye(4)
    left2right[:3, 3] = [-0.25, 0.0, 0.0]
    true_board = Checkerboard(9, 6, 0.025)
    rng = np.random.default_rng(2)
    poses = random_board_poses(
        10, rng, true_board, [camera, camera], [np.eye(4), left2right], distance=(0.7, 1.0)
    )
    obj = true_board.object_points
    L = np.stack([project_points(obj, K, D, p) for p in poses])
    R = np.stack([project_points(obj, K, D, left2right @ p) for p in poses])
    right = calibrate_stereo(true_board, L, R, (640, 480), refine=False)
    assert right.baseline == pytest.approx(0.25, rel=1e-3)
    with pytest.raises(InputError, match=r"baseline of at most 2 m, got 2\.5 m: .* 0\.25 m"):
        calibrate_stereo(Checkerboard(9, 6, 0.25), L, R, (640, 480), refine=False)


def test_bandwidth_and_threshold_slips_in_ingest_settings(tmp_path, capfd):
    with pytest.raises(InputError, match=r"visual_bandwidth .* got 4: did you mean 0\.004 \(mill"):
        IngestSettings(visual_bandwidth=(4, 0.2))
    with pytest.raises(InputError, match=r"grasp_bandwidth .* got 20: did you mean 0\.3491 \(deg"):
        IngestSettings(grasp_bandwidth=(0.005, 20))
    with pytest.raises(InputError, match=r"max_damaged as a fraction in \[0, 1\]"):
        IngestSettings(max_damaged=5)
    assert IngestSettings(visual_bandwidth=(0.5, math.pi), max_damaged=1).max_damaged == 1.0
    _one_error_line(
        capfd,
        ["ingest", str(SAMPLE / "pan.bag"), "-o", str(tmp_path / "m.npz"), "--max-damaged", "5"],
        "--max-damaged as a fraction in [0, 1], got 5.0",
    )
