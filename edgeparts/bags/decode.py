"""Images and camera_info at the ROS message boundary: decode for reading, encode for writing.

``sensor_msgs/Image`` is decoded with ``np.frombuffer`` honouring ``step`` (row padding),
``encoding`` and ``is_bigendian``; ``sensor_msgs/CompressedImage`` with ``cv2.imdecode``.
Colour images come out as BGR (OpenCV's order), whatever order the message used.

Damaged payloads are :class:`~edgeparts.errors.FileFormatError` s naming the topic and stamp,
never a silently wrong image where the format can tell: a PNG is checked chunk by chunk
against its CRCs before OpenCV sees it; a JPEG must start with SOI and end with EOI, and what
libjpeg reports while decoding it (it prints "Corrupt JPEG data: ..." on the process's
stderr and goes on with a wrong image) is captured and turned into the error. JPEG has no
checksum: damage that libjpeg does not notice cannot be detected (see docs/recording.md).
"""

from __future__ import annotations

import atexit
import os
import re
import struct
import sys
import tempfile
import threading
import zlib
from collections.abc import Callable
from types import SimpleNamespace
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
    "image_checker",
    "image_decoder",
]

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"

# encoding -> (numpy dtype name, channels, the BGR channels as a slice, or None if already)
_ENCODINGS: dict[str, tuple[str, int, slice | None]] = {
    "mono8": ("u1", 1, None),
    "8UC1": ("u1", 1, None),
    "mono16": ("u2", 1, None),
    "16UC1": ("u2", 1, None),
    "bgr8": ("u1", 3, None),
    "8UC3": ("u1", 3, None),
    "rgb8": ("u1", 3, slice(None, None, -1)),
    "bgra8": ("u1", 4, slice(0, 3)),
    "rgba8": ("u1", 4, slice(2, None, -1)),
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
        decodes to what it holds (mono, 16-bit PNG or BGR). Read-only, C-contiguous, native
        byte order: a zero-copy view of ``msg.data`` when the rows are unpadded, in native
        byte order and already mono or BGR (e.g. bgr8, mono8), else one copy of it (padded
        rows, big-endian 16 bits, rgb8 / bgra8 / rgba8, compressed). Call ``.copy()`` to
        write into it; the view keeps the message's buffer alive.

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
    dtype_name, channels, bgr = _ENCODINGS[encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    dtype = np.dtype(dtype_name).newbyteorder(">" if msg.is_bigendian else "<")
    row = width * channels * dtype.itemsize
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if height <= 0 or width <= 0 or step < row or data.size != step * height:
        text = (
            f"Expected {height} rows of step >= {row} bytes ({width} x {channels} x "
            f"{dtype.itemsize}) in {source} at {_stamp_of(msg)}, got step {step} and "
            f"{data.size} bytes."
        )
        raise FileFormatError(text)
    shape = (height, width) if channels == 1 else (height, width, channels)
    native = dtype.itemsize == 1 or dtype.isnative
    if step == row and native and bgr is None and data.flags.c_contiguous:
        img = data.view(dtype.newbyteorder("=")).reshape(shape)  # zero copy
    else:
        # A strided view (padding dropped, channels reordered), then the one copy.
        rows = data.reshape(height, step)[:, :row]
        view = rows.view(dtype).reshape(shape)
        if bgr is not None:
            view = view[:, :, bgr]
        img = np.array(view, dtype=dtype.newbyteorder("="), order="C")
    img.flags.writeable = False
    return img


def _compressed_payload(msg: Any) -> np.ndarray:
    """The encoded image of a CompressedImage: its data, after the 12-byte header that
    compressed_depth_image_transport puts before the PNG."""
    data = np.ascontiguousarray(np.asarray(msg.data, dtype=np.uint8).ravel())
    if "compresseddepth" in str(msg.format).lower():
        start = data.tobytes().find(_PNG_SIGNATURE)
        data = data[max(start, 0) :]
    return data


def _decode_compressed(msg: Any, source: str) -> np.ndarray:
    data = _compressed_payload(msg)

    def error(problem: str) -> FileFormatError:
        text = (
            f"Cannot decode the compressed image ({msg.format!r}, {data.size} bytes) of "
            f"{source} at {_stamp_of(msg)}"
        )
        return FileFormatError(f"{text}: {problem}." if problem else f"{text}.")

    problem, kind = _payload_problem(data, str(msg.format))
    if problem:
        raise error(problem)
    warnings = ""
    if kind == "jpeg":
        img, warnings = _imdecode_capturing(data)
    else:
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None or _JPEG_DAMAGE.search(warnings):
        raise error(f"libjpeg reports {warnings.rstrip('.')}" if warnings else "")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    img = np.ascontiguousarray(img)
    img.flags.writeable = False
    return img


# ----------------------------------------------------------------------------- integrity
# libjpeg's warnings (jerror.h JWRN_*) and OpenCV's own decoder logging, as printed on fd 2.
_DECODER_LINE = re.compile(
    r"(Corrupt JPEG data|Premature end of JPEG file|Warning: unknown JFIF|Invalid SOS "
    r"parameters|Unknown Adobe color transform|Inconsistent progression)|\[[^]]*\] global grfmt_"
)
# The warnings that mean damage. "N extraneous bytes before marker 0xd9" (junk before the
# end-of-image marker) is what many USB cameras' MJPEG frames carry: not counted as damage.
_JPEG_DAMAGE = re.compile(
    r"Corrupt JPEG data: (?!\d+ extraneous bytes before marker 0xd9)|Premature end of JPEG file"
)
_CAPTURE_LOCK = threading.Lock()


def _png_problem(buf: memoryview) -> str:
    """What is wrong with a PNG's chunk structure or CRCs ('' if nothing)."""
    pos, n = len(_PNG_SIGNATURE), len(buf)
    first = True
    while True:
        if pos + 12 > n:
            return f"truncated PNG: no IEND chunk after byte {pos}"
        (length,) = struct.unpack_from(">I", buf, pos)
        end = pos + 12 + length
        kind = bytes(buf[pos + 4 : pos + 8]).decode("latin-1")
        if end > n:
            return f"truncated PNG: its {kind!r} chunk at byte {pos} runs past the end"
        (crc,) = struct.unpack_from(">I", buf, end - 4)
        if zlib.crc32(buf[pos + 4 : end - 4]) != crc:
            return f"damaged PNG: its {kind!r} chunk at byte {pos} fails its CRC"
        if first and kind != "IHDR":
            return f"damaged PNG: its first chunk is {kind!r}, not 'IHDR'"
        if kind == "IEND":
            return ""
        pos, first = end, False


def _payload_problem(data: np.ndarray, image_format: str) -> tuple[str, str]:
    """(what is wrong with an encoded image, '' if nothing; 'png', 'jpeg' or '' for others),
    from its structure alone (no decoding)."""
    buf = np.ascontiguousarray(data, dtype=np.uint8).reshape(-1).data
    fmt = image_format.lower()
    head = bytes(buf[:8])
    if head.startswith(_PNG_SIGNATURE):
        return _png_problem(buf), "png"
    if head.startswith(b"\xff\xd8\xff"):
        if b"\xff\xd9" not in bytes(buf[-64:]):
            return "truncated JPEG: no end-of-image marker at its end", "jpeg"
        return "", "jpeg"
    if not data.size:
        return "no data", ""
    if "png" in fmt:
        return "no PNG signature at its start", "png"
    if "jpeg" in fmt or "jpg" in fmt:
        return "no JPEG start-of-image marker at its start", "jpeg"
    return "", ""


_SINK: dict[int, Any] = {}  # process id -> its temporary file that fd 2 points at meanwhile


def _sink_fd() -> int:
    """A temporary file of this process (a forked child makes its own: the parent's would
    share its offset), for what is printed on fd 2 during a decode."""
    pid = os.getpid()
    if pid not in _SINK:
        _close_sinks()  # a forked child's copy of the parent's file: closing it is harmless
        _SINK[pid] = tempfile.TemporaryFile()  # noqa: SIM115 - kept open for the process
    return int(_SINK[pid].fileno())


@atexit.register
def _close_sinks() -> None:
    """Close the temporary files of :func:`_sink_fd` (at exit, and before a child's own)."""
    for sink in _SINK.values():
        sink.close()
    _SINK.clear()


def _imdecode_capturing(data: np.ndarray) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode`` with what libjpeg and OpenCV print on stderr (fd 2) meanwhile
    captured: (image or None, those messages joined). Anything else printed on fd 2 in that
    time (another thread's output) is written back to it."""
    with _CAPTURE_LOCK:
        try:
            sys.stderr.flush()
            sink = _sink_fd()
            saved = os.dup(2)
        except (OSError, ValueError, AttributeError):  # no usable stderr: decode as is
            return cv2.imdecode(data, cv2.IMREAD_UNCHANGED), ""
        try:
            os.dup2(sink, 2)
            try:
                img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
            finally:
                os.dup2(saved, 2)
            printed = ""
            size = os.lseek(sink, 0, os.SEEK_CUR)
            if size:
                os.lseek(sink, 0, os.SEEK_SET)
                printed = os.read(sink, size).decode("utf-8", "replace")
                os.ftruncate(sink, 0)
                os.lseek(sink, 0, os.SEEK_SET)
        finally:
            os.close(saved)
    ours: list[str] = []
    others: list[str] = []
    for line in printed.splitlines(keepends=True):
        (ours if _DECODER_LINE.match(line) else others).append(line)
    if others:
        os.write(2, "".join(others).encode())
    return img, " ".join(line.strip() for line in ours)


# ----------------------------------------------------------------------------- fast parsing
# sensor_msgs/Image and CompressedImage have a fixed layout; parsing it directly is several
# times cheaper than rosbags' generated deserialisers (and needs no code generation per
# recording). Used only when the recording's definition of the type is the standard one.

_TIME = (("sec", "int32"), ("nanosec", "uint32"))
_HEADER = {
    True: (("seq", "uint32"), ("stamp", _TIME), ("frame_id", "string")),
    False: (("stamp", _TIME), ("frame_id", "string")),
}
_BODIES = {
    IMAGE_TYPE: (
        ("height", "uint32"),
        ("width", "uint32"),
        ("encoding", "string"),
        ("is_bigendian", "uint8"),
        ("step", "uint32"),
        ("data", "uint8[]"),
    ),
    COMPRESSED_IMAGE_TYPE: (("format", "string"), ("data", "uint8[]")),
}
_STRUCTS = {
    e: tuple(struct.Struct(e + f) for f in ("iII", "I", "III", "II")) for e in ("<", ">")
}  # header (sec, nanosec, frame_id length), a length, (height, width, length), two uint32
_ROS1_HEADER = struct.Struct("<IIII")  # seq, sec, nsec, frame_id length
_ROS1_TAIL = struct.Struct("<BII")  # is_bigendian, step, data length
_FIELDS = {False: ("height", "width", "encoding", "is_bigendian", "step"), True: ("format",)}
_BIG_ENDIAN = sys.byteorder == "big"
# encodings decoded as a view of the message: (native dtype, channels)
_ZERO_COPY: dict[str, tuple[np.dtype[Any], int]] = {
    "mono8": (np.dtype("u1"), 1),
    "8UC1": (np.dtype("u1"), 1),
    "mono16": (np.dtype("=u2"), 1),
    "16UC1": (np.dtype("=u2"), 1),
    "bgr8": (np.dtype("u1"), 3),
    "8UC3": (np.dtype("u1"), 3),
}


def _layout(fielddefs: Any, typename: str, depth: int = 0) -> tuple[Any, ...] | None:
    """The (name, type) tree of a message type in a rosbags typestore; None if it holds
    anything but base types, uint8 sequences and nested messages."""
    if typename not in fielddefs or depth > 4:
        return None
    out: list[tuple[str, Any]] = []
    for name, (kind, desc) in fielddefs[typename][1]:
        kind_name = getattr(kind, "name", str(kind))
        if kind_name == "BASE":
            out.append((name, desc[0]))
        elif kind_name == "NAME":
            sub = _layout(fielddefs, desc, depth + 1)
            if sub is None:
                return None
            out.append((name, sub))
        elif kind_name == "SEQUENCE" and getattr(desc[0][0], "name", "") == "BASE":
            out.append((name, f"{desc[0][1][0]}[]"))
        else:
            return None
    return tuple(out)


def _fast_parser(
    typestore: Any, msgtype: str, ros1: bool
) -> tuple[Callable[[bytes, str], tuple[bytes, _Parsed]], bool] | None:
    """(parse, compressed) for the standard definition of ``msgtype`` (Image or
    CompressedImage) in the typestore, else None. ``parse(raw, source)`` returns the message
    as bytes and its :data:`_Parsed` layout, or raises :class:`FileFormatError`."""
    kind = msgtype if "/msg/" in msgtype else msgtype.replace("/", "/msg/", 1)
    body = _BODIES.get(kind)
    if body is None:
        return None
    fields = getattr(typestore, "fielddefs", {})
    if _layout(fields, msgtype) != (("header", _HEADER[ros1]), *body):
        return None
    compressed = kind == COMPRESSED_IMAGE_TYPE
    split = _parse_ros1 if ros1 else _parse_cdr

    def parse(raw: bytes, source: str) -> tuple[bytes, _Parsed]:
        if not isinstance(raw, bytes):  # rosbags' readers give bytes; a view works as one
            raw = bytes(raw)
        try:
            return raw, split(raw, compressed)
        except (struct.error, ValueError, IndexError, UnicodeDecodeError) as err:
            text = " ".join(str(err).split()).rstrip(".") or type(err).__name__
            what = f"Cannot parse the {msgtype} message of {len(raw)} bytes of {source}: {text}."
            raise FileFormatError(what) from None

    return parse, compressed


def image_decoder(
    typestore: Any, msgtype: str, *, ros1: bool
) -> Callable[[bytes, str], tuple[np.ndarray, str]] | None:
    """A fast decoder of serialised ``msgtype`` messages (``sensor_msgs/msg/Image`` or
    ``CompressedImage``), or None when the typestore's definition of the type is not the
    standard one (then deserialise with rosbags and use :func:`decode_image`).

    ``decoder(raw, source)`` returns ``(image, frame_id)``: the image as
    :func:`decode_image` returns it (a read-only view of ``raw`` when no copy is needed) and
    ``header.frame_id``; it raises :class:`FileFormatError` for a malformed message or a
    damaged image, naming ``source``.
    """
    fast = _fast_parser(typestore, msgtype, ros1)
    if fast is None:
        return None
    parse, compressed = fast

    def decode(raw: bytes, source: str) -> tuple[np.ndarray, str]:
        raw, (sec, nanosec, frame, f, at, n) = parse(raw, source)
        view = None if compressed else _ZERO_COPY.get(f[2])
        if view is not None:
            height, width, _, big, step = f
            dtype, channels = view
            size = height * width * channels
            native = dtype.itemsize == 1 or bool(big) == _BIG_ENDIAN
            if height > 0 and width > 0 and native and step * height == n == size * dtype.itemsize:
                img = np.frombuffer(raw, dtype, count=size, offset=at)
                img = img.reshape((height, width) if channels == 1 else (height, width, channels))
                img.flags.writeable = False
                return img, frame
        header = SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id=frame)
        data = np.frombuffer(raw, np.uint8, count=n, offset=at)
        names = (
            ("format",) if compressed else ("height", "width", "encoding", "is_bigendian", "step")
        )
        msg = SimpleNamespace(header=header, data=data, **dict(zip(names, f, strict=True)))
        return decode_image(msg, msgtype, source=source), frame

    return decode


def image_checker(typestore: Any, msgtype: str, *, ros1: bool) -> Callable[[bytes, str], int]:
    """A cheap check of serialised image messages of ``msgtype`` that decodes no pixels.

    ``check(raw, source)`` returns the header stamp (ns). It raises
    :class:`FileFormatError`, naming ``source``, when the message is damaged as far as its
    structure tells: for the standard ``sensor_msgs/msg/Image`` and ``CompressedImage``
    definitions, a serialisation that does not parse, raw data whose length is not
    ``height * step``, or a PNG whose chunks fail their CRCs and a JPEG without its start or
    end marker; for other definitions only a header that cannot be read.
    """
    fast = _fast_parser(typestore, msgtype, ros1)

    def stamp_only(raw: bytes, source: str) -> int:
        try:
            if ros1:  # uint32 seq, uint32 sec, uint32 nsec
                _, sec, nsec = _ROS1_HEADER.unpack_from(raw, 0)[:3]
            else:
                if len(raw) < 12 or raw[0] != 0 or raw[1] not in (0, 1):
                    raise ValueError("invalid or unsupported CDR encapsulation")
                sec, nsec = _STRUCTS["<" if raw[1] else ">"][0].unpack_from(raw, 4)[:2]
        except (struct.error, ValueError) as err:
            what = f"Cannot read the header of the {msgtype} message of {source}: {err}."
            raise FileFormatError(what) from None
        return int(sec) * 1_000_000_000 + int(nsec)

    if fast is None:
        return stamp_only
    parse, compressed = fast

    def check(raw: bytes, source: str) -> int:
        raw, (sec, nanosec, _, f, at, n) = parse(raw, source)
        stamp = int(sec) * 1_000_000_000 + int(nanosec)
        if compressed:
            problem, _ = _payload_problem(np.frombuffer(raw, np.uint8, n, at), str(f[0]))
            if problem:
                what = f"Cannot decode the compressed image ({f[0]!r}, {n} bytes) of {source}"
                raise FileFormatError(f"{what}: {problem}.")
        elif f[2] in _ENCODINGS:
            height, width, encoding, _, step = f
            dtype_name, channels, _ = _ENCODINGS[encoding]
            row = width * channels * np.dtype(dtype_name).itemsize
            if height <= 0 or width <= 0 or step < row or n != step * height:
                what = (
                    f"Expected {height} rows of step >= {row} bytes ({width} x {channels} x "
                    f"{np.dtype(dtype_name).itemsize}) in {source}, got step {step} and {n} bytes."
                )
                raise FileFormatError(what)
        return stamp

    return check


# (sec, nanosec, frame_id, fields, data offset, data length); fields are (height, width,
# encoding, is_bigendian, step) of an Image, (format,) of a CompressedImage
_Parsed = tuple[int, int, str, tuple[Any, ...], int, int]


def _parse_cdr(raw: bytes, compressed: bool) -> _Parsed:
    if len(raw) < 16 or raw[0] != 0 or raw[1] not in (0, 1):
        msg = "invalid or unsupported CDR encapsulation"
        raise ValueError(msg)
    header, u32, three, two = _STRUCTS["<" if raw[1] else ">"]
    sec, nanosec, n = header.unpack_from(raw, 4)
    frame = raw[16 : 16 + n - 1].decode()
    pos = (16 + n + 3) & ~3
    if compressed:
        (n,) = u32.unpack_from(raw, pos)
        fields: tuple[Any, ...] = (raw[pos + 4 : pos + 3 + n].decode(),)
        pos = (pos + 4 + n + 3) & ~3
        (n,) = u32.unpack_from(raw, pos)
        pos += 4
    else:
        height, width, n = three.unpack_from(raw, pos)
        encoding = raw[pos + 12 : pos + 11 + n].decode()
        pos += 12 + n
        big = raw[pos]
        step, n = two.unpack_from(raw, (pos + 4) & ~3)
        pos = ((pos + 4) & ~3) + 8
        fields = (height, width, encoding, big, step)
    if not 0 <= len(raw) - (pos + n) <= 3:
        msg = f"expected {pos + n} to {pos + n + 3} bytes for {n} data bytes"
        raise ValueError(msg)
    return sec, nanosec, frame, fields, pos, n


def _parse_ros1(raw: bytes, compressed: bool) -> _Parsed:
    _, sec, nanosec, n = _ROS1_HEADER.unpack_from(raw, 0)
    frame = raw[16 : 16 + n].decode()
    pos = 16 + n
    if compressed:
        u32 = _STRUCTS["<"][1]
        (n,) = u32.unpack_from(raw, pos)
        fields: tuple[Any, ...] = (raw[pos + 4 : pos + 4 + n].decode(),)
        pos += 4 + n
        (n,) = u32.unpack_from(raw, pos)
        pos += 4
    else:
        height, width, n = _STRUCTS["<"][2].unpack_from(raw, pos)
        encoding = raw[pos + 12 : pos + 12 + n].decode()
        pos += 12 + n
        big, step, n = _ROS1_TAIL.unpack_from(raw, pos)
        pos += 9
        fields = (height, width, encoding, big, step)
    if len(raw) != pos + n:
        msg = f"expected {pos + n} bytes for {n} data bytes"
        raise ValueError(msg)
    return sec, nanosec, frame, fields, pos, n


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
