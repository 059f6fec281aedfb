"""Tests of image and camera_info decoding against hand-built messages."""

from __future__ import annotations

import sys
import tracemalloc
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from rosbags.typesys import get_types_from_msg

from edgeparts.bags import IMAGE_ENCODINGS, camera_info_from_msg, decode_image, make_typestore
from edgeparts.bags.decode import image_decoder
from edgeparts.camera import CameraInfo
from edgeparts.errors import FileFormatError, InputError

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"


def _header(stamp_ns: int = 1_500_000_123) -> SimpleNamespace:
    stamp = SimpleNamespace(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return SimpleNamespace(stamp=stamp, frame_id="cam")


def _image_msg(rows: np.ndarray, encoding: str, width: int, *, bigendian: bool = False):
    """A sensor_msgs/Image from (h, step) bytes."""
    h, step = rows.shape
    return SimpleNamespace(
        header=_header(),
        height=h,
        width=width,
        encoding=encoding,
        is_bigendian=int(bigendian),
        step=step,
        data=rows.ravel(),
    )


def test_row_padding_is_dropped():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    rows = np.zeros((5, 7 * 3 + 11), np.uint8)  # 11 bytes of padding per row
    rows[:, :21] = img.reshape(5, 21)
    rows[:, 21:] = 255
    out = decode_image(_image_msg(rows, "bgr8", 7), IMAGE)
    np.testing.assert_array_equal(out, img)
    mono = rng.integers(0, 256, (4, 6), dtype=np.uint8)
    padded = np.pad(mono, ((0, 0), (0, 2)), constant_values=9)
    np.testing.assert_array_equal(decode_image(_image_msg(padded, "mono8", 6), IMAGE), mono)


def test_mono16_big_and_little_endian():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 65536, (3, 4), dtype=np.uint16)
    big = np.frombuffer(img.astype(">u2").tobytes(), np.uint8).reshape(3, 8)
    little = np.frombuffer(img.astype("<u2").tobytes(), np.uint8).reshape(3, 8)
    out_big = decode_image(_image_msg(big, "mono16", 4, bigendian=True), IMAGE)
    out_little = decode_image(_image_msg(little, "16UC1", 4), IMAGE)
    assert out_big.dtype == np.uint16
    assert out_big.shape == (3, 4)
    np.testing.assert_array_equal(out_big, img)
    np.testing.assert_array_equal(out_little, img)


@pytest.mark.parametrize(
    ("encoding", "channels", "order"),
    [("rgb8", 3, [2, 1, 0]), ("bgr8", 3, [0, 1, 2]), ("8UC3", 3, [0, 1, 2]),
     ("rgba8", 4, [2, 1, 0]), ("bgra8", 4, [0, 1, 2])],
)  # fmt: skip
def test_colour_orders_come_out_bgr(encoding, channels, order):
    rng = np.random.default_rng(2)
    raw = rng.integers(0, 256, (3, 5, channels), dtype=np.uint8)
    out = decode_image(_image_msg(raw.reshape(3, -1), encoding, 5), IMAGE)
    assert out.shape == (3, 5, 3)
    np.testing.assert_array_equal(out, raw[:, :, order])


def test_rgb8_is_reversed_relative_to_bgr8():
    raw = np.zeros((1, 1, 3), np.uint8)
    raw[0, 0] = [10, 20, 30]
    rgb = decode_image(_image_msg(raw.reshape(1, 3), "rgb8", 1), IMAGE)
    bgr = decode_image(_image_msg(raw.reshape(1, 3), "bgr8", 1), IMAGE)
    assert rgb[0, 0].tolist() == [30, 20, 10]
    assert bgr[0, 0].tolist() == [10, 20, 30]


def test_bayer_and_unknown_encodings_are_input_errors():
    rows = np.zeros((2, 2), np.uint8)
    with pytest.raises(InputError, match=r"Unsupported encoding 'bayer_rggb8' of /left.*mono8"):
        decode_image(_image_msg(rows, "bayer_rggb8", 2), IMAGE, source="/left")
    with pytest.raises(InputError, match="got sensor_msgs/msg/PointCloud2"):
        decode_image(_image_msg(rows, "mono8", 2), "sensor_msgs/msg/PointCloud2")
    assert "bayer_rggb8" not in IMAGE_ENCODINGS


def test_wrong_buffer_size_is_a_file_format_error_naming_topic_and_stamp():
    msg = _image_msg(np.zeros((4, 6), np.uint8), "mono8", 6)
    msg.data = msg.data[:-1]
    with pytest.raises(FileFormatError, match=r"in /stereo/left/image_raw at 1500000123 ns"):
        decode_image(msg, IMAGE, source="/stereo/left/image_raw")
    short_step = _image_msg(np.zeros((4, 6), np.uint8), "bgr8", 6)  # needs step >= 18
    with pytest.raises(FileFormatError, match="step >= 18"):
        decode_image(short_step, IMAGE)


