"""Tests of image and camera_info decoding against hand-built messages."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from edgeparts.bags import IMAGE_ENCODINGS, camera_info_from_msg, decode_image, make_typestore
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
