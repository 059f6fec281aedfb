"""Images and camera_info at the ROS message boundary: decode for reading, encode for writing.

``sensor_msgs/Image`` is decoded with ``np.frombuffer`` honouring ``step`` (row padding),
``encoding`` and ``is_bigendian``; ``sensor_msgs/CompressedImage`` with ``cv2.imdecode``.
Colour images come out as BGR (OpenCV's order), whatever order the message used.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from edgeparts.camera import CameraInfo, camera_info_from_dict
from edgeparts.errors import FileFormatError, InputError

__all__ = [
    "COMPRESSED_IMAGE_TYPE",
    "IMAGE_ENCODINGS",
    "IMAGE_TYPE",
    "camera_info_fields",
    "camera_info_from_msg",
    "decode_image",
    "encode_compressed",
    "encode_raw",
]

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"

# encoding -> (numpy dtype name, channels, channel order to BGR or None)
_ENCODINGS: dict[str, tuple[str, int, list[int] | None]] = {
    "mono8": ("u1", 1, None),
    "8UC1": ("u1", 1, None),
    "mono16": ("u2", 1, None),
    "16UC1": ("u2", 1, None),
    "bgr8": ("u1", 3, None),
    "8UC3": ("u1", 3, None),
    "rgb8": ("u1", 3, [2, 1, 0]),
    "bgra8": ("u1", 4, [0, 1, 2]),
    "rgba8": ("u1", 4, [2, 1, 0]),
}
IMAGE_ENCODINGS = tuple(_ENCODINGS)
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _stamp_of(msg: Any) -> str:
    try:
        return f"{int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)} ns"
    except AttributeError:
        return "unknown stamp"


def decode_image(msg: Any, msgtype: str, *, source: str = "image") -> np.ndarray:
    """Decode a ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage`` message.

    Parameters
    ----------
    msg : message object
        As deserialised by rosbags (ROS 1 or ROS 2).
    msgtype : str
        ``"sensor_msgs/msg/Image"`` or ``"sensor_msgs/msg/CompressedImage"`` (the ROS 1
        spelling without ``/msg/`` is accepted).
    source : str
        Names the input in errors (e.g. the topic).

    Returns
    -------
    ndarray
        ``(h, w)`` uint8 for mono8 / 8UC1, ``(h, w)`` uint16 for mono16 / 16UC1, ``(h, w, 3)``
        uint8 BGR for bgr8 / rgb8 / bgra8 / rgba8 / 8UC3 (alpha dropped); a compressed image
        decodes to what it holds (mono, 16-bit PNG or BGR). A new, writable array.

    Raises
    ------
    InputError
        For an unsupported encoding (e.g. bayer_*), listing the supported ones, or an
        unknown message type.
    FileFormatError
        If the buffer size does not match ``step * height`` or the image does not decode,
        naming ``source`` and the stamp.
    """
    kind = msgtype.replace("/msg/", "/")
    if kind == "sensor_msgs/Image":
        return _decode_raw(msg, source)
    if kind == "sensor_msgs/CompressedImage":
        return _decode_compressed(msg, source)
    msg_ = (
        f"Expected {source} to be a sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage, "
        f"got {msgtype}."
    )
    raise InputError(msg_)


def _decode_raw(msg: Any, source: str) -> np.ndarray:
    encoding = str(msg.encoding)
    if encoding not in _ENCODINGS:
        valid = ", ".join(IMAGE_ENCODINGS)
        text = f"Unsupported encoding {encoding!r} of {source}; valid encodings are {valid}."
        raise InputError(text)
    dtype_name, channels, order = _ENCODINGS[encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    dtype = np.dtype(dtype_name).newbyteorder(">" if msg.is_bigendian else "<")
    row = width * channels * dtype.itemsize
    data = np.asarray(msg.data, dtype=np.uint8).ravel()
    if height <= 0 or width <= 0 or step < row or data.size != step * height:
        text = (
            f"Expected {height} rows of step >= {row} bytes ({width} x {channels} x "
            f"{dtype.itemsize}) in {source} at {_stamp_of(msg)}, got step {step} and "
            f"{data.size} bytes."
        )
        raise FileFormatError(text)
    rows = data.reshape(height, step)[:, :row]
    img = np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels)
    img = img.astype(dtype.newbyteorder("="), copy=True)
    if channels == 1:
        return img[:, :, 0].copy()
    if order is not None:
        img = img[:, :, order]
    return np.ascontiguousarray(img[:, :, :3])


def _decode_compressed(msg: Any, source: str) -> np.ndarray:
    fmt = str(msg.format).lower()
    data = np.asarray(msg.data, dtype=np.uint8).ravel()
    if "compresseddepth" in fmt:
        # compressed_depth_image_transport prepends a 12-byte header to the PNG.
        start = data.tobytes().find(_PNG_SIGNATURE)
        data = data[max(start, 0) :]
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        text = (
            f"Cannot decode the compressed image ({msg.format!r}, {data.size} bytes) of "
            f"{source} at {_stamp_of(msg)}."
        )
        raise FileFormatError(text)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    return np.ascontiguousarray(img)


def _check_image(image: object, name: str) -> np.ndarray:
    arr = np.asarray(image)
    ok = (arr.ndim == 2 and arr.dtype in (np.uint8, np.uint16)) or (
        arr.ndim == 3 and arr.shape[2] == 3 and arr.dtype == np.uint8
    )
    if not ok or arr.size == 0:
        text = (
            f"Expected {name} to be a (h, w) uint8 or uint16 or a (h, w, 3) BGR uint8 image, "
            f"got {arr.dtype} with shape {arr.shape}."
        )
        raise InputError(text)
    return np.ascontiguousarray(arr)


def encode_raw(image: object, name: str = "image") -> tuple[str, int, int, int, np.ndarray]:
    """(encoding, height, width, step, data uint8) of a ``sensor_msgs/Image`` holding
    ``image`` ((h, w) uint8 -> mono8, (h, w) uint16 -> mono16 little-endian, (h, w, 3) uint8
    -> bgr8), without row padding."""
    arr = _check_image(image, name)
    if arr.ndim == 3:
        encoding = "bgr8"
    else:
        encoding = "mono8" if arr.dtype == np.uint8 else "mono16"
        arr = arr.astype(arr.dtype.newbyteorder("<"), copy=False)
    h, w = arr.shape[:2]
    data = np.frombuffer(arr.tobytes(), dtype=np.uint8)
    return encoding, h, w, data.size // h, data


def encode_compressed(
    image: object, image_format: str, *, jpeg_quality: int = 95, name: str = "image"
) -> tuple[str, np.ndarray]:
    """(format string, data uint8) of a ``sensor_msgs/CompressedImage`` in the
    image_transport spelling (``"bgr8; jpeg compressed bgr8"``, ``"mono16; png compressed
    mono16"``). ``image_format`` is ``"png"`` or ``"jpeg"`` (8-bit images only)."""
    arr = _check_image(image, name)
    encoding = "bgr8" if arr.ndim == 3 else ("mono8" if arr.dtype == np.uint8 else "mono16")
    if image_format == "jpeg":
        if arr.dtype != np.uint8:
            text = f"Expected an 8-bit {name} for JPEG, got {arr.dtype}; use png for 16 bits."
            raise InputError(text)
        ok, buf = cv2.imencode(".jpg", arr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    elif image_format == "png":
        ok, buf = cv2.imencode(".png", arr)
    else:
        text = f"Unknown compressed image format {image_format!r}; valid are 'png', 'jpeg'."
        raise InputError(text)
    if not ok:  # pragma: no cover - OpenCV failure on a valid array
        text = f"OpenCV failed to encode {name} as {image_format}."
        raise InputError(text)
    return f"{encoding}; {image_format} compressed {encoding}", np.asarray(buf, np.uint8).ravel()


def camera_info_from_msg(msg: Any, *, source: str = "camera_info") -> CameraInfo:
    """A :class:`~edgeparts.camera.CameraInfo` from a ``sensor_msgs/CameraInfo`` message.

    Parameters
    ----------
    msg : message object
        ROS 1 (``D K R P``) or ROS 2 (``d k r p``) spelling. The camera's frame is
        ``msg.header.frame_id``; it also becomes the camera's ``name`` (or ``"camera"``).
    source : str
        Names the input in errors (topic and stamp).

    Raises
    ------
    FileFormatError
        If the fields are invalid (via :func:`edgeparts.camera.camera_info_from_dict`).
    """
    ros1 = hasattr(msg, "K")
    keys = "KDRP" if ros1 else "kdrp"
    d: dict[str, Any] = {
        "width": int(msg.width),
        "height": int(msg.height),
        "distortion_model": str(msg.distortion_model),
        "name": str(msg.header.frame_id).lstrip("/") or "camera",
    }
    for k in keys:
        d[k] = np.asarray(getattr(msg, k), dtype=np.float64)
    return camera_info_from_dict(d, source=source)


def camera_info_fields(camera: CameraInfo, *, ros1: bool) -> dict[str, Any]:
    """The fields of a ``sensor_msgs/CameraInfo`` message for ``camera`` (no header, binning
    or roi): width, height, distortion_model and ``D K R P`` (ROS 1) or ``d k r p``."""
    if not isinstance(camera, CameraInfo):
        text = f"Expected a CameraInfo, got {type(camera).__name__}."
        raise InputError(text)
    k, d, r, p = ("K", "D", "R", "P") if ros1 else ("k", "d", "r", "p")
    return {
        "height": camera.height,
        "width": camera.width,
        "distortion_model": camera.distortion_model.value,
        d: np.array(camera.D, dtype=np.float64),
        k: np.array(camera.K, dtype=np.float64).ravel(),
        r: np.array(camera.R, dtype=np.float64).ravel(),
        p: np.array(camera.P, dtype=np.float64).ravel(),
    }