@pytest.mark.parametrize("fmt", ["png", "bgr8; png compressed bgr8"])
def test_compressed_png_is_lossless(fmt):
    rng = np.random.default_rng(4)
    img = rng.integers(0, 256, (6, 9, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".png", img)
    assert ok
    msg = SimpleNamespace(header=_header(), format=fmt, data=buf.ravel())
    np.testing.assert_array_equal(decode_image(msg, COMPRESSED), img)


def test_compressed_jpeg_and_16bit_png_and_compressed_depth():
    x = np.linspace(0, 255, 32)
    smooth = np.stack(np.broadcast_arrays(x[None, :], x[:, None], 128.0 + 0 * x[None, :]), -1)
    smooth = smooth.astype(np.uint8)
    _, jpg = cv2.imencode(".jpg", smooth, [cv2.IMWRITE_JPEG_QUALITY, 95])
    out = decode_image(
        SimpleNamespace(header=_header(), format="jpeg", data=jpg.ravel()),
        "sensor_msgs/CompressedImage",
    )
    assert out.shape == smooth.shape
    assert np.abs(out.astype(int) - smooth).mean() < 2.0
    depth = np.arange(20, dtype=np.uint16).reshape(4, 5) * 1000
    _, png = cv2.imencode(".png", depth)
    out16 = decode_image(
        SimpleNamespace(header=_header(), format="16UC1; png", data=png.ravel()), COMPRESSED
    )
    np.testing.assert_array_equal(out16, depth)
    prefixed = np.concatenate([np.zeros(12, np.uint8), png.ravel()])
    msg = SimpleNamespace(header=_header(), format="16UC1; compressedDepth png", data=prefixed)
    np.testing.assert_array_equal(decode_image(msg, COMPRESSED), depth)  # fmt: skip


def test_garbage_compressed_data_is_a_file_format_error():
    msg = SimpleNamespace(header=_header(), format="jpeg", data=np.arange(50, dtype=np.uint8))
    with pytest.raises(FileFormatError, match=r"Cannot decode the compressed image \('jpeg'"):
        decode_image(msg, COMPRESSED, source="/cam")


@pytest.mark.parametrize("ros1", [True, False])
def test_camera_info_from_typestore_messages(ros1):
    store = make_typestore("ros1" if ros1 else "ros2")
    T = store.types
    K = np.array([[500.0, 0, 320], [0, 505, 240], [0, 0, 1]])
    D = np.array([0.1, -0.05, 0.001, 0.002, 0.01])
    P = np.hstack([K, [[-30.0], [0], [0]]])
    header_kwargs = {"seq": 4} if ros1 else {}
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="/left_optical",
        **header_kwargs,
    )  # fmt: skip
    keys = ("D", "K", "R", "P") if ros1 else ("d", "k", "r", "p")
    fields = dict(zip(keys, (D, K.ravel(), np.eye(3).ravel(), P.ravel()), strict=True))
    roi = T["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    msg = T["sensor_msgs/msg/CameraInfo"](
        header=header, height=480, width=640, distortion_model="plumb_bob",
        binning_x=0, binning_y=0, roi=roi, **fields,
    )  # fmt: skip
    info = camera_info_from_msg(msg, source="/left/camera_info")
    assert isinstance(info, CameraInfo)
    assert (info.width, info.height, info.name) == (640, 480, "left_optical")
    np.testing.assert_array_equal(info.K, K)
    np.testing.assert_array_equal(info.D, D)
    np.testing.assert_array_equal(info.P, P)
    msg.width = 0
    with pytest.raises(FileFormatError, match="/left/camera_info"):
        camera_info_from_msg(msg, source="/left/camera_info")


# ----------------------------------------------------------------------------- copies, views


def _reference_raw(rows: np.ndarray, encoding: str, width: int, bigendian: bool) -> np.ndarray:
    """The obvious decoding: drop the padding, read the dtype, reorder the channels."""
    dtype, channels, order = {
        "mono8": ("u1", 1, None), "mono16": ("u2", 1, None), "bgr8": ("u1", 3, None),
        "rgb8": ("u1", 3, [2, 1, 0]), "rgba8": ("u1", 4, [2, 1, 0]), "bgra8": ("u1", 4, [0, 1, 2]),
    }[encoding]  # fmt: skip
    dt = np.dtype(dtype).newbyteorder(">" if bigendian else "<")
    h = rows.shape[0]
    img = np.frombuffer(rows[:, : width * channels * dt.itemsize].tobytes(), dt)
    img = img.astype(dt.newbyteorder("=")).reshape(h, width, channels)
    if order is not None:
        img = img[:, :, order]
    return img[:, :, 0] if channels == 1 else img[:, :, :3]


CASES = [  # (encoding, channels, bytes per channel, padding bytes, big-endian)
    ("mono8", 1, 1, 0, False), ("mono8", 1, 1, 3, False), ("mono16", 1, 2, 0, False),
    ("mono16", 1, 2, 0, True), ("mono16", 1, 2, 6, True), ("bgr8", 3, 1, 0, False),
    ("bgr8", 3, 1, 5, False), ("rgb8", 3, 1, 0, False), ("rgb8", 3, 1, 2, False),
    ("rgba8", 4, 1, 0, False), ("bgra8", 4, 1, 4, False),
]  # fmt: skip


