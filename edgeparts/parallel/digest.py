"""Content digests of named arrays and values: :func:`content_digest`.

The digests a :class:`~edgeparts.parallel.ResultStore` key records of its inputs; they are
of values, not of memory: the same arrays in another layout, byte order or dtype width
digest alike.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from edgeparts.errors import InputError

__all__ = ["content_digest"]


def _canonical_bytes(name: str, array: np.ndarray) -> tuple[str, bytes]:
    """(dtype label, bytes) of an array's values, whatever its layout, byte order and width."""
    kind = array.dtype.kind
    if kind == "f":
        values = np.asarray(array, dtype=np.float64) + 0.0  # a copy; -0.0 becomes 0.0
        values[np.isnan(values)] = np.nan  # one bit pattern for every NaN
        return "float64", np.ascontiguousarray(values, dtype="<f8").tobytes()
    if kind == "b":
        return "bool", np.ascontiguousarray(array, dtype="|u1").tobytes()
    if kind in "iu":
        if kind == "u" and array.size and int(array.max()) > np.iinfo(np.int64).max:
            return "uint64", np.ascontiguousarray(array, dtype="<u8").tobytes()
        return "int64", np.ascontiguousarray(array, dtype="<i8").tobytes()
    msg = f"Cannot digest {name!r}: expected an array of floats, ints or bools, got {array.dtype}."
    raise InputError(msg)


def _json_scalar(value: object) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    msg = f"{type(value).__name__} is not JSON"
    raise TypeError(msg)


def content_digest(fields: Mapping[str, Any]) -> str:
    """A sha256 digest of named arrays and values: equal contents give equal digests.

    The building block of the ``inputs`` of a :class:`ResultStore` key, e.g.
    :func:`edgeparts.models.model_digest`.

    Parameters
    ----------
    fields : mapping of str to ndarray or JSON value
        Arrays are hashed with their name, shape and values: floats as little-endian
        float64 (``-0.0`` as ``0.0``, every NaN alike), integers as int64 and booleans as
        bytes, so the digest does not depend on memory layout (C or Fortran order, strides,
        views), byte order or dtype width, only on the values. Anything else is hashed as
        canonical JSON (sorted keys), numpy scalars as Python numbers. The order of the
        mapping does not matter.

    Returns
    -------
    str
        64 hexadecimal digits.

    Raises
    ------
    InputError
        A name that is not a str, an array of another kind (strings, objects, complex) or
        a value that is not JSON.
    """
    if not isinstance(fields, Mapping):
        msg = f"Expected the fields to digest as a dict, got {type(fields).__name__}."
        raise InputError(msg)
    digest = hashlib.sha256(b"edgeparts.content_digest 1\n")
    for name in sorted(fields, key=lambda n: (not isinstance(n, str), str(n))):
        if not isinstance(name, str):
            msg = f"Expected the names of the fields to digest as str, got {name!r}."
            raise InputError(msg)
        value = fields[name]
        head: dict[str, Any]
        if isinstance(value, np.ndarray):
            label, data = _canonical_bytes(name, value)
            head = {"name": name, "array": label, "shape": list(value.shape)}
        else:
            try:
                text = json.dumps(value, allow_nan=False, sort_keys=True, default=_json_scalar)
            except (TypeError, ValueError) as err:
                msg = f"Cannot digest {name!r}: expected an array or a JSON value ({err})."
                raise InputError(msg) from err
            data = text.encode()
            head = {"name": name, "json": len(data)}
        digest.update(json.dumps(head, sort_keys=True).encode() + b"\n")
        digest.update(data)
    return digest.hexdigest()
