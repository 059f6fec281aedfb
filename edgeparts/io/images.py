"""Image files: read one as OpenCV does (grey or BGR, 8 or 16 bit), encode one as PNG."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from edgeparts.errors import FileFormatError, InputError

__all__ = ["encode_png", "read_image"]


def read_image(path: str | os.PathLike[str], what: str = "image") -> np.ndarray:
    """The image in ``path``: uint8 or uint16, grey (h, w) or BGR (h, w, 3).

    Any format OpenCV decodes (PNG, JPEG, PPM, TIFF...); an alpha channel is dropped.

    Parameters
    ----------
    path : path-like
    what : str
        Names the file in messages (``"left image"``).

    Raises
    ------
    FileFormatError
        A missing file, or one OpenCV cannot decode.
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        msg = f"{path}: no such {what} file."
        raise FileFormatError(msg)
    data = np.fromfile(path, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        msg = f"{path}: cannot be read as an image (expected PNG, JPEG, PPM, TIFF...)."
        raise FileFormatError(msg)
    if image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image


def encode_png(image: np.ndarray, what: str = "image") -> bytes:
    """``image`` as the bytes of a PNG file (lossless; what ``cv2.imwrite`` would write).

    Parameters
    ----------
    image : ndarray of shape (h, w) or (h, w, c), uint8 or uint16
        Grey, or c = 3 (BGR) or 4 (BGRA) channels.
    what : str
        Names the image in messages (``"rectified preview"``).

    Raises
    ------
    InputError
        Another dtype, shape or channel count.
    """
    import cv2

    array = np.asarray(image)
    channels = 1 if array.ndim == 2 else (array.shape[2] if array.ndim == 3 else 0)
    if array.dtype not in (np.uint8, np.uint16) or channels not in (1, 3, 4) or array.size == 0:
        msg = (
            f"Cannot encode the {what} as PNG: expected uint8 or uint16 of shape (h, w) or "
            f"(h, w, 3 or 4), got {array.dtype} of shape {array.shape}."
        )
        raise InputError(msg)
    ok, data = cv2.imencode(".png", array)
    if not ok:  # pragma: no cover - a checked uint8/uint16 array always encodes
        msg = f"Cannot encode the {what} as PNG."
        raise InputError(msg)
    return data.tobytes()