@pytest.mark.parametrize(("encoding", "channels", "itemsize", "pad", "big"), CASES)
def test_raw_decoding_matches_the_reference_with_at_most_one_copy(
    encoding, channels, itemsize, pad, big
):
    rng = np.random.default_rng(7)
    h, w = 5, 7
    rows = rng.integers(0, 256, (h, w * channels * itemsize + pad), dtype=np.uint8)
    msg = _image_msg(rows, encoding, w, bigendian=big)
    out = decode_image(msg, IMAGE)
    want = _reference_raw(rows, encoding, w, big)
    np.testing.assert_array_equal(out, want)
    assert out.dtype == want.dtype
    assert out.dtype.isnative
    assert out.flags.c_contiguous
    assert not out.flags.writeable
    native = itemsize == 1 or big == (sys.byteorder == "big")
    view = pad == 0 and native and encoding in ("mono8", "mono16", "bgr8")
    assert np.shares_memory(out, msg.data) == view
    # At most one copy: decoding a large image allocates about one output's worth.
    big_rows = np.tile(rows, (60, 40))
    big_msg = _image_msg(big_rows, encoding, w * 40, bigendian=big)
    tracemalloc.start()
    try:
        big_out = decode_image(big_msg, IMAGE)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(big_out, _reference_raw(big_rows, encoding, w * 40, big))
    assert peak < (0.1 if view else 1.1) * big_out.nbytes + 4096


def _store_and_serialize(ros1: bool, little: bool = True):
    store = make_typestore("ros1" if ros1 else "ros2")

    def serialize(msg, typename):
        if ros1:
            return bytes(store.serialize_ros1(msg, typename))
        return bytes(store.serialize_cdr(msg, typename, little_endian=little))

    return store, serialize


def _typed_image(store, frame_id: str, *, compressed: str = "", **fields):
    T = store.types
    extra = {"seq": 3} if "seq" in dict(store.fielddefs["std_msgs/msg/Header"][1]) else {}
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=12, nanosec=345), frame_id=frame_id, **extra
    )
    if compressed:
        return T[COMPRESSED](header=header, format=compressed, data=fields["data"])
    return T[IMAGE](header=header, **fields)


@pytest.mark.parametrize(("ros1", "little"), [(True, True), (False, True), (False, False)])
@pytest.mark.parametrize("frame_id", ["", "c", "cam", "cam_left_optical"])
def test_fast_decoder_equals_rosbags_deserialisation(ros1, little, frame_id):
    """The direct parser against rosbags' deserialiser, for string lengths that move the CDR
    alignment, both CDR byte orders, raw encodings with padding and compressed images."""
    rng = np.random.default_rng(8)
    store, serialize = _store_and_serialize(ros1, little)
    messages = []
    for encoding, channels, itemsize, pad, big in CASES:
        w = 6
        step = w * channels * itemsize + pad
        data = rng.integers(0, 256, 4 * step, dtype=np.uint8)
        fields = {"height": 4, "width": w, "encoding": encoding, "is_bigendian": int(big),
                  "step": step, "data": data}  # fmt: skip
        messages.append((IMAGE, _typed_image(store, frame_id, **fields)))
    img = rng.integers(0, 256, (6, 9, 3), dtype=np.uint8)
    for ext, fmt in ((".png", "bgr8; png compressed bgr8"), (".jpg", "jpeg")):
        buf = cv2.imencode(ext, img)[1].ravel()
        messages.append((COMPRESSED, _typed_image(store, frame_id, compressed=fmt, data=buf)))
    for typename, msg in messages:
        decoder = image_decoder(store, typename, ros1=ros1)
        assert decoder is not None
        raw = serialize(msg, typename)
        out, frame = decoder(raw, "/cam")
        deserialised = store.deserialize_ros1(raw, typename) if ros1 else (
            store.deserialize_cdr(raw, typename))  # fmt: skip
        np.testing.assert_array_equal(out, decode_image(deserialised, typename))
        assert frame == frame_id
        assert not out.flags.writeable
        with pytest.raises(FileFormatError, match=f"Cannot parse the {typename} message.*/cam"):
            decoder(raw[:-5], "/cam")


def test_fast_decoder_declines_a_non_standard_definition():
    store = make_typestore("ros2")
    assert image_decoder(store, "sensor_msgs/msg/CameraInfo", ros1=False) is None
    custom = get_types_from_msg(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data\nfloat64 exposure",
        IMAGE,
    )
    fields = dict(store.fielddefs)
    fields.update(custom)
    assert image_decoder(SimpleNamespace(fielddefs=fields), IMAGE, ros1=False) is None
    assert image_decoder(store, IMAGE, ros1=True) is None  # a ROS 2 header is not ROS 1's
