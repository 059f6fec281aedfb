"""Atomic writes and edgeparts' own versioned ``.npz`` container.

edgeparts' own format is a pickle-free ``.npz`` archive: one ``.npy`` member per array and a
member ``header``, a 1-D ``uint8`` array of UTF-8 JSON that holds at least ``schema`` (a
string such as ``"edgeparts.density"``) and ``version`` (a positive int). The generic pair
:func:`write_npz_atomic` / :func:`read_npz` (with :func:`check_npz_array` to validate what
was read) is meant for every versioned file edgeparts writes;
:func:`~edgeparts.io.densities.save_density` and
:func:`~edgeparts.io.densities.load_density` are built on it, and :func:`read_header` serves
``edgeparts info``.

Every writer of :mod:`edgeparts.io` is atomic through this module: it writes a temporary
file next to the target, flushes and fsyncs it, then renames it over the target with
:func:`os.replace`. A failed write leaves no partial file and no temporary file behind, and
an existing file stays as it was.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import uuid
import zipfile
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from edgeparts.errors import FileFormatError, InputError
from edgeparts.geometry import is_integer

__all__ = [
    "check_npz_array",
    "read_header",
    "read_npz",
    "write_bytes_atomic",
    "write_npz_atomic",
    "write_text_atomic",
]

_HEADER_KEY = "header"
# np.savez takes these names itself, so arrays cannot be called so.
_RESERVED_NAMES = frozenset({_HEADER_KEY, "file", "allow_pickle", "args", "kwds"})
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def _write_atomic(path: str | os.PathLike[str], write: Callable[[IO[bytes]], object]) -> Path:
    """Call ``write(fh)`` on a temporary file next to ``path``, fsync, rename it to ``path``."""
    target = Path(os.fspath(path))
    temporary = target.with_name(f".{target.name}.{uuid.uuid4().hex[:12]}.tmp")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(temporary, flags, 0o666)  # 0o666 & ~umask, like open()
    except OSError as err:
        msg = f"Cannot write {target}: {err.strerror or err}."
        raise InputError(msg) from err
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(OSError):
            temporary.unlink()
        raise
    _fsync_directory(target.parent)
    return target


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically (temporary file, fsync, rename).

    Raises
    ------
    InputError
        If the file cannot be written; no partial file is left behind.
    """
    try:
        return _write_atomic(path, lambda fh: fh.write(text.encode("utf-8")))
    except OSError as err:
        msg = f"Cannot write {os.fspath(path)}: {err.strerror or err}."
        raise InputError(msg) from err


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` (e.g. an encoded PNG) to ``path`` atomically (temporary file, fsync,
    rename).

    Raises
    ------
    InputError
        If the file cannot be written; no partial file is left behind.
    """
    try:
        return _write_atomic(path, lambda fh: fh.write(data))
    except OSError as err:
        msg = f"Cannot write {os.fspath(path)}: {err.strerror or err}."
        raise InputError(msg) from err


def _fsync_directory(directory: Path) -> None:
    # Makes the rename durable on POSIX; directories cannot be opened on Windows.
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)


def _encode_header(path: Path, header: Mapping[str, Any]) -> bytes:
    if not isinstance(header, Mapping):
        msg = f"Cannot write {path}: expected the header as a dict, got {type(header).__name__}."
        raise InputError(msg)
    schema, version = header.get("schema"), header.get("version")
    if not isinstance(schema, str) or not schema:
        msg = f"Cannot write {path}: the header needs a non-empty 'schema' string, got {schema!r}."
        raise InputError(msg)
    if not is_integer(version) or version < 1:
        msg = f"Cannot write {path}: the header needs an int 'version' >= 1, got {version!r}."
        raise InputError(msg)
    try:
        text = json.dumps(dict(header), allow_nan=False, ensure_ascii=False)
    except (TypeError, ValueError) as err:
        msg = f"Cannot write {path}: its header is not plain JSON ({err})."
        raise InputError(msg) from err
    return text.encode("utf-8")


def write_npz_atomic(
    path: str | os.PathLike[str], arrays: Mapping[str, np.ndarray], header: Mapping[str, Any]
) -> Path:
    """Write arrays and a JSON header to a pickle-free ``.npz`` file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write, used as given (no ``.npz`` suffix is added).
    arrays : mapping of str to ndarray
        The arrays, by name: letters, digits and underscores, not starting with a digit, and
        none of ``header``, ``file``, ``allow_pickle``, ``args``, ``kwds``. Object arrays are
        refused, since they would need pickle.
    header : mapping of str to JSON values
        Must hold ``schema`` (a non-empty str naming the file kind, e.g.
        ``"edgeparts.density"``) and ``version`` (an int >= 1). Plain JSON only: no NaN or
        infinity, no numpy scalars. Stored as UTF-8 bytes in a ``uint8`` array ``header``.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        A bad array name, an object array, a header that is not plain JSON or lacks
        ``schema``/``version``, or a directory that cannot be written. Nothing is written.
    """
    target = Path(os.fspath(path))
    encoded = _encode_header(target, header)
    checked: dict[str, np.ndarray] = {}
    for name, value in arrays.items():
        if not isinstance(name, str) or not _NAME.match(name) or name in _RESERVED_NAMES:
            msg = (
                f"Cannot write {target}: array name {name!r} is not valid; use letters, digits "
                f"and underscores, not one of {sorted(_RESERVED_NAMES)}."
            )
            raise InputError(msg)
        array = np.asarray(value)
        if array.dtype.hasobject:
            msg = (
                f"Cannot write {target}: array {name!r} holds Python objects; only numeric, "
                "boolean and fixed-width string arrays are stored (no pickle)."
            )
            raise InputError(msg)
        checked[name] = array
    header_array = np.frombuffer(encoded, dtype=np.uint8)

    def write(fh: IO[bytes]) -> None:
        np.savez(fh, allow_pickle=False, header=header_array, **checked)

    return _write_atomic(target, write)


def _read_members(path: Path, only: str | None = None) -> dict[str, np.ndarray]:
    """Read the ``.npy`` members of an ``.npz`` file (or just member ``only``)."""
    try:
        with zipfile.ZipFile(path) as archive:
            members: dict[str, np.ndarray] = {}
            for info in archive.infolist():
                if not info.filename.endswith(".npy"):
                    msg = (
                        f"{path}: unexpected member {info.filename!r}; an edgeparts .npz file "
                        "holds only .npy arrays."
                    )
                    raise FileFormatError(msg)
                name = info.filename[: -len(".npy")]
                if only is not None and name != only:
                    continue
                with archive.open(info) as member:
                    members[name] = np.lib.format.read_array(member, allow_pickle=False)
            return members
    except FileFormatError:
        raise
    except FileNotFoundError as err:
        msg = f"{path}: no such file."
        raise FileFormatError(msg) from err
    except zipfile.BadZipFile as err:
        msg = (
            f"{path} is not a readable .npz file (truncated, corrupt or not a zip archive): {err}."
        )
        raise FileFormatError(msg) from err
    except (OSError, ValueError, EOFError, zlib.error, NotImplementedError) as err:
        msg = f"{path} is not a readable .npz file: {err}."
        raise FileFormatError(msg) from err


def _reject_constant(name: str) -> float:
    msg = f"{name} is not allowed"
    raise ValueError(msg)


def _decode_header(
    path: Path, members: Mapping[str, np.ndarray], schema: str | None, max_version: int | None
) -> dict[str, Any]:
    raw = members.get(_HEADER_KEY)
    if raw is None:
        msg = f"{path} has no 'header' array: it was not written by edgeparts."
        raise FileFormatError(msg)
    if raw.dtype != np.uint8 or raw.ndim != 1:
        msg = (
            f"{path}: its header is a {raw.dtype} array of shape {raw.shape}, expected (n,) uint8."
        )
        raise FileFormatError(msg)
    try:
        header = json.loads(raw.tobytes().decode("utf-8"), parse_constant=_reject_constant)
    except ValueError as err:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        msg = f"{path}: its header is not UTF-8 JSON ({err})."
        raise FileFormatError(msg) from err
    if not isinstance(header, dict):
        msg = f"{path}: its header is a JSON {type(header).__name__}, expected an object."
        raise FileFormatError(msg)
    found, version = header.get("schema"), header.get("version")
    if not isinstance(found, str):
        msg = f"{path}: its header has no 'schema' string."
        raise FileFormatError(msg)
    if schema is not None and found != schema:
        msg = f"{path} holds schema {found!r}, expected {schema!r}."
        raise FileFormatError(msg)
    if not is_integer(version) or version < 1:
        msg = f"{path}: its header has version {version!r}, expected an int >= 1."
        raise FileFormatError(msg)
    if max_version is not None and version > max_version:
        msg = (
            f"{path} is {found} version {version}, newer than version {max_version} that this "
            "edgeparts reads: upgrade edgeparts."
        )
        raise FileFormatError(msg)
    return header


def read_header(
    path: str | os.PathLike[str], schema: str | None = None, max_version: int | None = None
) -> dict[str, Any]:
    """Read the JSON header of an edgeparts ``.npz`` file without loading its arrays.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    schema : str, optional
        If given, the schema the file must hold.
    max_version : int, optional
        If given, the newest version accepted.

    Returns
    -------
    dict
        The header; it always holds ``schema`` (str) and ``version`` (int >= 1).

    Raises
    ------
    FileFormatError
        A missing, truncated or corrupt file, no header, or a wrong schema or version.
    """
    target = Path(os.fspath(path))
    return _decode_header(target, _read_members(target, only=_HEADER_KEY), schema, max_version)


def read_npz(
    path: str | os.PathLike[str], schema: str, max_version: int
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a file written by :func:`write_npz_atomic`, checking its schema and version.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    schema : str
        The schema the file must hold, e.g. ``"edgeparts.density"``.
    max_version : int
        The newest version the caller understands; older versions are returned as they are,
        for the caller to upgrade.

    Returns
    -------
    header : dict
        The JSON header.
    arrays : dict of str to ndarray
        Every other array, by name; validate them with :func:`check_npz_array`.

    Raises
    ------
    FileFormatError
        A missing, truncated or corrupt file, an object array, no header, a header that is
        not JSON, another schema, or a version newer than ``max_version``.
    """
    target = Path(os.fspath(path))
    members = _read_members(target)
    header = _decode_header(target, members, schema, max_version)
    arrays = {name: array for name, array in members.items() if name != _HEADER_KEY}
    return header, arrays


def _shape_text(shape: tuple[int | None, ...]) -> str:
    dims = ["n" if dim is None else str(dim) for dim in shape]
    return f"({', '.join(dims)}{',' if len(dims) == 1 else ''})"


def check_npz_array(
    path: str | os.PathLike[str],
    arrays: Mapping[str, np.ndarray],
    name: str,
    shape: tuple[int | None, ...],
    *,
    dtype: np.dtype[Any] | type | str = np.float64,
    finite: bool = True,
) -> np.ndarray:
    """Check that an array read by :func:`read_npz` is there and well formed, and return it.

    Parameters
    ----------
    path : str or os.PathLike
        The file it came from, for the message.
    arrays : mapping of str to ndarray
        The arrays returned by :func:`read_npz`.
    name : str
        The array to check.
    shape : tuple of int or None
        The expected shape; ``None`` accepts any length along that axis.
    dtype : dtype, default float64
        The exact dtype expected.
    finite : bool, default True
        Whether NaN and infinity are refused (floating dtypes only).

    Returns
    -------
    ndarray
        ``arrays[name]``.

    Raises
    ------
    FileFormatError
        A missing array, a wrong dtype or shape, or a non-finite value.
    """
    if name not in arrays:
        msg = f"{path}: array {name!r} is missing."
        raise FileFormatError(msg)
    array = arrays[name]
    expected = np.dtype(dtype)
    if array.dtype != expected:
        msg = f"{path}: array {name!r} has dtype {array.dtype}, expected {expected}."
        raise FileFormatError(msg)
    if array.ndim != len(shape) or any(
        want is not None and want != got for want, got in zip(shape, array.shape, strict=False)
    ):
        msg = f"{path}: array {name!r} has shape {array.shape}, expected {_shape_text(shape)}."
        raise FileFormatError(msg)
    if finite and np.issubdtype(array.dtype, np.inexact):
        bad = np.count_nonzero(~np.isfinite(array))
        if bad:
            msg = f"{path}: array {name!r} has {bad} non-finite values (NaN or infinity)."
            raise FileFormatError(msg)
    return array
